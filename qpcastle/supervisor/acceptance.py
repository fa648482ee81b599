"""Where a block is put, and when the camera accepts it there.

:meth:`Acceptance.place_pose` is the design pose moved to fit the blocks already placed as
the camera measured them; :meth:`Acceptance.accepted` is the verification rule (position,
yaw, seating, tilt); a reading that re-placing does not change is the camera's own bias, not
the block's pose (:meth:`Acceptance.repeats`).  Tolerances come from
:class:`~qpcastle.supervisor.config.SupervisorSettings`.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES
from ..perception.types import BlockObservation
from .context import Context
from .looking import Observer
from .planner import Target
from .progress import TargetProgress
from .world import xy_dist

__all__ = ["Acceptance"]


class Acceptance:
    """Placement poses and the camera's verdict on them, on the shared :class:`Context`."""

    def __init__(self, ctx: Context, eyes: Observer):
        self.c = ctx
        self.eyes = eyes

    def place_pose(self, t: Target) -> pin.SE3:
        """Where to put ``t``'s block: its design pose, shifted in xy by the mean offset from
        the design of the blocks it must fit, as the camera measured them (at most
        ``follow_support_mm``): its supports (their studs must enter its cells); a block on
        the table, the others under the same bridge (:meth:`TargetBook.partners`), so that
        the bridge's cells fit them all (columns placed each within tolerance of its design
        can still stand a few mm closer together than the bridge's cells, and the bridge
        then rests on their studs)."""
        book, measured = self.c.book, self.c.world.measured
        design = {x.slot: x.T_world_block for x in book.targets}
        fit = t.supports or book.partners(t)
        offs = [
            measured[s].translation[:2] - design[s].translation[:2] for s in fit if s in measured
        ]
        if not offs:
            return t.T_world_block
        off = np.mean(offs, axis=0)
        cap = 1e-3 * self.c.s.follow_support_mm
        norm = float(np.linalg.norm(off))
        if norm > cap:
            off *= cap / norm
        T = t.T_world_block
        return pin.SE3(T.rotation, T.translation + np.r_[off, 0.0])

    def accepted(
        self, m, t: Target | None = None, yaw_deg: float | None = None, rise_mm: float | None = None
    ) -> bool:
        """Whether a measured placement of ``t`` passes: within ``verify_pos_mm`` of its
        target (a block others stand on: also within ``verify_support_pos_mm`` of where it
        was put, :meth:`place_pose`), its yaw within ``yaw_deg`` (default
        ``verify_yaw_deg``) and its tilt's rise within ``rise_mm`` (default
        ``verify_rise_mm``)."""
        s = self.c.s
        near = True
        if t is not None and self.c.book.carries(t):
            off = m.T_world_block.translation - self.place_pose(t).translation
            near = 1e3 * float(np.linalg.norm(off)) <= s.verify_support_pos_mm
        return (
            m.face == "upright"
            and m.fitness >= s.verify_min_fitness
            and m.pos_err_mm <= s.verify_pos_mm
            and near
            and m.yaw_err_deg <= (s.verify_yaw_deg if yaw_deg is None else yaw_deg)
            and m.top_err_mm <= s.verify_top_mm
            and m.rise_mm <= (s.verify_rise_mm if rise_mm is None else rise_mm)
        )

    def repeats(self, p: TargetProgress, m) -> bool:
        """Whether a placement off in yaw only, or off by its tilt only, reads as the one
        before it (:meth:`yaw_repeats`, :meth:`tilt_repeats`)."""
        return self.yaw_repeats(p, m) or self.tilt_repeats(p, m)

    def yaw_repeats(self, p: TargetProgress, m) -> bool:
        """Whether a placement off in yaw only is read as the one before it: both within
        ``verify_yaw_deg + verify_yaw_bias_deg``, their world yaws ``verify_yaw_repeat_deg``
        apart at most (modulo the class's symmetry).  Each placement is made by a squared
        grasp at the target's yaw, so a reading that re-placing does not change is the
        camera's bias, not the block's pose (the yaw of a small square block beside its
        neighbours is biased by a few degrees).  Any other reading forgets the last one."""
        s, t = self.c.s, p.target
        block = BLOCK_CLASSES[t.class_name]
        off_only = self.accepted(m, t, s.verify_yaw_deg + s.verify_yaw_bias_deg)
        before, p.yaw_read = p.yaw_read, (m.T_world_block.rotation if off_only else None)
        if not off_only or before is None:
            return False
        return bool(np.rad2deg(block.yaw_error(p.yaw_read, before)) <= s.verify_yaw_repeat_deg)

    def tilt_repeats(self, p: TargetProgress, m) -> bool:
        """Whether a placement off by its tilt only (its rise within twice
        ``verify_rise_mm``) is read within ``verify_tilt_repeat_deg`` of the one before it,
        off by its tilt only too: re-placing did not change how the block seats there.  Any
        other reading forgets the last one."""
        s = self.c.s
        off_only = self.accepted(m, p.target, rise_mm=2.0 * s.verify_rise_mm)
        before, p.tilt_read = p.tilt_read, (m.tilt_deg if off_only else None)
        if not off_only or before is None:
            return False
        return bool(abs(p.tilt_read - before) <= s.verify_tilt_repeat_deg)

    def measure_target(self, t: Target, frames: int = 5):
        """The placed block measured at its target; when the first frame finds it out of
        tolerance, ``frames`` frames and the one with the median yaw error (depth noise
        differs per frame; the yaw of a small square block is loosely determined by one).

        The first frame's compute runs beside the arm's next move (the arm goes on to the
        next block as the check computes: :class:`RobotClock`); a first reading that does not
        accept the placement settles the clock (the arm waited for it after all)."""
        self.c.log("VERIFY", t.label)
        found = []
        for _ in range(frames):
            m = self.eyes.measure(t.class_name, t.T_world_block, overlap=not found)
            ok = m is not None and self.accepted(m, t)
            if not ok:
                self.c.clock.settle()
            if m is None:
                break
            found.append(m)
            if ok and len(found) == 1:
                return m
        if not found:
            return None
        found.sort(key=lambda m: m.yaw_err_deg)
        return found[len(found) // 2]

    def still_at_target(self, t: Target, o: BlockObservation) -> BlockObservation | None:
        """After a failed re-pick of ``t``'s block from its target (``o`` within
        ``repick_mm`` of it): the block measured there (:meth:`seen_at_target`) if it is
        still there.  The perception leaves out what overlaps the placed blocks, and a block
        put on them is part of the build to it, so only a measurement at the target finds
        it."""
        if 1e3 * xy_dist(o, t.T_world_block.translation) > self.c.r.repick_mm:
            return None
        return self.seen_at_target(t, "still at its target")

    def seen_at_target(self, t: Target, why: str = "at its target") -> BlockObservation | None:
        """``t``'s block measured at its target as the verification measures it, on one
        frame: its observation if the fit is credible (``verify_min_fitness``) and within
        ``repick_mm`` of the target, else None."""
        c = self.c
        m = self.eyes.measure(t.class_name, t.T_world_block)
        if m is None or m.fitness < c.s.verify_min_fitness or m.pos_err_mm > c.r.repick_mm:
            return None
        c.log("LOCATE", t.label, f"{why}, {m.pos_err_mm:.1f} mm off")
        return m.observation(t.class_name)
