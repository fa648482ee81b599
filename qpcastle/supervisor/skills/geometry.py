"""Geometry the skills share: block surfaces in the world, rotations, frames, the free table."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pinocchio as pin

from ...model.block_mesh import surface_points
from ...model.blocks import BLOCK_CLASSES, BlockClass
from ...perception.types import BlockObservation
from .base import SkillContext

__all__ = [
    "UP",
    "above_table",
    "angle_about",
    "centre_xy",
    "extent",
    "frame",
    "lifted",
    "on_free_table",
    "rot",
    "surface",
    "surface_at",
]

UP = np.array([0.0, 0.0, 1.0])


@lru_cache(maxsize=64)
def surface(block: BlockClass, spacing: float) -> np.ndarray:
    """:func:`surface_points` of ``block`` (block frame, read-only), computed once per class
    and spacing (2 mm takes 33 ms, and the turn planning asks many times per decision)."""
    pts = surface_points(block, spacing)
    pts.flags.writeable = False
    return pts


def surface_at(block: BlockClass, T_world_block: pin.SE3, spacing: float) -> np.ndarray:
    """The block's :func:`surface` points at ``T_world_block`` (N, 3, world, m)."""
    return surface(block, spacing) @ T_world_block.rotation.T + T_world_block.translation


def rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation by ``angle`` (rad) about the unit ``axis``."""
    return pin.exp3(np.asarray(axis, dtype=float) * float(angle))


def extent(block: BlockClass, k: int) -> float:
    """The block's box extent (m) along its axis ``k`` (0, 1, 2: x, y, studs)."""
    return float(block.size[k]) if k < 2 else float(block.height)


def angle_about(a: np.ndarray, v: np.ndarray, w: np.ndarray) -> float:
    """The angle (rad) of the rotation about the unit axis ``a`` that brings the part of
    ``v`` perpendicular to ``a`` onto that of ``w``."""
    v = v - (v @ a) * a
    w = w - (w @ a) * a
    return float(np.arctan2(a @ np.cross(v, w), v @ w))


def lifted(T: pin.SE3, dz: float) -> pin.SE3:
    """``T`` moved ``dz`` (m) up."""
    return pin.SE3(T.rotation, T.translation + np.array([0.0, 0.0, dz]))


def frame(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The tcp rotation with closing axis ``x`` and tool axis ``z`` (unit, orthogonal)."""
    return np.column_stack([x, np.cross(z, x), z])


def above_table(ctx: SkillContext, T_world_block: pin.SE3) -> bool:
    """Whether an upright block's bottom (its frame's origin) is above the table top:
    it stands on other blocks."""
    return bool(T_world_block.translation[2] > ctx.workcell.table.top_z + 0.005)


def on_free_table(ctx: SkillContext, xy: np.ndarray, margin: float) -> bool:
    """Whether points (N, 2) lie on the table ``margin`` (m) inside its edges and that far
    from the electronics box."""
    table, box = ctx.workcell.table, ctx.workcell.box
    lo, hi = np.array(table.min_xy) + margin, np.array(table.max_xy) - margin
    if not (np.all(xy >= lo) and np.all(xy <= hi)):
        return False
    c, h = np.array(box.center[:2]), 0.5 * np.array(box.size[:2]) + margin
    return not np.any(np.all(np.abs(xy - c) <= h, axis=1))


def box_offset(ctx: SkillContext, xy: np.ndarray) -> np.ndarray:
    """The horizontal offsets (..., 2; m) of the points ``xy`` (..., 2) from the nearest
    points of the electronics box's footprint (zero on it)."""
    box = ctx.workcell.box
    lo = np.array(box.center[:2]) - 0.5 * np.array(box.size[:2])
    hi = np.array(box.center[:2]) + 0.5 * np.array(box.size[:2])
    return xy - np.clip(xy, lo, hi)


def centre_xy(obs: BlockObservation) -> np.ndarray:
    """World xy of the centre of the block's box, studs included (where it is relocated
    to)."""
    block = BLOCK_CLASSES[obs.class_name]
    c = obs.T_world_block.act(np.array([0.0, 0.0, 0.5 * block.height]))
    return c[:2]
