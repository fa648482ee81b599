"""Slide: push a block straight away from the box, or from another block, so that a grasp
reaches it.

Close to the box, the housing of every vertical grasp of a lying block, and of every tilted
one, may come nearer the box than the arm keeps (a small block on its side 67 mm from the
box: 6 mm, against 10).  Frames: ``d`` the horizontal direction from the nearest point of the
box's footprint to the block's centre; the tcp's closing axis x = d x z_world, so that the
housing's long side lies along the box, and its y axis -d: the pads' side edges (11 mm ahead
of the tcp) push.  The pads' lower edges stay 5 mm above the table (the tcp floor), low on
the block's face: with friction 1 on the table a block pushed below its centre of mass's
lever slides rather than tips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...model.blocks import BLOCK_CLASSES
from ...perception.types import BlockObservation
from .base import Refusal, SkillContext, SkillResult, finished
from .geometry import UP, box_offset, centre_xy, frame, lifted, on_free_table, surface_at
from .grip import all_within_reach, push_through

__all__ = ["Slide", "execute_slide", "plan_slide"]


@dataclass(frozen=True)
class Slide:
    """A slide push straight away from the box: the closed gripper, tool axis down and closing
    axis across ``d``, lands at ``T_start`` (its pads' leading edges ``gap`` behind the block,
    their lower edges just above the table) and moves along ``d`` (horizontal, unit) to
    ``T_end``, pushing the block ``distance`` (m); ``T_after``: the block pose predicted (moved
    by ``distance`` along ``d``; a block pushed on a corner also turns, by up to 45 deg about
    the vertical, until its face lies on the pads)."""

    T_start: pin.SE3
    T_end: pin.SE3
    d: np.ndarray
    distance: float
    T_after: pin.SE3


def _away(ctx: SkillContext, obs: BlockObservation) -> np.ndarray:
    """The horizontal offset (m) of the block's centre from the nearest point of the box's
    footprint (zero on the box)."""
    return box_offset(ctx, centre_xy(obs))


def plan_slide(
    ctx: SkillContext, obs: BlockObservation, away: np.ndarray | None = None
) -> Slide | Refusal:
    """The slide push of ``obs`` away from the box, or along ``away`` (a horizontal
    direction, world xy; see the module docstring).  The pads
    start ``push_gap`` behind the block where they meet it: at its middle across ``d`` or,
    if the arm would not keep 12 mm from the box there, up to 12 mm aside (a block turned
    about the vertical is farther from the box there); the block then moves
    ``slide_distance``.  A :class:`Refusal` if the block lies on the box, would leave the
    free table, or no start is in reach."""
    T_b = obs.T_world_block
    pts = surface_at(BLOCK_CLASSES[obs.class_name], T_b, 0.003)
    if away is None:
        away = _away(ctx, obs)
    away = np.asarray(away, dtype=float)[:2]
    if np.linalg.norm(away) < 1e-6:
        return Refusal("slide", "the block lies on the box")
    d = np.r_[away / np.linalg.norm(away), 0.0]
    x = np.cross(d, UP)
    R = frame(x, -UP)
    along, across = pts @ d, pts @ x
    mid = 0.5 * float(across.min() + across.max())
    dist = ctx.s.slide_distance
    landed = pts[:, :2] + dist * d[:2]
    if not on_free_table(ctx, landed, 0.01):
        return Refusal("slide", "the slide push would put the block off the free table")
    # Where the closed pads (8 mm across) meet the block: its middle first, then up to 12
    # mm to either side.
    for off in (0.0, 0.004, -0.004, 0.008, -0.008, 0.012, -0.012):
        lateral = mid + off
        band = np.abs(across - lateral) <= 0.006
        if not band.any():
            continue
        back = float(along[band].min())
        p = (back - 0.011 - ctx.s.push_gap) * d + lateral * x
        T_start = pin.SE3(R, p + np.array([0.0, 0.0, ctx.tcp_min_z]))
        T_end = pin.SE3(R, T_start.translation + (ctx.s.push_gap + dist) * d)
        if all_within_reach(ctx, (T_start, lifted(T_start, ctx.s.approach_height), T_end)):
            T_after = pin.SE3(T_b.rotation, T_b.translation + dist * d)
            return Slide(T_start, T_end, d, dist, T_after)
    return Refusal("slide", "the slide push is out of reach")


def execute_slide(ctx: SkillContext, plan: Slide) -> SkillResult:
    """Push the block away from the box: close the gripper on the way, land behind the
    block, push it slowly (``push_speed``), lift straight up.  ``pose_after``: the predicted
    block pose (its yaw is not known: a corner pushed turns it)."""
    t0 = ctx.motion.arm.time()
    push_through(ctx, plan.T_start, (plan.T_end,))
    return finished(ctx, t0, plan.T_after)
