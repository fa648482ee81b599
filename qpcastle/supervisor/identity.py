"""Which block is which: class checks, misidentification and the look after the last target.

The first perception may take a block for another class (a partly seen long block for a
shorter one, a lying block for a look-alike), see a block that is not there (part of another
one), or miss a block (hidden behind others).  :class:`Identity` holds the rules that find
this out from new frames and from what the arm felt (a grasp held within the block's width
proves a block of that width was there; a turn's hold proves less), and re-plans around it.
A1-A3 build their targets from what was seen, so most of these rules are theirs; a castle's
targets come from its design.
"""

from __future__ import annotations

import numpy as np

from ..model.blocks import BLOCK_CLASSES
from ..perception.service import similar_classes
from ..perception.types import BlockObservation
from .context import Context
from .looking import Observer
from .motion import MotionError
from .progress import FINAL, NOT_SEEN, TargetProgress
from .recovery import let_go
from .skills import SkillError, Skills
from .world import xy_dist, xy_text

__all__ = ["Identity", "longer_classes"]

# points within this of a seen or placed block's footprint circle are its own (m): the depth
# noise and the cells' size
_UNEXPLAINED = 0.015


def longer_classes(name: str) -> tuple[str, ...]:
    """The classes of ``name``'s width (x) and height but longer (y): what a partly seen long
    block may be taken for when it is read as ``name``."""
    ref = BLOCK_CLASSES[name].size
    return tuple(
        n
        for n, b in BLOCK_CLASSES.items()
        if abs(b.size[0] - ref[0]) < 1e-4
        and abs(b.size[2] - ref[2]) < 1e-4
        and b.size[1] > ref[1] + 1e-4
    )


def half_extent(name: str) -> float:
    """Half the largest extent of a block of class ``name``, body only (m)."""
    return 0.5 * float(max(BLOCK_CLASSES[name].size))


class Identity:
    """Class and identity rules, on the shared :class:`Context`."""

    def __init__(self, ctx: Context, eyes: Observer):
        self.c = ctx
        self.eyes = eyes

    # -- before the first target (A2) -------------------------------------------------------
    def one_per_class(self) -> None:
        """per_class: the task has one block of each class, so a class read on more than one
        block is read wrongly on all but one.  A longer block whose far part the camera cannot
        see reads as a shorter class of its width and height, and no fit on that frame tells
        them apart (e.g. a CHAMFER lying along the camera's view, its slope turned away,
        hidden behind its own full-height end and studs: from the camera the same points as
        the one-unit block of its width).  So each block of such a class, worst fit first, is
        carried back to where it stands turned 90 degrees about the vertical (its length now
        across the view), and the table is perceived again from home, until the class is
        read on one block or each of its blocks was turned once (a turn that failed is tried
        once more).  The grasp closes across the camera's line of sight if it can (a grasp
        across it may land a pad on the part the camera cannot see).  A block the arm cannot
        carry is left as it is."""
        c = self.c
        cam = np.asarray(c.camera.capture().T_world_camera.translation, dtype=float)
        turned: list[np.ndarray] = []  # where a block was turned
        tried: list[np.ndarray] = []  # where a turn was tried
        while True:
            o = self._doubled(turned, tried)
            if o is None:
                return
            xy = Skills.centre_xy(o)
            tried.append(xy)
            c.log(
                "RELOCATE",
                "",
                f"{o.class_name} read on more than one block (the task has one per class): "
                f"the one at {xy_text(o)} turned +90 deg where it stands, to be seen again",
            )
            sight = np.r_[xy - cam[:2], 0.0]
            try:
                c.skills.relocate(o, xy, np.pi / 2, across=sight / np.linalg.norm(sight))
                turned.append(xy)
            except (SkillError, MotionError) as exc:
                c.log("RELOCATE", "", f"not turned: {str(exc)[:160]}")
                let_go(c, "", exc)
            self.eyes.perceive_from_home("after turning a block read twice")

    def _doubled(self, turned: list[np.ndarray], tried: list[np.ndarray]):
        """The worst-fitting block of a class read on more than one block, not within 2 cm
        of a spot in ``turned`` nor of two in ``tried`` (a turn that failed is tried once
        more: a protective stop puts the block down where it was); None if there is none."""
        obs = self.c.world.observations
        names = [o.class_name for o in obs]

        def near(o: BlockObservation, spots: list[np.ndarray]) -> int:
            return sum(np.linalg.norm(Skills.centre_xy(o) - xy) <= 0.02 for xy in spots)

        cands = [
            o
            for o in obs
            if names.count(o.class_name) > 1 and not near(o, turned) and near(o, tried) < 2
        ]
        return min(cands, key=lambda o: o.fitness, default=None)

    # -- during a target -------------------------------------------------------------------
    def misidentified(self, p: TargetProgress, last: BlockObservation | None):
        """A1-A3: ``p``'s block, not found as its class, seen now as a class that no pending
        target waits for, where it was (within 25 mm if it was never touched; else within
        half that class's footprint length and 3 cm: a long block turned on its end moves by
        half its length): the first perception misidentified it.  That observation, or
        None."""
        book = self.c.book
        if book.design or last is None:
            return None
        wanted = book.wanted(p)
        at = last.T_world_block.translation
        for o in self.c.world.observations:
            size = BLOCK_CLASSES[o.class_name].size
            r = 0.5 * max(size[0], size[1]) + 0.03 if p.touched else 0.025
            if o.class_name in wanted or xy_dist(o, at) > r or not book.possible(o.class_name):
                continue
            return o
        return None

    def false_detection(self, p: TargetProgress, last: BlockObservation | None) -> bool:
        """A1-A3: ``p``'s block was seen once, never touched, and a new frame finds no points
        where it was: the first perception saw a block that is not there."""
        if self.c.book.design or last is None or p.touched:
            return False
        if self.c.world.nearest(last.T_world_block.translation, 0.04) is not None:
            return False
        m = self.eyes.measure(p.target.class_name, last.T_world_block, False, self.c.table_z)
        return m is None

    def reidentify_unclaimed(self, p: TargetProgress, last: BlockObservation | None):
        """No block of ``p``'s class in sight: the blocks seen as a class that no other
        target still waits for (a misidentified block), and, after the arm turned ``p``'s
        block, those lying within half its largest extent and 3 cm of where it was last seen
        (a block turned upright may be read as a shorter class), measured with ``p``'s class
        templates, nearest to where the block was last seen first."""
        t = p.target
        wanted = self.c.book.wanted(p)
        at = last.T_world_block.translation if last is not None else np.zeros(3)
        near = half_extent(t.class_name) + 0.03 if last is not None and p.turns else -1.0
        cands = [
            o
            for o in self.c.world.observations
            if o.class_name not in wanted or xy_dist(o, at) <= near
        ]
        return self.eyes.remeasure_as(t.class_name, cands, at, t.label)

    def confirm_class(self, p: TargetProgress, o: BlockObservation) -> BlockObservation | None:
        """A1-A3, ``o``'s class checked on a new frame before the first pick of an upright
        block: against the longer classes of its width and height and its look-alikes,
        upright, on its footprint rectangle stretched to theirs (a partly seen long block
        taken for a short one, picked and placed where the short class goes, would pass
        there: the checks' crops are cut to the short class's footprint); then against its
        look-alikes (the classes of its box size: a FILLET on its side looks like an upright
        plain block), every face of each on one crop.  A lying block read weakly, before its
        first turn, if its class has longer ones: against them and its look-alikes, every
        face of each, on the crop of the largest (not against its look-alikes alone: a plain
        block on its side read weakly fits its FILLET look-alike as well).  The observation
        as the class that fits best, if that is another class; else None."""
        c, book = self.c, self.c.book
        if book.design:
            return None
        alike = tuple(
            n for n in similar_classes(o.class_name) if n != o.class_name and book.possible(n)
        )
        longer = tuple(n for n in longer_classes(o.class_name) if book.possible(n))
        # the stretched crop first: on the short class's own crop a look-alike may fit the
        # long block's part best
        upright = o.face == "upright"
        checks = [(upright, alike + longer)] if longer else []
        if alike and upright:
            checks.append((False, alike))
        for upright, rivals in checks:
            m = self.eyes.measure(o.class_name, o.T_world_block, upright, c.table_z, rivals)
            if m is None or m.class_name == o.class_name or m.fitness < c.s.verify_min_fitness:
                continue
            c.log("REIDENTIFY", p.label, f"{o.class_name}/{o.face} -> {m.class_name}/{m.face}")
            return m.observation(m.class_name)
        return None

    def dropped_as_other(self, p: TargetProgress, o: BlockObservation):
        """:meth:`confirm_class` of ``o``: if it is another class, that observation replaces
        ``o`` and ``p`` is dropped as misidentified (the caller re-plans it); returns it,
        else None."""
        other = self.confirm_class(p, o)
        if other is not None:
            self.c.world.track(o, other)
            p.end("dropped", f"misidentified: a {other.class_name} (re-planned)")
        return other

    # -- after the last target (A1-A3) -----------------------------------------------------
    def never_there(self) -> bool:
        """After every target, lost targets whose block the arm never carried, judged on the
        last frame: if the table shows no block outside the placed ones and nothing standing
        that they do not account for (no point outside their footprints and
        ``_UNEXPLAINED`` beyond), such a target had no block: the first perception saw a block
        that is not there, or took part of another block for one (it is dropped, not
        failed).  While anything stands unexplained, it may be that block, unread: the target
        stays failed.  A block that was picked or relocated was carried, held within its
        width, so it exists: lost, it stays failed (it may lie where the camera does not see
        it).  So does one whose relocation grasp closed on nothing: the block was seen where
        the grasp went, and not after it (a pad touching it on the way down can shoot it off
        the table).  A turn's hold proves less (a turned "block" may be the end of another).
        Returns whether the table was judged clear."""
        world = self.c.world
        rest = world.unexplained(_UNEXPLAINED)
        if world.observations or len(rest):
            if len(rest):
                x, y = rest.mean(axis=0)
                self.c.log(
                    "SEEN", "", f"{len(rest)} cells stand unexplained, about ({x:.3f}, {y:.3f})"
                )
            return False
        for p in self.c.book.lost():
            if p.relocations and not p.carried:
                p.reason = (
                    "lost at its relocation: seen where the grasp went, not after it (off the "
                    "table?)"
                )
                self.c.log("FAILED", p.label, p.reason)
            elif not p.carried:
                p.end("dropped", "no such block: the table is clear after the last target")
                self.c.log("PLAN", p.label, p.reason)
        return True

    def found_again(self) -> list[BlockObservation]:
        """The failed targets whose block never reached its place (never held at a pick) and
        is seen again as its class within 6 cm of where it was last seen (their observations
        are returned): lost after the arm had held or turned it (the camera had missed it
        there), or failed on the table, e.g. out of turns (it starts again, its turns and
        pushes counted anew).  Not a lost one never held nor turned (its "block" may have
        been part of another), nor one that failed because the run stopped or a block below
        it failed.  Each is dropped ("tried again") and planned once more as a new target
        (towers: the top of its tower, which went on without it)."""
        found: list[BlockObservation] = []
        world = self.c.world
        for p in self.c.book:
            if p.status != "failed" or p.held or p.unproven:
                continue
            if p.reason.startswith(FINAL) or p.slot not in world.last_seen:
                continue
            o = world.nearest(world.last_seen[p.slot], 0.06, p.target.class_name)
            if o is None or any(o is f for f in found):
                continue
            p.end("dropped", f"tried again after the last target, seen at {xy_text(o)}: {p.reason}")
            self.c.log("PLAN", p.label, p.reason)
            found.append(o)
        return found

    def lost_was(self, o: BlockObservation) -> None:
        """A block no target accounts for, seen after the last target, while a target's block
        was lost: that block, taken for another class.  Of the lost targets that were turned
        (while it lay on a shaped face), or last seen within half the two blocks' largest
        extents and 2 cm of it (a block read as a shorter class and relocated by a grasp
        across the width the two share), the nearest is dropped as misidentified; the new
        block is planned as what it is now."""
        world = self.c.world
        near = half_extent(o.class_name) + 0.02

        def could_be(p: TargetProgress) -> bool:
            if p.turns:
                return True
            return xy_dist(o, world.last_seen[p.slot]) <= near + half_extent(p.target.class_name)

        lost = [p for p in self.c.book.lost() if p.slot in world.last_seen and could_be(p)]
        if not lost:
            return
        p = min(lost, key=lambda p: xy_dist(o, world.last_seen[p.slot]))
        p.end("dropped", f"misidentified: a {o.class_name} (re-planned)")
        self.c.log("PLAN", p.label, p.reason)

    def unplanned(self) -> list[BlockObservation]:
        """The blocks seen now that no target accounts for (not seen by the first perception:
        hidden or missed), to be planned.  A block lying within 6 cm of where a failed or
        dropped target's block was last seen is that block (not where a lost one, never held
        nor turned, was: that "block" may have been part of this one, see :meth:`lost_was`;
        nor, of another class, where a lost one was: it is that one misidentified); for
        per_class only classes without a target count."""
        book, world = self.c.book, self.c.world
        ended = [
            (world.last_seen[p.slot], p.target.class_name, p.reason == NOT_SEEN)
            for p in book
            if p.status in ("failed", "dropped") and p.slot in world.last_seen and not p.unproven
        ]

        def ended_here(o: BlockObservation) -> bool:
            return any(
                xy_dist(o, at) < 0.06 and not (lost and name != o.class_name)
                for at, name, lost in ended
            )

        have = {x.class_name for x in book.targets}
        new = []
        for o in world.observations:
            if not book.possible(o.class_name) or ended_here(o):
                continue
            if self.c.task.kind == "per_class" and o.class_name in have:
                continue
            have.add(o.class_name)
            new.append(o)
        return new
