"""Place: put the held block down at a pose, release it and retreat.

:func:`plan_place` chooses the reachable tcp poses (any yaw of the class's symmetry) and how
the transfer leaves and lands (on vertical lines off and onto studs); :func:`execute_place`
carries the block there, checks it is still held, and releases it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...model.blocks import BLOCK_CLASSES
from ..build_order import axis_gap
from ..clearance import Carried
from .base import Held, Refusal, SkillContext, SkillError, SkillResult, finished
from .geometry import above_table, lifted
from .grip import NO_REACH, release_and_retreat, within_reach

__all__ = ["PlacePlan", "execute_place", "plan_place"]


@dataclass(frozen=True)
class PlacePlan:
    """The place of ``held`` at ``T_world_block``: ``poses`` the reachable tcp poses (the
    transfer chooses among them), ``carried`` the gripper and the block for the transfer's
    clearance, ``rise`` and ``land`` (m) its vertical lines off the blocks the block was
    picked from and onto those it is put on (0: none)."""

    held: Held
    T_world_block: pin.SE3
    poses: tuple[pin.SE3, ...]
    carried: Carried
    rise: float
    land: float


def plan_place(
    ctx: SkillContext,
    held: Held,
    T_world_block: pin.SE3,
    symmetric: bool = True,
    grip_yaws: tuple[float, ...] = (),
) -> PlacePlan | Refusal:
    """The place of the held block at ``T_world_block`` (its bottom ``place_clearance``
    above the support).  The transfer rises on a vertical line off the blocks it was picked
    from, and lands on one onto the blocks it is put on (``traj.path.landing``; see
    :func:`~qpcastle.traj.task_paths.transfer_path`): their studs enter its cells.
    ``symmetric``: any yaw of the class's symmetry will do (the transfer takes the one
    nearest the wrist).  ``grip_yaws`` (rad, world, modulo a half turn): only the poses whose
    closing axis (tcp x) lies within 5 degrees of one of them, where the held grasp has such
    poses (a design's build order chose that grip: its pads clear the blocks standing by
    then).  A :class:`Refusal` if no tcp pose is within reach."""
    block = BLOCK_CLASSES[held.class_name]
    yaws = block.symmetry_yaw if symmetric else (0.0,)
    cands = []
    for yaw in yaws:
        T_b = T_world_block * pin.SE3(pin.utils.rotate("z", yaw), np.zeros(3))
        T_b = lifted(T_b, ctx.s.place_clearance)
        cands.append(T_b * held.T_tcp_block.inverse())
    cands = _gripped_along(cands, grip_yaws)
    poses = within_reach(ctx, cands, 0.012)
    if not poses:
        return Refusal("place", NO_REACH)
    carried = Carried.gripper(held.width).holding(held.class_name, held.T_tcp_block)
    straight = ctx.motion.traj.path.landing
    rise = straight if held.on_blocks else 0.0
    land = straight if above_table(ctx, T_world_block) else 0.0
    return PlacePlan(held, T_world_block, tuple(poses), carried, rise, land)


def _gripped_along(cands: list[pin.SE3], yaws: tuple[float, ...]) -> list[pin.SE3]:
    """The tcp poses whose closing axis lies within 5 degrees of one of ``yaws`` (modulo a
    half turn); all of them where none does, or no yaw is given."""
    if not yaws:
        return cands

    def off(T: pin.SE3, yaw: float) -> float:
        return axis_gap(float(np.arctan2(T.rotation[1, 0], T.rotation[0, 0])), yaw)

    kept = [T for T in cands if min(off(T, y) for y in yaws) <= np.deg2rad(5.0)]
    return kept or cands


def execute_place(ctx: SkillContext, plan: PlacePlan) -> SkillResult:
    """Carry the held block to the plan's pose, clear of the blocks known but itself where it
    was (its own box there had held every place's transfer at the default lift); release
    and retreat ``retreat_height`` straight up.  ``pose_after``: the block pose commanded.
    Raises :class:`SkillError` if the gripper no longer holds the block on arrival."""
    t0 = ctx.motion.arm.time()
    held = plan.held
    src = held.source
    T = ctx.motion.transfer(
        list(plan.poses),
        carried=plan.carried,
        rise=plan.rise,
        land=plan.land,
        skip=None if src is None else src.matches,
    )
    now = ctx.motion.arm.gripper_width()
    if abs(now - held.width) > ctx.s.grasp_width_tol:
        release_and_retreat(ctx, held.width, ctx.s.retreat_height)
        raise SkillError(f"block lost on the way (gripper reports {now * 1e3:.1f} mm)")
    T_block = T * held.T_tcp_block
    release_and_retreat(ctx, held.width, ctx.s.retreat_height, (held.class_name, T_block))
    return finished(ctx, t0, T_block)
