"""Scenes (seeded generator, YAML scenes) and the RGB-D camera (depth, segmentation, noise)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpcastle.model import ConfigError
from qpcastle.sim import scenes
from qpcastle.sim.camera import (
    CameraIntrinsics,
    DepthNoise,
    RGBDCamera,
    apply_depth_noise,
)
from qpcastle.sim.scenes import (
    Scene,
    SceneSettings,
    block_qpos,
    generate_scene,
    load_scene_yaml,
    posture_category,
    save_scene_yaml,
    scene_world,
    validate_scene,
)
from qpcastle.sim.settings import CameraSettings
from qpcastle.sim.world import World

TABLE_Z = 0.866
SHOULDER_XY = np.array([0.50, 0.35])
LYING = ("upright", "upside_down", "side", "end")
CASTLE_CLASSES = ("X1-Y2-Z2", "X1-Y2-Z2", "X2-Y2-Z2", "X1-Y4-Z2", "X1-Y1-Z2", "X1-Y3-Z2")

SETTINGS = {
    "single": SceneSettings(kind="single"),
    "per_class": SceneSettings(kind="per_class", n_blocks=6),
    "towers": SceneSettings(kind="towers", n_blocks=6, postures=LYING),
    "castle": SceneSettings(kind="castle", classes=CASTLE_CLASSES, postures=(*LYING, "leaning")),
}


@pytest.fixture(scope="module")
def generated(robot) -> dict[tuple[str, int], Scene]:
    """Three seeds per kind, generated once for the module."""
    return {
        (kind, seed): generate_scene(s, seed, robot)
        for kind, s in SETTINGS.items()
        for seed in (1, 2, 3)
    }


def _write(tmp_path, text: str):
    path = tmp_path / "scene.yaml"
    path.write_text(text)
    return path


# -- the generator ---------------------------------------------------------------------------


def test_same_seed_gives_the_same_settled_scene_bit_for_bit(robot):
    a = generate_scene(SETTINGS["towers"], 11, robot)
    b = generate_scene(SETTINGS["towers"], 11, robot)
    c = generate_scene(SETTINGS["towers"], 12, robot)
    assert np.array_equal(a.qpos, b.qpos)  # exact, not close
    assert [x.posture for x in a.blocks] == [x.posture for x in b.blocks]
    assert [x.rgba for x in a.blocks] == [x.rgba for x in b.blocks]
    assert not np.array_equal(a.qpos[:, :3], c.qpos[:, :3])


@pytest.mark.parametrize("kind", list(SETTINGS))
def test_spawn_rules_hold_on_the_settled_poses(generated, kind):
    for seed in (1, 2, 3):
        scene = generated[(kind, seed)]
        assert scene.settled and scene.kind == kind and scene.seed == seed
        centres = np.array([b.centre for b in scene.blocks])
        r = np.array([b.footprint_radius for b in scene.blocks])
        assert np.all(np.hypot(*(centres[:, :2] - SHOULDER_XY).T) >= 0.15)
        if kind != "castle":
            on_stand = (centres[:, 0] > 0.6) & (centres[:, 1] > 0.5)
            assert not on_stand.any()
        for i, bi in enumerate(scene.blocks):
            low = bi.hull_world()[:, 2].min()
            assert abs(low - TABLE_Z) < 0.002  # lowest point on the table top (m)
            xy = bi.corners_world()[:, :2]
            assert np.all(xy >= 0.0) and np.all(xy[:, 0] <= 1.0) and np.all(xy[:, 1] <= 0.8)
            for j in range(i):
                if bi.leans_on == j or scene.blocks[j].leans_on == i:
                    continue
                gap = np.linalg.norm(centres[i, :2] - centres[j, :2])
                assert gap >= r[i] + r[j] + 0.06


def test_kinds_have_their_classes_and_postures(generated):
    for seed in (1, 2, 3):
        assert len(generated[("single", seed)].blocks) == 1
        per_class = generated[("per_class", seed)]
        assert len(set(per_class.class_names)) == 6
        for kind in ("single", "per_class"):
            assert all(b.posture == "upright" for b in generated[(kind, seed)].blocks)
        assert generated[("castle", seed)].class_names == CASTLE_CLASSES


def test_settled_blocks_stay_at_rest(robot, generated):
    scene = generated[("towers", 1)]
    world = scene_world(scene, robot)
    q0 = block_qpos(world.model, world.data)
    world.step(100)  # 0.2 s
    q1 = block_qpos(world.model, world.data)
    assert np.abs(q1[:, :3] - q0[:, :3]).max() < 5e-4  # m
    v = world.data.qvel[8:].reshape(-1, 6)
    assert np.linalg.norm(v[:, :3], axis=1).max() < 1e-3  # m/s


def test_lying_postures_appear_in_towers_scenes(generated):
    faces = [b for s in (1, 2, 3) for b in generated[("towers", s)].blocks]
    categories = {posture_category(b.block.resting_face(b.posture)) for b in faces}
    assert categories - {"upright"}, "no block lies on a side, an end or upside down"


def test_castle_scenes_have_blocks_leaning_on_others(robot):
    leaning = []
    for seed in range(6):
        scene = generate_scene(SETTINGS["castle"], seed, robot)
        leaning += [(scene, b) for b in scene.blocks if b.posture == "leaning"]
    assert leaning
    for scene, b in leaning:
        tilt = math.degrees(math.acos(np.clip(b.rotation[2, 2], -1, 1)))
        assert 10.0 < tilt < 80.0 or 100.0 < tilt < 170.0
        partner = scene.blocks[b.leans_on]
        assert np.linalg.norm(b.centre[:2] - partner.centre[:2]) < 0.15  # next to it (m)


def test_towers_scenes_have_heaps_of_blocks_lying_on_blocks(robot, tmp_path):
    """With ``heap`` allowed, settled towers scenes hold blocks lying on a face on top of
    another block (above the table by at least the lower block's height, its centre over the
    lower block's footprint), heaps of at most three; the scene meets the spawn rules and its
    YAML file keeps who lies on whom."""
    settings = SceneSettings(
        kind="towers", n_blocks=6, postures=("upright", "side", "upside_down", "heap")
    )
    top_z = robot.workcell.table.top_z
    heaped = []
    for seed in (101, 102, 103):
        scene = generate_scene(settings, seed, robot)
        assert validate_scene(scene, robot) == []
        for b in scene.blocks:
            if b.rests_on is None:
                continue
            under = scene.blocks[b.rests_on]
            heaped.append(b)
            low = float(b.hull_world()[:, 2].min())
            assert low >= top_z + 0.015  # lying on a block at least a Z1 high
            assert np.linalg.norm(b.centre[:2] - under.centre[:2]) <= under.footprint_radius
            assert under.rests_on is None or scene.blocks[under.rests_on].rests_on is None
        path = tmp_path / f"heap{seed}.yaml"
        save_scene_yaml(scene, path)
        assert [b.rests_on for b in load_scene_yaml(path).blocks] == [
            b.rests_on for b in scene.blocks
        ]
    assert len(heaped) >= 2


def test_heaps_are_for_castle_and_towers_scenes():
    with pytest.raises(ValueError, match="heap"):
        SceneSettings(kind="per_class", postures=("upright", "heap"))
    with pytest.raises(ValueError, match="heap needs a resting posture"):
        SceneSettings(kind="towers", n_blocks=3, postures=("heap",))


# -- bad input ---------------------------------------------------------------------------------


def test_unknown_class_is_refused():
    with pytest.raises(ValueError, match="X9-Y9-Z9"):
        SceneSettings(kind="towers", n_blocks=2, classes=("X1-Y2-Z2", "X9-Y9-Z9"))


def test_too_many_blocks_fail_before_anything_is_simulated(robot, monkeypatch):
    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated a scene that cannot be placed")

    monkeypatch.setattr(scenes, "scene_world", no_simulation)
    too_many = SceneSettings(kind="towers", n_blocks=40, classes=("X1-Y4-Z2",))
    with pytest.raises(ValueError, match="could not place 40 blocks"):
        generate_scene(too_many, 0, robot)
    # fits the area estimate, but not the rejection sampler either
    crowded = SceneSettings(
        kind="towers", n_blocks=14, classes=("X2-Y2-Z2",), spawn={"max_restarts": 3}
    )
    with pytest.raises(ValueError, match="could not place 14 blocks"):
        generate_scene(crowded, 0, robot)


def test_per_class_scene_needs_distinct_classes():
    with pytest.raises(ValueError, match="n_blocks"):
        SceneSettings(kind="per_class", n_blocks=3, classes=("X1-Y2-Z2", "X2-Y2-Z2"))


# -- YAML scenes ---------------------------------------------------------------------------------


def test_yaml_scene_round_trips_exactly(tmp_path, generated):
    scene = generated[("castle", 2)]
    path = tmp_path / "castle.yaml"
    save_scene_yaml(scene, path)
    loaded = load_scene_yaml(path)
    assert np.array_equal(loaded.qpos, scene.qpos)
    assert loaded.class_names == scene.class_names
    assert [b.posture for b in loaded.blocks] == [b.posture for b in scene.blocks]
    assert [b.leans_on for b in loaded.blocks] == [b.leans_on for b in scene.blocks]
    assert (loaded.kind, loaded.seed, loaded.settled) == ("castle", 2, True)


def test_yaml_posture_places_the_block_on_the_table(tmp_path):
    path = _write(
        tmp_path,
        "kind: towers\nblocks:\n"
        "  - {class: X1-Y2-Z2, posture: side_x+, xy: [0.30, 0.55], yaw: 0.4}\n"
        "  - {class: X1-Y4-Z1, position: [0.25, 0.35, 0.866], rpy: [0, 0, 1.57]}\n",
    )
    scene = load_scene_yaml(path)
    side, flat = scene.blocks
    assert np.allclose(side.centre[:2], [0.30, 0.55], atol=1e-12)
    assert abs(side.hull_world()[:, 2].min() - TABLE_Z) < 1e-9
    assert flat.posture == "upright" and not scene.settled


def test_yaml_unknown_class_names_the_field(tmp_path):
    path = _write(tmp_path, "kind: towers\nblocks:\n  - {class: X7-Y1-Z2, xy: [0.3, 0.5]}\n")
    with pytest.raises(ConfigError) as err:
        load_scene_yaml(path)
    assert err.value.field == "blocks.0.class" and err.value.path == str(path)


def test_yaml_pose_under_the_table_names_the_field(tmp_path):
    path = _write(
        tmp_path,
        "kind: towers\nblocks:\n"
        "  - {class: X1-Y2-Z2, posture: upright, xy: [0.30, 0.55]}\n"
        "  - {class: X1-Y2-Z2, position: [0.25, 0.35, 0.860]}\n",
    )
    with pytest.raises(ConfigError) as err:
        load_scene_yaml(path)
    assert err.value.field == "blocks.1.position"


def test_yaml_overlapping_blocks_are_refused(tmp_path):
    path = _write(
        tmp_path,
        "kind: towers\nblocks:\n"
        "  - {class: X1-Y2-Z2, posture: upright, xy: [0.30, 0.55]}\n"
        "  - {class: X2-Y2-Z2, posture: upright, xy: [0.31, 0.56]}\n",
    )
    with pytest.raises(ConfigError) as err:
        load_scene_yaml(path)
    assert err.value.field == "blocks.1"


def test_yaml_stack_is_not_an_overlap(tmp_path):
    path = _write(
        tmp_path,
        "kind: towers\nblocks:\n"
        "  - {class: X1-Y2-Z2, position: [0.30, 0.55, 0.866]}\n"
        "  - {class: X1-Y2-Z2, position: [0.30, 0.55, 0.9035]}\n",
    )
    assert len(load_scene_yaml(path).blocks) == 2


# -- the camera ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def camera_world(robot, tmp_path_factory) -> World:
    path = tmp_path_factory.mktemp("cam") / "scene.yaml"
    path.write_text(
        "kind: towers\nblocks:\n"
        "  - {class: X2-Y2-Z2, posture: upright, xy: [0.25, 0.50], yaw: 0.3}\n"
        "  - {class: X1-Y4-Z2, posture: side_x+, xy: [0.75, 0.30], yaw: 1.0}\n"
        "  - {class: X1-Y2-Z2, posture: end_y+, xy: [0.30, 0.70]}\n"
        "  - {class: X1-Y1-Z2, posture: upright, xy: [0.85, 0.60]}\n"
    )
    return scene_world(load_scene_yaml(path), robot)


@pytest.fixture(scope="module")
def clean_camera(camera_world):
    cam = RGBDCamera(camera_world.model, width=320, height=180, noise=DepthNoise(enabled=False))
    yield cam
    cam.close()


def test_intrinsics_follow_mujocos_fovy():
    cam = CameraSettings()
    K = CameraIntrinsics.from_fovx(1280, 720, cam.hfov)
    assert K.fx == pytest.approx(K.fy, rel=1e-12)
    assert K.fovy == pytest.approx(cam.fovy, abs=1e-12)
    assert K.fovx == pytest.approx(cam.hfov, abs=1e-12)
    assert (K.cx, K.cy) == (639.5, 359.5)


def test_depth_is_metric_z_along_the_optical_axis(camera_world, clean_camera):
    _, depth, seg = clean_camera.render_true(camera_world.data)
    K = clean_camera.intrinsics
    T = clean_camera.T_world_camera(camera_world.data)
    # expected depth of the table plane z = TABLE_Z along each pixel's ray (x/z, y/z, 1)
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, float)], -1)
    z_plane = (TABLE_Z - T.translation[2]) / (rays @ T.rotation[2])
    p_world = T.translation + (rays * z_plane[..., None]) @ T.rotation.T
    table = (
        (seg < 0)
        & (p_world[..., 0] > 0.05)
        & (p_world[..., 0] < 0.95)
        & (p_world[..., 1] > 0.25)
        & (p_world[..., 1] < 0.75)
        & (np.abs(depth - z_plane) < 0.05)
    )
    assert table.sum() > 3000
    assert np.abs(depth[table] - z_plane[table]).max() < 1e-3  # m
    # back-projection lands on the table plane
    points = K.backproject(depth)[table] @ T.rotation.T + T.translation
    assert np.abs(points[:, 2] - TABLE_Z).max() < 1e-3  # m


def test_segmentation_labels_each_visible_block(camera_world, clean_camera):
    _, depth, seg = clean_camera.render_true(camera_world.data)
    K = clean_camera.intrinsics
    T = clean_camera.T_world_camera(camera_world.data)
    points = K.backproject(depth) @ T.rotation.T + T.translation
    m, d = camera_world.model, camera_world.data
    for i in range(4):
        mask = seg == i
        assert mask.sum() >= 10, f"block {i} not labelled"
        body = next(b for b in range(m.nbody) if m.body(b).name.startswith(f"block_{i}_"))
        dist = np.linalg.norm(points[mask] - d.xpos[body], axis=1)
        assert dist.max() < 0.14  # every labelled pixel lies on that block (m)
    assert set(np.unique(seg)) == {-1, 0, 1, 2, 3}


def test_depth_noise_drops_pixels_and_grows_with_distance(camera_world, clean_camera):
    _, depth, seg = clean_camera.render_true(camera_world.data)
    noise = DepthNoise()
    noisy = apply_depth_noise(depth, noise, np.random.default_rng(5))
    valid = np.isfinite(depth) & (depth <= noise.max_range)
    dropped = valid & np.isnan(noisy)
    assert 0.003 < dropped.sum() / valid.sum() < 0.05
    err = (noisy - depth)[valid & ~dropped]
    z = depth[valid & ~dropped]
    near, far = z < 1.1, z > 1.6
    assert near.sum() > 1000 and far.sum() > 1000
    std_near, std_far = err[near].std(), err[far].std()
    assert std_far > 1.5 * std_near
    assert std_near == pytest.approx(noise.sigma(z[near]).mean(), rel=0.15)
    assert std_far == pytest.approx(noise.sigma(z[far]).mean(), rel=0.15)
    # blocks' occlusion borders drop far more often than the open table
    blocks = seg >= 0
    border = blocks ^ (
        blocks & np.roll(blocks, 1, 0) & np.roll(blocks, -1, 0) & np.roll(blocks, 1, 1)
    )
    assert dropped[border].mean() > 5 * dropped[valid & ~blocks].mean()
    assert np.all(np.isnan(apply_depth_noise(np.full((4, 4), 3.5), noise, np.random.default_rng())))


def test_capture_is_reproducible_for_a_seed(camera_world):
    frames = []
    for _ in range(2):
        with RGBDCamera(camera_world.model, width=160, height=90, seed=3) as cam:
            frames.append(cam.capture(camera_world.data))
    a, b = frames
    assert np.array_equal(a.depth, b.depth, equal_nan=True)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.segmentation, b.segmentation)
    assert np.isnan(a.depth).any()
    assert a.timestamp == camera_world.data.time
    assert not a.depth.flags.writeable


def test_default_camera_sees_every_block_of_generated_scenes(robot, generated):
    world = scene_world(generated[("per_class", 1)], robot)
    with RGBDCamera(world.model) as cam:  # the default 1280 x 720
        frame = cam.capture(world.data)
    assert frame.rgb.shape == (720, 1280, 3) and frame.depth.dtype == np.float32
    labels = set(np.unique(frame.segmentation)) - {-1}
    assert labels == set(range(6))
    for scene in generated.values():
        uv = frame.project_world(np.array([b.centre for b in scene.blocks]))
        assert np.all((uv >= 0) & (uv <= [1279, 719])), f"a block of seed {scene.seed} unseen"
