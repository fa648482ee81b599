"""Vertical grasps of a block from its pose: where the parallel gripper's tcp goes and how wide
the block is between the pads.

The gripper approaches along world -z (tcp z down).  The closing axis (tcp x) is a block axis
that lies horizontal; among those, the one giving the narrower slice of the block at the grasp
height, avoiding the stud axis (block z) when another axis fits the gripper, because a pad
pressed against the studs lands between them or in the open bottom.  The grasp height is
mid-block, at most ``reach`` below the block's top (finger length) and at least ``min_height``
above the table.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import pinocchio as pin

from ..model.block_mesh import surface_points
from ..model.blocks import BLOCK_CLASSES, BlockClass
from .paths import grasp_pose

__all__ = ["GraspPlan", "plan_vertical_grasp"]


@dataclass(frozen=True)
class GraspPlan:
    """T_world_tcp: the grasp pose (tcp z down, x the closing axis); width: the block's extent
    between the pads (m); height: tcp height above the table (m)."""

    T_world_tcp: pin.SE3
    width: float
    height: float


def _extent(points: np.ndarray, axis_xy: np.ndarray) -> tuple[float, float]:
    e = points[:, :2] @ axis_xy
    return float(e.min()), float(e.max())


def _grasp_points(block: BlockClass) -> np.ndarray:
    """The block's outer surface points, 2 mm apart (m, block frame), computed once per
    class (the sampling is seeded, so they are the same every time)."""
    if BLOCK_CLASSES.get(block.name) is block:
        return _class_points(block.name)
    return surface_points(block, 0.002)


@cache
def _class_points(name: str) -> np.ndarray:
    pts = surface_points(BLOCK_CLASSES[name], 0.002)
    pts.flags.writeable = False
    return pts


def plan_vertical_grasp(
    block: BlockClass,
    T_world_block: pin.SE3,
    table_z: float,
    max_width: float = 0.075,
    pad_half_height: float = 0.012,
    reach: float = 0.045,
    min_height: float = 0.016,
    axis: int | None = None,
    clear_below: float = 0.0,
) -> GraspPlan:
    """The vertical grasp of ``block`` at ``T_world_block`` (block frame in the world).

    Args:
        max_width: widest block side the gripper is asked to close on (m).
        pad_half_height: half the pad height (m): the slice of the block the pads touch.
        reach: deepest the pads go below the block's top (m).
        min_height: lowest tcp height above the table (m).
        axis: close along this block axis (0, 1, 2 = x, y, z) instead of choosing one; it
            must be horizontal.
        clear_below: an upright block: the pads' lower edges at least this far (m) above
            its bottom (clear of what stands beside its lowest part: the studs of the blocks
            it stands on), where that leaves the pads ``pad_half_height`` of its body's
            faces (its studs not counted); otherwise the mid-block grasp.

    Raises:
        ValueError: no block axis lies within 20 degrees of horizontal (or ``axis`` is not).
    """
    P = _grasp_points(block) @ T_world_block.rotation.T + T_world_block.translation
    top, bottom = float(P[:, 2].max()), float(P[:, 2].min())
    # mid-block: between the block's own top and bottom (a block lying on another rests on it,
    # not on the table)
    zg = max(bottom + 0.5 * (top - bottom), top - reach, table_z + min_height)
    base = float(T_world_block.translation[2])
    if clear_below > 0.0 and block.size[2] - clear_below >= pad_half_height:
        zg = max(zg, base + clear_below + pad_half_height)
    sl = P[np.abs(P[:, 2] - zg) <= pad_half_height]
    R = T_world_block.rotation
    horizontal = [k for k in range(3) if abs(R[2, k]) <= np.sin(np.deg2rad(20.0))]
    if not horizontal:
        raise ValueError(f"{block.name}: no block axis is horizontal; no vertical grasp")

    def unit(k):
        return R[:2, k] / np.linalg.norm(R[:2, k])

    ext = {k: _extent(sl, unit(k)) for k in horizontal}
    widths = {k: hi - lo for k, (lo, hi) in ext.items()}
    fits = [k for k in horizontal if k != 2 and widths[k] <= max_width]
    if axis is not None:
        if axis not in horizontal:
            raise ValueError(f"{block.name}: block axis {axis} is not horizontal")
        k = axis
    else:
        k = min(fits or horizontal, key=lambda i: widths[i])
    a = unit(k)
    perp = np.array([-a[1], a[0]])
    lo, hi = ext[k]
    plo, phi = _extent(sl, perp)
    centre = 0.5 * (lo + hi) * a + 0.5 * (plo + phi) * perp
    T = grasp_pose(centre[0], centre[1], zg, float(np.arctan2(a[1], a[0])))
    return GraspPlan(T, float(hi - lo), float(zg - table_z))
