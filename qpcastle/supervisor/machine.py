"""The supervisor: runs one task (A1-A4) from camera frames, joint states and the gripper's
width, and nothing else.

A run is a plain loop over targets::

    HOME -> PERCEIVE -> PLAN -> UNHEAP / LAY_DOWN (blocks lying or leaning on others, to the
    table, top first) ->
    CLEAR (blocks lying where a target will stand) ->
    for each target, in order (bottom-up for a castle):
        the per-target state machine (states.TRANSITIONS; python -m qpcastle graph)
        a target dropped as misidentified is re-planned as what it is;
        a failed one fails the targets that stand on it (towers: its tower goes on without it)
    A1-A3: one more look after the last target, for blocks missed or to try again
    CHECK: the whole build measured again; what is missing or off is rebuilt (build_check)
    -> END (the task's time ends here) -> HOME

The supervisor is given the task and its own settings, not how the scene was made.  It talks
to the cell through :mod:`qpcastle.cell` only.  Every perception's and every plan's compute
time is spent on the robot's clock too (:class:`~qpcastle.supervisor.clock.RobotClock`), so
``total_sim_s`` is what a run would take on a robot.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..cell import ArmInterface, CameraInterface
from ..model.workcell import Workcell
from ..perception.service import VisionService
from ..perception.types import BlockObservation
from .acceptance import Acceptance
from .build_check import BuildCheck
from .clock import ClockedArm, RobotClock
from .config import SupervisorSettings, TaskConfig
from .context import Context
from .identity import Identity
from .looking import Observer
from .motion import Motion, MotionError
from .moving import Mover
from .planner import Target, assign, task_targets
from .progress import BELOW_FAILED, STOPPED, TargetBook
from .recovery import Search
from .report import BlockOutcome, EventLog
from .skills import Skills, StillHeld
from .target_run import TargetMachine
from .turning import TurnPolicy
from .world import WorldModel, xy_text

__all__ = ["Supervisor", "TaskResult"]


@dataclass
class TaskResult:
    """Outcome of :meth:`Supervisor.run`: per-target outcomes and KPIs (s); ``clock``: what
    the robot's clock charged and hid (:meth:`RobotClock.kpis`)."""

    blocks: list[BlockOutcome]
    motion_s: float
    total_sim_s: float
    wall_s: float
    clock: dict[str, float]

    @property
    def success(self) -> bool:
        """Every target done (a target dropped as misidentified, re-planned, does not count)."""
        live = [b for b in self.blocks if b.status != "dropped"]
        return bool(live) and all(b.status == "done" for b in live)


class Supervisor:
    """Runs a task.

    Args:
        task: what to do (its kind; A1-A3 places; a castle's design, validated);
        settings: the supervisor's own settings; workcell: the cell's geometry;
        arm, camera: the cell (:mod:`qpcastle.cell`); motion: motion primitives on ``arm``
            (its arm is wrapped so that planning compute is charged before each command);
        vision: the perception service; design: the castle's targets (validated design), or
            None for A1-A3 (built from what the first perception sees);
        log: the event log; q_home: the joint configuration to start and end at;
        open_width: the gripper's largest opening (m).
    """

    def __init__(
        self,
        task: TaskConfig,
        settings: SupervisorSettings,
        workcell: Workcell,
        arm: ArmInterface,
        camera: CameraInterface,
        motion: Motion,
        vision: VisionService,
        design: list[Target] | None,
        log: EventLog,
        q_home: np.ndarray,
        open_width: float,
        wrist: CameraInterface | None = None,
    ):
        s = settings
        clock = RobotClock(arm, s.perception_charge_s, s.planning_charge_s, s.charge_planning)
        motion.arm = ClockedArm(motion.arm, clock)
        world = WorldModel(arm.time)
        motion.obstacles = world.obstacles  # transfers lift only as high as the blocks need
        skills = Skills(motion, workcell, s.skills, open_width)
        c = Context(
            task,
            s,
            workcell,
            motion.arm,
            camera,
            motion,
            vision,
            skills,
            world,
            log,
            clock,
            np.asarray(q_home, dtype=float),
            wrist=wrist,
        )
        if design is not None:
            c.book = TargetBook(task, list(design), True, workcell)
        self.c = c
        self.eyes = Observer(c)
        self.identity = Identity(c, self.eyes)
        self.mover = Mover(c, self.eyes)
        self.turning = TurnPolicy(c, self.eyes, self.mover)
        self.acceptance = Acceptance(c, self.eyes)
        search = Search(c, self.eyes, self.mover.spot)
        self.check = BuildCheck(c, self.eyes, self.acceptance)
        self.machine = TargetMachine(
            c, self.eyes, self.identity, self.mover, self.turning, self.acceptance, search
        )

    @property
    def world(self) -> WorldModel:
        return self.c.world

    @property
    def motion(self) -> Motion:
        return self.c.motion

    @property
    def outcomes(self) -> list[BlockOutcome]:
        """The report's record of every target so far."""
        return [p.outcome() for p in self.c.book] if self.c.book is not None else []

    @property
    def clock_kpis(self) -> dict[str, float]:
        """What the robot's clock has charged and hidden so far (:meth:`RobotClock.kpis`)."""
        return self.c.clock.kpis()

    def run(self) -> TaskResult:
        """Run the task to its end (or until interrupted: KeyboardInterrupt propagates after
        the outcomes so far are kept in :attr:`outcomes`)."""
        c = self.c
        wall0 = time.perf_counter()
        t0 = c.arm.time()
        c.clock.acted()
        c.log("HOME")
        c.motion.joint_move(c.q_home)
        self.eyes.perceive()
        c.log("PLAN", "", f"{c.task.kind}")
        if c.book is None:
            if c.task.kind == "per_class":
                self.identity.one_per_class()
            names = [o.class_name for o in c.world.observations]
            c.book = TargetBook(c.task, task_targets(c.task, names, c.workcell), False, c.workcell)
        try:
            self.mover.clear_heaps()
            self.mover.clear_build_area()
            chosen = assign(c.book.targets, c.world.observations)
            self._run_targets(chosen, look_again=not c.book.design and c.task.kind != "single")
            self._check_build(chosen)
        except StillHeld as exc:
            # the arm carries what its clearance model does not know of: the run stops
            c.log("STOP", "", str(exc))
            for p in c.book:
                if p.status not in ("done", "dropped"):
                    p.end("failed", f"{STOPPED}: {exc}")
        c.clock.settle()
        c.log("END")
        return TaskResult(
            self.outcomes,
            c.motion.motion_s,
            c.arm.time() - t0,
            time.perf_counter() - wall0,
            c.clock.kpis(),
        )

    def _run_targets(self, chosen: dict[int, BlockObservation], look_again: bool) -> None:
        """Each pending target in turn (``chosen``: the observed block assigned to each slot);
        re-planning may append targets.  ``look_again`` (A1-A3 but single, the first time):
        one more look after the last target, for blocks the first perception did not see
        (hidden or missed)."""
        c, book = self.c, self.c.book
        failed: set[int] = set()
        i = 0
        while i < len(book) or look_again:
            if i == len(book):
                look_again = False
                self._after_last(chosen)
                continue
            p = book[i]
            i += 1
            if p.status != "pending":
                continue
            t = p.target
            if any(s in failed for s in t.supports):
                p.end("failed", BELOW_FAILED)
                failed.add(t.slot)
                c.log("FAILED", t.label, p.reason)
                continue
            seen = chosen.get(t.slot)
            o = None if seen is None else self.eyes.seen_again(p, seen)
            other = self.machine.run(p, o, seen).other
            if p.status == "dropped":
                c.log("FAILED", t.label, p.reason)
                has = other is not None and any(
                    x.class_name == other.class_name for x in book.targets
                )
                if other is not None and (c.task.kind == "towers" or not has):
                    new = book.replan(t, other.class_name)
                    c.log(
                        "PLAN",
                        new.label,
                        f"re-planned: the block taken for {t.label} is a {new.target.class_name}",
                    )
                    chosen[new.slot] = other
                    new.confirmed = True  # measured as its class just now
            elif p.status != "done":
                c.log("FAILED", t.label, p.reason)
                if c.task.kind == "towers" and not p.held:
                    # nothing of it reached its place: its class's next blocks stand there
                    book.lower_above(t)
                    c.log("PLAN", t.label, "its tower goes on without it")
                else:
                    failed.add(t.slot)
        if not book.design:
            self._judge_lost()

    def _check_build(self, chosen: dict[int, BlockObservation]) -> None:
        """The final check of the whole build (:class:`BuildCheck`), ``recovery.rebuilds``
        rounds: what is missing or off is reopened with what stands on it, the table seen
        again, whatever stands where a reopened target goes cleared, and the reopened targets
        run again; what the last check still finds off fails.  A design's targets that failed
        for want of their block (``NOT_SEEN``: it was not seen where it was looked for,
        after a turn that sent it where the camera missed it, say) are run again in the same
        rounds, with the targets that failed because they did, when the last frame shows a
        block of that class (:meth:`_lost_seen`); so are those that failed for want of room
        (``NO_ROOM``: a block to be moved first found no free spot), with theirs, when a
        target has been done since (:meth:`_room_made`)."""
        c = self.c
        for k in range(c.r.rebuilds + 1):
            off = self.check()
            retry = self._lost_seen() if k < c.r.rebuilds else []
            if k < c.r.rebuilds:
                retry += [p for p in self._room_made() if p not in retry]
            if not off and not retry:
                return
            for p in retry:
                why = "room made on the table" if p.roomless else (
                    f"{p.target.class_name} seen on the table"
                )  # fmt: skip
                p.reopen()
                chosen.pop(p.slot, None)
                c.log("REBUILD", p.label, f"tried again: {why}")
            for p, why in off:
                if k == c.r.rebuilds:
                    p.end("failed", f"off at the final check of the build: {why}")
                    c.log("FAILED", p.label, p.reason)
                    continue
                c.world.unplace(p.target)
                p.reopen()
                chosen.pop(p.slot, None)
                c.log("REBUILD", p.label, why)
            if k == c.r.rebuilds:
                return
            self.eyes.perceive_from_home("the blocks to rebuild", must_reach=False)
            self.mover.clear_build_area()
            self._run_targets(chosen, look_again=False)

    def _room_made(self) -> list:
        """A design's targets that failed for want of room (``NO_ROOM``) with more targets
        done now than when they failed (the blocks built took room off the table), and those
        that failed because a block below them failed, if there is such a target (none
        otherwise)."""
        c = self.c
        if not c.book.design:
            return []
        done = c.book.done_count()
        return _with_those_above(
            c.book, [p for p in c.book if p.roomless and done > p.done_at_failure]
        )

    def _lost_seen(self) -> list:
        """A design's lost targets (``NOT_SEEN``) of a class seen on the table (perceived
        again from home if there is a lost target), and those that failed because a block below them
        failed, if there is such a lost target (none otherwise)."""
        c = self.c
        if not c.book.design or not any(p.lost for p in c.book):
            return []
        self.eyes.perceive_from_home("for the blocks not seen", must_reach=False)
        seen = {o.class_name for o in c.world.observations}
        return _with_those_above(
            c.book, [p for p in c.book if p.lost and p.target.class_name in seen]
        )

    def _judge_lost(self) -> None:
        """A1-A3, after every target (those planned after the last look too): the lost
        targets the arm never carried are judged on a frame taken after the arm's last move
        (:meth:`Identity.never_there`)."""
        c = self.c
        if not any(p.lost and not p.carried for p in c.book):
            return
        if c.motion.motion_s > c.world.perceived_at:
            # a frame to judge the table by has the arm out of the camera's view (the
            # self-filter keeps a few cells of the gripper's housing standing over the table)
            self.eyes.perceive_from_home("after every target", must_reach=False)
        self.identity.never_there()

    def _after_last(self, chosen: dict[int, BlockObservation]) -> None:
        """The look after the last target: blocks found again where a failed target's block
        was, and blocks no target accounts for, planned as new targets."""
        self.eyes.perceive_from_home("after the last target", must_reach=False)
        for o in self.identity.found_again():
            self._plan_seen(chosen, o, f"planned again: its block lies at {xy_text(o)}")
        for o in self.identity.unplanned():
            self.identity.lost_was(o)
            self._plan_seen(chosen, o, f"a {o.class_name} not seen before, at {xy_text(o)}")

    def _plan_seen(self, chosen: dict, o: BlockObservation, why: str) -> None:
        """A new target for the block ``o`` seen after the last target, assigned ``o``."""
        p = self.c.book.append(o.class_name)
        chosen[p.slot] = o
        self.c.log("PLAN", p.label, why)

    def go_home(self) -> None:
        """Back to the home configuration (after the task; not part of its time)."""
        self.c.log("HOME")
        try:
            self.c.motion.home(self.c.q_home)
        except MotionError as exc:
            self.c.log("HOME", "", f"not reached: {exc}")


def _with_those_above(book: TargetBook, retry: list) -> list:
    """``retry`` and the targets of ``book`` that failed because a block below them failed,
    if ``retry`` holds any target (none otherwise)."""
    if not retry:
        return []
    return retry + [p for p in book if p.status == "failed" and p.reason == BELOW_FAILED]
