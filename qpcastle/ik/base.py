"""One interface for every IK solver: a global ``solve`` and a ``step`` for path tracking.

Targets are tcp poses in the world frame (``T_world_tcp``: a ``pin.SE3`` or a (4, 4) array).
Configurations are (6,) arrays in radians, ordered as :data:`qpcastle.model.JOINT_NAMES`.

Errors are measured the same way for every solver (:func:`pose_error`):
- position error: |p_target - p_tcp| (m);
- orientation error: the angle (rad) of R_tcp^T R_target.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..model.robot import RobotModel

__all__ = [
    "IKResult",
    "IKSolver",
    "as_target",
    "as_configuration",
    "pose_error",
]

_EYE3 = np.eye(3)
_ORTHO_TOL = 1e-6


@dataclass(frozen=True)
class IKResult:
    """Outcome of one IK query.

    q: (6,) configuration (rad); for a failed query, the best configuration reached.
    success: the pose is reproduced within the solver's tolerance.
    iterations: solver iterations (0 for closed form).
    pos_err: residual position error (m); rot_err: residual orientation error (rad).
    """

    q: np.ndarray
    success: bool
    iterations: int
    pos_err: float
    rot_err: float


def as_target(T: pin.SE3 | np.ndarray) -> pin.SE3:
    """Validate a target pose and return it as ``pin.SE3``.

    Raises:
        ValueError: wrong shape, non-finite entries, a non-orthonormal or reflected rotation,
            or a homogeneous matrix whose last row is not [0, 0, 0, 1].
    """
    if isinstance(T, pin.SE3):  # its last row is [0, 0, 0, 1] by construction
        R, p = T.rotation, T.translation
        if not (np.isfinite(R).all() and np.isfinite(p).all()):
            raise ValueError("target pose: contains NaN or infinite entries")
    else:
        M = np.asarray(T, dtype=float)
        if M.shape != (4, 4):
            raise ValueError(
                f"target pose: expected a (4, 4) matrix or pin.SE3, got shape {M.shape}"
            )
        if not np.all(np.isfinite(M)):
            raise ValueError("target pose: contains NaN or infinite entries")
        if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=_ORTHO_TOL):
            raise ValueError(f"target pose: last row must be [0, 0, 0, 1], got {M[3]}")
        R, p = M[:3, :3], M[:3, 3]
    ortho = np.abs(R.T @ R - _EYE3).max()
    if ortho > _ORTHO_TOL:
        raise ValueError(f"target pose: rotation is not orthonormal (|R^T R - I| = {ortho:.2e})")
    if np.linalg.det(R) < 0:
        raise ValueError("target pose: rotation is a reflection (det R < 0)")
    return pin.SE3(R.copy(), p.copy())


def as_configuration(q: np.ndarray, robot: RobotModel, name: str = "q") -> np.ndarray:
    """Validate a configuration: shape (6,), finite, within the joint limits (1e-9 rad slack).

    Raises:
        ValueError: naming the argument and what is wrong.
    """
    arr = np.asarray(q, dtype=float)
    if arr.shape != (robot.nq,):
        raise ValueError(f"{name}: expected shape ({robot.nq},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or infinite entries")
    lo, hi = robot.limits.lower, robot.limits.upper
    bad = np.flatnonzero((arr < lo - 1e-9) | (arr > hi + 1e-9))
    if bad.size:
        j = int(bad[0])
        raise ValueError(
            f"{name}: joint {j} = {arr[j]:.4f} rad is outside its limits [{lo[j]:.4f}, {hi[j]:.4f}]"
        )
    return arr.copy()


def pose_error(T_world_tcp: pin.SE3, T_target: pin.SE3) -> tuple[float, float]:
    """(position error in m, orientation error in rad) between a reached and a target pose."""
    dp = float(np.linalg.norm(T_target.translation - T_world_tcp.translation))
    dR = T_world_tcp.rotation.T @ T_target.rotation
    return dp, float(np.linalg.norm(pin.log3(dR)))


class IKSolver(ABC):
    """Common interface of qpcastle's IK solvers.

    ``solve`` answers a global query from an initial configuration; ``step`` advances one
    control period toward a target from the current configuration (path tracking).
    Both validate their inputs (:func:`as_target`, :func:`as_configuration`).
    """

    #: Short name used by configs and benchmarks ("analytic", "dls", "qp", ...).
    name: str = "solver"

    def __init__(self, robot: RobotModel):
        self.robot = robot

    @abstractmethod
    def solve(self, T_target: pin.SE3 | np.ndarray, q_init: np.ndarray) -> IKResult:
        """Configuration reaching ``T_target`` (tcp in world), starting from ``q_init``."""

    @abstractmethod
    def step(self, T_target: pin.SE3 | np.ndarray, q_current: np.ndarray, dt: float) -> IKResult:
        """Next configuration, one period ``dt`` (s) later, toward ``T_target`` from
        ``q_current``."""

    def _result(
        self, q: np.ndarray, T_target: pin.SE3, iterations: int, tol: tuple[float, float]
    ) -> IKResult:
        """Build an IKResult with errors measured by the robot model; success within ``tol``
        (position m, orientation rad)."""
        pe, re = pose_error(self.robot.fk(q), T_target)
        return IKResult(
            q=np.asarray(q, dtype=float).copy(),
            success=bool(pe <= tol[0] and re <= tol[1]),
            iterations=int(iterations),
            pos_err=pe,
            rot_err=re,
        )
