"""The per-target state machine as data: states, outcomes and the transition table.

One target (one block to bring to its place) runs through these states; each state has a
small handler (:mod:`qpcastle.supervisor.target_run`) that acts, then returns an
:class:`Outcome`; the next state is ``TRANSITIONS[(state, outcome)]``.  Nothing else decides
where the run goes, so the table below is the whole control flow of a target, and
``python -m qpcastle graph`` draws it from the same table.

A :class:`~qpcastle.supervisor.skills.SkillError` or
:class:`~qpcastle.supervisor.motion.MotionError` raised while a state of :data:`SKILL_STATES`
runs is that state's :attr:`Outcome.SKILL_FAILED` (a grasp that met nothing, a move the arm
refused or stopped): the arm lets go and looks again (RECOVER).  What spans targets (the
order, re-planning a misidentified block, the look after the last target) is a plain loop
above this machine (:class:`~qpcastle.supervisor.machine.Supervisor`).
"""

from __future__ import annotations

from collections import deque
from enum import StrEnum

__all__ = [
    "END_STATES",
    "SKILL_STATES",
    "START",
    "TRANSITIONS",
    "Outcome",
    "State",
    "mermaid",
    "next_state",
    "reachable_from",
]


class State(StrEnum):
    """Where a target is."""

    FIND = "FIND"  # go home, look at the table, find the block (re-identify, search)
    ASSESS = "ASSESS"  # budgets, then what the block needs next (from its posture and place)
    RELOCATE = "RELOCATE"  # carry a lying block out of the vertical-only zone or off the box
    SLIDE = "SLIDE"  # push a block by the box, out of every grasp, away from it
    CONFIRM_LYING = "CONFIRM_LYING"  # a weakly read lying block's class, before its turn
    TURN = "TURN"  # one re-orientation toward upright (turn, tip push, move where it turns)
    CONFIRM = "CONFIRM"  # an upright block's class, before its first pick
    PICK = "PICK"
    PLACE = "PLACE"
    VERIFY = "VERIFY"  # the camera measures the placed block at its target
    LOOK = "LOOK"  # look at the table for the block (it was not at its target)
    RECOVER = "RECOVER"  # after a failed skill: let go, step back, look again
    DONE = "DONE"
    FAILED = "FAILED"
    DROPPED = "DROPPED"  # not this target's block after all (re-planned) or no such block


class Outcome(StrEnum):
    """What a state's handler reports."""

    LOCATED = "located"  # the block is known where it is now
    IN_PLACE = "in place"  # a reopened target's block measured at its target after all
    NOT_LOCATED = "not located"  # no current observation of the block
    NEEDS_RELOCATION = "needs relocation"
    LEANING = "leaning"  # resting on no face: laid down on the table first
    LYING = "lying"
    LYING_UNSURE = "lying, read weakly"
    UPRIGHT = "upright"
    UPRIGHT_UNCHECKED = "upright, class unchecked"
    OUT_OF_ATTEMPTS = "out of attempts"
    OUT_OF_TURNS = "out of turns"
    UNREACHABLE = "grasp unreachable"
    NO_ROOM = "no room"  # its block must be moved first, and no spot on the table is free
    REFUSED = "refused"  # a recovery that does not apply (the slide): go on without it
    CONFIRMED = "class confirmed"
    MISIDENTIFIED = "misidentified"
    FALSE_DETECTION = "false detection"
    LOST = "lost"
    HOME_FAILED = "cannot go home"
    HELD = "held"
    PLACED = "placed"
    ACCEPTED = "accepted"
    OFF_TARGET = "off target"  # measured near its target but off: re-picked from there
    NOT_AT_TARGET = "not at target"
    LET_GO_AT_TARGET = "let go at its target"  # a failed place's block measured there
    SKILL_FAILED = "skill failed"


S, O = State, Outcome  # noqa: E741 - short names keep the table readable

#: (state, outcome) -> next state: the whole control flow of one target.
TRANSITIONS: dict[tuple[State, Outcome], State] = {
    (S.FIND, O.LOCATED): S.ASSESS,
    (S.FIND, O.IN_PLACE): S.DONE,
    (S.FIND, O.MISIDENTIFIED): S.DROPPED,
    (S.FIND, O.FALSE_DETECTION): S.DROPPED,
    (S.FIND, O.LOST): S.FAILED,
    (S.FIND, O.HOME_FAILED): S.FAILED,
    (S.ASSESS, O.OUT_OF_ATTEMPTS): S.FAILED,
    (S.ASSESS, O.NEEDS_RELOCATION): S.RELOCATE,
    (S.ASSESS, O.LEANING): S.RELOCATE,
    (S.ASSESS, O.OUT_OF_TURNS): S.FAILED,
    (S.ASSESS, O.LYING_UNSURE): S.CONFIRM_LYING,
    (S.ASSESS, O.LYING): S.TURN,
    (S.ASSESS, O.UPRIGHT_UNCHECKED): S.CONFIRM,
    (S.ASSESS, O.UPRIGHT): S.PICK,
    (S.RELOCATE, O.LOCATED): S.ASSESS,
    (S.RELOCATE, O.NOT_LOCATED): S.FIND,
    (S.RELOCATE, O.UNREACHABLE): S.SLIDE,
    (S.RELOCATE, O.NO_ROOM): S.FAILED,
    (S.RELOCATE, O.SKILL_FAILED): S.RECOVER,
    (S.SLIDE, O.LOCATED): S.ASSESS,
    (S.SLIDE, O.REFUSED): S.ASSESS,
    (S.SLIDE, O.SKILL_FAILED): S.RECOVER,
    (S.CONFIRM_LYING, O.CONFIRMED): S.TURN,
    (S.CONFIRM_LYING, O.MISIDENTIFIED): S.DROPPED,
    (S.CONFIRM_LYING, O.SKILL_FAILED): S.RECOVER,
    (S.TURN, O.LOCATED): S.ASSESS,
    (S.TURN, O.NOT_LOCATED): S.FIND,
    (S.TURN, O.MISIDENTIFIED): S.DROPPED,
    (S.TURN, O.SKILL_FAILED): S.RECOVER,
    (S.CONFIRM, O.CONFIRMED): S.PICK,
    (S.CONFIRM, O.MISIDENTIFIED): S.DROPPED,
    (S.CONFIRM, O.SKILL_FAILED): S.RECOVER,
    (S.PICK, O.HELD): S.PLACE,
    (S.PICK, O.LOCATED): S.ASSESS,
    (S.PICK, O.NOT_LOCATED): S.FIND,
    (S.PICK, O.UNREACHABLE): S.RELOCATE,
    (S.PICK, O.SKILL_FAILED): S.RECOVER,
    (S.PLACE, O.PLACED): S.VERIFY,
    (S.PLACE, O.SKILL_FAILED): S.RECOVER,
    (S.VERIFY, O.ACCEPTED): S.DONE,
    (S.VERIFY, O.OFF_TARGET): S.ASSESS,
    (S.VERIFY, O.MISIDENTIFIED): S.DROPPED,
    (S.VERIFY, O.NOT_AT_TARGET): S.LOOK,
    (S.LOOK, O.LOCATED): S.ASSESS,
    (S.LOOK, O.NOT_LOCATED): S.FIND,
    (S.RECOVER, O.LOCATED): S.ASSESS,
    (S.RECOVER, O.NOT_LOCATED): S.FIND,
    (S.RECOVER, O.LET_GO_AT_TARGET): S.VERIFY,
}

#: A target starts by looking for its block if it has no observation of it, else here.
START = S.ASSESS
END_STATES = frozenset({S.DONE, S.FAILED, S.DROPPED})
#: States whose skill errors are the outcome SKILL_FAILED (see the module docstring).
SKILL_STATES = frozenset(s for (s, o) in TRANSITIONS if o is O.SKILL_FAILED)


def next_state(state: State, outcome: Outcome) -> State:
    """The state after ``state`` reported ``outcome``.

    Raises:
        KeyError: the table has no such transition (a handler reported an outcome its state
            does not have: a programming error, never a run-time condition).
    """
    try:
        return TRANSITIONS[(state, outcome)]
    except KeyError:
        raise KeyError(f"no transition from {state} on '{outcome}'") from None


def reachable_from(start: State) -> set[State]:
    """Every state the table can reach from ``start`` (``start`` included)."""
    seen, todo = {start}, deque([start])
    while todo:
        s = todo.popleft()
        for (a, _), b in TRANSITIONS.items():
            if a is s and b not in seen:
                seen.add(b)
                todo.append(b)
    return seen


def mermaid() -> str:
    """The table as a Mermaid ``stateDiagram-v2`` (one arrow per transition, labelled with
    its outcome; the start states FIND and ASSESS entered from ``[*]``, the end states left
    to ``[*]``)."""
    lines = ["stateDiagram-v2", f"    [*] --> {S.FIND}: no observation", f"    [*] --> {START}"]
    for (a, o), b in TRANSITIONS.items():
        lines.append(f"    {a} --> {b}: {o}")
    for s in sorted(END_STATES):
        lines.append(f"    {s} --> [*]")
    return "\n".join(lines) + "\n"
