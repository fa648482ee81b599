"""Ground truth of the simulation, for scoring only (``eval`` and benchmarks).

The supervisor never imports this module: it sees what a real robot sees (images, depth, joint
states, gripper width).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from .world import World

__all__ = ["block_poses", "block_pose", "free_joint_pose"]


def free_joint_pose(qpos: np.ndarray, adr: int) -> pin.SE3:
    """The pose of a free joint whose 7 coordinates (position, quaternion w x y z) start at
    ``qpos[adr]``."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, qpos[adr + 3 : adr + 7])
    return pin.SE3(R.reshape(3, 3), qpos[adr : adr + 3].copy())


def block_poses(world: World) -> dict[str, pin.SE3]:
    """``T_world_body`` of every body with a free joint (the scene's blocks), by body name.

    Read from the free joints' qpos, so it is current after any step (no mj_forward needed).
    """
    return {name: block_pose(world, name) for name in world.free_bodies()}


def block_pose(world: World, name: str) -> pin.SE3:
    """``T_world_body`` of the free body ``name``.

    Raises:
        KeyError: no body of that name with a free joint.
    """
    m = world.model
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
    if bid < 0 or m.body_jntnum[bid] != 1:
        raise KeyError(f"no free body '{name}'")
    j = int(m.body_jntadr[bid])
    if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
        raise KeyError(f"body '{name}' has no free joint")
    return free_joint_pose(world.data.qpos, int(m.jnt_qposadr[j]))
