"""Cartesian path -> joint path: sample the path by arc length and track it with an IK solver.

The samples of :meth:`CartesianPath.sample` (``T_world_tcp``, metres, radians) are followed
from ``q_start`` with :meth:`IKSolver.step`, each sample starting from the configuration of the
previous one, so the joint path stays on one IK branch.  The QP solver is stepped with a virtual
period ``dt`` (default 0.05 s: a joint may move 0.05 x its speed limit per step, far more than
one 5 mm sample needs) until it converges on the sample; the analytic solver is exact in one step.

The planner calls this before the arm moves: a path that the solver cannot follow within
``max_err`` (a keep-out stops the QP, the pose is out of reach) or that jumps in joint space
(a branch flip) raises :class:`PathInfeasible`, and the move is refused.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..ik.base import IKSolver, as_configuration, pose_error
from ..model.robot import RobotModel
from .joint_path import JointPath
from .paths import CartesianPath
from .settings import PathSettings

__all__ = ["PathInfeasible", "to_joint_path"]

_DEFAULT_SETTINGS = PathSettings()  # frozen: a shared default is safe


class PathInfeasible(ValueError):
    """The IK solver cannot follow a Cartesian path.

    Attributes:
        index: sample index where tracking failed; s: its path parameter (m, combined metric).
        pos_err (m), rot_err (rad): the tracking error there.
        barriers: the QP's keep-out barrier values h (shoulder m, wrist -, elbow -) at the
            configuration reached, or None for a solver without barriers.
        reason: "tracking error", "branch flip" or "start".
        q: (6,) the configuration reached at the failing sample (rad).
    """

    def __init__(
        self,
        reason: str,
        index: int,
        n_samples: int,
        s: float,
        pos_err: float,
        rot_err: float,
        q: np.ndarray,
        barriers: np.ndarray | None,
        detail: str = "",
    ):
        self.reason = reason
        self.index = int(index)
        self.s = float(s)
        self.pos_err = float(pos_err)
        self.rot_err = float(rot_err)
        self.q = np.asarray(q, dtype=float).copy()
        self.barriers = None if barriers is None else np.asarray(barriers, dtype=float).copy()
        msg = (
            f"path infeasible ({reason}) at sample {index} of {n_samples} (s = {s:.4f} m): "
            f"position error {pos_err * 1e3:.3f} mm, orientation error "
            f"{np.rad2deg(rot_err):.3f} deg"
        )
        if detail:
            msg += f"; {detail}"
        if self.barriers is not None:
            h = ", ".join(f"{v:.4f}" for v in self.barriers)
            msg += f"; keep-out barriers h = [{h}] (shoulder m, wrist -, elbow -; < 0 inside)"
            if reason == "tracking error" and self.barriers.min() > 1e-4:
                msg += " clear: a joint limit, an obstacle or the reach stopped the solver"
        super().__init__(msg)


def _barriers(solver: IKSolver, q: np.ndarray) -> np.ndarray | None:
    fn = getattr(solver, "barriers", None)  # QPIK
    return None if fn is None else np.asarray(fn(q), dtype=float)


def to_joint_path(
    path: CartesianPath,
    solver: IKSolver | None,
    q_start: np.ndarray,
    settings: PathSettings | None = None,
    max_err: tuple[float, float] = (1e-3, float(np.deg2rad(0.5))),
    *,
    robot: RobotModel | None = None,
    dt: float = 0.05,
    max_steps: int = 20,
    tol: tuple[float, float] | None = None,
    max_jump: float = 0.2,
    kind: str | None = None,
) -> JointPath:
    """The joint path that follows ``path`` from ``q_start``.

    Args:
        path: the Cartesian path (tcp in world).
        solver: any IK solver; None builds ``make_solver("qp", robot)`` (then ``robot`` is
            required; building the QP takes ~0.3 s, so callers that convert many paths pass
            their own).
        q_start: (6,) configuration (rad) at the path's start; it must reproduce the first pose
            within ``max_err`` and is the JointPath's first sample unchanged (no jump from the
            arm's current state).
        settings: sampling steps and angle weight (default :class:`PathSettings` defaults, as in
            ``config/traj.yaml``).
        max_err: (m, rad) largest tracking error accepted at any sample.
        dt: virtual period (s) of each solver step.
        max_steps: solver steps per sample at most; stepping stops earlier when the error is
            within ``tol`` (m, rad; default ``settings.track_tol``) or the step stalls
            (|Δq| < 1e-12 rad).
        max_jump: largest |Δq| (rad, any joint) between consecutive samples.
        kind: JointPath kind (default: ``path.kind``).

    Returns:
        JointPath with s the path's sampling parameter, q (M, 6), and T_world_tcp (M, 4, 4)
        the sampled target poses.

    Raises:
        PathInfeasible: a sample not reached within ``max_err``, or a jump above ``max_jump``.
        ValueError: bad arguments (steps, q_start, dt...).
    """
    if solver is None:
        if robot is None:
            raise ValueError("to_joint_path: give a solver, or a robot for the default QP solver")
        from ..ik import make_solver

        solver = make_solver("qp", robot)
    ps = _DEFAULT_SETTINGS if settings is None else settings
    if not (np.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt: expected a positive period (s), got {dt}")
    if int(max_steps) < 1:
        raise ValueError(f"max_steps: expected at least 1, got {max_steps}")
    e_pos, e_rot = (float(v) for v in max_err)
    if not (np.isfinite(e_pos) and e_pos > 0 and np.isfinite(e_rot) and e_rot > 0):
        raise ValueError(f"max_err: expected positive (m, rad), got {max_err}")
    if not (np.isfinite(max_jump) and max_jump > 0):
        raise ValueError(f"max_jump: expected a positive angle (rad), got {max_jump}")
    q = as_configuration(q_start, solver.robot, "q_start")
    tol = ps.track_tol if tol is None else tol

    s, poses = path.sample(ps.step_pos, ps.step_ang, ps.angle_weight)
    M = s.size
    Q = np.empty((M, solver.robot.nq))

    def fail(reason: str, i: int, q_i: np.ndarray, pe: float, re: float, detail: str = ""):
        return PathInfeasible(reason, i, M, s[i], pe, re, q_i, _barriers(solver, q_i), detail)

    T_first = pin.SE3(poses[0])
    pe, re = pose_error(solver.robot.fk(q), T_first)
    if pe > e_pos or re > e_rot:
        raise fail("start", 0, q, pe, re, "q_start does not reach the path's first pose")
    Q[0] = q
    for i in range(1, M):
        T = pin.SE3(poses[i])
        q_prev = q
        for _ in range(int(max_steps)):
            res = solver.step(T, q, dt)
            stalled = np.max(np.abs(res.q - q)) < 1e-12
            q, pe, re = res.q, res.pos_err, res.rot_err
            if (pe <= tol[0] and re <= tol[1]) or stalled:
                break
        if pe > e_pos or re > e_rot:
            raise fail("tracking error", i, q, pe, re)
        jump = float(np.max(np.abs(q - q_prev)))
        if jump > max_jump:
            raise fail("branch flip", i, q, pe, re, f"|dq| = {jump:.3f} rad > {max_jump:.3f} rad")
        Q[i] = q
    return JointPath(s, Q, T_world_tcp=poses, kind=path.kind if kind is None else kind)
