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
the camera frame is processed), so ``total_sim_s`` is what a run would take on a robot
(``perception_charge_s`` charges a fixed time per frame instead: repeatable runs).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES
from ..model.workcell import Workcell
from ..perception.service import VisionService, similar_classes
from ..perception.types import BlockObservation
from .clearance import Obstacle, shared_volume
from .config import RunConfig
from ..cell import ArmInterface, CameraInterface
from .motion import Motion, MotionError, ProtectiveStop
from .planner import Target, assign, footprint_radius, free_spot, task_targets
from .report import BlockOutcome, EventLog
from .skills import (
    DescentStopped,
    SkillError,
    Skills,
    StillHeld,
    Unreachable,
    reorientation_plans,
    tipping_turns,
)
from .verify import measure_block

__all__ = ["Supervisor", "TaskResult"]

_NOT_SEEN = "no block of this class seen"  # a target's failure: its block was lost
_BELOW_FAILED = "a block below it failed"
_STOPPED = "the run stopped"
_FINAL = (_BELOW_FAILED, _STOPPED)  # failures not tried again after the last target
_REPICK_MM = 25.0  # a placed block measured this near its target is picked again from there
# A block that may fall or roll when turned where it lies (a long block stood on its end falls
# to either side; a tipping turn lets it roll) is turned only this far (m) further from the
# table's edges than the half (from an end) or the whole (tipping) of its largest extent
# (towers 133: an X1-Y3-Z2 on its end 75 mm from the edge landed 11 mm from it, a tilted
# X2-Y2-Z2-FILLET tipped 74 mm toward the edge, then off it; see Supervisor._turn_edge).
_EDGE_MARGIN = 0.035
_REACH_MOVES = 2  # relocations of a block where its turn is in reach
_REACH_YAW_DEG = 6.0  # and the yaw error (deg) it is to stay in reach with
# turn sequences this long are replaced by a tipping turn (see Supervisor._turn_plans)
_TIP_TURNS = 3
# a block's own points lie within its footprint circle and this much (m): depth noise
_OWN_POINTS = 0.015
# what stands on the table, for free spots: xy cells (m) and the points one must hold
_CELL = 0.005
_CELL_POINTS = 3
_STANDING = 0.01  # a planned block not seen again is still there if points stand this near
# a resting face a block tips off at less tilt than this (deg) counts as an end (it may fall)
_FALL_DEG = 5.0
# moves a castle block not seen is searched for with (the first one's grasp may miss)
_SEARCHES = 2
# after a protective stop, the arm backs this far (m) along its approach axis before it opens
_STOP_BACKOFF = 0.03


def _barely_stands(class_name: str, face: str) -> bool:
    """Whether a block resting on ``face`` tips over at less than ``_FALL_DEG`` of tilt:
    atan(support margin / height of its centre of mass) (X1-Y4-Z1 leaning on its end, 3.7
    deg; every other resting face of every class, 7.4 deg or more)."""
    block = BLOCK_CLASSES[class_name]
    try:
        f = block.resting_face(face)
    except ValueError:  # "unstable", or a face the class does not rest on
        return False
    h = float(f.R_face[2] @ block.com + f.height)
    return bool(np.degrees(np.arctan2(f.margin, h)) < _FALL_DEG)


def _occupied_cells(pts: np.ndarray) -> np.ndarray:
    """Centres (K, 2) of the ``_CELL``-square xy cells holding at least ``_CELL_POINTS`` of
    the world points ``pts`` (N, 3) that stand on the table (lone noisy points do not)."""
    if not len(pts):
        return np.zeros((0, 2))
    ij = np.floor(pts[:, :2] / _CELL).astype(np.int64)
    cells, counts = np.unique(ij, axis=0, return_counts=True)
    return (cells[counts >= _CELL_POINTS] + 0.5) * _CELL


def _longer(name: str) -> tuple[str, ...]:
    """The classes of ``name``'s width (x) and height but longer (y): what a partly seen
    long block may be taken for when it is read as ``name``."""
    ref = BLOCK_CLASSES[name].size
    return tuple(
        n
        for n, b in BLOCK_CLASSES.items()
        if abs(b.size[0] - ref[0]) < 1e-4
        and abs(b.size[2] - ref[2]) < 1e-4
        and b.size[1] > ref[1] + 1e-4
    )


def _distinct(obs: list[BlockObservation], d_min: float = 0.02) -> list[BlockObservation]:
    """One observation per block: of two whose origins lie within ``d_min`` (m, xy) of each
    other, or whose bodies share a fifth of either's volume (one block taken for two classes,
    or seen twice: towers 130, a far tilted X1-Y2-Z2-TWINFILLET fitted at two places 33 mm
    apart along its length), the more confident one."""
    kept: list[BlockObservation] = []
    for o in sorted(obs, key=lambda o: -o.confidence):
        p = o.T_world_block.translation[:2]
        if all(
            np.linalg.norm(p - x.T_world_block.translation[:2]) >= d_min
            and max(
                shared_volume(o.class_name, o.T_world_block, x.class_name, x.T_world_block),
                shared_volume(x.class_name, x.T_world_block, o.class_name, o.T_world_block),
            )
            < 0.2
            for x in kept
        ):
            kept.append(o)
    return [o for o in obs if any(o is x for x in kept)]  # in the order seen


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
        """Every target done (a target dropped as misidentified, re-planned, does not count)."""
        live = [b for b in self.blocks if b.status != "dropped"]
        return bool(live) and all(b.status == "done" for b in live)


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
        motion.obstacles = self._obstacles  # transfers lift only as high as the blocks need
        self.vision = vision
        self.skills = Skills(motion, workcell, self.s.skills, open_width)
        self.targets = targets
        self.log = log
        self.q_home = np.asarray(q_home, dtype=float)
        self.perception_s = 0.0
        self.observations: list[BlockObservation] = []
        self.placed: list[Target] = []
        self.outcomes: list[BlockOutcome] = []
        self._moved_for_turn: set[int] = set()  # slots relocated once off an edge or crowd
        # slots relocated where their turn is in reach, how often (at most _REACH_MOVES)
        self._moved_for_reach: dict[int, int] = {}
        self._stays: set[int] = set()  # slots whose block cannot be relocated: turned in place
        self._slid: set[int] = set()  # slots whose block was pushed away from the box (once)
        self._yaw_read: dict[int, np.ndarray] = {}  # slot: rotation read, off in yaw only
        self._tilt_read: dict[int, float] = {}  # slot: tilt read (deg), off by its tilt only
        self._pushes: dict[int, int] = {}  # tip-over pushes per slot (two, then turns)
        self._targets: list[Target] = []
        self.measured: dict[int, pin.SE3] = {}  # placed slots: pose the camera accepted
        self._last_seen: dict[int, np.ndarray] = {}  # slot: where its block was last seen
        self._confirmed: set[int] = set()  # slots whose block's class was checked upright
        self._confirmed_lying: set[int] = set()  # ... checked lying, before its first turn
        self._searched: set[int] = set()  # castle slots whose block was searched for
        self._turns_from: dict[tuple[int, str], int] = {}  # (slot, face): turns started there
        # slot: (turn axis, direction, block centre xy) of turns the arm refused midway
        self._refused: dict[int, list[tuple[int, float, np.ndarray]]] = {}
        self._scene_xy = np.zeros((0, 2))  # what stood on the table at the last perception
        self._perceived_at = 0.0  # the arm's motion time (s) at the last perception
        self._misfits: list[BlockObservation] = []  # castle: blocks seen as no design class

    # -- perception ------------------------------------------------------------------------
    def _frame(self):
        return self.camera.capture()

    def _timed(self, fn, *args):
        w0 = time.perf_counter()
        out = fn(*args)
        dt = self.s.perception_charge_s or time.perf_counter() - w0
        self.arm.wait(dt)  # the arm holds still while the frame is processed
        self.perception_s += dt
        return out

    def _nearest(self, p: np.ndarray, radius: float, class_name: str | None = None):
        """The observation (of ``class_name``, if given) nearest to ``p`` in xy, if within
        ``radius`` (m); else None."""
        cands = [o for o in self.observations if class_name in (None, o.class_name)]
        if not cands:
            return None
        best = min(cands, key=lambda o: self._dist(o, p))
        return best if self._dist(best, p) <= radius else None

    def _reidentify(self, class_name: str, p: np.ndarray, radius: float, reg=None):
        """A block of known class seen as another class (a lying block can look like another
        one): the observations within ``radius`` (m) of ``p``, nearest first (three at most),
        measured again with this class's templates (``reg``: registration settings); the
        first that fits well, else None."""
        near = [o for o in self.observations if self._dist(o, p) <= radius]
        return self._remeasure_as(class_name, near, p, class_name, reg)

    @staticmethod
    def _xy(o: BlockObservation) -> str:
        x, y = o.T_world_block.translation[:2]
        return f"({x:.3f}, {y:.3f})"

    @staticmethod
    def _dist(o: BlockObservation, p: np.ndarray) -> float:
        return float(np.linalg.norm(o.T_world_block.translation[:2] - p[:2]))

    def _remeasure_as(self, class_name: str, cands: list, p: np.ndarray, label: str, reg=None):
        """The first of ``cands`` (nearest ``p`` first, three at most) that, measured with
        ``class_name``'s templates in a new frame, fits well and (if it was seen as another
        class) better than its own class's templates on the same crop, unless more blocks
        are seen as that class than there are targets for it: it replaces its observation."""
        table = float(self.workcell.table.top_z)
        for o in sorted(cands, key=lambda o: self._dist(o, p))[:3]:
            T = o.T_world_block
            # Against its own class too (an upright X1-Y4-Z2 fits X1-Y2-Z2's templates well),
            # unless that class cannot be in the scene (a castle scene holds the design's) or
            # one block seen as it is not (towers 133: an X1-Y3-Z2 turned upright beside the
            # robot's base, partly hidden, fits the X1-Y2-Z2 templates better; the only
            # X1-Y2-Z2 is seen where it was).
            own = (
                o.class_name != class_name
                and self._possible(o.class_name)
                and not self._surplus(o.class_name)
            )
            rivals = (o.class_name,) if own else ()
            m = self._measure(class_name, T, False, table, rivals, reg)
            if m is None or m.fitness < self.s.verify_min_fitness or m.class_name != class_name:
                continue
            found = self._track(o, m.observation(class_name))
            self.log("REIDENTIFY", label, f"{o.class_name}/{o.face} -> {class_name}/{m.face}")
            return found
        return None

    def _surplus(self, name: str) -> bool:
        """Whether more blocks are seen as class ``name`` than there are targets for it not
        done (a failed one's block still lies there; a castle without distractors has no
        more blocks).  An A1-A3 task's targets come from what the first perception saw, so
        there a class counts as surplus only while one of its targets is open (towers 133:
        an X1-Y3-Z2 seen as a second X1-Y2-Z2 while the only X1-Y2-Z2 lay where it was
        seen); once they are all done, a block seen as it is more likely one the first
        perception took for another class (towers 115: the second X1-Y3-Z2-FILLET, first
        seen as an X1-Y2-Z2-TWINFILLET, was seen as a FILLET twice after its relocation and
        re-identified as the TWINFILLET without its own class's templates as a rival)."""
        if self.targets is not None and self.cfg.scene.distractors:
            return False
        open_ = [
            x
            for x, out in zip(self._targets, self.outcomes, strict=True)
            if x.class_name == name and out.status not in ("done", "dropped")
        ]
        if self.targets is None and not open_:
            return False
        return sum(o.class_name == name for o in self.observations) > len(open_)

    def _misidentified(self, t: Target, last: BlockObservation | None, out: BlockOutcome):
        """A1-A3 (targets from what was seen): ``t``'s block, not found as its class, seen now
        as a class that no pending target waits for, where it was (within 25 mm if it was
        never touched; else within half that class's largest extent and 3 cm: a long block
        turned on its end moves by half its length): the first perception misidentified it.
        That observation, or None.  (For per_class, a block of a class that already has its
        target is simply not needed; a single scene holds one block.)"""
        if self.targets is not None or last is None:
            return None
        wanted = self._wanted(t)
        p = last.T_world_block.translation
        for o in self.observations:
            size = BLOCK_CLASSES[o.class_name].size
            r = 0.5 * max(size[0], size[1]) + 0.03 if out.touched else 0.025
            if o.class_name in wanted or self._dist(o, p) > r or not self._possible(o.class_name):
                continue
            return o
        return None

    def _possible(self, name: str) -> bool:
        """Whether a block of class ``name`` can be in the scene: A1-A3, a class with a place
        on the final stand; a castle without distractors, a class of the design."""
        if self.targets is None:
            return name in self.cfg.task.places
        return bool(self.cfg.scene.distractors) or any(t.class_name == name for t in self.targets)

    def _confirm_class(self, t: Target, o: BlockObservation) -> BlockObservation | None:
        """A1-A3, before the first pick of an upright block, its class checked on a new
        frame: against the longer classes of its width and height (:func:`_longer`) and its
        look-alikes, upright, on its footprint rectangle stretched to theirs (a partly seen
        long block taken for a short one: towers 145, an X1-Y3-Z2-FILLET, 95 mm long, read
        as an X1-Y2-Z2-CHAMFER far from the camera; per_class 136, an X1-Y2-Z2-CHAMFER read
        as an X1-Y1-Z2; both picked, placed and accepted where the short class goes, the
        crops of the checks there cut to the short class's footprint); then against its
        look-alikes (the classes of its box size: an X2-Y2-Z2-FILLET on its side looks like
        an upright X2-Y2-Z2), every face of each on one crop.  A lying block read weakly,
        before its first turn (``confirm_lying_below_fitness``), if its class has longer
        ones: against them and its look-alikes, every face of each, on the crop of the
        largest (towers 115: an X1-Y3-Z2-FILLET on its fillet read as an
        X1-Y2-Z2-TWINFILLET, fitness 0.83).  The observation as the class that fits best,
        if that is another class; else None."""
        if self.targets is not None:  # a castle scene holds the design's blocks only
            return None
        table = float(self.workcell.table.top_z)
        alike = tuple(
            n for n in similar_classes(o.class_name) if n != o.class_name and self._possible(n)
        )
        longer = tuple(n for n in _longer(o.class_name) if self._possible(n))
        # the stretched crop first: on the short class's own crop a look-alike may fit the
        # long block's part best (an X1-Y3-Z2-FILLET read as a CHAMFER fitted an X1-Y2-Z2);
        # a lying block: every face of each, on the crop of the largest; not against its
        # look-alikes alone (towers 114: an X2-Y2-Z2 on its side, read at fitness 0.8, was
        # taken for an X2-Y2-Z2-FILLET, and back again before its turn)
        upright = o.face == "upright"
        checks = [(upright, alike + longer)] if longer else []
        if alike and upright:
            checks.append((False, alike))
        for upright, rivals in checks:
            m = self._measure(o.class_name, o.T_world_block, upright, table, rivals)
            if m is None or m.class_name == o.class_name or m.fitness < self.s.verify_min_fitness:
                continue
            self.log("REIDENTIFY", t.label, f"{o.class_name}/{o.face} -> {m.class_name}/{m.face}")
            return m.observation(m.class_name)
        return None

    def _dropped_as_other(self, t: Target, o: BlockObservation, out: BlockOutcome):
        """:meth:`_confirm_class` of ``o``: if it is another class, that observation
        replaces ``o`` and ``t`` is dropped as misidentified (the caller re-plans it);
        returns it, else None."""
        other = self._confirm_class(t, o)
        if other is not None:
            self._track(o, other)
            out.status = "dropped"
            out.reason = f"misidentified: a {other.class_name} (re-planned)"
        return other

    def _search(self, t: Target) -> BlockObservation | None:
        """A castle target whose block is not seen (once per target).  The scene holds
        exactly the design's blocks, so a segment the perception identified as no block (a
        far one seen from its open side: castle 104's upside-down X2-Y2-Z2 at (0.716, 0.449),
        measured from its segment's centroid at fitness 0.92) is measured as ``t``'s class,
        its faces pruned ``search_tolerance`` loosely (a far block looks wider than it is).
        A rough fit (``search_min_fitness``) is enough to carry it with a vertical grasp to a
        free spot 0.3 m nearer the camera, where it is located as usual.  A move that fails
        (the arm lets go) is tried again from a new frame, ``_SEARCHES`` times in all (its
        grasp may miss and push the block).  None if nothing fits or every move failed."""
        if self.targets is None or t.slot in self._searched:
            return None
        self._searched.add(t.slot)
        for _ in range(_SEARCHES):
            o, spot = self._sought(t)
            if o is None:
                return None
            try:
                T_put = self.skills.relocate(o, spot)
            except (SkillError, MotionError) as exc:
                self.log("SEARCH", t.label, f"failed: {str(exc)[:160]}")
                self._let_go(t.label, exc)
                self.motion.home(self.q_home)
                # Seen now as its class, where the failed move left it (castle 122: an
                # upside-down X2-Y2-Z2 found by the search, its grasp closed on nothing; seen
                # the next time, it was no rejected segment any more, and the target failed).
                self.perceive(t.label)
                found = self._pick_candidate(t, near=o)
                if found is not None:
                    return found
                continue
            # Located as it was found: a far block still looks wider than it is (castle
            # 130: an upside-down TWINFILLET moved 0.14 m nearer the camera overhung its
            # footprint by 10.4 mm, over the default 10, and was not found).
            return self._locate_moved(t, T_put, reg=self._loose())
        return None

    def _loose(self):
        """The vision's registration settings with the faces pruned ``search_tolerance``
        loosely (footprint, height and overhang)."""
        tol = self.s.search_tolerance
        return self.vision.settings.registration.model_copy(
            update={"extent_tolerance": tol, "overhang_tolerance": tol}
        )

    def _sought(self, t: Target):
        """One look for :meth:`_search`: ``t``'s block in a new frame and the spot to move it
        to, or (None, None).  Looked for at the segments no block was accepted for, and where
        a block of a class the design does not have was seen (:attr:`_misfits`), farthest
        from the camera first."""
        frame = self._frame()
        q, w = self.arm.joint_positions(), self.arm.gripper_width()
        _, rejected = self._timed(self.vision.observe_all, frame, q, w)
        table = float(self.workcell.table.top_z)
        cam = np.asarray(frame.T_world_camera.translation, dtype=float)
        loose = self._loose()
        # Where a block of no design class was once seen (castle seed 0: an upside-down
        # TWINFILLET in the far corner seen as an X1-Y2-Z1, later not segmented at all).
        rejected = list(rejected) + [
            np.r_[Skills.centre_xy(x), table] for x in self._misfits if not self._in_build(x)
        ]
        for c in sorted(rejected, key=lambda c: -np.linalg.norm(c[:2] - cam[:2])):
            T = pin.SE3(np.eye(3), np.array([c[0], c[1], table]))
            m = self._measure(t.class_name, T, False, table, reg=loose)
            if m is None or m.fitness < self.s.search_min_fitness:
                continue
            o = m.observation(t.class_name)
            if np.linalg.norm(o.T_world_block.translation[:2] - c[:2]) > 0.06:
                continue
            toward = (cam[:2] - c[:2]) / np.linalg.norm(cam[:2] - c[:2])
            spot = self._spot(o, near=o.T_world_block.translation[:2] + 0.3 * toward)
            if spot is None:
                return None, None
            self.log(
                "SEARCH",
                t.label,
                f"{t.class_name} ({o.face}) at {self._xy(o)}, fitness "
                f"{m.fitness:.2f}: moved to ({spot[0]:.3f}, {spot[1]:.3f})",
            )
            return o, spot
        return None, None

    def _false_detection(self, t: Target, last: BlockObservation | None, out) -> bool:
        """A1-A3: the block of ``t`` was seen once, never touched (no grasp, turn or
        relocation), and a new frame finds no points where it was: the first perception saw a
        block that is not there."""
        if self.targets is not None or last is None:
            return False
        if out.touched:
            return False
        if self._nearest(last.T_world_block.translation, 0.04) is not None:
            return False
        table = float(self.workcell.table.top_z)
        return self._measure(t.class_name, last.T_world_block, False, table) is None

    def _wanted(self, t: Target) -> set[str]:
        """Classes of the targets other than ``t`` that are still pending."""
        return {
            x.class_name
            for x, out in zip(self._targets, self.outcomes, strict=True)
            if x is not t and out.status not in ("done", "failed", "dropped")
        }

    def _replan(self, dropped: Target, o: BlockObservation) -> Target:
        """After ``dropped`` was found to be a block of another class ``o.class_name``: the
        pending targets of the dropped class above it move down one (standing on what it
        stood on), and a new target for ``o``'s class is appended (on top of its tower)."""
        self._lower_above(dropped)
        t = self._append_target(o.class_name)
        self.log(
            "PLAN", t.label, f"re-planned: the block taken for {dropped.label} is a {t.class_name}"
        )
        return t

    def _lower_above(self, gone: Target) -> None:
        """The pending targets of ``gone``'s class above it move down one, standing on what it
        stood on (towers: its place stays empty)."""
        step = np.array([0.0, 0.0, BLOCK_CLASSES[gone.class_name].size[2]])
        for i, x in enumerate(self._targets):
            if x.class_name != gone.class_name or x.slot <= gone.slot:
                continue
            if self.outcomes[i].status != "pending":
                continue
            T = x.T_world_block
            sup = tuple(v for s in x.supports for v in (gone.supports if s == gone.slot else (s,)))
            self._targets[i] = Target(
                x.slot, x.class_name, pin.SE3(T.rotation, T.translation - step), sup, x.label
            )

    def _append_target(self, name: str) -> Target:
        """A new A1-A3 target for a block of class ``name``: its class's place (towers: on
        top of its class's tower)."""
        same = [
            x
            for x, out in zip(self._targets, self.outcomes, strict=True)
            if x.class_name == name and out.status != "dropped"
        ]
        k = len(same)
        T = task_targets(self.cfg.task, [name] * (k + 1), self.workcell)[-1].T_world_block
        below = (same[-1].slot,) if same and self.cfg.task.kind == "towers" else ()
        t = Target(len(self._targets), name, T, below, f"{name}#{k}")
        self._targets.append(t)
        self.outcomes.append(BlockOutcome(t.slot, t.label, name))
        return t

    def _lost(self) -> list[tuple[Target, BlockOutcome]]:
        """The targets that failed because their block was not found."""
        return [
            (x, out)
            for x, out in zip(self._targets, self.outcomes, strict=True)
            if out.status == "failed" and out.reason == _NOT_SEEN
        ]

    def _never_there(self) -> None:
        """A1-A3: the table shows no block outside the placed ones after the last target, so
        a target whose block was not found ("no block of this class seen") and never picked
        had none: the first perception saw a block that is not there, or took part of
        another block for one (it is dropped, not failed).  A block that was picked or
        relocated was carried, held within its width, so it exists: lost, it stays failed (it
        may lie where the camera does not see it).  So does one whose relocation grasp closed
        on nothing: the block was seen where the grasp went, and not after it (towers 125,
        140 and 148: a pad touching it on the way down, or landing on it, shot the block off
        the table; they had been reported as successes).  A turn's hold proves less (a turned
        "block" of towers seed 134 was the end of another one)."""
        for x, out in self._lost():
            if out.relocations and not out.carried:
                out.reason = (
                    "lost at its relocation: seen where the grasp went, not after it (off the "
                    "table?)"
                )
                self.log("FAILED", x.label, out.reason)
            elif not out.carried:
                out.status = "dropped"
                out.reason = "no such block: the table is clear after the last target"
                self.log("PLAN", x.label, out.reason)

    def _found_again(self) -> list[BlockObservation]:
        """A1-A3 after the last target: the failed targets whose block never reached its
        place (never held at a pick) and is seen again as its class within 6 cm of where it
        was last seen (their observations are returned):
        - lost ("no block of this class seen") after the arm had held or turned it: the
          camera had missed it there (towers 143: an X1-Y2-Z2-TWINFILLET relocated to
          (0.902, 0.322), 1.3 m from the camera, was neither detected nor re-identified in
          two frames, and was seen upside down where it had been put after the last target);
        - failed on the table, e.g. out of turns (towers 107: an X1-Y4-Z1 pushed twice and
          turned three times, still on a side): it starts again, its turns and pushes
          counted anew.
        Not a lost one never held nor turned (its "block" may have been part of another),
        nor one that failed because the run stopped or a block below it failed.  Each is
        dropped ("tried again") and planned once more as a new target (its class's place;
        towers: the top of its tower, which went on without it): the one look after the last
        target is the only time this happens."""
        found: list[BlockObservation] = []
        for x, out in zip(self._targets, self.outcomes, strict=True):
            if out.status != "failed" or out.held or self._unproven(out):
                continue
            if out.reason.startswith(_FINAL) or x.slot not in self._last_seen:
                continue
            o = self._nearest(self._last_seen[x.slot], 0.06, x.class_name)
            if o is None or any(o is f for f in found):
                continue
            out.status = "dropped"
            out.reason = f"tried again after the last target, seen at {self._xy(o)}: {out.reason}"
            self.log("PLAN", x.label, out.reason)
            found.append(o)
        return found

    def _lost_was(self, o: BlockObservation) -> None:
        """A block no target accounts for, seen after the last target, while a target's block
        was lost ("no block of this class seen"): that block, taken for another class.  Of
        the lost targets that were turned (while it lay on a shaped face), or last seen within
        half the two blocks' largest extents and 2 cm of it (towers 137: the end of a lying
        X1-Y2-Z2-CHAMFER, seen as an upright X1-Y1-Z2 whose grasp closed at 45.7 mm; towers
        115: an X1-Y3-Z2-FILLET taken for an X1-Y2-Z2-TWINFILLET, relocated by a grasp
        across its width, which the two classes share), the nearest is dropped as
        misidentified; the new block is planned as what it is now."""
        near = self._extent(o) + 0.02

        def could_be(x: Target, out: BlockOutcome) -> bool:
            if out.turns:
                return True
            return self._dist(o, self._last_seen[x.slot]) <= near + self._extent(x)

        lost = [
            (x, out) for x, out in self._lost() if x.slot in self._last_seen and could_be(x, out)
        ]
        if not lost:
            return
        x, out = min(lost, key=lambda xo: self._dist(o, self._last_seen[xo[0].slot]))
        out.status = "dropped"
        out.reason = f"misidentified: a {o.class_name} (re-planned)"
        self.log("PLAN", x.label, out.reason)

    @staticmethod
    def _unproven(out: BlockOutcome) -> bool:
        """Whether a target's block was lost ("no block of this class seen") with nothing to
        show it existed: never held within its width, never turned (its "block" may have been
        part of another one)."""
        lost = out.status == "failed" and out.reason == _NOT_SEEN
        return lost and not out.carried and not out.turns

    @staticmethod
    def _extent(x: BlockObservation | Target) -> float:
        """Half the largest extent of a block of ``x``'s class, body only (m)."""
        return 0.5 * float(max(BLOCK_CLASSES[x.class_name].size))

    @staticmethod
    def _reach(name: str) -> float:
        """Half the largest extent of a block of class ``name``, studs included (m)."""
        block = BLOCK_CLASSES[name]
        return 0.5 * float(max(block.size[0], block.size[1], block.height))

    def _unplanned(self) -> list[BlockObservation]:
        """A1-A3 after the last target: the blocks seen now that no target accounts for (not
        seen by the first perception: hidden or missed), to be planned.  A block lying within
        6 cm of where a failed or dropped target's block was last seen is that block (not
        where a lost one, never held nor turned, was: that "block" may have been part of this
        one, see :meth:`_lost_was`; nor, of another class, where a lost one was: it is that
        one misidentified); for per_class only classes without a target count."""
        ended = [
            (self._last_seen[x.slot], x.class_name, out.reason == _NOT_SEEN)
            for x, out in zip(self._targets, self.outcomes, strict=True)
            if out.status in ("failed", "dropped")
            and x.slot in self._last_seen
            and not self._unproven(out)
        ]

        def ended_here(o: BlockObservation) -> bool:
            # a block of another class where a lost one was is that one, misidentified: it is
            # planned as what it is (towers 115)
            return any(
                self._dist(o, p) < 0.06 and not (lost and name != o.class_name)
                for p, name, lost in ended
            )

        have = {x.class_name for x in self._targets}
        new = []
        for o in self.observations:
            if not self._possible(o.class_name) or ended_here(o):
                continue
            if self.cfg.task.kind == "per_class" and o.class_name in have:
                continue
            have.add(o.class_name)
            new.append(o)
        return new

    def _reidentify_unclaimed(self, t: Target, last: BlockObservation | None, out: BlockOutcome):
        """No block of ``t``'s class in sight: the blocks seen as a class that no other
        target still waits for (a misidentified block; for a castle the scene holds exactly
        the design's blocks), and, after the arm turned ``t``'s block, those lying within
        half its largest extent and 3 cm of where it was last seen (towers 133: an X1-Y3-Z2
        turned upright, seen as an X1-Y2-Z2 while an X1-Y2-Z2 target was pending), are
        measured with ``t``'s class templates, nearest to where the block was last seen
        first."""
        wanted = self._wanted(t)
        p = last.T_world_block.translation if last is not None else np.zeros(3)
        near = self._extent(t) + 0.03 if last is not None and out.turns else -1.0
        cands = [
            o for o in self.observations if o.class_name not in wanted or self._dist(o, p) <= near
        ]
        return self._remeasure_as(t.class_name, cands, p, t.label)

    def _measure(
        self, class_name, T, expect_upright=True, z_bottom=None, rivals=(), reg=None, track=False
    ):
        """A new frame, and the block of ``class_name`` measured near ``T`` in it (see
        :func:`measure_block`; ``reg``: its registration settings; ``track``: also from
        ``T``'s own face)."""
        frame = self._frame()
        q, w = self.arm.joint_positions(), self.arm.gripper_width()
        args = (self.vision, frame, q, w, class_name, T, expect_upright, z_bottom, rivals, reg)
        return self._timed(measure_block, *args, track)

    def _in_build(self, o: BlockObservation) -> bool:
        """Whether an observation's footprint overlaps a placed target's by more than 5 mm
        on each side: no other block can stand there, so it is that block, or a part of the
        build taken for another class (towers 109: an X1-Y3-Z2 on its place was seen as an
        X2-Y2-Z2-FILLET centred 21 mm off it, and the arm went to pick it)."""
        seen = Obstacle.of_block(o.class_name, o.T_world_block)
        return any(
            seen.overlaps(Obstacle.of_block(t.class_name, t.T_world_block), 0.005)
            for t in self.placed
        )

    def perceive(self, label: str = "") -> list[BlockObservation]:
        """Look at the table; the blocks outside the placed targets.  What stands on the table
        is kept too (:func:`_occupied_cells`), seen as a block or not, for free spots."""
        self.log("PERCEIVE", label)
        frame = self._frame()
        obs, _, pts = self._timed(
            self.vision.observe_scene, frame, self.arm.joint_positions(), self.arm.gripper_width()
        )
        self.observations = _distinct([o for o in obs if not self._in_build(o)])
        self._scene_xy = _occupied_cells(pts)
        self._perceived_at = self.motion.motion_s
        if self.targets is not None:  # a castle: a class it has no place for is a misreading
            for o in self.observations:
                if not self._possible(o.class_name):
                    p = o.T_world_block.translation
                    self._misfits = [x for x in self._misfits if self._dist(x, p) > 0.03]
                    self._misfits.append(o)
        self.log(
            "SEEN",
            label,
            ", ".join(f"{o.class_name}/{o.face}" for o in self.observations) or "nothing",
        )
        return self.observations

    def locate(
        self, class_name: str, T_predicted: pin.SE3, label: str, reg=None, track: bool = False
    ) -> BlockObservation | None:
        """The block of a known class near where a skill left it: measured in a crop of the
        frame around the prediction (its class's templates, every resting face; ``track``:
        also from the prediction itself, on its face: a block a vertical grasp carried keeps
        its face); if that fails, the arm goes home out of the way and the whole table is
        perceived again.  ``reg``: registration settings of the measurements (default the
        vision's)."""
        self.log("LOCATE", label)
        table = float(self.workcell.table.top_z)
        m = self._measure(class_name, T_predicted, False, table, reg=reg, track=track)
        if m is not None and m.pos_err_mm < 60.0 and m.fitness >= self.s.verify_min_fitness:
            return m.observation(class_name)
        self.motion.home(self.q_home)
        self.perceive(label)
        found = self._nearest(T_predicted.translation, 0.10, class_name)
        if found is not None:
            return found
        return self._reidentify(class_name, T_predicted.translation, 0.12, reg)

    def _locate_moved(
        self,
        t: Target,
        T_predicted: pin.SE3,
        class_name: str | None = None,
        reg=None,
        track: bool = False,
    ) -> BlockObservation | None:
        """:meth:`locate` for ``t``'s block, which a skill just moved (as ``class_name``,
        default ``t``'s class): where it should now be is where it was last seen, if it is
        not found (a block found after the last target there is that block, see
        :meth:`_lost_was`)."""
        self._last_seen[t.slot] = T_predicted.translation.copy()
        return self.locate(class_name or t.class_name, T_predicted, t.label, reg, track)

    # -- decisions -------------------------------------------------------------------------
    def _needs_relocation(self, o: BlockObservation) -> bool:
        """A lying block in the inner zone (only vertical grasps there) or by the box (no room
        for a tilted grasp) is moved out before it is turned.  An upright block is not: the
        relocation's own vertical grasp can carry it to its target directly."""
        zones = self.workcell.zones
        c = o.T_world_block.translation[:2]
        axis = np.array(self.workcell.mount.position[:2])
        inner = np.linalg.norm(c - axis) < zones.r_vertical_only
        return bool((inner or self._near_box(o)) and o.face != "upright")

    def _near_box(self, o: BlockObservation) -> bool:
        """Whether ``o``'s footprint circle comes ``box_clearance`` near the box's far side."""
        box = self.workcell.box
        c = o.T_world_block.translation[:2]
        return bool(
            c[1] - footprint_radius(o.class_name)
            < box.center[1] + box.size[1] / 2 + self.s.box_clearance
        )

    def _obstacles(self) -> list[Obstacle]:
        """The blocks seen and the placed targets, as obstacles to the arm's transfers."""
        known = [(o.class_name, o.T_world_block) for o in self.observations]
        known += [(t.class_name, t.T_world_block) for t in self.placed]
        return [Obstacle.of_block(name, T) for name, T in known]

    def _occupied(self, skip) -> list[tuple[np.ndarray, float]]:
        """Footprint circles (centre xy, radius; m) of the blocks seen (but those ``skip``
        accepts) and of the placed targets."""
        return [
            (x.T_world_block.translation[:2], footprint_radius(x.class_name))
            for x in self.observations
            if not skip(x)
        ] + [(t.T_world_block.translation[:2], footprint_radius(t.class_name)) for t in self.placed]

    def _spot(
        self,
        o: BlockObservation,
        count: int | None = None,
        near: np.ndarray | None = None,
        edge: float | None = None,
    ) -> np.ndarray | None:
        """Free spots for ``o`` (see :func:`free_spot`), ``edge`` (m; default its footprint
        radius and 35 mm) from the table's edges, clear also of what the last perception saw
        standing on the table but ``o`` (castle 130: a block relocated onto an upside-down
        X1-Y2-Z2-TWINFILLET that no detector box held pushed it off the table)."""
        occupied = self._occupied(lambda x: x is o)
        r = footprint_radius(o.class_name)
        cells = self._scene_xy
        if len(cells):
            own = np.linalg.norm(cells - Skills.centre_xy(o), axis=1) <= r + _OWN_POINTS
            cells = cells[~own]
        margin = {} if edge is None else {"edge_margin": max(edge - r, 0.0)}
        return free_spot(
            o.class_name,
            o.T_world_block.translation[:2] if near is None else near,
            occupied,
            self.workcell,
            self.workcell.zones.r_relocate_min,
            self.s.box_clearance + 0.04,
            self.s.spot_clearance,
            self.s.keep_clear,
            count=count,
            points_xy=cells,
            **margin,
        )

    # -- one target ------------------------------------------------------------------------
    def _do_target(
        self,
        t: Target,
        o: BlockObservation | None,
        out: BlockOutcome,
        seen: BlockObservation | None = None,
    ) -> BlockObservation | None:
        """Bring ``t``'s block to its target, starting from ``o`` (None: look for it first
        where it was ``seen``); ``out`` records how it ended.  Returns the observation of the
        block when ``t`` is dropped as misidentified (it is another class: the caller
        re-plans it), else None."""
        failures = 0
        last = o or seen  # where this target's block was last seen
        while True:
            if o is None:
                try:
                    self.motion.home(self.q_home)
                except MotionError as exc:
                    # Stuck where it stopped (towers 103: a turn's line refused at the
                    # shoulder keep-out's boundary, then the way up too): this target fails,
                    # and the run goes on to its end (its report is written).
                    out.status, out.reason = "failed", f"the arm cannot go home: {exc}"[:300]
                    return None
                self.perceive(t.label)
                o = self._pick_candidate(t, near=last) or self._reidentify_unclaimed(t, last, out)
                if o is None:
                    other = self._misidentified(t, last, out)
                    if other is not None:
                        out.status = "dropped"
                        out.reason = f"misidentified: a {other.class_name} (re-planned)"
                        return other
                    if self._false_detection(t, last, out):
                        out.status = "dropped"
                        out.reason = "a false detection: nothing where it was seen"
                        return None
                    o = self._search(t)
                    if o is not None:
                        continue
                    if out.held or out.turns or out.relocations:
                        # Lost after the arm had it: it may still hang on a finger.
                        self.skills.check_empty()
                    out.status, out.reason = "failed", _NOT_SEEN
                    return None
            last = o
            self._last_seen[t.slot] = o.T_world_block.translation.copy()
            if out.attempts >= self.s.max_attempts or failures >= self.s.max_attempts:
                out.status = "failed"
                out.reason = out.reason or "out of attempts"
                return None
            try:
                if self._needs_relocation(o) and not out.relocated and t.slot not in self._stays:
                    try:
                        o = self._track(o, self._relocate(t, o, out))
                    except Unreachable as exc:
                        # Its vertical grasp is out of reach (castle 147: by the box, the
                        # housing of a grasp across a lying X2-Y2-Z2 would touch the box):
                        # pushed away from the box first if it can be (once; the relocation
                        # is tried again from there), else a tilted grasp may still turn it
                        # where it is.
                        slid = self._slide(t, o, exc)
                        if slid is not None:
                            o = self._track(o, slid)
                            continue
                        self._stays.add(t.slot)
                        self.log("RELOCATE", t.label, f"not possible: {exc}; turned where it is")
                    continue
                if o.face != "upright":
                    if out.turns >= self.s.max_turns:
                        out.status, out.reason = "failed", "still not upright after the turns"
                        return None
                    if (
                        out.turns == 0
                        and t.slot not in self._confirmed_lying
                        and o.fitness < self.s.confirm_lying_below_fitness
                    ):
                        self._confirmed_lying.add(t.slot)
                        other = self._dropped_as_other(t, o, out)
                        if other is not None:
                            return other
                    o = self._track(o, self._turn(t, o, out))
                    continue
                if out.attempts == 0 and t.slot not in self._confirmed:
                    self._confirmed.add(t.slot)
                    other = self._dropped_as_other(t, o, out)
                    if other is not None:
                        return other
                self.log("PICK", t.label, f"from {self._xy(o)}")
                out.attempts += 1
                held = self.skills.pick(o)
                out.held += 1
                self.log("PLACE", t.label, f"gripper {held.width * 1e3:.1f} mm")
                self.skills.place(held, self._place_pose(t))
            except (SkillError, MotionError) as exc:
                failures += 1
                out.reason = str(exc)
                self.log("RETRY", t.label, str(exc)[:200])
                self._let_go(t.label, exc)
                self.perceive(t.label)
                o = self._pick_candidate(t, near=o) or self._still_at_target(t, o)
                continue
            # VERIFY
            m = self._measure_target(t)
            if m is None:  # the arm may hide the block: look again from home
                self.motion.home(self.q_home)
                m = self._measure_target(t)
            if m is not None:
                out.measured_pos_err_mm = m.pos_err_mm
                out.measured_yaw_err_deg = m.yaw_err_deg
            accepted = m is not None and self._accepted(m, t)
            repeated = (
                m is not None
                and not accepted
                and (self._yaw_repeats(t, m) or self._tilt_repeats(t, m))
            )
            if accepted or repeated:
                out.status = "done"
                out.reason = ""
                self.placed.append(t)
                self.measured[t.slot] = m.T_world_block
                self.log(
                    "DONE",
                    t.label,
                    f"{m.pos_err_mm:.1f} mm, {m.yaw_err_deg:.1f} deg, top {m.top_err_mm:+.1f} mm, "
                    f"tilt {m.tilt_deg:.1f} deg"
                    + (" (read as before re-placing: how it seats there)" * repeated),
                )
                return None
            failures += 1
            on_table = t.T_world_block.translation[2] <= self.workcell.table.top_z + 1e-3
            credible = m is not None and m.fitness >= self.s.verify_min_fitness
            if credible and m.pos_err_mm <= _REPICK_MM and (m.face == "upright" or on_table):
                # On the target but off: re-pick it from where the camera sees it.
                out.reason = (
                    f"placed {m.pos_err_mm:.1f} mm / {m.yaw_err_deg:.1f} deg off, top "
                    f"{m.top_err_mm:+.1f} mm, tilted {m.tilt_deg:.1f} deg"
                )
                self.log("RETRY", t.label, out.reason)
                o = m.observation(t.class_name)
                continue
            out.reason = "block not found at its target after placing"
            self.log("RETRY", t.label, out.reason)
            self.perceive(t.label)
            o = self._pick_candidate(t)

    def _track(self, old: BlockObservation, new: BlockObservation | None):
        """A block moved (or was measured again): its observation ``new`` replaces ``old``
        among those seen (free spots and turning room keep clear of where it is now)."""
        self.observations = [x for x in self.observations if x is not old]
        if new is not None and not any(x is new for x in self.observations):
            self.observations.append(new)
        return new

    def _let_go(self, label: str, exc: Exception | None = None) -> None:
        """After a failed skill (``exc``): if the gripper still holds something, put it down
        where the arm is (open), and move up out of the way.  After a :class:`ProtectiveStop`
        the arm first backs ``_STOP_BACKOFF`` along its approach axis, from where it stopped:
        a pad may be pressed onto a block (towers 148: a grasp read off by 19 mm landed a pad
        on the block's top), and opening there pushes it about.  Then the gripper is checked
        empty (:meth:`Skills.check_empty`; :class:`StillHeld` stops the run): castle 122's
        search landed a pad in an upside-down X2-Y2-Z2's open bottom, the back-off lifted
        the block with it, clamped on the finger, and the arm carried it into the next
        block it went for."""
        if isinstance(exc, ProtectiveStop):
            self.log("STOP", label, str(exc)[:200])
            try:
                T = self.motion.tcp_pose()
                self.motion.line(T * pin.SE3(np.eye(3), np.array([0.0, 0.0, -_STOP_BACKOFF])))
            except MotionError:
                pass
        if self.arm.gripper_width() < self.skills.open_width - 0.005:
            self.log("RELEASE", label, f"gripper at {self.arm.gripper_width() * 1e3:.1f} mm")
            self.motion.gripper(self.skills.open_width)
        try:
            T = self.motion.tcp_pose()
            z = max(T.translation[2] + 0.10, self.motion.safe_z)
            self.motion.line(pin.SE3(T.rotation, np.r_[T.translation[:2], z]))
        except MotionError:
            pass
        if isinstance(exc, ProtectiveStop):
            self.skills.check_empty()

    def _clear_build_area(self, targets: list[Target]) -> None:
        """Move every block lying where a target will stand to a free spot first."""
        for o in list(self.observations):
            r = self._reach(o.class_name)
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
                if isinstance(exc, ProtectiveStop):
                    self._let_go(label, exc)
                continue
            self._track(o, self.locate(o.class_name, T, label, track=True))

    def _slide(self, t: Target, o: BlockObservation, why: Exception):
        """Push ``t``'s block, lying by the box where its relocation's grasp is out of reach
        (``why``), straight away from the box (:meth:`Skills.slide`): once per target, if the
        push is in reach and the spot it pushes the block to keeps clear of the other blocks
        (:meth:`_landing_clear`).  The block is then located where it was pushed (not
        tracked: a block pushed on a corner turns).  None if it is not pushed."""
        if t.slot in self._slid or not self._near_box(o):
            return None
        self._slid.add(t.slot)
        try:
            plan = self.skills.slide_plan(o)
        except SkillError:
            return None
        xy = Skills.centre_xy(o) + plan.distance * plan.d[:2]
        if not self._landing_clear(o, xy, self._reach(o.class_name)):
            return None
        self.log(
            "RELOCATE",
            t.label,
            f"not possible: {why}; pushed {plan.distance * 1e3:.0f} mm away from the box, "
            f"to ({xy[0]:.3f}, {xy[1]:.3f})",
        )
        return self._locate_moved(t, self.skills.slide(o, plan), o.class_name)

    def _relocate(self, t: Target, o: BlockObservation, out: BlockOutcome):
        """Move a lying block out of the inner zone or away from the box, to a free spot far
        enough from the table's edges to turn it there if there is one."""
        spot = self._turn_spots(o)
        if spot is None:
            spot = self._spot(o)
        if spot is None:
            raise SkillError("no free spot to relocate to")
        self.log("RELOCATE", t.label, f"to ({spot[0]:.3f}, {spot[1]:.3f})")
        return self._carry(t, o, spot, 0.0, out)

    def _carry(self, t: Target, o: BlockObservation, xy, dyaw: float, out: BlockOutcome):
        """:meth:`Skills.relocate` of ``t``'s block, counted in ``out.relocations`` unless
        its grasp was out of reach (nothing moved) or stopped on its way down; the block
        located where it was put.  A relocation that lost its block touched it: it is no false
        detection (towers 137).  One stopped before it closed may have met another block
        (towers 130: a lying X1-Y2-Z2-TWINFILLET's end, seen as an X1-Y2-Z1 beside it; the
        pad landed on it, and that "block" was not seen again): it proves nothing.  The
        block keeps its face in the grasp, so it is tracked from where it was put
        (:meth:`locate` with ``track``)."""
        try:
            T = self.skills.relocate(o, xy, dyaw)
        except (Unreachable, DescentStopped):
            raise
        except (SkillError, MotionError):
            out.relocations += 1
            raise
        out.relocations += 1
        out.relocated = True
        return self._locate_moved(t, T, o.class_name, track=True)

    def _turn(self, t: Target, o: BlockObservation, out: BlockOutcome):
        """One re-orientation turn: the first turn of the shortest plans, in order, until one
        has a reachable tilted grasp; none: relocate (once) and plan again there."""
        # The planned turn from this face left the block in it twice (it fell back: an
        # X1-Y2-Z2-TWINFILLET put upside down rolls back onto its fillet): tip it instead.
        key = (t.slot, o.face)
        plans = self._turn_plans(o, tipping=self._turns_from.get(key, 0) >= 2)
        # Not a way that would put it down off the table (castle 105), while there is another.
        plans = self._landing_plans(o, plans)
        reach = self._reach(o.class_name)
        xy = o.T_world_block.translation[:2]
        crowded = not self._landing_clear(o, xy, reach)
        pushes_left = self._pushes.get(t.slot, 0) < 2
        push = self._push(o, plans) if pushes_left else None
        # A push checks its own landing on the table: by the edge it tips the block there,
        # rather than a relocation's grasp across its studs and open bottom (towers 139: a
        # lying X1-Y4-Z2 31 mm from the edge, relocated so, slipped in the grasp and was
        # dragged off the table by the retreat).  So does a turn between two resting faces.
        here = self._here(o, plans) if push is None else plans
        edge = push is None and not here
        if (crowded or edge) and t.slot not in self._moved_for_turn:
            self._moved_for_turn.add(t.slot)
            why = "other blocks" if crowded else "the table's edge"
            self.log("RELOCATE", t.label, f"too near {why} to turn it there")
            return self._relocate_for_turn(t, o, out)
        if push is not None:
            return self._push_over(t, o, out, push)
        # Relocated once already: any turn (the old spot was chosen for it).
        for turn, options in self._turn_options(o, here or plans, self._refused.get(t.slot, [])):
            self.log(
                "REORIENT",
                t.label,
                f"{o.face} -> {turn.face}: {np.rad2deg(turn.angle):+.0f} deg about "
                f"{'xyz'[turn.axis]} at {self._xy(o)}",
            )
            out.turns += 1
            self._turns_from[key] = self._turns_from.get(key, 0) + 1
            try:
                T = self.skills.turn(o, turn, options)
            except ProtectiveStop:  # it ran into something: no refusal of the turn
                raise
            except MotionError:
                # Refused midway (towers 107: the same turn of a lying X1-Y2-Z1 refused at its
                # 3rd sample four times over, then failed): twice, not again where it lies.
                self._refused.setdefault(t.slot, []).append(
                    (turn.axis, float(np.sign(turn.angle)), Skills.centre_xy(o))
                )
                raise
            return self._locate_moved(t, T, o.class_name)
        # No turn within reach: a push still tips a block whose stud axis lies horizontal
        # (a long block standing on its end, whose turn from there is out of reach).
        push = self._push(o, plans, first_choice=False) if pushes_left else None
        if push is not None:
            return self._push_over(t, o, out, push)
        if not plans:
            raise SkillError(f"no turn sequence from face {o.face}")
        # Twice: a spot where the turn is just in reach may not be once the block is put
        # there a few mm and degrees off (castle 134: an X1-Y1-Z2 put in the far corner, its
        # turn then out of reach, failed the castle's upper levels).
        if self._moved_for_reach.get(t.slot, 0) < _REACH_MOVES:
            self._moved_for_reach[t.slot] = self._moved_for_reach.get(t.slot, 0) + 1
            return self._relocate_for_turn(t, o, out)
        raise SkillError("no reachable tilted grasp for any turn")

    def _here(self, o: BlockObservation, plans: list) -> list:
        """The plans whose first turn may be done where ``o`` lies, by the table's edges.  A
        turn between two faces the block rests on (:meth:`_between_faces`): where it puts the
        block down (:meth:`Skills.turn_landing`) is 10 mm inside the edges and off the box
        (towers 139: a lying X1-Y4-Z2 59 mm from the y = 0.8 edge, its length along it, was
        relocated for the 73.5 mm that half its length asks, and the relocation's grasp
        across its studs slipped; stood on its end it keeps its distance from that edge).
        Any other turn: its centre :meth:`_turn_edge` from the edges."""
        centre = self._edge_distance(Skills.centre_xy(o))
        out = []
        for plan in plans:
            if self._between_faces(o, plan[0]):
                ok = self.skills.on_free_table(self.skills.turn_landing(o, plan[0]), 0.01)
            else:
                ok = centre >= self._turn_edge(o, [plan])
            if ok:
                out.append(plan)
        return out

    @staticmethod
    def _between_faces(o: BlockObservation, turn) -> bool:
        """Whether ``turn`` from ``o``'s face is one between two faces the block rests on
        that neither stands it on an end to be turned from, nor on or off a face it barely
        stands on (then :meth:`_turn_edge` is the rule: the block may fall)."""
        return not (
            turn.face == "unstable"
            or o.face.startswith("end")
            or _barely_stands(o.class_name, o.face)
            or _barely_stands(o.class_name, turn.face)
        )

    @classmethod
    def _turn_edge(cls, o: BlockObservation, plans: list, put: bool = False) -> float:
        """How far (m) from the table's edges a block is turned where it lies:

        - half its largest extent and 10 mm for a turn in the gripper between two faces it
          rests on (it is put down where it was held, also onto an end; a block turned onto
          an end is checked again before its next turn, from there: castle 138, a lying
          X1-Y4-Z2 to be turned onto its end was sent 162 mm from the edges, and the
          relocation's grasp of the lying long block missed);
        - half its largest extent and ``_EDGE_MARGIN`` from an end: a long block stood on its
          end falls either way when the turn lifts it, about a lower edge, and its centre
          lands half its length from there, on the table (towers 133: an X1-Y3-Z2 on its end
          75 mm from the edge fell and lay 11 mm from it); so too from, or onto, a face it
          barely stands on (:func:`_barely_stands`; towers 128: an X1-Y4-Z1 turned onto its
          leaning end 73 mm from the edge was not seen again);
        - its largest extent and ``_EDGE_MARGIN`` for a tipping turn (it rolls by itself), and,
          with ``put``, for the spot a relocation puts a block on its end down on (it may fall
          there and roll: towers 140, an X1-Y3-Z2-FILLET put on its end 98 mm from the edge
          went off the table)."""
        extent = 2.0 * cls._reach(o.class_name)
        first = plans[0][0] if plans else None
        if first is None or first.face == "unstable":
            return extent + _EDGE_MARGIN
        if cls._between_faces(o, first):
            return 0.5 * extent + 0.01
        if o.face.startswith("end") or _barely_stands(o.class_name, o.face):
            return (extent if put else 0.5 * extent) + _EDGE_MARGIN
        return 0.5 * extent + _EDGE_MARGIN  # onto a face it barely stands on

    def _edge_distance(self, xy: np.ndarray) -> float:
        """Distance (m) from ``xy`` to the nearest edge of the table top."""
        t = self.workcell.table
        return float(min(np.min(xy - np.asarray(t.min_xy)), np.min(np.asarray(t.max_xy) - xy)))

    def _landing_clear(self, o: BlockObservation, xy: np.ndarray, r: float) -> bool:
        """Whether a disc of radius ``r`` (m) at ``xy`` keeps 10 mm from every other block seen
        and every placed target (their footprint circles).  Observations that may be ``o``
        itself from an earlier frame (its class within 0.12 m, any class within 0.03 m) are
        not counted."""
        c0 = o.T_world_block.translation

        def maybe_o(x: BlockObservation) -> bool:
            dist = self._dist(x, c0)
            return dist < 0.03 or (x.class_name == o.class_name and dist < 0.12)

        others = self._occupied(maybe_o)
        return all(np.linalg.norm(np.asarray(xy) - c) >= r + rc + 0.01 for c, rc in others)

    @staticmethod
    def _push_first(o: BlockObservation, plans: list) -> bool:
        """Tip a block over by pushing it when it lies with its stud axis horizontal and every
        turn sequence needs a grasp across the studs (the pads slip on studs and the open
        bottom, and a long block stood on its end falls anywhere)."""
        zb = o.T_world_block.rotation[:, 2]
        lying = abs(zb[2]) < np.sin(np.deg2rad(30.0))
        return lying and (not plans or any(turn.axis == 2 for turn in plans[0]))

    def _turn_plans(self, o: BlockObservation, tipping: bool = False) -> list:
        """The shortest turn sequences to upright; if there is none, if they need
        ``_TIP_TURNS`` turns or more, or with ``tipping``: the tipping turns (one each: the
        block settles by itself).

        An X1-Y2-Z2-TWINFILLET on a fillet (``tilted_0``/``tilted_1``) is three turns from
        upright, the first onto its stud tops (``upside_down``, 9 mm of support margin),
        from which it rolls back onto the fillet: castles 105 and 134 lost their top block
        so.  A quarter tip about its x axis leaves it 33 deg from upright, inside
        its 51 deg tipping angle about that axis: it settles upright.  Single runs at 0.2 s
        per frame from six spots: 6/6 upright by one tip in 10.8 s mean (three turns:
        6/6, 16.9 s)."""
        block = BLOCK_CLASSES[o.class_name]
        R = o.T_world_block.rotation
        w = self.s.skills.max_width
        plans = reorientation_plans(block, R, w)
        tipping = tipping or bool(plans and len(plans[0]) >= _TIP_TURNS)
        if plans and not tipping:  # the tips (a roll margin per 5 deg step) are not needed
            return plans
        return [[x] for x in tipping_turns(block, R, w)] or plans

    def _push_over(self, t: Target, o: BlockObservation, out: BlockOutcome, push):
        """Tip ``o`` over with ``push`` (one of the slot's two pushes); the block located."""
        self.log("REORIENT", t.label, f"{o.face} -> upright: tip-over push at {self._xy(o)}")
        out.turns += 1
        self._pushes[t.slot] = self._pushes.get(t.slot, 0) + 1
        T = self.skills.push_over(o, push)
        return self._locate_moved(t, T, o.class_name)

    def _push(self, o: BlockObservation, plans: list, first_choice: bool = True):
        """The tip-over push to use instead of the turns (see :meth:`_push_first`; with
        ``first_choice`` False, for any block whose stud axis lies horizontal), if one is
        reachable; else None."""
        if first_choice and not self._push_first(o, plans):
            return None
        try:
            return self.skills.push_plan(o)
        except SkillError:
            return None

    def _turn_options(self, o: BlockObservation, plans: list, refused=()):
        """(first turn, its reachable tilted grasps) of each plan in order, one per turn axis
        and direction; none that the arm refused twice (``refused``: axis, direction, xy) with
        the block within 30 mm of where it lies now (once may be the way there, from where the
        arm was: castle 111, a transfer to a turn refused once, would go the next time)."""
        here = Skills.centre_xy(o)
        near = Counter((k, d) for k, d, xy in refused if np.linalg.norm(xy - here) < 0.03)
        tried = {x for x, n in near.items() if n >= 2}
        for plan in plans:
            turn = plan[0]
            key = (turn.axis, float(np.sign(turn.angle)))
            if key in tried:
                continue
            tried.add(key)
            try:
                yield turn, self.skills.turn_poses(o, turn)
            except SkillError:
                continue

    def _turn_reachable(self, o: BlockObservation) -> bool:
        plans = self._landing_plans(o, self._turn_plans(o))
        return (
            self._push(o, plans) is not None or next(self._turn_options(o, plans), None) is not None
        )

    def _relocate_for_turn(self, t: Target, o: BlockObservation, out: BlockOutcome):
        """Move a block whose turn is out of reach to a free spot, turned about the vertical
        if need be, where the turn's tilted grasp is reachable and clear of the box; first
        choice a spot where it stays so with the block put ``_REACH_YAW_DEG`` either way
        about the vertical (a block put down lands a few degrees off: castle 134), and from
        which a turn sequence puts it down on the table at every turn (:meth:`_lands_on_table`;
        castle 105: an upside-down X1-Y4-Z2 put 77 mm from the y = 0.8 edge, where its turn
        onto its end was in reach, was then turned from its end toward that edge and lay
        over it, out of the camera's table crop).  A spot where it would land off the table
        is the last choice."""
        far = self._turn_spots(o, count=8)
        here = Skills.centre_xy(o)
        choices: dict[int, tuple] = {}  # rank (0 best) -> the first spot and yaw of that rank
        off = np.deg2rad(_REACH_YAW_DEG)
        for xy in np.vstack([far, self._spot(o, count=8)]):  # far from the edges first
            if np.linalg.norm(xy - here) < 0.02:
                continue  # where it is
            for dyaw in (0.0, np.pi / 2, -np.pi / 2, np.pi):
                put = self._put(o, xy, dyaw)
                if not self._turn_reachable(put):
                    continue
                steady = all(self._turn_reachable(self._put(o, xy, dyaw + d)) for d in (-off, off))
                rank = 2 * (not self._lands_on_table(put)) + (not steady)
                if rank == 0:
                    return self._carry_for_turn(t, o, out, xy, dyaw)
                choices.setdefault(rank, (xy, dyaw))
        if choices:
            return self._carry_for_turn(t, o, out, *choices[min(choices)])
        raise SkillError("no reachable tilted grasp for any turn, nor a spot where there is one")

    def _lands_on_table(self, o: BlockObservation, turns: int = _TIP_TURNS) -> bool:
        """Whether some plan of :meth:`_turn_plans` turns ``o`` upright in at most ``turns``
        turns with every turn putting it down on the table (:meth:`_plan_lands`)."""
        return any(self._plan_lands(o, plan, turns) for plan in self._turn_plans(o))

    def _plan_lands(self, o: BlockObservation, plan: list, turns: int = _TIP_TURNS) -> bool:
        """Whether the turns of ``plan`` put ``o`` down 10 mm inside the table's edges and off
        the box, each from the pose the one before leaves (:meth:`Skills.turn_landing`,
        :meth:`Skills.turned_pose`; a long block turned onto its end and then from it moves
        by about half its length, twice), and so do the turns after it from where it leaves
        the block (a tipping turn onto an end), ``turns`` in all.  A block the plan leaves on
        no resting face settles by itself: counted as landed."""
        p = o
        for turn in plan:
            if not self.skills.on_free_table(self.skills.turn_landing(p, turn), 0.01):
                return False
            T = self.skills.turned_pose(p, turn)
            p = BlockObservation(p.class_name, turn.face, T, 1.0, 1.0, 1.0, 0.0, 0)
        face = BLOCK_CLASSES[o.class_name].face_of(p.T_world_block.rotation, 10.0)
        if face is None or face.name == "upright":
            return True
        left = turns - len(plan)
        return left > 0 and self._lands_on_table(p, left)

    def _landing_plans(self, o: BlockObservation, plans: list) -> list:
        """Those of ``plans`` that put the block down on the table at every turn
        (:meth:`_plan_lands`), or all of them if none does."""
        return [p for p in plans if self._plan_lands(o, p)] or plans

    def _turn_spots(self, o: BlockObservation, count: int | None = None):
        """Free spots for ``o`` (:meth:`_spot`) as far from the table's edges as a
        relocation puts a block to be turned (:meth:`_turn_edge` with ``put``)."""
        return self._spot(o, count=count, edge=self._turn_edge(o, self._turn_plans(o), put=True))

    def _put(self, o: BlockObservation, xy: np.ndarray, dyaw: float) -> BlockObservation:
        """``o`` as it would lie relocated to ``xy`` turned by ``dyaw`` (a prediction)."""
        T = self.skills.relocated_pose(o, xy, dyaw)
        return BlockObservation(o.class_name, o.face, T, 1.0, 1.0, 1.0, 0.0, 0)

    def _carry_for_turn(self, t: Target, o: BlockObservation, out: BlockOutcome, xy, dyaw):
        """:meth:`_carry` of ``o`` to ``xy`` turned by ``dyaw``, logged as a move for reach."""
        self.log(
            "RELOCATE",
            t.label,
            f"to ({xy[0]:.3f}, {xy[1]:.3f}), turned {np.rad2deg(dyaw):+.0f} deg, "
            "where the turn is reachable",
        )
        return self._carry(t, o, xy, dyaw, out)

    def _place_pose(self, t: Target) -> pin.SE3:
        """Where to put ``t``'s block: its design pose, shifted in xy by the mean offset from
        the design of the blocks it must fit, as the camera measured them (at most
        ``follow_support_mm``): its supports (their studs must enter its cells); a block on
        the table, the others under the same bridge (:meth:`_partners`), so that the bridge's
        cells fit them all (castles 116, 118 and 139: the X1-Y4-Z2 across two columns of
        X1-Y1-Z2s stood on their studs, 3.5 to 4.4 mm high, when the columns, each placed
        within 2 mm of its design, stood 3.5 mm or more closer than its cells; re-picked
        there, it pulled a jammed column up with it)."""
        design = {x.slot: x.T_world_block for x in self._targets}
        fit = t.supports or self._partners(t)
        offs = [
            self.measured[s].translation[:2] - design[s].translation[:2]
            for s in fit
            if s in self.measured
        ]
        if not offs:
            return t.T_world_block
        off = np.mean(offs, axis=0)
        cap = 1e-3 * self.s.follow_support_mm
        norm = float(np.linalg.norm(off))
        if norm > cap:
            off *= cap / norm
        T = t.T_world_block
        return pin.SE3(T.rotation, T.translation + np.r_[off, 0.0])

    def _partners(self, t: Target) -> tuple[int, ...]:
        """The slots of the blocks that will stand under a bridge with ``t``: for each target
        on two supports or more, every block below it (its supports, theirs, and so on); the
        others of each such set ``t`` is in.  Their positions relative to each other decide
        whether the bridge's cells take all their studs."""
        below = {x.slot: x.supports for x in self._targets}

        def under(slot: int) -> set[int]:
            return set().union(*({s} | under(s) for s in below[slot]))

        groups = [under(x.slot) for x in self._targets if len(x.supports) >= 2]
        partners = set().union(*(g for g in groups if t.slot in g))
        return tuple(sorted(partners - {t.slot}))

    def _accepted(
        self,
        m,
        t: Target | None = None,
        yaw_deg: float | None = None,
        rise_mm: float | None = None,
    ) -> bool:
        """Whether a measured placement of ``t`` passes: within ``verify_pos_mm`` of its
        target (a block others stand on: also within ``verify_support_pos_mm`` of where it
        was put, :meth:`_place_pose`), its yaw within ``yaw_deg`` (default
        ``verify_yaw_deg``) and its tilt's rise within ``rise_mm`` (default
        ``verify_rise_mm``)."""
        carries = t is not None and any(t.slot in x.supports for x in self._targets)
        near = True
        if carries:
            off = m.T_world_block.translation - self._place_pose(t).translation
            near = 1e3 * float(np.linalg.norm(off)) <= self.s.verify_support_pos_mm
        return (
            m.face == "upright"
            and m.fitness >= self.s.verify_min_fitness
            and m.pos_err_mm <= self.s.verify_pos_mm
            and near
            and m.yaw_err_deg <= (self.s.verify_yaw_deg if yaw_deg is None else yaw_deg)
            and m.top_err_mm <= self.s.verify_top_mm
            and m.rise_mm <= (self.s.verify_rise_mm if rise_mm is None else rise_mm)
        )

    def _yaw_repeats(self, t: Target, m) -> bool:
        """Whether a placement off in yaw only is read as the one before it: both within
        ``verify_yaw_deg + verify_yaw_bias_deg``, their world yaws ``verify_yaw_repeat_deg``
        apart at most (modulo the class's symmetry).  Each placement is made by a squared
        grasp (:meth:`Skills.pick`) at the target's yaw, so a reading that re-placing does
        not change is the camera's bias, not the block's pose (castle 135: the camera read
        4.4-4.9 deg three times at an X1-Y1-Z2 the ground truth had within 1.3 deg).  Any
        other reading forgets the last one."""
        block = BLOCK_CLASSES[t.class_name]
        return self._reads_as_before(
            self._yaw_read,
            t,
            self._accepted(m, t, self.s.verify_yaw_deg + self.s.verify_yaw_bias_deg),
            m.T_world_block.rotation,
            lambda a, b: np.rad2deg(block.yaw_error(a, b)) <= self.s.verify_yaw_repeat_deg,
        )

    def _tilt_repeats(self, t: Target, m) -> bool:
        """Whether a placement off by its tilt only (its rise within twice
        ``verify_rise_mm``) is read within ``verify_tilt_repeat_deg`` of the one before it,
        off by its tilt only too: re-placing did not change how the block seats there
        (towers 110: an X1-Y3-Z2-FILLET on another read 3.9-4.8 deg five placements running,
        4.2 deg in truth).  Any other reading forgets the last one."""
        return self._reads_as_before(
            self._tilt_read,
            t,
            self._accepted(m, t, rise_mm=2.0 * self.s.verify_rise_mm),
            m.tilt_deg,
            lambda a, b: abs(a - b) <= self.s.verify_tilt_repeat_deg,
        )

    @staticmethod
    def _reads_as_before(store: dict, t: Target, off_only: bool, reading, alike) -> bool:
        """The bookkeeping of :meth:`_yaw_repeats` and :meth:`_tilt_repeats`: a placement off
        by one quantity only (``off_only``) whose ``reading`` is ``alike`` the one kept in
        ``store`` for ``t``; the reading is kept, or, off otherwise, the last one forgotten."""
        if not off_only:
            store.pop(t.slot, None)
            return False
        before = store.get(t.slot)
        store[t.slot] = reading
        return before is not None and bool(alike(reading, before))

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
            if self._accepted(m, t):
                if len(found) == 1:
                    return m
        if not found:
            return None
        found.sort(key=lambda m: m.yaw_err_deg)
        return found[len(found) // 2]

    def _still_at_target(self, t: Target, o: BlockObservation) -> BlockObservation | None:
        """After a failed re-pick of ``t``'s block from its target (``o`` within
        ``_REPICK_MM`` of it): the block measured there, as the verification measures it,
        if it is still there.  The perception leaves out what overlaps the placed blocks,
        and a block put on them is part of the build to it (castles 127 and 139: an X1-Y4-Z2
        read 2.4 mm off on its two columns, its re-pick stopped on the way down; it stood
        where it had been put, unseen, and the target and the one above it failed)."""
        if 1e3 * self._dist(o, t.T_world_block.translation) > _REPICK_MM:
            return None
        m = self._measure(t.class_name, t.T_world_block)
        if m is None or m.fitness < self.s.verify_min_fitness or m.pos_err_mm > _REPICK_MM:
            return None
        self.log("LOCATE", t.label, f"still at its target, {m.pos_err_mm:.1f} mm off")
        return m.observation(t.class_name)

    def _pick_candidate(self, t: Target, near: BlockObservation | None = None):
        if near is not None:
            p = near.T_world_block.translation
            o = self._nearest(p, 0.15, near.class_name) or self._reidentify(t.class_name, p, 0.12)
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
        self.outcomes = [BlockOutcome(t.slot, t.label, t.class_name) for t in targets]
        self._targets = list(targets)
        try:
            self._clear_build_area(targets)
            self._run_targets(assign(targets, self.observations))
        except StillHeld as exc:
            # The arm carries what its clearance model does not know of: the run stops.
            self.log("STOP", "", str(exc))
            for out in self.outcomes:
                if out.status not in ("done", "dropped"):
                    out.status, out.reason = "failed", f"{_STOPPED}: {exc}"
        self.log("END")
        return TaskResult(
            self.outcomes,
            self.perception_s,
            self.motion.motion_s,
            self.arm.time() - t0,
            time.perf_counter() - wall0,
        )

    def _run_targets(self, chosen: dict) -> None:
        """Each target in turn (with ``chosen``, the observed block assigned to each slot);
        re-planning may append targets."""
        failed: set[int] = set()
        # A1-A3 (not single): one more look after the last target, for blocks the first
        # perception did not see (hidden behind others, or missed).
        look_again = self.targets is None and self.cfg.task.kind != "single"
        i = 0
        while i < len(self._targets) or look_again:  # re-planning may append targets
            if i == len(self._targets):
                look_again = False
                self.perceive("after the last target")
                if not self.observations:
                    self._never_there()
                for o in self._found_again():
                    self._plan_seen(chosen, o, f"planned again: its block lies at {self._xy(o)}")
                for o in self._unplanned():
                    self._lost_was(o)
                    self._plan_seen(
                        chosen, o, f"a {o.class_name} not seen before, at {self._xy(o)}"
                    )
                continue
            t, out = self._targets[i], self.outcomes[i]
            i += 1
            if any(s in failed for s in t.supports):
                out.status, out.reason = "failed", _BELOW_FAILED
                failed.add(t.slot)
                self.log("FAILED", t.label, out.reason)
                continue
            seen = chosen.get(t.slot)
            o = None if seen is None else self._seen_again(t, seen)
            other = self._do_target(t, o, out, seen)
            if out.status == "dropped":
                self.log("FAILED", t.label, out.reason)
                has = other is not None and any(
                    x.class_name == other.class_name for x in self._targets
                )
                if other is not None and (self.cfg.task.kind == "towers" or not has):
                    new = self._replan(t, other)
                    chosen[new.slot] = other
                    self._confirmed.add(new.slot)  # measured as its class just now
            elif out.status != "done":
                self.log("FAILED", t.label, out.reason)
                if self.cfg.task.kind == "towers" and not out.held:
                    # Nothing of it reached its place: its class's next blocks stand where it
                    # would have (towers 140: a lying X1-Y3-Z2-FILLET whose turns were out of
                    # reach failed the two above it too).
                    self._lower_above(t)
                    self.log("PLAN", t.label, "its tower goes on without it")
                else:
                    failed.add(t.slot)

    def _seen_again(self, t: Target, seen: BlockObservation) -> BlockObservation | None:
        """What ``t``, planned with the observation ``seen``, starts from: the block of its
        class the last perception saw within 2 cm of it; else ``seen`` if points still stand
        there (:meth:`_still_standing`), judged on a new frame if the arm has moved since the
        last one (towers 148: the first X1-Y2-Z2-TWINFILLET target, planned on a misread
        X2-Y2-Z2, took the block planned for the second one; that one's stale frame still
        showed points where the block had been, and the second target was relocated from
        there, its grasp closed on nothing, and it failed as not seen with every block
        placed); else None (it looks for its block)."""

        def again() -> BlockObservation | None:
            return self._nearest(seen.T_world_block.translation, 0.02, seen.class_name)

        o = again()
        if o is None and self._stands(seen) and self.motion.motion_s > self._perceived_at:
            self.perceive(t.label)
            o = again()
        return o or self._still_standing(t, seen)

    def _stands(self, seen: BlockObservation) -> bool:
        """Whether the last perception found points standing within ``_STANDING`` of the
        centre of ``seen``."""
        c = Skills.centre_xy(seen)
        cells = self._scene_xy
        return bool(len(cells)) and float(np.min(np.linalg.norm(cells - c, axis=1))) <= _STANDING

    def _still_standing(self, t: Target, seen: BlockObservation) -> BlockObservation | None:
        """``seen``, the observation a target was planned with, if the last perception (which
        did not see that block again) still finds points standing within ``_STANDING`` of
        its centre: a block the camera missed there.  Else None, and the target starts by
        looking for it: towers 134's first perception took an upside-down X1-Y4-Z2 for an
        X1-Y2-Z2 and an X1-Y1-Z2; the "X1-Y2-Z2" was turned onto its end and re-identified,
        and the "X1-Y1-Z2", planned on the first frame, was relocated from where nothing
        stood any more: its grasp closed on nothing, and the target failed as lost at its
        relocation, although every block was placed."""
        if self._stands(seen):
            return seen
        self.log("LOCATE", t.label, f"nothing stands where it was seen, at {self._xy(seen)}")
        return None

    def _plan_seen(self, chosen: dict, o: BlockObservation, why: str) -> None:
        """A new target for the block ``o`` seen after the last target
        (:meth:`_append_target`), assigned ``o`` in ``chosen``."""
        t = self._append_target(o.class_name)
        chosen[t.slot] = o
        self.log("PLAN", t.label, why)

    def go_home(self) -> None:
        """Back to the home configuration (after the task; not part of its time)."""
        self.log("HOME")
        try:
            self.motion.home(self.q_home)
        except MotionError as exc:
            self.log("HOME", "", f"not reached: {exc}")
