"""One target run through the state machine of :mod:`qpcastle.supervisor.states`.

:class:`TargetMachine` holds one small handler per :class:`State`; each acts on the shared
belief and the cell, records what it did in the target's :class:`TargetProgress`, and returns
an :class:`Outcome`.  The loop in :meth:`TargetMachine.run` is the only place that moves from
state to state, by :func:`next_state` (the table), and it logs every transition
(``TRANSITION`` events, in the event log only).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..perception.types import LEANING, BlockObservation
from .acceptance import Acceptance
from .context import Context
from .identity import Identity
from .looking import Observer
from .motion import MotionError, ProtectiveStop
from .moving import Mover
from .progress import NO_ROOM, NOT_SEEN, TargetProgress
from .recovery import Search, let_go
from .skills import Held, SkillError, Unreachable
from .states import END_STATES, SKILL_STATES, START, Outcome, State, next_state
from .turning import TurnPolicy
from .world import xy_text

__all__ = ["TargetMachine", "TargetRun", "MAX_IDLE_TRANSITIONS"]

#: More transitions than this in a row with the arm's clock standing still (no motion, no
#: perception charged) are a cycle of decisions that changes nothing: the target fails.
#: Twice the number of states: any state visited more than twice in a row without an action.
MAX_IDLE_TRANSITIONS = 2 * len(State)

O = Outcome  # noqa: E741


@dataclass
class TargetRun:
    """The working memory of one target's run: its progress, the current observation of its
    block (None: not located), where it was last seen, the block's observation as another
    class if the target was dropped as misidentified, the error of the last failed skill, the
    block held, the path taken ((state, outcome) pairs), and the closing axis (world) of the
    last pick whose move the protective stop halted (None: none was)."""

    p: TargetProgress
    o: BlockObservation | None
    last: BlockObservation | None
    other: BlockObservation | None = None
    error: Exception | None = None
    held: Held | None = None
    path: list[tuple[State, Outcome]] = field(default_factory=list)
    stopped_axis: np.ndarray | None = None

    def located(self) -> Outcome:
        return O.LOCATED if self.o is not None else O.NOT_LOCATED


class TargetMachine:
    """The handlers of the per-target states, on the shared :class:`Context`."""

    def __init__(
        self,
        ctx: Context,
        eyes: Observer,
        identity: Identity,
        mover: Mover,
        turning: TurnPolicy,
        acceptance: Acceptance,
        search: Search,
    ):
        self.c = ctx
        self.eyes = eyes
        self.identity = identity
        self.mover = mover
        self.turning = turning
        self.acceptance = acceptance
        self.search = search
        self.handlers = {
            State.FIND: self.find,
            State.ASSESS: self.assess,
            State.RELOCATE: self.relocate,
            State.SLIDE: self.slide,
            State.CONFIRM_LYING: self.confirm,
            State.TURN: self.turn,
            State.CONFIRM: self.confirm,
            State.PICK: self.pick,
            State.PLACE: self.place,
            State.VERIFY: self.verify,
            State.LOOK: self.look,
            State.RECOVER: self.recover,
        }

    def run(
        self, p: TargetProgress, o: BlockObservation | None, seen: BlockObservation | None
    ) -> TargetRun:
        """Bring ``p``'s block to its target, starting from ``o`` (None: look for it first
        where it was ``seen``); ``p`` records how it ended.  Returns the run (its ``other``:
        the block's observation when the target was dropped as misidentified, to re-plan)."""
        r = TargetRun(p, o, o or seen)
        state = START if o is not None else State.FIND
        clock, idle = self.c.arm.time(), 0
        while state not in END_STATES:
            try:
                outcome = self.handlers[state](r)
            except (SkillError, MotionError) as exc:
                if state not in SKILL_STATES:
                    raise
                outcome = self.skill_failed(r, exc)
            r.path.append((state, outcome))
            nxt = next_state(state, outcome)
            self.c.log("TRANSITION", p.label, f"{state} -> {nxt}: {outcome}", progress=False)
            now = self.c.arm.time()
            clock, idle = (now, 0) if now > clock else (clock, idle + 1)
            if idle > MAX_IDLE_TRANSITIONS and nxt not in END_STATES:
                cycle = " -> ".join(str(s) for s, _ in r.path[-4:])
                p.end("failed", f"no progress: {idle} decisions with nothing done ({cycle} ...)")
                self.c.log("TRANSITION", p.label, f"{nxt} -> {State.FAILED}: no progress")
                break
            state = nxt
        return r

    # -- handlers --------------------------------------------------------------------------
    def find(self, r: TargetRun) -> Outcome:
        """Home, a new look at the table, and the block: its class seen near where it was
        last seen, or re-identified among the unclaimed blocks; else a misidentification, a
        false detection, or (castle) the search among what the perception could not read."""
        c, p = self.c, r.p
        try:
            c.motion.home(c.q_home)
        except MotionError as exc:
            # stuck where it stopped: this target fails, and the run goes on to its end
            p.end("failed", f"the arm cannot go home: {exc}"[:300])
            return O.HOME_FAILED
        if p.rebuilds and not p.looked_in_place and self.in_place(p):
            return O.IN_PLACE
        self.eyes.perceive(p.label)
        r.o = self.eyes.pick_candidate(p.target, near=r.last) or self.identity.reidentify_unclaimed(
            p, r.last
        )
        if r.o is not None:
            return O.LOCATED
        other = self.identity.misidentified(p, r.last)
        if other is not None:
            p.end("dropped", f"misidentified: a {other.class_name} (re-planned)")
            r.other = other
            return O.MISIDENTIFIED
        if self.identity.false_detection(p, r.last):
            p.end("dropped", "a false detection: nothing where it was seen")
            return O.FALSE_DETECTION
        r.o = self.search(p)
        if r.o is not None:
            return O.LOCATED
        if p.held or p.turns or p.relocations:
            c.skills.check_empty()  # lost after the arm had it: it may hang on a finger
        p.end("failed", NOT_SEEN)
        return O.LOST

    def in_place(self, p: TargetProgress) -> bool:
        """A reopened target (the final check did not find its block where it was accepted):
        its block measured at its target once more, now that what stood on it has been
        cleared (a block under others shows too little of itself to be checked): accepted
        there, the target is done again."""
        t = p.target
        p.looked_in_place = True
        m = self.acceptance.measure_target(t)
        if m is None or not self.acceptance.accepted(m, t):
            return False
        self._done(p, m, " (in place after all, seen with what stood on it cleared)")
        return True

    def _done(self, p: TargetProgress, m, note: str = "") -> None:
        """``p``'s block accepted as measured (``m``) at its target: done, placed in the world
        model, logged."""
        p.end("done")
        self.c.world.place(p.target, m.T_world_block)
        self.c.log(
            "DONE",
            p.target.label,
            f"{m.pos_err_mm:.1f} mm, {m.yaw_err_deg:.1f} deg, top {m.top_err_mm:+.1f} mm, "
            f"tilt {m.tilt_deg:.1f} deg{note}",
        )

    def assess(self, r: TargetRun) -> Outcome:
        """The budgets, then what the block needs next: moved out of the vertical-only zone or
        off the box, turned (its class checked first if it was read weakly), its class
        checked before the first pick, or picked."""
        c, p, o = self.c, r.p, r.o
        r.last = o
        c.world.saw_at(p.slot, o)
        if p.attempts >= c.s.max_attempts or p.failures >= c.s.max_attempts:
            p.end("failed", p.reason or "out of attempts")
            return O.OUT_OF_ATTEMPTS
        if o.face == LEANING:  # resting on no face: put down on the table, it falls on one
            if p.relocations >= c.r.lay_downs:
                p.end("failed", "still leaning after being put down")
                return O.OUT_OF_TURNS
            if p.stays:  # no grasp reaches it to put it down, and it cannot be slid
                p.end("failed", "leaning where no grasp reaches it to put it down")
                return O.OUT_OF_TURNS
            return O.LEANING
        if self.mover.needs_relocation(o) and not p.relocated and not p.stays:
            return O.NEEDS_RELOCATION
        if o.face != "upright":
            if p.turns >= c.s.max_turns:
                p.end("failed", "still not upright after the turns")
                return O.OUT_OF_TURNS
            weak = o.fitness < c.s.confirm_lying_below_fitness
            if p.turns == 0 and not p.confirmed_lying and weak:
                return O.LYING_UNSURE
            return O.LYING
        if p.attempts == 0 and not p.confirmed:
            return O.UPRIGHT_UNCHECKED
        return O.UPRIGHT

    def relocate(self, r: TargetRun) -> Outcome:
        """Move the block (:meth:`TurnPolicy.relocate`); its grasp out of reach: slid first;
        no free spot on the table: the target fails at once (the same table has none the
        next time; the final check's rounds run it again once blocks have been built)."""
        try:
            r.o = self.c.world.track(r.o, self.turning.relocate(r.p, r.o))
        except Unreachable as exc:
            r.error = exc
            return O.UNREACHABLE
        except SkillError as exc:
            if str(exc) != NO_ROOM:
                raise
            r.p.end("failed", NO_ROOM)
            r.p.done_at_failure = self.c.book.done_count()
            return O.NO_ROOM
        return r.located()

    def slide(self, r: TargetRun) -> Outcome:
        """The relocation's grasp was out of reach: pushed away from the box first if it can
        be (the relocation is tried again from there), else a tilted grasp may still turn it
        where it is."""
        slid = self.mover.slide(r.p, r.o, r.error)
        if slid is not None:
            r.o = self.c.world.track(r.o, slid)
            return O.LOCATED
        r.p.stays = True
        self.c.log("RELOCATE", r.p.label, f"not possible: {r.error}; turned where it is")
        return O.REFUSED

    def confirm(self, r: TargetRun) -> Outcome:
        """The block's class checked on a new frame (:meth:`Identity.dropped_as_other`), once
        lying and once upright."""
        p = r.p
        if r.o.face == "upright":
            p.confirmed = True
        else:
            p.confirmed_lying = True
        r.other = self.identity.dropped_as_other(p, r.o)
        return O.MISIDENTIFIED if r.other is not None else O.CONFIRMED

    def turn(self, r: TargetRun) -> Outcome:
        """One re-orientation step (:meth:`TurnPolicy.turn`).  A1-A3: a block that came back
        onto the face it was turned from ``recovery.tip_after_turns`` times (a turn predicted
        from its class does not do what it should) has its class checked first, against its
        look-alikes and longer classes, every face; another class is dropped as
        misidentified."""
        p = r.p
        if p.turns_from[r.o.face] == self.c.r.tip_after_turns and r.o.face not in p.doubted:
            p.doubted.add(r.o.face)
            r.other = self.identity.dropped_as_other(p, r.o)
            if r.other is not None:
                return O.MISIDENTIFIED
        r.o = self.c.world.track(r.o, self.turning.turn(p, r.o))
        return r.located()

    def pick(self, r: TargetRun) -> Outcome:
        """The vertical grasp, closing first along a block axis the target's grip holds it
        by (:meth:`~.planner.Target.grip_axes`).  An upright block by the box that no
        vertical grasp reaches (the housing would come too near the box) is carried away
        from the box first, by a tilted grasp (``recovery.box_carries`` times at most).  One
        standing so near another block that every grasp would put a pad down on that one is
        pushed away from it first (:meth:`Mover.push_apart`) and assessed again from where
        it was pushed; where it is not pushed, a grasp along another axis whose pads come
        down clear is taken instead.  After a pick whose move was stopped (it met something
        on its way), the grasps closing across that one's axis come first, whatever the
        target's grip (the same grasp would meet the same thing)."""
        c, p = self.c, r.p
        across = r.stopped_axis
        axes = p.target.grip_axes() if across is None else ()
        try:
            plan, refused = c.skills.pick_plan(r.o, across=across, axes=axes), None
        except Unreachable as exc:
            plan, refused = None, exc
        pushed = None if plan is None else self.mover.push_apart(p, r.o, plan)
        if pushed is not None:
            r.o = c.world.track(r.o, pushed)
            return r.located()
        if plan is not None and plan.crowded and axes:
            clear = c.skills.pick_plan(r.o)  # reachable: the plan above is one of its options
            plan = plan if clear.crowded else clear
        c.log("PICK", p.label, f"from {xy_text(r.o)}")
        p.attempts += 1
        if refused is not None:
            if p.box_carries >= c.r.box_carries or not self.mover.near_box(r.o):
                raise refused
            p.box_carries += 1
            r.error = refused
            c.log("RELOCATE", p.label, f"{refused}: carried away from the box by a tilted grasp")
            return O.UNREACHABLE
        try:
            r.held = c.skills.pick(r.o, plan=plan)
        except ProtectiveStop:
            r.stopped_axis = plan.poses[0].rotation[:, 0].copy()
            raise
        p.held += 1
        return O.HELD

    def place(self, r: TargetRun) -> Outcome:
        self.c.log("PLACE", r.p.label, f"gripper {r.held.width * 1e3:.1f} mm")
        t = r.p.target
        self.c.skills.place(r.held, self.acceptance.place_pose(t), grip_yaws=t.grip_yaws)
        return O.PLACED

    def skill_failed(self, r: TargetRun, exc: Exception) -> Outcome:
        r.p.failures += 1
        r.p.reason = str(exc)
        r.error = exc
        self.c.log("RETRY", r.p.label, str(exc)[:200])
        return O.SKILL_FAILED

    def recover(self, r: TargetRun) -> Outcome:
        """Let go of what the gripper holds, step back, look again; the block seen near where
        it was, or measured still at its target (a re-pick from the build).  After a failed
        place (the block may have been let go as it landed: a protective stop as it met the
        build), it is measured at its target first, and verified there when it is found."""
        c, t = self.c, r.p.target
        placing = bool(r.path) and r.path[-1][0] is State.PLACE
        let_go(c, t.label, r.error)
        if placing:
            o = self.acceptance.seen_at_target(t, "let go at its target")
            if o is not None:
                r.o = o
                return O.LET_GO_AT_TARGET
        self.eyes.perceive(t.label)
        r.o = self.eyes.pick_candidate(t, near=r.o) or self.acceptance.still_at_target(t, r.o)
        return r.located()

    def verify(self, r: TargetRun) -> Outcome:
        """The camera's verdict at the target (from home if the arm hides the block): accepted
        (or read as before re-placing: how it seats there); near but off (re-picked from
        where the camera sees it; A1-A3, on the table and off for the
        ``recovery.doubt_after_off``-th time, its class is checked first: a block of another
        class, or on another face, placed as this one seats off every time); else not
        there."""
        c, p = self.c, r.p
        t, acc = p.target, self.acceptance
        m = acc.measure_target(t)
        if m is None:  # the arm may hide the block: look again from home
            c.motion.home(c.q_home)
            m = acc.measure_target(t)
        if m is not None:
            p.measured_pos_err_mm = m.pos_err_mm
            p.measured_yaw_err_deg = m.yaw_err_deg
        accepted = m is not None and acc.accepted(m, t)
        repeated = m is not None and not accepted and acc.repeats(p, m)
        if accepted or repeated:
            self._done(p, m, " (read as before re-placing: how it seats there)" * repeated)
            return O.ACCEPTED
        p.failures += 1
        on_table = t.T_world_block.translation[2] <= c.table_z + 1e-3
        credible = m is not None and m.fitness >= c.s.verify_min_fitness
        if credible and m.pos_err_mm <= c.r.repick_mm and (m.face == "upright" or on_table):
            p.reason = (
                f"placed {m.pos_err_mm:.1f} mm / {m.yaw_err_deg:.1f} deg off, top "
                f"{m.top_err_mm:+.1f} mm, tilted {m.tilt_deg:.1f} deg"
            )
            c.log("RETRY", t.label, p.reason)
            r.o = m.observation(t.class_name)
            p.off_target += 1
            if p.off_target == c.r.doubt_after_off and on_table:
                # placed off again by a squared grasp: it may not be this class (or face)
                r.other = self.identity.dropped_as_other(p, r.o)
                if r.other is not None:
                    return O.MISIDENTIFIED
            return O.OFF_TARGET
        p.reason = "block not found at its target after placing"
        c.log("RETRY", t.label, p.reason)
        return O.NOT_AT_TARGET

    def look(self, r: TargetRun) -> Outcome:
        self.eyes.perceive(r.p.label)
        r.o = self.eyes.pick_candidate(r.p.target)
        return r.located()
