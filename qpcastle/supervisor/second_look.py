"""A second look: a block read as one of two look-alikes by a small margin is looked at again
from the wrist camera, straight above it and close.

The fixed camera sees the table from about a metre at a slant: what tells a chamfered block from
a plain one of its size, or a filleted one from a twin-filleted one (the top's profile, the
edge heights), may be hidden behind a neighbour or lost in the depth noise, which grows with
the square of the range.  The registration says so: its reading names the best other class
and the margin between the two (:attr:`BlockObservation.class_margin`).  When that margin is
below ``second_look_margin`` and the other class is a look-alike (the same box), the arm takes
the wrist camera over the block (the tcp ``second_look_height`` above the table, the camera
looking down; yaws tried in quarter turns until one is reachable), the wrist frame is read
without the detector (its network is trained on the fixed camera's view; registration on the
close, low-noise points needs none) and without the colour split (the arm right above the
block casts its shadow across it, and a cast shadow moves the rendered chromaticity by up to
0.13, more than the split's same-colour bound: one red block split in two), and the reading
nearest the block replaces the first one when it is the more decisive (a larger margin, from
a search that compared classes).  Each block is looked at once.  The compute
is charged to the robot's clock, the move is a move; a cell without a wrist camera reads as
before.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES
from ..perception.heaps import supports
from ..perception.service import VisionService, similar_classes
from ..perception.types import BlockObservation
from .context import Context
from .motion import MotionError
from .skills import Skills

__all__ = ["SecondLook"]

#: The wrist's reading is the block's when its centre lies this near the first reading's (m).
_SAME_BLOCK = 0.03
#: A wrist reading replaces the first only if it covers this much of the template it sees.
_MIN_COVERAGE = 0.8


def _top(o: BlockObservation) -> float:
    """The highest world z (m) of ``o``'s box, studs included."""
    return float(BLOCK_CLASSES[o.class_name].box_points(o.T_world_block)[:, 2].max())


def _over(x: BlockObservation, o: BlockObservation, table_z: float) -> bool:
    """Whether block ``x`` lies over block ``o``: resting on it (:func:`supports`), or its
    centre within ``o``'s footprint and its top above ``o``'s (a block leaning on it)."""
    if supports(o, x, table_z):
        return True
    reach = 0.5 * float(max(BLOCK_CLASSES[o.class_name].size[:2]))
    d = float(np.linalg.norm(Skills.centre_xy(x) - Skills.centre_xy(o)))
    return d < reach and _top(x) > _top(o) + 0.01


class SecondLook:
    """Second looks for the supervisor, on the shared :class:`Context`."""

    def __init__(self, ctx: Context):
        self.c = ctx
        self._looked: set[int] = set()  # the tracks (or observations) already looked at
        self._vision: VisionService | None = None

    def _key(self, o: BlockObservation) -> int:
        tr = self.c.world.track_of(o)
        return id(tr) if tr is not None else id(o)

    def wanted(self, o: BlockObservation, others: list[BlockObservation] = ()) -> bool:
        """Whether ``o`` asks for a second look: a wrist camera, a margin below
        ``second_look_margin`` to a look-alike, a class the task may use, nothing of
        ``others`` (the blocks seen with it) over it (a look from above sees less of a block
        under another, not more), not looked at yet."""
        c = self.c
        if c.wrist is None or o.runner_up is None or o.class_margin >= c.s.second_look_margin:
            return False
        if o.runner_up not in similar_classes(o.class_name):
            return False
        book = c.book
        if book is not None and not (book.possible(o.class_name) or book.possible(o.runner_up)):
            return False
        if any(x is not o and _over(x, o, c.table_z) for x in others):
            return False
        return self._key(o) not in self._looked

    def view_poses(self, o: BlockObservation) -> list[pin.SE3]:
        """The tcp poses of a look at ``o``: above its centre at ``second_look_height`` over
        the table, tool z down, in quarter-turn yaws from the block's own."""
        c = self.c
        x, y = Skills.centre_xy(o)
        z = c.table_z + c.s.second_look_height
        R = o.T_world_block.rotation
        yaw0 = float(np.arctan2(R[1, 0], R[0, 0]))
        down = np.diag([1.0, -1.0, -1.0])
        return [
            pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, yaw0 + k * np.pi / 2) @ down, np.array([x, y, z]))
            for k in range(4)
        ]

    def look(self, o: BlockObservation, label: str = "") -> BlockObservation:
        """``o`` looked at again from the wrist camera: the reading nearest it in the wrist
        frame when that is more decisive, else ``o`` (also when no view pose is reachable or
        the wrist sees nothing there)."""
        c = self.c
        self._looked.add(self._key(o))
        goal = next(
            (q for q in map(c.motion.goal_configuration, self.view_poses(o)) if q is not None),
            None,
        )
        what = f"{o.class_name} (margin {o.class_margin:.2f} to {o.runner_up})"
        if goal is None:
            c.log("SECOND_LOOK", label, f"{what}: no reachable view pose")
            return o
        try:
            c.motion.joint_move(goal, note="second look")
        except MotionError as exc:
            c.log("SECOND_LOOK", label, f"{what}: view pose not reached ({exc})")
            return o
        if self._vision is None:
            v = c.vision
            split = v.settings.colour_split.model_copy(update={"enabled": False})
            settings = v.settings.model_copy(update={"colour_split": split})
            self._vision = VisionService(v.robot, v.workcell, settings=settings)
        frame = c.clock.capture(c.wrist)
        q, w = c.arm.joint_positions(), c.arm.gripper_width()
        seen = c.clock.perceive(self._vision.observe, frame, q, w)
        p = Skills.centre_xy(o)
        near = [s for s in seen if np.linalg.norm(Skills.centre_xy(s) - p) < _SAME_BLOCK]
        if not near:
            c.log("SECOND_LOOK", label, f"{what}: the wrist camera sees no block there")
            return o
        new = min(near, key=lambda s: float(np.linalg.norm(Skills.centre_xy(s) - p)))
        verdict = f"{new.class_name}/{new.face} (margin {new.class_margin:.2f} to {new.runner_up})"
        # the wrist settles between the two look-alikes, on a clean fit that compared them
        clean = new.fitness >= c.s.verify_min_fitness and new.coverage >= _MIN_COVERAGE
        if (
            new.class_name not in (o.class_name, o.runner_up)
            or not clean
            or not np.isfinite(new.class_margin)
            or new.class_margin <= o.class_margin
        ):
            c.log("SECOND_LOOK", label, f"{what}: the wrist reads {verdict}, not clearer: kept")
            return o
        c.log("SECOND_LOOK", label, f"{what} -> {verdict}")
        found = c.world.track(o, new)
        self._looked.add(self._key(found))
        return found

    def settle(self, seen: list[BlockObservation], label: str = "") -> list[BlockObservation]:
        """``seen`` with every reading that asks for a second look (:meth:`wanted`) looked at
        again, the most ambiguous first."""
        out = list(seen)
        order = sorted(range(len(out)), key=lambda i: out[i].class_margin)
        for i in order:
            if self.wanted(out[i], out):
                out[i] = self.look(out[i], label)
        return out
