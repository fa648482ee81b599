"""Relocate: pick a block (held at all, across its studs if need be) and put it down elsewhere
on the table in the same posture, turned about the vertical if asked.

:func:`plan_relocate` plans the pick and the target pose; :func:`execute_relocate` picks, then
plans and runs the place from the grasp it got (the place's poses depend on it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...perception.types import BlockObservation
from .base import Refusal, SkillContext, SkillResult, Unreachable, finished
from .geometry import centre_xy
from .pick import PickPlan, execute_pick, plan_pick
from .place import execute_place, plan_place

__all__ = ["RelocatePlan", "execute_relocate", "plan_relocate", "relocated_pose"]


@dataclass(frozen=True)
class RelocatePlan:
    """A relocation: ``pick`` (not strict), then a place at ``T_world_block``."""

    pick: PickPlan
    T_world_block: pin.SE3


def relocated_pose(obs: BlockObservation, xy: np.ndarray, dyaw: float = 0.0) -> pin.SE3:
    """The block pose after a relocation of its box's centre (:func:`centre_xy`) to ``xy``
    (world, m), turned by ``dyaw`` (rad) about world z."""
    T = obs.T_world_block
    c = np.r_[centre_xy(obs), 0.0]
    Rz = pin.utils.rotate("z", float(dyaw))
    p = Rz @ (T.translation - c) + np.r_[np.asarray(xy, dtype=float), 0.0]
    return pin.SE3(Rz @ T.rotation, p)


def plan_relocate(
    ctx: SkillContext, obs: BlockObservation, xy: np.ndarray, dyaw: float = 0.0
) -> RelocatePlan | Refusal:
    """The relocation of ``obs`` to ``xy`` turned by ``dyaw``: its pick (a :class:`Refusal`
    if none is within reach) and target pose."""
    pick = plan_pick(ctx, obs, strict=False)
    if isinstance(pick, Refusal):
        return Refusal("relocate", pick.reason)
    return RelocatePlan(pick, relocated_pose(obs, xy, dyaw))


def execute_relocate(ctx: SkillContext, plan: RelocatePlan) -> SkillResult:
    """Pick, carry keeping the posture, put down without choosing among symmetric yaws.
    ``pose_after``: the block pose commanded.  Raises what the pick and the place raise
    (:class:`Unreachable` if the place has no tcp pose within reach)."""
    t0 = ctx.motion.arm.time()
    held = execute_pick(ctx, plan.pick).held
    place = plan_place(ctx, held, plan.T_world_block, symmetric=False)
    if isinstance(place, Refusal):
        raise Unreachable(place.reason)
    return finished(ctx, t0, execute_place(ctx, place).pose_after)
