"""Low transfers: what the gripper and a held block must clear, and the lift a transfer picks
over the blocks the supervisor knows of (lengths in m)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from motion_helpers import qp_motion

from qpcastle.model import RobotModel
from qpcastle.model.blocks import BLOCK_CLASSES
from qpcastle.perception.types import BlockObservation
from qpcastle.sim import World
from qpcastle.sim.robot_io import SimArm
from qpcastle.supervisor.clearance import Carried, Obstacle, clears, shared_volume
from qpcastle.supervisor.world import distinct
from qpcastle.traj.paths import grasp_pose
from qpcastle.traj.task_paths import transfer_path

ROBOT = RobotModel()
Z0 = ROBOT.workcell.table.top_z


def _upright(name: str, x: float, y: float, yaw: float = 0.0, z: float = Z0) -> pin.SE3:
    return pin.SE3(pin.utils.rotate("z", yaw), np.array([x, y, z]))


def test_obstacle_footprint_and_top_follow_the_block():
    b = BLOCK_CLASSES["X1-Y4-Z2"]
    ob = Obstacle.of_block("X1-Y4-Z2", _upright("X1-Y4-Z2", 0.6, 0.7, np.deg2rad(30)))
    assert np.allclose(np.sort(ob.half), np.sort(0.5 * np.array(b.size[:2])), atol=1e-9)
    assert np.allclose(ob.xy, [0.6, 0.7], atol=1e-9)
    assert ob.top == pytest.approx(Z0 + b.height)
    # lying on its side: the 57 mm height becomes a footprint extent, the top 31 mm up
    R = pin.utils.rotate("x", np.pi / 2)
    side = Obstacle.of_block("X1-Y1-Z2", pin.SE3(R, np.array([0.6, 0.7, Z0 + 0.0155])))
    assert max(side.half) == pytest.approx(0.5 * BLOCK_CLASSES["X1-Y1-Z2"].height)
    assert side.top == pytest.approx(Z0 + 0.031, abs=1e-9)


@pytest.mark.parametrize(("dx", "overlap"), [(0.020, True), (0.026, False), (0.040, False)])
def test_footprints_overlap_only_by_more_than_the_shrink(dx, overlap):
    """Two X1-Y1-Z2 (31 mm) side by side, the second turned 45 deg: with 5 mm taken off each
    side they overlap while their centres are less than 21 mm (+ the turned half diagonal)
    apart."""
    a = Obstacle.of_block("X1-Y1-Z2", _upright("X1-Y1-Z2", 0.6, 0.7))
    b = Obstacle.of_block("X1-Y1-Z2", _upright("X1-Y1-Z2", 0.6 + dx, 0.7, np.pi / 4))
    # a's side at 15.5 - 5 mm, b's corner at dx - (15.5 - 5) sqrt(2)
    assert a.overlaps(b, 0.005) == (0.0105 > dx - 0.0105 * np.sqrt(2))
    assert a.overlaps(b, 0.005) == overlap


def test_the_pads_must_pass_above_a_tower_top_not_beside_it():
    """An X2-Y2-Z2 tower 64 mm wide, the gripper open to 55 mm: its pads pass over it."""
    tower = Obstacle(np.array([0.6, 0.7]), np.eye(2), np.array([0.032, 0.032]), Z0 + 0.15)
    grip = Carried.gripper(0.055)

    def tcp_at(x, y, z):  # vertical tcp (z down), pad tips 12 mm below it
        return grasp_pose(x, y, z, 0.0).homogeneous[None]

    over = Z0 + 0.15 + 0.012  # pad tips level with the tower top
    assert not clears(tcp_at(0.6, 0.7, over + 0.02), grip, [tower], 0.025, 0.005)
    assert clears(tcp_at(0.6, 0.7, over + 0.03), grip, [tower], 0.025, 0.005)
    # beside it (housing 65 mm half width, footprint 32 mm, margin 5 mm): clear at any height
    assert clears(tcp_at(0.6 + 0.105, 0.7, Z0 + 0.05), grip, [tower], 0.025, 0.005)
    assert not clears(tcp_at(0.6 + 0.10, 0.7, Z0 + 0.05), grip, [tower], 0.025, 0.005)
    # a held X1-Y1-Z2 hangs 45 mm below the tcp: the same pose no longer clears
    held = grip.holding("X1-Y1-Z2", pin.SE3(pin.utils.rotate("x", np.pi), np.array([0, 0, 0.045])))
    assert not clears(tcp_at(0.6, 0.7, over + 0.03), held, [tower], 0.025, 0.005)


@pytest.fixture(scope="module")
def motion():
    return qp_motion(ROBOT, SimArm(World(ROBOT)))


@pytest.mark.parametrize("tower_height", [0.0, 0.075, 0.1125])
def test_transfer_lift_clears_what_stands_between(motion, tower_height):
    """From above a block at (0.45, 0.75) to a place at (0.85, 0.65) over a tower of
    X1-Y1-Z2 halfway: the lowest lift whose curve keeps the held block 25 mm over the tower."""
    T0 = grasp_pose(0.45, 0.75, Z0 + 0.03, 0.0)
    T1 = grasp_pose(0.85, 0.65, Z0 + 0.03, 0.0)
    held = Carried.gripper(0.031).holding(
        "X1-Y1-Z2", pin.SE3(pin.utils.rotate("x", np.pi), np.array([0.0, 0.0, 0.045]))
    )
    obstacles = []
    if tower_height > 0:
        n = int(round(tower_height / 0.0375))
        obstacles = [
            Obstacle.of_block("X1-Y1-Z2", _upright("X1-Y1-Z2", 0.65, 0.70, z=Z0 + 0.0375 * k))
            for k in range(n)
        ]
    s = motion.traj.path
    ok = [
        h
        for h in (*s.low_lifts, s.bezier_lift)
        if motion._clears(transfer_path(ROBOT, T0, T1, h), held, obstacles, s.obstacle_clearance)
    ]
    lowest = min(ok)
    if tower_height == 0.0:
        assert lowest == min(s.low_lifts)
        return
    assert lowest > min(s.low_lifts)
    # where the curve passes over the tower's centre, the held block's bottom (45 mm below
    # the tcp) is 25 mm above the tower's top (its studs)
    _, poses = transfer_path(ROBOT, T0, T1, lowest).sample(0.002, 0.05)
    p = poses[:, :3, 3]
    k = np.argmin(np.linalg.norm(p[:, :2] - [0.65, 0.70], axis=1))
    top = max(ob.top for ob in obstacles)
    assert p[k, 2] - 0.045 >= top + s.obstacle_clearance - 1e-6


def _tilted(x: float, y: float, shift: float = 0.0) -> pin.SE3:
    """A block tilted 40 deg about its x axis, moved ``shift`` along its own y (its length)."""
    R = pin.utils.rotate("x", np.deg2rad(40.0))
    return pin.SE3(R, np.array([x, y, Z0 + 0.01]) + shift * R[:, 1])


@pytest.mark.parametrize(
    "shift, shared",
    [(0.0, True), (0.033, True), (0.070, False)],
)
def test_two_fits_of_one_block_share_its_volume(shift, shared):
    """Towers 130: a far tilted X1-Y2-Z2-TWINFILLET fitted twice, 33 mm apart along its 63 mm
    length: the two poses share a large part of the body; 70 mm apart they share none."""
    name = "X1-Y2-Z2-TWINFILLET"
    a, b = _tilted(0.9, 0.5), _tilted(0.9, 0.5, shift)
    f = shared_volume(name, a, name, b)
    assert (f >= 0.2) == shared, f
    if shift == 0.0:
        assert f == 1.0


def test_a_stack_and_neighbours_share_no_volume():
    """Bodies only: the block stacked on another (studs nested in its body) and two blocks
    side by side, touching, share nothing."""
    lower = _upright("X1-Y2-Z2", 0.6, 0.6)
    upper = _upright("X1-Y2-Z2", 0.6, 0.6, z=Z0 + BLOCK_CLASSES["X1-Y2-Z2"].size[2])
    beside = _upright("X1-Y2-Z2", 0.6 + BLOCK_CLASSES["X1-Y2-Z2"].size[0], 0.6)
    for other in (upper, beside):
        assert shared_volume("X1-Y2-Z2", lower, "X1-Y2-Z2", other) == 0.0
        assert shared_volume("X1-Y2-Z2", other, "X1-Y2-Z2", lower) == 0.0


def test_one_block_seen_twice_is_kept_once():
    """The two observations of towers 130's far block (33 mm apart): the more confident one
    is kept, and so is a third block 0.2 m away."""
    name = "X1-Y2-Z2-TWINFILLET"

    def seen(T, conf):
        return BlockObservation(name, "tilted_0", T, conf, 0.9, 0.5, 1.0, 300)

    a, b = seen(_tilted(0.9, 0.5), 0.10), seen(_tilted(0.9, 0.5, 0.033), 0.17)
    far = seen(_tilted(0.7, 0.5), 0.05)
    kept = distinct([a, b, far])
    assert len(kept) == 2 and kept[0] is b and kept[1] is far


def test_a_joint_move_must_clear_the_table_and_the_box(motion):
    """The fallback transfer's joint move is checked against the table top and the box (top
    149 mm above the table) as obstacles: the open gripper's pad tips (12 mm past the tcp)
    must stay 25 mm above each."""
    cell = list(motion._cell)
    grip = Carried.gripper(0.055)
    gap = motion.traj.path.obstacle_clearance
    box = ROBOT.workcell.box
    box_top = box.center[2] + 0.5 * box.size[2]

    def tcp_at(x, y, z):
        return grasp_pose(x, y, z, 0.0).homogeneous[None]

    assert not clears(tcp_at(0.6, 0.6, Z0 + 0.012 + gap - 0.003), grip, cell, gap, 0.005)
    assert clears(tcp_at(0.6, 0.6, Z0 + 0.012 + gap + 0.003), grip, cell, gap, 0.005)
    x, y = box.center[0], box.center[1]
    assert not clears(tcp_at(x, y, box_top + 0.012 + gap - 0.003), grip, cell, gap, 0.005)
    assert clears(tcp_at(x, y, box_top + 0.012 + gap + 0.003), grip, cell, gap, 0.005)


def _planned_lift(motion, monkeypatch, T0, T1, obstacles, **kw) -> float:
    """The lift of the transfer ``motion`` would run from ``T0`` to ``T1`` holding an
    X1-Y1-Z2 45 mm below the tcp, with ``obstacles`` known (nothing is executed)."""
    from qpcastle.ik.analytic import solve_all

    Q, valid = solve_all(ROBOT, T0)
    q0 = next(Q[0, k] for k in range(8) if valid[0, k] and motion._goal_ok(Q[0, k]))
    motion.arm.world.set_arm_qpos(q0)
    got = {}
    monkeypatch.setattr(motion, "_run", lambda traj, gw, kind, note="": got.update(note=note))
    monkeypatch.setattr(motion, "obstacles", lambda: obstacles)
    held = Carried.gripper(0.031).holding(
        "X1-Y1-Z2", pin.SE3(pin.utils.rotate("x", np.pi), np.array([0.0, 0.0, 0.045]))
    )
    motion.transfer(T1, carried=held, **kw)
    return float(got["note"].split("lift ")[1].split(" m")[0])


def test_the_carried_block_where_it_was_seen_is_left_out(motion, monkeypatch):
    """The supervisor still knows the held block where it was picked: as an obstacle it
    holds every curve from there at the default lift (the held block starts inside it),
    unless the transfer leaves it out; another block beside the curve does not."""
    T0 = grasp_pose(0.45, 0.75, Z0 + 0.03, 0.0)
    T1 = grasp_pose(0.85, 0.65, Z0 + 0.03, 0.0)
    itself = Obstacle.of_block("X1-Y1-Z2", _upright("X1-Y1-Z2", 0.45, 0.75))
    aside = Obstacle.of_block("X1-Y1-Z2", _upright("X1-Y1-Z2", 0.45, 0.55))
    s = motion.traj.path
    known = [itself, aside]
    assert _planned_lift(motion, monkeypatch, T0, T1, known) == pytest.approx(s.bezier_lift)
    low = _planned_lift(motion, monkeypatch, T0, T1, known, skip=itself.matches)
    assert low == pytest.approx(min(s.low_lifts))


def test_a_landing_line_takes_the_faster_of_low_and_default_lift(motion, monkeypatch):
    """Onto a 25 mm landing line the lowest lift that clears and the default lift are both
    timed (a low curve bends sharply onto the line, which it meets at speed) and the faster
    is taken; without the line only the lowest that clears is.  0.48 m and 0.1 m moves."""
    s = motion.traj.path
    z = Z0 + 0.06
    far = grasp_pose(0.30, 0.70, z, 0.0), grasp_pose(0.78, 0.62, z + 0.04, 0.0)
    near = grasp_pose(0.50, 0.75, z, 0.0), grasp_pose(0.60, 0.70, z + 0.04, 0.0)
    real = motion._convert
    for ends, kw in ((far, {"land": s.landing}), (near, {"land": s.landing}), (far, {})):
        timed = []

        def convert(path, *a, _timed=timed, **k):
            traj = real(path, *a, **k)
            _timed.append(traj.duration)
            return traj

        monkeypatch.setattr(motion, "_convert", convert)
        lift = _planned_lift(motion, monkeypatch, *ends, [], **kw)
        if kw:
            assert len(timed) == 2  # min(low_lifts) and bezier_lift
            assert lift == pytest.approx(
                min(s.low_lifts) if timed[0] <= timed[1] else s.bezier_lift
            )
        else:
            assert len(timed) == 1 and lift == pytest.approx(min(s.low_lifts))


def test_the_fallback_joint_move_is_refused_where_it_sweeps_the_arm_into_the_table(motion):
    """Castle 111: from above a block turned near the table's corner, to a tilted grasp at
    (0.016, 0.482): the only joint move at the safe height flips the shoulder and the elbow
    (2.6 rad of the base) and sweeps wrist 1 through the table (26 contacts in the run).  The
    tcp's cloud cleared the table; the arm's links did not.  It is refused before it runs."""
    from qpcastle.supervisor.motion import MotionError

    q_start = np.array([0.5784, -1.8905, -1.0167, 1.3365, 1.5708, 5.6131])
    R = np.array([[0.0849, -0.7046, 0.7046], [-0.9964, -0.06, 0.06], [0.0, -0.7071, -0.7071]])
    U, _, Vt = np.linalg.svd(R)  # the logged rotation, rounded: made orthonormal again
    T = pin.SE3(U @ Vt, np.array([0.0155, 0.4821, 0.958]))
    motion.arm.world.set_arm_qpos(q_start)
    moves_before = motion.moves
    with pytest.raises(MotionError, match="from the table or the box"):
        motion._high_joint_transfer(T, 0.055, "")
    assert motion.moves == moves_before  # nothing ran


@pytest.mark.parametrize(
    ("a", "yaw_a", "b", "yaw_b"),
    [
        ((0.952, 0.527), 1.748, (0.954, 0.677), 2.441),  # short, the IK branch changes
        ((0.058, 0.676), -2.685, (0.933, 0.255), -2.951),  # across the table
    ],
)
def test_a_fallback_joint_move_that_would_dip_goes_through_a_higher_waypoint(
    motion, a, yaw_a, b, yaw_b
):
    """From the safe height above ``a`` to a grasp 30 mm above the table at ``b``: the one
    joint move at the safe height between them dips toward the table (pairs found by
    sampling grasps over the table); the fallback transfer goes through a waypoint above and
    between them instead.  It arrives within 1 mm, and no arm link touches the table, the
    box or a block."""
    from qpcastle.eval import ContactMonitor
    from qpcastle.supervisor.motion import MotionError

    T_b = grasp_pose(b[0], b[1], Z0 + 0.03, yaw_b)
    up = grasp_pose(a[0], a[1], motion.safe_z, yaw_a)
    above = grasp_pose(b[0], b[1], motion.safe_z, yaw_b)
    q_up = motion.goal_configuration(up, SimArm(World(ROBOT)).joint_positions())  # as sampled
    motion.arm.world.set_arm_qpos(q_up)
    q_above = motion.goal_configuration(above, motion.goal_configuration(T_b, q_up))
    with pytest.raises(MotionError, match="dips to"):
        motion._check_joint_move(q_up, q_above, Carried.gripper(0.055), "")
    monitor = ContactMonitor(motion.arm.world)
    monitor.attach(motion.arm.executor)
    try:
        moves = motion.moves
        motion._high_joint_transfer(T_b, 0.055, "")
        assert motion.moves - moves == 3  # to the waypoint, above b, down
    finally:
        motion.arm.executor.tick_callbacks.remove(monitor.check)
    T = motion.tcp_pose()
    assert np.linalg.norm(T.translation - T_b.translation) < 1e-3
    assert monitor.count == 0
