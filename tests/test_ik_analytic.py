"""Closed-form UR5 IK: round trips, branch count, singularities, reach, selection, bad input."""

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.ik.analytic import (
    N_BRANCHES,
    AnalyticIK,
    _fk_base_tool0,
    select_closest,
    solve_all,
    wrap_to_pi,
)
from qpcastle.model import dh

POSE_TOL = 1e-9  # m and rotation-matrix entries
JOINT_TOL = 1e-6  # rad


def world_tcp(robot, Q: np.ndarray) -> np.ndarray:
    """T_world_tcp (..., 4, 4) of configurations Q (..., 6) through the DH chain."""
    return robot.T_world_dhbase.homogeneous @ dh.fk_base_tool0(Q) @ robot.T_tool0_tcp.homogeneous


def pinocchio_tcp(robot, Q: np.ndarray) -> np.ndarray:
    return np.array([robot.fk(q).homogeneous for q in Q])


def worst_pose_error(robot, Q, valid, T) -> float:
    """Largest |entry| of T_reached - T_target over the valid solutions (m / rotation entries)."""
    err = np.abs(world_tcp(robot, Q) - T[:, None]).max(axis=(-1, -2))
    return float(err[valid].max())


def test_fast_fk_matches_the_dh_chain(robot, rng):
    Q = robot.random_configurations(500, rng)
    np.testing.assert_allclose(_fk_base_tool0(Q), dh.fk_base_tool0(Q), rtol=0, atol=1e-14)


def test_round_trip_at_1000_random_configurations(robot, rng):
    Q0 = robot.random_configurations(1000, rng)
    T = pinocchio_tcp(robot, Q0)
    Q, valid = solve_all(robot, T)
    assert Q.shape == (1000, N_BRANCHES, 6) and valid.shape == (1000, N_BRANCHES)
    assert np.isfinite(Q).all()
    assert valid.any(axis=1).all()
    assert worst_pose_error(robot, Q, valid, T) < POSE_TOL
    assert np.all(Q >= robot.limits.lower) and np.all(Q <= robot.limits.upper)
    # The original configuration is one of the branches, up to 2 pi per joint.
    dist = np.abs(wrap_to_pi(Q - Q0[:, None])).max(axis=2)
    assert np.where(valid, dist, np.inf).min(axis=1).max() < JOINT_TOL


def test_invalid_rows_are_zero(robot, rng):
    Q0 = robot.random_configurations(300, rng)
    Q, valid = solve_all(robot, world_tcp(robot, Q0))
    assert (~valid).any()  # some branches are out of reach at random poses
    assert np.all(Q[~valid] == 0.0)


def test_eight_solutions_at_generic_poses(robot, rng):
    # All 8 branches exist when the wrist point, in the plane of the parallel joints, is at
    # |W| in [|a2 - a3| + d5, |a2 + a3| - d5] (the wrist-1 point is then reachable for every
    # q6), away from the shoulder (r > d4) and wrist (s5 = 0) singularities.
    a2, a3, d1, d4, d5, d6 = dh.A[1], dh.A[2], dh.D[0], dh.D[3], dh.D[4], dh.D[5]
    Q0 = robot.random_configurations(3000, rng)
    T_b = dh.fk_base_tool0(Q0)
    w = T_b[:, :3, 3] - d6 * T_b[:, :3, 2]
    r = np.hypot(w[:, 0], w[:, 1])
    W = np.sqrt(np.maximum(r**2 - d4**2, 0.0) + (w[:, 2] - d1) ** 2)
    margin = 0.02
    generic = (
        (W > abs(a2 - a3) + d5 + margin)
        & (W < abs(a2 + a3) - d5 - margin)
        & (r > d4 + margin)
        & (np.abs(np.sin(Q0[:, 4])) > 0.1)
    )
    assert generic.sum() >= 100
    T = world_tcp(robot, Q0[generic])
    Q, valid = solve_all(robot, T)
    assert valid.all()
    assert worst_pose_error(robot, Q, valid, T) < POSE_TOL
    # Eight distinct configurations.
    gaps = np.abs(wrap_to_pi(Q[:, :, None] - Q[:, None, :])).max(axis=-1)
    off_diagonal = ~np.eye(N_BRANCHES, dtype=bool)
    assert gaps[:, off_diagonal].min() > 1e-3


@pytest.mark.parametrize("q5", [0.0, np.pi])
def test_wrist_singularity_is_solved_without_nan(robot, rng, q5):
    Q0 = robot.random_configurations(200, rng)
    Q0[:, 4] = q5
    T = world_tcp(robot, Q0)
    Q, valid = solve_all(robot, T, q6_ref=0.7)
    assert np.isfinite(Q).all()
    assert valid.any(axis=1).all()
    assert worst_pose_error(robot, Q, valid, T) < POSE_TOL


def test_workspace_boundary_stretched_elbow_is_solved(robot, rng):
    # q3 = 0: the acos argument of the elbow is 1 up to rounding.
    Q0 = robot.random_configurations(200, rng)
    Q0[:, 2] = 0.0
    T = world_tcp(robot, Q0)
    Q, valid = solve_all(robot, T)
    assert valid.any(axis=1).all()
    assert worst_pose_error(robot, Q, valid, T) < POSE_TOL
    dist = np.abs(wrap_to_pi(Q - Q0[:, None])).max(axis=2)
    assert np.where(valid, dist, np.inf).min(axis=1).max() < JOINT_TOL


def test_target_beyond_reach_has_no_solution(robot):
    p_base = robot.T_world_base.translation
    T = pin.SE3(np.eye(3), p_base + np.array([2.0, 0.0, 0.0]))  # 2 m from the base, reach ~1 m
    Q, valid = solve_all(robot, T)
    assert not valid.any()
    assert np.all(Q == 0.0)
    q_init = np.zeros(6)
    res = AnalyticIK(robot).solve(T, q_init)
    assert not res.success
    np.testing.assert_array_equal(res.q, q_init)
    assert res.iterations == 0
    assert np.isfinite(res.pos_err) and res.pos_err > 0.5


def test_select_closest_returns_the_reference_configuration(robot, rng):
    Q0 = robot.random_configurations(500, rng)  # joints anywhere in +-2 pi
    Q, valid = solve_all(robot, world_tcp(robot, Q0))
    q, ok = select_closest(Q, valid, Q0, robot.limits.lower, robot.limits.upper)
    assert ok.all()
    np.testing.assert_allclose(q, Q0, rtol=0, atol=JOINT_TOL)


def test_select_closest_stays_within_limits_and_reports_missing(robot, rng):
    Q0 = robot.random_configurations(200, rng)
    Q, valid = solve_all(robot, world_tcp(robot, Q0))
    valid[:10] = False
    q_ref = robot.random_configurations(1, rng)[0]
    q, ok = select_closest(Q, valid, q_ref, robot.limits.lower, robot.limits.upper)
    assert not ok[:10].any() and ok[10:].all()
    assert np.all(q[:10] == 0.0)
    assert np.all(q >= robot.limits.lower) and np.all(q <= robot.limits.upper)


def test_solver_solve_and_step_pick_the_branch_of_the_reference(robot, rng):
    ik = AnalyticIK(robot)
    assert ik.name == "analytic"
    for q0 in robot.random_configurations(20, rng):
        T = robot.fk(q0)
        for res in (ik.solve(T, q0), ik.step(T.homogeneous, q0, 0.002)):
            assert res.success and res.iterations == 0
            assert res.pos_err < POSE_TOL and res.rot_err < POSE_TOL
            np.testing.assert_allclose(res.q, q0, rtol=0, atol=JOINT_TOL)


def test_solve_batch_matches_solve(robot, rng):
    ik = AnalyticIK(robot)
    Q0 = robot.random_configurations(50, rng)
    q_ref = robot.random_configurations(1, rng)[0]
    T = world_tcp(robot, Q0)
    q, ok = ik.solve_batch(T, q_ref)
    assert q.shape == (50, 6) and ok.shape == (50,) and ok.all()
    for Ti, qi in zip(T, q, strict=True):
        np.testing.assert_allclose(ik.solve(Ti, q_ref).q, qi, rtol=0, atol=1e-12)


def test_bad_input_is_rejected(robot):
    ik = AnalyticIK(robot)
    good = robot.fk(np.full(6, 0.3)).homogeneous
    nan = good.copy()
    nan[0, 3] = np.nan
    skew = good.copy()
    skew[:3, :3] *= 1.01
    mirror = good.copy()
    mirror[:3, 0] *= -1.0
    for T in (nan, skew, mirror, good[:3], np.stack([good, nan])):
        with pytest.raises(ValueError):
            solve_all(robot, T)
        with pytest.raises(ValueError):
            ik.solve_batch(T if T.ndim == 3 else T[None], np.zeros(6))
    with pytest.raises(ValueError):
        ik.solve(skew, np.zeros(6))
    with pytest.raises(ValueError):
        ik.solve_batch(good[None], np.zeros(5))
    with pytest.raises(ValueError):
        ik.solve(good, np.full(6, np.nan))
    with pytest.raises(ValueError):
        ik.step(good, np.zeros(6), 0.0)
    Q, valid = solve_all(robot, good)
    with pytest.raises(ValueError):
        select_closest(Q, valid[:, :4], np.zeros(6))


# -- the batched closest-solution path (only the selected branch is FK-checked) ------------------
def special_configurations(robot, rng, n: int) -> np.ndarray:
    """Random configurations plus wrist-singular, stretched- and folded-elbow ones."""
    Q = [robot.random_configurations(n, rng) for _ in range(5)]
    Q[1][:, 4] = 0.0
    Q[2][:, 4] = np.pi
    Q[3][:, 2] = 0.0
    Q[4][:, 2] = np.pi - 1e-9
    return np.concatenate(Q)


def test_solve_batch_matches_the_verified_path(robot, rng):
    # solve_batch FK-checks only the branch it selects: the same result as select_closest on
    # the verified branches of solve_all, up to exact ties (equally close equivalent solutions
    # at the special configurations, e.g. q3 = pi or -pi): there the distances agree.
    ik = AnalyticIK(robot)
    Q0 = special_configurations(robot, rng, 200)
    generic = np.arange(len(Q0)) < 200
    T = world_tcp(robot, Q0)
    lo, hi = robot.limits.lower, robot.limits.upper
    shared = robot.random_configurations(1, rng)[0]
    rows = robot.random_configurations(len(Q0), rng)
    near_limits = np.array([2 * np.pi - 0.1, -5.0, 3.0, 6.0, -6.2, 1.0])
    for q_ref in (np.zeros(6), shared, rows, near_limits):
        q6_ref = q_ref[..., 5] * np.ones(len(Q0))
        Q, valid = solve_all(robot, T, q6_ref)
        q_expected, ok_expected = select_closest(Q, valid, q_ref, lo, hi)
        q, ok = ik.solve_batch(T, q_ref)
        assert ok.all() and ok_expected.all()
        assert np.all(q >= lo) and np.all(q <= hi)
        np.testing.assert_allclose(q[generic], q_expected[generic], rtol=0, atol=1e-12)
        dist = np.linalg.norm(q - q_ref, axis=1)
        dist_expected = np.linalg.norm(q_expected - q_ref, axis=1)
        np.testing.assert_allclose(dist, dist_expected, rtol=0, atol=1e-12)


def test_solve_batch_solutions_reproduce_the_pose(robot, rng):
    ik = AnalyticIK(robot)
    Q0 = special_configurations(robot, rng, 100)
    T = pinocchio_tcp(robot, Q0)
    q_ref = robot.random_configurations(1, rng)[0]
    q, ok = ik.solve_batch(T, q_ref)
    assert ok.all()
    assert np.all(q >= robot.limits.lower) and np.all(q <= robot.limits.upper)
    assert np.abs(pinocchio_tcp(robot, q) - T).max() < POSE_TOL


def test_solve_batch_falls_back_to_the_verified_path(robot, rng, monkeypatch):
    import qpcastle.ik.analytic as analytic

    ik = AnalyticIK(robot)
    T = world_tcp(robot, robot.random_configurations(300, rng))
    q_ref = robot.random_configurations(1, rng)[0]
    q_expected, ok_expected = ik.solve_batch(T, q_ref)
    real = analytic._reproduces

    def failing_check(q, E):  # the check of the selected branches fails for every third pose
        good = real(q, E)
        if np.ndim(q[1]) == 1:
            good[::3] = False
        return good

    monkeypatch.setattr(analytic, "_reproduces", failing_check)
    q, ok = ik.solve_batch(T, q_ref)
    assert ok.all() and ok_expected.all()
    np.testing.assert_allclose(q, q_expected, rtol=0, atol=1e-12)


def test_solve_batch_unreachable_rows_and_empty_batch(robot, rng):
    ik = AnalyticIK(robot)
    T = world_tcp(robot, robot.random_configurations(20, rng))
    T[::4, :3, 3] += 5.0  # out of reach
    q, ok = ik.solve_batch(T, np.zeros(6))
    assert not ok[::4].any() and np.all(q[::4] == 0.0)
    assert np.delete(ok, np.s_[::4]).all()
    q, ok = ik.solve_batch(np.zeros((0, 4, 4)), np.zeros(6))
    assert q.shape == (0, 6) and ok.shape == (0,)


def test_unverified_branches_contain_the_verified_ones(robot, rng):
    from qpcastle.ik.analytic import _to_base_tool0, solve_all_base_tool0

    T = _to_base_tool0(robot, world_tcp(robot, special_configurations(robot, rng, 100)))
    Q, valid = solve_all_base_tool0(T, 0.3)
    Qu, valid_u = solve_all_base_tool0(T, 0.3, verify=False)
    assert np.all(valid_u[valid]) and np.all(Qu[~valid_u] == 0.0) and np.isfinite(Qu).all()
    np.testing.assert_array_equal(Qu[valid], Q[valid])


def test_select_closest_with_narrow_limits(robot, rng):
    Q0 = robot.random_configurations(300, rng)
    Q, valid = solve_all(robot, world_tcp(robot, Q0))
    lower, upper = robot.limits.lower.copy(), robot.limits.upper.copy()
    lower[0], upper[0] = -1.0, 1.0  # less than a turn: some branches have no equivalent inside
    lower[3], upper[3] = 0.5, 0.5 + 2 * np.pi  # exactly a turn, not centred on the reference
    q, ok = select_closest(Q, valid, np.zeros(6), lower, upper)
    assert ok.any() and not ok.all()
    assert np.all(q[ok] >= lower) and np.all(q[ok] <= upper) and np.all(q[~ok] == 0.0)


def test_wrap_to_pi():
    q = np.concatenate(
        [
            np.linspace(-50.0, 50.0, 10001),
            np.pi * np.arange(-7, 8),
            np.nextafter(np.pi * np.arange(-7, 8), np.inf),
            np.nextafter(np.pi * np.arange(-7, 8), -np.inf),
            [0.0, -0.0, 1e12, -1e15 + 0.5],
        ]
    )
    w = wrap_to_pi(q)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    exact = np.pi - np.mod(np.pi - q, 2 * np.pi)  # the remainder of the float 2 pi
    gap = np.abs(w - exact)
    assert np.all(np.minimum(gap, 2 * np.pi - gap) < 1e-12)
    small = np.abs(q) < 100
    np.testing.assert_allclose(np.cos(w[small]), np.cos(q[small]), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.sin(w[small]), np.sin(q[small]), rtol=0, atol=1e-13)
