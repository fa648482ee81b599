"""The simulated workcell, assembled with ``mujoco.MjSpec``: the ceiling-mounted UR5 with its
joint servos, the gripper, the table and electronics box, the RGB-D camera, lights, and any
bodies a scene adds (free-joint blocks).

Physics options come from :class:`SimSettings` (elliptic cones, impratio, noslip: grasps that
hold by friction).  Collision filtering keeps the contact count low so that stepping is fast:

- the arm links (and the housing, the flange's ``tool0_collision``) have contype
  :data:`ARM_CONTYPE` and conaffinity :data:`ENV_BIT`: they never collide with each other, only
  with the table, the box, the floor, the fingers and the blocks;
- everything else (workcell, fingers and pads, blocks) uses :data:`ENV_BIT` for both.

The arm's joints are the first six dofs (qpos[0:6] in :data:`qpcastle.model.JOINT_NAMES` order),
the two finger joints the next two; scene bodies follow.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from ..model.mjcf import ARM_LINKS, build_arm_spec, collision_geom_name, quat_wxyz
from ..model.robot import JOINT_NAMES, RobotModel
from .gripper import Gripper, add_gripper
from .settings import SimSettings

__all__ = [
    "ARM_CONTYPE",
    "ENV_BIT",
    "ARM_ACTUATORS",
    "World",
    "WorldState",
    "add_box_block",
    "build_world_spec",
]

#: Collision bits: arm geoms have contype ARM_CONTYPE and conaffinity ENV_BIT, all others ENV_BIT.
ENV_BIT = 1
ARM_CONTYPE = 2
#: Names of the arm's joint servos (same order as the joints).
ARM_ACTUATORS = tuple(f"{j.removesuffix('_joint')}_servo" for j in JOINT_NAMES)

_GRAVCOMP_BODIES = (*ARM_LINKS, "tcp")
_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}


def add_box_block(
    spec: mujoco.MjSpec,
    name: str,
    size: Sequence[float],
    pos: Sequence[float],
    quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    mass: float = 0.02,
    rgba: Sequence[float] = (0.8, 0.2, 0.2, 1.0),
    friction: float = 1.0,
) -> mujoco.MjsBody:
    """Add a dynamic box body ``name`` with a free joint ``<name>_free``.

    Args:
        size: full extents (x, y, z) in m; pos: centre (m, world); quat: orientation (w, x, y, z).
        mass: kg; friction: sliding coefficient (MuJoCo uses the larger of a pair's).
    """
    ext = np.asarray(size, dtype=float)
    if ext.shape != (3,) or np.any(ext <= 0):
        raise ValueError(f"block '{name}': size must be three positive extents, got {size}")
    if mass <= 0:
        raise ValueError(f"block '{name}': mass must be positive, got {mass}")
    body = spec.worldbody.add_body(name=name, pos=list(pos), quat=list(quat))
    body.add_freejoint(name=f"{name}_free")
    body.add_geom(
        name=f"{name}_geom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(0.5 * ext),
        mass=mass,
        friction=[friction, 0.005, 0.0001],
        contype=ENV_BIT,
        conaffinity=ENV_BIT,
        rgba=list(rgba),
    )
    return body


def build_world_spec(
    robot: RobotModel,
    settings: SimSettings,
    add_bodies: Callable[[mujoco.MjSpec], None] | None = None,
) -> mujoco.MjSpec:
    """The workcell spec: arm (servos, gravity compensation, collision filter), gripper, camera,
    lights, physics options, then ``add_bodies(spec)`` if given.  Uncompiled."""
    spec = build_arm_spec(robot)
    spec.modelname = "qpcastle_world"
    # The URDF asks its importer to drop visual geoms; the world keeps the blocks' render meshes.
    spec.compiler.discardvisual = False
    opt = spec.option
    opt.timestep = settings.timestep
    opt.integrator = _INTEGRATORS[settings.integrator]
    opt.cone = _CONES[settings.cone]
    opt.impratio = settings.impratio
    opt.noslip_iterations = settings.noslip_iterations
    opt.iterations = settings.solver_iterations
    if settings.sleep:
        opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)

    arm = settings.arm
    for link in ARM_LINKS:
        geom = spec.geom(collision_geom_name(link))
        geom.contype = ARM_CONTYPE
        geom.conaffinity = ENV_BIT
    if arm.gravcomp:
        for name in _GRAVCOMP_BODIES:
            spec.body(name).gravcomp = 1.0
    for i, jname in enumerate(JOINT_NAMES):
        joint = spec.joint(jname)
        joint.armature = arm.armature[i]
        joint.damping = [arm.damping[i], 0.0, 0.0]
        lim = arm.torque_limit[i]
        # Gravity compensation counts as actuator torque and the total is clamped to the limit.
        joint.actgravcomp = arm.gravcomp
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrcrange = [-lim, lim]
        kp, kv = arm.kp[i], arm.kv[i]
        spec.add_actuator(
            name=ARM_ACTUATORS[i],
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            target=jname,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[kp] + [0.0] * 9,
            biasprm=[0.0, -kp, -kv] + [0.0] * 7,
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-lim, lim],
        )

    for name in ("table", "box", "floor"):
        geom = spec.geom(name)
        geom.contype = ENV_BIT
        geom.conaffinity = ENV_BIT
    add_gripper(spec, robot, settings.gripper, ENV_BIT, ENV_BIT, gravcomp=arm.gravcomp)

    cam = settings.camera
    spec.worldbody.add_camera(
        name=cam.name,
        pos=list(cam.position),
        quat=quat_wxyz(cam.R_world_camera_gl),
        fovy=float(np.degrees(cam.fovy)),
        resolution=[cam.width, cam.height],
    )
    wrist = settings.wrist_camera
    if wrist.enabled:
        # MuJoCo's camera looks along its -z with y up: -z on the flange's z, x on its x
        spec.body("tool0").add_camera(
            name=wrist.name,
            pos=list(wrist.position),
            quat=[0.0, 1.0, 0.0, 0.0],
            fovy=float(np.degrees(wrist.fovy)),
            resolution=[wrist.width, wrist.height],
        )
    vis = spec.visual
    vis.global_.offwidth = max(cam.width, wrist.width, 640)
    vis.global_.offheight = max(cam.height, wrist.height, 480)
    vis.quality.shadowsize = 1024  # facts.md 6: 4096 costs 3-5x the render time on the CPU
    vis.quality.offsamples = 0
    spec.worldbody.add_light(
        name="ceiling",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.5, 0.4, 3.0],
        dir=[0.2, 0.1, -1.0],
        diffuse=[0.7, 0.7, 0.7],
        specular=[0.1, 0.1, 0.1],
        castshadow=True,
    )
    spec.worldbody.add_light(
        name="fill",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[-1.0, 0.4, 2.0],
        dir=[1.0, 0.0, -0.6],
        diffuse=[0.3, 0.3, 0.3],
        specular=[0.0, 0.0, 0.0],
        castshadow=False,
    )
    if add_bodies is not None:
        add_bodies(spec)
    return spec


@dataclass(frozen=True)
class WorldState:
    """A snapshot of the simulation (mjSTATE_INTEGRATION: time, qpos, qvel, act, ctrl,
    warm start...), restorable bit for bit."""

    values: np.ndarray


class World:
    """The compiled workcell: ``model`` (constant) and ``data`` (the simulation state).

    Args:
        robot: the Pinocchio model (URDF, workcell).
        settings: physics and devices.
        add_bodies: a hook that adds scene bodies (free-joint blocks) to the spec before it is
            compiled, e.g. ``lambda spec: add_box_block(spec, "b0", ...)``.
        q0: initial arm configuration (rad); default a configuration with the gripper pointing
            down above the table centre.
    """

    #: Default start: tcp pointing down at (0.50, 0.60, 1.12), elbow up, clear of the box.
    Q_HOME = np.array([-2.023, -0.212, -2.173, 0.814, 1.5708, 0.452])

    def __init__(
        self,
        robot: RobotModel,
        settings: SimSettings | None = None,
        add_bodies: Callable[[mujoco.MjSpec], None] | None = None,
        q0: np.ndarray | None = None,
    ):
        self.robot = robot
        self.settings = settings if settings is not None else SimSettings()
        self.spec = build_world_spec(robot, self.settings, add_bodies)
        self.model = self.spec.compile()
        m = self.model
        cam = self.settings.camera
        m.vis.map.znear = cam.near / m.stat.extent  # znear and zfar are relative to the extent
        m.vis.map.zfar = cam.far / m.stat.extent
        self.data = mujoco.MjData(m)

        jnt = mujoco.mjtObj.mjOBJ_JOINT
        self.arm_joint_ids = np.array([mujoco.mj_name2id(m, jnt, n) for n in JOINT_NAMES])
        self.arm_qpos_adr = m.jnt_qposadr[self.arm_joint_ids].copy()
        self.arm_dof_adr = m.jnt_dofadr[self.arm_joint_ids].copy()
        if not (np.array_equal(self.arm_qpos_adr, np.arange(6))):
            raise RuntimeError("the arm joints must be the first six qpos entries")
        act = mujoco.mjtObj.mjOBJ_ACTUATOR
        self.arm_actuator_ids = np.array([mujoco.mj_name2id(m, act, n) for n in ARM_ACTUATORS])
        self.tcp_site_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
        self.camera_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, cam.name)
        self.torque_limit = np.array(self.settings.arm.torque_limit, dtype=float)
        self.gripper = Gripper(m, self.settings.gripper)

        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state_size = mujoco.mj_stateSize(m, self._state_spec)
        self.set_arm_qpos(self.Q_HOME if q0 is None else q0)
        self.gripper.set_width(self.data, self.settings.gripper.open_width)
        mujoco.mj_forward(m, self.data)

    # -- the arm ---------------------------------------------------------------------------
    def arm_qpos(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """Arm joint positions (6,) (rad), what the joint encoders report."""
        d = self.data if data is None else data
        return d.qpos[self.arm_qpos_adr].copy()

    def arm_qvel(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """Arm joint velocities (6,) (rad/s)."""
        d = self.data if data is None else data
        return d.qvel[self.arm_dof_adr].copy()

    def arm_torque(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """Total joint torque of the servos (6,) (N·m), gravity compensation included."""
        d = self.data if data is None else data
        return d.qfrc_actuator[self.arm_dof_adr].copy()

    def hold_arm(self, q: np.ndarray) -> None:
        """Servo the arm to q (rad) with no feed-forward (ctrl = q)."""
        self.data.ctrl[self.arm_actuator_ids] = np.asarray(q, dtype=float)

    def set_arm_qpos(self, q: np.ndarray) -> None:
        """Place the arm at q (rad) at rest, hold it there, and run mj_forward."""
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q: expected 6 finite joint angles, got {q}")
        self.data.qpos[self.arm_qpos_adr] = q
        self.data.qvel[self.arm_dof_adr] = 0.0
        self.hold_arm(q)
        mujoco.mj_forward(self.model, self.data)

    def tcp_position(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """World position (3,) of the tcp site (m) as of the last kinematics pass."""
        d = self.data if data is None else data
        return d.site_xpos[self.tcp_site_id].copy()

    def tcp_rotation(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """World orientation (3, 3) of the tcp site as of the last kinematics pass."""
        d = self.data if data is None else data
        return d.site_xmat[self.tcp_site_id].reshape(3, 3).copy()

    # -- time --------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return float(self.data.time)

    def step(self, n: int = 1) -> None:
        """Advance the physics by n timesteps with the current controls."""
        if n > 0:
            mujoco.mj_step(self.model, self.data, nstep=int(n))

    def forward(self) -> None:
        """Recompute positions, contacts and forces of the current state (no time step)."""
        mujoco.mj_forward(self.model, self.data)

    def state(self) -> WorldState:
        """Snapshot of the full integration state."""
        values = np.empty(self._state_size)
        mujoco.mj_getState(self.model, self.data, values, self._state_spec)
        return WorldState(values)

    def restore(self, state: WorldState) -> None:
        """Restore a :meth:`state` snapshot (and run mj_forward)."""
        if state.values.shape != (self._state_size,):
            raise ValueError("state snapshot from a different model")
        mujoco.mj_setState(self.model, self.data, state.values, self._state_spec)
        mujoco.mj_forward(self.model, self.data)

    # -- bodies ------------------------------------------------------------------------------
    def body_id(self, name: str) -> int:
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise KeyError(f"no body '{name}'")
        return bid

    def free_bodies(self) -> tuple[str, ...]:
        """Names of the bodies with a free joint (the scene's blocks), in model order."""
        m = self.model
        ids = np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
        return tuple(m.body(int(m.jnt_bodyid[j])).name for j in ids)
