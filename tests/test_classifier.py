"""The detector's second stage (the block classifier) and its use as the registration's class
prior: the RoI input's geometry, the shipped weights and their training seeds, look-alikes
told apart in a saved scene, and a block cut by the image border not read as a shorter one
(missing and damaged weights files: tests/test_detector.py, for both stages)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from qpcastle.perception.classifier import (  # noqa: E402
    DEFAULT_CLASSIFIER_WEIGHTS,
    ROI_GROW,
    ROI_SIZE,
    BlockClassifier,
    roi_input,
)
from qpcastle.perception.detector import CLASS_NAMES  # noqa: E402
from qpcastle.perception.train import BENCHMARK_SEEDS_BELOW  # noqa: E402

torch.set_num_threads(1)
SCENES = Path(__file__).parent / "scenes"


def test_roi_window_is_centred_on_the_box_and_its_scalars_are_metric():
    rgb = np.zeros((720, 1280, 3), np.uint8)
    rgb[300:340, 600:660] = 200  # a 60 x 40 px box
    depth = np.full((720, 1280), 1.2, np.float32)
    depth[300:340, 600:660] = 1.0
    x, sc = roi_input(rgb, depth, (600, 300, 660, 340), 500.0, 500.0)
    assert x.shape == (4, ROI_SIZE, ROI_SIZE)
    # the box fills 1 / ROI_GROW of the window's width, centred
    bright = np.flatnonzero(x[0, ROI_SIZE // 2] > 0.5)
    assert abs(len(bright) - ROI_SIZE / ROI_GROW) <= 2
    assert abs(bright.mean() - (ROI_SIZE - 1) / 2) <= 1.0
    # depth relative to the block's own range: 0 on it, +0.2 m / DEPTH_SCALE clipped around
    assert x[3, ROI_SIZE // 2, ROI_SIZE // 2] == pytest.approx(0.0)
    assert x[3, 1, 1] == pytest.approx(1.5)
    # 60 px at 1 m with f = 500 px: 0.12 m (scaled by 0.1 m); 40 px: 0.08 m
    assert sc[0] == pytest.approx(1.2, abs=1e-6)
    assert sc[1] == pytest.approx(0.8, abs=1e-6)
    assert sc[2] == pytest.approx(1.0)
    assert sc[3] == 0.0
    # a box at the image border is flagged, and the window outside the image is blank
    x, sc = roi_input(rgb, depth, (0, 300, 40, 340), 500.0, 500.0)
    assert sc[3] == 1.0
    assert np.all(x[:3, :, :4] == 0.0)


def _ranges(meta: dict, key: str) -> list[list[int]]:
    ranges = meta.get(key)
    assert ranges, f"weights metadata lacks {key}"
    return ranges


def test_shipped_weights_name_training_seeds_disjoint_from_the_benchmarks():
    from qpcastle.perception.detector import DEFAULT_WEIGHTS

    classifier = BlockClassifier.load(DEFAULT_CLASSIFIER_WEIGHTS)
    detector_meta = torch.load(DEFAULT_WEIGHTS, weights_only=True)["meta"]
    for meta in (classifier.meta, detector_meta):
        for key in ("train_scene_seeds", "val_scene_seeds"):
            for first, last in _ranges(meta, key):
                assert BENCHMARK_SEEDS_BELOW <= first <= last
        # training and held-out renders are disjoint too
        train = _ranges(meta, "train_scene_seeds")
        for v0, v1 in _ranges(meta, "val_scene_seeds"):
            assert all(v1 < t0 or v0 > t1 for t0, t1 in train)
    # the second stage alone tells the classes apart on held-out renders (the shipped run:
    # 0.918 of 1914 crops, heaps and leaning blocks among them; the target is 0.95)
    assert classifier.meta["val"]["rois"] >= 1000
    assert classifier.meta["val"]["class_accuracy"] >= 0.9
    assert DEFAULT_CLASSIFIER_WEIGHTS.stat().st_size < 5e6


def _frame(robot, scene_file: Path, tilt_to_row: tuple[int, int] | None = None):
    """World and one noisy 1280 x 720 frame of a saved scene; ``tilt_to_row`` (block index,
    image row): the camera pitched up until that block's centre projects onto that row."""
    import mujoco

    from qpcastle.sim.camera import RGBDCamera
    from qpcastle.sim.scene_physics import scene_world
    from qpcastle.sim.scene_yaml import load_scene_yaml
    from qpcastle.sim.truth import block_poses

    scene = load_scene_yaml(scene_file)
    world = scene_world(scene, robot)
    truth = block_poses(world)
    names = [f"block_{i}_{b.class_name}" for i, b in enumerate(scene.blocks)]
    with RGBDCamera(world.model, width=1280, height=720, seed=5) as cam:
        if tilt_to_row is not None:
            i, row = tilt_to_row
            v = cam.capture(world.data).project_world(truth[names[i]].translation[None])[0, 1]
            k = cam.intrinsics
            pitch = np.arctan((row - k.cy) / k.fy) - np.arctan((v - k.cy) / k.fy)
            dq, q = np.empty(4), np.empty(4)
            mujoco.mju_axisAngle2Quat(dq, np.array([1.0, 0.0, 0.0]), pitch)
            mujoco.mju_mulQuat(q, world.model.cam_quat[cam.camera_id].copy(), dq)
            world.model.cam_quat[cam.camera_id] = q
            mujoco.mj_forward(world.model, world.data)
        frame = cam.capture(world.data)
    return scene, world, frame, [truth[n] for n in names]


@pytest.fixture(scope="module")
def two_stages():
    from qpcastle.perception.detector import DEFAULT_WEIGHTS, Detector

    return Detector.load(DEFAULT_WEIGHTS), BlockClassifier.load(DEFAULT_CLASSIFIER_WEIGHTS)


def test_same_size_look_alikes_side_by_side_are_told_apart(robot, two_stages):
    from qpcastle.perception import VisionService

    detector, classifier = two_stages
    scene, world, frame, truth = _frame(robot, SCENES / "look_alikes_side_by_side.yaml")
    service = VisionService(robot, detector=detector, classifier=classifier)
    obs = service.observe(frame, q_arm=world.arm_qpos(), gripper_width=0.09)
    assert len(obs) == len(scene.blocks)
    for b, T in zip(scene.blocks, truth, strict=True):
        o = min(obs, key=lambda o: np.linalg.norm(o.T_world_block.translation - T.translation))
        assert o.class_name == b.class_name
        assert np.linalg.norm(o.T_world_block.translation[:2] - T.translation[:2]) < 0.003
    # the second stage alone reads each block's visible box (from the segmentation) right
    boxes = []
    for i in range(len(scene.blocks)):
        rows, cols = np.nonzero(frame.segmentation == i)
        boxes.append((cols.min(), rows.min(), cols.max() + 1, rows.max() + 1))
    k = frame.intrinsics
    probs = classifier.probabilities(frame.rgb, frame.depth, boxes, k.fx, k.fy)
    read = [CLASS_NAMES[int(np.argmax(p))] for p in probs]
    assert read == [b.class_name for b in scene.blocks]


@pytest.mark.parametrize("with_detector", [False, True])
def test_a_block_half_outside_the_image_is_not_read_as_a_shorter_one(robot, request, with_detector):
    from qpcastle.perception import VisionService

    scene, world, frame, truth = _frame(
        robot, SCENES / "long_block_cut_by_the_image_border.yaml", tilt_to_row=(0, 719)
    )
    # the long block is cut: part of it projects below the image
    ends = np.array([[0.11 - 0.06, 0.45, 0.88], [0.11 + 0.06, 0.45, 0.88]])
    v = frame.project_world(ends)[:, 1]
    assert v.max() > 720 and v.min() < 719
    if with_detector:
        detector, classifier = request.getfixturevalue("two_stages")
        service = VisionService(robot, detector=detector, classifier=classifier)
    else:
        service = VisionService(robot)
    obs, unread = service.observe_all(frame, q_arm=world.arm_qpos(), gripper_width=0.09)
    centre = truth[0].translation
    near = [o for o in obs if np.linalg.norm(o.T_world_block.translation[:2] - centre[:2]) < 0.1]
    assert all(o.class_name == "X1-Y4-Z2" for o in near), [o.class_name for o in near]
    # it is not forgotten: an unread segment where it lies
    assert near or any(np.linalg.norm(c[:2] - centre[:2]) < 0.1 for c in unread)
    # the block in full view is read
    other = truth[1].translation[:2]
    far = [o for o in obs if np.linalg.norm(o.T_world_block.translation[:2] - other) < 0.01]
    assert [o.class_name for o in far] == ["X1-Y1-Z2"]


def test_the_prior_moves_the_choice_between_look_alikes_by_its_log_ratio_only(robot):
    """Fits are ranked by score + prior_weight ln max(p, prior_min): between two look-alike
    classes whose fits score a gap apart, a prior whose weighted log-ratio exceeds the gap
    reads the class that fits worse, one below it does not, and no prior overturns a gap
    beyond prior_weight ln(1 / prior_min) (a class the geometry rules out stays out).  The
    top-profile term is off here: it adds a gap of its own to the ranking."""
    from qpcastle.perception import VisionService
    from qpcastle.perception.identification import identify
    from qpcastle.perception.registration import RegistrationSettings
    from qpcastle.perception.templates import distinct_templates

    scene, world, frame, truth = _frame(robot, SCENES / "look_alikes_side_by_side.yaml")
    service = VisionService(robot)
    pts, _ = service.points(frame, world.arm_qpos(), 0.09)
    cam = frame.T_world_camera.translation
    z = service.workcell.table.top_z
    s = RegistrationSettings(profile_weight=0.0)
    w, reach = s.prior_weight, s.prior_weight * np.log(1.0 / s.prior_min)

    def prior(winner, loser, log_ratio):  # p(loser) / p(winner) = exp(log_ratio)
        q = 1.0 / (1.0 + np.exp(-log_ratio))
        return {loser: q, winner: 1.0 - q}

    branches = set()
    # (block, its half-extents along x and y at its yaw (m), the look-alike it is tried against)
    for k, half, other in ((0, (0.0175, 0.0335), "X1-Y2-Z2-TWINFILLET"),
                           (1, (0.0335, 0.0175), "X1-Y2-Z2")):  # fmt: skip
        # the block's points (its neighbours stand 3 mm away): inside its footprint
        d = np.abs(pts[:, :2] - truth[k].translation[:2])
        seg = pts[(d[:, 0] < half[0]) & (d[:, 1] < half[1])]
        pair = (scene.blocks[k].class_name, other)
        alone = {n: identify(seg, z, distinct_templates((n,)), cam, s).score for n in pair}
        both = distinct_templates(pair)
        winner, loser = sorted(pair, key=lambda n: -alone[n])
        gap = alone[winner] - alone[loser]
        assert identify(seg, z, both, cam, s).class_name == winner == pair[0]
        if gap + 0.03 < reach:
            branches.add("within reach")
            flipped = identify(seg, z, both, cam, s, prior=prior(winner, loser, (gap + 0.03) / w))
            assert flipped.class_name == loser
            assert flipped.score == pytest.approx(alone[loser], abs=0.02)  # stays geometric
            held = identify(seg, z, both, cam, s, prior=prior(winner, loser, (gap - 0.03) / w))
            assert held.class_name == winner
        else:
            branches.add("beyond reach")
            certain = {loser: 1.0, winner: 0.0}
            assert identify(seg, z, both, cam, s, prior=certain).class_name == winner
    assert branches == {"within reach", "beyond reach"}
