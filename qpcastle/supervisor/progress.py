"""The task's targets and how far each has come.

:class:`TargetProgress` is the control state of one target: its status, the skills' counts
(grasp attempts, turns, relocations) and the recovery policies' use of their budgets (see
:class:`~qpcastle.supervisor.config.RecoverySettings`).  The report's
:class:`~qpcastle.supervisor.report.BlockOutcome` is derived from it at the end
(:meth:`TargetProgress.outcome`), never used to steer.  :class:`TargetBook` holds the targets
of a run in order; re-planning (a misidentified block, a block seen late) edits it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES
from ..model.workcell import Workcell
from ..perception.types import BlockObservation
from .config import TaskConfig
from .planner import Target, task_targets
from .report import BlockOutcome

__all__ = ["NOT_SEEN", "NO_ROOM", "BELOW_FAILED", "STOPPED", "TargetBook", "TargetProgress"]

NOT_SEEN = "no block of this class seen"  # a target's failure: its block was lost
NO_ROOM = "no free spot to relocate to"  # its block must be moved first, and the table is full
BELOW_FAILED = "a block below it failed"
STOPPED = "the run stopped"
FINAL = (BELOW_FAILED, STOPPED)  # failures not tried again after the last target
_ENDED = ("done", "failed", "dropped")


@dataclass
class TargetProgress:
    """One target's control state.

    status: ``pending``, ``done``, ``failed`` or ``dropped`` (not this block after all);
    reason: why it failed or was dropped.  attempts: grasp-and-place tries; failures: tries
    that failed (a skill error or a placement off target); held: grasps whose width check
    passed; turns: re-orientation turns and tip pushes; relocations: relocation grasps tried,
    relocated: one of them carried the block.  The recovery policies' bookkeeping: moves for
    room or off an edge, moves for reach, whether it must be turned where it lies, slides off
    the box, pushes away from a block too near it, carries away from the box by a tilted
    grasp, placements measured off target, tip pushes, its class checked upright and lying,
    searched for, turns started from each face and the faces after whose turns its class was
    checked, turns the arm refused midway (axis, direction, block xy), and the last readings
    of a placement off in yaw only (rotation) or tilt only (deg).  looked_in_place: a
    reopened target's block was measured at its target once before it is looked for
    elsewhere.  rebuilds: times the final check of the build reopened it (:meth:`reopen`).
    done_at_failure: the targets done when it failed for want of room (:data:`NO_ROOM`).
    """

    target: Target
    status: str = "pending"
    reason: str = ""
    attempts: int = 0
    failures: int = 0
    held: int = 0
    turns: int = 0
    relocations: int = 0
    relocated: bool = False
    measured_pos_err_mm: float | None = None
    measured_yaw_err_deg: float | None = None
    room_moves: int = 0
    reach_moves: int = 0
    stays: bool = False
    slides: int = 0
    pushes_apart: int = 0
    box_carries: int = 0
    off_target: int = 0
    doubted: set = field(default_factory=set)
    pushes: int = 0
    confirmed: bool = False
    confirmed_lying: bool = False
    searched: bool = False
    turns_from: Counter = field(default_factory=Counter)
    refused: list[tuple[int, float, np.ndarray]] = field(default_factory=list)
    yaw_read: np.ndarray | None = None
    tilt_read: float | None = None
    rebuilds: int = 0
    looked_in_place: bool = False
    done_at_failure: int = 0

    @property
    def slot(self) -> int:
        return self.target.slot

    @property
    def label(self) -> str:
        return self.target.label

    @property
    def carried(self) -> bool:
        """Whether its block was picked or relocated (held within its width and carried): a
        grasp whose width check failed held something else, or nothing."""
        return bool(self.held or self.relocated)

    @property
    def touched(self) -> bool:
        """Whether the arm acted on its block at all (a grasp tried, for a relocation too,
        carried or turned)."""
        return self.carried or bool(self.attempts or self.turns or self.relocations)

    @property
    def ended(self) -> bool:
        return self.status in _ENDED

    def end(self, status: str, reason: str = "") -> None:
        self.status, self.reason = status, reason

    def reopen(self) -> None:
        """A done target to place again (the final check found its block missing or off), or
        a failed one to run again (its block was lost and is seen again):
        pending, with fresh budgets for its skills and policies; its class stays confirmed,
        and the counts of the report start again."""
        fresh = TargetProgress(self.target)
        keep = {"target", "confirmed", "confirmed_lying", "rebuilds"}
        for name in self.__dataclass_fields__:
            if name not in keep:
                setattr(self, name, getattr(fresh, name))
        self.rebuilds += 1

    @property
    def lost(self) -> bool:
        """Failed because its block was not found."""
        return self.status == "failed" and self.reason == NOT_SEEN

    @property
    def roomless(self) -> bool:
        """Failed because its block had to be moved first and no spot on the table was free
        (:data:`NO_ROOM`): the blocks built since may have made room."""
        return self.status == "failed" and self.reason == NO_ROOM

    @property
    def unproven(self) -> bool:
        """Lost with nothing to show its block existed: never held within its width, never
        turned (its "block" may have been part of another one)."""
        return self.lost and not self.carried and not self.turns

    def outcome(self) -> BlockOutcome:
        """The report's record of this target."""
        t = self.target
        return BlockOutcome(
            t.slot,
            t.label,
            t.class_name,
            self.status,
            self.attempts,
            self.held,
            self.turns,
            self.relocations,
            self.relocated,
            self.reason,
            self.measured_pos_err_mm,
            self.measured_yaw_err_deg,
            self.rebuilds,
        )


class TargetBook:
    """The run's targets in order, with their progress.

    Args:
        task: the task (its kind and, for A1-A3, the classes' places);
        targets: the initial targets; design: whether they come from a castle design (else
            from what the first perception saw); workcell: the cell (for new places).
    """

    def __init__(self, task: TaskConfig, targets: list[Target], design: bool, workcell: Workcell):
        self.task = task
        self.design = design
        self.workcell = workcell
        self.entries = [TargetProgress(t) for t in targets]
        self._design_classes = {t.class_name for t in targets}

    def __iter__(self):
        return iter(self.entries)

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, i: int) -> TargetProgress:
        return self.entries[i]

    @property
    def targets(self) -> list[Target]:
        return [p.target for p in self.entries]

    def of(self, slot: int) -> TargetProgress:
        return self.entries[slot]

    # -- what the task has -----------------------------------------------------------------
    def possible(self, name: str) -> bool:
        """Whether a block of class ``name`` may be one the task uses: A1-A3, a class with a
        place on the final stand; a castle, any class (the table may hold other blocks)."""
        return self.design or name in self.task.places

    def foreign(self, name: str) -> bool:
        """Whether class ``name`` has no target in a castle design: a block seen as it is
        either another block or a design block misread."""
        return self.design and name not in self._design_classes

    def open_of(self, name: str) -> list[TargetProgress]:
        """The targets of class ``name`` neither done nor dropped."""
        return [
            p
            for p in self.entries
            if p.target.class_name == name and p.status not in ("done", "dropped")
        ]

    def surplus(self, name: str, observations: list[BlockObservation]) -> bool:
        """Whether more blocks are seen as class ``name`` than there are targets for it not
        done: one of them is likely a block of another class misread.  A1-A3 targets come
        from what the first perception saw, so there a class counts as surplus only while one
        of its targets is open; once they are all done, a block seen as it is more likely one
        the first perception took for another class."""
        open_ = self.open_of(name)
        if not self.design and not open_:
            return False
        return sum(o.class_name == name for o in observations) > len(open_)

    def wanted(self, p: TargetProgress) -> set[str]:
        """Classes of the targets other than ``p`` that are still pending."""
        return {x.target.class_name for x in self.entries if x is not p and not x.ended}

    def done_count(self) -> int:
        """How many targets are done."""
        return sum(p.status == "done" for p in self.entries)

    def lost(self) -> list[TargetProgress]:
        """The targets that failed because their block was not found."""
        return [p for p in self.entries if p.lost]

    def carries(self, t: Target) -> bool:
        """Whether another target stands on ``t``."""
        return any(t.slot in x.supports for x in self.targets)

    def partners(self, t: Target) -> tuple[int, ...]:
        """The slots of the blocks that will stand under a bridge with ``t``: for each target
        on two supports or more, every block below it (its supports, theirs, and so on); the
        others of each such set ``t`` is in.  Their positions relative to each other decide
        whether the bridge's cells take all their studs."""
        below = {x.slot: x.supports for x in self.targets}

        def under(slot: int) -> set[int]:
            return set().union(*({s} | under(s) for s in below[slot]))

        groups = [under(x.slot) for x in self.targets if len(x.supports) >= 2]
        partners = set().union(*(g for g in groups if t.slot in g))
        return tuple(sorted(partners - {t.slot}))

    # -- re-planning -----------------------------------------------------------------------
    def lower_above(self, gone: Target) -> None:
        """The pending targets of ``gone``'s class above it move down one, standing on what it
        stood on (towers: its place stays empty)."""
        step = np.array([0.0, 0.0, BLOCK_CLASSES[gone.class_name].size[2]])
        for p in self.entries:
            x = p.target
            if x.class_name != gone.class_name or x.slot <= gone.slot or p.status != "pending":
                continue
            T = x.T_world_block
            sup = tuple(v for s in x.supports for v in (gone.supports if s == gone.slot else (s,)))
            p.target = Target(
                x.slot, x.class_name, pin.SE3(T.rotation, T.translation - step), sup, x.label
            )

    def append(self, name: str) -> TargetProgress:
        """A new A1-A3 target for a block of class ``name``: its class's place (towers: on
        top of its class's tower)."""
        same = [
            p.target for p in self.entries if p.target.class_name == name and p.status != "dropped"
        ]
        k = len(same)
        T = task_targets(self.task, [name] * (k + 1), self.workcell)[-1].T_world_block
        below = (same[-1].slot,) if same and self.task.kind == "towers" else ()
        p = TargetProgress(Target(len(self.entries), name, T, below, f"{name}#{k}"))
        self.entries.append(p)
        return p

    def replan(self, dropped: Target, name: str) -> TargetProgress:
        """After ``dropped`` was found to be a block of class ``name``: the pending targets of
        the dropped class above it move down one, and a new target for ``name`` is appended
        (on top of its tower)."""
        self.lower_above(dropped)
        return self.append(name)
