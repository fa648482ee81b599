"""Tip: push a block lying on a side with its stud axis horizontal over onto its bottom.

A long flat block on its long side cannot be turned by a grasp: across its length it is too
wide, and a turn across its studs stands it on its end, from where it falls anywhere.  The
closed gripper, tool axis down, lands with its front pad (24 mm tall) ``push_gap`` behind the
block's stud side, the pad's lower edge 4 mm below the block's top edge there, and pushes
that edge slowly (``push_speed``) along ``d``, the block's -z made horizontal (from its studs
toward its open bottom), and up: the block tips about its front lower edge until its z axis
comes up.

In the vertical plane of ``d``, about the front lower edge (the pivot), the corner at
(-L, H) swings forward and up by psi to (H sin(psi) - L cos(psi), L sin(psi) + H cos(psi)).
The pad follows that arc in two chords, to half the tipping angle psi_c (the centre of mass
over the pivot) and to psi_c + ``push_over_deg``: each chord rises faster than the corner, so
the pad's friction lifts the corner instead of holding it down (a level push slides the
block).  Quasi-static: a push F at height H tips the block once F H > m g l (l: centre of
mass to the pivot along d) and slides it once F > mu m g (mu = 1 block on table): a tall or
deep block slides (``push_max_lever``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...model.blocks import BLOCK_CLASSES
from ...perception.types import BlockObservation
from .base import Refusal, SkillContext, SkillResult, finished
from .geometry import UP, frame, lifted, on_free_table, rot, surface_at
from .grip import all_within_reach, push_through

__all__ = ["Push", "execute_push", "plan_push"]


@dataclass(frozen=True)
class Push:
    """A tip-over push: the closed gripper, tool axis down, lands at ``T_start`` (its front pad
    ``push_gap`` behind the block's stud side) and moves in straight lines through ``ways``,
    forward along the horizontal push direction ``d`` (the block's -z, from its studs toward
    its open bottom) and up, tipping the block about its front lower edge so that its z axis
    comes up.  ``T_after``: the predicted block pose (a quarter turn about that edge)."""

    T_start: pin.SE3
    ways: tuple[pin.SE3, ...]
    d: np.ndarray
    T_after: pin.SE3


def _push_poses(
    ctx: SkillContext, d, e, lateral: float, corner_z: float, front: float, L, H, psi_c
):
    """The push's start and its two chords' ends (see the module docstring): the tcp with the
    front pad's face (4 mm ahead of the tcp, gripper closed) at a distance along ``d`` and
    the pad's lower edge 4 mm below a height, ``lateral`` along ``e`` (d's left)."""
    R = frame(d, -UP)

    def at(s_face: float, z_c: float) -> pin.SE3:
        tcp_z = max(z_c - 0.004 + 0.012, ctx.tcp_min_z)
        p = (s_face - 0.004) * d + lateral * e
        return pin.SE3(R, p + np.array([0.0, 0.0, tcp_z]))

    T_start = at(front - L - ctx.s.push_gap, corner_z)
    ways = []
    for psi in (0.5 * psi_c, psi_c + np.deg2rad(ctx.s.push_over_deg)):
        dd, zz = H * np.sin(psi) - L * np.cos(psi), L * np.sin(psi) + H * np.cos(psi)
        ways.append(at(front + dd, ctx.table_z + zz))
    return T_start, ways


def _tipped(ctx: SkillContext, T_b: pin.SE3, pts: np.ndarray, d, e, lateral: float, front: float):
    """The block pose after a quarter turn about its front lower edge (axis up x d), lowered
    onto the table, and its surface points ``pts`` turned so (world, m)."""
    pivot = np.r_[front * d[:2] + lateral * e[:2], ctx.table_z]
    Rq = rot(np.cross(UP, d), np.pi / 2)
    t = Rq @ (T_b.translation - pivot) + pivot
    T_after = pin.SE3(Rq @ T_b.rotation, t)
    landed = pts @ Rq.T - Rq @ pivot + pivot
    return lifted(T_after, ctx.table_z - float(landed[:, 2].min())), landed


def plan_push(ctx: SkillContext, obs: BlockObservation) -> Push | Refusal:
    """The tip-over push of ``obs`` (see the module docstring).  A :class:`Refusal` if the
    block does not lie with its stud axis horizontal, would slide rather than tip, the push
    is out of reach, or it would tip the block off the table or onto the box."""
    block = BLOCK_CLASSES[obs.class_name]
    T_b = obs.T_world_block
    zb = T_b.rotation[:, 2]
    if abs(zb[2]) > np.sin(np.deg2rad(30.0)):
        return Refusal("push", "a push tips only a block whose stud axis is horizontal")
    d = -np.array([zb[0], zb[1], 0.0]) / np.linalg.norm(zb[:2])
    pts = surface_at(block, T_b, 0.003)
    top = float(pts[:, 2].max())
    band = pts[pts[:, 2] >= top - 0.004]
    corner = band[int(np.argmin(band @ d))]  # the top edge on the stud side
    low = pts[pts[:, 2] <= ctx.table_z + 0.004]
    front = float((low @ d).max()) if len(low) else float((pts @ d).max())
    e = np.cross(UP, d)
    lateral = float(pts.mean(axis=0) @ e)
    L, H = front - float(corner @ d), float(corner[2]) - ctx.table_z
    com = T_b.act(block.com)
    psi_c = float(np.arctan2(front - com @ d, com[2] - ctx.table_z))
    if (front - float(com @ d)) / H > ctx.s.push_max_lever:
        return Refusal("push", "the block would slide, not tip, under a push")
    T_start, ways = _push_poses(ctx, d, e, lateral, float(corner[2]), front, L, H, psi_c)
    above = lifted(T_start, ctx.s.approach_height)
    if not all_within_reach(ctx, (T_start, above, *ways)):
        return Refusal("push", "the tip-over push is out of reach")
    T_after, landed = _tipped(ctx, T_b, pts, d, e, lateral, front)
    if not on_free_table(ctx, landed[:, :2], 0.005):
        return Refusal("push", "the push would tip the block off the table or onto the box")
    return Push(T_start, tuple(ways), d, T_after)


def execute_push(ctx: SkillContext, push: Push) -> SkillResult:
    """Tip the block over: close the gripper on the way, land behind the block, push through
    the plan's chords, lift straight up.  ``pose_after``: the predicted block pose."""
    t0 = ctx.motion.arm.time()
    push_through(ctx, push.T_start, push.ways)
    return finished(ctx, t0, push.T_after)
