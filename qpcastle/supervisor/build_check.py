"""The final check of the whole build: before the task ends, every placed block is measured
again, and what is missing or off is rebuilt.

A block accepted at its target may not be there when the task ends: knocked off by the arm
or by someone, pushed by a later placement, fallen with a block below it.  The check takes one
frame from home and measures every done target in it, from the pose the camera accepted
(:meth:`Observer.measure` on that frame); a target passes when its block is still upright and
either accepted at its target (:meth:`Acceptance.accepted`) or still where it was accepted
(within ``verify_pos_mm`` and ``verify_yaw_deg`` of that pose: a block accepted by its reading
repeating keeps reading so).  One that fails on that frame is measured on new frames before it
is judged (:meth:`Acceptance.measure_target`: depth noise differs per frame).  The build is
judged top-down, and a block that others stand on passes when they all pass: it holds them
where they were accepted, and its own top is hidden under them (a crop around it holds their
lower walls too, which its template does not explain).  A block the measurement does not
find is missing only when the camera sees past where it stands (``verify_absent_fraction``
of its visible surface or more: free space there); hidden behind or under other blocks, it
shows too little of itself to be read, and nothing says it is gone.  A failed target,
every done target standing on it, directly or through others, and every one standing in the
gripper's way of taking one of them off (:func:`~.build_order.in_the_way`: a block put down
after it beside it) are reopened, bottom-up: their blocks come off the build (what still
stands there is cleared first) and are placed again.
"""

from __future__ import annotations

import numpy as np

from ..model.blocks import BLOCK_CLASSES
from ..perception.templates import get_template
from ..perception.visibility import seen_through
from .acceptance import Acceptance
from .build_order import in_the_way
from .context import Context
from .looking import Observer
from .progress import TargetProgress

__all__ = ["BuildCheck", "coming_off"]


def coming_off(off: dict[int, str], done: list[TargetProgress], table_z: float) -> None:
    """Add to ``off`` (slot -> why it is rebuilt) what must come off the build with it: the
    done targets standing on one of them, and those put down after one of them in its
    gripper's way (at their targets; ``table_z``: world z of the table top, m)."""
    order = {p.slot: k for k, p in enumerate(done)}
    changed = True
    while changed:
        changed = False
        for p in done:
            if p.slot in off:
                continue
            if any(s in off for s in p.target.supports):
                off[p.slot], changed = "a block below it is rebuilt", True
        for p in done:
            if p.slot not in off:
                continue
            t = p.target
            later = [
                (x.slot, x.target.class_name, x.target.T_world_block)
                for x in done
                if x.slot not in off and order[x.slot] > order[p.slot]
            ]
            for slot in in_the_way(t.class_name, t.T_world_block, later, table_z):
                off[slot] = f"in the gripper's way of {t.label}, rebuilt"
                changed = True


class BuildCheck:
    """The final check (see the module docstring), on the shared :class:`Context`."""

    def __init__(self, ctx: Context, eyes: Observer, acceptance: Acceptance):
        self.c = ctx
        self.eyes = eyes
        self.acceptance = acceptance

    def __call__(self) -> list[tuple[TargetProgress, str]]:
        """The done targets to rebuild, in the book's order (bottom-up), each with why."""
        c = self.c
        done = [p for p in c.book if p.status == "done"]
        if not done:
            return []
        c.log("CHECK", "", f"the whole build: {len(done)} blocks")
        c.motion.home(c.q_home)
        frame = self.eyes.frame()
        off: dict[int, str] = {}
        passed: set[int] = set()
        for p in reversed(done):  # top-down: what stands on a block is judged first
            on = [x.slot for x in done if p.slot in x.target.supports]
            if on and all(s in passed for s in on):
                passed.add(p.slot)  # it holds them where they were accepted
                continue
            why = self._off(p, frame)
            if why:
                off[p.slot] = why
            else:
                passed.add(p.slot)
        if not off:
            c.log("CHECK", "", "every placed block is where it was accepted")
            return []
        coming_off(off, done, float(c.workcell.table.top_z))
        return [(p, off[p.slot]) for p in done if p.slot in off]

    def _off(self, p: TargetProgress, frame) -> str:
        """Why ``p``'s block fails the check ("" if it passes): measured on ``frame``, then on
        new frames if it fails there."""
        t, acc = p.target, self.acceptance
        T = self.c.world.measured.get(t.slot, t.T_world_block)
        m = self.eyes.measure(t.class_name, T, frame=frame)
        if self._passes(p, m):
            return ""
        m = acc.measure_target(t)
        if self._passes(p, m):
            return ""
        if m is None or m.fitness < self.c.s.verify_min_fitness:
            # not read: missing only if the camera sees past where it stands (hidden behind
            # or under other blocks, it shows too little of itself to be read)
            if self._seen_through(t.class_name, T, frame) < self.c.s.verify_absent_fraction:
                return ""
            return "not found where it was accepted"
        return (
            f"{m.pos_err_mm:.1f} mm / {m.yaw_err_deg:.1f} deg off its target, "
            f"tilted {m.tilt_deg:.1f} deg ({m.face})"
        )

    @staticmethod
    def _seen_through(class_name: str, T, frame) -> float:
        """The fraction of the visible surface of an upright ``class_name`` at ``T`` that the
        camera sees past in ``frame`` (:func:`seen_through`)."""
        t = get_template(class_name, "upright")
        T_world_template = T * t.T_template_block.inverse()
        R, o = T_world_template.rotation, T_world_template.translation
        return seen_through(frame, t.points @ R.T + o, t.normals @ R.T, t.spacing)

    def _passes(self, p: TargetProgress, m) -> bool:
        s, t = self.c.s, p.target
        if m is None or m.face != "upright" or m.fitness < s.verify_min_fitness:
            return False
        if self.acceptance.accepted(m, t):
            return True
        T = self.c.world.measured.get(t.slot)
        if T is None:
            return False
        moved = 1e3 * float(np.linalg.norm(m.T_world_block.translation - T.translation))
        yaw = BLOCK_CLASSES[t.class_name].yaw_error(m.T_world_block.rotation, T.rotation)
        return moved <= s.verify_pos_mm and float(np.rad2deg(yaw)) <= s.verify_yaw_deg
