"""Offline tooling: render the detector's training images from our own scene generator.

Nothing here runs inside a task.  The simulator is imported lazily inside the functions, so
that importing :mod:`qpcastle.perception` never pulls in :mod:`qpcastle.sim` (perception
imports ``model`` only; see architecture.md).

One *scene* (``per_class`` upright, or ``towers`` with upright and lying blocks) is generated
and settled per seed, then rendered ``views_per_scene`` times, each with its own domain
randomisation:

- block colours drawn from a palette (the scene generator's plus a few more), and a small
  per-block RGB jitter; the table, box and arm colours jittered;
- light positions and intensities scaled;
- the camera pose perturbed by a few mm and about 0.5 degree;
- the arm at a random configuration near home in most views (it is in view during tasks);
- per-image hue, brightness and contrast jitter and Gaussian pixel noise on the RGB.

Images are rendered at 640 x 360 and cropped to the network's input window
(:data:`~qpcastle.perception.detector.CROP_UV` of the image, 400 x 272 px at that size), so
the input is the full 1280 x 720 camera's crop at half resolution.  Labels come from the
segmentation render: per block index, the bounding box of its visible pixels inside the crop
(x0, y0, x1, y1 in input pixels, x1/y1 exclusive), blocks with fewer than ``min_pixels``
visible pixels skipped.

Shards are compressed ``.npz`` files under the cache directory (default
``out/detector_data/``): ``images`` (N, H, W, 3) uint8, ``boxes`` (M, 4) float32, ``labels``
(M,) int64 class index (order of :data:`~qpcastle.model.blocks.BLOCK_CLASSES`), ``image_index``
(M,) int64.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .detector import CLASS_NAMES, CROP_UV, INPUT_HW

__all__ = [
    "RENDER_HW",
    "DatasetSettings",
    "Sample",
    "load_shards",
    "render_samples",
    "write_shards",
]

#: Render size (H, W) of the training images before the crop.
RENDER_HW = (360, 640)
_LYING = ("upright", "upside_down", "side", "end")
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
    resolution) a block needs to be labelled; arm_prob: chance that a view moves the arm."""

    views_per_scene: int = 4
    min_pixels: int = 20
    arm_prob: float = 0.7
    pixel_noise_sigma: tuple[float, float] = (0.0, 6.0)


@dataclass(frozen=True)
class Sample:
    """One training image: ``image`` (H, W, 3) uint8 at :data:`INPUT_HW`, ``boxes`` (M, 4)
    float32 xyxy input pixels, ``labels`` (M,) int64 class indices."""

    image: np.ndarray
    boxes: np.ndarray
    labels: np.ndarray


def _crop_slices() -> tuple[slice, slice]:
    H, W = RENDER_HW
    (u0, v0), (u1, v1) = CROP_UV
    r0, c0 = int(round(v0 * H)), int(round(u0 * W))
    return slice(r0, r0 + INPUT_HW[0]), slice(c0, c0 + INPUT_HW[1])


def _scene_settings(rng: np.random.Generator):
    from ..sim.scenes import SceneSettings

    if rng.random() < 0.4:
        return SceneSettings(kind="per_class", n_blocks=int(rng.integers(6, 12)))
    return SceneSettings(kind="towers", n_blocks=int(rng.integers(5, 11)), postures=_LYING)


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


def render_samples(seed: int, settings: DatasetSettings | None = None, robot=None) -> list[Sample]:
    """Generate the scene of ``seed`` and render ``views_per_scene`` randomised views of it.

    Deterministic for a seed (up to the GPU/EGL rasteriser).  ``robot``: a
    :class:`~qpcastle.model.RobotModel` to reuse (built when None).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from ..model import RobotModel
    from ..sim.camera import DepthNoise, RGBDCamera
    from ..sim.scenes import PALETTE, generate_scene, scene_world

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
    block_of_geom = camera.geom_labels
    rows, cols = _crop_slices()
    q_home = world.Q_HOME.copy()
    out = []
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
            dq = np.empty(4)
            mujoco.mju_axisAngle2Quat(dq, rng.normal(size=3), np.radians(rng.normal(0, 0.5)))
            q = np.empty(4)
            mujoco.mju_mulQuat(q, cam_quat0, dq)
            m.cam_quat[cam_id] = q
            if rng.random() < s.arm_prob:
                world.set_arm_qpos(q_home + rng.uniform(-0.6, 0.6, 6))
            else:
                world.set_arm_qpos(q_home)
            mujoco.mj_forward(m, d)
            rgb, _, seg = camera.render_true(d)
            image = _colour_jitter(np.ascontiguousarray(rgb[rows, cols]), rng, s.pixel_noise_sigma)
            boxes, labels = _labels_from_segmentation(seg[rows, cols], class_of, s.min_pixels)
            out.append(Sample(image, boxes, labels))
    finally:
        camera.close()
    return out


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
