"""Camera checks of a placement (supervisor.verify) on rendered frames with depth noise."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.model import RobotModel
from qpcastle.model.blocks import BLOCK_CLASSES
from qpcastle.model.mjcf import quat_wxyz
from qpcastle.perception.service import VisionService
from qpcastle.perception.types import BlockObservation
from qpcastle.sim import Scene, SceneBlock
from qpcastle.sim.robot_io import SimCamera
from qpcastle.sim.scenes import resting_pose, scene_world, settle
from qpcastle.sim.truth import block_poses
from qpcastle.supervisor.acceptance import Acceptance
from qpcastle.supervisor.config import SupervisorSettings, TaskConfig, load_run_config
from qpcastle.supervisor.context import Context
from qpcastle.supervisor.identity import Identity
from qpcastle.supervisor.looking import Observer
from qpcastle.supervisor.planner import Target, design_targets
from qpcastle.supervisor.progress import TargetBook, TargetProgress
from qpcastle.supervisor.verify import measure_block

ROBOT = RobotModel()
Z0 = ROBOT.workcell.table.top_z
CASTLE = load_run_config("config/castle.yaml").task
TOWERS = TaskConfig(kind="towers")


def _frame(cls: str, face: str, xy, yaw: float):
    p, R = resting_pose(cls, BLOCK_CLASSES[cls].resting_face(face), yaw, np.asarray(xy), Z0)
    scene = Scene("towers", None, (SceneBlock(cls, face, p, quat_wxyz(R)),), settled=False)
    world = scene_world(scene, ROBOT, drop_height=0.001)
    settle(world)
    cam = SimCamera(world, seed=3)
    frame = cam.capture()
    cam.close()
    return world, frame


def _measure(world, frame, cls, target):
    vis = VisionService(ROBOT)
    return measure_block(vis, frame, world.arm_qpos(), 0.09, cls, target)


@pytest.mark.parametrize("cls", ["X1-Y2-Z2", "X2-Y2-Z2"])
def test_block_on_its_target_is_measured_within_2mm_and_2deg(cls):
    xy, yaw = (0.79, 0.70), np.pi / 2
    world, frame = _frame(cls, "upright", xy, yaw)
    target = pin.SE3(pin.utils.rotate("z", yaw), np.r_[xy, Z0])
    m = _measure(world, frame, cls, target)
    assert m is not None and m.face == "upright"
    assert m.pos_err_mm < 2.0 and m.yaw_err_deg < 2.0
    assert m.fitness > 0.8


def test_block_15mm_off_its_target_is_measured_15mm_off():
    """The crop follows the fit: a block off the target is not pulled toward it."""
    cls, yaw = "X1-Y2-Z2", np.pi / 2
    world, frame = _frame(cls, "upright", (0.805, 0.70), yaw)
    target = pin.SE3(pin.utils.rotate("z", yaw), np.r_[0.79, 0.70, Z0])
    m = _measure(world, frame, cls, target)
    assert m is not None
    assert 13.0 < m.pos_err_mm < 17.0


def test_tilted_block_at_its_target_is_not_taken_for_upright():
    cls = "X2-Y2-Z2-FILLET"
    world, frame = _frame(cls, "tilted_0", (0.92, 0.62), 0.3)
    target = pin.SE3(pin.utils.rotate("z", 0.3), np.r_[0.92, 0.62, Z0])
    m = _measure(world, frame, cls, target)
    # the supervisor accepts only upright fits explaining at least 75 % of the points
    assert m is None or m.face != "upright" or m.fitness < 0.75


@pytest.mark.parametrize("turned_deg, seated", [(0.0, True), (17.0, False)])
def test_a_block_resting_on_the_studs_below_stands_high(turned_deg, seated):
    """A block put on another: seated, its top is where it should be (within 3 mm); turned
    17 deg, it rests on the studs below and its top stands a stud's height too high."""
    cls, xy, yaw = "X2-Y2-Z2", np.array([0.79, 0.70]), np.pi / 2
    block = BLOCK_CLASSES[cls]
    p, R = resting_pose(cls, block.resting_face("upright"), yaw, xy, Z0)
    lift = block.size[2] + 0.0005 + (0.0 if seated else 0.02)
    R2 = pin.utils.rotate("z", np.deg2rad(turned_deg)) @ R
    blocks = (
        SceneBlock(cls, "upright", p, quat_wxyz(R)),
        SceneBlock(cls, "upright", p + np.array([0.0, 0.0, lift]), quat_wxyz(R2)),
    )
    world = scene_world(Scene("towers", None, blocks, settled=False), ROBOT, drop_height=0.001)
    settle(world)
    cam = SimCamera(world, seed=3)
    frame = cam.capture()
    cam.close()
    target = pin.SE3(pin.utils.rotate("z", yaw), np.r_[xy, Z0 + block.size[2]])
    m = _measure(world, frame, cls, target)
    assert m is not None
    if seated:
        assert -1.0 < m.top_err_mm < 3.0 and m.pos_err_mm < 2.0
    else:
        assert m.top_err_mm > 10.0


@pytest.mark.parametrize("tilt_deg", [0.0, 5.5])
def test_a_block_seated_askew_is_measured_tilted(tilt_deg):
    """Towers 110: an X1-Y3-Z2-FILLET seated 5.5 deg askew across its width (rolled about its
    long axis, one side on the studs below) stood only +2.2 mm high, within the top check's
    noise.  Freed from the plane, the fit reads it tilted over 4 deg (it reads low: 4.1 deg
    here), which lifts one end of its 95 mm side more than the 6 mm the supervisor accepts;
    standing flat, it reads under 2 deg."""
    cls, xy, yaw = "X1-Y3-Z2-FILLET", np.array([0.79, 0.70]), 0.4
    block = BLOCK_CLASSES[cls]
    p, R = resting_pose(cls, block.resting_face("upright"), yaw, xy, Z0)
    a = np.deg2rad(tilt_deg)
    R2 = R @ pin.utils.rotate("y", a)  # rolled about the block's long (y) axis
    # raised so that the low edge of its bottom is on the table
    p2 = p + np.array([0.0, 0.0, 0.5 * block.size[0] * np.sin(a) + 0.0005])
    blocks = (SceneBlock(cls, "upright", p2, quat_wxyz(R2)),)
    world = scene_world(Scene("towers", None, blocks, settled=False), ROBOT, drop_height=0.0)
    cam = SimCamera(world, seed=3)
    frame = cam.capture()
    cam.close()
    target = pin.SE3(pin.utils.rotate("z", yaw), np.r_[xy, Z0])
    m = _measure(world, frame, cls, target)
    assert m is not None and m.face == "upright"
    acc, p = _verifier(Target(0, cls, target, (), "tower"))
    if tilt_deg:
        assert 4.0 < m.tilt_deg < 7.0 and m.rise_mm > acc.c.s.verify_rise_mm
    else:
        assert m.tilt_deg < 2.0 and m.rise_mm < 3.0
    assert acc.accepted(m, p.target) == (tilt_deg == 0.0)


def test_a_long_block_measured_as_a_short_one_is_told_apart_by_its_rival():
    """An upright X1-Y4-Z2 fits an X1-Y2-Z2's templates over half its length well; measured
    with the X1-Y4-Z2 as a rival on the same crop, the long block wins (re-identification
    must not take it for the short one)."""
    xy, yaw = (0.55, 0.72), 0.8
    world, frame = _frame("X1-Y4-Z2", "upright", xy, yaw)
    guess = pin.SE3(pin.utils.rotate("z", yaw), np.r_[xy, Z0])
    vis = VisionService(ROBOT)
    q = world.arm_qpos()
    alone = measure_block(vis, frame, q, 0.09, "X1-Y2-Z2", guess, False, Z0)
    assert alone is not None and alone.class_name == "X1-Y2-Z2" and alone.fitness > 0.75
    both = measure_block(vis, frame, q, 0.09, "X1-Y2-Z2", guess, False, Z0, ("X1-Y4-Z2",))
    assert both is not None and both.class_name == "X1-Y4-Z2"
    assert both.pos_err_mm < 3.0 and both.face == "upright"


@pytest.mark.parametrize("shift_mm", [(-7.0, -3.0), (8.0, 6.0)])
def test_a_relocated_block_seen_end_on_is_tracked_on_the_face_it_was_carried_in(shift_mm):
    """Towers 125: an X1-Y2-Z2-CHAMFER lying on its chamfer, relocated to (0.30, 0.70) and
    seen end-on there, its open bottom turned away from the camera.  Measured on every face,
    it is read as standing on its end, half a turn off (the supervisor turned it as that, and
    it flew off the table); tracked from where the relocation put it (a prediction some mm
    off, as a put-down block lands), it is measured on its chamfer within 2 mm and 2 deg.  A
    block that is not on the predicted face is still measured on its own."""
    cls, yaw = "X1-Y2-Z2-CHAMFER", np.deg2rad(-72.0)
    vis = VisionService(ROBOT)
    world, frame = _frame(cls, "tilted_0", (0.30, 0.70), yaw)
    (T,) = block_poses(world).values()
    guess = pin.SE3(T.rotation, T.translation + np.r_[1e-3 * np.asarray(shift_mm), 0.0])
    q = world.arm_qpos()
    untracked = measure_block(vis, frame, q, 0.09, cls, guess, False, Z0)
    assert untracked is None or untracked.face != "tilted_0"
    m = measure_block(vis, frame, q, 0.09, cls, guess, False, Z0, track=True)
    assert m is not None and m.face == "tilted_0" and m.fitness > 0.9
    assert 1e3 * np.linalg.norm(m.T_world_block.translation - T.translation) < 2.0
    assert np.rad2deg(BLOCK_CLASSES[cls].yaw_error(m.T_world_block.rotation, T.rotation)) < 2.0
    # on its end where the chamfer face was predicted: measured on its end
    world, frame = _frame(cls, "end_y+", (0.30, 0.70), yaw)
    (T,) = block_poses(world).values()
    m = measure_block(
        vis,
        frame,
        world.arm_qpos(),
        0.09,
        cls,
        pin.SE3(guess.rotation, T.translation),
        False,
        Z0,
        track=True,
    )
    assert m is not None and m.face == "end_y+" and m.fitness > 0.9


def test_a_far_block_the_perception_misses_is_found_by_measuring_its_segments():
    """An upside-down X2-Y2-Z2 at the table's far end, seen from its open side: the
    perception (geometric mode) does not find it, but leaves its points as segments no block
    was accepted for; measured as an X2-Y2-Z2 (what a castle search does), they fit within a
    few mm of where it lies."""
    xy = np.array([0.72, 0.45])
    world, frame = _frame("X2-Y2-Z2", "upside_down", xy, 0.0)
    vis = VisionService(ROBOT)
    q = world.arm_qpos()
    obs, rejected = vis.observe_all(frame, q, 0.09)
    assert not any(
        o.class_name == "X2-Y2-Z2" and np.linalg.norm(o.T_world_block.translation[:2] - xy) < 0.01
        for o in obs
    )
    near = [c for c in rejected if np.linalg.norm(c[:2] - xy) < 0.06]
    assert near
    for c in near:
        guess = pin.SE3(np.eye(3), np.array([c[0], c[1], Z0]))
        m = measure_block(vis, frame, q, 0.09, "X2-Y2-Z2", guess, False, Z0)
        assert m is not None and m.face == "upside_down" and m.fitness > 0.75
        assert np.linalg.norm(m.T_world_block.translation[:2] - xy) < 0.005


@pytest.mark.parametrize("xy", [(0.89, 0.44), (0.90, 0.60)])
def test_a_far_upside_down_block_is_located_allowing_for_the_depth_noise_there(xy):
    """Castle 130: the castle search moved an upside-down X1-Y2-Z2-TWINFILLET from the far
    corner to (0.89, 0.44), still far from the camera (1.35 m), where the depth noise along
    the rays widens its seen footprint by over the 10 mm the pruning allows.  Allowed the
    noise beyond 1 m (``ray_blur``), it is located within 5 mm; without that it is not found,
    but pruned ``search_tolerance`` loosely, as the castle search does."""
    from qpcastle.supervisor.config import SupervisorSettings

    cls = "X1-Y2-Z2-TWINFILLET"
    world, frame = _frame(cls, "upside_down", xy, 0.0)
    vis = VisionService(ROBOT)
    guess = pin.SE3(np.eye(3), np.array([xy[0], xy[1], Z0]))
    q = world.arm_qpos()
    plain = vis.settings.registration.model_copy(update={"blur_sigmas": 0.0})
    assert measure_block(vis, frame, q, 0.09, cls, guess, False, Z0, registration=plain) is None
    tol = SupervisorSettings().search_tolerance
    loose = plain.model_copy(update={"extent_tolerance": tol, "overhang_tolerance": tol})
    for reg in (None, loose):
        m = measure_block(vis, frame, q, 0.09, cls, guess, False, Z0, registration=reg)
        assert m is not None and m.face == "upside_down" and m.fitness > 0.75
        assert np.linalg.norm(m.T_world_block.translation[:2] - xy) < 0.005


# -- a yaw reading that re-placing does not change --------------------------------------------


COLUMN = np.array([0.828, 0.62, Z0])  # a castle column's place on the table


def _verifier(t: Target | None = None) -> tuple[Acceptance, TargetProgress]:
    """The verification bookkeeping alone, on an offline belief: one castle target (``t``, by
    default an X1-Y1-Z2 on the table at yaw 0) that nothing stands on, and its progress."""
    if t is None:
        t = Target(0, "X1-Y1-Z2", pin.SE3(np.eye(3), COLUMN), (), "col")
    book = TargetBook(CASTLE, [t], design=True, workcell=ROBOT.workcell)
    ctx = Context.offline(CASTLE, workcell=ROBOT.workcell, book=book)
    return Acceptance(ctx, Observer(ctx)), book[0]


def _read(t, yaw_deg: float, pos_mm: float = 0.6, top_mm: float = 0.5):
    """A measurement of ``t``'s block at ``yaw_deg`` (world), ``pos_mm`` off along x."""
    from qpcastle.supervisor.verify import Measurement

    T = pin.SE3(
        pin.utils.rotate("z", np.deg2rad(yaw_deg)),
        t.T_world_block.translation + np.r_[pos_mm * 1e-3, 0.0, 0.0],
    )
    err = min(abs((yaw_deg + 45.0) % 90.0 - 45.0), 45.0)  # X1-Y1-Z2: 90-degree symmetric
    return Measurement(T, "upright", pos_mm, err, 0.85, 400, top_mm, "X1-Y1-Z2")


@pytest.mark.parametrize(
    "readings, accepted",
    [
        ([4.6, 4.9], [False, True]),  # castle 135: read alike twice, the camera's bias
        ([4.6, 94.2], [False, True]),  # the same reading, a quarter turn on (symmetric)
        ([4.6, -4.6], [False, False]),  # it moved 9.2 deg: the block, not the camera
        ([4.6, 6.4, 6.8], [False, False, True]),  # 4.6 -> 6.4 differs; 6.4 -> 6.8 alike
        ([8.0, 8.0], [False, False]),  # beyond 4 + 3 deg: never taken for a bias
        ([4.6, 8.0, 4.6], [False, False, False]),  # a reading out of bounds forgets the last
    ],
)
def test_a_yaw_reading_that_re_placing_does_not_change_is_accepted(readings, accepted):
    acc, p = _verifier()
    t = p.target
    got = []
    for yaw in readings:
        m = _read(t, yaw)
        assert not acc.accepted(m, t)  # each is over the 4-degree tolerance
        got.append(acc.yaw_repeats(p, m))
    assert got == accepted


def test_a_repeated_yaw_reading_does_not_excuse_a_placement_off_in_position_or_height():
    acc, p = _verifier()
    t = p.target
    assert not acc.yaw_repeats(p, _read(t, 4.6, pos_mm=5.0))
    assert not acc.yaw_repeats(p, _read(t, 4.7, pos_mm=5.0))  # 5 mm > the 4 mm tolerance
    assert not acc.yaw_repeats(p, _read(t, 4.6, top_mm=4.0))
    assert not acc.yaw_repeats(p, _read(t, 4.7, top_mm=4.0))  # resting on a stud


@pytest.mark.parametrize(
    "tilts, repeats",
    [
        ([3.9, 3.9], [False, True]),  # towers 110: re-placing seats it the same way
        ([3.9, 4.8], [False, True]),  # within 1 deg
        ([3.9, 5.2], [False, False]),  # it moved: the block, not how it seats
        ([7.5, 7.6], [False, False]),  # 12.4 mm of rise: beyond twice the 6 mm
        ([4.0, 8.0, 8.2], [False, False, False]),  # out of bounds forgets the last
    ],
)
def test_a_tilt_that_re_placing_does_not_change_is_accepted(tilts, repeats):
    """An X1-Y3-Z2-FILLET (95 mm long) on its target read tilted 3.9-5.5 deg: each reading is
    over the 6 mm of rise accepted; the same tilt read again after re-placing is how the
    block seats there (its rise within twice the limit)."""
    from qpcastle.supervisor.verify import Measurement

    cls = "X1-Y3-Z2-FILLET"
    acc, p = _verifier(Target(0, cls, pin.SE3(np.eye(3), COLUMN), (), "tower"))
    t = p.target
    got = []
    for tilt in tilts:
        m = Measurement(t.T_world_block, "upright", 0.8, 0.3, 0.85, 600, 1.5, cls, tilt)
        assert not acc.accepted(m, t)
        got.append(acc.tilt_repeats(p, m))
    assert got == repeats


# -- blocks under a bridge are placed to fit each other -----------------------------------------


def _castle_verifier() -> tuple[Acceptance, dict]:
    """The placement bookkeeping alone, on an offline belief of the default castle's design:
    two columns of two X1-Y1-Z2s 96 mm apart under an X1-Y4-Z2, beside two X2-Y2-Z2s."""
    targets = design_targets(CASTLE.design, Z0)
    book = TargetBook(CASTLE, targets, design=True, workcell=ROBOT.workcell)
    ctx = Context.offline(CASTLE, workcell=ROBOT.workcell, book=book)
    assert ctx.world.measured == {}
    return Acceptance(ctx, Observer(ctx)), {t.label: t for t in book.targets}


def test_a_column_under_a_bridge_is_placed_to_fit_the_column_already_there():
    """Castles 116, 118 and 139: the X1-Y4-Z2 across the two columns stood on their studs
    (3.5 to 4.4 mm high) when the columns, each within 2 mm of its design, stood 3.5 mm or
    more closer than its cells (rendered trials: seated at 3.5 mm or less, on the studs
    from 3.6 mm).  The second column on the table is put where the first one was measured
    to be, relative to its design, and is checked against where it was put."""
    from qpcastle.supervisor.verify import Measurement

    acc, by = _castle_verifier()
    book, measured = acc.c.book, acc.c.world.measured
    first, second = by["X1-Y1-Z2@(0.732,0.620,0.0000)"], by["X1-Y1-Z2@(0.828,0.620,0.0000)"]
    upper = by["X1-Y1-Z2@(0.828,0.620,0.0375)"]
    lintel = by["X1-Y4-Z2@(0.780,0.620,0.0750)"]
    base = by["X2-Y2-Z2@(0.920,0.620,0.0000)"]
    cols = {first.slot, second.slot, upper.slot, by["X1-Y1-Z2@(0.732,0.620,0.0375)"].slot}
    assert set(book.partners(second)) == cols - {second.slot}
    assert book.partners(base) == () and book.partners(lintel) == ()
    assert np.allclose(acc.place_pose(second).translation, second.T_world_block.translation)
    off = np.array([-0.0018, 0.0006, 0.0])  # the first column, as measured
    T1 = first.T_world_block
    measured[first.slot] = pin.SE3(T1.rotation, T1.translation + off)
    P = acc.place_pose(second)
    assert np.allclose(P.translation - second.T_world_block.translation, off, atol=1e-9)
    assert np.allclose(acc.place_pose(base).translation, base.T_world_block.translation)
    # 2.4 mm from its design, 0.5 mm from where it was put: accepted (the design alone
    # would have it placed again); 0.8 mm from its design but 2.3 mm from where it was put,
    # that much farther from the first column than the design has it: not
    for d, ok in ((-0.0005, True), (0.0023, False)):
        at = pin.SE3(P.rotation, P.translation + np.array([d, 0.0, 0.0]))
        pos_mm = 1e3 * float(np.linalg.norm(at.translation - second.T_world_block.translation))
        m = Measurement(at, "upright", pos_mm, 0.5, 0.9, 400, 0.5, second.class_name)
        assert acc.accepted(m, second) == ok


@pytest.mark.parametrize("truth", ["X1-Y3-Z2-FILLET", "X1-Y2-Z2-TWINFILLET"])
def test_a_lying_block_read_weakly_has_its_class_checked_before_it_is_turned(truth):
    """Towers 115: an X1-Y3-Z2-FILLET on its fillet, read as an X1-Y2-Z2-TWINFILLET on a
    fillet (fitness 0.79-0.83), was turned as one and thrown off the table.  Checked against
    the longer classes and the look-alikes before its first turn, every face of each on one
    crop, it is the FILLET, within 3 mm; a TWINFILLET lying so is left as it was read."""
    import dataclasses
    from types import SimpleNamespace

    world, frame = _frame(truth, "tilted_0", (0.30, 0.70), np.deg2rad(315.0))
    (T,) = block_poses(world).values()
    q = world.arm_qpos()
    vis = VisionService(ROBOT)
    read = measure_block(vis, frame, q, 0.09, "X1-Y2-Z2-TWINFILLET", T, False, Z0)
    assert read is not None and read.face == "tilted_0"
    t = Target(0, "X1-Y2-Z2-TWINFILLET", pin.SE3.Identity(), (), "X1-Y2-Z2-TWINFILLET#0")
    book = TargetBook(TOWERS, [t], design=False, workcell=ROBOT.workcell)
    ctx = dataclasses.replace(
        Context.offline(TOWERS, SupervisorSettings(), ROBOT.workcell, book),
        arm=SimpleNamespace(joint_positions=lambda: q, gripper_width=lambda: 0.09),
        camera=SimpleNamespace(capture=lambda: frame),  # the frame rendered above
        vision=vis,
    )
    ident = Identity(ctx, Observer(ctx))
    other = ident.confirm_class(book[0], read.observation("X1-Y2-Z2-TWINFILLET"))
    if truth == "X1-Y2-Z2-TWINFILLET":
        assert other is None
        return
    assert read.fitness < ctx.s.confirm_lying_below_fitness  # weak: the check runs
    assert other is not None and (other.class_name, other.face) == (truth, "tilted_0")
    assert 1e3 * np.linalg.norm(other.T_world_block.translation - T.translation) < 3.0


def test_a_lying_block_of_a_class_with_no_longer_ones_is_not_checked_against_look_alikes():
    """Towers 114: an X2-Y2-Z2 on its side, read at fitness 0.8, checked before its turn
    against its look-alike X2-Y2-Z2-FILLET, was taken for the FILLET (its fillet hidden),
    then back again.  No class is longer than an X2-Y2-Z2: its lying read is kept unchecked
    (its first pick upright is checked)."""
    calls = []

    class Recorded(Observer):
        def measure(self, *a, **k):
            calls.append(a)
            return None

    t = Target(0, "X2-Y2-Z2", pin.SE3.Identity(), (), "X2-Y2-Z2#0")
    book = TargetBook(TOWERS, [t], design=False, workcell=ROBOT.workcell)
    ctx = Context.offline(TOWERS, SupervisorSettings(), ROBOT.workcell, book)
    ident = Identity(ctx, Recorded(ctx))
    T = pin.SE3(pin.utils.rotate("y", np.pi / 2), np.array([0.6, 0.6, Z0 + 0.031]))
    seen = BlockObservation("X2-Y2-Z2", "side_x+", T, 0.8, 0.8, 0.9, 1.0, 500)
    assert ident.confirm_class(book[0], seen) is None and not calls
    upright = BlockObservation(
        "X2-Y2-Z2", "upright", pin.SE3(np.eye(3), T.translation), 0.8, 0.8, 0.9, 1.0, 500
    )
    assert ident.confirm_class(book[0], upright) is None
    assert [a[0] for a in calls] == ["X2-Y2-Z2"] and calls[0][4] == ("X2-Y2-Z2-FILLET",)


def test_a_block_hidden_behind_another_is_not_seen_through_and_free_table_is():
    """tests/scenes/two_blocks_standing_on_a_thin_plate.yaml: a CHAMFER standing on a thin
    plate behind an X1-Y2-Z2, along the camera's view, shows 45 points of itself; the camera
    sees past under 30 % of its visible surface at its pose (it is there, hidden), and past
    over 70 % of the same block's surface 10 cm aside on the free table (it is not there)."""
    from qpcastle.model.workcell import load_workcell
    from qpcastle.sim import RGBDCamera
    from qpcastle.sim.scenes import load_scene_yaml, scene_world
    from qpcastle.sim.truth import block_poses
    from qpcastle.supervisor.build_check import BuildCheck

    path = Path(__file__).parent / "scenes" / "two_blocks_standing_on_a_thin_plate.yaml"
    scene = load_scene_yaml(path, load_workcell())
    world = scene_world(scene, ROBOT)
    with RGBDCamera(world.model, width=1280, height=720, seed=7) as cam:
        frame = cam.capture(world.data)
    T = block_poses(world)["block_2_X1-Y2-Z2-CHAMFER"]
    assert BuildCheck._seen_through("X1-Y2-Z2-CHAMFER", T, frame) < 0.3
    aside = pin.SE3(T.rotation, T.translation + np.array([0.0, -0.10, -0.0185]))
    assert BuildCheck._seen_through("X1-Y2-Z2-CHAMFER", aside, frame) > 0.7


@pytest.mark.parametrize(
    "depth_m, through",
    [(np.nan, (0.99, 1.0)), (2.0, (0.99, 1.0)), (1.0, (0.0, 0.01)), (0.5, (0.0, 0.01))],
)
def test_free_space_behind_a_block_pose_counts_with_no_return_as_seen_past(depth_m, through):
    """A camera 1 m in front of an upright X1-Y2-Z2's pose, looking at it: with nothing there
    and no return (NaN: the view over a build into the room, where a block knocked off the
    top of the build stood) or a wall 2 m away, the camera sees past its whole visible
    surface; a surface at the block's own range or a wall in front of it (hidden): none."""
    from qpcastle.cell import CameraIntrinsics, Frame
    from qpcastle.supervisor.build_check import BuildCheck

    h, w = 120, 160
    K = CameraIntrinsics(width=w, height=h, fx=300.0, fy=300.0, cx=80.0, cy=60.0)
    # optical axis along world +x (z forward, x right = world -y, y down = world -z)
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    cam = pin.SE3(R, np.array([-1.0, 0.0, 0.03]))
    depth = np.full((h, w), depth_m, dtype=np.float32)
    if depth_m == 1.0:  # the block's own front face
        depth[:] = 1.0 - 0.0155
    frame = Frame(np.zeros((h, w, 3), np.uint8), depth, K, cam, 0.0)
    T = pin.SE3(np.eye(3), np.zeros(3))
    got = BuildCheck._seen_through("X1-Y2-Z2", T, frame)
    assert through[0] <= got <= through[1], got
