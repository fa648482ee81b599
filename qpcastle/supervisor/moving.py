"""Moving a block elsewhere on the table: free spots, relocations and the slide off the box.

A lying block in the inner zone (only vertical grasps reach there) or by the box (no room for
a tilted grasp) is carried to a free spot before it is turned; a block by the box that no
grasp reaches is pushed straight away from the box first (once, :class:`RecoverySettings`).
Free spots keep clear of every block the camera saw and of whatever stood on the table at
the last perception, seen as a block or not.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES
from ..perception.types import LEANING, BlockObservation
from ..traj.paths import LinePath
from .clearance import Carried, Obstacle
from .context import Context
from .looking import Observer
from .motion import MotionError, ProtectiveStop
from .planner import footprint_radius, free_spot
from .progress import TargetProgress
from .recovery import let_go
from .skills import DescentStopped, SkillError, Skills, Unreachable
from .skills.geometry import lifted
from .world import xy_dist, xy_text

__all__ = ["Mover"]

# a block's own points lie within its footprint circle and this much (m): the depth noise
_OWN_POINTS = 0.015
# a block resting this far (m) above the table lies on another (the thinnest block is 18.5 mm)
_ON_BLOCK = 0.012
# a block seen this near (m, xy) where a carry of a block failed is that block
_SAME_SPOT = 0.03


class Mover:
    """Relocation decisions and moves, on the shared :class:`Context`."""

    def __init__(self, ctx: Context, eyes: Observer):
        self.c = ctx
        self.eyes = eyes

    def needs_relocation(self, o: BlockObservation) -> bool:
        """A lying block in the inner zone (only vertical grasps there) or by the box (no room
        for a tilted grasp) is moved out before it is turned.  An upright block is not: the
        relocation's own vertical grasp can carry it to its target directly."""
        wc = self.c.workcell
        c = o.T_world_block.translation[:2]
        axis = np.array(wc.mount.position[:2])
        inner = np.linalg.norm(c - axis) < wc.zones.r_vertical_only
        return bool((inner or self.near_box(o)) and o.face != "upright")

    def near_box(self, o: BlockObservation) -> bool:
        """Whether ``o``'s footprint circle comes ``box_clearance`` near the box's far side."""
        box = self.c.workcell.box
        c = o.T_world_block.translation[:2]
        return bool(
            c[1] - footprint_radius(o.class_name)
            < box.center[1] + box.size[1] / 2 + self.c.s.box_clearance
        )

    def landing_clear(self, o: BlockObservation, xy: np.ndarray, r: float) -> bool:
        """Whether a disc of radius ``r`` (m) at ``xy`` keeps 10 mm from every other block seen
        and every placed target (their footprint circles).  Observations that may be ``o``
        itself from an earlier frame (its class within 0.12 m, any class within 0.03 m) are
        not counted."""
        c0 = o.T_world_block.translation

        def maybe_o(x: BlockObservation) -> bool:
            dist = xy_dist(x, c0)
            return dist < 0.03 or (x.class_name == o.class_name and dist < 0.12)

        others = self.c.world.occupied(maybe_o)
        return all(np.linalg.norm(np.asarray(xy) - c) >= r + rc + 0.01 for c, rc in others)

    def spot(
        self,
        o: BlockObservation,
        count: int | None = None,
        near: np.ndarray | None = None,
        edge: float | None = None,
        turned: bool = False,
    ) -> np.ndarray | None:
        """Free spots for ``o`` (see :func:`free_spot`), ``edge`` (m; default its footprint
        radius and 35 mm) from the table's edges, clear also of what the last perception saw
        standing on the table but ``o`` (a block no detector box held is still there); on a
        table with none, those that keep ``crowded_clearance`` instead of ``spot_clearance``
        and ``design_clearance``.  Its footprint there is the one it has now, moved; for a
        block to be ``turned`` there (it will lie otherwise), its circle."""
        found = self._spot(o, count, near, edge, self.c.s.spot_clearance, self.keep_clear(), turned)
        if found is None or not len(found):
            tight = self.c.s.crowded_clearance
            found = self._spot(o, count, near, edge, tight, self.keep_clear(tight), turned)
        return found

    def _spot(
        self, o, count, near, edge, clearance: float, keep_clear, turned: bool
    ) -> np.ndarray | None:
        c = self.c
        r = footprint_radius(o.class_name)
        cells = c.world.scene_xy
        if len(cells):
            own = np.linalg.norm(cells - Skills.centre_xy(o), axis=1) <= r + _OWN_POINTS
            cells = cells[~own]
        margin = {} if edge is None else {"edge_margin": max(edge - r, 0.0)}
        return free_spot(
            o.class_name,
            o.T_world_block.translation[:2] if near is None else near,
            c.world.occupied(lambda x: x is o) if turned else [],
            c.workcell,
            c.workcell.zones.r_relocate_min,
            c.s.box_clearance + 0.04,
            clearance,
            keep_clear,
            count=count,
            points_xy=cells,
            footprint=None if turned else Obstacle.of_block(o.class_name, o.T_world_block),
            boxes=[] if turned else c.world.footprints(lambda x: x is o),
            **margin,
        )

    def keep_clear(
        self, grow: float | None = None
    ) -> tuple[tuple[float, float, float, float], ...]:
        """Where no block is relocated to (x0, y0, x1, y1; world m): a castle design's
        footprints (bounding rectangles) grown by ``grow`` (default ``design_clearance``);
        else ``keep_clear`` (the final stand of A1-A3)."""
        c = self.c
        if c.book is None or not c.book.design:
            return c.s.keep_clear
        m = c.s.design_clearance if grow is None else grow
        out = []
        for t in c.book.targets:
            xy = Obstacle.of_block(t.class_name, t.T_world_block).corners_xy()
            (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
            out.append((x0 - m, y0 - m, x1 + m, y1 + m))
        return tuple(out)

    def carry(self, p: TargetProgress, o: BlockObservation, xy, dyaw: float):
        """:meth:`Skills.relocate` of ``p``'s block to ``xy`` turned by ``dyaw``, counted in
        ``p.relocations`` unless its grasp was out of reach (nothing moved) or stopped on its
        way down (it may have met another block: it proves nothing); the block located where
        it was put.  A relocation that lost its block touched it: it is no false detection.
        The block keeps its face in the grasp, so it is tracked from where it was put.  A
        block whose every grasp would put a pad down on a block beside it is pushed clear of
        that one instead (:meth:`push_apart`): the block located where it was pushed (the
        caller's next decision is made from there)."""
        plan = self.c.skills.pick_plan(o, strict=False)  # Unreachable: nothing moved
        pushed = self.push_apart(p, o, plan)
        if pushed is not None:
            return pushed
        try:
            T = self.c.skills.relocate(o, xy, dyaw, plan=plan)
        except (Unreachable, DescentStopped):
            raise
        except (SkillError, MotionError):
            p.relocations += 1
            raise
        p.relocations += 1
        p.relocated = True
        # a leaning block falls onto a face when let go: found again, not tracked
        return self.eyes.locate_moved(p, T, o.class_name, track=o.face != LEANING)

    def slide(self, p: TargetProgress, o: BlockObservation, why: Exception):
        """Push ``p``'s block, lying by the box where its relocation's grasp is out of reach
        (``why``), straight away from the box (:meth:`Skills.slide`): within the slide budget
        (``recovery.slides``), if the push is in reach and the spot it pushes the block to
        keeps clear of the other blocks.  The block is then located where it was pushed (not
        tracked: a block pushed on a corner turns).  None if it is not pushed."""
        c = self.c
        if p.slides >= c.r.slides or not self.near_box(o):
            return None
        p.slides += 1
        try:
            plan = c.skills.slide_plan(o)
        except SkillError:
            return None
        xy = Skills.centre_xy(o) + plan.distance * plan.d[:2]
        if not self.landing_clear(o, xy, reach(o.class_name)):
            return None
        c.log(
            "RELOCATE",
            p.label,
            f"not possible: {why}; pushed {plan.distance * 1e3:.0f} mm away from the box, "
            f"to ({xy[0]:.3f}, {xy[1]:.3f})",
        )
        return self.eyes.locate_moved(p, c.skills.slide(o, plan), o.class_name)

    def push_apart(self, p: TargetProgress, o: BlockObservation, plan):
        """Push ``p``'s block, on the table so near another block that the open pads of every
        vertical grasp of its pick ``plan`` (:meth:`Skills.pick_plan`) come down onto that one
        (:meth:`Skills.crowding`), clear of it:
        along the other block's side, across the line between their footprint centres (the
        side toward the other block has no room for the pads that push), ``slide_distance``
        (:meth:`Skills.slide`), whichever way is in reach, starts clear of every other block
        known and puts the block where it keeps clear of them; within
        ``recovery.pushes_apart``.  The block is then located where it was pushed (not
        tracked: a block pushed on a corner turns).  None if it is not pushed."""
        c = self.c
        if p.pushes_apart >= c.r.pushes_apart or self.above_table(o) >= _ON_BLOCK:
            return None
        other = c.skills.crowding(o, plan=plan)
        if other is None:
            return None
        mine = Obstacle.of_block(o.class_name, o.T_world_block)
        u = mine.xy - other.xy
        if np.linalg.norm(u) < 1e-6:
            return None
        u = u / np.linalg.norm(u)
        for d in (np.array([-u[1], u[0]]), np.array([u[1], -u[0]])):
            try:
                plan = c.skills.slide_plan(o, away=d)
            except SkillError:
                continue
            xy = Skills.centre_xy(o) + plan.distance * plan.d[:2]
            start = LinePath(lifted(plan.T_start, c.skills.s.approach_height), plan.T_start)
            if self.landing_clear(o, xy, reach(o.class_name)) and c.motion.path_clear(
                start, Carried.gripper(0.0), 0.0, mine.near, ends=True
            ):
                break
        else:
            return None
        p.pushes_apart += 1
        c.log(
            "RELOCATE",
            p.label,
            f"every grasp's pads would come down on the block at ({other.xy[0]:.3f}, "
            f"{other.xy[1]:.3f}): pushed {plan.distance * 1e3:.0f} mm along it, "
            f"to ({xy[0]:.3f}, {xy[1]:.3f})",
        )
        return self.eyes.locate_moved(p, c.skills.slide(o, plan), o.class_name)

    def above_table(self, o: BlockObservation) -> float:
        """How far (m) ``o``'s resting plane lies above the table: 0 for a block on the
        table, the height of the block below for a block lying on another (a heap); 0 for a
        block resting on no face (leaning on another: its lowest edge is on the table)."""
        if o.face == LEANING:
            return 0.0
        face = BLOCK_CLASSES[o.class_name].resting_face(o.face)
        return float(o.T_world_block.translation[2] - self.c.table_z - face.height)

    def clear_heaps(self, rounds: int = 8) -> None:
        """Blocks lying on others (resting ``_ON_BLOCK`` or more above the table) and blocks
        leaning on others (resting on no face), the highest first: each carried to a free spot
        on the table, keeping its pose in the grasp (a block off a heap is lowered onto the
        table; a leaning one is put down with its low edge on the table and, let go, falls
        onto a face), and the table perceived again from home, ``rounds`` times at most.  A
        block whose carry failed is not tried again where it was (within ``_SAME_SPOT``).
        The blocks below and beside are then seen whole, every block rests on a face, and no
        skill acts on a block something lies or leans on (one left leaning is put down in its
        target's run)."""
        c = self.c
        failed: list[np.ndarray] = []
        for _ in range(rounds):
            unsettled = [
                o
                for o in c.world.observations
                if (o.face == LEANING or self.above_table(o) >= _ON_BLOCK)
                and all(xy_dist(o, f) > _SAME_SPOT for f in failed)
            ]
            if not unsettled:
                return
            o = max(unsettled, key=lambda x: x.T_world_block.translation[2])
            leaning = o.face == LEANING
            how = "leaning" if leaning else "on another block"
            done = self._carry_aside(
                o, f"{o.class_name} ({how})", "LAY_DOWN" if leaning else "UNHEAP"
            )
            if done is None:
                failed.append(o.T_world_block.translation.copy())
            self.eyes.perceive_from_home(
                "after a leaning block laid down" if leaning else "after a block off a heap",
                must_reach=False,
            )

    def clear_build_area(self) -> None:
        """Move every block lying where a target will stand to a free spot first."""
        c = self.c
        targets = c.book.targets
        for o in list(c.world.observations):
            r = reach(o.class_name)
            at = o.T_world_block.translation[:2]
            if not any(
                np.linalg.norm(at - t.T_world_block.translation[:2])
                < r + footprint_radius(t.class_name) + 0.01
                for t in targets
            ):
                continue
            label = f"{o.class_name} (in the build area)"
            T = self._carry_aside(o, label, "CLEAR")
            if T is not None:
                c.world.track(o, self.eyes.locate(o.class_name, T, label, track=True))

    def _carry_aside(self, o: BlockObservation, label: str, state: str) -> pin.SE3 | None:
        """Carry ``o``, keeping its face, to a free spot on the table (onto the table: a block
        lying on another is lowered by its plane's height); the commanded pose, or None when
        there is no spot or the move fails (logged as ``state``; after a protective stop the
        gripper lets go)."""
        c = self.c
        spot = self.spot(o)
        try:
            if spot is None:
                raise SkillError("no free spot")
            c.log(state, label, f"from {xy_text(o)} to ({spot[0]:.3f}, {spot[1]:.3f})")
            held = c.skills.pick(o, strict=False)
            T = c.skills.relocated_pose(o, spot)
            rise = self.above_table(o)
            if rise >= _ON_BLOCK:
                T = pin.SE3(T.rotation, T.translation - [0.0, 0.0, rise])
            return c.skills.place(held, T, symmetric=False)
        except (SkillError, MotionError) as exc:
            c.log(state, label, f"failed: {str(exc)[:160]}")
            if isinstance(exc, ProtectiveStop):
                let_go(c, label, exc)
            return None


def reach(name: str) -> float:
    """Half the largest extent of a block of class ``name``, studs included (m)."""
    block = BLOCK_CLASSES[name]
    return 0.5 * float(max(block.size[0], block.size[1], block.height))
