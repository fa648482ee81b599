"""Timing laws: limits on the samples, rest at the path ends, on the path, near TOPP-RA, joint
moves, bad input."""

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.ik import make_solver
from qpcastle.traj import JointPath, JointTrajectory, KinematicLimits
from qpcastle.traj.settings import RuckigSettings
from qpcastle.traj.timing import (
    SpeedZone,
    check_position_limits,
    constant_speed,
    ruckig_joint_move,
    ruckig_path,
)

Q_HOME = np.array([0.0, -1.2, 1.6, -1.0, -1.5708, 0.0])  # over the table, tool down (rad)
EVAL_HZ = 1000.0
RATIO_TOL = 1e-9  # limits are met up to rounding
END_TOL = 1e-6  # rad


def grasp_pose(x: float, y: float, z: float, yaw: float) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(np.pi, 0.0, yaw), np.array([x, y, z]))


def line_path(robot, T0: pin.SE3, T1: pin.SE3, step: float = 0.005, w: float = 0.1) -> JointPath:
    """A tcp line T0 -> T1 (orientation slerped), s the combined arc length (m + w rad),
    converted by the analytic IK sample by sample."""
    ik = make_solver("analytic", robot)
    omega = pin.log3(T0.rotation.T @ T1.rotation)
    length = np.hypot(np.linalg.norm(T1.translation - T0.translation), w * np.linalg.norm(omega))
    u = np.linspace(0.0, 1.0, int(np.ceil(length / step)) + 1)
    res = ik.solve(T0, Q_HOME)
    assert res.success
    q, Q, poses = res.q, [], []
    for uk in u:
        T = pin.SE3(
            T0.rotation @ pin.exp3(uk * omega),
            (1.0 - uk) * T0.translation + uk * T1.translation,
        )
        res = ik.step(T, q, 0.01)
        assert res.success
        q = res.q
        Q.append(q)
        poses.append(T.homogeneous)
    return JointPath(u * length, np.array(Q), np.array(poses), "line")


@pytest.fixture(scope="module")
def limits(robot) -> KinematicLimits:
    return KinematicLimits.from_robot(robot, acceleration=8.0, jerk=80.0)


@pytest.fixture(scope="module")
def transfer(robot) -> JointPath:
    """A 0.6 m table-top transfer with a 52-degree turn of the gripper."""
    top = robot.workcell.table.top_z
    return line_path(
        robot, grasp_pose(0.25, 0.6, top + 0.15, 0.3), grasp_pose(0.85, 0.6, top + 0.15, 1.2)
    )


@pytest.fixture(scope="module")
def curve() -> JointPath:
    """A smooth curved joint path whose joints speed up, slow down and reverse."""
    s = np.linspace(0.0, 1.0, 41)
    amp = np.array([0.8, 0.3, -0.5, 0.6, 0.2, -1.0])
    q = Q_HOME + amp * np.sin(np.pi * s[:, None] * np.array([1.0, 2.0, 1.5, 1.0, 3.0, 0.5]))
    return JointPath(s, q, None, "curve")


@pytest.fixture(scope="module")
def transfer_traj(transfer, limits) -> JointTrajectory:
    return ruckig_path(transfer, limits, rate_hz=EVAL_HZ)


def ratios(traj: JointTrajectory, limits: KinematicLimits) -> tuple[float, float, float]:
    """Peak |qd|, |qdd| and finite-difference |jerk| over the limits."""
    jerk = np.diff(traj.qdd, axis=0) / np.diff(traj.t)[:, None]
    return (
        float(np.max(np.abs(traj.qd) / limits.velocity)),
        float(np.max(np.abs(traj.qdd) / limits.acceleration)),
        float(np.max(np.abs(jerk) / limits.jerk)),
    )


# ------------------------------------------------------------------------------------------
def test_ruckig_path_meets_every_limit_at_1khz(transfer_traj, limits):
    assert max(ratios(transfer_traj, limits)) <= 1.0 + RATIO_TOL


def test_ruckig_path_at_500hz_meets_the_limits_on_a_1khz_resampling(curve, limits):
    traj = ruckig_path(curve, limits, rate_hz=500.0)
    t = np.arange(0.0, traj.t[-1] + 1e-9, 1.0 / EVAL_HZ)
    fine = JointTrajectory(
        t,
        *(
            np.stack([np.interp(t, traj.t, x[:, j]) for j in range(6)], 1)
            for x in (traj.q, traj.qd, traj.qdd)
        ),
    )
    assert max(ratios(fine, limits)) <= 1.0 + RATIO_TOL


@pytest.mark.parametrize("method", ["topp_smoothed", "uniform"])
def test_every_method_meets_the_limits(curve, limits, method):
    traj = ruckig_path(curve, limits, rate_hz=EVAL_HZ, settings=RuckigSettings(method=method))
    assert max(ratios(traj, limits)) <= 1.0 + RATIO_TOL
    assert traj.meta["method"].startswith(method)


def test_ruckig_path_starts_and_ends_at_rest_at_the_path_ends(transfer, transfer_traj):
    traj = transfer_traj
    assert traj.t[0] == 0.0
    np.testing.assert_allclose(np.diff(traj.t), 1.0 / EVAL_HZ, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj.q[0], transfer.q[0], rtol=0, atol=END_TOL)
    np.testing.assert_allclose(traj.q[-1], transfer.q[-1], rtol=0, atol=END_TOL)
    assert np.all(traj.qd[0] == 0.0) and np.all(traj.qd[-1] == 0.0)


def test_ruckig_path_keeps_the_joints_on_the_path(transfer, transfer_traj):
    s = np.array(transfer_traj.meta["s"])
    assert s.shape == transfer_traj.t.shape
    assert np.all(np.diff(s) >= 0.0)  # never backwards along the path
    np.testing.assert_allclose(transfer(s), transfer_traj.q, rtol=0, atol=1e-9)
    # and qd is the time derivative of q (central differences, 1 kHz)
    qd_fd = np.gradient(transfer_traj.q, transfer_traj.t, axis=0)
    assert np.max(np.abs(qd_fd - transfer_traj.qd)) < 0.01  # rad/s
    assert transfer_traj.T_world_tcp.shape == (transfer_traj.t.size, 4, 4)
    np.testing.assert_allclose(transfer_traj.T_world_tcp[-1], transfer.T_world_tcp[-1])


def test_ruckig_path_within_15_percent_of_toppra(transfer, transfer_traj, limits):
    toppra = pytest.importorskip("toppra")
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    toppra.setup_logging("WARNING")
    vel = constraint.JointVelocityConstraint(np.stack([-limits.velocity, limits.velocity], 1))
    acc = constraint.JointAccelerationConstraint(
        np.stack([-limits.acceleration, limits.acceleration], 1)
    )
    grid = np.linspace(0.0, transfer.length, max(100, min(400, len(transfer.s))))
    inst = algo.TOPPRA(
        [vel, acc],
        toppra.SplineInterpolator(transfer.s, transfer.q),
        gridpoints=grid,
        parametrizer="ParametrizeConstAccel",
    )
    optimal = inst.compute_trajectory(0.0, 0.0).duration
    assert transfer_traj.duration <= 1.15 * optimal


def test_local_warps_are_shorter_than_a_global_stretch(transfer, limits):
    """Slowing a candidate only where it exceeds a limit ends sooner than stretching all of it
    (the same candidates, warps off), and meets every limit."""
    warped = ruckig_path(transfer, limits, EVAL_HZ)
    stretched = ruckig_path(transfer, limits, EVAL_HZ, RuckigSettings(warps=0))
    assert max(ratios(warped, limits)) <= 1.0 + RATIO_TOL
    assert warped.duration < 0.98 * stretched.duration


def test_a_speed_zone_caps_the_tcp_speed_and_beats_stopping_before_it(robot, limits):
    """A 0.15 m vertical descent whose last 40 mm are capped at 0.15 m/s: in the zone the tcp
    never exceeds 0.15 m/s (FK, 1 kHz), the limits hold, the end is at rest; as one move it
    is shorter than stopping 40 mm above and coming down the rest at half the limits (the
    pick's descent before blending: velocity, acceleration and jerk limits x 0.5, 0.25,
    0.125)."""
    top = robot.workcell.table.top_z
    T_top, T_mid = grasp_pose(0.3, 0.6, top + 0.17, 0.4), grasp_pose(0.3, 0.6, top + 0.06, 0.4)
    T_end = grasp_pose(0.3, 0.6, top + 0.02, 0.4)
    path = line_path(robot, T_top, T_end)
    zone = SpeedZone(path.length - 0.04, path.length, 0.15)
    traj = ruckig_path(path, limits, EVAL_HZ, zones=[zone])
    assert max(ratios(traj, limits)) <= 1.0 + RATIO_TOL
    p = np.array([robot.fk(q).translation for q in traj.q])
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) * EVAL_HZ
    in_zone = p[1:, 2] <= T_mid.translation[2] + 1e-6
    assert in_zone.sum() > 100
    assert speed[in_zone].max() <= 0.15 * 1.01  # m/s, finite differences of the FK
    assert speed[~in_zone].max() > 0.3  # and faster before it
    np.testing.assert_allclose(p[-1], T_end.translation, atol=1e-6)
    first = ruckig_path(line_path(robot, T_top, T_mid), limits, EVAL_HZ)
    slow = limits.scaled(0.5, 0.25, 0.125)
    second = ruckig_path(line_path(robot, T_mid, T_end), slow, EVAL_HZ)
    assert traj.duration < first.duration + second.duration


def test_a_speed_zone_is_validated():
    with pytest.raises(ValueError, match="max_speed"):
        SpeedZone(0.0, 0.1, 0.0)
    with pytest.raises(ValueError, match="s0 <= s1"):
        SpeedZone(0.2, 0.1, 0.1)


def test_constant_speed_at_approach_speed_is_slower_than_ruckig(transfer, transfer_traj):
    assert constant_speed(transfer, 0.5, rate_hz=EVAL_HZ).duration > transfer_traj.duration


def test_constant_speed_is_the_report_law(transfer, limits):
    traj = constant_speed(transfer, 2.0, rate_hz=EVAL_HZ, limits=limits)
    expected = np.sum(np.max(np.abs(np.diff(transfer.q, axis=0)), axis=1)) / 2.0
    assert expected <= traj.duration < expected + 1.0 / EVAL_HZ
    np.testing.assert_allclose(traj.q[[0, -1]], transfer.q[[0, -1]], rtol=0, atol=END_TOL)
    assert np.all(traj.qd[[0, -1]] == 0.0)
    assert max(ratios(traj, limits)[1:]) > 1.0  # no acceleration or jerk limit: the baseline


# ------------------------------------------------------------------------------------------
Q1 = Q_HOME + np.array([1.2, -0.4, 0.6, 0.3, 0.1, -1.5])


def test_joint_move_reaches_q1_at_rest_within_the_limits(limits):
    traj = ruckig_joint_move(Q_HOME, Q1, limits, rate_hz=EVAL_HZ)
    np.testing.assert_allclose(traj.q[0], Q_HOME, rtol=0, atol=END_TOL)
    np.testing.assert_allclose(traj.q[-1], Q1, rtol=0, atol=END_TOL)
    assert np.all(traj.qd[-1] == 0.0) and np.all(traj.qdd[-1] == 0.0)
    assert max(ratios(traj, limits)) <= 1.0 + RATIO_TOL
    assert traj.T_world_tcp is None


def test_joint_move_is_time_synchronised(limits):
    traj = ruckig_joint_move(Q_HOME, Q1, limits, rate_hz=EVAL_HZ)
    dt = 1.0 / EVAL_HZ
    for j in range(6):
        moving = np.nonzero(np.abs(traj.qd[:, j]) > 1e-6)[0]
        assert traj.t[moving[0]] <= 2 * dt  # every joint starts at once
        assert traj.t[moving[-1]] >= traj.duration - 3 * dt  # and ends with the move


def test_joint_move_outside_the_position_limits_is_refused(limits):
    q1 = Q1.copy()
    q1[2] = limits.upper[2] + 0.1
    with pytest.raises(ValueError, match="joint 3"):
        ruckig_joint_move(Q_HOME, q1, limits)


# ------------------------------------------------------------------------------------------
def test_check_position_limits_names_joint_time_and_value(limits):
    t = np.arange(3) * 0.002
    q = np.tile(Q_HOME, (3, 1))
    q[2, 1] = limits.lower[1] - 0.01
    traj = JointTrajectory(t, q, np.zeros((3, 6)), np.zeros((3, 6)))
    with pytest.raises(ValueError, match=r"joint 2 at t = 0\.0040 s is -6\.29\d+ rad, below"):
        check_position_limits(traj, limits)


def test_bad_input_is_refused(curve, limits):
    still = JointPath(np.array([0.0, 0.5, 1.0]), np.tile(Q_HOME, (3, 1)))
    with pytest.raises(ValueError, match="zero-length"):
        ruckig_path(still, limits)
    with pytest.raises(ValueError, match="zero-length"):
        constant_speed(still, 1.0)
    with pytest.raises(ValueError, match="zero-length"):
        ruckig_joint_move(Q_HOME, Q_HOME, limits)
    for rate in (0.0, -500.0, np.nan):
        with pytest.raises(ValueError, match="rate_hz"):
            ruckig_path(curve, limits, rate_hz=rate)
        with pytest.raises(ValueError, match="rate_hz"):
            ruckig_joint_move(Q_HOME, Q1, limits, rate_hz=rate)
    with pytest.raises(ValueError, match="v:"):
        constant_speed(curve, 0.0)
    with pytest.raises(ValueError, match="NaN"):
        ruckig_joint_move(np.full(6, np.nan), Q1, limits)
    with pytest.raises(ValueError, match="acceleration limit"):
        limits.scaled(acceleration=0.0)
    with pytest.raises(ValueError, match="jerk limit"):
        limits.scaled(jerk=-1.0)


def test_a_path_whose_joints_all_stop_midway_is_timed(limits):
    # q'(s) = 0 for every joint at s = 0.5: no division by zero, the limits still hold
    s = np.linspace(0.0, 1.0, 31)
    d = np.array([0.6, -0.3, 0.4, 0.2, 0.1, -0.8])
    q = Q_HOME + d * ((s[:, None] - 0.5) ** 3 + 0.125) / 0.25
    traj = ruckig_path(JointPath(s, q), limits, rate_hz=EVAL_HZ)
    assert max(ratios(traj, limits)) <= 1.0 + RATIO_TOL
    np.testing.assert_allclose(traj.q[-1], q[-1], rtol=0, atol=END_TOL)
