"""The gripper, as the skills use it: opening for a block, closing on one and telling a miss by
the width the gripper reports, releasing, checking it is empty; the reach of grasp poses; the
closed gripper as a pusher.

Every grasp checks the width the gripper reports: pads across the block's x or y that reach
the commanded width (``squeeze`` inside the block's) met nothing (:class:`Missed`).
"""

from __future__ import annotations

import pinocchio as pin

from .base import Missed, SkillContext, StillHeld
from .geometry import lifted

__all__ = [
    "HELD_MIN",
    "NO_REACH",
    "all_within_reach",
    "check_empty",
    "grip",
    "opening",
    "push_through",
    "release_and_retreat",
    "within_reach",
]

# A grasp across a block's x or y holds something when the pads stop this far (m) or more
# short of the commanded width (``squeeze`` inside the block): turns that held their block
# (58 measured over towers and castles at 0.2 s per frame) stopped 11.0-12.4 mm short.  Across
# the studs a pad may enter the open bottom and still hold (see :func:`grip`), so there a miss
# is not told by the width: pads across the studs of a block read as another class, 26 mm off,
# stopped 0.0-0.2 mm short.  Pads that stop 1 mm short touch something (a turn that held its
# block 20.0 mm apart against 19.0 commanded): not a miss.
HELD_MIN = 0.0005
#: why a pick or a place is refused: none of its tcp poses is within reach
NO_REACH = "no reachable grasp pose outside the keep-outs and clear of the box"


def opening(ctx: SkillContext, width: float) -> float:
    """How wide (m) the gripper opens for a block ``width`` (m) wide."""
    return min(ctx.open_width, width + ctx.s.open_margin)


def grip(ctx: SkillContext, width: float, across_studs: bool = False) -> float:
    """Close ``squeeze`` inside ``width`` (m); the width reported.  Raises :class:`Missed`
    (the gripper opened and backed up by the caller) if the pads met nothing: they reached
    the command, or, ``across_studs`` (one pad on the stud caps, the other on the open
    bottom, which it may enter by the whole squeeze and still hold the block, as the pads of
    turns of an X1-Y3-Z2-FILLET about its studs do), closed to 8 mm."""
    command = max(width - ctx.s.squeeze, 0.0)
    reported = ctx.motion.gripper(command)
    if reported < (0.008 if across_studs else command + HELD_MIN):
        raise Missed(
            f"the gripper closed on nothing: {reported * 1e3:.1f} mm, expected {width * 1e3:.1f} mm"
        )
    return reported


def release_and_retreat(
    ctx: SkillContext, width: float, up: float, look_at: tuple[str, pin.SE3] | None = None
) -> None:
    """Open ``release_margin`` wider than ``width`` (m) and move ``up`` (m) straight up
    (``look_at``: the block let go of (class, pose), seen on the way once the arm is out of
    the camera's view: :meth:`Motion.line <qpcastle.supervisor.motion.Motion.line>`)."""
    ctx.motion.gripper(min(ctx.open_width, width + ctx.s.release_margin))
    ctx.motion.line(lifted(ctx.motion.tcp_pose(), up), look_at=look_at)


def check_empty(ctx: SkillContext) -> None:
    """Close the gripper and open it again where it is: raise :class:`StillHeld` when the
    pads stop more than ``empty_width`` apart.  A collision piece of a tipped block pressed
    deep into a finger can stay clamped between the pad and the finger bar (contact normals
    opposed) when the gripper opens, and ride home on the open finger, where the camera's
    self-filter hides it; closing, the pads stop on it (25 mm apart, seen once)."""
    before = ctx.motion.arm.gripper_width()
    reported = ctx.motion.gripper(0.0)
    ctx.motion.gripper(before)
    if reported > ctx.s.empty_width:
        raise StillHeld(
            f"the gripper closes at {reported * 1e3:.1f} mm with nothing to hold: a block "
            "still hangs on a finger"
        )


def within_reach(ctx: SkillContext, candidates: list[pin.SE3], clearance: float) -> list[pin.SE3]:
    """The candidate tcp poses with a closed-form solution outside the keep-outs whose arm
    stays ``clearance`` (m) off the table and the box (the QP keeps 0.01 m: a goal closer
    than that cannot be reached), in the given order; maybe none."""
    return [T for T in candidates if ctx.motion.goal_configuration(T, None, clearance) is not None]


def all_within_reach(ctx: SkillContext, poses, clearance: float = 0.012) -> bool:
    """Whether every one of the tcp ``poses`` is within reach as :func:`within_reach` says
    (asked in their order, up to the first that is not)."""
    return all(ctx.motion.goal_configuration(T, None, clearance) is not None for T in poses)


def push_through(ctx: SkillContext, T_start: pin.SE3, ways) -> None:
    """Push with the closed gripper: close it on the way to ``T_start``, move through the
    poses ``ways`` on straight lines at ``push_speed``, then lift ``approach_height``
    straight up from where the arm is (also when a line was stopped)."""
    ctx.motion.transfer(T_start, gripper_width=0.0)
    try:
        for T in ways:
            ctx.motion.line(T, speed=ctx.s.push_speed, contact=True)
    finally:  # from the block it pressed (it starts lagging by the push's few mm)
        up = lifted(ctx.motion.tcp_pose(), ctx.s.approach_height)
        ctx.motion.line(up, contact=True)
