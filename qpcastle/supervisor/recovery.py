"""Recovery policies that act on the arm: letting go after a failed skill, and the search for a
castle block the perception did not find.

Their budgets are in :class:`~qpcastle.supervisor.config.RecoverySettings`.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..perception.types import BlockObservation
from .context import Context
from .looking import Observer
from .motion import MotionError, ProtectiveStop
from .progress import TargetProgress
from .skills import DescentStopped, SkillError, Skills
from .world import xy_text

__all__ = ["Search", "let_go"]


def let_go(c: Context, label: str, exc: Exception | None = None) -> None:
    """After a failed skill (``exc``): if the gripper still holds something, put it down where
    the arm is (open), and move up out of the way.  After a :class:`ProtectiveStop` the arm
    first backs ``recovery.stop_backoff`` along its approach axis, from where it stopped: a pad
    may be pressed onto a block, and opening there pushes it about.  Then the gripper is
    checked empty (:meth:`Skills.check_empty`; :class:`StillHeld` stops the run): a pad that
    entered a block's open bottom can lift the block with it on the back-off, clamped on the
    finger, and the arm would carry it into the next block it goes for."""
    motion, skills = c.motion, c.skills
    if isinstance(exc, ProtectiveStop):
        c.log("STOP", label, str(exc)[:200])
        try:
            T = motion.tcp_pose()
            motion.line(T * pin.SE3(np.eye(3), np.array([0.0, 0.0, -c.r.stop_backoff])))
        except MotionError:
            pass
    if c.arm.gripper_width() < skills.open_width - 0.005:
        c.log("RELEASE", label, f"gripper at {c.arm.gripper_width() * 1e3:.1f} mm")
        motion.gripper(skills.open_width)
    try:
        T = motion.tcp_pose()
        z = max(T.translation[2] + 0.10, motion.safe_z)
        motion.line(pin.SE3(T.rotation, np.r_[T.translation[:2], z]))
    except MotionError:
        pass
    if isinstance(exc, ProtectiveStop):
        skills.check_empty()


class Search:
    """A castle target whose block is not seen (once per target).  A castle's blocks are the
    design's, so a segment the perception identified as no block (a far block seen from its
    open side fits no template well), and a block seen as a class the design does not have,
    may be it: measured as the target's class, its faces pruned ``search_tolerance`` loosely
    (a far block looks wider than it is), a rough fit (``search_min_fitness``) is enough to
    carry it with a vertical grasp to a free spot 0.3 m nearer the camera, where it is
    located as usual.  A move that fails (the arm lets go) is tried again from a new frame,
    ``recovery.searches`` moves in all (its grasp may miss and push the block); after a
    grasp whose descent was stopped (a pad landed on the block: the rough fit erred across
    its faces), by a grasp closing across the other axis."""

    def __init__(self, ctx: Context, eyes: Observer, spot):
        self.c = ctx
        self.eyes = eyes
        self.spot = spot  # Mover.spot

    def __call__(self, p: TargetProgress) -> BlockObservation | None:
        """The block found and moved nearer the camera, located; None if nothing fits or
        every move failed."""
        c = self.c
        if not c.book.design or p.searched:
            return None
        p.searched = True
        across = None
        for _ in range(c.r.searches):
            o, spot = self._sought(p)
            if o is None:
                return None
            try:
                T_put = c.skills.relocate(o, spot, across=across)
            except (SkillError, MotionError) as exc:
                c.log("SEARCH", p.label, f"failed: {str(exc)[:160]}")
                if isinstance(exc, DescentStopped) and exc.closing is not None:
                    across = exc.closing
                let_go(c, p.label, exc)
                # seen now as its class where the failed move left it, perhaps
                self.eyes.perceive_from_home(p.label)
                found = self.eyes.pick_candidate(p.target, near=o)
                if found is not None:
                    return found
                continue
            # located as it was found: a far block still looks wider than it is
            return self.eyes.locate_moved(p, T_put, reg=self.eyes.loose())
        return None

    def _sought(self, p: TargetProgress):
        """One look: ``p``'s block in a new frame and the spot to move it to, or (None,
        None).  Looked for at the segments no block was accepted for, and where a block of a
        class the design does not have was seen (:attr:`WorldModel.misfits`), farthest from
        the camera first."""
        c, t = self.c, p.target
        frame, _, rejected = self.eyes.observe_all()
        table = c.table_z
        cam = np.asarray(frame.T_world_camera.translation, dtype=float)
        loose = self.eyes.loose()
        rejected = list(rejected) + [
            np.r_[Skills.centre_xy(x), table] for x in c.world.misfits if not c.world.in_build(x)
        ]
        for at in sorted(rejected, key=lambda at: -np.linalg.norm(at[:2] - cam[:2])):
            T = pin.SE3(np.eye(3), np.array([at[0], at[1], table]))
            m = self.eyes.measure(t.class_name, T, False, table, reg=loose)
            if m is None or m.fitness < c.s.search_min_fitness:
                continue
            o = m.observation(t.class_name)
            if np.linalg.norm(o.T_world_block.translation[:2] - at[:2]) > 0.06:
                continue
            toward = (cam[:2] - at[:2]) / np.linalg.norm(cam[:2] - at[:2])
            spot = self.spot(o, near=o.T_world_block.translation[:2] + 0.3 * toward)
            if spot is None:
                return None, None
            c.log(
                "SEARCH",
                t.label,
                f"{t.class_name} ({o.face}) at {xy_text(o)}, fitness "
                f"{m.fitness:.2f}: moved to ({spot[0]:.3f}, {spot[1]:.3f})",
            )
            return o, spot
        return None, None
