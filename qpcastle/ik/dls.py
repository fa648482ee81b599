"""The seed report's differential IK (scaled step / damped least squares), and a damped
least-squares solver with random restarts for global solving (:class:`DLSRestartsIK`).

One iteration at configuration q, toward the tcp target (p_d, R_d), all in world axes:

    e  = [ p_d - p_e ;  R_e log3(R_e^T R_d) ]              (m ; rad, angle-axis in world axes)
    dq = K J^-1 e                          if sigma_min(J) >= sigma_min_threshold
    dq = K J^T (J J^T + k^2 I)^-1 e        otherwise (damped least squares)
    dq <- dq * min(1, max_step / max|dq|)                  (scaled step)

J is the tcp geometric Jacobian in world-aligned axes.  Iteration stops when the change of the
FK pose between two iterations, |T_k - T_{k-1}|_F of the 4x4 matrices, falls below a tolerance
(0.005 for intermediate path points, 0.001 for the last one), so it also terminates on
unreachable targets.  Defaults are the report's (facts.md section 5).
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from ..model.robot import RobotModel
from .base import IKResult, IKSolver, as_configuration, as_target, pose_error
from .settings import DLSSettings

__all__ = ["DLSIK", "DLSRestartsIK"]


class DLSIK(IKSolver):
    """The report's differential IK.

    ``solve`` iterates to the final tolerance; ``step`` (path tracking) to the intermediate one.
    Success means the residual is within ``success_tol`` (m, rad) when the iteration stops.
    """

    name = "dls"

    def __init__(
        self,
        robot: RobotModel,
        settings: DLSSettings | None = None,
        success_tol: tuple[float, float] = (1e-5, 1e-5),
    ):
        super().__init__(robot)
        self.settings = settings if settings is not None else DLSSettings()
        self.success_tol = success_tol
        self._eye6 = np.eye(6)

    # -- one iteration -----------------------------------------------------------------
    def _iteration(
        self, q: np.ndarray, T_d: pin.SE3, max_step: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(dq, T_e homogeneous) at q: the scaled report step toward T_d."""
        s = self.settings
        T_e, J = self.robot.fk_and_jacobian(q)
        R_e = T_e.rotation
        e = np.empty(6)
        e[:3] = T_d.translation - T_e.translation
        e[3:] = R_e @ pin.log3(R_e.T @ T_d.rotation)
        e *= s.gain
        if np.linalg.svd(J, compute_uv=False)[-1] >= s.sigma_min:
            dq = np.linalg.solve(J, e)
        else:
            dq = J.T @ np.linalg.solve(J @ J.T + (s.damping**2) * self._eye6, e)
        peak = np.abs(dq).max()
        if peak > max_step:
            dq *= max_step / peak
        return dq, T_e.homogeneous

    def _iterate(
        self,
        q0: np.ndarray,
        T_d: pin.SE3,
        tol: float,
        max_step: float,
        max_iterations: int,
        deadline: float | None = None,
    ) -> tuple[np.ndarray, int]:
        """Iterate from q0 until |T_k - T_{k-1}|_F < tol; returns (q, iterations)."""
        q = q0.copy()
        T_prev = None
        it = 0
        while it < max_iterations:
            dq, T_e = self._iteration(q, T_d, max_step)
            if T_prev is not None and np.linalg.norm(T_e - T_prev) < tol:
                break
            if deadline is not None and time.perf_counter() > deadline:
                break
            T_prev = T_e
            q = q + dq
            it += 1
        return self._wrap(q), it

    def _wrap(self, q: np.ndarray) -> np.ndarray:
        """Bring q into the joint limits by multiples of 2 pi where it left them."""
        lo, hi = self.robot.limits.lower, self.robot.limits.upper
        two_pi = 2.0 * np.pi
        q = np.where(q > hi, q - two_pi * np.ceil((q - hi) / two_pi), q)
        return np.where(q < lo, q + two_pi * np.ceil((lo - q) / two_pi), q)

    # -- the interface -----------------------------------------------------------------
    def solve(self, T_target, q_init, time_budget_s: float | None = None) -> IKResult:
        T_d = as_target(T_target)
        q0 = as_configuration(q_init, self.robot, "q_init")
        deadline = None if time_budget_s is None else time.perf_counter() + time_budget_s
        s = self.settings
        q, it = self._iterate(q0, T_d, s.tol_final, s.max_step, s.max_iterations, deadline)
        return self._result(q, T_d, it, self.success_tol)

    def step(self, T_target, q_current, dt: float = 0.0) -> IKResult:
        """The report's per-path-point solve: iterate to the intermediate tolerance.

        ``dt`` is unused: the report times the joint path afterwards (constant-speed law).
        """
        T_d = as_target(T_target)
        q0 = as_configuration(q_current, self.robot, "q_current")
        s = self.settings
        q, it = self._iterate(q0, T_d, s.tol_intermediate, s.max_step, s.max_iterations)
        pe, re = pose_error(self.robot.fk(q), T_d)
        # A path point counts as tracked within 1 mm and 0.5 degrees.
        return IKResult(
            q=q, success=pe <= 1e-3 and re <= np.deg2rad(0.5), iterations=it, pos_err=pe, rot_err=re
        )


class DLSRestartsIK(DLSIK):
    """Damped least squares with random restarts, for global solving under a time budget.

    Each attempt iterates, from its start configuration, the damped least-squares step with a
    small constant damping ``k`` (the report's switch to ``k = 0.04`` near singular Jacobians
    makes it crawl there; here ``k`` only regularises)

        dq = J^T (J J^T + k^2 I)^-1 e,      dq <- dq * min(1, max_step / max|dq|),

    ``e`` the report's error (position m; rotation vector rad, world axes), with a larger step
    bound (``max_step``, default 0.5 rad: the 0.032 rad of the report needs hundreds of
    iterations to cross the joint space).  An attempt succeeds when the position and rotation
    errors are each within ``success_tol``; it is abandoned as stuck in a local minimum when
    ``|e|^2`` has not halved over ``stall_iterations`` iterations, or after
    ``attempt_iterations``.  The first attempt starts at ``q_init``, the next ones at
    configurations drawn uniformly within the joint limits from a seeded generator, until the
    time budget is spent; the answer is then the attempt that came closest in position.
    """

    name = "dls_restarts"

    def __init__(
        self,
        robot: RobotModel,
        settings: DLSSettings | None = None,
        success_tol: tuple[float, float] = (1e-5, 1e-5),
        max_step: float = 0.5,
        damping: float = 1e-3,
        attempt_iterations: int = 30,
        stall_iterations: int = 5,
        time_budget_s: float = 0.005,
        seed: int = 0,
    ):
        super().__init__(robot, settings, success_tol)
        if min(max_step, damping, attempt_iterations, stall_iterations, time_budget_s) <= 0:
            raise ValueError(
                "max_step, damping, attempt_iterations, stall_iterations and time_budget_s "
                "must be positive"
            )
        self.max_step = max_step
        self.damping = damping
        self.attempt_iterations = attempt_iterations
        self.stall_iterations = stall_iterations
        self.time_budget_s = time_budget_s
        self.rng = np.random.default_rng(seed)

    def _attempt(
        self, q0: np.ndarray, T_d: pin.SE3, deadline: float
    ) -> tuple[np.ndarray, int, bool, float]:
        """(q, iterations, converged, squared position error at q) of one attempt from q0."""
        model, data, frame = self.robot.model, self.robot.data, self.robot.tcp_id
        p_d, R_d = T_d.translation, T_d.rotation
        ptol2, rtol2 = self.success_tol[0] ** 2, self.success_tol[1] ** 2
        k2_eye = self.damping**2 * self._eye6
        q = q0.copy()
        e = np.empty(6)
        best = np.inf
        since_best = 0
        it = 0
        while True:
            J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
            T_e = pin.updateFramePlacement(model, data, frame)
            R_e = T_e.rotation
            e[:3] = p_d - T_e.translation
            e[3:] = R_e @ pin.log3(R_e.T @ R_d)
            p2 = float(e[:3] @ e[:3])
            r2 = float(e[3:] @ e[3:])
            if p2 <= ptol2 and r2 <= rtol2:
                return q, it, True, p2
            if p2 + r2 < 0.5 * best:
                best, since_best = p2 + r2, 0
            else:
                since_best += 1
            if (
                since_best >= self.stall_iterations
                or it >= self.attempt_iterations
                or time.perf_counter() > deadline
            ):
                return q, it, False, p2
            dq = J.T @ np.linalg.solve(J @ J.T + k2_eye, e)
            peak = np.abs(dq).max()
            if peak > self.max_step:
                dq *= self.max_step / peak
            q += dq
            it += 1

    def solve(self, T_target, q_init, time_budget_s: float | None = None) -> IKResult:
        T_d = as_target(T_target)
        q = as_configuration(q_init, self.robot, "q_init")
        budget = self.time_budget_s if time_budget_s is None else time_budget_s
        deadline = time.perf_counter() + budget
        lower, upper = self.robot.limits.lower, self.robot.limits.upper
        total = 0
        best, best_err = q, np.inf
        start = q
        while True:
            qa, it, ok, err = self._attempt(start, T_d, deadline)
            total += it
            if ok:
                return self._result(self._wrap(qa), T_d, total, self.success_tol)
            if err < best_err:
                best, best_err = qa, err
            if time.perf_counter() > deadline:
                return self._result(self._wrap(best), T_d, total, self.success_tol)
            start = self.rng.uniform(lower, upper)
