"""Turning a lying block upright: which turn, where, and when to push or move it instead.

The turn sequences themselves come from the skills (:func:`reorientation_plans`,
:func:`tipping_turns`); this policy chooses among them from the belief:

- a turn is done where the block lies only if the block cannot fall off the table's edge
  there, judged by where the turn puts it down (:meth:`TurnPolicy.here`, :func:`turn_edge`);
  and only turn sequences that put it down on the table at every turn are chosen while there
  is one (:meth:`TurnPolicy.landing_plans`);
- a block with its stud axis horizontal, whose turns all need a grasp across the studs (the
  pads slip on studs and the open bottom), is tipped over by a push instead;
- a block with no room, too near an edge, or whose turn is out of reach is relocated to a
  spot where it is, within the budgets of :class:`RecoverySettings`;
- a turn the arm refused midway is not tried again where the block still lies, once it was
  refused ``turn_refusals`` times.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from ..model.blocks import BLOCK_CLASSES
from ..perception.types import LEANING, BlockObservation
from .context import Context
from .looking import Observer
from .motion import MotionError, ProtectiveStop
from .moving import Mover, reach
from .progress import NO_ROOM, TargetProgress
from .skills import SkillError, Skills, reorientation_plans, tipping_turns
from .world import xy_text

__all__ = ["TurnPolicy", "barely_stands", "turn_edge"]

# A block that may fall or roll when turned where it lies is turned only this far (m) further
# from the table's edges than the half (from an end) or the whole (tipping) of its largest
# extent: a long block stood on its end falls about a lower edge and its centre lands half its
# length from there, and a tipped block rolls on by up to its extent.
_EDGE_MARGIN = 0.035
# turn sequences this long are replaced by a tipping turn: the block settles by itself
_TIP_TURNS = 3
# a resting face a block tips off at less tilt than this (deg) counts as an end (it may fall):
# the classes' faces lie either side of it (3.7 deg for the least stable face, 7.4 or more
# for every other)
_FALL_DEG = 5.0


def barely_stands(class_name: str, face: str) -> bool:
    """Whether a block resting on ``face`` tips over at less than ``_FALL_DEG`` of tilt:
    atan(support margin / height of its centre of mass)."""
    block = BLOCK_CLASSES[class_name]
    try:
        f = block.resting_face(face)
    except ValueError:  # "unstable", or a face the class does not rest on
        return False
    h = float(f.R_face[2] @ block.com + f.height)
    return bool(np.degrees(np.arctan2(f.margin, h)) < _FALL_DEG)


def between_faces(o: BlockObservation, turn) -> bool:
    """Whether ``turn`` from ``o``'s face is one between two faces the block rests on that
    neither stands it on an end to be turned from, nor on or off a face it barely stands on
    (then :func:`turn_edge` is the rule: the block may fall)."""
    return not (
        turn.face == "unstable"
        or o.face.startswith("end")
        or barely_stands(o.class_name, o.face)
        or barely_stands(o.class_name, turn.face)
    )


def turn_edge(o: BlockObservation, plans: list, put: bool = False) -> float:
    """How far (m) from the table's edges a block is turned where it lies:

    - half its largest extent and 10 mm for a turn in the gripper between two faces it rests
      on (it is put down where it was held; a block turned onto an end is checked again
      before its next turn, from there);
    - half its largest extent and ``_EDGE_MARGIN`` from an end, or from or onto a face it
      barely stands on: a long block stood on its end falls either way when the turn lifts
      it, about a lower edge, and its centre lands half its length from there;
    - its largest extent and ``_EDGE_MARGIN`` for a tipping turn (it rolls by itself), and,
      with ``put``, for the spot a relocation puts a block on its end down on (it may fall
      there and roll)."""
    extent = 2.0 * reach(o.class_name)
    first = plans[0][0] if plans else None
    if first is None or first.face == "unstable":
        return extent + _EDGE_MARGIN
    if between_faces(o, first):
        return 0.5 * extent + 0.01
    if o.face.startswith("end") or barely_stands(o.class_name, o.face):
        return (extent if put else 0.5 * extent) + _EDGE_MARGIN
    return 0.5 * extent + _EDGE_MARGIN  # onto a face it barely stands on


def push_first(o: BlockObservation, plans: list) -> bool:
    """Tip a block over by pushing it when it lies with its stud axis horizontal and every
    turn sequence needs a grasp across the studs (the pads slip on studs and the open bottom,
    and a long block stood on its end falls anywhere)."""
    zb = o.T_world_block.rotation[:, 2]
    lying = abs(zb[2]) < np.sin(np.deg2rad(30.0))
    return lying and (not plans or any(turn.axis == 2 for turn in plans[0]))


def _predicted(o: BlockObservation, face: str, T) -> BlockObservation:
    """An observation of ``o``'s block as a skill will leave it (a prediction)."""
    return BlockObservation(o.class_name, face, T, 1.0, 1.0, 1.0, 0.0, 0)


class TurnPolicy:
    """One re-orientation step for a target's lying block, on the shared :class:`Context`."""

    def __init__(self, ctx: Context, eyes: Observer, mover: Mover):
        self.c = ctx
        self.eyes = eyes
        self.mover = mover

    # -- pure choices (no motion) ----------------------------------------------------------
    def turn_plans(self, o: BlockObservation, tipping: bool = False) -> list:
        """The shortest turn sequences to upright; if there is none, if they need
        ``_TIP_TURNS`` turns or more, or with ``tipping``: the tipping turns (one each: the
        block settles by itself).  A block three turns from upright (a TWINFILLET on a fillet,
        whose first turn puts it on its stud tops with little support margin, from which it
        rolls back) is tipped a quarter turn instead, which leaves it inside its tipping angle
        toward upright: it settles upright."""
        block = BLOCK_CLASSES[o.class_name]
        R = o.T_world_block.rotation
        w = self.c.s.skills.max_width
        plans = reorientation_plans(block, R, w)
        tipping = tipping or bool(plans and len(plans[0]) >= _TIP_TURNS)
        if plans and not tipping:
            return plans
        return [[x] for x in tipping_turns(block, R, w)] or plans

    def edge_distance(self, xy: np.ndarray) -> float:
        """Distance (m) from ``xy`` to the nearest edge of the table top."""
        t = self.c.workcell.table
        return float(min(np.min(xy - np.asarray(t.min_xy)), np.min(np.asarray(t.max_xy) - xy)))

    def here(self, o: BlockObservation, plans: list) -> list:
        """The plans whose first turn may be done where ``o`` lies, by the table's edges.  A
        turn between two faces the block rests on: where it puts the block down
        (:meth:`Skills.turn_landing`) is 10 mm inside the edges and off the box.  Any other
        turn: its centre :func:`turn_edge` from the edges."""
        skills = self.c.skills
        centre = self.edge_distance(Skills.centre_xy(o))
        out = []
        for plan in plans:
            if between_faces(o, plan[0]):
                ok = skills.on_free_table(skills.turn_landing(o, plan[0]), 0.01)
            else:
                ok = centre >= turn_edge(o, [plan])
            if ok:
                out.append(plan)
        return out

    def plan_lands(self, o: BlockObservation, plan: list, turns: int = _TIP_TURNS) -> bool:
        """Whether the turns of ``plan`` put ``o`` down 10 mm inside the table's edges and off
        the box, each from the pose the one before leaves (a long block turned onto its end
        and then from it moves by about half its length, twice), and so do the turns after
        it from where it leaves the block (a tipping turn onto an end), ``turns`` in all.  A
        block the plan leaves on no resting face settles by itself: counted as landed."""
        skills = self.c.skills
        p = o
        for turn in plan:
            if not skills.on_free_table(skills.turn_landing(p, turn), 0.01):
                return False
            p = _predicted(p, turn.face, skills.turned_pose(p, turn))
        face = BLOCK_CLASSES[o.class_name].face_of(p.T_world_block.rotation, 10.0)
        if face is None or face.name == "upright":
            return True
        left = turns - len(plan)
        return left > 0 and self.lands_on_table(p, left)

    def lands_on_table(self, o: BlockObservation, turns: int = _TIP_TURNS) -> bool:
        """Whether some plan of :meth:`turn_plans` turns ``o`` upright in at most ``turns``
        turns with every turn putting it down on the table (:meth:`plan_lands`)."""
        return any(self.plan_lands(o, plan, turns) for plan in self.turn_plans(o))

    def landing_plans(self, o: BlockObservation, plans: list) -> list:
        """Those of ``plans`` that put the block down on the table at every turn, or all of
        them if none does."""
        return [p for p in plans if self.plan_lands(o, p)] or plans

    def push(self, o: BlockObservation, plans: list, first_choice: bool = True):
        """The tip-over push to use instead of the turns (see :func:`push_first`; with
        ``first_choice`` False, for any block whose stud axis lies horizontal), if one is
        reachable; else None."""
        if first_choice and not push_first(o, plans):
            return None
        try:
            return self.c.skills.push_plan(o)
        except SkillError:
            return None

    def turn_options(self, o: BlockObservation, plans: list, refused=()):
        """(first turn, its reachable tilted grasps) of each plan in order, one per turn axis
        and direction; none that the arm refused ``turn_refusals`` times (``refused``: axis,
        direction, xy) with the block within 30 mm of where it lies now (one refusal may be
        the way there, from where the arm was)."""
        here = Skills.centre_xy(o)
        near = Counter((k, d) for k, d, xy in refused if np.linalg.norm(xy - here) < 0.03)
        tried = {x for x, n in near.items() if n >= self.c.r.turn_refusals}
        for plan in plans:
            turn = plan[0]
            key = (turn.axis, float(np.sign(turn.angle)))
            if key in tried:
                continue
            tried.add(key)
            try:
                yield turn, self.c.skills.turn_poses(o, turn)
            except SkillError:
                continue

    def turn_reachable(self, o: BlockObservation) -> bool:
        """Whether a push or a first turn of a landing plan is within reach for ``o``."""
        plans = self.landing_plans(o, self.turn_plans(o))
        return (
            self.push(o, plans) is not None or next(self.turn_options(o, plans), None) is not None
        )

    def turn_spots(self, o: BlockObservation, count: int | None = None):
        """Free spots for ``o`` as far from the table's edges as a relocation puts a block to
        be turned (:func:`turn_edge` with ``put``)."""
        edge = turn_edge(o, self.turn_plans(o), put=True)
        return self.mover.spot(o, count=count, edge=edge, turned=True)

    def put(self, o: BlockObservation, xy: np.ndarray, dyaw: float) -> BlockObservation:
        """``o`` as it would lie relocated to ``xy`` turned by ``dyaw`` (a prediction)."""
        return _predicted(o, o.face, self.c.skills.relocated_pose(o, xy, dyaw))

    # -- acting ----------------------------------------------------------------------------
    def turn(self, p: TargetProgress, o: BlockObservation):
        """One re-orientation step: the first turn of the shortest plans, in order, until one
        has a reachable tilted grasp; a push where the block is to be tipped; a relocation
        where the block has no room, lies too near an edge or has no turn in reach.  Returns
        the block located after it (None: not found)."""
        c = self.c
        tipping = p.turns_from[o.face] >= c.r.tip_after_turns
        plans = self.landing_plans(o, self.turn_plans(o, tipping=tipping))
        crowded = not self.mover.landing_clear(
            o, o.T_world_block.translation[:2], reach(o.class_name)
        )
        pushes_left = p.pushes < c.r.tip_pushes
        push = self.push(o, plans) if pushes_left else None
        # a push checks its own landing on the table: by the edge it tips the block there
        # rather than a relocation's grasp across its studs and open bottom, which may slip
        here = self.here(o, plans) if push is None else plans
        edge = push is None and not here
        if (crowded or edge) and p.room_moves < c.r.room_moves:
            p.room_moves += 1
            why = "other blocks" if crowded else "the table's edge"
            c.log("RELOCATE", p.label, f"too near {why} to turn it there")
            return self.relocate_for_turn(p, o)
        if push is not None:
            return self._push_over(p, o, push)
        # relocated for room already: any turn (the spot was chosen for it)
        for turn, options in self.turn_options(o, here or plans, p.refused):
            c.log(
                "REORIENT",
                p.label,
                f"{o.face} -> {turn.face}: {np.rad2deg(turn.angle):+.0f} deg about "
                f"{'xyz'[turn.axis]} at {xy_text(o)}",
            )
            p.turns += 1
            p.turns_from[o.face] += 1
            try:
                T = c.skills.turn(o, turn, options)
            except ProtectiveStop:  # it ran into something: no refusal of the turn
                raise
            except MotionError:
                p.refused.append((turn.axis, float(np.sign(turn.angle)), Skills.centre_xy(o)))
                raise
            return self.eyes.locate_moved(p, T, o.class_name)
        # no turn within reach: a push still tips a block whose stud axis lies horizontal
        push = self.push(o, plans, first_choice=False) if pushes_left else None
        if push is not None:
            return self._push_over(p, o, push)
        if not plans:
            raise SkillError(f"no turn sequence from face {o.face}")
        # a spot where the turn is just in reach may not be once the block is put there a few
        # mm and degrees off: moved for reach up to ``reach_moves`` times
        if p.reach_moves < c.r.reach_moves:
            p.reach_moves += 1
            return self.relocate_for_turn(p, o)
        raise SkillError("no reachable tilted grasp for any turn")

    def _push_over(self, p: TargetProgress, o: BlockObservation, push):
        """Tip ``o`` over with ``push`` (one of the target's pushes); the block located."""
        self.c.log("REORIENT", p.label, f"{o.face} -> upright: tip-over push at {xy_text(o)}")
        p.turns += 1
        p.pushes += 1
        T = self.c.skills.push_over(o, push)
        return self.eyes.locate_moved(p, T, o.class_name)

    def relocate_for_turn(self, p: TargetProgress, o: BlockObservation):
        """Move a block whose turn is out of reach to a free spot, turned about the vertical
        if need be, where the turn's tilted grasp is reachable and clear of the box; first
        choice a spot where it stays so with the block put ``reach_yaw_deg`` either way about
        the vertical (a block put down lands a few degrees off), and from which a turn
        sequence puts it down on the table at every turn (:meth:`lands_on_table`: a turn
        from an end moves a long block by half its length, toward an edge perhaps).  A spot
        where it would land off the table is the last choice."""
        far = self.turn_spots(o, count=8)
        here = Skills.centre_xy(o)
        choices: dict[int, tuple] = {}  # rank (0 best) -> the first spot and yaw of that rank
        off = np.deg2rad(self.c.r.reach_yaw_deg)
        for xy in np.vstack(
            [far, self.mover.spot(o, count=8, turned=True)]
        ):  # far from edges first
            if np.linalg.norm(xy - here) < 0.02:
                continue  # where it is
            for dyaw in (0.0, np.pi / 2, -np.pi / 2, np.pi):
                put = self.put(o, xy, dyaw)
                if not self.turn_reachable(put):
                    continue
                steady = all(self.turn_reachable(self.put(o, xy, dyaw + d)) for d in (-off, off))
                rank = 2 * (not self.lands_on_table(put)) + (not steady)
                if rank == 0:
                    return self._carry_for_turn(p, o, xy, dyaw)
                choices.setdefault(rank, (xy, dyaw))
        if choices:
            return self._carry_for_turn(p, o, *choices[min(choices)])
        raise SkillError("no reachable tilted grasp for any turn, nor a spot where there is one")

    def _carry_for_turn(self, p: TargetProgress, o: BlockObservation, xy, dyaw):
        self.c.log(
            "RELOCATE",
            p.label,
            f"to ({xy[0]:.3f}, {xy[1]:.3f}), turned {np.rad2deg(dyaw):+.0f} deg, "
            "where the turn is reachable",
        )
        return self.mover.carry(p, o, xy, dyaw)

    def relocate(self, p: TargetProgress, o: BlockObservation):
        """Move a lying block out of the inner zone or away from the box, to a free spot far
        enough from the table's edges to turn it there if there is one; an upright block
        (by the box, out of every vertical grasp: carried by a tilted one) or a leaning one
        (it falls onto a face when put down) to a free spot."""
        spot = self.turn_spots(o) if o.face not in ("upright", LEANING) else None
        if spot is None:  # a lying or leaning block lies otherwise once turned or let go
            spot = self.mover.spot(o, turned=o.face != "upright")
        if spot is None:
            raise SkillError(NO_ROOM)
        self.c.log("RELOCATE", p.label, f"to ({spot[0]:.3f}, {spot[1]:.3f})")
        return self.mover.carry(p, o, spot, 0.0)
