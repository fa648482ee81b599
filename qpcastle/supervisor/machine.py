"""The supervisor's state machine: runs one task (A1-A4) from camera frames, joint states and
the gripper's width, and nothing else.

States and transitions (one block after the other, bottom-up for a castle)::

    HOME -> PERCEIVE -> PLAN -> CLEAR (blocks lying where a target will stand) ->
    for each target:
        [RELOCATE -> LOCATE]     block within the vertical-only zone or near the box
        [REORIENT -> LOCATE]*    until upright (one turn, then look again; a block taken
                                 for another class is re-identified, REIDENTIFY)
        PICK -> PLACE (transport, place, release, retreat) -> VERIFY
            VERIFY ok -> DONE; off -> RETRY from the measured pose (re-pick and place)
            a skill failed -> RETRY: RELEASE what is held, PERCEIVE, try again
        a target runs out of attempts -> FAILED (reason recorded); the run goes on with the
        targets that do not stand on it
    -> END (the task's time ends here) -> HOME

Every perception's compute time is spent on the robot's clock too (the arm holds still while
the camera frame is processed), so ``total_sim_s`` is what a run would take on a robot.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES
from ..model.workcell import Workcell
from ..perception.service import VisionService
from ..perception.types import BlockObservation
from .config import RunConfig
from .interfaces import ArmInterface, CameraInterface
from .motion import Motion, MotionError
from .planner import Target, assign, footprint_radius, free_spot, task_targets
from .report import BlockOutcome, EventLog
from .skills import SkillError, Skills, reorientation_plans, tipping_turns
from .verify import measure_block

__all__ = ["Supervisor", "TaskResult"]


@dataclass
class TaskResult:
    """Outcome of :meth:`Supervisor.run`: per-target outcomes and KPIs (s)."""

    blocks: list[BlockOutcome]
    perception_s: float
    motion_s: float
    total_sim_s: float
    wall_s: float

    @property
    def success(self) -> bool:
        return bool(self.blocks) and all(b.status == "done" for b in self.blocks)


class Supervisor:
    """Runs the configured task.

    Args:
        cfg: the run configuration; workcell: the cell; arm, camera: the robot's interfaces;
        motion: motion primitives on ``arm``; vision: the perception service;
        targets: castle targets (validated design) or None for A1-A3 (built from what is seen);
        log: the event log; q_home: the joint configuration to start and end at.
    """

    def __init__(
        self,
        cfg: RunConfig,
        workcell: Workcell,
        arm: ArmInterface,
        camera: CameraInterface,
        motion: Motion,
        vision: VisionService,
        targets: list[Target] | None,
        log: EventLog,
        q_home: np.ndarray,
        open_width: float,
    ):
        self.cfg = cfg
        self.s = cfg.supervisor
        self.workcell = workcell
        self.arm = arm
        self.camera = camera
        self.motion = motion
        self.vision = vision
        self.skills = Skills(motion, workcell, self.s.skills, open_width)
        self.targets = targets
        self.log = log
        self.q_home = np.asarray(q_home, dtype=float)
        self.perception_s = 0.0
        self.observations: list[BlockObservation] = []
        self.placed: list[Target] = []
        self.outcomes: list[BlockOutcome] = []
        self._moved_for_turn: set[int] = set()  # slots relocated once for a turn

    # -- perception ------------------------------------------------------------------------
    def _frame(self):
        return self.camera.capture()

    def _timed(self, fn, *args):
        w0 = time.perf_counter()
        out = fn(*args)
        dt = time.perf_counter() - w0
        self.arm.wait(dt)  # the arm holds still while the frame is processed
        self.perception_s += dt
        return out

    def _nearest(self, p: np.ndarray, radius: float, class_name: str | None = None):
        """The observation (of ``class_name``, if given) nearest to ``p`` in xy, if within
        ``radius`` (m); else None."""
        cands = [o for o in self.observations if class_name in (None, o.class_name)]
        if not cands:
            return None
        d = lambda o: float(np.linalg.norm(o.T_world_block.translation[:2] - p[:2]))  # noqa: E731
        best = min(cands, key=d)
        return best if d(best) <= radius else None

    def _reidentify(self, class_name: str, p: np.ndarray, radius: float):
        """A block of known class seen as another class (a lying block can look like another
        one): the observation nearest ``p`` (within ``radius``, m) measured again with this
        class's templates; None if there is none or the fit is poor."""
        o = self._nearest(p, radius)
        if o is None:
            return None
        m = self._measure(class_name, o.T_world_block, False, float(self.workcell.table.top_z))
        if m is None or m.fitness < self.s.verify_min_fitness:
            return None
        self.observations.remove(o)
        found = m.observation(class_name)
        self.observations.append(found)
        self.log("REIDENTIFY", class_name, f"{o.class_name}/{o.face} -> {class_name}/{m.face}")
        return found

    def _measure(self, class_name, T, expect_upright=True, z_bottom=None):
        """A new frame, and the block of ``class_name`` measured near ``T`` in it."""
        frame = self._frame()
        q, w = self.arm.joint_positions(), self.arm.gripper_width()
        args = (self.vision, frame, q, w, class_name, T, expect_upright, z_bottom)
        return self._timed(measure_block, *args)

    def _in_build(self, o: BlockObservation) -> bool:
        """Whether an observation lies on a placed target's footprint (its rectangle)."""
        p = o.T_world_block.translation[:2]
        for t in self.placed:
            size = BLOCK_CLASSES[t.class_name].size
            d = (p - t.T_world_block.translation[:2]) @ t.T_world_block.rotation[:2, :2]
            if abs(d[0]) <= 0.5 * size[0] and abs(d[1]) <= 0.5 * size[1]:
                return True
        return False

    def perceive(self, label: str = "") -> list[BlockObservation]:
        """Look at the table; the blocks outside the placed targets."""
        self.log("PERCEIVE", label)
        frame = self._frame()
        obs = self._timed(
            self.vision.observe, frame, self.arm.joint_positions(), self.arm.gripper_width()
        )
        self.observations = [o for o in obs if not self._in_build(o)]
        self.log(
            "SEEN",
            label,
            ", ".join(f"{o.class_name}/{o.face}" for o in self.observations) or "nothing",
        )
        return self.observations

    def locate(self, class_name: str, T_predicted: pin.SE3, label: str) -> BlockObservation | None:
        """The block of a known class near where a skill left it: measured in a crop of the
        frame around the prediction (its class's templates, every resting face); if that
        fails, the arm goes home out of the way and the whole table is perceived again."""
        self.log("LOCATE", label)
        m = self._measure(class_name, T_predicted, False, float(self.workcell.table.top_z))
        if m is not None and m.pos_err_mm < 60.0 and m.fitness >= self.s.verify_min_fitness:
            return m.observation(class_name)
        self.motion.home(self.q_home)
        self.perceive(label)
        found = self._nearest(T_predicted.translation, 0.10, class_name)
        if found is not None:
            return found
        return self._reidentify(class_name, T_predicted.translation, 0.08)

    # -- decisions -------------------------------------------------------------------------
    def _needs_relocation(self, o: BlockObservation) -> bool:
        zones = self.workcell.zones
        c = o.T_world_block.translation[:2]
        axis = np.array(self.workcell.mount.position[:2])
        box = self.workcell.box
        near_box = c[1] - footprint_radius(o.class_name) < (
            box.center[1] + box.size[1] / 2 + self.s.box_clearance
        )
        inner = np.linalg.norm(c - axis) < zones.r_vertical_only
        return bool(inner or (near_box and o.face != "upright"))

    def _spot(self, o: BlockObservation, count: int | None = None) -> np.ndarray | None:
        occupied = [
            (x.T_world_block.translation[:2], footprint_radius(x.class_name))
            for x in self.observations
            if x is not o
        ] + [(t.T_world_block.translation[:2], footprint_radius(t.class_name)) for t in self.placed]
        return free_spot(
            o.class_name,
            o.T_world_block.translation[:2],
            occupied,
            self.workcell,
            self.workcell.zones.r_relocate_min,
            self.s.box_clearance + 0.04,
            self.s.spot_clearance,
            self.s.keep_clear,
            count=count,
        )

    # -- one target ------------------------------------------------------------------------
    def _do_target(self, t: Target, o: BlockObservation | None, out: BlockOutcome) -> None:
        failures = 0
        while True:
            if o is None:
                self.motion.home(self.q_home)
                self.perceive(t.label)
                o = self._pick_candidate(t)
                if o is None:
                    out.status, out.reason = "failed", "no block of this class seen"
                    return
            if out.attempts >= self.s.max_attempts or failures >= self.s.max_attempts:
                out.status = "failed"
                out.reason = out.reason or "out of attempts"
                return
            try:
                if self._needs_relocation(o) and not out.relocated:
                    o = self._relocate(t, o, out)
                    continue
                if o.face != "upright":
                    if out.turns >= self.s.max_turns:
                        out.status, out.reason = "failed", "still not upright after the turns"
                        return
                    o = self._turn(t, o, out)
                    continue
                self.log(
                    "PICK",
                    t.label,
                    f"from ({o.T_world_block.translation[0]:.3f}, "
                    f"{o.T_world_block.translation[1]:.3f})",
                )
                out.attempts += 1
                held = self.skills.pick(o)
                self.log("PLACE", t.label, f"gripper {held.width * 1e3:.1f} mm")
                self.skills.place(held, t.T_world_block)
            except (SkillError, MotionError) as exc:
                failures += 1
                out.reason = str(exc)
                self.log("RETRY", t.label, str(exc)[:200])
                self._let_go(t.label)
                self.perceive(t.label)
                o = self._pick_candidate(t, near=o)
                continue
            # VERIFY
            m = self._measure_target(t)
            if m is None:  # the arm may hide the block: look again from home
                self.motion.home(self.q_home)
                m = self._measure_target(t)
            if m is not None:
                out.measured_pos_err_mm = m.pos_err_mm
                out.measured_yaw_err_deg = m.yaw_err_deg
            if m is not None and self._accepted(m):
                out.status = "done"
                out.reason = ""
                self.placed.append(t)
                self.log("DONE", t.label, f"{m.pos_err_mm:.1f} mm, {m.yaw_err_deg:.1f} deg")
                return
            failures += 1
            on_table = t.T_world_block.translation[2] <= self.workcell.table.top_z + 1e-3
            credible = m is not None and m.fitness >= self.s.verify_min_fitness
            if credible and m.pos_err_mm <= 25.0 and (m.face == "upright" or on_table):
                # On the target but off: re-pick it from where the camera sees it.
                out.reason = f"placed {m.pos_err_mm:.1f} mm / {m.yaw_err_deg:.1f} deg off"
                self.log("RETRY", t.label, out.reason)
                o = m.observation(t.class_name)
                continue
            out.reason = "block not found at its target after placing"
            self.log("RETRY", t.label, out.reason)
            self.perceive(t.label)
            o = self._pick_candidate(t)

    def _let_go(self, label: str) -> None:
        """After a failed skill: if the gripper still holds something, put it down where the
        arm is (open), and move up out of the way."""
        if self.arm.gripper_width() < self.skills.open_width - 0.005:
            self.log("RELEASE", label, f"gripper at {self.arm.gripper_width() * 1e3:.1f} mm")
            self.motion.gripper(self.skills.open_width)
        try:
            T = self.motion.tcp_pose()
            z = max(T.translation[2] + 0.10, self.motion.safe_z)
            self.motion.line(pin.SE3(T.rotation, np.r_[T.translation[:2], z]))
        except MotionError:
            pass

    def _clear_build_area(self, targets: list[Target]) -> None:
        """Move every block lying where a target will stand to a free spot first."""
        for o in list(self.observations):
            block = BLOCK_CLASSES[o.class_name]
            r = 0.5 * max(block.size[0], block.size[1], block.height)
            p = o.T_world_block.translation[:2]
            if not any(
                np.linalg.norm(p - t.T_world_block.translation[:2])
                < r + footprint_radius(t.class_name) + 0.01
                for t in targets
            ):
                continue
            label = f"{o.class_name} (in the build area)"
            spot = self._spot(o)
            try:
                if spot is None:
                    raise SkillError("no free spot")
                self.log("CLEAR", label, f"to ({spot[0]:.3f}, {spot[1]:.3f})")
                T = self.skills.relocate(o, spot)
            except (SkillError, MotionError) as exc:
                self.log("CLEAR", label, f"failed: {str(exc)[:160]}")
                continue
            found = self.locate(o.class_name, T, label)
            self.observations = [x for x in self.observations if x is not o]
            if found is not None and found not in self.observations:
                self.observations.append(found)

    def _relocate(self, t: Target, o: BlockObservation, out: BlockOutcome):
        spot = self._spot(o)
        if spot is None:
            raise SkillError("no free spot to relocate to")
        self.log("RELOCATE", t.label, f"to ({spot[0]:.3f}, {spot[1]:.3f})")
        T = self.skills.relocate(o, spot)
        out.relocated = True
        return self.locate(o.class_name, T, t.label)

    def _turn(self, t: Target, o: BlockObservation, out: BlockOutcome):
        """One re-orientation turn: the first turn of the shortest plans, in order, until one
        has a reachable tilted grasp; none: relocate (once) and plan again there."""
        plans = self._turn_plans(o)
        if not plans:
            raise SkillError(f"no turn sequence from face {o.face}")
        tried = set()
        for plan in plans:
            turn = plan[0]
            key = (turn.axis, np.sign(turn.angle))
            if key in tried:
                continue
            tried.add(key)
            try:
                options = self.skills.turn_poses(o, turn)
            except SkillError:
                continue
            self.log(
                "REORIENT",
                t.label,
                f"{o.face} -> {turn.face}: {np.rad2deg(turn.angle):+.0f} deg about "
                f"{'xyz'[turn.axis]}",
            )
            out.turns += 1
            T = self.skills.turn(o, turn, options)
            return self.locate(o.class_name, T, t.label)
        if t.slot not in self._moved_for_turn:
            self._moved_for_turn.add(t.slot)
            return self._relocate_for_turn(t, o, out)
        raise SkillError("no reachable tilted grasp for any turn")

    def _turn_plans(self, o: BlockObservation) -> list:
        """The shortest turn sequences to upright; if there is none, the tipping turns (one
        each: the block settles by itself)."""
        block = BLOCK_CLASSES[o.class_name]
        R = o.T_world_block.rotation
        w = self.s.skills.max_width
        return reorientation_plans(block, R, w) or [[x] for x in tipping_turns(block, R, w)]

    def _turn_reachable(self, o: BlockObservation) -> bool:
        for plan in self._turn_plans(o):
            try:
                self.skills.turn_poses(o, plan[0])
                return True
            except SkillError:
                continue
        return False

    def _relocate_for_turn(self, t: Target, o: BlockObservation, out: BlockOutcome):
        """Move a block whose turn is out of reach to a free spot, turned about the vertical
        if need be, where the turn's tilted grasp is reachable and clear of the box."""
        for xy in self._spot(o, count=8):
            for dyaw in (0.0, np.pi / 2, -np.pi / 2, np.pi):
                T = self.skills.relocated_pose(o, xy, dyaw)
                moved = BlockObservation(o.class_name, o.face, T, 1.0, 1.0, 1.0, 0.0, 0)
                if not self._turn_reachable(moved):
                    continue
                self.log(
                    "RELOCATE",
                    t.label,
                    f"to ({xy[0]:.3f}, {xy[1]:.3f}), turned {np.rad2deg(dyaw):+.0f} deg, "
                    "where the turn is reachable",
                )
                T = self.skills.relocate(o, xy, dyaw)
                out.relocated = True
                return self.locate(o.class_name, T, t.label)
        raise SkillError("no reachable tilted grasp for any turn, nor a spot where there is one")

    def _accepted(self, m) -> bool:
        return (
            m.face == "upright"
            and m.fitness >= self.s.verify_min_fitness
            and m.pos_err_mm <= self.s.verify_pos_mm
            and m.yaw_err_deg <= self.s.verify_yaw_deg
        )

    def _measure_target(self, t: Target, frames: int = 5):
        """The placed block measured at its target; when the first frame finds it out of
        tolerance, ``frames`` frames and the one with the median yaw error (depth noise
        differs per frame; the yaw of a small square block is loosely determined by one)."""
        self.log("VERIFY", t.label)
        found = []
        for _ in range(frames):
            m = self._measure(t.class_name, t.T_world_block)
            if m is None:
                break
            found.append(m)
            if self._accepted(m):
                if len(found) == 1:
                    return m
        if not found:
            return None
        found.sort(key=lambda m: m.yaw_err_deg)
        return found[len(found) // 2]

    def _pick_candidate(self, t: Target, near: BlockObservation | None = None):
        if near is not None:
            p = near.T_world_block.translation
            o = self._nearest(p, 0.15, near.class_name) or self._reidentify(t.class_name, p, 0.06)
            if o is not None:
                return o
        return assign([t], self.observations).get(t.slot)

    # -- the run ---------------------------------------------------------------------------
    def run(self) -> TaskResult:
        """Run the task to its end (or until interrupted: KeyboardInterrupt propagates after
        the outcomes so far are kept in :attr:`outcomes`)."""
        wall0 = time.perf_counter()
        t0 = self.arm.time()
        self.log("HOME")
        self.motion.joint_move(self.q_home)
        self.perceive()
        self.log("PLAN", "", f"{self.cfg.task.kind}")
        if self.targets is None:
            names = [o.class_name for o in self.observations]
            targets = task_targets(self.cfg.task, names, self.workcell)
        else:
            targets = self.targets
        self._clear_build_area(targets)
        chosen = assign(targets, self.observations)
        self.outcomes = [BlockOutcome(t.slot, t.label, t.class_name) for t in targets]
        failed: set[int] = set()
        for t, out in zip(targets, self.outcomes, strict=True):
            if any(s in failed for s in t.supports):
                out.status, out.reason = "failed", "a block below it failed"
                failed.add(t.slot)
                self.log("FAILED", t.label, out.reason)
                continue
            o = chosen.get(t.slot)
            if o is not None:
                o = self._nearest(o.T_world_block.translation, 0.02, o.class_name) or o
            self._do_target(t, o, out)
            if out.status != "done":
                failed.add(t.slot)
                self.log("FAILED", t.label, out.reason)
        self.log("END")
        return TaskResult(
            self.outcomes,
            self.perception_s,
            self.motion.motion_s,
            self.arm.time() - t0,
            time.perf_counter() - wall0,
        )

    def go_home(self) -> None:
        """Back to the home configuration (after the task; not part of its time)."""
        self.log("HOME")
        try:
            self.motion.home(self.q_home)
        except MotionError as exc:
            self.log("HOME", "", f"not reached: {exc}")
