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


@pytest.mark.parametrize(
    "budget, used, y, carried",
    [(1, 0, 0.186, True), (1, 1, 0.186, False), (0, 0, 0.186, False), (1, 0, 0.45, False)],
)
def test_an_upright_block_out_of_reach_by_the_box_is_carried_within_its_budget(
    budget, used, y, carried
):
    """An upright block by the box (y 0.186; the box's far side is at 0.155) whose every
    vertical grasp is out of reach goes to RELOCATE (a tilted grasp carries it away) at most
    ``recovery.box_carries`` times; past the budget, or away from the box (y 0.45), the
    refusal is the pick's skill failure."""
    from qpcastle.supervisor.skills import Unreachable

    m, r = _machine(box_carries=budget)
    r.o = BlockObservation(
        "X1-Y1-Z2", "upright", pin.SE3(np.eye(3), np.array([0.2, y, 0.866])), 0.9, 0.9, 0.9, 1, 400
    )
    r.p.box_carries = used

    class Skills:  # every vertical grasp refused before the arm moves
        def pick_plan(self, o, strict=True, across=None, axes=()):
            raise Unreachable("no reachable grasp pose")

        def pick(self, o, strict=True, across=None, plan=None):
            raise Unreachable("no reachable grasp pose")

    m.c.skills = Skills()
    if carried:
        assert m.pick(r) is Outcome.UNREACHABLE
        assert next_state(State.PICK, Outcome.UNREACHABLE) is State.RELOCATE
        assert r.p.box_carries == used + 1
    else:
        with pytest.raises(Unreachable):
            m.pick(r)
        assert r.p.box_carries == used
    assert r.p.attempts == 1 and r.p.held == 0


@pytest.mark.parametrize("z, checked_at", [(0.866, 2), (0.866 + 0.0375, None)])
def test_a_block_placed_off_twice_on_the_table_has_its_class_checked(z, checked_at):
    """A1-A3: a block on the table measured 3 mm and 9 deg off its target is re-picked
    from there; the ``recovery.doubt_after_off``-th time (2) its class is checked first, and
    a block that is another class is dropped as misidentified (then re-planned as what it
    is).  A block on other blocks is not checked (its crop would hold the blocks below)."""
    from qpcastle.supervisor.acceptance import Acceptance
    from qpcastle.supervisor.verify import Measurement

    m, r = _machine()
    t = Target(0, "X1-Y2-Z2", pin.SE3(np.eye(3), np.array([0.8, 0.62, z])), (), "X1-Y2-Z2#0")
    r.p.target = t
    m.c.book.entries[0] = r.p
    off = pin.SE3(pin.utils.rotate("z", np.deg2rad(9.0)), t.T_world_block.translation + 0.003)

    class Camera(Acceptance):
        def measure_target(self, t, frames=5):
            return Measurement(off, "upright", 3.0, 9.0, 0.9, 400, 0.5, t.class_name, 1.0)

    other = BlockObservation("X1-Y2-Z2-CHAMFER", "tilted_0", off, 0.9, 0.9, 0.9, 1, 400)
    checks = []

    class Identity:
        def dropped_as_other(self, p, o):
            checks.append(o)
            p.end("dropped", "misidentified: a X1-Y2-Z2-CHAMFER (re-planned)")
            return other

    m.acceptance, m.identity = Camera(m.c, m.eyes), Identity()
    outcomes = [m.verify(r) for _ in range(3)]
    if checked_at is None:
        assert outcomes == [Outcome.OFF_TARGET] * 3 and not checks
    else:
        assert outcomes[: checked_at - 1] == [Outcome.OFF_TARGET] * (checked_at - 1)
        assert outcomes[checked_at - 1] is Outcome.MISIDENTIFIED and r.other is other
        assert len(checks) == 1 and next_state(State.VERIFY, Outcome.MISIDENTIFIED) is State.DROPPED


@pytest.mark.parametrize("turned, checked", [(1, False), (2, True), (3, False)])
def test_a_block_that_falls_back_onto_its_face_has_its_class_checked_once(turned, checked):
    """A1-A3: a lying block turned ``recovery.tip_after_turns`` (2) times from the face it
    lies on again (each turn put it back there: a turn planned from its class does not do
    what it should) has its class checked once before the next turn; a block that is another
    class is dropped as misidentified (TURN -misidentified-> DROPPED)."""
    m, r = _machine()
    r.p.turns_from[r.o.face] = turned
    other = BlockObservation("X1-Y3-Z2", "side_x+", r.o.T_world_block, 0.9, 0.9, 0.9, 1, 400)
    checks, turns = [], []

    class Identity:
        def dropped_as_other(self, p, o):
            checks.append(o)
            return other

    class Turning:
        def turn(self, p, o):
            turns.append(o)
            return o

    m.identity, m.turning = Identity(), Turning()
    got = m.turn(r)
    assert len(checks) == (1 if checked else 0)
    if checked:
        assert got is Outcome.MISIDENTIFIED and r.other is other and not turns
        assert next_state(State.TURN, Outcome.MISIDENTIFIED) is State.DROPPED
    else:
        assert got is Outcome.LOCATED and len(turns) == 1


@pytest.mark.parametrize("off_mm, done", [(1.0, True), (12.0, False)])
def test_a_reopened_target_whose_block_measures_in_place_is_done_again(off_mm, done):
    """The final check reopened a target whose block it could not see (a thin block under
    two others); measured at its target once more, what stood on it cleared: 1 mm off, it is
    accepted there and done (no search of the table); 12 mm off, it is looked for as usual.
    It is measured so once per reopening."""
    from qpcastle.supervisor.acceptance import Acceptance
    from qpcastle.supervisor.verify import Measurement

    m, r = _machine()
    t = Target(0, "X1-Y4-Z1", pin.SE3(np.eye(3), np.array([0.78, 0.54, 0.866])), (), "X1-Y4-Z1#0")
    r.p.target = t
    m.c.book.entries[0] = r.p
    r.p.rebuilds = 1
    at = pin.SE3(np.eye(3), t.T_world_block.translation + [off_mm * 1e-3, 0.0, 0.0])
    calls = []

    class Camera(Acceptance):
        def measure_target(self, t, frames=5):
            calls.append(t)
            return Measurement(at, "upright", off_mm, 0.5, 0.95, 400, 0.5, t.class_name, 1.0)

    m.acceptance = Camera(m.c, m.eyes)
    assert m.in_place(r.p) is done
    assert r.p.looked_in_place and len(calls) == 1
    assert (r.p.status == "done") is done
    assert next_state(State.FIND, Outcome.IN_PLACE) is State.DONE


def test_a_leaning_block_no_grasp_reaches_nor_slide_moves_fails_instead_of_cycling():
    """A leaning block whose put-down grasp is out of reach and which cannot be slid (the
    slide refused: ``stays``) has no way left to be laid down: its target fails at once
    (it went back to the put-down, which was refused again, forever)."""
    from qpcastle.perception.types import LEANING

    m, r = _machine()
    R = pin.utils.rotate("x", 0.4)
    r.o = r.last = BlockObservation(
        "X1-Y2-Z2", LEANING, pin.SE3(R, np.array([0.6, 0.6, 0.88])), 0.9, 0.9, 0.9, 1, 400
    )
    assert m.assess(r) is Outcome.LEANING
    r.p.stays = True
    assert m.assess(r) is Outcome.OUT_OF_TURNS
    assert r.p.status == "failed" and "no grasp reaches it" in r.p.reason


def test_decisions_that_cycle_with_the_arms_clock_standing_still_fail_the_target():
    """Whatever the handlers decide, a run of more than MAX_IDLE_TRANSITIONS transitions in
    which the arm's clock does not move (the handlers here: relocate, out of reach, slide
    refused, assess, relocate again, and nothing ever moves) ends the target, failed, naming
    the cycle."""
    from qpcastle.supervisor.target_run import MAX_IDLE_TRANSITIONS

    m, r = _machine()
    m.handlers = {
        State.ASSESS: lambda r: Outcome.NEEDS_RELOCATION,
        State.RELOCATE: lambda r: Outcome.UNREACHABLE,
        State.SLIDE: lambda r: Outcome.REFUSED,
    }
    run = m.run(r.p, r.o, r.o)
    assert r.p.status == "failed" and "no progress" in r.p.reason
    assert "RELOCATE" in r.p.reason and "SLIDE" in r.p.reason
    assert len(run.path) == MAX_IDLE_TRANSITIONS + 1


def test_a_castles_blocks_are_relocated_anywhere_but_near_its_designs_footprints():
    """The final stand's rectangle (A1-A3) is kept clear of relocated blocks; a castle keeps
    clear its own design's footprints grown by ``design_clearance`` instead, so a block is put
    down in the stand's corner the design does not use (here: a column at x = 0.62 m)."""
    from qpcastle.supervisor.config import DesignBlock
    from qpcastle.supervisor.looking import Observer
    from qpcastle.supervisor.moving import Mover

    column = (DesignBlock.model_validate({"class": "X2-Y2-Z2", "x": 0.62, "y": 0.62, "z": 0.0}),)
    task = TaskConfig(kind="castle", design=column)
    settings = SupervisorSettings()
    ctx = Context.offline(task, settings)
    z0 = ctx.workcell.table.top_z
    t = Target(0, "X2-Y2-Z2", pin.SE3(np.eye(3), np.array([0.62, 0.62, z0])), (), "column")
    ctx.book = TargetBook(task, [t], True, ctx.workcell)
    mover = Mover(ctx, Observer(ctx))
    ((x0, y0, x1, y1),) = mover.keep_clear()
    m = settings.design_clearance
    assert (x0, y0, x1, y1) == pytest.approx((0.5885 - m, 0.5885 - m, 0.6515 + m, 0.6515 + m))
    o = BlockObservation(
        "X1-Y2-Z2", "upright", pin.SE3(np.eye(3), np.array([0.3, 0.5, z0])), 0.9, 0.9, 0.9, 1, 400
    )
    spots = mover.spot(o, count=200, near=np.array([0.9, 0.7]))
    stand_x0, stand_y0, _, _ = settings.keep_clear[0]
    in_stand = [s for s in spots if s[0] > stand_x0 and s[1] > stand_y0]
    assert in_stand and not any(x0 < s[0] < x1 and y0 < s[1] < y1 for s in in_stand)


def test_on_a_crowded_table_a_block_is_relocated_with_the_crowded_clearance():
    """A table covered with X2-Y2-Z2 blocks 130 mm apart on a square grid (67 mm between
    their 63 mm footprints): an X1-Y1-Z2 (31 mm) keeps at most 18 mm from two of them along
    a row, 25.5 mm from four in a cell's middle.  No spot keeps ``spot_clearance`` (40 mm)
    from every footprint; the nearest that keeps ``crowded_clearance`` (20 mm) is taken,
    near a cell's middle; with no such fallback there is none."""
    from qpcastle.supervisor.looking import Observer
    from qpcastle.supervisor.moving import Mover

    settings = SupervisorSettings()
    ctx = Context.offline(TaskConfig(kind="single"), settings)
    table = ctx.workcell.table
    z0 = table.top_z
    xs = np.arange(table.min_xy[0], table.max_xy[0] + 0.13, 0.13)
    ys = np.arange(table.min_xy[1], table.max_xy[1] + 0.13, 0.13)

    def seen(cls, x, y):
        T = pin.SE3(np.eye(3), np.array([x, y, z0]))
        return BlockObservation(cls, "upright", T, 0.9, 0.9, 0.9, 1, 400)

    grid = [seen("X2-Y2-Z2", x, y) for x in xs for y in ys]
    o = seen("X1-Y1-Z2", 0.45, 0.45)
    ctx.world.observations = grid + [o]
    spot = Mover(ctx, Observer(ctx)).spot(o)
    assert spot is not None
    d = np.abs(np.array([g.T_world_block.translation[:2] for g in grid]) - spot)
    gaps_mm = 1e3 * np.linalg.norm(np.maximum(d - (0.0155 + 0.0315), 0.0), axis=1)
    assert 1e3 * settings.crowded_clearance - 0.1 <= gaps_mm.min() < 1e3 * settings.spot_clearance
    assert (gaps_mm < 1e3 * settings.spot_clearance).sum() >= 3  # near a cell's middle
    strict = settings.model_copy(update={"crowded_clearance": settings.spot_clearance})
    ctx.s = strict
    assert Mover(ctx, Observer(ctx)).spot(o) is None


def test_a_pick_whose_move_was_stopped_is_planned_across_that_grasp_next_time():
    """A design target held by a grip along world x; the pick's move along that grip is
    halted by the protective stop (it met something on its way): the next pick plan asks for
    grasps across that closing axis first and no longer insists on the target's grip (the
    same grasp would meet the same thing)."""
    from types import SimpleNamespace

    from qpcastle.supervisor.motion import ProtectiveStop

    m, r = _machine()
    r.o = BlockObservation(
        "X1-Y2-Z2", "upright", pin.SE3(np.eye(3), np.array([0.4, 0.5, 0.866])), 0.9, 0.9, 0.9,
        1, 400,
    )  # fmt: skip
    r.p.target = Target(0, "X1-Y2-Z2", pin.SE3.Identity(), (), "t", grip_yaws=(0.0,))
    asked = []
    along_x = SimpleNamespace(poses=[pin.SE3.Identity()], crowded=False)

    class Skills:
        def pick_plan(self, o, strict=True, across=None, axes=()):
            asked.append((None if across is None else tuple(across), axes))
            return along_x

        def pick(self, o, strict=True, across=None, plan=None):
            raise ProtectiveStop("protective stop in a transfer move: the tcp held back 1.6 mm")

    m.c.skills = Skills()
    m.mover.push_apart = lambda p, o, plan: None
    for _ in range(2):
        with pytest.raises(ProtectiveStop):
            m.pick(r)
    assert asked == [(None, (0,)), ((1.0, 0.0, 0.0), ())]


def test_a_target_with_no_room_to_move_its_block_fails_at_once_and_is_run_again_once_room_is_made():
    """A castle target whose block must be moved first (a lying block in the inner zone) and
    finds no free spot fails at once (not five times over on the same table), and records
    how many targets were done then; the final check's rounds run it again, with the target
    that stood on it, only once more targets are done (their blocks left the table)."""
    from types import SimpleNamespace

    from qpcastle.supervisor.config import DesignBlock
    from qpcastle.supervisor.machine import Supervisor
    from qpcastle.supervisor.progress import BELOW_FAILED, NO_ROOM
    from qpcastle.supervisor.skills import SkillError

    m, r = _machine()
    design = tuple(
        DesignBlock.model_validate({"class": "X1-Y2-Z2", "x": 0.7, "y": 0.6 + 0.1 * i, "z": z})
        for i, z in ((0, 0.0), (0, 0.0375), (1, 0.0))
    )
    task = TaskConfig(kind="castle", design=design)
    z0 = m.c.workcell.table.top_z
    targets = [
        Target(i, "X1-Y2-Z2", pin.SE3(np.eye(3), np.array([b.x, b.y, z0 + b.z])), s, f"t{i}")
        for i, (b, s) in enumerate(zip(design, ((), (0,), ()), strict=True))
    ]
    m.c.book = TargetBook(task, targets, True, m.c.workcell)
    low, top, other = m.c.book
    r.p = low

    def no_room(p, o):
        raise SkillError(NO_ROOM)

    m.turning = SimpleNamespace(relocate=no_room)
    assert m.relocate(r) is Outcome.NO_ROOM
    assert next_state(State.RELOCATE, Outcome.NO_ROOM) is State.FAILED
    assert low.status == "failed" and low.roomless and low.done_at_failure == 0
    top.end("failed", BELOW_FAILED)
    sup = SimpleNamespace(c=m.c)
    assert Supervisor._room_made(sup) == []  # nothing built since: the same table
    other.end("done")
    assert Supervisor._room_made(sup) == [low, top]
