"""The skills' contract, their errors and what they hand over.

Every skill is two steps, in its own module:

* ``plan_X(ctx, ...) -> XPlan | Refusal`` is pure: it moves nothing (neither the arm nor the
  gripper).  It may query the kinematics and the clearance models (IK, reachability,
  followability, known blocks: :meth:`Motion.goal_configuration`,
  :meth:`Motion.lines_followable`, :meth:`Motion.links_clear`, :meth:`Motion.path_clear`,
  :meth:`Motion.reachable`), which read the arm's joint positions as the reference only.  A
  skill that cannot be done from what is known returns a :class:`Refusal` saying why.
* ``execute_X(ctx, plan) -> SkillResult`` runs the plan on the robot and returns what it
  left (status ``"ok"``).  A failure on the robot raises, as the supervisor handles it: a
  :class:`SkillError` (its kinds :class:`Missed`, :class:`Unreachable`), a
  :class:`~qpcastle.supervisor.motion.ProtectiveStop` (:class:`DescentStopped`), a
  :class:`~qpcastle.supervisor.motion.MotionError`.  :func:`attempt` turns those into a
  ``"failed"`` or ``"stopped"`` :class:`SkillResult` instead.

``ctx`` is a :class:`SkillContext`: the motion primitives, the workcell and the settings
(:class:`~qpcastle.supervisor.skills.Skills` is one).

Frames: ``T_world_block`` the block frame (origin at the body's bottom centre, z up in the
natural posture), ``T_world_tcp`` the tcp (z the approach axis, x the closing axis).  A held
block is described by ``T_tcp_block``, measured at grasp time (the fingers centre the block
along tcp x, so that component is taken as zero).  Lengths in m, angles in rad.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from ...model.workcell import Workcell
from ..clearance import Obstacle
from ..motion import Motion, MotionError, ProtectiveStop
from .settings import SkillSettings

__all__ = [
    "SkillContext",
    "DescentStopped",
    "Held",
    "Missed",
    "Refusal",
    "SkillError",
    "SkillResult",
    "StillHeld",
    "Unreachable",
    "attempt",
    "finished",
]


class SkillError(RuntimeError):
    """A skill that failed on the robot (e.g. the gripper closed on nothing)."""


class Unreachable(SkillError):
    """A skill refused before the arm moved: none of its grasp poses is reachable."""


class DescentStopped(ProtectiveStop):
    """A grasp's descent halted by the protective stop before the gripper closed: a pad met
    something where the block was thought to be, the block or another one.  ``closing``:
    the grasp's closing axis (world, unit), when the grasp pose is known (the pads are 22
    mm wide along the block's face, so a pad lands on the block when the estimate errs
    across its faces, along this axis)."""

    def __init__(self, message: str, closing: np.ndarray | None = None):
        super().__init__(message)
        self.closing = None if closing is None else np.asarray(closing, dtype=float).copy()


class Missed(SkillError):
    """A grasp across the block's x or y that closed on nothing: the pads reached the
    commanded width (nothing stopped them), so the block is not where, or not what, the
    camera said."""


class StillHeld(RuntimeError):
    """The gripper, closed after a release, stops on something: a block still hangs on a
    finger (not a :class:`SkillError`: no retry frees it, and the arm's clearance model does
    not know what it carries)."""


@dataclass(frozen=True)
class Held:
    """A block in the gripper: class, T_tcp_block, the width the gripper reports (m);
    on_blocks: it was picked off other blocks (their studs in its cells); source: the obstacle
    it was where it was picked (the supervisor's view of it stays there until it is seen
    again: a transfer's clearance leaves it out)."""

    class_name: str
    T_tcp_block: pin.SE3
    width: float
    on_blocks: bool = False
    source: Obstacle | None = None


@dataclass(frozen=True)
class Refusal:
    """A plan step that found no way to do the skill ``skill`` from what is known, before
    anything moved; ``reason``: why (the message of the error the skill raises for it)."""

    skill: str
    reason: str


@dataclass(frozen=True)
class SkillResult:
    """What running a plan left: ``status`` ``"ok"``, ``"failed"`` (a :class:`SkillError` or
    a :class:`~qpcastle.supervisor.motion.MotionError`) or ``"stopped"`` (a protective stop);
    ``pose_after``: the block pose the skill commanded or predicts (world; None when it
    failed); ``reason``: why it failed ("" if ok); ``duration_s``: the robot's clock time it
    took (s)."""

    status: Literal["ok", "failed", "stopped"]
    pose_after: pin.SE3 | None
    reason: str
    duration_s: float


class SkillContext:
    """What the skills work with.

    Args:
        motion: the motion primitives; workcell: table (heights) and box; settings:
        :class:`SkillSettings`; open_width: the gripper's largest opening (m); tcp_floor: the
        lowest tcp height above the table the IK allows (m, its tcp probe keeps the collision
        distance from the table), plus 2 mm.
    """

    def __init__(
        self,
        motion: Motion,
        workcell: Workcell,
        settings: SkillSettings,
        open_width,
        tcp_floor: float = 0.017,
    ):
        self.motion = motion
        self.workcell = workcell
        self.s = settings
        self.open_width = float(open_width)
        self.table_z = float(workcell.table.top_z)
        #: lowest tcp height above the table the IK allows (its tcp probe keeps the collision
        #: distance from the table), plus 2 mm
        self.tcp_min_z = self.table_z + float(tcp_floor)


def finished(ctx: SkillContext, t0: float, pose_after: pin.SE3 | None) -> SkillResult:
    """The ``"ok"`` result of a skill run since the robot's clock read ``t0``."""
    return SkillResult("ok", pose_after, "", ctx.motion.arm.time() - t0)


def attempt(
    execute: Callable[..., SkillResult], ctx: SkillContext, plan, *args, **kwargs
) -> SkillResult:
    """``execute(ctx, plan, ...)``, its failures on the robot returned as a result: a
    protective stop ``"stopped"``, a :class:`SkillError` or a
    :class:`~qpcastle.supervisor.motion.MotionError` ``"failed"`` (what else it raises,
    e.g. :class:`StillHeld`, it raises)."""
    t0 = ctx.motion.arm.time()
    try:
        return execute(ctx, plan, *args, **kwargs)
    except ProtectiveStop as exc:
        return SkillResult("stopped", None, str(exc), ctx.motion.arm.time() - t0)
    except (SkillError, MotionError) as exc:
        return SkillResult("failed", None, str(exc), ctx.motion.arm.time() - t0)
