"""Faults injected into a simulated run: a bumped table, a knocked build, a slipping grasp, dead
and noisy camera frames, a protective stop (see :mod:`qpcastle.model.faults` for what each
does and when it fires).

:class:`FaultInjector` watches the simulation at every control tick (ground truth: where the
blocks are, what the pads touch), edits it when a fault fires (a block's pose, the pads'
friction), adds a stop condition to the executor and a filter to the camera.  The supervisor
is never told: it sees the consequences only, through the cell's frames, encoders and gripper
width.  Every firing is recorded (:attr:`FaultInjector.events`: fault, simulated time, what
happened) for the run's report; a fault that never found its moment is reported as not fired.

Where a fault puts a block (bump, knock), the place keeps the scene generator's spawn rules
(:class:`~qpcastle.sim.scene_generate.SpawnChecker`: on the table, clear of the other blocks,
off the final stand, within a vertical grasp's reach), so that what the supervisor must do is
recover, not something no robot could do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from ..cell import Frame
from ..model.blocks import BLOCK_CLASSES
from ..model.faults import FaultSpec
from ..model.mjcf import quat_wxyz
from ..model.robot import RobotModel
from .executor import Executor
from .robot_io import SimCamera
from .scene_generate import resting_pose, spawn_checker
from .scene_types import SceneBlock, SpawnRules, faces_by_category
from .truth import free_joint_pose
from .world import World

__all__ = ["FaultEvent", "FaultInjector"]

_ARM_CLEAR = 0.20  # bump, knock: the tcp at least this far (m, xy) from the block moved
_SLIP_HEIGHT = 0.06  # slip: the tcp at least this high above the table (m) ...
_SLIP_CLEAR = 0.15  # ... and this far (m, xy) from every target, ...
_SLIP_VERTICAL_COS = float(np.cos(np.deg2rad(15.0)))  # ... in a vertical grasp (within 15 deg)
_AT_TARGET = 0.010  # a block within this (m) of a target of its class stands there
_LANDING = 0.003  # stop during landing: the held block at most this (m) above its target
_SLIP_FRICTION = np.array([1e-4, 1e-5, 1e-6])  # the pads' friction while the grip fails
_LET_GO_TICKS = 50  # a carry ends when the pads have not held its block for this many ticks
_EVERY = 10  # bump, knock: their conditions checked every this many control ticks
_SLIP_S = 1.5  # the grip's friction comes back after this (s), or once the block is gone


@dataclass(frozen=True)
class FaultEvent:
    """One firing: which fault, when (s, simulated), what happened."""

    fault: str
    t: float
    what: str

    def as_dict(self) -> dict:
        return {"fault": self.fault, "t": round(self.t, 3), "what": self.what}


@dataclass
class _Body:
    name: str
    class_name: str
    body: int
    qpos: int  # address of its free joint's coordinates
    dof: int  # address of its free joint's velocities
    geoms: np.ndarray


class FaultInjector:
    """The faults of one run.

    Args:
        world, executor, camera: the simulated cell;
        specs: the faults; seed: the run's seed (each fault draws from its own stream);
        targets: the task's targets as (class name, T_world_block) (a block within 10 mm of
            one of its class stands there: the build, by ground truth);
        robot: the robot model (reach of the places a fault puts a block).
    """

    def __init__(
        self,
        world: World,
        executor: Executor,
        camera: SimCamera | None,
        specs: list[FaultSpec],
        seed: int,
        targets: list[tuple[str, pin.SE3]],
        robot: RobotModel,
    ):
        self.world = world
        self.executor = executor
        self.camera = camera
        self.specs = list(specs)
        self.targets = [(n, np.asarray(T.translation, dtype=float)) for n, T in targets]
        self.rng = [np.random.default_rng([int(seed), i, 7213]) for i in range(len(specs))]
        self.after = [s.trigger(len(targets)) for s in specs]
        self.fired = [0] * len(specs)
        self.events: list[FaultEvent] = []
        self.table_z = float(world.robot.workcell.table.top_z)
        self.rules = SpawnRules()
        self.checker = spawn_checker(robot, "towers", self.rules)  # kept off the final stand
        m = world.model
        self.bodies = []
        for name in world.free_bodies():
            b = world.body_id(name)
            j = int(m.body_jntadr[b])
            geoms = np.flatnonzero(m.geom_bodyid == b)
            cls = name.split("_", 2)[2]
            self.bodies.append(
                _Body(name, cls, b, int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), geoms)
            )
        self._pads = world.gripper.pad_geom_ids
        self._pad_friction = m.geom_friction[self._pads].copy()
        self._frames = 0
        self._ticks = 0
        self._moves = 0
        self._stop_at: int | None = None
        self._landings = 0
        self._landing: _Body | None = None  # the block held in the landing counted last
        self._carries = 0
        self._held: _Body | None = None
        self._free_ticks = 0
        self._slipping: tuple[int, _Body, float] | None = None  # (fault, body, since)

    # -- wiring ----------------------------------------------------------------------------
    def attach(self) -> FaultInjector:
        self.executor.tick_callbacks.append(self._tick)
        self.executor.stop_checks.append(self._stop_check)
        if self.camera is not None:
            self.camera.filters.append(self._frame)
        return self

    def detach(self) -> None:
        """No more faults (before scoring: what the run left is what is scored)."""
        self.executor.tick_callbacks.remove(self._tick)
        self.executor.stop_checks.remove(self._stop_check)
        if self.camera is not None:
            self.camera.filters.remove(self._frame)
        if self._slipping is not None:
            self._grip_back()

    def report(self) -> list[dict]:
        """Per fault: its name, its trigger count, how often it fired and its events."""
        return [
            {
                "fault": s.name,
                "after": self.after[i],
                "fired": self.fired[i],
                "events": [e.as_dict() for e in self.events if e.fault == s.name],
            }
            for i, s in enumerate(self.specs)
        ]

    def _log(self, i: int, what: str) -> None:
        self.fired[i] += 1
        self.events.append(FaultEvent(self.specs[i].name, float(self.world.data.time), what))

    def _live(self, name: str):
        """The indices of the faults named ``name`` that may still fire."""
        return [i for i, s in enumerate(self.specs) if s.name == name and self.fired[i] < s.most]

    # -- ground truth ----------------------------------------------------------------------
    def _pose(self, b: _Body) -> pin.SE3:
        return free_joint_pose(self.world.data.qpos, b.qpos)

    def _scene_block(self, b: _Body, posture: str = "as is") -> SceneBlock:
        q = self.world.data.qpos[b.qpos : b.qpos + 7]
        return SceneBlock(b.class_name, posture, q[:3].copy(), q[3:] / np.linalg.norm(q[3:]))

    def _standing(self) -> list[_Body]:
        """The blocks standing at a target of their class (the build, by ground truth)."""
        out = []
        for b in self.bodies:
            p = self.world.data.qpos[b.qpos : b.qpos + 3]
            if any(
                n == b.class_name and np.linalg.norm(p - t) <= _AT_TARGET for n, t in self.targets
            ):
                out.append(b)
        return out

    def _near_target(self, xy: np.ndarray, radius: float) -> bool:
        return any(np.linalg.norm(xy - t[:2]) < radius for _, t in self.targets)

    def _tcp(self) -> np.ndarray:
        return self.world.tcp_position()

    def _touching_pads(self) -> _Body | None:
        """The block both pads touch (held), if any."""
        d = self.world.data
        g = d.contact.geom[: d.ncon]
        if not len(g):
            return None
        gb = self.world.model.geom_bodyid
        a, c = g[:, 0], g[:, 1]
        pa, pc = np.isin(a, self._pads), np.isin(c, self._pads)
        touch = set(zip(a[pa].tolist(), gb[c[pa]].tolist(), strict=True))
        touch |= set(zip(c[pc].tolist(), gb[a[pc]].tolist(), strict=True))
        for b in self.bodies:
            if sum((int(pad), b.body) in touch for pad in self._pads) == 2:
                return b
        return None

    def _put(self, b: _Body, block: SceneBlock) -> None:
        d = self.world.data
        d.qpos[b.qpos : b.qpos + 7] = block.qpos
        d.qvel[b.dof : b.dof + 6] = 0.0
        mujoco.mj_forward(self.world.model, d)

    def _allowed(self, b: _Body, block: SceneBlock) -> bool:
        """Whether a block may be put at ``block``'s pose: the spawn rules against every other
        block as it is now, its centre within the spawn ranges."""
        r = self.rules
        c = block.centre
        if not (r.x_range[0] <= c[0] <= r.x_range[1] and r.y_range[0] <= c[1] <= r.y_range[1]):
            return False
        if self._near_target(c[:2], 0.12):
            return False
        others = [self._scene_block(o) for o in self.bodies if o is not b]
        return self.checker.violations(block, others, set(), 0.0) is None

    # -- every tick ------------------------------------------------------------------------
    def _tick(self) -> None:
        self._ticks += 1
        if self._live("slip") or self._slipping is not None:
            self._watch_grasp()
            self._end_slip()
        if self._ticks % _EVERY:
            return
        for i in self._live("bump"):
            self._bump(i)
        for i in self._live("knock"):
            self._knock(i)

    def _bump(self, i: int) -> None:
        standing = self._standing()
        if len(standing) < self.after[i]:
            return
        spec, rng = self.specs[i], self.rng[i]
        tcp = self._tcp()
        where = {b.body: self._pose(b).translation for b in self.bodies}
        cands = [
            b
            for b in self.bodies
            if b not in standing
            and b is not self._held
            and where[b.body][2] < self.table_z + 0.05
            and np.linalg.norm(where[b.body][:2] - tcp[:2]) >= _ARM_CLEAR
            and not self._near_target(where[b.body][:2], 0.12)
        ]
        for k in rng.permutation(len(cands)):
            b = cands[int(k)]
            here = self._scene_block(b)
            for _ in range(40):
                dist = 1e-3 * rng.uniform(*spec.distance_mm)
                heading = rng.uniform(0.0, 2 * math.pi)
                turn = math.radians(rng.uniform(*spec.turn_deg)) * rng.choice((-1.0, 1.0))
                Rz = pin.exp3(np.array([0.0, 0.0, turn]))
                R = Rz @ here.rotation
                c = here.centre + dist * np.array([math.cos(heading), math.sin(heading), 0.0])
                p = c - R @ (here.rotation.T @ (here.centre - here.position))
                moved = SceneBlock(b.class_name, "bumped", p, quat_wxyz(R))
                if self._allowed(b, moved):
                    self._put(b, moved)
                    self._log(
                        i,
                        f"{b.class_name} at ({here.centre[0]:.3f}, {here.centre[1]:.3f}) pushed "
                        f"{dist * 1e3:.0f} mm toward {math.degrees(heading):.0f} deg and "
                        f"turned {math.degrees(turn):+.0f} deg",
                    )
                    return

    def _knock(self, i: int) -> None:
        standing = self._standing()
        if len(standing) < self.after[i] or not standing:
            return
        top = max(standing, key=lambda b: self._pose(b).translation[2])
        if np.linalg.norm(self._pose(top).translation[:2] - self._tcp()[:2]) < _ARM_CLEAR:
            return
        rng = self.rng[i]
        faces = [f for fs in faces_by_category(BLOCK_CLASSES[top.class_name]).values() for f in fs]
        r = self.rules
        for _ in range(200):
            face = faces[int(rng.integers(len(faces)))]
            xy = np.array([rng.uniform(*r.x_range), rng.uniform(*r.y_range)])
            p, R = resting_pose(top.class_name, face, rng.uniform(0, 2 * math.pi), xy, self.table_z)
            block = SceneBlock(top.class_name, face.name, p + [0.0, 0.0, 0.005], quat_wxyz(R))
            if self._allowed(top, block):
                was = self._pose(top).translation
                self._put(top, block)
                self._log(
                    i,
                    f"{top.class_name} knocked off the build at ({was[0]:.3f}, {was[1]:.3f}, "
                    f"{was[2] - self.table_z:.3f}) onto the table at ({xy[0]:.3f}, {xy[1]:.3f}), "
                    f"{face.name}",
                )
                return

    def _watch_grasp(self) -> None:
        """Counts carries (a block between both pads, lifted) and starts a slip in the
        ``after``-th one where the tcp is high and away from the build."""
        held = self._touching_pads()
        if held is None:
            self._free_ticks += 1
            if self._free_ticks >= _LET_GO_TICKS:
                self._held = None
            return
        self._free_ticks = 0
        if held is not self._held:
            self._carries += 1
        self._held = held
        if self._slipping is not None:
            return
        tcp = self._tcp()
        if tcp[2] < self.table_z + _SLIP_HEIGHT or self._near_target(tcp[:2], _SLIP_CLEAR):
            return
        if -float(self.world.tcp_rotation()[2, 2]) < _SLIP_VERTICAL_COS:
            return  # a tilted grasp (a turn): the block would wedge between the pads, not fall
        for i in self._live("slip"):
            if self._carries == self.after[i]:
                # MuJoCo's contact takes the larger friction of the two geoms: both drop
                m = self.world.model
                self._block_friction = m.geom_friction[held.geoms].copy()
                m.geom_friction[self._pads] = _SLIP_FRICTION
                m.geom_friction[held.geoms] = _SLIP_FRICTION
                self._slipping = (i, held, float(self.world.data.time))
                p = self._pose(held).translation
                self._log(i, f"{held.class_name} slips out of the grip at ({p[0]:.3f}, {p[1]:.3f}, "
                          f"{p[2] - self.table_z:.3f})")  # fmt: skip
                return

    def _end_slip(self) -> None:
        if self._slipping is None:
            return
        _, b, since = self._slipping
        gone = self._pose(b).translation[2] < self._tcp()[2] - 0.08
        if gone or self.world.data.time - since > _SLIP_S:
            self._grip_back()

    def _grip_back(self) -> None:
        """The friction of the pads and of the block that slipped as they were."""
        m = self.world.model
        m.geom_friction[self._pads] = self._pad_friction
        m.geom_friction[self._slipping[1].geoms] = self._block_friction
        self._slipping = None

    # -- the safety system -----------------------------------------------------------------
    def _stop_check(self, k: int, n: int) -> str:
        live = self._live("stop")
        if not live:
            return ""
        i = live[0]
        if self.specs[i].during == "landing":
            return self._landing_stop(i)
        if k == 0 and n * self.executor.dt_control >= 1.0:
            self._moves += 1
            if self._moves == self.after[i]:
                self._stop_at = int(self.rng[i].uniform(0.3, 0.7) * n)
        if self._stop_at is not None and k == self._stop_at:
            self._stop_at = None
            self._log(i, f"protective stop {k * self.executor.dt_control:.2f} s into a move")
            return "protective stop: the safety system stopped the arm"
        return ""

    def _landing_stop(self, i: int) -> str:
        """A stop as the block held lands on a target of its class (see the module of the
        fault specs), in the ``after``-th landing: one landing per block held."""
        held = self._touching_pads()
        if held is None:
            return ""
        p = self._pose(held).translation
        if not any(
            n == held.class_name
            and np.linalg.norm(p[:2] - t[:2]) <= _AT_TARGET
            and 0.0 <= p[2] - t[2] <= _LANDING
            for n, t in self.targets
        ):
            return ""
        if held is not self._landing:
            self._landing = held
            self._landings += 1
        if self._landings != self.after[i]:
            return ""
        self._log(i, f"protective stop as {held.class_name} lands on its target")
        return "protective stop: the safety system stopped the arm"

    # -- the camera ------------------------------------------------------------------------
    def _frame(self, frame: Frame) -> Frame:
        self._frames += 1
        for name in ("dropout", "burst"):
            for i in self._live(name):
                if self._frames < self.after[i] or self.rng[i].random() >= self.specs[i].rate:
                    continue
                if name == "dropout":
                    rgb = np.zeros_like(frame.rgb)
                    depth = np.full_like(frame.depth, np.nan)
                    what = f"frame {self._frames}: dead (no depth, black)"
                else:
                    sigma = 1e-3 * self.specs[i].noise_mm
                    noise = self.rng[i].normal(0.0, sigma, frame.depth.shape)
                    depth = (frame.depth + noise).astype(np.float32)
                    rgb = frame.rgb
                    what = f"frame {self._frames}: depth noise {self.specs[i].noise_mm:.0f} mm"
                self._log(i, what)
                return Frame(rgb, depth, frame.intrinsics, frame.T_world_camera, frame.time)
        return frame
