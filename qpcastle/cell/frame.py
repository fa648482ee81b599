"""What a robot cell's RGB-D camera hands the supervisor: :class:`Frame` and its pinhole
:class:`CameraIntrinsics`.

Frames.  Camera poses are those of the *optical* frame of computer vision (OpenCV): x right,
y down, z forward (along the viewing direction).  Pixels (u, v) are (column, row) from the
top-left corner, with the centre of pixel (u, v) at integer coordinates, so a point
p = (x, y, z) of the optical frame (m) projects to u = fx x / z + cx, v = fy y / z + cy.

Depth is metric z along the optical axis (not the distance along the ray), NaN where the
camera reports no depth.  A frame carries nothing a real camera could not deliver: no
segmentation, no object poses, no other ground truth.

This module depends on numpy and pinocchio only: a simulator and a driver for a real camera
both build these frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

__all__ = ["CameraIntrinsics", "Frame"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels (OpenCV conventions, see the module docstring).

    width, height: image size (px); fx, fy: focal lengths (px); cx, cy: principal point (px,
    the centre of pixel (0, 0) at (0, 0)).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"image size must be positive, got {self.width} x {self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def from_fovy(cls, width: int, height: int, fovy: float) -> CameraIntrinsics:
        """A camera with vertical field of view ``fovy`` (rad) over the full height, square
        pixels and a centred principal point (MuJoCo's camera): fy = (H / 2) / tan(fovy / 2)
        = fx, cx = (W - 1) / 2, cy = (H - 1) / 2."""
        if not 0.0 < fovy < np.pi:
            raise ValueError(f"fovy: expected an angle in (0, pi) rad, got {fovy}")
        f = 0.5 * height / np.tan(0.5 * fovy)
        return cls(width, height, f, f, 0.5 * (width - 1), 0.5 * (height - 1))

    @classmethod
    def from_fovx(cls, width: int, height: int, fovx: float) -> CameraIntrinsics:
        """The same camera given its horizontal field of view ``fovx`` (rad) over the full
        width (fovy = 2 atan(tan(fovx / 2) H / W))."""
        if not 0.0 < fovx < np.pi:
            raise ValueError(f"fovx: expected an angle in (0, pi) rad, got {fovx}")
        return cls.from_fovy(width, height, 2.0 * np.arctan(np.tan(0.5 * fovx) * height / width))

    @property
    def fovx(self) -> float:
        """Horizontal field of view (rad)."""
        return 2.0 * float(np.arctan(0.5 * self.width / self.fx))

    @property
    def fovy(self) -> float:
        """Vertical field of view (rad)."""
        return 2.0 * float(np.arctan(0.5 * self.height / self.fy))

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, p_camera: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) = (u, v) of optical-frame points (..., 3) (m); points
        at or behind the camera (z <= 0) give NaN."""
        p = np.asarray(p_camera, dtype=float)
        z = np.where(p[..., 2] > 0, p[..., 2], np.nan)
        return np.stack([self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy], -1)

    def backproject(self, depth: np.ndarray) -> np.ndarray:
        """Optical-frame points (H, W, 3) (m) of a depth image (H, W) (m along z; NaN stays NaN)."""
        z = np.asarray(depth, dtype=float)
        if z.shape != (self.height, self.width):
            raise ValueError(f"depth: expected shape {(self.height, self.width)}, got {z.shape}")
        u = (np.arange(self.width) - self.cx) / self.fx
        v = (np.arange(self.height) - self.cy) / self.fy
        return np.stack([z * u[None, :], z * v[:, None], z], axis=-1)


@dataclass(frozen=True, eq=False)
class Frame:
    """One capture of the cell's RGB-D camera, as the supervisor and perception see it.

    rgb: (H, W, 3) uint8 colour image, rows top to bottom, channels R, G, B.
    depth: (H, W) float32, metres along the optical axis (z of the optical frame), registered
        to ``rgb`` pixel for pixel; NaN where the camera gives no depth (no return, out of
        range, dropouts).
    intrinsics: the pinhole model of both images (``intrinsics.width`` = W,
        ``intrinsics.height`` = H; fx, fy, cx, cy in px).
    T_world_camera: pose of the camera's optical frame (x right, y down, z forward) in the
        world frame (translation in m).
    time: when the images were taken, in s of the robot's clock (the arm's ``time()``).

    Shapes and dtypes are checked on construction (W and H from ``intrinsics``).  No
    segmentation or other ground truth: that stays with the simulator's own frames.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_camera: pin.SE3
    time: float

    def __post_init__(self) -> None:
        hw = (self.intrinsics.height, self.intrinsics.width)
        rgb, depth = np.asarray(self.rgb), np.asarray(self.depth)
        if rgb.shape != (*hw, 3) or rgb.dtype != np.uint8:
            raise ValueError(f"rgb: expected {(*hw, 3)} uint8, got {rgb.shape} {rgb.dtype}")
        if depth.shape != hw or depth.dtype != np.float32:
            raise ValueError(f"depth: expected {hw} float32, got {depth.shape} {depth.dtype}")
        if not isinstance(self.T_world_camera, pin.SE3):
            raise TypeError(f"T_world_camera: expected a pin.SE3, got {type(self.T_world_camera)}")
