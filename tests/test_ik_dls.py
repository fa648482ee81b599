"""The report's differential IK and its restart variant."""

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.ik.base import as_target, pose_error
from qpcastle.ik.dls import DLSIK, DLSRestartsIK
from qpcastle.ik.settings import DLSSettings


def _nearby(robot, rng, n, spread=0.3):
    """Targets reached by configurations near a generic start (same branch)."""
    q0 = np.array([0.3, -1.3, 1.4, -1.6, -1.2, 0.5])
    Q = q0 + rng.uniform(-spread, spread, size=(n, 6))
    return q0, Q


def test_dls_converges_on_reachable_targets(robot, rng):
    ik = DLSIK(robot)
    q0, Q = _nearby(robot, rng, 20)
    for q in Q:
        res = ik.solve(robot.fk(q), q0)
        assert res.success
        assert res.pos_err < 1e-5 and res.rot_err < 1e-5
        pe, re = pose_error(robot.fk(res.q), robot.fk(q))
        assert pe < 1e-5 and re < 1e-5


def test_dls_steps_are_bounded_by_max_step(robot):
    s = DLSSettings()
    ik = DLSIK(robot, s)
    q = np.array([0.3, -1.3, 1.4, -1.6, -1.2, 0.5])
    target = robot.fk(q + 0.5)
    T = as_target(target)
    for _ in range(30):
        dq, _ = ik._iteration(q, T, s.max_step)
        assert np.abs(dq).max() <= s.max_step + 1e-12
        q = q + dq


def test_dls_terminates_and_reports_failure_beyond_reach(robot):
    ik = DLSIK(robot)
    q0 = np.array([0.3, -1.3, 1.4, -1.6, -1.2, 0.5])
    T = pin.SE3(robot.fk(q0).rotation, np.array([2.5, 0.35, 0.9]))  # 2.1 m from the base
    res = ik.solve(T, q0)
    assert not res.success
    assert res.iterations < DLSSettings().max_iterations
    assert res.pos_err > 1.0
    assert np.all(np.isfinite(res.q))


def test_dls_tracking_step_reaches_the_intermediate_tolerance(robot):
    ik = DLSIK(robot)
    q0 = np.array([0.3, -1.3, 1.4, -1.6, -1.2, 0.5])
    T0 = robot.fk(q0)
    T1 = pin.SE3(T0.rotation, T0.translation + np.array([0.01, 0.0, 0.0]))  # 10 mm ahead
    res = ik.step(T1, q0, 0.002)
    assert res.pos_err < 1e-3  # mm-level at the report's 0.005 intermediate tolerance
    assert res.success


def test_dls_restarts_solves_random_poses_from_mid_limits(robot, rng):
    ik = DLSRestartsIK(robot, seed=1, time_budget_s=0.05)
    Q = robot.random_configurations(30, rng)
    solved = 0
    for q in Q:
        res = ik.solve(robot.fk(q), np.zeros(6))
        if res.success:
            solved += 1
            assert robot.within_limits(res.q)
            assert res.pos_err <= 1e-5 and res.rot_err <= 1e-5
    assert solved >= 29


@pytest.mark.parametrize(
    "target,q,match",
    [
        (np.full((4, 4), np.nan), np.zeros(6), "NaN"),
        (np.eye(3), np.zeros(6), "shape"),
        (np.diag([1.0, 1.0, 1.1, 1.0]), np.zeros(6), "orthonormal"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), np.zeros(6), "reflection"),
        (np.eye(4), np.zeros(5), "shape"),
        (np.eye(4), np.array([0, 0, 4.0, 0, 0, 0]), "outside its limits"),
        (np.eye(4), np.array([0, 0, np.nan, 0, 0, 0]), "NaN"),
    ],
)
def test_bad_input_is_a_clear_error(robot, target, q, match):
    for ik in (DLSIK(robot), DLSRestartsIK(robot)):
        with pytest.raises(ValueError, match=match):
            ik.solve(target, q)
    with pytest.raises(ValueError, match=match):
        DLSIK(robot).step(target, q, 0.002)


def test_an_attempt_that_stops_improving_is_abandoned_for_a_restart(robot):
    """A target 2 m from the base is out of reach: the residual settles at the reach deficit
    and the attempt ends once it has not halved over ``stall_iterations``, long before its
    iteration bound, so the time budget goes to restarts."""
    ik = DLSRestartsIK(robot, attempt_iterations=200, stall_iterations=5)
    T = pin.SE3(np.eye(3), robot.fk(np.zeros(6)).translation + np.array([2.0, 0.0, 0.0]))
    q, iterations, converged, p2 = ik._attempt(
        np.array([0.3, -1.3, 1.4, -1.6, -1.2, 0.5]), T, deadline=np.inf
    )
    assert not converged
    assert iterations < 60
    assert np.sqrt(p2) > 1.0  # metres short of the target: a reach deficit, not a tolerance miss


def test_dls_restarts_solves_from_a_start_whose_own_descent_stalls(robot):
    """From a start whose single attempt stalls short of the target, the restarts land within
    1e-5 m and rad of it."""
    ik = DLSRestartsIK(robot, time_budget_s=0.5)
    T = robot.fk(np.array([0.4, -1.0, 1.2, -1.7, -1.5, 0.2]))
    rng = np.random.default_rng(3)
    for _ in range(200):
        q_start = rng.uniform(robot.limits.lower, robot.limits.upper)
        *_, converged, p2 = ik._attempt(q_start, T, deadline=np.inf)
        if not converged and np.sqrt(p2) > 0.01:
            break
    else:
        pytest.fail("no start among 200 stalls: the scene of this test no longer holds")
    res = ik.solve(T, q_start)
    assert res.success
    assert res.pos_err <= 1e-5 and res.rot_err <= 1e-5
    assert res.iterations > 0
