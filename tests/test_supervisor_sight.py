"""Frames taken while the arm moves away from a block it let go of (supervisor.sight): taken
once the arm is out of the camera's view of the block, used only if the self-filter finds no
arm point in the block's image region, and read as well as a frame at rest."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from motion_helpers import qp_motion

from qpcastle.model import RobotModel
from qpcastle.model.blocks import BLOCK_CLASSES
from qpcastle.model.mjcf import quat_wxyz
from qpcastle.perception.service import VisionService
from qpcastle.sim import Scene, SceneBlock
from qpcastle.sim.robot_io import SimArm, SimCamera
from qpcastle.sim.scenes import resting_pose, scene_world, settle
from qpcastle.sim.truth import block_poses
from qpcastle.supervisor.sight import MovingFrame, Sight
from qpcastle.supervisor.verify import measure_block

ROBOT = RobotModel()
Z0 = ROBOT.workcell.table.top_z
CLS = "X1-Y2-Z2"
OPEN = 0.031 + 0.024  # the block's width and the pads' opening margin (m)


@pytest.fixture(scope="module")
def cell():
    """A block upright on the table with the open pads around it (tcp 30 mm above the
    table, approach axis down, closing across the block's x), the camera and the vision."""
    xy, yaw = np.array([0.79, 0.70]), np.pi / 2
    p, R = resting_pose(CLS, BLOCK_CLASSES[CLS].resting_face("upright"), yaw, xy, Z0)
    scene = Scene("towers", None, (SceneBlock(CLS, "upright", p, quat_wxyz(R)),), settled=False)
    world = scene_world(scene, ROBOT, drop_height=0.001)
    settle(world)
    motion = qp_motion(ROBOT, SimArm(world))
    (T_block,) = block_poses(world).values()
    R_tcp = pin.utils.rotate("z", yaw) @ pin.utils.rotate("x", np.pi)
    T_grasp = pin.SE3(R_tcp, np.r_[xy, Z0 + 0.030])
    q = motion.goal_configuration(T_grasp, np.array([0.0, -1.6, 1.6, -1.6, -1.6, 0.0]))
    assert q is not None
    world.set_arm_qpos(q)
    world.gripper.set_width(world.data, OPEN)
    cam = SimCamera(world, seed=5)
    vision = VisionService(ROBOT)
    eye = cam.capture().T_world_camera.translation
    motion.sight = Sight(cam.capture, eye, vision.self_filter)
    yield world, motion, cam, vision, T_block, T_grasp
    cam.close()


def test_a_frame_on_the_retreat_is_taken_once_the_arm_is_out_of_view_and_reads_the_block(cell):
    world, motion, cam, vision, T_block, T_grasp = cell
    assert abs(T_block.translation[2] - Z0) < 0.002  # the block frame: its bottom centre
    start = motion.sight.snap()  # with the pads around the block
    q0, w0 = world.arm_qpos(), world.gripper.width(world.data)
    at_start = MovingFrame(start, q0, w0, CLS, T_block, 1.0)
    assert not motion.sight.usable(at_start)  # the self-filter finds the pads in its region
    up = pin.SE3(T_grasp.rotation, T_grasp.translation + np.array([0.0, 0.0, 0.10]))
    out = motion.line(up, look_at=(CLS, T_block))
    assert out is not None and not out.stopped
    mf = motion.seen
    assert mf is not None and mf.shows(CLS, T_block)
    rise_mm = 1e3 * (ROBOT.fk(mf.q).translation[2] - T_grasp.translation[2])
    assert 10.0 < rise_mm < 95.0, rise_mm  # taken on the way up, before the end
    assert 0.0 < mf.rest_s < out.duration_s
    assert motion.sight.usable(mf)
    m = measure_block(vision, mf.frame, mf.q, mf.gripper_width, CLS, T_block)
    assert m is not None and m.face == "upright"
    assert m.pos_err_mm < 2.0 and m.yaw_err_deg < 2.0
    # the move ran in two parts without a stop: it ends where a single move ends, on time
    assert 1e3 * np.linalg.norm(motion.tcp_pose().translation - up.translation) < 0.5


def test_a_move_given_no_block_to_look_at_takes_no_frame(cell):
    world, motion, cam, vision, T_block, T_grasp = cell
    down = pin.SE3(T_grasp.rotation, T_grasp.translation + np.array([0.0, 0.0, 0.05]))
    motion.line(down)
    assert motion.seen is None
