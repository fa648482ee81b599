"""Which template points a camera can see: self-occlusion (a z-buffer of the template's own
points along the viewing direction) and occlusion by other things in the frame (the observed
depth in front of a point, at a pixel that is not the segment's).

Frames and units: points in the world (m); the camera pose ``T_world_camera`` is the optical
frame (x right, y down, z forward); depth images hold metres along the optical axis.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy import ndimage

from .templates import Template

__all__ = ["SceneView", "seen_through", "self_visible", "visible_points", "visible_surface"]

#: z-buffer cell edge, in template point spacings (a coarser grid has no gaps between points).
_CELL_SPACINGS = 1.6
#: A point is visible when it lies at most this far behind the nearest point of its cell,
#: plus one cell edge for surfaces seen at a slant (m).
_SELF_DEPTH_TOL = 0.003
#: Observed depth this much (m) in front of a point occludes it.
_OCCLUSION_TOL = 0.010


def self_visible(points: np.ndarray, camera_position: np.ndarray, spacing: float) -> np.ndarray:
    """Boolean mask (P,) of the points (P, 3) (world, m) not hidden by others of the same set
    as seen from ``camera_position`` (3,), for a surface sampled every ``spacing`` (m).

    Orthographic z-buffer along the direction from the camera to the points' centroid (a
    block spans a few degrees of the view: the perspective makes no difference at that size)
    with cells of ``_CELL_SPACINGS * spacing``."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(0, dtype=bool)
    d = p.mean(axis=0) - np.asarray(camera_position, dtype=float)
    d /= np.linalg.norm(d)
    a = np.array([d[1], -d[0], 0.0])  # d x z
    if np.linalg.norm(a) < 1e-6:
        a = np.array([1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.array([d[1] * a[2] - d[2] * a[1], d[2] * a[0] - d[0] * a[2], d[0] * a[1] - d[1] * a[0]])
    cell = _CELL_SPACINGS * spacing
    ij = np.floor(np.stack([p @ a, p @ b], axis=1) / cell).astype(np.int64)
    depth = p @ d
    ij -= ij.min(axis=0)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    nearest = np.full(int(key.max()) + 1, np.inf)
    np.minimum.at(nearest, key, depth)
    return depth <= nearest[key] + _SELF_DEPTH_TOL + cell


@dataclass(frozen=True)
class SceneView:
    """The frame a segment came from, for occlusion by other objects.

    depth: (H, W) m along the optical axis (NaN: no return); fx, fy, cx, cy: intrinsics (px);
    T_world_camera: optical frame in the world; labels: (H, W) int, the segment each pixel's
    point belongs to (-1: none).  floor_z: world height (m) below which the points were
    removed before segmentation (the table top plus the height filter): no segment can show
    a surface lower than that.
    """

    depth: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    T_world_camera: pin.SE3
    labels: np.ndarray
    floor_z: float = -np.inf

    @classmethod
    def from_frame(cls, frame, labels: np.ndarray, floor_z: float) -> SceneView:
        """The view of a camera frame (``depth``, ``intrinsics``, ``T_world_camera``) with the
        segments' pixel ``labels``."""
        K = frame.intrinsics
        return cls(
            depth=np.asarray(frame.depth),
            fx=float(K.fx),
            fy=float(K.fy),
            cx=float(K.cx),
            cy=float(K.cy),
            T_world_camera=frame.T_world_camera,
            labels=labels,
            floor_z=float(floor_z),
        )

    def relabelled(self, px: np.ndarray, label: int) -> SceneView:
        """This view with the pixels ``px`` (N, 2: row, col) given segment ``label``."""
        labels = self.labels.copy()
        labels[px[:, 0], px[:, 1]] = label
        return dataclasses.replace(self, labels=labels)

    @property
    def camera_position(self) -> np.ndarray:
        """(3,) world position of the camera (m)."""
        return np.asarray(self.T_world_camera.translation, dtype=float)

    def _project(self, points: np.ndarray):
        """(depth along the optical axis (P,), mask of the points inside the image in front
        of the camera (P,), their pixel rows and columns) of world points (P, 3)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        T = self.T_world_camera
        pc = (p - T.translation) @ T.rotation
        z = pc[:, 2]
        h, w = self.depth.shape
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.round(self.fx * pc[:, 0] / z + self.cx)
            v = np.round(self.fy * pc[:, 1] / z + self.cy)
        inside = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        return z, inside, v[inside].astype(np.int64), u[inside].astype(np.int64)

    def beyond(self, points: np.ndarray) -> np.ndarray:
        """Boolean mask (P,) of the world points (P, 3) (m) the camera sees past: the
        observed depth at their pixel lies more than ``_OCCLUSION_TOL`` behind them, or the
        pixel has no return (nothing within range along its ray: the view over a build into
        the room) -- free space where they are.  Points outside the image or behind the
        camera are not."""
        z, inside, vi, ui = self._project(points)
        out = np.zeros(len(z), dtype=bool)
        d_obs = self.depth[vi, ui]
        with np.errstate(invalid="ignore"):
            out[inside] = ~np.isfinite(d_obs) | (d_obs > z[inside] + _OCCLUSION_TOL)
        return out

    def occluded(self, points: np.ndarray, label: int) -> np.ndarray:
        """Boolean mask (P,) of the world points (P, 3) (m) behind something that is not
        segment ``label``: the observed depth at their pixel lies more than ``_OCCLUSION_TOL``
        in front of them and the pixel is another segment's or no segment's (the arm, the
        box), and points below ``floor_z`` (filtered out of every segment) count as occluded,
        as do points outside the image or behind the camera."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        z, inside, vi, ui = self._project(p)
        out = ~inside
        d_obs = self.depth[vi, ui]
        other = self.labels[vi, ui] != label
        with np.errstate(invalid="ignore"):
            out[inside] = np.isfinite(d_obs) & (d_obs < z[inside] - _OCCLUSION_TOL) & other
        return out | (p[:, 2] <= self.floor_z)


def visible_points(
    points: np.ndarray,
    normals: np.ndarray,
    camera_position: np.ndarray,
    spacing: float,
    view: SceneView | None = None,
    label: int = -1,
) -> tuple[np.ndarray, np.ndarray]:
    """(points, normals) of a surface (world ``points`` (P, 3), m, outward ``normals``,
    sampled every ``spacing``) that the camera at ``camera_position`` can see: facing it, not
    behind the surface's own points nor, given ``view``, behind another object than segment
    ``label``."""
    keep = np.einsum("ij,ij->i", normals, camera_position - points) > 0
    points, normals = points[keep], normals[keep]
    keep = self_visible(points, camera_position, spacing)
    points, normals = points[keep], normals[keep]
    if view is not None:
        keep = ~view.occluded(points, label)
        points, normals = points[keep], normals[keep]
    return points, normals


def visible_surface(
    surface: Template,
    T_world_template: pin.SE3,
    camera_position: np.ndarray | None,
    view: SceneView | None = None,
    label: int = -1,
) -> tuple[np.ndarray, np.ndarray]:
    """(points (P, 3), normals (P, 3)), world, of template ``surface`` at
    ``T_world_template`` that the camera at ``camera_position`` can see
    (:func:`visible_points`; all of them without a camera)."""
    R = T_world_template.rotation
    pts = surface.points @ R.T + T_world_template.translation
    nrm = surface.normals @ R.T
    if camera_position is None:
        return pts, nrm
    return visible_points(pts, nrm, camera_position, surface.spacing, view, label)


def seen_through(frame, points: np.ndarray, normals: np.ndarray, spacing: float) -> float:
    """The fraction of a surface's camera-facing, not self-hidden points (world ``points``
    (P, 3), m, outward ``normals``, sampled every ``spacing``) that the camera of ``frame``
    sees past (free space where the surface would be, no return counting as free): near 0
    for a surface that is there or hidden behind something in front of it, near 1 for one
    that is not there.  A point is seen past only when the nearest surface within one pixel
    of its own lies beyond it (a point on the silhouette's edge projects a pixel off onto
    what lies behind).  0 when the camera could see none of it."""
    # the nearest surface within a pixel of each pixel (no return: infinitely far): a point
    # on a silhouette's edge, 1 px off, is not seen past
    depth = np.asarray(frame.depth, dtype=float)
    near = ndimage.minimum_filter(np.where(np.isfinite(depth), depth, np.inf), size=3)
    view = dataclasses.replace(
        SceneView.from_frame(frame, np.full(np.shape(depth), -1), -np.inf), depth=near
    )
    p, _ = visible_points(points, normals, view.camera_position, spacing)
    if len(p) == 0:
        return 0.0
    return float(view.beyond(p).mean())
