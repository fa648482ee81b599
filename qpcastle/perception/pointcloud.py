"""Depth images to world point clouds, the workcell and self filters, Euclidean clustering.

Frames: the camera pose ``T_world_camera`` is the optical frame (x right, y down, z forward);
all returned points are world (table-corner frame, z up, metres).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy import ndimage

from ..model.robot import ARM_LINKS, RobotModel
from ..model.workcell import Workcell

__all__ = [
    "ARM_CHAIN",
    "SelfFilter",
    "cluster",
    "depth_to_points",
    "remove_workcell",
    "voxel_downsample",
]

#: Frames whose origins, in order, bound the capsules of the self-filter (shoulder to flange).
ARM_CHAIN = ARM_LINKS[1:]


def voxel_indices(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices (sorted) of the first of the points (N, 3) (m) in each cube of edge ``voxel``
    (m) of a grid anchored at the world origin."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    cell = np.floor(p / voxel).astype(np.int64)
    cell -= cell.min(axis=0)
    span = cell.max(axis=0) + 1
    key = (cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2]
    _, first = np.unique(key, return_index=True)
    return np.sort(first)


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """The points (N, 3) (m) thinned to the first in each cube of edge ``voxel`` (m), in their
    order (:func:`voxel_indices`)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return p[voxel_indices(p, voxel)]


def depth_to_points(
    depth: np.ndarray,
    intrinsics,
    T_world_camera: pin.SE3,
    mask: np.ndarray | None = None,
    return_pixels: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) (m) of the valid pixels of ``depth`` (H, W) (m along the optical
    axis); NaN, zero, negative and infinite depths are ignored.

    Args:
        intrinsics: anything with ``fx, fy, cx, cy`` (px, OpenCV conventions).
        mask: (H, W) bool, keep only these pixels.
        return_pixels: also return the (N, 2) int pixel coordinates (row, column).
    """
    z = np.asarray(depth, dtype=np.float32)
    if z.ndim != 2:
        raise ValueError(f"depth: expected an (H, W) image, got shape {z.shape}")
    valid = np.isfinite(z) & (z > 0)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    rows, cols = np.nonzero(valid)
    zv = z[rows, cols]
    p_cam = np.stack(
        [
            ((cols - intrinsics.cx) / intrinsics.fx).astype(np.float32) * zv,
            ((rows - intrinsics.cy) / intrinsics.fy).astype(np.float32) * zv,
            zv,
        ],
        axis=1,
    )
    points = p_cam.astype(np.float64) @ T_world_camera.rotation.T + T_world_camera.translation
    if return_pixels:
        return points, np.stack([rows, cols], axis=1)
    return points


def remove_workcell(
    points: np.ndarray,
    workcell: Workcell,
    margin: float = 0.01,
    min_height: float = 0.003,
    max_height: float = 0.30,
) -> np.ndarray:
    """Boolean mask (N,) of the points that may belong to blocks: above the table top by more
    than ``min_height`` and less than ``max_height`` (m), over the table (x, y inside its
    bounds), and outside the electronics box inflated by ``margin`` (m) on every side."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    t = workcell.table
    h = p[:, 2] - t.top_z
    keep = (h > min_height) & (h < max_height)
    keep &= np.all((p[:, :2] >= t.min_xy) & (p[:, :2] <= t.max_xy), axis=1)
    c = np.asarray(workcell.box.center)
    half = 0.5 * np.asarray(workcell.box.size) + margin
    keep &= ~np.all(np.abs(p - c) <= half, axis=1)
    return keep


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    denom = float(ab @ ab)
    t = np.zeros(len(p)) if denom < 1e-12 else np.clip((p - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


@dataclass
class SelfFilter:
    """Removes the points of the arm and the gripper, from the robot model and joint state.

    The arm is approximated by capsules of radius ``link_radius`` (m) between the origins of
    the frames of :data:`ARM_CHAIN` (shoulder to flange); the gripper by a box in the tcp frame
    (x closing, z approach): |x| <= width / 2 + ``finger_margin``, |y| <= ``gripper_half_y``,
    z in [``gripper_z_min``, ``gripper_z_max``] (m).
    """

    robot: RobotModel
    link_radius: float = 0.075
    finger_margin: float = 0.03
    gripper_half_y: float = 0.04
    gripper_z_min: float = -0.17
    gripper_z_max: float = 0.02
    default_width: float = 0.09

    def __post_init__(self) -> None:
        if self.link_radius <= 0 or self.finger_margin < 0 or self.gripper_half_y <= 0:
            raise ValueError("SelfFilter: radii and margins must be positive")
        if self.gripper_z_max <= self.gripper_z_min:
            raise ValueError("SelfFilter: gripper_z_max must exceed gripper_z_min")
        m = self.robot.model
        self._frame_ids = [m.getFrameId(n) for n in ARM_CHAIN]
        self._tcp_id = self.robot.tcp_id

    def keep_mask(
        self, points: np.ndarray, q: np.ndarray, gripper_width: float | None = None
    ) -> np.ndarray:
        """Boolean mask (N,) of the points (world, m) that are not on the arm or the gripper at
        joint state ``q`` (rad) and opening ``gripper_width`` (m; default ``default_width``)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        keep = np.ones(len(p), dtype=bool)
        if len(p) == 0:
            return keep
        m, d = self.robot.model, self.robot.data
        pin.forwardKinematics(m, d, np.asarray(q, dtype=float))
        pin.updateFramePlacements(m, d)
        origins = [d.oMf[i].translation.copy() for i in self._frame_ids]
        T_world_tcp = d.oMf[self._tcp_id]
        # cheap pre-check: only points near the arm's bounding box are tested
        lo = np.min(origins, axis=0) - 0.3
        hi = np.max(origins, axis=0) + 0.3
        near = np.flatnonzero(np.all((p >= lo) & (p <= hi), axis=1))
        if len(near) == 0:
            return keep
        pn = p[near]
        hit = np.zeros(len(pn), dtype=bool)
        for a, b in zip(origins[:-1], origins[1:], strict=True):
            hit |= _segment_distance(pn, a, b) <= self.link_radius
        w = self.default_width if gripper_width is None else float(gripper_width)
        local = (pn - T_world_tcp.translation) @ T_world_tcp.rotation
        hit |= (
            (np.abs(local[:, 0]) <= 0.5 * w + self.finger_margin)
            & (np.abs(local[:, 1]) <= self.gripper_half_y)
            & (local[:, 2] >= self.gripper_z_min)
            & (local[:, 2] <= self.gripper_z_max)
        )
        keep[near[hit]] = False
        return keep

    def filter(
        self, points: np.ndarray, q: np.ndarray, gripper_width: float | None = None
    ) -> np.ndarray:
        """The points (M, 3) that remain after removing the arm and the gripper."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        return p[self.keep_mask(p, q, gripper_width)]


def cluster(
    points: np.ndarray, eps: float = 0.006, min_points: int = 30, planar: bool = False
) -> list[np.ndarray]:
    """Euclidean clusters of ``points`` (N, 3) (m): connected components (26-neighbourhood) of
    the occupancy grid of voxel edge ``eps`` (m).  Returns index arrays into ``points``, largest
    first; clusters of fewer than ``min_points`` points are dropped.

    planar: cluster the xy projections (blocks on a table are apart in xy; holes in the depth
    of a block's sides then cannot split it)."""
    p = np.array(points, dtype=float).reshape(-1, 3)
    if planar:
        p[:, 2] = 0.0
    if len(p) == 0:
        return []
    if not eps > 0:
        raise ValueError(f"eps: expected a positive length (m), got {eps}")
    cell = np.floor((p - p.min(axis=0)) / eps).astype(np.int64)
    shape = tuple(cell.max(axis=0) + 1)
    if int(np.prod(shape)) > 200_000_000:
        raise ValueError("cluster: the point cloud spans too many voxels; filter it first")
    grid = np.zeros(shape, dtype=bool)
    grid[cell[:, 0], cell[:, 1], cell[:, 2]] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3, 3), dtype=bool))
    point_labels = labels[cell[:, 0], cell[:, 1], cell[:, 2]]
    order = np.argsort(point_labels, kind="stable")
    counts = np.bincount(point_labels, minlength=n + 1)
    groups = np.split(order, np.cumsum(counts)[:-1])
    out = [g for lab, g in enumerate(groups) if lab > 0 and len(g) >= min_points]
    out.sort(key=len, reverse=True)
    return out
