"""Every block class, upright, picked by friction alone and lifted 0.15 m without slipping; the
gripper reports the block's width."""

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.ik import make_solver
from qpcastle.model.blocks import BLOCK_CLASSES
from qpcastle.sim import Executor, Scene, SceneBlock
from qpcastle.sim.scenes import scene_world, settle
from qpcastle.sim.truth import block_pose
from qpcastle.traj import KinematicLimits, approach_path, retreat_path, to_joint_path
from qpcastle.traj.grasps import plan_vertical_grasp
from qpcastle.traj.timing import ruckig_joint_move, ruckig_path


@pytest.fixture(scope="module")
def solvers(robot):
    return (
        make_solver("qp", robot),
        make_solver("analytic", robot),
        KinematicLimits.from_robot(robot),
    )


def _tcp(world) -> pin.SE3:
    return pin.SE3(world.tcp_rotation(), world.tcp_position())


@pytest.mark.parametrize("class_name", sorted(BLOCK_CLASSES))
def test_each_class_is_lifted_without_slip(robot, solvers, class_name):
    qp, analytic, limits = solvers
    table_z = robot.workcell.table.top_z
    block = BLOCK_CLASSES[class_name]
    R = pin.rpy.rpyToMatrix(0.0, 0.0, 0.4)
    blk = SceneBlock(
        class_name,
        "upright",
        np.array([0.32, 0.62, table_z]),
        pin.Quaternion(R).coeffs()[[3, 0, 1, 2]],
    )
    world = scene_world(Scene("single", None, (blk,), settled=False), robot, drop_height=0.002)
    assert settle(world).settled
    name = f"block_0_{class_name}"
    plan = plan_vertical_grasp(block, block_pose(world, name), table_z)
    ex = Executor(world)
    T_pre = pin.SE3(plan.T_world_tcp.rotation, plan.T_world_tcp.translation + [0, 0, 0.15])
    q_pre = analytic.solve(T_pre, world.arm_qpos())
    assert q_pre.success
    ex.execute(ruckig_joint_move(world.arm_qpos(), q_pre.q, limits))
    ex.execute(
        ruckig_path(
            to_joint_path(approach_path(plan.T_world_tcp, 0.15), qp, ex.joint_positions()), limits
        )
    )
    width = ex.move_gripper(plan.width - 0.012, timeout=1.5)
    # The gripper reports the block's size (31 or 63 mm) within 1.5 mm.
    assert abs(width - min(block.size[0], block.size[1])) < 1.5e-3
    T_rel0 = _tcp(world).inverse() * block_pose(world, name)
    ex.execute(
        ruckig_path(
            to_joint_path(retreat_path(plan.T_world_tcp, 0.15), qp, ex.joint_positions()), limits
        ),
        settle_s=0.2,
    )
    T_rel1 = _tcp(world).inverse() * block_pose(world, name)
    slip_mm = np.linalg.norm(T_rel1.translation - T_rel0.translation) * 1e3
    slip_deg = np.rad2deg(np.linalg.norm(pin.log3(T_rel0.rotation.T @ T_rel1.rotation)))
    assert block_pose(world, name).translation[2] > table_z + 0.14  # lifted with the gripper
    assert slip_mm < 2.0 and slip_deg < 2.0
