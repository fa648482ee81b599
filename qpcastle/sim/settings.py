"""Simulation settings (``config/sim.yaml``): physics options, the arm's joint servos, the
gripper and the RGB-D camera.  Units: SI (m, kg, s, N, N·m, rad).

Contact settings follow facts.md section 6: elliptic friction cones with impratio 10 and a few
noslip iterations keep friction grasps from creeping; the pads use condim 6 (sliding, torsional
and rolling friction) with a sliding coefficient of 1.2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import pinocchio as pin
from pydantic import Field, model_validator

from ..model.config_io import StrictModel, load_yaml_model

__all__ = [
    "ArmServoSettings",
    "GripperSettings",
    "CameraSettings",
    "ProtectiveStopSettings",
    "SimSettings",
    "load_sim_settings",
    "DEFAULT_SIM_CONFIG",
]

DEFAULT_SIM_CONFIG = "config/sim.yaml"

#: Largest stable per-step contact velocity gain d b h of the pads (about 1.9 measured).
_MAX_CONTACT_GAIN = 1.5
_PAD_DMAX = 0.95  # MuJoCo's default solimp dmax

Vec3 = tuple[float, float, float]
Vec6 = tuple[float, float, float, float, float, float]


def _positive(name: str, values: tuple[float, ...], allow_zero: bool = False) -> None:
    arr = np.asarray(values, dtype=float)
    ok = np.all(np.isfinite(arr)) and (np.all(arr >= 0) if allow_zero else np.all(arr > 0))
    if not ok:
        raise ValueError(f"{name}: expected {'non-negative' if allow_zero else 'positive'} values")


class ArmServoSettings(StrictModel):
    """Joint servos of the UR5, one per joint, in :data:`qpcastle.model.JOINT_NAMES` order.

    Each joint is driven by a PD servo with torque feed-forward,

        tau = kp (q_ref - q) + kv (qd_ref - qd) + tau_ff,    |tau + tau_gravity| <= torque_limit,

    written as one MuJoCo affine actuator (gain kp, bias -kp q - kv qd; the executor sends
    ctrl = q_ref + (kv qd_ref + tau_ff) / kp).  Gravity is compensated on the arm and gripper
    bodies (``gravcomp``), routed through the actuators so that the joint's total torque stays
    within ``torque_limit`` (the UR5's 150 N·m / 28 N·m).  ``feedforward`` picks tau_ff:
    ``inverse_dynamics`` (M(q_ref) qdd_ref + c(q_ref, qd_ref) of the controller's nominal model:
    arm + gripper, no payload), ``velocity`` (tau_ff = 0, kv qd_ref only) or ``none``
    (qd_ref = 0 too: a pure position servo).  ``armature`` is the reflected rotor inertia
    (kg·m²), ``damping`` the viscous joint friction (N·m·s/rad).
    """

    kp: Vec6 = (20000.0, 20000.0, 12000.0, 4000.0, 4000.0, 2000.0)
    kv: Vec6 = (400.0, 400.0, 240.0, 80.0, 80.0, 40.0)
    torque_limit: Vec6 = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
    armature: Vec6 = (0.1, 0.1, 0.1, 0.05, 0.05, 0.05)
    damping: Vec6 = (0.0,) * 6
    gravcomp: bool = True
    feedforward: Literal["inverse_dynamics", "velocity", "none"] = "inverse_dynamics"

    @model_validator(mode="after")
    def _check(self) -> ArmServoSettings:
        _positive("kp", self.kp)
        _positive("kv", self.kv, allow_zero=True)
        _positive("torque_limit", self.torque_limit)
        _positive("armature", self.armature, allow_zero=True)
        _positive("damping", self.damping, allow_zero=True)
        return self


class GripperSettings(StrictModel):
    """The parallel two-finger gripper (see :mod:`qpcastle.sim.gripper`).

    Two fingers slide along the tcp x axis, coupled to move symmetrically; one force-limited
    position servo drives the opening (the width w between the pad faces):
    F = kp (w_ref - w) - kv w', |F| <= max_force, F being the squeeze force of each pad.
    The setpoint w_ref moves toward the commanded width at ``speed`` (m/s).
    """

    open_width: float = Field(0.090, ge=0.085, le=0.12, description="fully open (m)")
    max_force: float = Field(15.0, gt=0, le=100.0, description="grip force per pad (N)")
    kp: float = Field(2000.0, gt=0, description="servo stiffness (N/m)")
    kv: float = Field(40.0, ge=0, description="servo damping (N·s/m)")
    speed: float = Field(0.15, gt=0, description="finger closing/opening speed, w' (m/s)")
    finger_mass: float = Field(0.05, gt=0, description="each finger with its pad (kg)")
    armature: float = Field(0.05, ge=0, description="reflected drive inertia per finger (kg)")
    pad_size: Vec3 = Field(
        (0.004, 0.022, 0.024), description="pad extents: thickness (x), width (y), height (z) (m)"
    )
    pad_friction: Vec3 = Field(
        (1.2, 0.005, 0.0001), description="sliding (-), torsional (m), rolling (m) friction"
    )
    pad_condim: Literal[1, 3, 4, 6] = 6
    pad_solref: tuple[float, float] = Field(
        (-122500.0, -700.0),
        description="MuJoCo solref of the pad contacts: (timeconst s, dampratio) or, negative, "
        "(-stiffness 1/s^2, -damping 1/s)",
    )
    finger_thickness: float = Field(0.008, gt=0, description="finger bar along x (m)")
    width_tol: float = Field(
        1e-4, gt=0, description="move_gripper stops when the width changes less (m) ..."
    )
    settle_window_s: float = Field(0.05, gt=0, description="... over this window (s)")
    holding_min_width: float = Field(
        0.003, ge=0, description="is_holding: a closed gripper wider than this holds something (m)"
    )

    @model_validator(mode="after")
    def _check(self) -> GripperSettings:
        _positive("pad_size", self.pad_size)
        _positive("pad_friction", self.pad_friction)
        a, b = self.pad_solref
        if not ((a > 0 and b > 0) or (a < 0 and b < 0)):
            raise ValueError("pad_solref: both positive (timeconst, dampratio) or both negative")
        return self


class CameraSettings(StrictModel):
    """The RGB-D camera (the seed's ZED2 left lens), pinhole with square pixels.

    ``position`` (m, world); the optical axis points along world +x turned by ``yaw`` about z and
    pitched ``pitch`` (rad) down.  ``hfov`` is the horizontal field of view (rad); the vertical
    one follows from the aspect ratio, fy = fx = (width / 2) / tan(hfov / 2).
    """

    name: str = "rgbd"
    position: Vec3 = (-0.40, 0.475, 1.45)
    yaw: float = 0.0
    pitch: float = Field(0.5235987755982988, ge=-np.pi / 2, le=np.pi / 2)
    width: int = Field(1280, ge=16, le=4096)
    height: int = Field(720, ge=16, le=4096)
    hfov: float = Field(1.7633, gt=0, lt=np.pi)
    near: float = Field(0.02, gt=0)
    far: float = Field(10.0, gt=0)
    rate_hz: float = Field(15.0, gt=0)

    @model_validator(mode="after")
    def _check(self) -> CameraSettings:
        if self.far <= self.near:
            raise ValueError("far must exceed near")
        return self

    @property
    def fovy(self) -> float:
        """Vertical field of view (rad)."""
        return 2.0 * float(np.arctan(np.tan(0.5 * self.hfov) * self.height / self.width))

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix in pixels (OpenCV convention: x right, y down, z forward;
        pixel centres on integers, so the principal point is at ((W-1)/2, (H-1)/2) as in
        MuJoCo's projection)."""
        f = 0.5 * self.width / np.tan(0.5 * self.hfov)
        cx, cy = 0.5 * (self.width - 1), 0.5 * (self.height - 1)
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0, 0, 1.0]])

    @property
    def R_world_camera_gl(self) -> np.ndarray:
        """(3, 3) orientation of the MuJoCo / OpenGL camera frame (x right, y up, looking along
        -z) in the world."""
        cy, sy = np.cos(self.yaw), np.sin(self.yaw)
        cp, sp = np.cos(self.pitch), np.sin(self.pitch)
        forward = np.array([cp * cy, cp * sy, -sp])
        up = np.array([sp * cy, sp * sy, cp])
        right = np.cross(forward, up)
        return np.column_stack([right, up, -forward])

    @property
    def T_world_camera(self) -> pin.SE3:
        """Pose of the optical frame (OpenCV convention: x right, y down, z forward) in the
        world."""
        R = self.R_world_camera_gl @ np.diag([1.0, -1.0, -1.0])
        return pin.SE3(R, np.array(self.position, dtype=float))


class WristCameraSettings(StrictModel):
    """A small RGB-D camera on the gripper housing, for a second, close look at one block.

    ``position`` (m) in the flange frame ``tool0``; the optical axis is the flange's z (along
    the fingers: straight down when the gripper points down), image x along the flange's x
    (the fingers' axis).  It sits beside the housing (0.13 x 0.06 x 0.09 m below the flange),
    so the fingers lie off its axis; the self-filter removes what of them it sees.
    """

    name: str = "wrist"
    enabled: bool = True
    position: Vec3 = (0.0, 0.045, 0.08)
    width: int = Field(640, ge=16, le=4096)
    height: int = Field(480, ge=16, le=4096)
    hfov: float = Field(1.2, gt=0, lt=np.pi, description="horizontal field of view (rad)")
    min_range: float = Field(
        0.07, ge=0, description="nearer: no depth (m; a short-range stereo camera's)"
    )
    max_range: float = Field(1.0, gt=0, description="farther: no depth (m)")

    @property
    def fovy(self) -> float:
        """Vertical field of view (rad)."""
        return 2.0 * float(np.arctan(np.tan(0.5 * self.hfov) * self.height / self.width))


class ProtectiveStopSettings(StrictModel):
    """The controller's protective stop (a UR's): it halts a motion where the arm is, backs off
    a little and holds, as soon as the arm or the gripper is pushed off what it was commanded
    to do.

    - ``tcp_err_mm``: the tcp, by the encoders' joint positions, is this far (mm) from the
      trajectory's (the arm is held back by something it ran into; free moves lag by 0.3 mm
      at most).  A block pressed by a pad yields into the table (MuJoCo's contacts are soft
      in proportion to the light block's mass): a pad flat on an X1-Y2-Z2 lags 1.5 mm while
      it presses the block 6 mm into the table.  ``contact_tcp_err_mm`` holds in contact
      moves (a tip-over push, which lags by up to 4.5 mm, and its lift);
    - ``finger_push_mm``: the pads are pushed this far (mm) wider than both their narrowest
      in the motion and the gripper's setpoint, or narrower than both their widest and the
      setpoint (a finger landed on something: the pads follow their setpoint, from below
      when they open and from above when they close).  A pad that grazes a block's edge on
      the way down, and slides down beside it, is pushed about 3 mm; one landed on a block's
      top is pushed until the finger's travel ends (about 17 mm), so the threshold lies
      between a graze, which is harmless, and a landing, which presses the block.

    0 turns a check off.  Stopped, the servos go back, in ``release_s``, to where the
    encoders read the arm ``back_s`` before, and hold there (a UR backs off after a
    protective stop to relieve the pressure).  Held where it stopped, a pad pressed on a
    block's edge shot it 0.16 m away; backed off at once, a block pressed into the table
    jumped 15 mm.
    """

    tcp_err_mm: float = Field(1.5, ge=0, description="tcp tracking error that stops (mm)")
    contact_tcp_err_mm: float = Field(10.0, ge=0, description="... in a contact move (a push; mm)")
    back_s: float = Field(0.05, ge=0, description="stopped, back to the arm's q this long ago (s)")
    release_s: float = Field(0.15, gt=0, description="... in this long (s)")
    finger_push_mm: float = Field(
        6.0, ge=0, description="fingers pushed off their setpoint that stops (mm)"
    )


class SimSettings(StrictModel):
    """Physics options and the devices of the simulated workcell."""

    timestep: float = Field(0.002, gt=0, le=0.01, description="physics step (s)")
    integrator: Literal["euler", "implicit", "implicitfast", "rk4"] = "implicitfast"
    cone: Literal["pyramidal", "elliptic"] = "elliptic"
    impratio: float = Field(10.0, ge=1.0)
    noslip_iterations: int = Field(3, ge=0)
    solver_iterations: int = Field(50, ge=1)
    control_rate_hz: float = Field(500.0, gt=0, description="rate the executor streams at (Hz)")
    sleep: bool = Field(
        False,
        description="MuJoCo island sleeping: bodies at rest stop being simulated until touched "
        "(about 2x faster with 10 resting blocks); off by default",
    )
    arm: ArmServoSettings = ArmServoSettings()
    gripper: GripperSettings = GripperSettings()
    camera: CameraSettings = CameraSettings()
    wrist_camera: WristCameraSettings = WristCameraSettings()
    protective_stop: ProtectiveStopSettings = ProtectiveStopSettings()

    @model_validator(mode="after")
    def _pad_damping_stable(self) -> SimSettings:
        # Direct damping b of the pad contacts: the discrete update of the contact velocity is
        # v <- (1 - d b h) v (h the timestep, d <= 0.95 the impedance), unstable near d b h = 2.
        a, b = self.gripper.pad_solref
        if b < 0 and -b * self.timestep * _PAD_DMAX > _MAX_CONTACT_GAIN:
            raise ValueError(
                f"gripper.pad_solref damping {-b} 1/s is unstable with timestep {self.timestep} s "
                f"(needs damping * timestep <= {_MAX_CONTACT_GAIN / _PAD_DMAX:.2f})"
            )
        return self

    @model_validator(mode="after")
    def _control_period(self) -> SimSettings:
        ratio = 1.0 / (self.control_rate_hz * self.timestep)
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(
                "the control period 1/control_rate_hz must be a whole number of timesteps"
            )
        return self

    @property
    def steps_per_control(self) -> int:
        """Physics steps per control period."""
        return round(1.0 / (self.control_rate_hz * self.timestep))


def load_sim_settings(path: str | Path = DEFAULT_SIM_CONFIG) -> SimSettings:
    """Load ``config/sim.yaml`` (errors name the file and the field: :class:`ConfigError`)."""
    return load_yaml_model(path, SimSettings)
