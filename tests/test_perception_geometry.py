"""Geometric perception: back-projection, workcell and self filters, kiss-icp registration and
the VisionService against the simulator's ground truth (tests only read the truth; the
perception package never imports the simulator)."""

import time
from types import SimpleNamespace

import numpy as np
import pytest

from qpcastle.model.blocks import BLOCK_CLASSES
from qpcastle.perception import (
    SelfFilter,
    VisionService,
    depth_to_points,
    get_template,
    register,
    remove_workcell,
)
from qpcastle.sim import scenes
from qpcastle.sim.camera import DepthNoise, RGBDCamera

TABLE_Z = 0.866


@pytest.fixture(scope="module")
def scene(robot):
    settings = scenes.SceneSettings(kind="per_class", n_blocks=5)
    return scenes.generate_scene(settings, 1, robot)


@pytest.fixture(scope="module")
def world(scene, robot):
    return scenes.scene_world(scene, robot)


def _capture(world, width, height, noise: bool):
    cam = RGBDCamera(world.model, width=width, height=height, noise=DepthNoise(enabled=noise))
    try:
        return cam.capture(world.data)
    finally:
        cam.close()


@pytest.fixture(scope="module")
def clean_frame(world):
    return _capture(world, 640, 360, noise=False)


@pytest.fixture(scope="module")
def noisy_frame(world):
    return _capture(world, 1280, 720, noise=True)


def _yaw_error_deg(R_true, R_est, class_name) -> float:
    R = R_true.T @ R_est
    yaw = np.arctan2(R[1, 0], R[0, 0])
    step = 2 * np.pi / len(BLOCK_CLASSES[class_name].symmetry_yaw)
    return abs(np.degrees((yaw + step / 2) % step - step / 2))


def _match(scene, observations):
    """(block, nearest observation, position error mm, yaw error deg) per scene block."""
    out = []
    for b in scene.blocks:
        T = b.T_world_block
        o = min(
            observations,
            key=lambda o: np.linalg.norm(o.T_world_block.translation - T.translation),
        )
        dp = 1000 * np.linalg.norm(o.T_world_block.translation - T.translation)
        out.append((b, o, dp, _yaw_error_deg(T.rotation, o.T_world_block.rotation, b.class_name)))
    return out


def test_table_pixels_back_project_onto_the_table_top(clean_frame, robot):
    not_block = clean_frame.segmentation < 0  # ground truth, for the test only
    p = depth_to_points(
        clean_frame.depth, clean_frame.intrinsics, clean_frame.T_world_camera, mask=not_block
    )
    t = robot.workcell.table
    over = np.all((p[:, :2] > (0.05, 0.2)) & (p[:, :2] < np.array(t.max_xy) - 0.05), axis=1)
    near_top = over & (np.abs(p[:, 2] - TABLE_Z) < 0.01)
    assert near_top.sum() > 10_000
    assert np.max(np.abs(p[near_top, 2] - TABLE_Z)) * 1000 < 1.0


def test_invalid_depth_pixels_are_ignored(clean_frame):
    depth = np.array(clean_frame.depth)
    depth[:10] = np.nan
    depth[10:20] = 0.0
    depth[20:30] = np.inf
    depth[30:40] = -1.0
    p = depth_to_points(depth, clean_frame.intrinsics, clean_frame.T_world_camera)
    assert np.all(np.isfinite(p))
    assert len(p) == np.count_nonzero(np.isfinite(clean_frame.depth[40:]))


def test_self_filter_removes_the_arm_in_view(clean_frame, world, robot):
    q = world.arm_qpos()
    p = depth_to_points(clean_frame.depth, clean_frame.intrinsics, clean_frame.T_world_camera)
    p = p[remove_workcell(p, robot.workcell, max_height=1.5)]
    # nothing but the arm and the gripper rises 0.1 m above the table (blocks: 57 mm)
    high = lambda pts: int(np.sum(pts[:, 2] > TABLE_Z + 0.1))  # noqa: E731
    before = high(p)
    kept = SelfFilter(robot).filter(p, q, world.gripper.width(world.data))
    assert before > 1000  # the arm and the gripper are in view at the home configuration
    assert high(kept) <= 0.01 * before
    assert len(p) - len(kept) < 1.2 * before  # the blocks stay


def test_kiss_icp_recovers_a_known_pose_from_a_perturbed_start():
    t = get_template("X1-Y3-Z2", "upright")
    x, y, yaw = 0.40, 0.55, 0.7
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    camera = np.array([-0.40, 0.475, 1.45])
    world_pts = t.points @ R.T + np.array([x, y, TABLE_Z])
    facing = np.einsum("ij,ij->i", t.normals @ R.T, camera - world_pts) > 0
    segment = world_pts[facing]
    start = (x + 0.004, y - 0.003, yaw + np.radians(5.0))
    r = register(segment, t, [start], TABLE_Z, camera)
    assert np.hypot(r.x - x, r.y - y) * 1000 < 1.0
    assert abs(np.degrees((r.yaw - yaw + np.pi / 2) % np.pi - np.pi / 2)) < 0.5
    assert r.fitness > 0.99


def test_service_finds_every_block_of_a_clean_frame(scene, world, clean_frame, robot):
    service = VisionService(robot)
    obs = service.observe(clean_frame, q_arm=world.arm_qpos())
    assert len(obs) == len(scene.blocks)
    for b, o, dp, dyaw in _match(scene, obs):
        assert (o.class_name, o.face) == (b.class_name, b.posture)
        assert dp < 3.0, b.class_name
        assert dyaw < 2.0, b.class_name
        assert 0.0 < o.confidence <= 1.0


def test_service_copes_with_depth_noise(scene, world, noisy_frame, robot):
    service = VisionService(robot)
    t0 = time.perf_counter()
    obs = service.observe(noisy_frame, q_arm=world.arm_qpos())
    elapsed = time.perf_counter() - t0
    assert len(obs) == len(scene.blocks)
    for b, o, dp, dyaw in _match(scene, obs):
        assert (o.class_name, o.face) == (b.class_name, b.posture)
        assert dp < 3.0, b.class_name
        assert dyaw < 3.0, b.class_name
    assert elapsed < 5.0  # generous for a loaded 2-core CI machine; about 0.9 s here


def test_empty_table_gives_no_blocks(robot, clean_frame):
    world = scenes.World(robot)
    frame = _capture(world, 320, 180, noise=True)
    assert VisionService(robot).observe(frame, q_arm=world.arm_qpos()) == []


@pytest.mark.parametrize("value", [np.nan, 0.0, np.inf])
def test_depth_without_returns_gives_no_blocks(robot, clean_frame, value):
    frame = SimpleNamespace(
        depth=np.full(clean_frame.depth.shape, value, dtype=np.float32),
        rgb=clean_frame.rgb,
        intrinsics=clean_frame.intrinsics,
        T_world_camera=clean_frame.T_world_camera,
    )
    assert VisionService(robot).observe(frame) == []


def test_a_block_tilted_on_its_fillet_is_read_from_a_partial_view(robot):
    """Towers seed 147's first frame: its X1-Y3-Z2-FILLET rests on its fillet, and the camera
    sees the low end at a grazing angle (the segment's robust extent covers 81 of the
    footprint's 106 mm).  Centred on the segment, its template lost to an
    X1-Y2-Z2-TWINFILLET (fitness 0.79); the weak fit is searched again with hypotheses at the
    footprint's ends, and the block is read as itself, to within 3 mm and 3 deg."""
    from qpcastle.perception.detector import DEFAULT_WEIGHTS, Detector
    from qpcastle.perception.registration import RegistrationSettings
    from qpcastle.perception.service import VisionSettings
    from qpcastle.sim.robot_io import SimCamera

    postures = ("upright", "side", "upside_down", "end")  # config/towers.yaml
    scene = scenes.generate_scene(
        scenes.SceneSettings(kind="towers", n_blocks=5, postures=postures), 147, robot
    )
    (block,) = [b for b in scene.blocks if b.class_name == "X1-Y3-Z2-FILLET"]
    assert block.posture == "tilted_0"
    world = scenes.scene_world(scene, robot)
    frame = SimCamera(world, noise=DepthNoise(), seed=147).capture()
    detector = Detector.load(DEFAULT_WEIGHTS)
    T = block.T_world_block

    def read(settings=None):
        obs = VisionService(robot, detector=detector, settings=settings).observe(
            frame, q_arm=world.arm_qpos()
        )
        return min(obs, key=lambda o: np.linalg.norm(o.T_world_block.translation - T.translation))

    o = read()
    assert (o.class_name, o.face) == ("X1-Y3-Z2-FILLET", "tilted_0")
    assert 1000 * np.linalg.norm(o.T_world_block.translation - T.translation) < 3.0
    assert _yaw_error_deg(T.rotation, o.T_world_block.rotation, o.class_name) < 3.0
    # without the second search (no fit weak enough for it) the block is misread
    once = VisionSettings(registration=RegistrationSettings(partial_below_fitness=0.0))
    assert read(once).class_name != "X1-Y3-Z2-FILLET"
