"""The block detector: NMS, the network's output grid, the shipped weights on a fixed scene,
and clear errors for missing or damaged weights."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from qpcastle.perception.classifier import BlockClassifier  # noqa: E402
from qpcastle.perception.detector import (  # noqa: E402
    CLASS_NAMES,
    DEFAULT_WEIGHTS,
    INPUT_HW,
    STRIDE,
    Detector,
    DetectorNet,
    nms,
)

torch.set_num_threads(1)


def test_nms_drops_overlapping_lower_scores_and_keeps_disjoint_boxes():
    boxes = torch.tensor(
        [[0, 0, 10, 10], [1, 1, 11, 11], [20, 20, 30, 30], [0, 0, 10, 9]], dtype=torch.float32
    )
    scores = torch.tensor([0.9, 0.8, 0.7, 0.95])
    keep = nms(boxes, scores, 0.45)
    assert keep.tolist() == [3, 2]  # 0 (IoU 0.9 with 3) and 1 (0.61 with 3) are suppressed


def test_nms_below_threshold_keeps_both_and_class_aware_keeps_other_classes():
    boxes = torch.tensor([[0, 0, 10, 10], [5, 0, 15, 10]], dtype=torch.float32)  # IoU 1/3
    scores = torch.tensor([0.5, 0.6])
    assert nms(boxes, scores, 0.45).tolist() == [1, 0]
    assert nms(boxes, scores, 0.3).tolist() == [1]
    assert nms(boxes, scores, 0.3, class_ids=torch.tensor([0, 1])).tolist() == [1, 0]
    assert nms(torch.zeros(0, 4), torch.zeros(0)).numel() == 0


def test_network_output_is_one_cell_per_stride_with_box_objectness_and_classes():
    net = DetectorNet().eval()
    with torch.no_grad():
        out = net(torch.zeros(2, 3, *INPUT_HW))
    assert out.shape == (2, 5 + len(CLASS_NAMES), INPUT_HW[0] // STRIDE, INPUT_HW[1] // STRIDE)


# both stages' weights files: the box finder's and the classifier's
LOADERS = pytest.mark.parametrize(
    "load", [Detector.load, BlockClassifier.load], ids=["detector", "classifier"]
)


@LOADERS
def test_missing_weights_name_the_file(tmp_path, load):
    path = tmp_path / "nope.pt"
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load(path)


@LOADERS
def test_corrupt_weights_name_the_file(tmp_path, load):
    path = tmp_path / "broken.pt"
    path.write_bytes(b"not a torch file at all")
    with pytest.raises(ValueError, match="broken.pt"):
        load(path)
    other = tmp_path / "other.pt"
    torch.save({"format": "something-else"}, other)
    with pytest.raises(ValueError, match="other.pt"):
        load(other)


def test_shipped_weights_are_small():
    assert DEFAULT_WEIGHTS.is_file(), f"shipped detector weights missing: {DEFAULT_WEIGHTS}"
    assert DEFAULT_WEIGHTS.stat().st_size < 10e6


@pytest.fixture(scope="module")
def fixed_scene_frame(robot):
    """A per-class scene of all 11 classes (seed 7), one 1280 x 720 image and its boxes."""
    from qpcastle.sim.camera import DepthNoise, RGBDCamera
    from qpcastle.sim.scenes import SceneSettings, generate_scene, scene_world

    scene = generate_scene(SceneSettings(kind="per_class", n_blocks=11), 7, robot)
    world = scene_world(scene, robot)
    with RGBDCamera(world.model, width=1280, height=720, noise=DepthNoise(enabled=False)) as cam:
        rgb, _, seg = cam.render_true(world.data)
    truth = []
    for i, b in enumerate(scene.blocks):
        rows, cols = np.nonzero(seg == i)
        if rows.size >= 80:  # 20 px at the detector's half resolution
            truth.append(
                (np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1]), b.class_name)
            )
    return rgb, truth


def _iou(a, b):
    lt, rb = np.maximum(a[:2], b[:2]), np.minimum(a[2:], b[2:])
    inter = np.prod(np.clip(rb - lt, 0, None))
    return inter / (np.prod(a[2:] - a[:2]) + np.prod(b[2:] - b[:2]) - inter)


def test_shipped_weights_find_the_blocks_of_a_fixed_scene(fixed_scene_frame):
    # The weights file must ship: a missing file fails here (FileNotFoundError), never skips.
    detector = Detector.load(DEFAULT_WEIGHTS)
    rgb, truth = fixed_scene_frame
    detections = detector.detect(rgb)
    assert len(truth) >= 9
    found = right_class = 0
    for box, name in truth:
        ious = [_iou(box, d.bbox_xyxy) for d in detections]
        if ious and max(ious) >= 0.5:
            found += 1
            right_class += detections[int(np.argmax(ious))].class_name == name
    # Thresholds set from the shipped run (2304 images of training scenes 10,000,000 on, 20
    # epochs, seed 0: 11/11 found, 9/11 with the right class in this all-classes scene; on its
    # held-out renders recall 0.949 at IoU 0.5, class accuracy 0.588).  This first stage sees
    # the table at half resolution; the class is the second stage's (the classifier of the
    # full-resolution crop, tests/test_classifier.py) and the registration's.  Chance is 1/11.
    assert found / len(truth) >= 0.8
    assert right_class / len(truth) >= 0.45
    assert len(detections) <= len(truth) + 3


def test_service_with_the_detector_finds_class_and_pose(robot):
    from qpcastle.perception import VisionService
    from qpcastle.sim.camera import RGBDCamera
    from qpcastle.sim.scenes import SceneSettings, generate_scene, scene_world
    from qpcastle.sim.truth import block_poses

    scene = generate_scene(SceneSettings(kind="per_class", n_blocks=4), 21, robot)
    world = scene_world(scene, robot)
    with RGBDCamera(world.model, width=1280, height=720, seed=3) as cam:
        frame = cam.capture(world.data)
    service = VisionService(robot, detector=Detector.load(DEFAULT_WEIGHTS))
    obs = service.observe(frame, q_arm=world.arm_qpos(), gripper_width=0.09)
    truth = block_poses(world)
    assert len(obs) == len(scene.blocks)
    for i, b in enumerate(scene.blocks):
        T = truth[f"block_{i}_{b.class_name}"]
        o = min(obs, key=lambda o: np.linalg.norm(o.T_world_block.translation - T.translation))
        assert o.class_name == b.class_name
        assert np.linalg.norm(o.T_world_block.translation[:2] - T.translation[:2]) < 0.005
