"""Test helpers: a saved scene seen by the camera, and how far an observed block lies from the
true one."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpcastle.model.block_mesh import render_mesh
from qpcastle.model.blocks import BLOCK_CLASSES
from qpcastle.model.workcell import load_workcell
from qpcastle.perception import VisionService
from qpcastle.sim import RGBDCamera
from qpcastle.sim.scenes import load_scene_yaml, scene_world
from qpcastle.sim.truth import block_poses


def seen_saved(robot, path, seed: int):
    """(scene, observations, true block poses) of the saved scene ``path`` seen in one
    1280 x 720 frame with depth noise (camera seed ``seed``), geometric mode."""
    scene = load_scene_yaml(path, load_workcell())
    world = scene_world(scene, robot)
    with RGBDCamera(world.model, width=1280, height=720, seed=seed) as cam:
        frame = cam.capture(world.data)
    obs = VisionService(robot).observe(frame, world.arm_qpos(), world.gripper.width(world.data))
    truth = block_poses(world)
    return scene, obs, [truth[f"block_{i}_{b.class_name}"] for i, b in enumerate(scene.blocks)]


def nearest(obs, T, within: float = 0.015):
    """The one observation whose origin lies within ``within`` (m) of pose ``T``'s."""
    near = [o for o in obs if np.linalg.norm(o.T_world_block.translation - T.translation) < within]
    assert len(near) == 1, [(o.class_name, o.T_world_block.translation) for o in obs]
    return near[0]


def pose_errors(cls, o, T) -> tuple[float, float]:
    """(mm, deg): the distance of the block's box centres, and the smallest rotation between
    the two poses over the class's symmetries (any face, lying ones too)."""
    V, _ = render_mesh(BLOCK_CLASSES[cls])
    c = 0.5 * (V.min(axis=0) + V.max(axis=0))
    pos = 1e3 * np.linalg.norm(o.T_world_block.act(c) - T.act(c))
    rot = min(
        float(np.rad2deg(np.linalg.norm(pin.log3(T.rotation.T @ o.T_world_block.rotation @ S))))
        for S in (pin.rpy.rpyToMatrix(0.0, 0.0, a) for a in BLOCK_CLASSES[cls].symmetry_yaw)
    )
    return pos, rot
