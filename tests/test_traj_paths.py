"""Cartesian paths: slerp orientation, arc-length sampling, transfers around the shoulder
keep-out, conversion to joint paths through the IK solvers, and refusal of bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.ik import IKSolver, make_solver
from qpcastle.ik.analytic import solve_all
from qpcastle.ik.base import pose_error
from qpcastle.traj import JointPath
from qpcastle.traj.convert import PathInfeasible, to_joint_path
from qpcastle.traj.paths import (
    MAX_SAMPLES,
    BezierPath,
    CompositePath,
    LinePath,
    grasp_pose,
    slerp,
)
from qpcastle.traj.settings import PathSettings
from qpcastle.traj.task_paths import approach_path, polyline_path, retreat_path, transfer_path

R_KEEP = 0.15  # m, the QP's shoulder keep-out (config/ik.yaml)
MM, DEG = 1e-3, np.deg2rad(1.0)


def random_pose(rng: np.random.Generator) -> pin.SE3:
    return pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(0.0, 1.0, 3))


def rotation_defects(poses: np.ndarray) -> tuple[float, float]:
    """(max |R^T R - I|, max |det R - 1|) over (M, 4, 4) poses."""
    R = poses[:, :3, :3]
    ortho = np.abs(np.einsum("mji,mjk->mik", R, R) - np.eye(3)).max()
    return float(ortho), float(np.abs(np.linalg.det(R) - 1.0).max())


def rotation_steps(poses: np.ndarray) -> np.ndarray:
    R = poses[:, :3, :3]
    return np.array([np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(R[:-1], R[1:], strict=True)])


def position_steps(poses: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)


@pytest.fixture(scope="module")
def qp(robot):
    return make_solver("qp", robot)


@pytest.fixture(scope="module")
def across(robot):
    """Vertical grasps 5 cm above the table on either side of the shoulder axis (0.5, 0.35)."""
    z = robot.workcell.table.top_z + 0.05
    return grasp_pose(0.15, 0.35, z, 0.3), grasp_pose(0.85, 0.35, z, 0.3)


@pytest.fixture(scope="module")
def q_start(robot, across):
    """Elbow-up branch (wrist above the forearm) at the start of the transfer."""
    Q, valid = solve_all(robot, across[0].homogeneous)
    q = Q.reshape(8, 6)[0]
    assert valid.reshape(8)[0]
    return q


@pytest.fixture(scope="module")
def transfer_joint_path(robot, qp, across, q_start):
    path = transfer_path(robot, *across, lift=0.25, r_keepout=R_KEEP)
    return path, to_joint_path(path, qp, q_start)


# -- orientation ---------------------------------------------------------------------------
def test_slerp_endpoints_are_exact_and_rotations_proper(rng):
    for _ in range(5):
        T0, T1 = random_pose(rng), random_pose(rng)
        assert np.array_equal(slerp(T0.rotation, T1.rotation, 0.0), T0.rotation)
        assert np.array_equal(slerp(T0.rotation, T1.rotation, 1.0), T1.rotation)
        s, poses = LinePath(T0, T1).sample(0.01, 0.02)
        assert np.array_equal(poses[0], T0.homogeneous)
        assert np.array_equal(poses[-1], T1.homogeneous)
        ortho, det = rotation_defects(poses)
        assert ortho < 1e-12 and det < 1e-12


def test_slerp_takes_the_shortest_arc():
    R0 = np.eye(3)
    R1 = pin.exp3(np.array([0.0, 0.0, np.deg2rad(300.0)]))  # = -60 degrees about z
    mid = slerp(R0, R1, 0.5)
    assert np.allclose(pin.log3(mid), [0.0, 0.0, np.deg2rad(-30.0)], atol=1e-12)
    _, poses = LinePath(pin.SE3(R0, np.zeros(3)), pin.SE3(R1, np.ones(3))).sample(0.01, 0.01)
    assert rotation_steps(poses).sum() == pytest.approx(np.deg2rad(60.0), abs=1e-9)


# -- sampling ------------------------------------------------------------------------------
def test_line_samples_respect_both_steps_and_hit_the_ends():
    T0 = grasp_pose(0.2, 0.5, 1.0, 0.0)
    T1 = pin.SE3(T0.rotation @ pin.exp3(np.array([0.3, -1.0, 0.2])), np.array([0.3, 0.55, 1.05]))
    line = LinePath(T0, T1)
    for step_pos, step_ang in ((0.005, 0.05), (0.05, 0.002), (0.01, 0.01)):
        s, poses = line.sample(step_pos, step_ang, angle_weight=0.1)
        assert position_steps(poses).max() <= step_pos + 1e-12
        assert rotation_steps(poses).max() <= step_ang + 1e-12
        assert np.array_equal(poses[0], T0.homogeneous) and np.array_equal(
            poses[-1], T1.homogeneous
        )
        assert np.all(np.diff(s) > 0) and s[0] == 0.0
        assert s[-1] == pytest.approx(np.hypot(line.length, 0.1 * line.angle), rel=1e-12)


def test_reorientation_in_place_is_sampled_by_angle():
    T0 = grasp_pose(0.4, 0.6, 1.0, 0.0)
    T1 = grasp_pose(0.4, 0.6, 1.0, np.deg2rad(90.0))
    line = LinePath(T0, T1)
    s, poses = line.sample(0.005, 0.05, angle_weight=0.1)
    assert line.length == 0.0 and np.allclose(line.tangent(0.5), 0.0)
    assert rotation_steps(poses).max() <= 0.05 + 1e-12
    assert s[-1] == pytest.approx(0.1 * np.pi / 2, rel=1e-12)


def test_bezier_samples_are_equally_spaced_in_arc_length():
    # Control points bunched at the start: uniform in t would be far from uniform in length.
    T0, T1 = grasp_pose(0.1, 0.3, 1.0, 0.0), grasp_pose(0.8, 0.6, 1.0, 1.0)
    C = np.array([[0.1, 0.3, 1.0], [0.12, 0.31, 1.05], [0.6, 0.9, 1.3]])
    bez = BezierPath(T0, T1, C)
    chords_t = np.linalg.norm(np.diff(bez.curve(np.linspace(0, 1, 200)), axis=0), axis=1)
    assert chords_t.max() > 1.5 * chords_t.min()  # the test curve is non-uniform in t
    s, poses = bez.sample(0.005, 0.05)
    d = position_steps(poses)
    assert d.max() <= 0.005 + 1e-12
    assert np.abs(d / d.mean() - 1.0).max() < 0.10
    assert np.array_equal(poses[0], T0.homogeneous) and np.array_equal(poses[-1], T1.homogeneous)
    assert bez.length == pytest.approx(d.sum(), rel=1e-4)  # chords of 5 mm: sum ~ length


def test_bezier_with_repeated_control_points_samples_and_has_a_tangent():
    T0, T1 = grasp_pose(0.2, 0.4, 1.0, 0.0), grasp_pose(0.7, 0.4, 1.0, 0.0)
    p0, p1 = T0.translation, T1.translation
    bez = BezierPath(T0, T1, np.stack([p0, p0, p1, p1]))  # c'(0) = c'(1) = 0
    s, poses = bez.sample(0.01, 0.05)
    assert np.all(np.diff(s) > 0) and np.abs(position_steps(poses) / 0.01 - 1).max() < 0.1
    assert np.allclose(bez.tangent(0.0), [1.0, 0.0, 0.0], atol=1e-6)


# -- transfers around the shoulder ---------------------------------------------------------
def test_straight_line_across_the_table_would_cross_the_keepout(robot, across):
    _, poses = LinePath(*across).sample(0.005, 0.05)
    assert robot.distance_to_shoulder_axis(poses[:, :3, 3]).min() < R_KEEP


def test_transfer_keeps_the_wrist_centre_outside_the_keepout(robot, qp, transfer_joint_path):
    path, jp = transfer_joint_path
    assert jp.kind == "bezier" and len(jp.s) > 100
    rho = np.array([robot.shoulder_distance(q) for q in jp.q])
    assert rho.min() >= R_KEEP + 0.02  # m: the curve clears the zone by half the 5 cm margin
    barriers = np.array([qp.barriers(q) for q in jp.q])
    assert barriers.min() >= 0.0  # no keep-out (shoulder, wrist, elbow) entered
    assert all(robot.within_limits(q) for q in jp.q)
    assert jp.T_world_tcp[:, 2, 3].min() >= path.start.translation[2] - 1e-12  # never below


def test_joint_path_reproduces_the_cartesian_path(robot, transfer_joint_path):
    path, jp = transfer_joint_path
    for q, T in zip(jp.q, jp.T_world_tcp, strict=True):
        F = robot.fk(q)
        assert np.linalg.norm(F.translation - T[:3, 3]) < 1 * MM
        assert np.linalg.norm(pin.log3(F.rotation.T @ T[:3, :3])) < 0.5 * DEG
    s_mid = 0.5 * (jp.s[1:] + jp.s[:-1])
    for s, q in zip(s_mid, jp(s_mid), strict=True):
        F, T = robot.fk(q), path.pose(s / jp.length)  # one piece: u = s / S
        assert np.linalg.norm(F.translation - T.translation) < 1 * MM
        assert np.linalg.norm(pin.log3(F.rotation.T @ T.rotation)) < 0.5 * DEG


def test_analytic_solver_converts_the_same_path(robot, across, q_start, transfer_joint_path):
    path, jp_qp = transfer_joint_path
    jp = to_joint_path(path, make_solver("analytic", robot), q_start)
    # same branch, same samples: the QP stops within track_tol (0.1 mm, 0.1 mrad) of each
    # sample, the closed form is exact
    assert np.abs(jp.q - jp_qp.q).max() < 1e-3  # rad
    tol = PathSettings().track_tol
    for q, T in zip(jp_qp.q, jp_qp.T_world_tcp, strict=True):
        pe, re = pose_error(robot.fk(q), pin.SE3(T))
        assert pe <= tol[0] * 1.0001 and re <= tol[1] * 1.0001


def test_straight_line_through_the_keepout_is_refused_before_moving(robot, qp, across, q_start):
    with pytest.raises(PathInfeasible) as info:
        to_joint_path(LinePath(*across), qp, q_start)
    err = info.value
    assert err.reason == "tracking error" and 0 < err.index
    assert err.barriers is not None and abs(err.barriers[0]) < 1 * MM  # stopped on the boundary
    assert err.pos_err > 1 * MM


@pytest.mark.parametrize(
    "a, b", [((0.2, 0.6), (0.8, 0.1 + 0.15)), ((0.5, 0.75), (0.45, 0.15)), ((0.9, 0.5), (0.1, 0.3))]
)
def test_transfers_past_the_axis_go_round_it(robot, a, b):
    z = robot.workcell.table.top_z + 0.05
    T0, T1 = grasp_pose(*a, z, 0.0), grasp_pose(*b, z, 1.2)
    _, line = LinePath(T0, T1).sample(0.005, 0.05)
    assert robot.distance_to_shoulder_axis(line[:, :3, 3]).min() < R_KEEP
    path = transfer_path(robot, T0, T1, r_keepout=R_KEEP, margin=0.05)
    _, poses = path.sample(0.005, 0.05)
    # Vertical tool: the wrist centre is straight above the tcp.
    assert robot.distance_to_shoulder_axis(poses[:, :3, 3]).min() >= R_KEEP + 0.025 - 1e-9
    assert np.allclose(path.tangent(0.0), [0, 0, 1]) and np.allclose(path.tangent(1.0), [0, 0, -1])


def test_transfer_refuses_an_end_inside_the_keepout(robot):
    z = robot.workcell.table.top_z + 0.05
    with pytest.raises(ValueError, match="inside the 0.150 m keep-out"):
        transfer_path(robot, grasp_pose(0.55, 0.35, z, 0.0), grasp_pose(0.9, 0.35, z, 0.0))


def test_transfer_far_from_the_axis_is_the_plain_lifted_cubic(robot):
    z = robot.workcell.table.top_z + 0.05
    path = transfer_path(robot, grasp_pose(0.1, 0.7, z, 0.0), grasp_pose(0.9, 0.7, z, 0.5))
    assert path.degree == 3
    assert np.allclose(path.control_polygon[1], [0.1, 0.7, z + 0.25])


@pytest.mark.parametrize("lift", [0.08, 0.25])
def test_a_transfer_lands_straight_down_onto_studs(robot, lift):
    """A held block's cells take the studs below over their last 19.5 mm: the plain cubic
    still moves sideways there (more, the lower its lift), the landing line does not, and the
    tcp is at its final orientation all the way down."""
    z = robot.workcell.table.top_z + 0.08
    T0, T1 = grasp_pose(0.18, 0.64, z, 0.0), grasp_pose(0.78, 0.62, z, np.pi / 2)

    def sideways_mm(path, dz: float) -> tuple[float, float]:
        """Largest horizontal distance from T1 (mm) and rotation from it (deg) over the
        samples lower than ``dz`` above T1."""
        _, poses = path.sample(0.001, 0.01)
        low = poses[poses[:, 2, 3] < z + dz]
        low = low[np.linalg.norm(low[:, :2, 3] - T1.translation[:2], axis=1) < 0.1]
        off = np.linalg.norm(low[:, :2, 3] - T1.translation[:2], axis=1).max()
        ang = max(np.linalg.norm(pin.log3(T1.rotation.T @ P[:3, :3])) for P in low)
        return 1e3 * off, np.rad2deg(ang)

    plain = transfer_path(robot, T0, T1, lift)
    off, ang = sideways_mm(plain, 0.02)
    assert off > (1.0 if lift > 0.1 else 8.0)  # 0.6 m D z^2 / (3 lift^2): 1.3 / 12.5 mm
    assert ang > 0.5
    landed = transfer_path(robot, T0, T1, lift, rise=0.025, land=0.025)
    off, ang = sideways_mm(landed, 0.025)
    assert off < 1e-6 and ang < 1e-6
    _, poses = landed.sample(0.001, 0.01)
    start = poses[np.linalg.norm(poses[:, :3, 3] - T0.translation, axis=1) < 0.025]
    assert np.allclose(start[:, :2, 3], T0.translation[:2], atol=1e-9)  # straight up first
    assert np.allclose(landed.joint_angles(), 0.0, atol=1e-9)  # tangent-continuous
    with pytest.raises(ValueError, match="land must be a non-negative length"):
        transfer_path(robot, T0, T1, lift, land=-0.01)


def test_an_eased_turn_starts_and_ends_at_zero_rate(robot):
    """Slerped by 3u^2 - 2u^3, a 90-degree turn has done 0.12 % of itself 2 % along the path
    (by arc length u, 2 %), half of it at the middle, and all of it at the end."""
    z = robot.workcell.table.top_z + 0.08
    T0, T1 = grasp_pose(0.18, 0.64, z, 0.0), grasp_pose(0.78, 0.62, z, np.pi / 2)

    def turned(path, u: float) -> float:
        return np.linalg.norm(pin.log3(T0.rotation.T @ path.pose(u).rotation)) / (np.pi / 2)

    plain, eased = transfer_path(robot, T0, T1), transfer_path(robot, T0, T1, eased=True)
    assert turned(plain, 0.02) == pytest.approx(0.02, abs=1e-6)
    assert turned(eased, 0.02) == pytest.approx(3 * 0.02**2 - 2 * 0.02**3, abs=1e-6)
    assert turned(eased, 0.5) == pytest.approx(0.5, abs=1e-6)
    assert 1.0 - turned(eased, 0.98) == pytest.approx(turned(eased, 0.02), abs=1e-6)
    assert np.allclose(eased.pose(1.0).rotation, T1.rotation)
    _, poses = eased.sample(0.005, 0.05)  # sampled 1.5 times as finely in angle
    R = poses[:, :3, :3]
    steps = [np.linalg.norm(pin.log3(R[k].T @ R[k + 1])) for k in range(len(R) - 1)]
    assert max(steps) <= 0.05 + 1e-9


# -- composition ---------------------------------------------------------------------------
def test_composite_of_retreat_transfer_approach_is_continuous(robot, across):
    up0 = retreat_path(across[0], 0.05)
    down1 = approach_path(across[1], 0.05)
    mid = transfer_path(robot, up0.end, down1.start)
    path = CompositePath([up0, mid, down1])
    assert np.allclose(path.joint_angles(), 0.0, atol=1e-9)  # vertical in, vertical out
    s, poses = path.sample(0.005, 0.05)
    assert np.all(np.diff(s) > 0)
    assert position_steps(poses).min() > 0.0  # no repeated pose at the joints
    assert np.array_equal(poses[0], across[0].homogeneous)
    assert np.array_equal(poses[-1], across[1].homogeneous)
    assert s[-1] == pytest.approx(sum(p.sample(0.005, 0.05)[0][-1] for p in path.pieces))
    assert path.kind == "composite"


def test_composite_refuses_a_gap():
    a = LinePath(grasp_pose(0.2, 0.5, 1.0, 0.0), grasp_pose(0.3, 0.5, 1.0, 0.0))
    b = LinePath(grasp_pose(0.3, 0.5, 1.0 + 1e-6, 0.0), grasp_pose(0.4, 0.5, 1.0, 0.0))
    with pytest.raises(ValueError, match="piece 0 ends"):
        CompositePath([a, b])
    with pytest.raises(ValueError, match="at least one piece"):
        CompositePath([])


# -- bad input -----------------------------------------------------------------------------
def test_nan_and_improper_poses_are_refused():
    good = grasp_pose(0.2, 0.5, 1.0, 0.0)
    bad = good.homogeneous.copy()
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        LinePath(bad, good)
    with pytest.raises(ValueError, match="NaN"):
        BezierPath(good, bad, [[0.3, 0.5, 1.1]])
    with pytest.raises(ValueError, match="NaN"):
        BezierPath(good, grasp_pose(0.4, 0.5, 1.0, 0.0), [[0.3, np.nan, 1.1]])
    skew = good.homogeneous.copy()
    skew[:3, :3] *= 1.01
    with pytest.raises(ValueError, match="orthonormal"):
        LinePath(good, skew)
    with pytest.raises(ValueError, match="finite"):
        grasp_pose(0.2, np.nan, 1.0, 0.0)


def test_zero_length_paths_are_refused():
    T = grasp_pose(0.2, 0.5, 1.0, 0.3)
    with pytest.raises(ValueError, match="zero-length line"):
        LinePath(T, T.copy())
    with pytest.raises(ValueError, match="zero-length bezier"):
        BezierPath(T, T, [T.translation, T.translation])
    with pytest.raises(ValueError, match=r"waypoints 1 -> 2: zero-length line"):
        polyline_path([grasp_pose(0.1, 0.5, 1.0, 0.0), T, T, grasp_pose(0.4, 0.5, 1.0, 0.0)])


@pytest.mark.parametrize(
    "steps",
    [
        (0.0, 0.05, 0.1),
        (-0.01, 0.05, 0.1),
        (0.005, 0.0, 0.1),
        (np.nan, 0.05, 0.1),
        (0.005, 0.05, 0.0),
        (0.005, np.inf, 0.1),
    ],
)
def test_bad_steps_are_refused(steps):
    line = LinePath(grasp_pose(0.2, 0.5, 1.0, 0.0), grasp_pose(0.4, 0.5, 1.0, 0.0))
    with pytest.raises(ValueError, match="positive finite"):
        line.sample(*steps)


def test_tiny_steps_fail_fast_instead_of_looping():
    bez = BezierPath(
        grasp_pose(0.2, 0.5, 1.0, 0.0), grasp_pose(0.8, 0.5, 1.0, 0.0), [[0.5, 0.9, 1.2]]
    )
    with pytest.raises(ValueError, match=f"more than {MAX_SAMPLES}"):
        bez.sample(1e-9, 0.05)
    with pytest.raises(ValueError, match=f"more than {MAX_SAMPLES}"):
        bez.sample(1e-310, 0.05)
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        bez.pose(np.nan)


def test_q_start_away_from_the_path_start_is_refused(robot, qp, across, q_start):
    path = LinePath(grasp_pose(0.15, 0.40, 1.0, 0.3), across[0])
    with pytest.raises(PathInfeasible, match="q_start does not reach") as info:
        to_joint_path(path, qp, q_start)
    assert info.value.index == 0 and info.value.reason == "start"


class _FlippingIK(IKSolver):
    """Exact IK that jumps to another branch after the first sample (a misbehaving solver)."""

    name = "flipping"

    def __init__(self, robot):
        super().__init__(robot)
        self.calls = 0

    def solve(self, T_target, q_init):  # pragma: no cover - unused
        raise NotImplementedError

    def step(self, T_target, q_current, dt):
        self.calls += 1
        Q, valid = solve_all(self.robot, pin.SE3(T_target).homogeneous)
        Q, valid = Q.reshape(8, 6), valid.reshape(8)
        d = np.abs(Q - q_current).max(axis=1)
        pick = (
            np.argmin(np.where(valid, d, np.inf))
            if self.calls == 1
            else np.argmax(np.where(valid, d, -np.inf))
        )
        k = int(pick)
        return self._result(Q[k], pin.SE3(T_target), 0, (1e-9, 1e-9))


def test_a_branch_flip_is_refused(robot, across, q_start):
    path = LinePath(across[0], grasp_pose(0.15, 0.45, across[0].translation[2], 0.3))
    with pytest.raises(PathInfeasible, match="branch flip") as info:
        to_joint_path(path, _FlippingIK(robot), q_start)
    assert info.value.index == 2


def test_default_solver_needs_a_robot(across, q_start, robot):
    path = retreat_path(across[0], 0.05)
    with pytest.raises(ValueError, match="give a solver"):
        to_joint_path(path, None, q_start)
    jp = to_joint_path(path, None, q_start, robot=robot)
    assert isinstance(jp, JointPath) and jp.kind == "line"
    assert np.array_equal(jp.q[0], q_start)


def test_an_eased_curve_between_lines_has_no_kink_in_its_path_parameter(robot):
    """A transfer between vertical lines turning the gripper 1.2 rad: at both junctions the
    path parameter advances with the position alone on either side (its rate per metre of
    tcp travel matches to 1 %), and along the curve it is the local combined arc length
    (metres + angle_weight x radians) of the samples, so q(s) has no kink where the turn
    starts and ends at rest."""
    from qpcastle.traj import task_paths as TP

    top = robot.workcell.table.top_z
    T0 = pin.SE3(pin.rpy.rpyToMatrix(np.pi, 0.0, 0.2), np.array([0.3, 0.6, top + 0.05]))
    T1 = pin.SE3(pin.rpy.rpyToMatrix(np.pi, 0.0, 1.4), np.array([0.8, 0.65, top + 0.08]))
    path = TP.transfer_path(robot, T0, T1, 0.12, rise=0.025, land=0.025)
    s, poses = path.sample(0.005, 0.05, 0.1)
    p = poses[:, :3, 3]
    dp = np.linalg.norm(np.diff(p, axis=0), axis=1)
    R = poses[:, :3, :3]
    dth = np.array([np.linalg.norm(pin.log3(a.T @ b)) for a, b in zip(R[:-1], R[1:], strict=True)])
    rate = np.diff(s) / dp  # s per metre of travel
    k1 = int(np.searchsorted(s, 0.025 - 1e-9))  # the end of the rise
    k2 = int(np.searchsorted(s, s[-1] - 0.025 - 1e-9))  # the start of the landing
    for k in (k1, k2):
        assert abs(rate[k] / rate[k - 1] - 1.0) < 0.01
    np.testing.assert_allclose(np.diff(s), np.hypot(dp, 0.1 * dth), rtol=2e-3)
