r"""QP inverse kinematics with mink: a tcp frame task under joint, speed, collision and keep-out
limits.

One step solves, for the displacement :math:`\Delta q` of one period dt,

.. math::

    \min_{\Delta q}\; \|J \Delta q + \alpha e\|^2_W + w_p^2 |\Delta q|^2 + \lambda |\Delta q|^2
    \quad \text{s.t.} \quad G \Delta q \le h,

with e the tcp pose error (a body twist, :class:`mink.FrameTask` on the site ``tcp``), the
posture task targeting the current configuration (so it only damps the step), the rows G, h
of the collision limit between the arm's distal links and the ``table`` and ``box`` geoms and
of the three keep-outs of :mod:`qpcastle.ik.keepout`, and box bounds
:math:`lb \le \Delta q \le ub` joining the joint ranges of the URDF and the speed limits
:math:`|\Delta q| \le v_{max}\, dt` (:mod:`qpcastle.ik.joint_box`, the rows of
:class:`mink.ConfigurationLimit` and :class:`mink.VelocityLimit` given as bounds).

``step`` is one such QP with the control period (500 Hz: dt = 0.002 s); ``solve`` repeats it with
a virtual period ``solve_dt`` (0.1 s) so that the speed limit does not throttle the search.

Frames: targets are ``T_world_tcp``; the MuJoCo model is :func:`qpcastle.model.mjcf.build_arm_model`
(same world frame and joint order as the Pinocchio :class:`RobotModel`, which measures the errors).
"""

from __future__ import annotations

import time

import mink
import mujoco
import numpy as np
import pinocchio as pin
import qpsolvers

from ..model.mjcf import arm_geom_names, build_arm_model
from ..model.robot import JOINT_NAMES, RobotModel
from .base import IKResult, IKSolver, as_configuration, as_target, pose_error
from .joint_box import JointBox
from .keepout import BarrierLimit, keepout_limits
from .settings import KeepoutSettings, QPSettings

__all__ = ["QPIK", "DisplacementCollisionLimit", "COLLISION_LINKS", "reach_bound"]

#: Arm links kept off the table and the box.  The base, shoulder and upper arm stay above
#: z = 1.23 m whatever q (the box top is at 1.015 m), so they are left out of the pair list.
COLLISION_LINKS = ("forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link", "tool0")

_DEFAULT_QP = QPSettings()  # settings are frozen: shared defaults are safe
_DEFAULT_KEEPOUT = KeepoutSettings()

#: Halvings of a step that ends in a keep-out zone or in contact before the step is dropped.
_MAX_HALVINGS = 8
#: A step smaller than this (rad, max over joints) ends ``solve``: it has stalled.
_STALL_STEP = 1e-10


class DisplacementCollisionLimit(mink.CollisionAvoidanceLimit):
    r"""mink's collision avoidance with its bound on the step's displacement.

    For every geom pair closer than the detection distance, with d the signed distance and n the
    unit normal between the nearest points, the row is

    .. math::

        -n^T (J_2 - J_1) \Delta q \le \gamma\, (d - d_{min})  \quad (0 \text{ once } d \le d_{min}),

    i.e. the gap above ``d_min`` may shrink by the fraction γ per step.  mink 1.3 divides this
    bound by dt, which on a displacement Δq = v dt lets a 2 ms step (or a 0.1 s solve step) close
    500 (or 10) times the gap; evaluating mink's rows with dt = 1 restores the position-level
    bound, the convention of :class:`mink.ConfigurationLimit` and the keep-outs.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        #: Per pair: had a row at the last evaluation (closer than the detection distance).
        #: A pair without one was at least ``collision_detection_distance`` apart (mink's
        #: broadphase only drops pairs that far apart).
        self.near = np.ones(len(self.geom_id_pairs), dtype=bool)

    def compute_qp_inequalities(
        self, configuration: mink.Configuration, dt: float
    ) -> mink.Constraint:
        del dt
        constraint = super().compute_qp_inequalities(configuration, 1.0)
        np.isfinite(constraint.h, out=self.near)
        return constraint


class QPIK(IKSolver):
    r"""mink QP IK of the tcp under joint, speed, collision and keep-out limits.

    **The keep-out guarantee.** With :math:`h_i` the stated zones' barriers (shoulder
    :math:`\rho(q) - r`, wrist :math:`|\sin q_5| - \varepsilon_w`, elbow
    :math:`|\sin q_3| - \varepsilon_e`, :mod:`qpcastle.ik.keepout`) and
    :math:`\tilde h_i = h_i - \delta` the QP's own, its zones grown by
    :math:`\delta` = :data:`~qpcastle.ik.keepout.MODEL_AGREEMENT`, every step from a
    configuration outside the QP's zone ends outside it, hence outside the stated one in any
    kinematics that agrees with the MuJoCo model to :math:`\delta` (Pinocchio's, the
    robot's own, agrees to 1e-15 m):

    .. math::

        \tilde h_i(q) \ge 0 \;\Rightarrow\; \tilde h_i(q') \ge 0
        \;\Rightarrow\; h_i(q') \ge \delta > 0, \qquad q' = \text{step}(q).

    What makes it hold: the barrier rows keep :math:`\tilde h_i \ge 0` to first order;
    :meth:`_safe_step` then evaluates the end of the step exactly (MuJoCo kinematics) and
    halves the step while it ends inside a zone it started outside, down to no step at all
    (Δq = 0 is always admissible).  :math:`\delta` covers the rounding where the barrier
    rests on its boundary (:math:`\tilde h` = 0 to 1e-16) and the two models'
    disagreement.  A zone the step starts inside (a start configuration there) is left to
    its row, which asks for recovery (or, when that is infeasible, no deeper to first
    order), so that the arm can leave it.  The same holds for the joint limits (clipped)
    and for every obstacle pair the step starts clear of.

    Args:
        robot: the Pinocchio model; measures the errors and gives the speed limits.
        settings: costs, gains, collision distances, tolerances and iteration budget.
        keepout: radii, bands and gain of the three keep-outs.
        model: the MuJoCo model to plan on (default: :func:`build_arm_model` with a tcp probe of
            ``settings.tcp_probe_radius``); its qpos must be the six arm joints in
            ``JOINT_NAMES`` order, with sites ``tcp`` and ``wrist_centre`` and geoms ``table``
            and ``box``.

    Attributes:
        configuration: the mink configuration (scratch; the solver's state is only the model).
        frame_task: the mink tcp task; limits: the mink limits giving QP rows (collision,
            keep-outs); box: the joint ranges and speeds as bounds; all built once and reused.
        keepouts: the shoulder, wrist and elbow keep-outs (also in ``limits``).

    Not thread-safe: one QPIK per thread (it shares the robot's Pinocchio data).
    """

    name = "qp"

    def __init__(
        self,
        robot: RobotModel,
        settings: QPSettings = _DEFAULT_QP,
        keepout: KeepoutSettings = _DEFAULT_KEEPOUT,
        model: mujoco.MjModel | None = None,
    ):
        super().__init__(robot)
        self.settings = settings
        self.keepout_settings = keepout
        if model is None:
            model = build_arm_model(robot, settings.tcp_probe_radius or None)
        names = tuple(model.joint(i).name for i in range(model.njnt))
        if names != JOINT_NAMES or model.nq != robot.nq or model.nv != robot.nq:
            raise ValueError(f"model: expected the six arm joints {JOINT_NAMES}, got {names}")
        self.model = model
        self.configuration = mink.Configuration(model)
        self._check = mink.Configuration(model)  # scratch: kinematics at the end of a step

        self.frame_task = mink.FrameTask(
            frame_name="tcp",
            frame_type="site",
            position_cost=settings.position_cost,
            orientation_cost=settings.orientation_cost,
            gain=settings.gain,
        )
        # The posture task targets the current configuration: its error is zero and its
        # Jacobian I, so it adds w_p^2 I to the QP's Hessian and nothing else; it is folded
        # into the damping term rather than assembled as a task at every step.
        self._damping = settings.damping + settings.posture_cost**2
        self._eye = np.eye(model.nv)

        velocity = robot.limits.velocity * settings.velocity_scale
        arm_geoms = list(arm_geom_names(model, COLLISION_LINKS))
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "tcp_probe") >= 0:
            arm_geoms.append("tcp_probe")
        self.collision_limit = DisplacementCollisionLimit(
            model,
            geom_pairs=[(arm_geoms, ["table", "box"])],
            gain=settings.collision_gain,
            minimum_distance_from_collisions=settings.collision_min_distance,
            collision_detection_distance=settings.collision_detection_distance,
        )
        self._reach = reach_bound(
            model, [g for pair in self.collision_limit.geom_id_pairs for g in pair]
        )
        self.keepouts: tuple[BarrierLimit, ...] = keepout_limits(model, keepout)
        self.box = JointBox(robot.limits.lower, robot.limits.upper, velocity)
        self.limits: list[mink.Limit] = [self.collision_limit, *self.keepouts]
        self._tol = (settings.tol_position, settings.tol_orientation)
        self._target = np.zeros(7)  # wxyz_xyz of the frame task target
        self._lower, self._upper = robot.limits.lower, robot.limits.upper

    # -- public ----------------------------------------------------------------------------
    def step(self, T_target: pin.SE3 | np.ndarray, q_current: np.ndarray, dt: float) -> IKResult:
        """One QP step of duration ``dt`` (s) toward ``T_target`` (tcp in world) from
        ``q_current`` (rad).

        Returns:
            IKResult with the configuration after the step, ``iterations`` = 1, and the errors
            measured there; ``success`` when they are within the tolerances.  If the QP has no
            solution (it should not: Δq = 0 is always feasible), q_current with
            ``iterations`` = 0 and ``success`` False.

        Raises:
            ValueError: bad target, configuration or dt.
        """
        T = as_target(T_target)
        q = as_configuration(q_current, self.robot, "q_current")
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt: expected a positive duration (s), got {dt}")
        self._set_target(T)
        dq = self._solve_qp(q, dt)
        if dq is None:
            return self._measure(q, T, 0)
        return self._measure(self._safe_step(q, dq), T, 1)

    def solve(
        self,
        T_target: pin.SE3 | np.ndarray,
        q_init: np.ndarray,
        time_budget_s: float | None = None,
    ) -> IKResult:
        """Iterate QP steps of virtual duration ``solve_dt`` from ``q_init`` until the tcp
        reaches ``T_target`` within ``tol_position`` (m) and ``tol_orientation`` (rad).

        Stops early after ``max_iterations`` steps, when ``time_budget_s`` (s, wall clock) is
        spent, when the steps stall (e.g. on a keep-out boundary or a joint limit) or when a QP
        fails; then ``success`` is False and q is the configuration with the smallest error.

        Raises:
            ValueError: bad target, configuration or time budget.
        """
        t0 = time.perf_counter()
        T = as_target(T_target)
        q = as_configuration(q_init, self.robot, "q_init")
        if time_budget_s is not None and not (np.isfinite(time_budget_s) and time_budget_s > 0):
            raise ValueError(
                f"time_budget_s: expected a positive duration (s), got {time_budget_s}"
            )
        self._set_target(T)
        best = self._measure(q, T, 0)
        dt = self.settings.solve_dt
        for it in range(1, self.settings.max_iterations + 1):
            if best.success:
                break
            dq = self._solve_qp(q, dt)
            if dq is None:
                break
            q_next = self._safe_step(q, dq)
            res = self._measure(q_next, T, it)
            if _score(res) <= _score(best):
                best = res
            else:
                best = IKResult(best.q, best.success, it, best.pos_err, best.rot_err)
            if np.max(np.abs(q_next - q)) < _STALL_STEP:
                break
            q = q_next
            if time_budget_s is not None and time.perf_counter() - t0 > time_budget_s:
                break
        return best

    def barriers(self, q: np.ndarray) -> np.ndarray:
        """The QP's keep-out barrier values h (shoulder m, wrist -, elbow -) at q: >= 0 outside
        its zones, the stated ones grown by ``MODEL_AGREEMENT``."""
        self.configuration.update(np.asarray(q, dtype=float))
        return np.array([k.barrier(self.configuration) for k in self.keepouts])

    # -- internals -------------------------------------------------------------------------
    def _set_target(self, T: pin.SE3) -> None:
        mujoco.mju_mat2Quat(self._target[:4], np.ascontiguousarray(T.rotation).ravel())
        self._target[4:] = T.translation
        self.frame_task.set_target(mink.SE3(wxyz_xyz=self._target))

    def _solve_qp(self, q: np.ndarray, dt: float) -> np.ndarray | None:
        """Δq (rad) of one QP step from q, or None if the QP solver finds no solution."""
        self.configuration.update(q)
        dq = self._qp(dt)
        if dq is None and any(k.value < 0.0 for k in self.keepouts):
            # Inside a zone, recovering by γ|h| may be too fast for the speed limit: hold instead.
            for k in self.keepouts:
                k.hold_inside = True
            try:
                dq = self._qp(dt)
            finally:
                for k in self.keepouts:
                    k.hold_inside = False
        return dq

    def _qp(self, dt: float) -> np.ndarray | None:
        """Δq of the QP at the configuration's current q (None if the solver finds none).

        Assembled here rather than by ``mink.build_ik``: the QP's unknown is Δq itself (hinges:
        q + Δq is mink's integration of v = Δq / dt over dt), the objective is the frame task's
        plus ``_damping`` I, the rows are the limits', and the joint ranges and speeds enter as
        the box bounds of :class:`JointBox`.
        """
        conf = self.configuration
        H, c = self.frame_task.compute_qp_objective(conf)
        H = H + self._damping * self._eye
        rows = [limit.compute_qp_inequalities(conf, dt) for limit in self.limits]
        G = np.vstack([r.G for r in rows])
        h = np.concatenate([r.h for r in rows])
        lb, ub = self.box.bounds(conf.q, dt)
        problem = qpsolvers.Problem(H, c, G, h, lb=lb, ub=ub)
        result = qpsolvers.solve_problem(problem, solver=self.settings.solver)
        if not result.found or result.x is None or not np.all(np.isfinite(result.x)):
            return None
        return result.x

    def _safe_step(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        r"""q + dq within the joint limits, halved while it ends inside a keep-out zone or in
        contact with an obstacle that it starts clear of.

        The QP rows are linearised: on a long step (solve) second-order terms could carry the
        wrist centre across the shoulder boundary, and a geom farther than the detection distance
        has no row at all.  Zones and contacts the step starts in are left to their QP rows (no
        deeper, to first order), so that the arm can leave them.

        Which pairs need the exact test at the end: those with a row (closer than the detection
        distance D at q) that are clear at q, and the others only when the step could close D.
        No point of the arm moves by more than :math:`R\,|\Delta q|_1` (``_reach``: a bound
        on any collision geom's distance from any joint axis), so a pair at least D apart stays
        apart while :math:`R\,|\Delta q|_1 < D`, which a control-rate step always meets.

        Precondition: the limits were last evaluated at q (``_solve_qp(q, ...)``).
        """
        limit = self.collision_limit
        data = self.configuration.data  # kinematics at q (updated by _solve_qp)
        near, far = [], []
        for (a, b), has_row in zip(limit.geom_id_pairs, limit.near, strict=True):
            if not has_row:
                far.append((a, b))
            elif mujoco.mj_geomDistance(self.model, data, a, b, 0.0, None) >= 0.0:
                near.append((a, b))
        outside = [k for k in self.keepouts if k.value >= 0.0]
        alpha = 1.0
        for _ in range(_MAX_HALVINGS):
            q_new = np.clip(q + alpha * dq, self._lower, self._upper)
            reach = self._reach * float(np.abs(q_new - q).sum())
            pairs = near + far if reach >= limit.collision_detection_distance else near
            if self._admissible(q_new, outside, pairs):
                return q_new
            alpha *= 0.5
        return q.copy()

    def _admissible(self, q: np.ndarray, zones: list[BarrierLimit], pairs: list) -> bool:
        """q is outside ``zones`` and its geom ``pairs`` are apart (kinematics on a scratch
        configuration)."""
        check = self._check
        check.update(q)
        if any(k.barrier(check) < 0.0 for k in zones):
            return False
        data = check.data
        return all(
            mujoco.mj_geomDistance(self.model, data, a, b, 0.0, None) >= 0.0 for a, b in pairs
        )

    def _measure(self, q: np.ndarray, T: pin.SE3, iterations: int) -> IKResult:
        pe, re = pose_error(self.robot.fk(q), T)
        return IKResult(
            q=q.copy(),
            success=bool(pe <= self._tol[0] and re <= self._tol[1]),
            iterations=iterations,
            pos_err=pe,
            rot_err=re,
        )


def reach_bound(model: mujoco.MjModel, geom_ids: list[int]) -> float:
    """R (m): no point of the given geoms is farther than R from the axis of any joint above it
    (geoms of the world body, which no joint moves, are left out).

    A point's distance from a joint's axis is at most its distance from the joint's anchor,
    which is at most the length of the kinematic chain between them: the offsets of the bodies
    below the first joint's body down to the geom's, the geom's offset in its body and its
    bounding radius, plus the largest joint anchor offset.  So a hinge step Δq moves any of
    these points by at most R |Δq|_1 (a rotation by θ moves a point r from its axis by
    2 r sin(θ/2) <= r θ), whatever q.
    """
    top = int(model.jnt_bodyid[0])
    anchor = float(np.linalg.norm(model.jnt_pos, axis=1).max()) if model.njnt else 0.0
    bound = 0.0
    for g in set(geom_ids):
        if model.geom_bodyid[g] == 0:
            continue
        r = float(np.linalg.norm(model.geom_pos[g]) + model.geom_rbound[g])
        b = int(model.geom_bodyid[g])
        while b not in (top, 0):
            r += float(np.linalg.norm(model.body_pos[b]))
            b = int(model.body_parentid[b])
        bound = max(bound, r)
    return bound + anchor


def _score(res: IKResult) -> float:
    """Error of a result as one length (m): rotation weighted by 0.1 m/rad."""
    return res.pos_err + 0.1 * res.rot_err
