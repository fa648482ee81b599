"""Camera checks of a placement (supervisor.verify) on rendered frames with depth noise."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.model import RobotModel
from qpcastle.model.blocks import BLOCK_CLASSES
from qpcastle.model.mjcf import quat_wxyz
from qpcastle.perception.service import VisionService
from qpcastle.sim import Scene, SceneBlock
from qpcastle.sim.robot_io import SimCamera
from qpcastle.sim.scenes import resting_pose, scene_world, settle
from qpcastle.supervisor.verify import measure_block

ROBOT = RobotModel()
Z0 = ROBOT.workcell.table.top_z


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
