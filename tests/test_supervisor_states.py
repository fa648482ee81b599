"""The per-target state machine as data: every state reachable, every state able to end, each
handler's outcomes in the table, and the recovery budgets respected by the handlers."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.perception.types import BlockObservation
from qpcastle.supervisor.config import RecoverySettings, SupervisorSettings, TaskConfig
from qpcastle.supervisor.context import Context
from qpcastle.supervisor.planner import Target
from qpcastle.supervisor.progress import TargetBook
from qpcastle.supervisor.states import (
    END_STATES,
    SKILL_STATES,
    START,
    TRANSITIONS,
    Outcome,
    State,
    mermaid,
    next_state,
    reachable_from,
)
from qpcastle.supervisor.target_run import TargetMachine, TargetRun


def test_every_state_is_reachable_from_the_start_states():
    reached = reachable_from(START) | reachable_from(State.FIND)
    assert reached == set(State)


@pytest.mark.parametrize("state", list(State))
def test_every_state_can_reach_an_end(state):
    assert reachable_from(state) & END_STATES


def test_end_states_have_no_way_out_and_others_have_one():
    sources = {s for (s, _) in TRANSITIONS}
    assert not sources & END_STATES
    assert sources | END_STATES == set(State)


def test_a_failed_skill_always_leads_to_recovery():
    assert SKILL_STATES == {
        State.RELOCATE,
        State.SLIDE,
        State.CONFIRM_LYING,
        State.TURN,
        State.CONFIRM,
        State.PICK,
        State.PLACE,
    }
    for s in SKILL_STATES:
        assert next_state(s, Outcome.SKILL_FAILED) is State.RECOVER


def test_an_outcome_a_state_does_not_have_is_an_error():
    with pytest.raises(KeyError, match="no transition from DONE"):
        next_state(State.DONE, Outcome.LOCATED)


def test_the_graph_has_one_arrow_per_transition():
    text = mermaid()
    assert text.startswith("stateDiagram-v2")
    arrows = [line for line in text.splitlines() if "-->" in line and "[*]" not in line]
    assert len(arrows) == len(TRANSITIONS)
    assert "    VERIFY --> DONE: accepted" in text


def test_the_graph_command_writes_the_same_table(tmp_path):
    from qpcastle.cli import main

    out = tmp_path / "graph.md"
    assert main(["graph", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("```mermaid\n") and mermaid() in text


# -- the handlers' budgets, on a belief without a cell -------------------------------------


def _lying(fitness: float = 0.95) -> BlockObservation:
    R = pin.utils.rotate("x", np.pi / 2)  # on a side
    return BlockObservation(
        "X1-Y2-Z2", "side_y-", pin.SE3(R, np.array([0.25, 0.6, 0.88])), 0.9, fitness, 0.9, 1, 400
    )


def _machine(**recovery) -> tuple[TargetMachine, TargetRun]:
    task = TaskConfig(kind="towers")
    t = Target(0, "X1-Y2-Z2", pin.SE3.Identity(), (), "X1-Y2-Z2#0")
    settings = SupervisorSettings(recovery=RecoverySettings(**recovery))
    ctx = Context.offline(task, settings)
    ctx.book = TargetBook(task, [t], False, ctx.workcell)
    from qpcastle.supervisor.looking import Observer
    from qpcastle.supervisor.moving import Mover

    eyes = Observer(ctx)
    machine = TargetMachine(ctx, eyes, None, Mover(ctx, eyes), None, None, None)
    o = _lying()
    return machine, TargetRun(ctx.book[0], o, o)


@pytest.mark.parametrize("attempts, failures, out", [(4, 0, None), (5, 0, "a"), (0, 5, "a")])
def test_assess_fails_a_target_out_of_attempts(attempts, failures, out):
    m, r = _machine()
    r.p.attempts, r.p.failures = attempts, failures
    got = m.assess(r)
    if out is None:
        assert got is not Outcome.OUT_OF_ATTEMPTS
    else:
        assert got is Outcome.OUT_OF_ATTEMPTS and r.p.status == "failed"


@pytest.mark.parametrize("turns, expected", [(5, Outcome.LYING), (6, Outcome.OUT_OF_TURNS)])
def test_assess_turns_a_lying_block_within_its_turn_budget(turns, expected):
    m, r = _machine()
    r.p.turns = turns
    assert m.assess(r) is expected


@pytest.mark.parametrize(
    "fitness, confirmed, expected",
    [
        (0.85, False, Outcome.LYING_UNSURE),
        (0.85, True, Outcome.LYING),
        (0.95, False, Outcome.LYING),
    ],
)
def test_a_weakly_read_lying_block_is_checked_once_before_its_first_turn(
    fitness, confirmed, expected
):
    m, r = _machine()
    r.o = r.last = _lying(fitness)
    r.p.confirmed_lying = confirmed
    assert m.assess(r) is expected


@pytest.mark.parametrize("slides, used, pushed", [(1, 0, True), (1, 1, False), (0, 0, False)])
def test_the_slide_off_the_box_respects_its_budget(slides, used, pushed):
    """A block by the box (y 0.20: the box's far side is at 0.15) whose relocation grasp is
    out of reach is slid at most ``recovery.slides`` times; past the budget the slide state
    refuses and the block is turned where it lies."""
    m, r = _machine(slides=slides)
    R = pin.utils.rotate("x", np.pi / 2)
    r.o = BlockObservation(
        "X1-Y2-Z2", "side_y-", pin.SE3(R, np.array([0.5, 0.2, 0.88])), 0.9, 0.9, 0.9, 1, 400
    )
    r.p.slides = used
    assert m.mover.near_box(r.o)
    tried = []

    class Skills:  # the slide's plan refuses: no motion needed to count the tries
        def slide_plan(self, o):
            tried.append(o)
            from qpcastle.supervisor.skills import SkillError

            raise SkillError("out of reach")

    m.c.skills = Skills()
    r.error = RuntimeError("no reachable grasp")
    assert m.slide(r) is Outcome.REFUSED
    assert r.p.stays
    assert len(tried) == (1 if pushed else 0)
    assert r.p.slides == used + (1 if pushed else 0)


def test_the_supervisor_page_shows_the_table_it_runs():
    from pathlib import Path

    page = (Path(__file__).parents[1] / "docs" / "supervisor.md").read_text()
    assert "```mermaid\n" + mermaid() + "```\n" in page
