"""The UR5 as a Pinocchio model: forward kinematics, Jacobians, wrist centre, singularity measures.

The URDF in ``assets/urdf/`` is the one source of the kinematics.  The model is placed in the
world by the workcell mount, so every pose here is ``T_world_<frame>`` (world: table corner, z up).

Frames of interest:
- ``tcp``: tool centre point between the finger pads; z is the approach axis, x the closing axis.
- ``tool0``: the flange (DH end frame);
- ``base``: the DH base frame (base_link turned by pi about z).
- wrist centre: origin of ``wrist_3_link``, the intersection of the wrist-2 and wrist-3 axes
  (DH frame 5 origin).

Singularities.  For the UR5 geometric Jacobian (any reference point, any world-aligned frame)

    det J = s3 s5 a2 a3 (a2 c2 + a3 c23 + d5 s234)

with the DH parameters of :mod:`qpcastle.model.dh`.  The factors are the elbow (s3 = sin q3 = 0:
arm stretched or folded), wrist (s5 = sin q5 = 0: wrist-1 and wrist-3 axes parallel) and shoulder
(a2 c2 + a3 c23 + d5 s234 = 0: the wrist centre in the plane of the joint-1 and joint-2 axes,
i.e. at the smallest possible distance, d4, from the joint-1 axis) singularities.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin
from pydantic import Field

from . import dh
from .config_io import StrictModel, load_yaml_model, resolve_path
from .workcell import Workcell, load_workcell

__all__ = [
    "RobotSettings",
    "JointLimits",
    "SingularityMeasures",
    "RobotModel",
    "load_robot_settings",
    "DEFAULT_URDF",
    "DEFAULT_ROBOT_CONFIG",
    "JOINT_NAMES",
    "ARM_LINKS",
]

DEFAULT_URDF = "assets/urdf/ur5.urdf"
DEFAULT_ROBOT_CONFIG = "config/robot.yaml"
JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)

#: The arm's links from the base outwards (each carries a collision geom in the URDF).
ARM_LINKS = (
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    "tool0",
)

Vec6 = tuple[float, float, float, float, float, float]


class RobotSettings(StrictModel):
    """Robot settings from ``config/robot.yaml``; position and speed limits come from the URDF."""

    urdf: str = DEFAULT_URDF
    tcp_frame: str = "tcp"
    acceleration_limit: Vec6 = (18.0,) * 6
    jerk_limit: Vec6 = (400.0,) * 6
    control_rate_hz: float = Field(500.0, gt=0)

    def model_post_init(self, __context) -> None:
        if min(self.acceleration_limit) <= 0 or min(self.jerk_limit) <= 0:
            raise ValueError("acceleration_limit and jerk_limit must be positive")


def load_robot_settings(path: str | Path = DEFAULT_ROBOT_CONFIG) -> RobotSettings:
    return load_yaml_model(path, RobotSettings)


@dataclass(frozen=True)
class JointLimits:
    """Joint limits, each of shape (6,): position (rad), velocity (rad/s), effort (N m)."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    @property
    def mid(self) -> np.ndarray:
        return 0.5 * (self.lower + self.upper)


@dataclass(frozen=True)
class SingularityMeasures:
    """The three factors of det J at one configuration.

    elbow: sin q3 (-); wrist: sin q5 (-); shoulder: a2 c2 + a3 c23 + d5 s234 (m), the signed
    radial distance of the wrist centre from the joint-1/joint-2 plane; det: det J.
    """

    elbow: float
    wrist: float
    shoulder: float

    @property
    def det(self) -> float:
        return self.elbow * self.wrist * dh.A[1] * dh.A[2] * self.shoulder


class RobotModel:
    """Pinocchio model of the UR5 placed in the workcell.

    The model is constant; ``data`` holds scratch buffers.  Methods are not thread-safe
    (they share ``data``); make one RobotModel per thread.
    """

    def __init__(
        self,
        urdf: str | Path = DEFAULT_URDF,
        workcell: Workcell | None = None,
        tcp_frame: str = "tcp",
    ):
        self.urdf_path = resolve_path(urdf)
        if not self.urdf_path.is_file():
            raise FileNotFoundError(f"{urdf}: URDF file not found")
        self.workcell = workcell if workcell is not None else load_workcell()
        model = pin.buildModelFromUrdf(str(self.urdf_path))
        names = tuple(model.names[1:])
        if names != JOINT_NAMES:
            raise ValueError(f"{self.urdf_path}: joints {names}, expected {JOINT_NAMES}")
        # Place the arm at the ceiling mount: move the root joint and the frames on the universe.
        T_world_base = self.workcell.T_world_base
        model.jointPlacements[1] = T_world_base * model.jointPlacements[1]
        for i in range(1, len(model.frames)):
            frame = model.frames[i]  # a copy: write it back
            if frame.parentJoint == 0:
                frame.placement = T_world_base * frame.placement
                model.frames[i] = frame
        self.model = model
        self.data = model.createData()
        if not model.existFrame(tcp_frame):
            raise ValueError(f"{self.urdf_path}: no frame '{tcp_frame}'")
        self.tcp_frame = tcp_frame
        self.tcp_id = model.getFrameId(tcp_frame)
        self.wrist_centre_joint = model.getJointId("wrist_3_joint")
        self.nq = model.nq
        self.limits = JointLimits(
            lower=model.lowerPositionLimit.copy(),
            upper=model.upperPositionLimit.copy(),
            velocity=model.velocityLimit.copy(),
            effort=model.effortLimit.copy(),
        )

    # -- frames --------------------------------------------------------------------------
    @cached_property
    def T_world_base(self) -> pin.SE3:
        """Pose of base_link in the world."""
        return self.workcell.T_world_base

    @cached_property
    def T_world_dhbase(self) -> pin.SE3:
        """Pose of the DH base frame ``base`` in the world."""
        return self.frame_placement_fixed("base")

    @cached_property
    def T_tool0_tcp(self) -> pin.SE3:
        """Pose of the tcp in the flange frame (constant)."""
        f0 = self.model.frames[self.model.getFrameId("tool0")]
        f1 = self.model.frames[self.tcp_id]
        if f0.parentJoint != f1.parentJoint:
            raise ValueError("tcp and tool0 must hang on the same joint")
        return f0.placement.inverse() * f1.placement

    @cached_property
    def shoulder_axis(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis of joint 1 in the world: (point, unit direction)."""
        T = self.T_world_base
        return T.translation.copy(), T.rotation[:, 2].copy()

    def frame_placement_fixed(self, name: str) -> pin.SE3:
        """World pose of a frame fixed to the universe (no joint between them)."""
        f = self.model.frames[self.model.getFrameId(name)]
        if f.parentJoint != 0:
            raise ValueError(f"frame '{name}' moves with the joints")
        return f.placement

    # -- kinematics ----------------------------------------------------------------------
    def fk(self, q: np.ndarray, frame: str | None = None) -> pin.SE3:
        """World pose ``T_world_frame`` of ``frame`` (default: the tcp) at configuration q (rad)."""
        fid = self.tcp_id if frame is None else self.model.getFrameId(frame)
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return pin.updateFramePlacement(self.model, self.data, fid).copy()

    def jacobian(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """Geometric Jacobian (6, 6) of ``frame`` (default tcp): rows [v; w] at the frame origin,
        in world-aligned axes (pin.LOCAL_WORLD_ALIGNED)."""
        fid = self.tcp_id if frame is None else self.model.getFrameId(frame)
        return pin.computeFrameJacobian(
            self.model, self.data, np.asarray(q, dtype=float), fid, pin.LOCAL_WORLD_ALIGNED
        )

    def fk_and_jacobian(self, q: np.ndarray) -> tuple[pin.SE3, np.ndarray]:
        """tcp pose and tcp Jacobian (world-aligned) from one kinematics pass (hot loops)."""
        J = pin.computeFrameJacobian(
            self.model, self.data, np.asarray(q, dtype=float), self.tcp_id, pin.LOCAL_WORLD_ALIGNED
        )
        # computeFrameJacobian runs forwardKinematics; the frame placement is then up to date.
        return pin.updateFramePlacement(self.model, self.data, self.tcp_id).copy(), J

    def wrist_centre(self, q: np.ndarray) -> np.ndarray:
        """World position (3,) of the wrist centre (wrist-2 and wrist-3 axes' intersection)."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMi[self.wrist_centre_joint].translation.copy()

    def wrist_centre_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Translational Jacobian (3, 6) of the wrist centre, world axes."""
        pin.computeJointJacobians(self.model, self.data, np.asarray(q, dtype=float))
        J = pin.getJointJacobian(
            self.model, self.data, self.wrist_centre_joint, pin.LOCAL_WORLD_ALIGNED
        )
        return J[:3].copy()

    def shoulder_distance(self, q: np.ndarray) -> float:
        """Distance (m) of the wrist centre from the joint-1 axis (at least d4 = 0.10915 m)."""
        return float(self.distance_to_shoulder_axis(self.wrist_centre(q)))

    def distance_to_shoulder_axis(self, p_world: np.ndarray) -> np.ndarray:
        """Distance (m) of world point(s) (..., 3) from the joint-1 axis."""
        o, u = self.shoulder_axis
        r = np.asarray(p_world, dtype=float) - o
        return np.linalg.norm(r - (r @ u)[..., None] * u, axis=-1)

    def singularity_measures(self, q: np.ndarray) -> SingularityMeasures:
        """The elbow, wrist and shoulder factors of det J (see the module docstring)."""
        q = np.asarray(q, dtype=float)
        a2, a3, d5 = dh.A[1], dh.A[2], dh.D[4]
        shoulder = a2 * np.cos(q[1]) + a3 * np.cos(q[1] + q[2]) + d5 * np.sin(q[1] + q[2] + q[3])
        return SingularityMeasures(
            elbow=float(np.sin(q[2])), wrist=float(np.sin(q[4])), shoulder=float(shoulder)
        )

    # -- configurations ------------------------------------------------------------------
    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.limits.lower - tol) and np.all(q <= self.limits.upper + tol))

    def random_configurations(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n, 6) configurations uniform within the joint limits."""
        return rng.uniform(self.limits.lower, self.limits.upper, size=(n, self.nq))
