"""qpcastle's parallel two-finger gripper, built onto the arm's ``tool0`` body in an MjSpec.

Geometry (in the tcp frame: z the approach axis, x the closing axis; the tcp is
``robot.T_tool0_tcp`` from the flange, 0.150 m along its z):
- the housing is the flange link's collision box ``tool0_collision`` (the URDF's gripper
  envelope, 0.13 x 0.06 x 0.09 m below the flange);
- two fingers, bodies ``finger_left`` (-x side) and ``finger_right`` (+x side), hang on
  ``tool0`` (so the housing never collides with them) on slide joints along -x and +x: the
  joint position is the distance of the pad's inner face from the tcp, so the width between
  the pad faces is ``q_left + q_right`` and the faces meet at the tcp when closed (q = 0);
- each finger is a bar reaching down from inside the housing and a pad (``pad_left``,
  ``pad_right``) centred at the tcp height.

Drive: the fingers are coupled by a joint equality (q_right = q_left, the rack and pinion of a
real parallel gripper, which centres what it grasps); one position servo on the fixed tendon
``gripper_width`` (length q_left + q_right) pushes each finger with the same force, limited to
``max_force``: the squeeze force of each pad on a grasped object.

Contact: the pads use condim 6 (sliding, torsional and rolling friction) and friction 1.2, with
priority 1 so that their friction, condim, solref and solimp (not a mix with the block's) define
every pad contact.  Nothing is welded: a grasp holds by friction only.

Why the pads' solref is stiff and direct (negative: stiffness, damping).  MuJoCo's friction is a
velocity-level constraint without a stick anchor: while the arm swings, the contact Jacobian
changes within each step (the J'q' terms: centripetal and Coriolis accelerations of the pad),
which leaves a small relative velocity that the soft constraint removes only at the rate of its
damping b.  The block creeps by about (1/b) times the integral of that acceleration, whatever
the friction coefficient, grip force or mass (an 8 mm slip in a 0.9 s, 1.2 rad carry with
MuJoCo's default time constant mixed with the block's).  Damping b = 700 1/s at the 2 ms step
(d b h = 1.33, stable below about 1.9) cuts that to below 1 mm; the critically damped stiffness
(b/2)^2 also halves the pad penetration, so the reported width is within 0.4 mm of a block.

:class:`Gripper` reads and commands a compiled model: ``width`` is what the finger encoders
report (the tendon length), the way a real gripper reports its opening.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..model.mjcf import quat_wxyz
from ..model.robot import RobotModel
from .settings import GripperSettings

__all__ = [
    "FINGER_BODIES",
    "FINGER_JOINTS",
    "PAD_GEOMS",
    "GRIPPER_ACTUATOR",
    "GRIPPER_TENDON",
    "add_gripper",
    "Gripper",
]

FINGER_BODIES = ("finger_left", "finger_right")
FINGER_JOINTS = ("finger_left_joint", "finger_right_joint")
PAD_GEOMS = ("pad_left", "pad_right")
BAR_GEOMS = ("finger_left_bar", "finger_right_bar")
GRIPPER_ACTUATOR = "gripper"
GRIPPER_TENDON = "gripper_width"

#: The finger bars start this far below the flange, inside the housing (m).
_BAR_TOP = 0.075
#: Joint travel beyond the open width, so that the open fingers never sit on a joint limit (m).
_TRAVEL_MARGIN = 0.002
_PAD_RGBA = (0.15, 0.15, 0.15, 1.0)
_FINGER_RGBA = (0.65, 0.65, 0.70, 1.0)
_PAD_MASS_SHARE = 0.25


def add_gripper(
    spec: mujoco.MjSpec,
    robot: RobotModel,
    settings: GripperSettings,
    contype: int = 1,
    conaffinity: int = 1,
    gravcomp: bool = True,
) -> None:
    """Add the fingers, pads, coupling, tendon and servo to ``spec`` (from
    :func:`qpcastle.model.mjcf.build_arm_spec`).

    Args:
        spec: the arm spec; must have a body ``tool0``.
        robot: gives the tcp in the flange frame (``T_tool0_tcp``).
        settings: sizes, masses, servo and contact settings.
        contype, conaffinity: collision bits of the finger and pad geoms.
        gravcomp: compensate the fingers' weight (the arm controller knows its tool).
    """
    s = settings
    T = robot.T_tool0_tcp
    tool0 = spec.body("tool0")
    t, w, h = s.pad_size
    tcp_z = float(T.translation[2])
    bar_len = tcp_z + 0.5 * h - _BAR_TOP  # from inside the housing down to the pad's bottom
    if bar_len <= 0:
        raise ValueError(f"tcp {tcp_z} m from the flange: too close for the finger bars")
    travel = 0.5 * s.open_width + _TRAVEL_MARGIN
    for side, sign in (("left", -1.0), ("right", 1.0)):
        finger = tool0.add_body(
            name=f"finger_{side}",
            pos=T.translation.copy(),
            quat=quat_wxyz(T.rotation),
            gravcomp=1.0 if gravcomp else 0.0,
        )
        finger.add_joint(
            name=f"finger_{side}_joint",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[sign, 0.0, 0.0],
            range=[0.0, travel],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=s.armature,
        )
        finger.add_geom(
            name=f"pad_{side}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[sign * 0.5 * t, 0.0, 0.0],
            size=[0.5 * t, 0.5 * w, 0.5 * h],
            mass=_PAD_MASS_SHARE * s.finger_mass,
            friction=list(s.pad_friction),
            condim=s.pad_condim,
            priority=1,
            solref=list(s.pad_solref),
            contype=contype,
            conaffinity=conaffinity,
            rgba=_PAD_RGBA,
        )
        ft = s.finger_thickness
        finger.add_geom(
            name=f"finger_{side}_bar",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[sign * (t + 0.5 * ft), 0.0, 0.5 * h - 0.5 * bar_len],
            size=[0.5 * ft, 0.5 * w, 0.5 * bar_len],
            mass=(1.0 - _PAD_MASS_SHARE) * s.finger_mass,
            contype=contype,
            conaffinity=conaffinity,
            rgba=_FINGER_RGBA,
        )
    # The two fingers touch only through what they hold.
    spec.add_exclude(bodyname1=FINGER_BODIES[0], bodyname2=FINGER_BODIES[1])
    spec.add_equality(
        name="finger_coupling",
        type=mujoco.mjtEq.mjEQ_JOINT,
        name1=FINGER_JOINTS[1],
        name2=FINGER_JOINTS[0],
        data=np.array([0.0, 1.0] + [0.0] * 10),
        solref=[0.004, 1.0],
    )
    tendon = spec.add_tendon(name=GRIPPER_TENDON)
    for joint in FINGER_JOINTS:
        tendon.wrap_joint(joint, 1.0)
    spec.add_actuator(
        name=GRIPPER_ACTUATOR,
        trntype=mujoco.mjtTrn.mjTRN_TENDON,
        target=GRIPPER_TENDON,
        gaintype=mujoco.mjtGain.mjGAIN_FIXED,
        biastype=mujoco.mjtBias.mjBIAS_AFFINE,
        gainprm=[s.kp] + [0.0] * 9,
        biasprm=[0.0, -s.kp, -s.kv] + [0.0] * 7,
        ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        ctrlrange=[0.0, s.open_width],
        forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        forcerange=[-s.max_force, s.max_force],
    )


class Gripper:
    """Reads and commands the gripper of a compiled model built with :func:`add_gripper`.

    Widths are the distance between the pad faces (m); 0 is closed, ``open_width`` open.
    """

    def __init__(self, model: mujoco.MjModel, settings: GripperSettings):
        self.settings = settings
        jnt = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in FINGER_JOINTS]
        if min(jnt) < 0:
            raise ValueError(f"model has no gripper joints {FINGER_JOINTS}")
        self.qpos_adr = np.array([model.jnt_qposadr[j] for j in jnt], dtype=int)
        self.dof_adr = np.array([model.jnt_dofadr[j] for j in jnt], dtype=int)
        self.actuator_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, GRIPPER_ACTUATOR)
        self.pad_geom_ids = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in PAD_GEOMS], dtype=int
        )
        self.finger_body_ids = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in FINGER_BODIES],
            dtype=int,
        )

    @property
    def open_width(self) -> float:
        return self.settings.open_width

    def width(self, data: mujoco.MjData) -> float:
        """Opening between the pad faces (m), as the finger encoders report it."""
        return float(data.qpos[self.qpos_adr[0]] + data.qpos[self.qpos_adr[1]])

    def width_rate(self, data: mujoco.MjData) -> float:
        """Rate of change of the width (m/s)."""
        return float(data.qvel[self.dof_adr[0]] + data.qvel[self.dof_adr[1]])

    def setpoint(self, data: mujoco.MjData) -> float:
        """The servo's current width setpoint (m)."""
        return float(data.ctrl[self.actuator_id])

    def command(self, data: mujoco.MjData, width: float) -> None:
        """Set the servo setpoint to ``width`` (m, clipped to [0, open_width]) at once."""
        data.ctrl[self.actuator_id] = float(np.clip(width, 0.0, self.settings.open_width))

    def ramp(self, data: mujoco.MjData, target: float, dt: float) -> bool:
        """Move the setpoint toward ``target`` by at most ``speed * dt``; True once it is there.

        Opening from a squeeze (the setpoint inside the pads, which stopped on an object), the
        setpoint first comes back to where the pads stand: a real gripper's drive stops with
        its fingers on the object and opens from there, with no dead time spent unwinding a
        setpoint it never reached."""
        target = float(np.clip(target, 0.0, self.settings.open_width))
        current = float(data.ctrl[self.actuator_id])
        if target > current:
            current = max(current, min(self.width(data), target))
        step = self.settings.speed * dt
        if abs(target - current) <= step:
            data.ctrl[self.actuator_id] = target
            return True
        data.ctrl[self.actuator_id] = current + float(np.sign(target - current)) * step
        return False

    def squeeze_force(self, data: mujoco.MjData) -> float:
        """Force each pad pushes with (N, > 0 when closing on something)."""
        return float(-data.actuator_force[self.actuator_id])

    def set_width(self, data: mujoco.MjData, width: float) -> None:
        """Place the fingers at ``width`` (m) at rest and hold it (scene setup; call mj_forward)."""
        w = float(np.clip(width, 0.0, self.settings.open_width))
        data.qpos[self.qpos_adr] = 0.5 * w
        data.qvel[self.dof_adr] = 0.0
        self.command(data, w)

    def is_holding(self, data: mujoco.MjData, min_width: float | None = None) -> bool:
        """Heuristic of a real gripper: closing (setpoint below the width) and stopped wider
        than ``min_width`` (default ``holding_min_width``), i.e. something is between the pads."""
        lo = self.settings.holding_min_width if min_width is None else min_width
        w = self.width(data)
        return self.setpoint(data) < w - 1e-4 and w > lo
