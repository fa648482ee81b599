"""Looking: camera frames turned into the belief, and blocks found in them.

:class:`Observer` perceives the whole table (:meth:`Observer.perceive`), measures one block
in a crop of a new frame (:meth:`Observer.measure`), locates a block a skill just moved
(:meth:`Observer.locate`) and re-identifies a block of known class seen as another one; a
reading that cannot tell two look-alikes apart gets a second look from the wrist camera
(:mod:`.second_look`).
Every frame's compute is charged to the robot's clock (:class:`RobotClock`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..perception.frame_check import frame_problem
from ..perception.types import BlockObservation
from .context import Context
from .motion import MotionError
from .planner import Target, assign
from .progress import TargetProgress
from .second_look import SecondLook
from .sight import Sight
from .skills import Skills
from .verify import measure_block
from .world import xy_dist, xy_text

__all__ = ["Observer"]

# a planned block not seen again is still there if points stand this near its centre (m):
# the cells' size and the depth noise's spread
_STANDING = 0.01


class Observer:
    """Perception for the supervisor, on the shared :class:`Context`."""

    def __init__(self, ctx: Context):
        self.c = ctx
        self.second = SecondLook(ctx)

    def frame(self):
        """A new frame that can be read: one that cannot (dead, black, implausibly noisy:
        :func:`frame_problem`) is captured again, a frame period later, up to
        ``recovery.frame_retakes`` times (the last one is used then, logged)."""
        c = self.c
        settings = c.vision.settings.frame_check
        frame = c.clock.capture(c.camera)
        for k in range(c.r.frame_retakes + 1):
            why = frame_problem(frame, settings)
            if not why:
                return frame
            if k == c.r.frame_retakes:
                break
            c.log("RETAKE", "", f"a frame that cannot be read ({why}): captured again")
            frame = c.clock.capture(c.camera)  # the next frame, a frame period later
        c.log("RETAKE", "", f"still no readable frame after {c.r.frame_retakes} retakes ({why})")
        return frame

    def _learn_eye(self, frame) -> None:
        """The camera's centre, from the pose of a frame of the whole table, for frames taken
        while the arm moves (``frames_in_motion``; :mod:`.sight`)."""
        c = self.c
        if not c.s.frames_in_motion:
            return
        eye = frame.T_world_camera.translation
        if c.motion.sight is None:
            snap = lambda: c.clock.snap(c.camera)  # noqa: E731
            c.motion.sight = Sight(snap, eye, c.vision.self_filter)
        else:
            c.motion.sight.eye = np.array(eye, dtype=float)

    def _moving_frame(self, class_name, T):
        """The frame the arm's last move took of ``class_name`` at ``T``, if it took one and
        the arm was out of view of it (:meth:`Sight.usable`); used once."""
        c = self.c
        if c.motion is None:  # a belief with no cell
            return None
        mf, sight = c.motion.seen, c.motion.sight
        if mf is None or sight is None or not mf.shows(class_name, T):
            return None
        c.motion.seen = None
        unread = frame_problem(mf.frame, c.vision.settings.frame_check)
        if unread or not sight.usable(mf):
            why = f"taken on the move, not used: {unread or 'the arm in view'}"
            c.log("FRAME", class_name, why, progress=False)
            return None
        why = f"taken on the move, {mf.rest_s:.2f} s before it ended"
        c.log("FRAME", class_name, why, progress=False)
        return mf

    def measure(
        self,
        class_name,
        T,
        expect_upright=True,
        z_bottom=None,
        rivals=(),
        reg=None,
        track=False,
        frame=None,
        overlap=False,
    ):
        """A new frame (or ``frame``, taken where the arm still is; or the frame the arm's
        last move took of this block on its way, :meth:`_moving_frame`), and the block of
        ``class_name`` measured near ``T`` in it (see :func:`measure_block`; ``reg``: its
        registration settings; ``track``: also from ``T``'s own face).  ``overlap``: its
        compute runs beside the next motion (:class:`RobotClock`); the caller settles the
        clock if the result changes the plan."""
        c = self.c
        mf = self._moving_frame(class_name, T) if frame is None else None
        beside = 0.0
        if mf is not None:  # taken on the move away, once the arm was out of view
            frame, q, w, beside = mf.frame, mf.q, mf.gripper_width, mf.rest_s
        else:
            frame = self.frame() if frame is None else frame
            q, w = c.arm.joint_positions(), c.arm.gripper_width()
        args = (c.vision, frame, q, w, class_name, T, expect_upright, z_bottom, rivals, reg)
        return c.clock.perceive(measure_block, *args, track, overlap=overlap, beside_s=beside)

    def perceive(self, label: str = "") -> list[BlockObservation]:
        """Look at the table; the blocks outside the placed targets.  What stands on the table
        is kept too, seen as a block or not, for free spots."""
        c = self.c
        c.log("PERCEIVE", label)
        frame = self.frame()
        self._learn_eye(frame)
        obs, _, pts = c.clock.perceive(
            c.vision.observe_scene, frame, c.arm.joint_positions(), c.arm.gripper_width()
        )
        foreign = c.book.foreign if c.book is not None else (lambda name: False)
        seen = c.world.perceived(obs, pts, c.motion.motion_s, foreign)
        seen = self.second.settle(seen, label)
        c.log("SEEN", label, ", ".join(f"{o.class_name}/{o.face}" for o in seen) or "nothing")
        return seen

    def perceive_from_home(self, label: str = "", must_reach: bool = True):
        """Home first (the arm out of the camera's view), then :meth:`perceive`.  With
        ``must_reach`` False an arm that cannot go home is logged and the table perceived from
        where it is (else the :class:`MotionError` propagates)."""
        c = self.c
        try:
            c.motion.home(c.q_home)
        except MotionError as exc:
            if must_reach:
                raise
            c.log("HOME", "", f"not reached: {exc}")
        return self.perceive(label)

    def observe_all(self):
        """A new frame: (observations, centres of the segments no block was accepted for)."""
        c = self.c
        frame = self.frame()
        q, w = c.arm.joint_positions(), c.arm.gripper_width()
        obs, rejected = c.clock.perceive(c.vision.observe_all, frame, q, w)
        return frame, obs, rejected

    def loose(self):
        """The vision's registration settings with the faces pruned ``search_tolerance``
        loosely (footprint, height and overhang)."""
        tol = self.c.s.search_tolerance
        return self.c.vision.settings.registration.model_copy(
            update={"extent_tolerance": tol, "overhang_tolerance": tol}
        )

    # -- finding one block -----------------------------------------------------------------
    def locate(
        self, class_name: str, T_predicted: pin.SE3, label: str, reg=None, track: bool = False
    ) -> BlockObservation | None:
        """The block of a known class near where a skill left it: measured in a crop of the
        frame around the prediction (its class's templates, every resting face; ``track``:
        also from the prediction itself, on its face: a block a vertical grasp carried keeps
        its face); if that fails, the arm goes home out of the way and the whole table is
        perceived again.  ``reg``: registration settings of the measurements."""
        c = self.c
        c.log("LOCATE", label)
        m = self.measure(class_name, T_predicted, False, c.table_z, reg=reg, track=track)
        if m is not None and m.pos_err_mm < 60.0 and m.fitness >= c.s.verify_min_fitness:
            return m.observation(class_name)
        self.perceive_from_home(label)
        found = c.world.nearest(T_predicted.translation, 0.10, class_name)
        if found is not None:
            return found
        return self.reidentify(class_name, T_predicted.translation, 0.12, reg)

    def locate_moved(
        self,
        p: TargetProgress,
        T_predicted: pin.SE3,
        class_name: str | None = None,
        reg=None,
        track: bool = False,
    ) -> BlockObservation | None:
        """:meth:`locate` for ``p``'s block, which a skill just moved (as ``class_name``,
        default the target's class): where it should now be is where it was last seen, if it
        is not found."""
        self.c.world.saw_at(p.slot, T_predicted)
        return self.locate(class_name or p.target.class_name, T_predicted, p.label, reg, track)

    def reidentify(self, class_name: str, p: np.ndarray, radius: float, reg=None):
        """A block of known class seen as another class (a lying block can look like another
        one): the observations within ``radius`` (m) of ``p``, nearest first (three at most),
        measured again with this class's templates; the first that fits well, else None."""
        near = self.c.world.within(p, radius)
        return self.remeasure_as(class_name, near, p, class_name, reg)

    def remeasure_as(self, class_name: str, cands: list, p: np.ndarray, label: str, reg=None):
        """The first of ``cands`` (nearest ``p`` first, three at most) that, measured with
        ``class_name``'s templates in a new frame, fits well and (if it was seen as another
        class) better than its own class's templates on the same crop, unless more blocks
        are seen as that class than there are targets for it: it replaces its observation.
        (A block partly hidden, or a long one seen as a shorter class, may fit the other
        class better; while that class has more blocks seen than targets, one of them is a
        misread block, and its own class is no rival.)"""
        c = self.c
        book = c.book
        for o in sorted(cands, key=lambda o: xy_dist(o, p))[:3]:
            own = (
                o.class_name != class_name
                and book.possible(o.class_name)
                and not book.surplus(o.class_name, c.world.observations)
            )
            rivals = (o.class_name,) if own else ()
            m = self.measure(class_name, o.T_world_block, False, c.table_z, rivals, reg)
            if m is None or m.fitness < c.s.verify_min_fitness or m.class_name != class_name:
                continue
            found = c.world.track(o, m.observation(class_name))
            c.log("REIDENTIFY", label, f"{o.class_name}/{o.face} -> {class_name}/{m.face}")
            return found
        return None

    def pick_candidate(self, t: Target, near: BlockObservation | None = None):
        """The block to work on for ``t``: the one seen nearest ``near`` (its class within
        0.15 m, or re-identified as ``t``'s class within 0.12 m), else the assignment's
        choice among all seen."""
        if near is not None:
            p = near.T_world_block.translation
            o = self.c.world.nearest(p, 0.15, near.class_name) or self.reidentify(
                t.class_name, p, 0.12
            )
            if o is not None:
                return o
        return assign([t], self.c.world.observations).get(t.slot)

    # -- a planned block at the start of its target ----------------------------------------
    def stands(self, seen: BlockObservation) -> bool:
        """Whether the last perception found points standing within ``_STANDING`` of the
        centre of ``seen``."""
        return self.c.world.stands_near(Skills.centre_xy(seen), _STANDING)

    def seen_again(self, p: TargetProgress, seen: BlockObservation) -> BlockObservation | None:
        """What a target planned with the observation ``seen`` starts from: the block of its
        class the last perception saw within 2 cm of it; else ``seen`` if points still stand
        there, judged on a new frame if the arm has moved since the last one (another target
        may have taken that block, and a stale frame still shows it); else None (it looks
        for its block)."""
        world = self.c.world

        def again() -> BlockObservation | None:
            return world.nearest(seen.T_world_block.translation, 0.02, seen.class_name)

        o = again()
        if o is None and self.stands(seen) and self.c.motion.motion_s > world.perceived_at:
            self.perceive(p.label)
            o = again()
        if o is not None:
            return o
        if self.stands(seen):  # a block the camera missed there
            return seen
        self.c.log("LOCATE", p.label, f"nothing stands where it was seen, at {xy_text(seen)}")
        return None
