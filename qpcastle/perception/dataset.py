"""Offline tooling: render the detector's training images from our own scene generator.

Nothing here runs inside a task.  The simulator is imported lazily inside the functions, so
that importing :mod:`qpcastle.perception` never pulls in :mod:`qpcastle.sim` (perception
imports ``model`` only; see architecture.md).

One *scene* is generated and settled per seed (:func:`_scene_settings`): ``per_class``
upright; ``towers`` with upright and lying blocks; or a ``castle`` scene whose class list is
weighted towards the same-size look-alikes (plain, chamfer and twin fillet; plain and fillet),
in any lying posture, leaning on each other or heaped.  It is rendered ``views_per_scene``
times, each with its own domain randomisation:

- block colours drawn from a palette (the scene generator's plus a few more), and a small
  per-block RGB jitter; the table, box and arm colours jittered;
- light positions and intensities scaled;
- the camera pose perturbed by a few mm and about 0.5 degree, in ``wide_tilt_prob`` of the
  views by 2 degrees (blocks cut by the image border);
- the arm at a random configuration near home in most views (it is in view during tasks);
- per-image hue, brightness and contrast jitter and Gaussian pixel noise on the RGB; the
  camera's depth noise (:class:`~qpcastle.sim.camera.DepthNoise`) on the depth.

Images are rendered at the camera's 1280 x 720.  The detector's sample is the crop window
(:data:`~qpcastle.perception.detector.CROP_UV`) resized to its input as
:meth:`~qpcastle.perception.detector.Detector.detect` does; labels come from the segmentation
render: per block index, the bounding box of its visible pixels inside the crop (x0, y0, x1,
y1 in input pixels, x1/y1 exclusive), blocks with fewer than ``min_pixels`` visible pixels
skipped.  The classifier's samples (:class:`RoiSample`) are the full-resolution RGB-D crops of
:func:`~qpcastle.perception.classifier.roi_input` around each block's visible box, its edges
jittered, for blocks of at least ``min_roi_pixels`` visible pixels.

Shards are compressed ``.npz`` files under the cache directory (default
``out/detector_data/``): detector shards ``images`` (N, H, W, 3) uint8, ``boxes`` (M, 4)
float32, ``labels`` (M,) int64 class index (order of
:data:`~qpcastle.model.blocks.BLOCK_CLASSES`), ``image_index`` (M,) int64; classifier shards
``x`` (N, 4, S, S) float16, ``scalars`` (N, 4) float32, ``labels`` (N,) int64.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .detector import CLASS_NAMES, input_crop

__all__ = [
    "RENDER_HW",
    "DatasetSettings",
    "RoiSample",
    "Sample",
    "load_roi_shards",
    "load_shards",
    "render_samples",
    "write_roi_shard",
    "write_shards",
]

#: Render size (H, W) of the training images: the task camera's.
RENDER_HW = (720, 1280)
_LYING = ("upright", "upside_down", "side", "end")
#: Classes of one footprint and height that only the top tells apart.
LOOK_ALIKES = (
    ("X1-Y2-Z2", "X1-Y2-Z2-CHAMFER", "X1-Y2-Z2-TWINFILLET"),
    ("X1-Y3-Z2", "X1-Y3-Z2-FILLET"),
    ("X2-Y2-Z2", "X2-Y2-Z2-FILLET"),
)
_EXTRA_PALETTE = (
    (0.10, 0.10, 0.12, 1.0),  # black
    (0.55, 0.55, 0.58, 1.0),  # grey
    (0.95, 0.55, 0.70, 1.0),  # pink
    (0.55, 0.85, 0.25, 1.0),  # lime
    (0.45, 0.28, 0.12, 1.0),  # brown
)


@dataclass(frozen=True)
class DatasetSettings:
    """views_per_scene: renders of each generated scene; min_pixels: visible pixels (input
    resolution) a block needs to be labelled; min_roi_pixels: (full resolution) to give a
    classifier sample; box_jitter: standard deviation of a RoI box's edges (fraction of its
    side); arm_prob: chance that a view moves the arm; camera_tilt_deg: standard deviation of
    the camera's rotation (usual, wide); wide_tilt_prob: chance of the wide one."""

    views_per_scene: int = 4
    min_pixels: int = 20
    min_roi_pixels: int = 60
    box_jitter: float = 0.06
    arm_prob: float = 0.7
    pixel_noise_sigma: tuple[float, float] = (0.0, 6.0)
    camera_tilt_deg: tuple[float, float] = (0.5, 2.0)
    wide_tilt_prob: float = 0.25


@dataclass(frozen=True)
class Sample:
    """One training image: ``image`` (H, W, 3) uint8 at :data:`INPUT_HW`, ``boxes`` (M, 4)
    float32 xyxy input pixels, ``labels`` (M,) int64 class indices."""

    image: np.ndarray
    boxes: np.ndarray
    labels: np.ndarray


@dataclass(frozen=True)
class RoiSample:
    """One classifier sample: ``x`` (4, S, S) float16 and ``scalars`` (4,) float32 of
    :func:`~qpcastle.perception.classifier.roi_input`, ``label`` the class index."""

    x: np.ndarray
    scalars: np.ndarray
    label: int


def _scene_settings(rng: np.random.Generator):
    """per_class (30 %), towers (30 %), or a castle scene of look-alikes (40 %): each block
    of 6-12 drawn from a look-alike group with probability 0.6, else from every class, in any
    lying posture, with leaning blocks (half the scenes) or heaps (a quarter)."""
    from ..sim.scenes import SceneSettings

    u = rng.random()
    if u < 0.3:
        return SceneSettings(kind="per_class", n_blocks=int(rng.integers(6, 12)))
    if u < 0.6:
        return SceneSettings(kind="towers", n_blocks=int(rng.integers(5, 11)), postures=_LYING)
    names = []
    for _ in range(int(rng.integers(6, 13))):
        if rng.random() < 0.6:
            group = LOOK_ALIKES[int(rng.integers(len(LOOK_ALIKES)))]
            names.append(group[int(rng.integers(len(group)))])
        else:
            names.append(CLASS_NAMES[int(rng.integers(len(CLASS_NAMES)))])
    postures = _LYING
    v = rng.random()
    if v < 0.5:
        postures = (*_LYING, "leaning")
    elif v < 0.75:
        postures = (*_LYING, "heap")
    return SceneSettings(kind="castle", classes=tuple(names), postures=postures)


def _colour_jitter(rgb: np.ndarray, rng: np.random.Generator, sigma: tuple[float, float]):
    import cv2

    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).astype(np.int16)
    hsv[..., 0] = (hsv[..., 0] + int(rng.integers(-6, 7))) % 180
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(0.8, 1.2), 0, 255)
    out = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB).astype(np.float32)
    contrast, brightness = rng.uniform(0.75, 1.25), rng.uniform(-25, 25)
    out = (out - 128.0) * contrast + 128.0 + brightness
    out += rng.normal(0.0, rng.uniform(*sigma), out.shape)
    return np.clip(out, 0, 255).astype(np.uint8)


def _labels_from_segmentation(seg: np.ndarray, class_of: dict[int, int], min_pixels: int):
    boxes, labels = [], []
    for index, cls in class_of.items():
        rows, cols = np.nonzero(seg == index)
        if rows.size < min_pixels:
            continue
        boxes.append([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1])
        labels.append(cls)
    return (
        np.asarray(boxes, dtype=np.float32).reshape(-1, 4),
        np.asarray(labels, dtype=np.int64),
    )


def _jitter_box(box: np.ndarray, rng: np.random.Generator, sigma: float) -> np.ndarray:
    """A box (x0, y0, x1, y1) with each edge moved by N(0, sigma * side): a detector's box is
    a few pixels off the visible extent."""
    w, h = box[2] - box[0], box[3] - box[1]
    return box + rng.normal(0.0, sigma, 4) * np.array([w, h, w, h])


def render_samples(
    seed: int, settings: DatasetSettings | None = None, robot=None
) -> tuple[list[Sample], list[RoiSample]]:
    """Generate the scene of ``seed`` and render ``views_per_scene`` randomised views of it:
    the detector's samples (the crop window at input size) and the classifier's RoIs (every
    block with ``min_roi_pixels`` visible pixels, its box jittered, from the full-resolution
    RGB and the noisy depth).

    Deterministic for a seed (up to the GPU/EGL rasteriser).  ``robot``: a
    :class:`~qpcastle.model.RobotModel` to reuse (built when None).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import cv2
    import mujoco

    from ..model import RobotModel
    from ..sim.camera import DepthNoise, RGBDCamera, apply_depth_noise
    from ..sim.scenes import PALETTE, generate_scene, scene_world
    from .classifier import roi_input

    s = settings if settings is not None else DatasetSettings()
    robot = robot if robot is not None else RobotModel()
    rng = np.random.default_rng(seed)
    scene = generate_scene(_scene_settings(rng), int(seed), robot)
    world = scene_world(scene, robot)
    m, d = world.model, world.data
    class_of = {i: CLASS_NAMES.index(b.class_name) for i, b in enumerate(scene.blocks)}
    palette = np.array(PALETTE + _EXTRA_PALETTE)
    cam_id = world.camera_id
    cam_pos0, cam_quat0 = m.cam_pos[cam_id].copy(), m.cam_quat[cam_id].copy()
    light_pos0, light_diffuse0 = m.light_pos.copy(), m.light_diffuse.copy()
    geom_rgba0 = m.geom_rgba.copy()
    camera = RGBDCamera(m, width=RENDER_HW[1], height=RENDER_HW[0], noise=DepthNoise(enabled=False))
    noise = DepthNoise()
    fx, fy = float(camera.intrinsics.fx), float(camera.intrinsics.fy)
    block_of_geom = camera.geom_labels
    q_home = world.Q_HOME.copy()
    samples, rois = [], []
    try:
        for _ in range(s.views_per_scene):
            rgba = geom_rgba0.copy()
            other = block_of_geom < 0
            rgba[other, :3] = np.clip(rgba[other, :3] * rng.uniform(0.8, 1.2, (1, 3)), 0, 1)
            for b in range(len(scene.blocks)):
                colour = palette[rng.integers(len(palette)), :3] + rng.normal(0, 0.04, 3)
                rgba[block_of_geom == b, :3] = np.clip(colour, 0, 1)
            m.geom_rgba[:] = rgba
            m.light_pos[:] = light_pos0 + rng.normal(0, 0.3, light_pos0.shape)
            m.light_diffuse[:] = np.clip(light_diffuse0 * rng.uniform(0.6, 1.4), 0, 1)
            m.cam_pos[cam_id] = cam_pos0 + rng.normal(0, 0.004, 3)
            tilt = s.camera_tilt_deg[int(rng.random() < s.wide_tilt_prob)]
            dq = np.empty(4)
            mujoco.mju_axisAngle2Quat(dq, rng.normal(size=3), np.radians(rng.normal(0, tilt)))
            q = np.empty(4)
            mujoco.mju_mulQuat(q, cam_quat0, dq)
            m.cam_quat[cam_id] = q
            if rng.random() < s.arm_prob:
                world.set_arm_qpos(q_home + rng.uniform(-0.6, 0.6, 6))
            else:
                world.set_arm_qpos(q_home)
            mujoco.mj_forward(m, d)
            rgb, depth, seg = camera.render_true(d)
            rgb = _colour_jitter(np.ascontiguousarray(rgb), rng, s.pixel_noise_sigma)
            # the detector: the crop window at input size, as Detector.detect resizes it
            crop = input_crop(rgb)
            seg_small = input_crop(seg, cv2.INTER_NEAREST)
            boxes, labels = _labels_from_segmentation(seg_small, class_of, s.min_pixels)
            samples.append(Sample(crop, boxes, labels))
            # the classifier: every block seen well enough, from the full image
            noisy = apply_depth_noise(depth, noise, rng)
            full_boxes, full_labels = _labels_from_segmentation(seg, class_of, s.min_roi_pixels)
            for box, label in zip(full_boxes, full_labels, strict=True):
                x, sc = roi_input(rgb, noisy, _jitter_box(box, rng, s.box_jitter), fx, fy)
                rois.append(RoiSample(x.astype(np.float16), sc, int(label)))
    finally:
        camera.close()
    return samples, rois


def write_roi_shard(rois: list[RoiSample], directory: Path, name: str) -> Path:
    """Write classifier samples as one compressed shard ``directory/name.npz``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.npz"
    np.savez_compressed(
        path,
        x=np.stack([r.x for r in rois]) if rois else np.zeros((0, 4, 1, 1), np.float16),
        scalars=np.stack([r.scalars for r in rois]) if rois else np.zeros((0, 4), np.float32),
        labels=np.array([r.label for r in rois], dtype=np.int64),
    )
    return path


def load_roi_shards(paths: list[Path]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x (N, 4, S, S) float16, scalars (N, 4) float32, labels (N,) int64) of the shards."""
    xs, ss, ls = [], [], []
    for path in paths:
        with np.load(path) as z:
            if len(z["labels"]):
                xs.append(z["x"])
                ss.append(z["scalars"])
                ls.append(z["labels"])
    return np.concatenate(xs), np.concatenate(ss), np.concatenate(ls)


def write_shards(samples: list[Sample], directory: Path, name: str) -> Path:
    """Write ``samples`` as one compressed shard ``directory/name.npz``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.npz"
    index = np.concatenate(
        [np.full(len(s.labels), i, dtype=np.int64) for i, s in enumerate(samples)]
        or [np.zeros(0, np.int64)]
    )
    np.savez_compressed(
        path,
        images=np.stack([s.image for s in samples]),
        boxes=np.concatenate([s.boxes for s in samples]).reshape(-1, 4),
        labels=np.concatenate([s.labels for s in samples]),
        image_index=index,
    )
    return path


def load_shards(paths: list[Path]) -> list[Sample]:
    """Read shards written by :func:`write_shards` back into samples."""
    out = []
    for path in paths:
        with np.load(path) as z:
            images, boxes, labels, index = z["images"], z["boxes"], z["labels"], z["image_index"]
        for i, image in enumerate(images):
            sel = index == i
            out.append(Sample(image, boxes[sel], labels[sel]))
    return out
