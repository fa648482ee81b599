"""The simulated RGB-D camera: colour, metric depth and segmentation from a MuJoCo camera,
rendered headless, with a stereo-like depth-noise model (the seed's ZED2).

Frames.  MuJoCo (OpenGL) cameras look along their -z axis with y up and x right; this module
reports the *optical* frame of computer vision (OpenCV): x right, y down, z forward, so

    R_world_optical = R_world_mujoco_camera @ diag(1, -1, -1)

(the same origin; ``data.cam_xmat`` holds R_world_mujoco_camera).  Pixels (u, v) are (column,
row) from the top-left corner, with the centre of pixel (u, v) at integer coordinates (OpenCV),
so a point p = (x, y, z) of the optical frame projects to u = fx x / z + cx, v = fy y / z + cy.

Intrinsics.  MuJoCo's pinhole camera has square pixels and a vertical field of view ``fovy``
that spans the full image height: fy = (H / 2) / tan(fovy / 2) = fx, and the horizontal field
of view follows from the aspect ratio, tan(fovx / 2) = tan(fovy / 2) W / H.  The principal point
is the image centre, cx = (W - 1) / 2, cy = (H - 1) / 2 (the frustum is symmetric).

Depth.  ``mujoco.Renderer`` returns metric depth z along the optical axis (not the distance
along the ray); :class:`DepthNoise` then turns it into what a stereo camera would report:
NaN where there is no return (beyond ``max_range``, nearer than ``min_range``, dropouts).

Rendering is headless: ``MUJOCO_GL`` defaults to ``egl`` here, but MuJoCo reads it when it is
first imported, so the setdefault only helps when this module is imported before ``mujoco``;
set the variable in the environment (or first thing in the program) to be sure.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import re  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
from pydantic import Field, model_validator  # noqa: E402

# CameraIntrinsics lives in the neutral cell interface; re-exported here and in qpcastle.sim
from ..cell.frame import CameraIntrinsics  # noqa: E402
from ..model.config_io import StrictModel  # noqa: E402

__all__ = [
    "BLOCK_BODY_PATTERN",
    "CameraFrame",
    "CameraIntrinsics",
    "DepthNoise",
    "RGBDCamera",
    "RenderQuality",
    "R_MUJOCO_OPTICAL",
    "apply_depth_noise",
    "block_geom_labels",
]

#: Maps the optical frame (x right, y down, z forward) to MuJoCo's camera frame (x right, y up,
#: looking along -z): R_world_optical = R_world_mujoco @ R_MUJOCO_OPTICAL.
R_MUJOCO_OPTICAL = np.diag([1.0, -1.0, -1.0])
#: Scene blocks are bodies named ``block_<index>_<class>`` (see :mod:`qpcastle.sim.scenes`).
BLOCK_BODY_PATTERN = re.compile(r"^block_(\d+)_")


# ----------------------------------------------------------------------------------------------
# Frames (the pinhole model is :class:`qpcastle.cell.CameraIntrinsics`)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """One capture of the RGB-D camera, with ground truth (the simulator's own frame, for
    evaluation and training data; the supervisor gets a :class:`qpcastle.cell.Frame` without
    the segmentation from :class:`qpcastle.sim.robot_io.SimCamera`).

    rgb: (H, W, 3) uint8.
    depth: (H, W) float32, metres along the optical axis (z of the optical frame); NaN where
        the camera gives no depth (no return, out of range, dropouts).
    segmentation: (H, W) int32, the index of the scene block seen in each pixel, -1 for
        anything else.  Ground truth: for training and evaluation only, never for the robot.
    intrinsics: the pinhole model of these images.
    T_world_camera: pose of the optical frame (x right, y down, z forward) in the world.
    timestamp: simulated time of the capture (s).

    The arrays are read-only.
    """

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_camera: pin.SE3
    timestamp: float

    def points_camera(self) -> np.ndarray:
        """(H, W, 3) optical-frame points of the depth image (m; NaN where depth is NaN)."""
        return self.intrinsics.backproject(self.depth)

    def points_world(self, mask: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) world points (m) of the valid depth pixels (within ``mask`` (H, W) bool if
        given), in row-major pixel order."""
        valid = np.isfinite(self.depth)
        if mask is not None:
            valid &= np.asarray(mask, dtype=bool)
        p = self.points_camera()[valid]
        T = self.T_world_camera
        return p @ T.rotation.T + T.translation

    def project_world(self, p_world: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) of world points (..., 3) (NaN behind the camera)."""
        T = self.T_world_camera
        p = (np.asarray(p_world, dtype=float) - T.translation) @ T.rotation
        return self.intrinsics.project(p)


# ----------------------------------------------------------------------------------------------
# Settings


class DepthNoise(StrictModel):
    """Depth errors of a stereo camera like the ZED2 (the seed's camera), applied to the
    rendered metric depth z (m) in this order:

    1. range: NaN where z < ``min_range`` or z > ``max_range`` (and where nothing was hit);
    2. edge dropout: a pixel is on a depth discontinuity where the second difference of the
       inverse depth w = 1/z, times z, exceeds ``edge_threshold`` along a row or a column
       (|w(u-1) - 2 w(u) + w(u+1)| z: zero on any plane, about the relative depth jump at a
       step edge, so that slanted planes are never taken for edges at any resolution); the
       discontinuity pixels, dilated by ``edge_width_px``, are dropped with probability
       ``edge_dropout`` each (stereo matching fails at occlusion borders);
    3. random dropout: each remaining pixel is dropped with probability ``dropout``;
    4. Gaussian noise of standard deviation sigma(z) = ``sigma_0`` + ``sigma_2`` z^2 (m),
       independent per pixel.

    The z^2 growth is that of stereo triangulation, sigma_z = z^2 sigma_d / (f B): with the
    ZED2's baseline B = 0.12 m, f about 790 px at 1920 px over 1.76 rad and a sub-pixel
    disparity error sigma_d of about 0.15 px, sigma_z / z^2 = 0.0016 /m; sigma_0 = 0.8 mm is a
    floor (texture, calibration).  That gives 2.3 mm at 1 m, 4.2 mm at 1.5 m and 6.8 mm at 2 m,
    within the ZED2's "< 1 % up to 3 m".
    """

    enabled: bool = True
    sigma_0: float = Field(0.0008, ge=0, description="noise floor (m)")
    sigma_2: float = Field(0.0015, ge=0, description="growth with distance (1/m)")
    min_range: float = Field(0.3, ge=0, description="nearer: no depth (m)")
    max_range: float = Field(3.0, gt=0, description="farther: no depth (m)")
    edge_threshold: float = Field(0.02, gt=0, description="relative depth jump of an edge (-)")
    edge_width_px: int = Field(1, ge=0, le=10, description="edge dilation (px)")
    edge_dropout: float = Field(0.5, ge=0, le=1, description="drop probability at edges")
    dropout: float = Field(0.005, ge=0, le=1, description="random drop probability")

    @model_validator(mode="after")
    def _ranges(self) -> DepthNoise:
        if self.max_range <= self.min_range:
            raise ValueError("max_range must exceed min_range")
        return self

    def sigma(self, z: np.ndarray | float) -> np.ndarray:
        """Standard deviation (m) of the depth noise at depth z (m)."""
        z = np.asarray(z, dtype=float)
        return self.sigma_0 + self.sigma_2 * z * z


class RenderQuality(StrictModel):
    """OpenGL settings of the offscreen renderer (they apply when it is created).

    On a software renderer (Mesa llvmpipe) the shadow map dominates: 640 x 480 RGB costs about
    100-160 ms with MuJoCo's default 4096 shadow map and about 30 ms with 1024 and no
    multisampling (facts.md section 6).
    """

    shadowsize: int = Field(1024, ge=0, le=8192, description="shadow map size (px); 0: none")
    offsamples: int = Field(0, ge=0, le=16, description="multisamples of the offscreen buffer")
    draw_sites: bool = Field(False, description="draw sites (tcp markers) in the images")


def _edge_mask(z: np.ndarray, threshold: float, width: int) -> np.ndarray:
    """Pixels at depth discontinuities (H, W) bool (see :class:`DepthNoise`); NaN depth counts
    as infinitely far (w = 0)."""
    hole = ~np.isfinite(z)
    scale = np.where(hole, np.float32(0.0), z).astype(np.float32)
    w = np.zeros_like(scale)
    np.divide(1.0, scale, out=w, where=scale > 0)
    edge = np.zeros(z.shape, dtype=bool)
    d2 = np.abs(w[:, :-2] - 2.0 * w[:, 1:-1] + w[:, 2:]) * scale[:, 1:-1]
    edge[:, 1:-1] |= d2 > threshold
    d2 = np.abs(w[:-2, :] - 2.0 * w[1:-1, :] + w[2:, :]) * scale[1:-1, :]
    edge[1:-1, :] |= d2 > threshold
    # a valid pixel next to a hole is an edge too (its far side has no depth to compare)
    near_hole = _grow(hole)
    edge |= near_hole & ~hole
    for _ in range(width):
        edge = _grow(edge)
    return edge


def _grow(mask: np.ndarray) -> np.ndarray:
    """``mask`` dilated by one pixel (4-neighbourhood)."""
    out = mask.copy()
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    out[1:, :] |= mask[:-1, :]
    out[:-1, :] |= mask[1:, :]
    return out


def apply_depth_noise(depth: np.ndarray, noise: DepthNoise, rng: np.random.Generator) -> np.ndarray:
    """The depth image (H, W) float32 that the noisy camera reports for the true metric depth
    ``depth`` (H, W) (m; NaN or inf: no return).  With ``noise.enabled`` False, only the range
    limits apply.  Draws from ``rng`` in a fixed order (reproducible for a seeded rng)."""
    z = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(z) & (z >= noise.min_range) & (z <= noise.max_range)
    out = np.where(valid, z, np.float32(np.nan))
    if not noise.enabled:
        return out
    edge = _edge_mask(out, noise.edge_threshold, noise.edge_width_px)
    u_edge = rng.random(out.shape, dtype=np.float32)
    u_drop = rng.random(out.shape, dtype=np.float32)
    gauss = rng.standard_normal(out.shape, dtype=np.float32)
    drop = (edge & (u_edge < noise.edge_dropout)) | (u_drop < noise.dropout)
    zv = np.where(valid, out, np.float32(0.0))
    sigma = np.float32(noise.sigma_0) + np.float32(noise.sigma_2) * zv * zv
    out = out + gauss * sigma
    out[drop] = np.nan
    return out


def block_geom_labels(model: mujoco.MjModel) -> np.ndarray:
    """(ngeom,) int32: the block index of each geom on a body named ``block_<index>_...``
    (:data:`BLOCK_BODY_PATTERN`), -1 for every other geom."""
    labels = np.full(model.ngeom, -1, dtype=np.int32)
    for g in range(model.ngeom):
        match = BLOCK_BODY_PATTERN.match(model.body(int(model.geom_bodyid[g])).name)
        if match:
            labels[g] = int(match.group(1))
    return labels


# ----------------------------------------------------------------------------------------------
# The camera


class RGBDCamera:
    """RGB, depth and segmentation images from one camera of a compiled MuJoCo model.

    One ``mujoco.Renderer`` is created here and reused: each :meth:`capture` updates the scene
    once and renders it three times (colour; depth; segmentation).

    Args:
        model: the compiled model (its ``vis.quality`` shadow and multisample settings and, if
            too small, its offscreen buffer size are set from ``quality`` before the renderer
            is created).
        camera_name: the model camera.
        width, height: image size (px); default the camera's ``resolution`` in the model
            (when that is the MuJoCo default 1 x 1: 640 x 480).
        noise: depth errors (:class:`DepthNoise`); default on.
        seed: seed of the noise generator (captures in the same order give the same noise).
        geom_labels: (ngeom,) block index per geom id (-1: not a block); default from the body
            names (:func:`block_geom_labels`).
        quality: renderer settings (:class:`RenderQuality`).

    Raises:
        ValueError: no such camera, a camera that is not a perspective fovy camera, bad sizes.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera_name: str = "rgbd",
        width: int | None = None,
        height: int | None = None,
        noise: DepthNoise | None = None,
        seed: int | None = 0,
        geom_labels: np.ndarray | None = None,
        quality: RenderQuality | None = None,
    ):
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if cam_id < 0:
            raise ValueError(f"model has no camera '{camera_name}'")
        if np.any(model.cam_sensorsize[cam_id] > 0):
            raise ValueError(f"camera '{camera_name}': sensor-size cameras are not supported")
        if model.cam_projection[cam_id] != mujoco.mjtProjection.mjPROJ_PERSPECTIVE:
            raise ValueError(f"camera '{camera_name}': expected a perspective camera")
        res = model.cam_resolution[cam_id]
        default = (640, 480) if tuple(res) == (1, 1) else (int(res[0]), int(res[1]))
        self.width = int(width if width is not None else default[0])
        self.height = int(height if height is not None else default[1])
        if self.width < 1 or self.height < 1:
            raise ValueError(f"image size must be positive, got {self.width} x {self.height}")
        self.model = model
        self.camera_name = camera_name
        self.camera_id = cam_id
        self.noise = noise if noise is not None else DepthNoise()
        self.quality = quality if quality is not None else RenderQuality()
        self.rng = np.random.default_rng(seed)
        self.intrinsics = CameraIntrinsics.from_fovy(
            self.width, self.height, float(np.radians(model.cam_fovy[cam_id]))
        )
        if geom_labels is None:
            labels = block_geom_labels(model)
        else:
            labels = np.asarray(geom_labels, dtype=np.int32)
            if labels.shape != (model.ngeom,):
                raise ValueError(
                    f"geom_labels: expected shape ({model.ngeom},), got {labels.shape}"
                )
        self.geom_labels = labels

        vis = model.vis
        vis.quality.shadowsize = self.quality.shadowsize
        vis.quality.offsamples = self.quality.offsamples
        vis.global_.offwidth = max(int(vis.global_.offwidth), self.width)
        vis.global_.offheight = max(int(vis.global_.offheight), self.height)
        self._renderer = mujoco.Renderer(model, self.height, self.width)
        self._option = mujoco.MjvOption()
        if not self.quality.draw_sites:
            self._option.sitegroup[:] = 0

    # -- frames ------------------------------------------------------------------------------
    def T_world_camera(self, data: mujoco.MjData) -> pin.SE3:
        """Pose of the optical frame in the world, from the last kinematics pass of ``data``."""
        R_gl = data.cam_xmat[self.camera_id].reshape(3, 3)
        return pin.SE3(R_gl @ R_MUJOCO_OPTICAL, data.cam_xpos[self.camera_id].copy())

    # -- rendering ---------------------------------------------------------------------------
    def render_true(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free (rgb (H, W, 3) uint8, depth (H, W) float32 m with inf where nothing was
        hit, segmentation (H, W) int32) of the current state (positions as of the last
        ``mj_forward`` / ``mj_step``)."""
        r = self._renderer
        r.update_scene(data, self.camera_id, self._option)
        rgb = r.render()
        r.enable_depth_rendering()
        try:
            depth = r.render()
        finally:
            r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        try:
            seg = r.render()
        finally:
            r.disable_segmentation_rendering()
        m = self.model
        far = np.float32(m.vis.map.zfar * m.stat.extent)
        depth[depth >= far * np.float32(1.0 - 1e-6)] = np.inf
        labels = np.full(seg.shape[:2], -1, dtype=np.int32)
        is_geom = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (seg[..., 0] >= 0)
        labels[is_geom] = self.geom_labels[seg[..., 0][is_geom]]
        return rgb, depth, labels

    def capture(self, data: mujoco.MjData) -> CameraFrame:
        """Render the current state and apply the depth noise (:class:`DepthNoise`)."""
        rgb, depth, labels = self.render_true(data)
        noisy = apply_depth_noise(depth, self.noise, self.rng)
        return CameraFrame(
            rgb=_readonly(rgb),
            depth=_readonly(noisy),
            segmentation=_readonly(labels),
            intrinsics=self.intrinsics,
            T_world_camera=self.T_world_camera(data),
            timestamp=float(data.time),
        )

    def close(self) -> None:
        """Free the renderer (OpenGL context and buffers)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> RGBDCamera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
