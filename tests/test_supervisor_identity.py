"""Which block is which after the last target (A1-A3): a target whose block was lost is that of
a block of another class seen later where it was last seen (a hold proves a block of its width
exists, not its class: towers 115); never held nor turned, also where the two blocks' extents
overlap.  The supervisor's bookkeeping alone (no simulation): on an offline
:class:`Context`, the world model's observations and where each target's block was last seen,
and the targets' progress."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.model import RobotModel
from qpcastle.perception.types import BlockObservation
from qpcastle.supervisor.acceptance import Acceptance
from qpcastle.supervisor.config import SupervisorSettings, TaskConfig
from qpcastle.supervisor.context import Context
from qpcastle.supervisor.identity import Identity
from qpcastle.supervisor.looking import Observer
from qpcastle.supervisor.moving import Mover, reach
from qpcastle.supervisor.planner import Target
from qpcastle.supervisor.progress import NOT_SEEN, TargetBook
from qpcastle.supervisor.turning import TurnPolicy, barely_stands, turn_edge
from qpcastle.supervisor.world import xy_text

WC = RobotModel().workcell
Z0 = WC.table.top_z
TOWERS = TaskConfig(kind="towers")


def _seen(name: str, face: str, x: float, y: float) -> BlockObservation:
    return BlockObservation(
        name, face, pin.SE3(np.eye(3), np.array([x, y, Z0])), 0.9, 0.9, 0.9, 1.0, 500
    )


class _Blind(Observer):
    """A camera that finds nothing where it looks (no points there)."""

    def measure(self, *a, **k):
        return None


def _context(
    last_xy, seen: list[BlockObservation], target: Target | None = None, **progress
) -> Context:
    """A towers belief after its last target: one target (X1-Y1-Z2, or ``target``) with the
    ``progress`` given (e.g. lost: status failed, its block not seen), its block last seen at
    ``last_xy``; ``seen``: the blocks the camera sees now."""
    t = target or Target(0, "X1-Y1-Z2", pin.SE3.Identity(), (), "X1-Y1-Z2#0")
    book = TargetBook(TOWERS, [t], design=False, workcell=WC)
    ctx = Context.offline(TOWERS, workcell=WC, book=book)
    ctx.world.last_seen = {0: np.array([*last_xy, Z0])}
    ctx.world.observations = list(seen)
    for k, v in progress.items():
        setattr(ctx.book[0], k, v)
    return ctx


def _lost(**kw) -> dict:
    return dict(status="failed", reason=NOT_SEEN, **kw)


def _identity(ctx: Context, eyes: Observer | None = None) -> Identity:
    return Identity(ctx, eyes if eyes is not None else _Blind(ctx))


@pytest.mark.parametrize(
    "outcome, chamfer_xy, planned, dropped",
    [
        # towers 137: its grasp closed at 45.7 mm (not 31): it held something else
        (dict(attempts=1, held=0), (0.586, 0.755), True, True),
        (dict(attempts=1, held=0), (0.580, 0.745), True, True),  # within 6 cm: still new
        (dict(attempts=0, held=0), (0.580, 0.745), True, True),
        # held within its width and carried: a block of that width exists, but a block of
        # another class where it was is that block, misidentified (towers 115: an
        # X1-Y3-Z2-FILLET taken for an X1-Y2-Z2-TWINFILLET, lost after its relocation)
        (dict(attempts=1, held=1), (0.580, 0.745), True, True),
        (dict(attempts=1, held=1), (0.586, 0.755), True, True),
        # never held, but the new block lies 0.2 m away: not where it was seen
        (dict(attempts=1, held=0), (0.572, 0.495), True, False),
    ],
)
def test_a_lost_block_never_held_was_part_of_the_block_seen_where_it_was(
    outcome, chamfer_xy, planned, dropped
):
    """Towers 137: an "upright X1-Y1-Z2" seen at (0.572, 0.695) was the end of a lying
    X1-Y2-Z2-CHAMFER centred 62 mm away, seen only after the last target."""
    chamfer = _seen("X1-Y2-Z2-CHAMFER", "side_x-", *chamfer_xy)
    ctx = _context((0.572, 0.695), [chamfer], **_lost(**outcome))
    out, ident = ctx.book[0], _identity(ctx)
    new = ident.unplanned()
    assert new == ([chamfer] if planned else [])
    for o in new:
        ident.lost_was(o)
    assert (out.status == "dropped") == dropped
    if dropped:
        assert out.reason.startswith("misidentified: a X1-Y2-Z2-CHAMFER")


def test_more_blocks_seen_as_a_class_than_its_targets_is_a_surplus():
    """Towers 133: two blocks seen as X1-Y2-Z2, one X1-Y2-Z2 target open: one of them is
    another class (it is measured as the lost block's class without its own as a rival).
    Towers 115: once the class's targets are done, a block seen as it may be one the first
    perception took for another class: not a surplus (its own class stays a rival)."""
    t = Target(0, "X1-Y2-Z2", pin.SE3.Identity(), (), "X1-Y2-Z2#0")
    ctx = _context((0.3, 0.3), [_seen("X1-Y2-Z2", "upright", 0.3, 0.3)], target=t)
    book, seen = ctx.book, ctx.world.observations
    assert book[0].status == "pending"  # the X1-Y2-Z2 target itself
    assert not book.surplus("X1-Y2-Z2", seen)
    seen.append(_seen("X1-Y2-Z2", "upright", 0.5, 0.6))
    assert book.surplus("X1-Y2-Z2", seen)
    book[0].status = "done"  # its block placed: what is seen as it now may be one
    seen.pop()
    assert not book.surplus("X1-Y2-Z2", seen)


_OUT_OF_TURNS = "still not upright after the turns"


@pytest.mark.parametrize(
    "outcome, seen_xy, found",
    [
        (dict(relocations=1, relocated=True), (0.902, 0.322), True),  # towers 143
        (dict(relocations=1, relocated=True), (0.950, 0.322), True),  # within 6 cm
        (dict(turns=1), (0.902, 0.322), True),  # turned: it existed
        (dict(relocations=1, relocated=True), (0.902, 0.400), False),  # 8 cm away
        (dict(relocations=1), (0.902, 0.322), False),  # never carried: it may not exist
        (dict(turns=5, reason=_OUT_OF_TURNS), (0.902, 0.322), True),  # towers 107
        (dict(turns=2, reason="a block below it failed"), (0.902, 0.322), False),
        # held at a pick: it went to its place (the blocks above it have failed)
        (dict(attempts=1, held=1, reason="placed 12 mm off"), (0.902, 0.322), False),
    ],
)
def test_a_failed_block_seen_again_where_it_was_put_is_tried_again(outcome, seen_xy, found):
    """Towers 143: an X1-Y2-Z2-TWINFILLET relocated to (0.902, 0.322), 1.3 m from the camera,
    was not seen in the frames after its relocation ("no block of this class seen"), and was
    seen there, upside down, after the last target.  Towers 107: an X1-Y4-Z1 ran out of turns
    on a side.  A failed target whose block never reached its place, seen again as its class
    within 6 cm of where it was last seen, is dropped ("tried again") and returned, to be
    planned once more; so is no other (and the block is then no new block to
    :meth:`Identity.unplanned`)."""
    kw = {"reason": NOT_SEEN, **outcome}
    again = _seen("X1-Y1-Z2", "upside_down", *seen_xy)
    ctx = _context((0.902, 0.322), [again], status="failed", **kw)
    out, ident = ctx.book[0], _identity(ctx)
    got = ident.found_again()
    assert got == ([again] if found else [])
    assert out.status == ("dropped" if found else "failed")
    if found:
        assert (
            out.reason
            == f"tried again after the last target, seen at {xy_text(again)}: " + (kw["reason"])
        )
        assert ident.unplanned() == []


@pytest.mark.parametrize("touch, false", [({}, True), ({"relocations": 1}, False)])
def test_a_block_a_relocation_lost_is_no_false_detection(touch, false):
    """Towers 137: a relocation's grasp lost the block (it was never carried); where it was
    seen the camera now finds nothing.  A block never touched is a false detection there; one
    the arm tried to relocate existed."""
    ctx = _context((0.572, 0.695), [], **touch)
    ident = Identity(ctx, _Blind(ctx))  # no points where it was
    last = _seen("X1-Y1-Z2", "side_x+", 0.572, 0.695)
    assert ident.false_detection(ctx.book[0], last) == false


def test_a_tower_goes_on_without_a_block_that_never_reached_it():
    """Towers 140: the bottom X1-Y3-Z2-FILLET's turns were out of reach.  The two above it
    move down one block (37.5 mm) each and stand on what it stood on (the stand), not on it."""
    from qpcastle.supervisor.planner import task_targets

    name = "X1-Y3-Z2-FILLET"
    targets = task_targets(TOWERS, [name] * 3, WC)
    assert [t.supports for t in targets] == [(), (targets[0].slot,), (targets[1].slot,)]
    book = TargetBook(TOWERS, list(targets), design=False, workcell=WC)
    book[0].status = "failed"
    z = [t.T_world_block.translation[2] for t in targets]
    book.lower_above(targets[0])
    new = book.targets
    assert new[0] is targets[0]
    assert [1e3 * (new[k].T_world_block.translation[2] - z[k - 1]) for k in (1, 2)] == (
        pytest.approx([0.0, 0.0], abs=1e-9)
    )
    assert new[1].T_world_block.translation[2] == pytest.approx(Z0)
    assert new[1].supports == () and new[2].supports == (targets[1].slot,)


class _FixedSpots(Mover):
    """Free spots: three fixed points; a carry records (x, y, yaw deg) and moves nothing."""

    SPOTS = np.array([[0.10, 0.30], [0.50, 0.70], [0.70, 0.60]])

    def __init__(self, ctx, eyes):
        super().__init__(ctx, eyes)
        self.carried: list = []

    def spot(self, o, count=None, near=None, edge=None, turned=False):
        return self.SPOTS

    def carry(self, p, o, xy, dyaw):
        self.carried.append((*xy, np.rad2deg(dyaw)))


class _ReachWhere(TurnPolicy):
    """No turn sequences; a turn in reach where ``reachable(x, y, yaw_deg)`` says."""

    def __init__(self, ctx, eyes, mover, reachable):
        super().__init__(ctx, eyes, mover)
        self.reachable = reachable

    def turn_plans(self, o, tipping=False):
        return []

    def turn_reachable(self, o):
        R = o.T_world_block.rotation
        yaw = np.rad2deg(np.arctan2(R[1, 0], R[0, 0]))
        return self.reachable(*o.T_world_block.translation[:2], yaw)


def _turn_mover(ctx: Context, reachable) -> tuple[TurnPolicy, list]:
    """A turn policy whose free spots are three fixed points and whose turn is in reach where
    ``reachable(x, y, yaw_deg)`` says; ``carried``: the relocations it made (x, y, yaw)."""

    def relocated_pose(o, xy, dyaw):
        return pin.SE3(pin.utils.rotate("z", float(dyaw)), np.r_[xy, Z0])

    ctx = dataclasses.replace(ctx, skills=SimpleNamespace(relocated_pose=relocated_pose))
    eyes = _Blind(ctx)
    mover = _FixedSpots(ctx, eyes)
    return _ReachWhere(ctx, eyes, mover, reachable), mover.carried


def test_a_block_is_relocated_where_its_turn_stays_in_reach_a_few_degrees_off():
    """Castle 134: put where its turn was just in reach, an X1-Y1-Z2 landed a few degrees off
    and the turn was out of reach.  The first spot here is in reach only at exactly 0 deg, the
    second within 10 deg: the second is chosen; with no spot like that, the first."""
    o = _seen("X1-Y1-Z2", "side_x+", 0.90, 0.20)
    ctx = _context((0.90, 0.20), [o])
    p = ctx.book[0]

    def tolerant(x, y, yaw):
        return (x < 0.2 and abs(yaw) < 0.5) or (0.4 < x < 0.6 and abs(yaw) < 10.0)

    assert ctx.r.reach_yaw_deg < 10.0  # the second spot stays in reach that far off
    turns, carried = _turn_mover(ctx, tolerant)
    turns.relocate_for_turn(p, o)
    assert carried == [pytest.approx((0.50, 0.70, 0.0))]
    turns, carried = _turn_mover(ctx, lambda x, y, yaw: x < 0.2 and abs(yaw) < 0.5)
    turns.relocate_for_turn(p, o)
    assert carried == [pytest.approx((0.10, 0.30, 0.0))]


def test_edge_margins_of_turns_and_of_relocations_for_them():
    """X1-Y3-Z2 (largest extent 95 mm): turned where it lies on a side from 57.5 mm of the
    edge (half its extent + 10 mm), from an end 82.5 mm (half + 35 mm: its centre lands on
    the table if it falls); put down on an end by a relocation, or tipped, 130 mm (whole
    extent + 35 mm: it may roll once fallen)."""
    from qpcastle.supervisor.skills import Turn

    side = _seen("X1-Y3-Z2", "side_x+", 0.5, 0.4)
    end = _seen("X1-Y3-Z2", "end_y+", 0.5, 0.4)
    plain = [[Turn(0, np.pi / 2, 0.0318, "upright")]]
    tipping = [[Turn(0, np.pi / 2, 0.0318, "unstable")]]
    ext = 2.0 * reach("X1-Y3-Z2")
    assert ext == pytest.approx(0.095, abs=0.001)
    assert turn_edge(side, plain) == pytest.approx(0.5 * ext + 0.01)
    assert turn_edge(side, plain, put=True) == pytest.approx(0.5 * ext + 0.01)
    assert turn_edge(end, plain) == pytest.approx(0.5 * ext + 0.035)
    assert turn_edge(end, plain, put=True) == pytest.approx(ext + 0.035)
    assert turn_edge(side, tipping) == pytest.approx(ext + 0.035)


def test_a_turn_onto_a_face_the_block_barely_stands_on_keeps_the_falling_margin():
    """Towers 128: an X1-Y4-Z1 on its narrow long side, 73 mm from the edge, was turned onto
    its leaning end (tilted_0: it tips over past 3.7 deg) and was not seen again.  A turn
    from or onto that face keeps half its extent + 35 mm (the margin of a block that may
    fall), not + 10 mm.  No other resting face of any class tips over so easily."""
    from qpcastle.model.blocks import BLOCK_CLASSES
    from qpcastle.supervisor.skills import Turn

    barely = {(n, f.name) for n, b in BLOCK_CLASSES.items() for f in b.resting_faces}
    barely = {x for x in barely if barely_stands(*x)}
    assert barely == {("X1-Y4-Z1", "tilted_0"), ("X1-Y4-Z1", "tilted_1")}
    ext = 2.0 * reach("X1-Y4-Z1")
    side = _seen("X1-Y4-Z1", "tilted_2", 0.5, 0.4)
    leaning = _seen("X1-Y4-Z1", "tilted_0", 0.5, 0.4)
    onto = [[Turn(2, -np.pi / 2, 0.019, "tilted_0"), Turn(0, -np.pi / 2, 0.031, "upright")]]
    onto_side = [[Turn(2, np.pi / 2, 0.019, "tilted_3")]]
    assert turn_edge(side, onto) == pytest.approx(0.5 * ext + 0.035)
    assert turn_edge(side, onto_side) == pytest.approx(0.5 * ext + 0.01)
    up = [[Turn(0, -np.pi / 2, 0.031, "upright")]]
    assert turn_edge(leaning, up) == pytest.approx(0.5 * ext + 0.035)


def test_the_castle_search_looks_where_a_block_of_no_design_class_was_seen():
    """Castle seed 0: an upside-down TWINFILLET in the far corner was seen as an X1-Y2-Z1 (no
    design class), later not segmented at all, and its target failed unsearched.  The search
    now also measures where such a block was seen (not inside the build), farthest first."""
    from qpcastle.perception.frame_check import FrameCheckSettings
    from qpcastle.perception.registration import RegistrationSettings
    from qpcastle.supervisor.recovery import Search
    from qpcastle.supervisor.skills import Skills

    frame = SimpleNamespace(T_world_camera=pin.SE3(np.eye(3), np.array([-0.4, 0.475, 1.45])))
    settings = SimpleNamespace(
        registration=RegistrationSettings(), frame_check=FrameCheckSettings(enabled=False)
    )
    twin = "X1-Y2-Z2-TWINFILLET"
    base = Target(0, "X2-Y2-Z2", pin.SE3(np.eye(3), np.array([0.64, 0.62, Z0])), (), "b")
    t = Target(1, twin, pin.SE3(np.eye(3), np.array([0.78, 0.62, Z0 + 0.1125])), (), "top")
    book = TargetBook(TOWERS, [base, t], design=True, workcell=WC)
    s = SupervisorSettings(search_tolerance=0.02, search_min_fitness=0.55)
    ctx = dataclasses.replace(
        Context.offline(TOWERS, settings=s, workcell=WC, book=book),
        arm=SimpleNamespace(joint_positions=lambda: np.zeros(6), gripper_width=lambda: 0.05),
        camera=SimpleNamespace(capture=lambda: frame),
        vision=SimpleNamespace(observe_all=lambda *a: ([], []), settings=settings),
    )
    ctx.world.placed = [base]
    ctx.world.misfits = [
        _seen("X1-Y2-Z1", "tilted_0", 0.913, 0.474),
        _seen("X1-Y2-Z1", "tilted_0", 0.64, 0.62),
    ]
    measured = []

    class Recorded(Observer):
        def measure(self, name, T, upright=True, z=None, rivals=(), reg=None, track=False):
            measured.append((name, *np.round(T.translation[:2], 2), reg.overhang_tolerance))
            return None

    def no_spot(*a, **k):
        raise AssertionError("nothing fits: no spot is looked for")

    search = Search(ctx, Recorded(ctx), no_spot)
    assert search._sought(book[1]) == (None, None)
    centre = np.round(Skills.centre_xy(ctx.world.misfits[0]), 2)
    assert measured == [(twin, centre[0], centre[1], 0.02)]  # not the one in the build


def _lying_at(name: str, face: str, centre_xy, yaw: float) -> BlockObservation:
    """A block on ``face`` turned ``yaw`` about the vertical, its footprint centred at
    ``centre_xy``."""
    from qpcastle.model.blocks import BLOCK_CLASSES
    from qpcastle.supervisor.skills import Skills

    f = BLOCK_CLASSES[name].resting_face(face)
    T = pin.SE3(pin.utils.rotate("z", yaw) @ f.R_face, np.array([0.0, 0.0, Z0 + f.height]))
    o = BlockObservation(name, face, T, 1.0, 1.0, 1.0, 0.0, 0)
    T.translation[:2] += np.asarray(centre_xy) - Skills.centre_xy(o)
    return BlockObservation(name, face, T, 1.0, 1.0, 1.0, 0.0, 0)


@pytest.mark.parametrize("gap, turned_here", [(0.059, True), (0.045, True), (0.030, False)])
def test_a_turn_by_the_edge_is_judged_by_where_it_puts_the_block(gap, turned_here):
    """Towers 139: a lying X1-Y4-Z2 59 mm from the y = 0.8 edge, its length along it, was
    relocated because half its length and 10 mm (73.5 mm) is more, and the relocation's grasp
    across its studs slipped; the block went off the table.  Its turns (about the studs, onto
    either end) put it down where it lies across, 30 mm inside that edge: it is turned
    there.  Lying 1.5 mm from the edge, its turns would too: less than 10 mm, relocated."""
    from qpcastle.supervisor.skills import Skills, SkillSettings

    skills = Skills(None, WC, SkillSettings(max_width=0.075), 0.09)  # no motion: no arm
    s = SupervisorSettings(skills=skills.s)
    ctx = dataclasses.replace(Context.offline(TOWERS, settings=s, workcell=WC), skills=skills)
    eyes = _Blind(ctx)
    turns = TurnPolicy(ctx, eyes, Mover(ctx, eyes))
    o = _lying_at("X1-Y4-Z2", "side_x+", (0.29, 0.8 - gap), np.pi / 2)  # its length along x
    plans = turns.turn_plans(o)
    assert plans and all(p[0].axis == 2 and p[0].face.startswith("end") for p in plans)
    assert turns.edge_distance(Skills.centre_xy(o)) == pytest.approx(gap)
    assert turn_edge(o, plans) == pytest.approx(0.0735)  # the old rule: relocate
    here = turns.here(o, plans)
    assert (len(here) == len(plans)) if turned_here else not here
    for p in here:
        y = Skills.turn_landing(o, p[0])[:, 1]
        assert 0.8 - y.max() >= 0.01


def test_a_turn_the_arm_refused_is_not_tried_again_where_the_block_lies():
    """Towers 107: the same turn of a lying X1-Y2-Z1 (+98 deg about y) was refused at its
    3rd sample four times over, the block unmoved, and its target failed.  A turn refused
    twice is skipped while the block lies within 30 mm of where it was refused; the other
    direction is offered; once (castle 111: a transfer refused once), or 50 mm away, both
    are."""
    from qpcastle.supervisor.skills import Skills, Turn

    skills = SimpleNamespace(turn_poses=lambda o, turn: [("T_pre", "T", turn.angle, "x")])
    ctx = dataclasses.replace(Context.offline(TOWERS, workcell=WC), skills=skills)
    assert ctx.r.turn_refusals == 2
    eyes = _Blind(ctx)
    turns = TurnPolicy(ctx, eyes, Mover(ctx, eyes))
    o = _lying_at("X1-Y2-Z1", "tilted_2", (0.83, 0.42), 0.3)
    plans = [[Turn(1, np.deg2rad(98.0), 0.019, "upright")]]
    plans.append([Turn(1, -np.deg2rad(98.0), 0.019, "upright")])
    xy = Skills.centre_xy(o)
    both = [plans[0][0], plans[1][0]]
    assert [t for t, _ in turns.turn_options(o, plans, [(1, 1.0, xy)])] == both  # once
    twice = [(1, 1.0, xy), (1, 1.0, xy + 0.01)]
    assert [t for t, _ in turns.turn_options(o, plans, twice)] == [plans[1][0]]
    moved = [(1, 1.0, xy + np.array([0.05, 0.0]))] * 2
    assert [t for t, _ in turns.turn_options(o, plans, moved)] == both


@pytest.mark.parametrize("stop, counted", [(True, False), (False, True)])
def test_a_relocation_stopped_on_its_way_down_proves_no_block(stop, counted):
    """Towers 130: a lying X1-Y2-Z2-TWINFILLET's end, seen as an X1-Y2-Z1 beside it: the
    relocation's pad landed on the TWINFILLET and the protective stop halted the descent
    before the gripper closed; that "block" was not seen again, and the target had failed as
    "lost at its relocation" (ground truth: every block placed).  A relocation stopped on
    its way down is not counted (it proves nothing); one that closed on nothing is."""
    from qpcastle.supervisor.skills import DescentStopped, SkillError

    def relocate(o, xy, dyaw, plan=None):
        raise DescentStopped("a pad met something") if stop else SkillError("closed on nothing")

    t = Target(0, "X1-Y2-Z1", pin.SE3.Identity(), (), "X1-Y2-Z1#0")
    ctx = _context((0.5, 0.5), [], target=t)
    nothing_near = lambda o, strict=False, plan=None: None  # noqa: E731 - no block beside it
    a_plan = lambda o, strict=True, across=None: "plan"  # noqa: E731 - a grasp in reach
    skills = SimpleNamespace(relocate=relocate, crowding=nothing_near, pick_plan=a_plan)
    ctx = dataclasses.replace(ctx, skills=skills)
    out = ctx.book[0]
    o = _seen("X1-Y2-Z1", "tilted_0", 0.5, 0.5)
    with pytest.raises(SkillError if not stop else DescentStopped):
        Mover(ctx, _Blind(ctx)).carry(out, o, np.array([0.6, 0.5]), 0.0)
    assert out.relocations == (1 if counted else 0) and not out.relocated
    assert out.touched == counted


@pytest.mark.parametrize(
    "dx, fitness, found", [(0.0024, 0.9, True), (0.04, 0.9, False), (0.0024, 0.3, False)]
)
def test_a_block_whose_re_pick_failed_is_measured_at_its_target(dx, fitness, found):
    """Castles 127 and 139: an X1-Y4-Z2 read 2.4 mm off on its two columns; its re-pick was
    stopped on the way down, and the perception, which leaves out what overlaps the placed
    blocks, did not see it where it still stood.  After a failed re-pick from within 25 mm
    of the target, the block is measured at the target as the verification measures it
    (credible: the usual fitness), and picked from there."""
    from qpcastle.supervisor.verify import Measurement

    T = pin.SE3(np.eye(3), np.array([0.78, 0.62, Z0]))
    t = Target(0, "X1-Y1-Z2", T, (), "X1-Y1-Z2#0")
    ctx = _context((0.78, 0.62), [], target=t)
    assert ctx.r.repick_mm == 25.0
    at = pin.SE3(np.eye(3), np.array([0.78 + 0.0024, 0.62, Z0]))

    class AtTarget(Observer):
        def measure(self, *a, **k):
            return Measurement(at, "upright", 2.4, 0.1, fitness, 400)

    o = _seen("X1-Y1-Z2", "upright", 0.78 + dx, 0.62)
    got = Acceptance(ctx, AtTarget(ctx)).still_at_target(t, o)
    assert (got is not None) == found
    if found:
        assert got.class_name == "X1-Y1-Z2" and got.face == "upright"
        assert np.allclose(got.T_world_block.translation, at.translation)


@pytest.mark.parametrize(
    "cells, kept",
    [
        ([], False),  # the table is clear
        ([(0.30, 0.66)], False),  # something stands 65 mm away: another block
        ([(0.372, 0.662)], True),  # points stand 8 mm from its centre: a block missed there
    ],
)
def test_a_planned_block_not_seen_again_is_looked_for_if_nothing_stands_there(cells, kept):
    """Towers 134: an upside-down X1-Y4-Z2, taken by the first perception for an X1-Y2-Z2 and
    an X1-Y1-Z2, was turned onto its end as the "X1-Y2-Z2" and re-identified; the
    "X1-Y1-Z2" planned on the first frame at (0.365, 0.659) was then relocated from where
    nothing stood: its grasp closed on nothing, and the run failed with every block placed.
    A target whose planned block the last perception did not see again keeps that
    observation only if points still stand at its centre; else it looks for its block."""
    ctx = _context((0.365, 0.659), [], **_lost())
    ctx.world.scene_xy = np.array(cells, dtype=float).reshape(-1, 2)
    # the arm has not moved since the last perception: judged on its frame
    ctx = dataclasses.replace(ctx, motion=SimpleNamespace(motion_s=ctx.world.perceived_at))
    seen = _seen("X1-Y1-Z2", "upside_down", 0.365, 0.659)

    class NoFrame(_Blind):
        def perceive(self, label=""):
            raise AssertionError("no new frame: the arm has not moved")

    eyes = NoFrame(ctx)
    assert eyes.stands(seen) == kept
    got = eyes.seen_again(ctx.book[0], seen)
    assert (got is seen) == kept and (got is None) == (not kept)


@pytest.mark.parametrize(
    "moved_s, now, expected",
    [
        (0.0, [], "seen"),  # the arm has not moved since the frame: the points still count
        (2.5, [], None),  # it has: a new frame shows nothing there any more
        (2.5, [(0.158, 0.724)], "again"),  # a new frame shows the block 3 mm away
    ],
)
def test_a_planned_block_is_judged_on_a_new_frame_once_the_arm_has_moved(moved_s, now, expected):
    """Towers 148: the first X1-Y2-Z2-TWINFILLET target took the block planned for the
    second; that one's last frame, taken before the block was carried off, still showed
    points at (0.156, 0.722), and it was relocated from there: its grasp closed on nothing
    and it failed as not seen, with every block placed.  A planned block not seen again is
    judged on a new frame if the arm has moved since the last one."""
    ctx = _context((0.156, 0.722), [], **_lost())
    world = ctx.world
    world.scene_xy = np.array([[0.156, 0.722]])  # the old frame: the block stood there
    ctx = dataclasses.replace(ctx, motion=SimpleNamespace(motion_s=10.0 + moved_s))
    world.perceived_at = 10.0
    frames = []

    class NewFrame(Observer):
        def perceive(self, label=""):
            frames.append(label)
            world.observations = [_seen("X1-Y1-Z2", "upright", *xy) for xy in now]
            world.scene_xy = np.array(now, dtype=float).reshape(-1, 2)
            world.perceived_at = self.c.motion.motion_s
            return world.observations

    seen = _seen("X1-Y1-Z2", "upright", 0.156, 0.722)
    got = NewFrame(ctx).seen_again(ctx.book[0], seen)
    assert len(frames) == (1 if moved_s else 0)
    if expected == "seen":
        assert got is seen
    elif expected == "again":
        assert got is world.observations[0]
    else:
        assert got is None


@pytest.mark.parametrize(
    "cells, dropped",
    [
        ([], True),  # nothing stands on the table
        ([(0.78, 0.62), (0.79, 0.63)], True),  # only the placed block's own points
        ([(0.78, 0.62), (0.78, 0.74)], False),  # something stands 120 mm from it, unread
    ],
)
def test_a_lost_block_is_called_never_there_only_when_nothing_unexplained_stands(cells, dropped):
    """Towers: a lost target, turned but never carried (a turn's hold proves less than a
    carry), is dropped as "no such block" only when the last frame shows no block and no
    point standing outside the placed blocks' footprints: a block the camera saw but could
    not read (lying against the build, say) is still there, and calling it never there
    would report a success that ground truth denies."""
    placed = Target(1, "X1-Y1-Z2", pin.SE3(np.eye(3), np.array([0.78, 0.62, Z0])), (), "p")
    ctx = _context((0.40, 0.50), [], **_lost(turns=2))
    ctx.world.placed = [placed]
    ctx.world.scene_xy = np.array(cells, dtype=float).reshape(-1, 2)
    clear = _identity(ctx).never_there()
    assert clear == dropped
    out = ctx.book[0]
    assert (out.status == "dropped") == dropped
    assert out.status == ("dropped" if dropped else "failed")


def test_a_lost_block_that_was_carried_stays_failed_on_a_clear_table():
    """A block held within its width and carried exists: lost, it stays failed even when
    the table is clear (it may lie where the camera does not see it)."""
    ctx = _context((0.40, 0.50), [], **_lost(held=1, attempts=1))
    assert _identity(ctx).never_there()
    assert ctx.book[0].status == "failed"
