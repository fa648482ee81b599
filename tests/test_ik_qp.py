"""QP IK (mink): tracking steps converge, keep-out barriers stop the arm on their boundary,
joint limits and obstacle clearance hold at every step, bad input is refused."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from mink import LimitDefinitionError

from qpcastle.ik.keepout import MODEL_AGREEMENT, ElbowKeepout, ShoulderKeepout, WristKeepout
from qpcastle.ik.qp import QPIK
from qpcastle.ik.settings import KeepoutSettings, QPSettings
from qpcastle.model import RobotModel

DT = 0.002  # s, the 500 Hz control period
KEEP = KeepoutSettings()


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel()


@pytest.fixture(scope="module")
def ik(robot) -> QPIK:
    return QPIK(robot, QPSettings(), KEEP)


def barriers(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """Keep-out barriers measured on the Pinocchio model: (m, -, -)."""
    return np.array(
        [
            robot.shoulder_distance(q) - KEEP.r_shoulder,
            abs(np.sin(q[4])) - KEEP.eps_wrist,
            abs(np.sin(q[2])) - KEEP.eps_elbow,
        ]
    )


def track(ik: QPIK, T, q0: np.ndarray, steps: int) -> np.ndarray:
    """Configurations (steps, 6) after each tracking step toward T."""
    qs = np.empty((steps, 6))
    q = np.asarray(q0, dtype=float)
    for i in range(steps):
        q = ik.step(T, q, DT).q
        qs[i] = q
    return qs


def min_obstacle_distance(ik: QPIK, q: np.ndarray) -> float:
    """Smallest signed distance (m) of the arm's collision geoms from the table and the box."""
    ik.configuration.update(q)
    m, d = ik.model, ik.configuration.data
    return min(
        mujoco.mj_geomDistance(m, d, a, b, 1.0, None) for a, b in ik.collision_limit.geom_id_pairs
    )


# -- convergence ---------------------------------------------------------------------------
def _reachable_goals(robot, ik, n, rng):
    """Seeded goal configurations well outside the zones and 5 cm clear of the obstacles."""
    goals = []
    while len(goals) < n:
        q = robot.random_configurations(1, rng)[0]
        if barriers(robot, q).min() > 0.1 and robot.fk(q).translation[2] < 1.7:
            if min_obstacle_distance(ik, q) > 0.05:
                goals.append(q)
    return goals


def test_tracking_steps_converge_to_reachable_targets(robot, ik):
    rng = np.random.default_rng(7)
    for q_goal in _reachable_goals(robot, ik, 5, rng):
        q0 = np.clip(q_goal + rng.uniform(-0.15, 0.15, 6), robot.limits.lower, robot.limits.upper)
        T = robot.fk(q_goal)
        q = track(ik, T, q0, 300)[-1]
        res = ik.step(T, q, DT)
        assert res.pos_err < 1e-3  # m
        assert np.degrees(res.rot_err) < 0.5
        assert res.iterations == 1


def test_solve_reaches_tolerance_from_a_nearby_seed(robot, ik):
    rng = np.random.default_rng(11)
    for q_goal in _reachable_goals(robot, ik, 5, rng):
        q0 = np.clip(q_goal + rng.uniform(-0.3, 0.3, 6), robot.limits.lower, robot.limits.upper)
        res = ik.solve(robot.fk(q_goal), q0)
        assert res.success
        assert res.pos_err <= 1e-5 and res.rot_err <= 1e-5
        assert 1 <= res.iterations <= ik.settings.max_iterations


def test_solve_stops_on_its_time_budget(robot, ik):
    q_goal = np.array([0.3, -1.2, 1.5, -1.9, 1.3, 0.2])
    res = ik.solve(robot.fk(q_goal), q_goal + 0.3, time_budget_s=1e-9)
    assert res.iterations == 1


# -- keep-out zones ------------------------------------------------------------------------
# (zone index, configuration inside the zone, start outside it on the same branch)
ZONES = {
    # wrist centre 0.12 m from the joint-1 axis; start at 0.21 m (shoulder lift moved)
    "shoulder": (
        0,
        [-1.365, -0.667, -2.145, -0.45, -1.941, 3.074],
        [-1.365, -0.187, -2.145, -0.45, -1.941, 3.074],
    ),
    "wrist": (1, [0.3, -1.2, 1.5, -1.9, 0.03, 0.2], [0.3, -1.2, 1.5, -1.9, 0.4, 0.2]),
    "elbow": (2, [0.0, -0.5, 0.03, -1.5, 1.3, 0.2], [0.0, -0.5, 0.4, -1.5, 1.3, 0.2]),
}
#: How close to the boundary the arm must stop: 1 mm (shoulder), 0.005 in |sin q| (wrist, elbow).
BAND = (1e-3, 5e-3, 5e-3)


@pytest.mark.parametrize("zone", list(ZONES))
def test_tracking_stops_on_the_keepout_boundary(robot, ik, zone):
    j, q_in, q_start = ZONES[zone][0], np.array(ZONES[zone][1]), np.array(ZONES[zone][2])
    assert barriers(robot, q_in)[j] < -0.02  # the exact solution lies inside the zone
    assert barriers(robot, q_start).min() > 0.05
    if zone == "shoulder":
        assert robot.shoulder_distance(q_in) == pytest.approx(0.12, abs=3e-3)

    qs = track(ik, robot.fk(q_in), q_start, 600)
    h = np.array([barriers(robot, q) for q in qs])
    assert h.min() >= 0.0  # never inside any zone, at any step, in the robot's own kinematics
    assert 0.0 <= h[-1, j] <= BAND[j]  # stopped on the boundary
    assert np.all(qs >= robot.limits.lower) and np.all(qs <= robot.limits.upper)
    np.testing.assert_allclose(qs[-1], qs[-50], atol=1e-4)  # at rest


@pytest.mark.parametrize("zone", list(ZONES))
def test_solve_toward_a_keepout_target_fails_outside_the_zone(robot, ik, zone):
    q_in, q_start = np.array(ZONES[zone][1]), np.array(ZONES[zone][2])
    res = ik.solve(robot.fk(q_in), q_start)
    assert not res.success
    assert barriers(robot, res.q).min() >= 0.0


def test_a_start_inside_a_zone_is_led_out(robot, ik):
    q_goal = np.array([0.3, -1.2, 1.5, -1.9, 0.5, 0.2])
    q_start = q_goal.copy()
    q_start[4] = 0.03  # |sin q5| = 0.03 < eps_wrist
    q = track(ik, robot.fk(q_goal), q_start, 400)[-1]
    assert barriers(robot, q).min() >= 0.0
    assert ik.step(robot.fk(q_goal), q, DT).pos_err < 1e-3


# -- joint limits and obstacles ------------------------------------------------------------
def test_joint_limit_holds_at_every_step(robot, ik):
    q_start = np.array([2 * np.pi - 0.05, -1.2, 1.5, -1.9, 1.3, 0.2])
    q_beyond = q_start.copy()
    q_beyond[0] = 2 * np.pi + 0.3  # the same pose as q1 = 0.3, but reached by going on up
    qs = track(ik, robot.fk(q_beyond), q_start, 300)
    assert np.all(qs >= robot.limits.lower) and np.all(qs <= robot.limits.upper)
    assert qs[-1, 0] == pytest.approx(robot.limits.upper[0], abs=1e-3)  # pressed on the limit


# tcp pointing down (world -z), 8.4 cm above the table top at (0.7, 0.5); 13.5 cm above the box
DOWN = np.diag([1.0, -1.0, -1.0])
ABOVE_TABLE = np.array([-1.0953176, -0.53133869, -1.68551257, -5.6371255, 1.5707922, -0.47547887])
ABOVE_BOX = np.array([0.54815224, 4.26991779, 2.15531243, -1.71284123, 1.57079633, -2.11894857])


def _inside_box(robot, p: np.ndarray) -> bool:
    box = robot.workcell.box
    return bool(np.all(np.abs(p - np.array(box.center)) < 0.5 * np.array(box.size)))


@pytest.mark.parametrize("obstacle", ["table", "box"])
def test_tcp_stays_clear_of_the_obstacles(robot, ik, obstacle):
    q_start = ABOVE_TABLE if obstacle == "table" else ABOVE_BOX
    p_start = robot.fk(q_start).translation
    p_goal = p_start.copy()
    if obstacle == "table":
        p_goal[2] = robot.workcell.table.top_z - 0.03  # 3 cm into the table
    else:
        p_goal[2] = robot.workcell.box.center[2]  # the middle of the box
    qs = track(ik, pin.SE3(DOWN, p_goal), q_start, 600)
    tcp = np.array([robot.fk(q).translation for q in qs])
    table_top = robot.workcell.table.top_z
    assert tcp[:, 2].min() >= table_top
    assert not any(_inside_box(robot, p) for p in tcp)
    assert min(min_obstacle_distance(ik, q) for q in qs[::10]) >= 0.0
    # It went down until the collision limit held it (probe + minimum distance above the top).
    top = table_top if obstacle == "table" else robot.workcell.box.center[2] + 0.075
    clearance = ik.settings.tcp_probe_radius + ik.settings.collision_min_distance
    assert tcp[-1, 2] == pytest.approx(top + clearance, abs=2e-3)


@pytest.mark.parametrize("obstacle", ["table", "box"])
def test_solve_toward_an_obstacle_ends_clear_of_it(robot, ik, obstacle):
    # Solve steps move up to 0.3 rad: farther than the collision detection distance.
    q_start = ABOVE_TABLE if obstacle == "table" else ABOVE_BOX
    p_goal = robot.fk(q_start).translation.copy()
    p_goal[2] = robot.workcell.table.top_z - 0.03 if obstacle == "table" else 0.94
    res = ik.solve(pin.SE3(DOWN, p_goal), q_start)
    assert not res.success
    assert min_obstacle_distance(ik, res.q) >= 0.0
    assert not _inside_box(robot, robot.fk(res.q).translation)


# -- the keep-out limits themselves --------------------------------------------------------
def test_barrier_values_and_gradients(robot, ik):
    rng = np.random.default_rng(3)
    for q in robot.random_configurations(20, rng):
        ik.configuration.update(q)
        for k, h_ref in zip(ik.keepouts, barriers(robot, q), strict=True):
            h, grad = k.barrier_and_gradient(ik.configuration)
            # the QP's zone is the stated one grown by MODEL_AGREEMENT
            assert h == pytest.approx(h_ref - MODEL_AGREEMENT, abs=1e-12)
            fd = np.empty(6)
            for i in range(6):
                e = np.zeros(6)
                e[i] = 1e-6
                fd[i] = (barriers(robot, q + e) - barriers(robot, q - e))[ik.keepouts.index(k)]
            np.testing.assert_allclose(grad, fd / 2e-6, atol=1e-6)
            G, hb = k.compute_qp_inequalities(ik.configuration, DT)
            np.testing.assert_allclose(G[0], -grad)
            assert hb[0] == pytest.approx(KEEP.gain * h)


def test_keepout_arguments_are_validated(ik):
    m = ik.model
    with pytest.raises(LimitDefinitionError):
        ShoulderKeepout(m, radius=-0.1)
    with pytest.raises(LimitDefinitionError):
        ShoulderKeepout(m, radius=0.15, site="nowhere")
    with pytest.raises(LimitDefinitionError):
        WristKeepout(m, eps=1.5)
    with pytest.raises(LimitDefinitionError):
        ElbowKeepout(m, eps=0.1, gain=0.0)


# -- bad input -----------------------------------------------------------------------------
def test_bad_input_is_refused(robot, ik):
    q = np.array([0.3, -1.2, 1.5, -1.9, 1.3, 0.2])
    T = robot.fk(q).homogeneous
    T_nan = T.copy()
    T_nan[0, 3] = np.nan
    q_out = q.copy()
    q_out[2] = 3.5  # beyond the elbow's +pi
    with pytest.raises(ValueError):
        ik.step(T_nan, q, DT)
    with pytest.raises(ValueError):
        ik.solve(T_nan, q)
    with pytest.raises(ValueError):
        ik.step(T, q_out, DT)
    with pytest.raises(ValueError):
        ik.solve(T, q_out)
    with pytest.raises(ValueError):
        ik.step(T, q[:5], DT)
    with pytest.raises(ValueError):
        ik.step(T[:3], q, DT)
    with pytest.raises(ValueError):
        ik.step(T, q, 0.0)
    with pytest.raises(ValueError):
        ik.solve(T, q, time_budget_s=-1.0)


# -- property: every sample of any path stays out of every zone -------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def assert_safe(robot, ik, q) -> None:
    """q outside every zone (every barrier >= 0 in the robot's own kinematics), within the
    joint limits and not touching the table or the box."""
    assert barriers(robot, q).min() >= 0.0
    assert robot.within_limits(q)
    assert min_obstacle_distance(ik, q) >= 0.0


def _clear_start(robot, ik, rng) -> np.ndarray:
    """A random configuration 2 cm or more outside every zone (m or |sin q|) and 2 cm clear
    of the table and the box."""
    while True:
        q = robot.random_configurations(1, rng)[0]
        if barriers(robot, q).min() > 0.02 and min_obstacle_distance(ik, q) > 0.02:
            return q


@settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(seed=st.integers(0, 2**31 - 1), through_axis=st.booleans())
def test_no_sample_of_a_tracked_line_enters_a_zone_leaves_the_limits_or_touches(
    robot, ik, seed, through_axis
):
    """From a random start outside the zones and clear of the table and box, the tcp is asked
    to follow a straight line at the 500 Hz control rate (0.4 m in 0.6 s, orientation kept):
    either to a random point, or straight through the joint-1 axis (the shoulder zone's
    core, where the exact solution passes inside the zone).  At every sample, measured in the
    robot's own kinematics: every barrier h >= 0 (m, |sin q|), the joints within their
    limits, the arm not touching the table or the box."""
    rng = np.random.default_rng(seed)
    q = _clear_start(robot, ik, rng)
    T0 = robot.fk(q)
    p0 = T0.translation
    if through_axis:
        o, u = robot.shoulder_axis
        r = (p0 - o) - ((p0 - o) @ u) * u  # radial offset of the tcp from the axis
        d = -r / max(np.linalg.norm(r), 1e-9)  # toward the axis, and 0.4 m past it if need be
    else:
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
    n = 300
    for k in range(1, n + 1):
        T = pin.SE3(T0.rotation, p0 + (0.4 * k / n) * d)
        q = ik.step(T, q, DT).q
        assert_safe(robot, ik, q)


def _reported_as_measured(robot, ik, res, T) -> None:
    """A step reports success exactly when the robot's own kinematics puts the tcp within the
    solver's tolerances of the target."""
    pe = np.linalg.norm(robot.fk(res.q).translation - T.translation)
    R = robot.fk(res.q).rotation
    re = np.linalg.norm(pin.log3(R.T @ T.rotation))
    tol_p, tol_r = ik.settings.tol_position, ik.settings.tol_orientation
    assert res.success == bool(pe <= tol_p and re <= tol_r)


@settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(seed=st.integers(0, 2**31 - 1), joint=st.sampled_from([4, 2]))
def test_a_path_through_the_wrist_or_elbow_singularity_is_reported_unfollowed_not_entered(
    robot, ik, seed, joint
):
    """The tcp path that a joint-space line traces through the wrist (q5 = k pi) or elbow
    (q3 = k pi) singularity, other joints of a random clear start held: on this branch the
    exact solution passes through the zone's core.  At every sample (500 Hz): every barrier
    >= 0, the joints within their limits, no contact; success is reported exactly when the
    tcp is within tolerance; and the sample whose exact solution lies at the core is reported
    unfollowed."""
    rng = np.random.default_rng(seed)
    q_a = _clear_start(robot, ik, rng)
    core = np.pi * np.round(q_a[joint] / np.pi)  # the nearest singular value of the joint
    side = rng.choice([-1.0, 1.0])
    q_a[joint] = core + side * rng.uniform(0.25, 0.5)
    if not robot.within_limits(q_a) or barriers(robot, q_a).min() <= 0.02:
        return  # the held joints put this start in another zone: nothing to test here
    if min_obstacle_distance(ik, q_a) <= 0.02:
        return
    span = 2.0 * (core - q_a[joint])  # to the mirror of the start across the core
    n = 250
    q = q_a.copy()
    for k in range(1, n + 1):
        q_exact = q_a.copy()
        q_exact[joint] += span * k / n
        T = robot.fk(q_exact)
        res = ik.step(T, q, DT)
        q = res.q
        assert_safe(robot, ik, q)
        _reported_as_measured(robot, ik, res, T)
        if k == n // 2:  # the exact solution on the core: |sin| = 0 < eps
            assert not res.success


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(seed=st.integers(0, 2**31 - 1))
def test_sliding_along_the_shoulder_boundary_while_pressing_into_it_never_enters(robot, ik, seed):
    """A start with the wrist centre 0-5 mm outside the shoulder zone; the target pose turns
    about the joint-1 axis (0.6 rad) while the tcp is drawn 50 mm toward the axis: the path
    slides along the boundary and presses into it.  At every sample: every barrier >= 0, the
    joints within their limits, no contact, success reported exactly as measured."""
    rng = np.random.default_rng(seed)
    r = KEEP.r_shoulder
    for _ in range(20_000):
        q = robot.random_configurations(1, rng)[0]
        b = barriers(robot, q)
        if 0.0 < b[0] < 0.005 and b[1:].min() > 0.02 and min_obstacle_distance(ik, q) > 0.02:
            break
    else:
        pytest.fail(f"no start found within 5 mm of the {r} m shoulder boundary")
    o, u = robot.shoulder_axis
    T0 = robot.fk(q)
    radial = (T0.translation - o) - ((T0.translation - o) @ u) * u
    inward = -radial / max(np.linalg.norm(radial), 1e-9)
    turn = rng.choice([-1.0, 1.0]) * 0.6
    n = 300
    for k in range(1, n + 1):
        s = k / n
        Rz = pin.AngleAxis(turn * s, u).matrix()
        p = o + Rz @ (T0.translation - o + 0.05 * s * inward)
        T = pin.SE3(Rz @ T0.rotation, p)
        res = ik.step(T, q, DT)
        q = res.q
        assert_safe(robot, ik, q)
        _reported_as_measured(robot, ik, res, T)


def test_the_joint_box_joins_range_and_speed_and_holds_a_zero_step():
    from qpcastle.ik.joint_box import JointBox

    box = JointBox(np.full(2, -1.0), np.full(2, 1.0), np.array([2.0, 0.5]), gain=0.95)
    lb, ub = box.bounds(np.array([0.0, 0.999]), 0.01)
    np.testing.assert_allclose(lb, [-0.02, -0.005])  # speed: v dt (rad)
    np.testing.assert_allclose(ub, [0.02, 0.95 * 0.001])  # range: 0.95 of the 1 mrad left
    lb, ub = box.bounds(np.array([-1.0, 1.0]), 0.01)  # on the range ends: no step outward
    assert lb[0] == 0.0 and ub[1] == 0.0 and ub[0] > 0.0 and lb[1] < 0.0
    with pytest.raises(ValueError, match="velocity"):
        JointBox(np.zeros(1), np.ones(1), np.zeros(1))
    with pytest.raises(ValueError, match="below"):
        JointBox(np.ones(1), np.zeros(1), np.ones(1))


def test_no_arm_geom_gets_nearer_an_obstacle_than_the_reach_bound_allows(robot, ik):
    """The bound behind skipping far pairs at the end of a step: for random configurations
    and steps up to 0.3 rad per joint, no pair's distance changes by more than R |dq|_1."""
    rng = np.random.default_rng(5)
    m = ik.model
    d0, d1 = mujoco.MjData(m), mujoco.MjData(m)
    worst = 0.0
    for _ in range(300):
        q = robot.random_configurations(1, rng)[0]
        dq = rng.uniform(-0.3, 0.3, size=6)
        d0.qpos[:], d1.qpos[:] = q, q + dq
        mujoco.mj_kinematics(m, d0)
        mujoco.mj_kinematics(m, d1)
        for a, b in ik.collision_limit.geom_id_pairs:
            change = abs(
                mujoco.mj_geomDistance(m, d1, a, b, 10.0, None)
                - mujoco.mj_geomDistance(m, d0, a, b, 10.0, None)
            )
            worst = max(worst, change / np.abs(dq).sum())
    assert 0.1 < worst <= ik._reach  # m per rad: the bound holds and is not vacuous
