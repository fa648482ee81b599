"""Scenes: which blocks lie where on the table before a task starts.

A :class:`Scene` is plain data (class, posture and pose of each block).  It comes from

- :func:`generate_scene`: a seeded generator for the four task kinds (facts.md sections 2, 4):
  rejection sampling under the seed project's spawn rules (:class:`SpawnRules`), only poses a
  vertical grasp can reach, then the blocks are dropped from 3 cm and left to settle in
  MuJoCo; the scene holds the settled poses.  The same settings and seed give the same scene,
  bit for bit (one seeded ``numpy.random.Generator``; MuJoCo is deterministic);
- :func:`load_scene_yaml`: explicit poses from a YAML file (tests, demos), validated before
  anything is simulated (:class:`~qpcastle.model.ConfigError` naming the file and the field).

In the simulation the blocks are free-joint bodies named ``block_<i>_<class>`` (joint
``block_<i>_<class>_free``), added to the world's spec by the hook :func:`build_scene`.

Frames and words.  Poses are those of the block frame (:mod:`qpcastle.model.blocks`: origin at
the centre of the body's bottom face, z up when upright) in the world, position (m) and
quaternion (w, x, y, z).  A block's *box* is its bounding box with studs,
[-X/2, X/2] x [-Y/2, Y/2] x [0, height]; its *centre* is the centre of that box (world); its
*footprint radius* r is the largest horizontal distance from the centre to a box corner (half
the footprint diagonal for a block lying on a face).  A *posture* is the name of a resting face
(``upright``, ``upside_down``, ``side_x+`` ..., ``tilted_<k>``, see
:attr:`~qpcastle.model.blocks.BlockClass.resting_faces`) or ``leaning`` (on no face: tilted
against another block).  A posture *category* (what settings allow) groups faces by the
canonical face whose down direction is nearest: upright, upside_down, side (x faces), end
(y faces); a Z1 block's tilted faces count as side or end, a shaped block lying on its slope
counts as upside_down.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np
import pinocchio as pin
import yaml
from pydantic import Field, field_validator, model_validator
from scipy.spatial import ConvexHull

from ..ik.analytic import AnalyticIK
from ..model.block_collision import add_block_to_spec
from ..model.blocks import (
    BLOCK_CLASSES,
    BlockClass,
    RestingFace,
    render_mesh,
)
from ..model.config_io import ConfigError, StrictModel, load_yaml_model
from ..model.kinds import POSTURES, TASK_KINDS, Posture, TaskKind
from ..model.mjcf import quat_wxyz
from ..model.robot import RobotModel
from ..model.workcell import Workcell, load_workcell
from ..traj.paths import grasp_pose
from .settings import SimSettings
from .world import ENV_BIT, World

__all__ = [
    "KINDS",
    "POSTURES",
    "PALETTE",
    "Scene",
    "SceneBlock",
    "SceneSettings",
    "SettleResult",
    "SettleSettings",
    "SpawnRules",
    "add_scene_bodies",
    "block_body_name",
    "block_qpos",
    "build_scene",
    "classify_posture",
    "generate_scene",
    "load_scene_yaml",
    "posture_category",
    "resting_pose",
    "save_scene_yaml",
    "scene_world",
    "settle",
    "settle_scene",
    "validate_scene",
]

Kind = TaskKind
KINDS = TASK_KINDS

#: Block colours (RGBA) a generated scene draws from (Mega Bloks-like primaries).
PALETTE: tuple[tuple[float, float, float, float], ...] = (
    (0.80, 0.08, 0.08, 1.0),  # red
    (0.08, 0.30, 0.80, 1.0),  # blue
    (0.95, 0.78, 0.08, 1.0),  # yellow
    (0.08, 0.58, 0.20, 1.0),  # green
    (0.95, 0.45, 0.05, 1.0),  # orange
    (0.50, 0.18, 0.62, 1.0),  # purple
    (0.92, 0.92, 0.90, 1.0),  # white
    (0.30, 0.70, 0.95, 1.0),  # light blue
)

_FACE_TOL = math.radians(10.0)  # a settled block is on a face when its down axis is this close
_ON_TABLE_TOL = 0.002  # m: a block's lowest point is this close to the table top
_UNDER_TABLE_TOL = 0.001  # m: a YAML pose may reach this far into the table top
_OVERLAP_TOL = 0.001  # m: YAML blocks' body boxes may interpenetrate this much
_CANONICAL_DOWN = {
    "upright": np.array([0.0, 0.0, -1.0]),
    "upside_down": np.array([0.0, 0.0, 1.0]),
    "side": (np.array([1.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0])),
    "end": (np.array([0.0, 1.0, 0.0]), np.array([0.0, -1.0, 0.0])),
}


# ----------------------------------------------------------------------------------------------
# Names and geometry


def block_body_name(index: int, class_name: str) -> str:
    """Name of the body of scene block ``index`` (``block_<index>_<class>``)."""
    return f"block_{index}_{class_name}"


@dataclass(frozen=True, eq=False)
class _Geometry:
    """Per-class geometry in the block frame: box corners (8, 3), convex hull vertices (K, 3),
    box centre (3,), radius of the box about its centre (m)."""

    corners: np.ndarray
    hull: np.ndarray
    centre: np.ndarray
    radius: float


@cache
def _geometry(class_name: str) -> _Geometry:
    block = BLOCK_CLASSES[class_name]
    X, Y, _ = block.size
    h = block.height
    corners = np.array(
        [(sx * X / 2, sy * Y / 2, z) for sx in (-1, 1) for sy in (-1, 1) for z in (0, h)]
    )
    vertices = render_mesh(block)[0]
    hull = vertices[ConvexHull(vertices).vertices]
    centre = np.array([0.0, 0.0, h / 2])
    return _Geometry(corners, hull, centre, float(np.linalg.norm(corners[0] - centre)))


def _rot_z(yaw: float) -> np.ndarray:
    return pin.utils.rotate("z", float(yaw))


def _mat(quat: np.ndarray) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
    return R.reshape(3, 3)


def posture_category(face: RestingFace) -> str:
    """The category (upright, upside_down, side, end) of a resting face: the canonical face
    whose down direction (block frame) is nearest to the face's."""
    best, best_dot = "upright", -np.inf
    for name, dirs in _CANONICAL_DOWN.items():
        for d in dirs if isinstance(dirs, tuple) else (dirs,):
            dot = float(np.dot(face.down, d))
            if dot > best_dot + 1e-9:
                best, best_dot = name, dot
    return best


@cache
def _faces_by_category(block: BlockClass) -> dict[str, list[RestingFace]]:
    out: dict[str, list[RestingFace]] = {}
    for face in block.resting_faces:
        out.setdefault(posture_category(face), []).append(face)
    return out


def classify_posture(block: BlockClass, R_world_block: np.ndarray) -> str:
    """The resting face whose down direction is within 10 degrees of the block's (its name),
    else ``leaning``."""
    face = block.face_of(R_world_block, math.degrees(_FACE_TOL))
    return "leaning" if face is None else face.name


# ----------------------------------------------------------------------------------------------
# Scene data


@dataclass(frozen=True, eq=False)
class SceneBlock:
    """One block of a scene.

    class_name: a class of :data:`~qpcastle.model.blocks.BLOCK_CLASSES`.
    posture: resting face name or ``leaning`` (see the module docstring).
    position: (3,) block-frame origin in the world (m); quat: (4,) orientation (w, x, y, z).
    rgba: colour.
    leans_on: index of the block it was spawned leaning against (castle scenes), else None.
    """

    class_name: str
    posture: str
    position: np.ndarray
    quat: np.ndarray
    rgba: tuple[float, float, float, float] = PALETTE[0]
    leans_on: int | None = None

    def __post_init__(self) -> None:
        if self.class_name not in BLOCK_CLASSES:
            raise ValueError(f"unknown block class '{self.class_name}'")
        p = np.array(self.position, dtype=float)
        q = np.array(self.quat, dtype=float)
        if p.shape != (3,) or q.shape != (4,) or not np.all(np.isfinite(np.r_[p, q])):
            raise ValueError("SceneBlock: position (3,) and quat (4,) must be finite")
        n = float(np.linalg.norm(q))
        if abs(n - 1.0) > 1e-6:
            raise ValueError(f"SceneBlock: quat must be a unit quaternion, |q| = {n}")
        p.flags.writeable = False
        q.flags.writeable = False
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "quat", q)
        object.__setattr__(self, "rgba", tuple(float(c) for c in self.rgba))

    @property
    def block(self) -> BlockClass:
        return BLOCK_CLASSES[self.class_name]

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) R_world_block."""
        return _mat(self.quat)

    @property
    def T_world_block(self) -> pin.SE3:
        return pin.SE3(self.rotation, self.position.copy())

    @property
    def qpos(self) -> np.ndarray:
        """(7,) free-joint coordinates: position, then quaternion (w, x, y, z)."""
        return np.concatenate([self.position, self.quat])

    @property
    def centre(self) -> np.ndarray:
        """(3,) world centre of the block's box (m)."""
        return self.rotation @ _geometry(self.class_name).centre + self.position

    @property
    def footprint_radius(self) -> float:
        """Largest horizontal distance (m) from the centre to a corner of the box."""
        return _footprint(self.class_name, self.rotation)[1]

    def hull_world(self) -> np.ndarray:
        """(K, 3) world vertices of the block's convex hull (m)."""
        return _geometry(self.class_name).hull @ self.rotation.T + self.position

    def corners_world(self) -> np.ndarray:
        """(8, 3) world corners of the block's box (m)."""
        return _geometry(self.class_name).corners @ self.rotation.T + self.position


@dataclass(frozen=True, eq=False)
class Scene:
    """The blocks on the table at the start of a task.

    kind: single, per_class, towers or castle (the task it is for).
    seed: the generator's seed (None for a YAML scene without one).
    blocks: block i is body ``block_<i>_<class>``.
    settled: the poses are at rest under gravity (generated scenes; YAML scenes after
        :func:`settle_scene`), not only spawn poses.
    """

    kind: str
    seed: int | None
    blocks: tuple[SceneBlock, ...]
    settled: bool

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"scene kind '{self.kind}': expected one of {', '.join(KINDS)}")
        object.__setattr__(self, "blocks", tuple(self.blocks))

    @property
    def qpos(self) -> np.ndarray:
        """(N, 7) free-joint coordinates of the blocks."""
        return np.array([b.qpos for b in self.blocks]).reshape(-1, 7)

    @property
    def class_names(self) -> tuple[str, ...]:
        return tuple(b.class_name for b in self.blocks)


# ----------------------------------------------------------------------------------------------
# Settings


class SpawnRules(StrictModel):
    """Where generated blocks may appear (facts.md section 2, the seed project's rules), in the
    world frame (m).

    A block's centre (see the module docstring) is sampled uniformly in ``x_range`` x
    ``y_range``; it is rejected when it is within ``r_min`` of the shoulder axis, inside the
    final stand (x > ``final_stand_min_xy[0]`` and y > ``final_stand_min_xy[1]``) for a kind in
    ``final_stand_kinds``, closer to another block than r1 + r2 + ``clearance`` (r: footprint
    radii), when its footprint leaves the table by more than ``table_margin`` (ours: the seed's
    ranges let a long block overhang the edge), or when a vertical grasp (tcp ``grasp_depth``
    below the block's top) or its approach (``approach_height`` above the top) has no IK
    solution.  Sampled poses keep ``sample_margin`` more from each limit, so that the settled
    poses still meet the rules after the drop.

    Blocks are spawned ``drop_height`` above their resting pose.  A leaning block (castle) is
    tilted beyond its tipping angle by ``lean_extra_deg`` (uniform in the range) about a
    horizontal axis, next to a block at least ``lean_partner_min_height`` tall, its lowest
    point ``lean_drop_height`` above the table, its nearest point ``lean_gap`` from the
    neighbour.
    """

    x_range: tuple[float, float] = (0.04, 0.96)
    y_range: tuple[float, float] = (0.23, 0.76)
    r_min: float = Field(0.15, ge=0)
    final_stand_min_xy: tuple[float, float] = (0.6, 0.5)
    final_stand_kinds: tuple[Kind, ...] = ("single", "per_class", "towers")
    clearance: float = Field(0.06, ge=0)
    table_margin: float = Field(0.0, ge=0)
    grasp_depth: float = Field(0.01, ge=0)
    approach_height: float = Field(0.15, ge=0)
    sample_margin: float = Field(0.005, ge=0)
    drop_height: float = Field(0.03, ge=0, le=0.2)
    lean_extra_deg: tuple[float, float] = (8.0, 18.0)
    lean_partner_min_height: float = Field(0.03, gt=0)
    lean_drop_height: float = Field(0.003, ge=0)
    lean_gap: float = Field(0.002, ge=0)
    max_tries_per_block: int = Field(400, ge=1)
    max_restarts: int = Field(25, ge=1)

    @model_validator(mode="after")
    def _ranges(self) -> SpawnRules:
        for name in ("x_range", "y_range", "lean_extra_deg"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"{name}: expected (low, high) with low <= high")
        return self


class SettleSettings(StrictModel):
    """When dropped blocks count as at rest: a bound on the speed of every block's points,
    |v| + |w| rho (v, w: the body's linear and angular velocity, rho: the largest distance of
    a corner of its box from the body origin), below ``speed_tol`` (m/s) for
    ``quiet_time`` (s), checked every ``check_every_steps`` physics steps, not before
    ``min_time`` (s); give up after ``max_time`` (s, simulated)."""

    speed_tol: float = Field(0.001, gt=0)
    quiet_time: float = Field(0.1, ge=0)
    min_time: float = Field(0.15, ge=0)
    max_time: float = Field(4.0, gt=0)
    check_every_steps: int = Field(10, ge=1)


class SceneSettings(StrictModel):
    """What :func:`generate_scene` makes.

    kind: ``single`` (one upright block of a random class from ``classes``); ``per_class``
        (``n_blocks`` upright blocks of distinct classes, default one per class); ``towers``
        (``n_blocks`` blocks, classes drawn with repetition, any allowed posture); ``castle``
        (one block per entry of ``classes``, a design's list, any allowed posture, ``leaning``
        included).
    n_blocks: number of blocks (single: 1; castle: len(classes)).
    classes: class names, or ``all`` (the 11 classes).
    postures: allowed categories; single and per_class allow only upright, leaning needs
        castle.  Each block draws a category uniformly from those its class has, then a face.
    spawn, settle: see :class:`SpawnRules`, :class:`SettleSettings`.
    max_attempts: scenes generated anew when a settled scene breaks a spawn rule (a block
        rolled or tipped during the drop) or does not come to rest.
    """

    kind: Kind
    n_blocks: int | None = Field(None, ge=1, le=40)
    classes: tuple[str, ...] | Literal["all"] = "all"
    postures: tuple[Posture, ...] = ("upright",)
    spawn: SpawnRules = SpawnRules()
    settle: SettleSettings = SettleSettings()
    max_attempts: int = Field(5, ge=1)

    @field_validator("classes")
    @classmethod
    def _known_classes(cls, value):
        if value == "all":
            return value
        if len(value) == 0:
            raise ValueError("expected at least one class")
        for name in value:
            if name not in BLOCK_CLASSES:
                known = ", ".join(BLOCK_CLASSES)
                raise ValueError(f"unknown block class '{name}': expected one of {known}")
        return tuple(value)

    @model_validator(mode="after")
    def _kind_rules(self) -> SceneSettings:
        names = self.class_list
        if len(self.postures) == 0:
            raise ValueError("postures: expected at least one")
        if self.kind in ("single", "per_class") and set(self.postures) != {"upright"}:
            raise ValueError(f"postures: a {self.kind} scene is upright only")
        if "leaning" in self.postures and self.kind != "castle":
            raise ValueError("postures: leaning is for castle scenes only")
        if "leaning" in self.postures and set(self.postures) == {"leaning"}:
            raise ValueError("postures: leaning needs another posture for the blocks leaned on")
        if self.kind == "single" and self.n_blocks not in (None, 1):
            raise ValueError("n_blocks: a single scene has one block")
        if self.kind == "per_class" and self.n_blocks is not None:
            if self.n_blocks > len(set(names)):
                raise ValueError(
                    f"n_blocks: {self.n_blocks} blocks of distinct classes, but only "
                    f"{len(set(names))} classes"
                )
        if self.kind == "towers" and self.n_blocks is None:
            raise ValueError("n_blocks: required for a towers scene")
        if self.kind == "castle":
            if self.classes == "all":
                raise ValueError("classes: a castle scene needs the design's list of classes")
            if self.n_blocks not in (None, len(self.classes)):
                raise ValueError("n_blocks: a castle scene has one block per listed class")
        return self

    @property
    def class_list(self) -> tuple[str, ...]:
        return tuple(BLOCK_CLASSES) if self.classes == "all" else tuple(self.classes)


# ----------------------------------------------------------------------------------------------
# Building the simulation


def add_scene_bodies(
    spec: mujoco.MjSpec, scene: Scene, drop_height: float = 0.0
) -> list[mujoco.MjsBody]:
    """Add the scene's blocks to ``spec`` as free-joint bodies ``block_<i>_<class>`` at their
    poses, raised by ``drop_height`` (m).

    Also turns off the compiler's ``discardvisual`` (on in the URDF, whose compiler settings
    the spec inherits): it would drop the blocks' render meshes (contype = conaffinity = 0).
    """
    spec.compiler.discardvisual = False
    bodies = []
    for i, b in enumerate(scene.blocks):
        name = block_body_name(i, b.class_name)
        body = spec.worldbody.add_body(
            name=name,
            pos=(b.position + np.array([0.0, 0.0, drop_height])).tolist(),
            quat=b.quat.tolist(),
        )
        body.add_freejoint(name=f"{name}_free")
        for geom in add_block_to_spec(spec, body, b.block, f"{name}_", rgba=b.rgba):
            if geom.contype != 0:
                geom.contype = ENV_BIT
                geom.conaffinity = ENV_BIT
        bodies.append(body)
    return bodies


def build_scene(scene: Scene, drop_height: float = 0.0) -> Callable[[mujoco.MjSpec], None]:
    """The ``add_bodies`` hook of :class:`~qpcastle.sim.world.World` that adds ``scene``
    (see :func:`add_scene_bodies`)."""

    def hook(spec: mujoco.MjSpec) -> None:
        add_scene_bodies(spec, scene, drop_height)

    return hook


def scene_world(
    scene: Scene,
    robot: RobotModel,
    settings: SimSettings | None = None,
    drop_height: float = 0.0,
    q0: np.ndarray | None = None,
) -> World:
    """A :class:`World` with the scene's blocks (raised by ``drop_height``), at rest."""
    return World(robot, settings, add_bodies=build_scene(scene, drop_height), q0=q0)


def _block_joints(model: mujoco.MjModel) -> list[tuple[int, int, str]]:
    """(block index, free-joint qpos address, class name) of the scene blocks, by index."""
    out = []
    for j in np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE):
        name = model.body(int(model.jnt_bodyid[j])).name
        if not name.startswith("block_"):
            continue
        index, _, class_name = name.removeprefix("block_").partition("_")
        out.append((int(index), int(model.jnt_qposadr[j]), class_name))
    out.sort()
    if [i for i, _, _ in out] != list(range(len(out))):
        raise ValueError("scene block bodies must be numbered 0, 1, ... without gaps")
    return out


def block_qpos(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(N, 7) free-joint coordinates (position, quaternion w x y z) of the scene blocks."""
    joints = _block_joints(model)
    return np.array([data.qpos[a : a + 7] for _, a, _ in joints]).reshape(-1, 7)


@dataclass(frozen=True)
class SettleResult:
    """Outcome of :func:`settle`: ``qpos`` (N, 7) final block coordinates, ``settled`` (came to
    rest in time), ``sim_time`` (s simulated), ``max_speed`` (m/s, the fastest block point at
    the end), ``wall_s`` (s)."""

    qpos: np.ndarray
    settled: bool
    sim_time: float
    max_speed: float
    wall_s: float


def _dof_addresses(model: mujoco.MjModel, joints) -> list[int]:
    by_qpos = {int(model.jnt_qposadr[j]): int(model.jnt_dofadr[j]) for j in range(model.njnt)}
    return [by_qpos[a] for _, a, _ in joints]


def settle(world: World, settings: SettleSettings | None = None) -> SettleResult:
    """Run the physics with the current controls (the arm held where it is, out of the way)
    until the scene blocks are at rest (see :class:`SettleSettings`) or ``max_time`` has
    passed.  Deterministic: the same model and state give the same result, bit for bit."""
    s = settings if settings is not None else SettleSettings()
    m, d = world.model, world.data
    joints = _block_joints(m)
    rho = [float(np.max(np.linalg.norm(_geometry(c).corners, axis=1))) for _, _, c in joints]
    dofs = _dof_addresses(m, joints)
    dt = m.opt.timestep
    n_total = int(math.ceil(s.max_time / dt))
    t0 = d.time
    wall0 = time.perf_counter()
    quiet = 0.0
    steps = 0
    speed = math.inf
    settled = False
    while steps < n_total:
        n = min(s.check_every_steps, n_total - steps)
        mujoco.mj_step(m, d, nstep=n)
        steps += n
        speed = 0.0
        for r, v in zip(rho, dofs, strict=True):
            lin = d.qvel[v : v + 3]
            ang = d.qvel[v + 3 : v + 6]
            speed = max(speed, math.sqrt(lin @ lin) + math.sqrt(ang @ ang) * r)
        if speed < s.speed_tol and steps * dt >= s.min_time:
            quiet += n * dt
            if quiet >= s.quiet_time - 1e-12:
                settled = True
                break
        else:
            quiet = 0.0
    return SettleResult(
        qpos=block_qpos(m, d),
        settled=settled,
        sim_time=float(d.time - t0),
        max_speed=float(speed),
        wall_s=time.perf_counter() - wall0,
    )


def _settled_blocks(
    blocks: Sequence[SceneBlock], qpos: np.ndarray, world: World
) -> tuple[SceneBlock, ...]:
    out = []
    for i, (b, q) in enumerate(zip(blocks, qpos, strict=True)):
        R = _mat(q[3:])
        posture = classify_posture(b.block, R)
        leans_on = b.leans_on
        if posture == "leaning" and leans_on is None:
            leans_on = _touching_block(world, i)
        out.append(
            SceneBlock(
                class_name=b.class_name,
                posture=posture,
                position=q[:3].copy(),
                quat=q[3:].copy(),
                rgba=b.rgba,
                leans_on=leans_on,
            )
        )
    return tuple(out)


def _touching_block(world: World, index: int) -> int | None:
    """Index of a scene block in contact with block ``index``, if any."""
    m, d = world.model, world.data
    own = world.body_id(block_body_name(index, _block_joints(m)[index][2]))
    for c in d.contact[: d.ncon]:
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        other = b2 if b1 == own else b1 if b2 == own else None
        if other is not None and m.body(other).name.startswith("block_"):
            return int(m.body(other).name.split("_")[1])
    return None


def settle_scene(
    scene: Scene,
    robot: RobotModel,
    sim_settings: SimSettings | None = None,
    settings: SettleSettings | None = None,
    drop_height: float = 0.0,
) -> tuple[Scene, SettleResult]:
    """Drop the scene's blocks from ``drop_height`` (m) above their poses in a fresh world and
    let them settle; returns the scene at its settled poses (postures re-classified,
    ``settled`` True only if they came to rest) and the :class:`SettleResult`."""
    world = scene_world(scene, robot, sim_settings, drop_height)
    result = settle(world, settings)
    blocks = _settled_blocks(scene.blocks, result.qpos, world)
    return Scene(scene.kind, scene.seed, blocks, result.settled), result


# ----------------------------------------------------------------------------------------------
# Spawn rules


def _footprint(class_name: str, R: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre offset (3,) = R c (block origin to box centre) and footprint radius (m)."""
    g = _geometry(class_name)
    c = R @ g.centre
    corners = g.corners @ R.T - c
    return c, float(np.max(np.hypot(corners[:, 0], corners[:, 1])))


@dataclass
class _Checker:
    """The spawn rules of one scene kind, with an extra ``margin`` (m) on each."""

    rules: SpawnRules
    workcell: Workcell
    kind: str
    ik: AnalyticIK
    q_ref: np.ndarray
    shoulder_xy: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.shoulder_xy = np.array(self.workcell.T_world_base.translation[:2])

    def violations(
        self, block: SceneBlock, others: Sequence[SceneBlock], skip: set[int], margin: float
    ) -> str | None:
        """Why ``block`` breaks a rule next to ``others`` (indices in ``skip``: no clearance
        check), or None."""
        r = self.rules
        c = block.centre
        radius = block.footprint_radius
        if np.hypot(*(c[:2] - self.shoulder_xy)) < r.r_min + margin:
            return "in the unreachable zone about the shoulder axis"
        sx, sy = r.final_stand_min_xy
        if self.kind in r.final_stand_kinds and c[0] > sx - margin and c[1] > sy - margin:
            return "on the final stand"
        table = self.workcell.table
        xy = block.corners_world()[:, :2]
        lo = np.array(table.min_xy) - r.table_margin + margin
        hi = np.array(table.max_xy) + r.table_margin - margin
        if np.any(xy < lo) or np.any(xy > hi):
            return "off the table"
        for j, o in enumerate(others):
            if j in skip:
                continue
            gap = np.hypot(*(c[:2] - o.centre[:2]))
            if gap < radius + o.footprint_radius + r.clearance + margin:
                return f"too close to block {j}"
        if not self.reachable(block):
            return "out of reach of a vertical grasp"
        return None

    def reachable(self, block: SceneBlock) -> bool:
        """A vertical grasp at the block's top and its approach have IK solutions."""
        top = float(block.hull_world()[:, 2].max())
        c = block.centre
        yaw = math.atan2(block.rotation[1, 0], block.rotation[0, 0])
        zs = (top - self.rules.grasp_depth, top + self.rules.approach_height)
        T = np.array([grasp_pose(c[0], c[1], z, yaw).homogeneous for z in zs])
        _, ok = self.ik.solve_batch(T, self.q_ref)
        return bool(np.all(ok))


def validate_scene(
    scene: Scene,
    robot: RobotModel,
    rules: SpawnRules | None = None,
    margin: float = 0.0,
) -> list[str]:
    """The spawn rules a scene breaks (empty: none), for each block against those before it
    (a leaning block and the block it leans on are exempt from the clearance rule), and each
    block on the table (its lowest point within 2 mm of the table top)."""
    rules = rules if rules is not None else SpawnRules()
    checker = _Checker(rules, robot.workcell, scene.kind, AnalyticIK(robot), World.Q_HOME.copy())
    top = robot.workcell.table.top_z
    problems = []
    for i, b in enumerate(scene.blocks):
        skip = {j for j in range(i) if b.leans_on == j or scene.blocks[j].leans_on == i}
        why = checker.violations(b, scene.blocks[:i], skip, margin)
        if why:
            problems.append(f"block {i} ({b.class_name}): {why}")
        low = float(b.hull_world()[:, 2].min())
        if abs(low - top) > _ON_TABLE_TOL:
            problems.append(
                f"block {i} ({b.class_name}): lowest point {low:.4f} m, not on the table"
            )
    return problems


# ----------------------------------------------------------------------------------------------
# Generation


def resting_pose(
    class_name: str, face: RestingFace, yaw: float, xy: np.ndarray, table_z: float
) -> tuple[np.ndarray, np.ndarray]:
    """Position and rotation of a block on ``face`` at ``yaw`` with its centre above ``xy``."""
    R = _rot_z(yaw) @ face.R_face
    c, _ = _footprint(class_name, R)
    p = np.array([xy[0] - c[0], xy[1] - c[1], table_z + face.height])
    return p, R


def _free_area(rules: SpawnRules, kind: str, workcell: Workcell) -> float:
    """Area (m^2) of the sampling rectangle outside the shoulder zone and the final stand."""
    (x0, x1), (y0, y1) = rules.x_range, rules.y_range
    n = 200
    xs = np.linspace(x0, x1, n)
    ys = np.linspace(y0, y1, n)
    X, Y = np.meshgrid(xs, ys)
    sxy = workcell.T_world_base.translation[:2]
    free = np.hypot(X - sxy[0], Y - sxy[1]) >= rules.r_min
    if kind in rules.final_stand_kinds:
        sx, sy = rules.final_stand_min_xy
        free &= ~((X > sx) & (Y > sy))
    return float(free.mean() * (x1 - x0) * (y1 - y0))


class _Sampler:
    def __init__(self, settings: SceneSettings, rng: np.random.Generator, checker: _Checker):
        self.s = settings
        self.rules = settings.spawn
        self.rng = rng
        self.checker = checker
        self.table_z = checker.workcell.table.top_z

    def classes(self) -> list[str]:
        s, rng = self.s, self.rng
        names = s.class_list
        if s.kind == "single":
            return [names[rng.integers(len(names))]]
        if s.kind == "per_class":
            unique = list(dict.fromkeys(names))
            n = s.n_blocks if s.n_blocks is not None else len(unique)
            return [unique[k] for k in rng.permutation(len(unique))[:n]]
        if s.kind == "towers":
            return [names[k] for k in rng.integers(len(names), size=s.n_blocks)]
        return list(names)

    def category(self, class_name: str, leaning_ok: bool) -> str:
        faces = _faces_by_category(BLOCK_CLASSES[class_name])
        options = [p for p in self.s.postures if p in faces or (p == "leaning" and leaning_ok)]
        if not options:
            options = ["upright"]
        return options[self.rng.integers(len(options))]

    def face(self, class_name: str, category: str) -> RestingFace:
        faces = _faces_by_category(BLOCK_CLASSES[class_name])[category]
        return faces[self.rng.integers(len(faces))]

    def colour(self) -> tuple[float, ...]:
        return PALETTE[self.rng.integers(len(PALETTE))]

    def resting(self, class_name: str, category: str) -> SceneBlock:
        r, rng = self.rules, self.rng
        face = self.face(class_name, category)
        yaw = rng.uniform(0.0, 2 * math.pi)
        xy = np.array([rng.uniform(*r.x_range), rng.uniform(*r.y_range)])
        p, R = resting_pose(class_name, face, yaw, xy, self.table_z)
        return SceneBlock(class_name, face.name, p, quat_wxyz(R), self.colour())

    def leaning(self, class_name: str, placed: list[SceneBlock]) -> SceneBlock | None:
        """A block tilted against one of ``placed`` (None: no block to lean on)."""
        r, rng = self.rules, self.rng
        partners = [
            j
            for j, o in enumerate(placed)
            if o.posture != "leaning"
            and o.hull_world()[:, 2].max() - self.table_z >= r.lean_partner_min_height
            and not any(b.leans_on == j for b in placed)
        ]
        if not partners:
            return None
        j = partners[rng.integers(len(partners))]
        partner = placed[j]
        base_options = [p for p in self.s.postures if p != "leaning"]
        faces = _faces_by_category(BLOCK_CLASSES[class_name])
        base_options = [p for p in base_options if p in faces] or ["upright"]
        face = self.face(class_name, base_options[rng.integers(len(base_options))])
        # the partner's horizontal axes; lean across one of its four sides
        Rp = partner.rotation
        ux = Rp[:, 0] - Rp[2, 0] * np.array([0, 0, 1.0])
        if np.linalg.norm(ux[:2]) < 1e-6:
            ux = Rp[:, 1] - Rp[2, 1] * np.array([0, 0, 1.0])
        ux /= np.linalg.norm(ux)
        uy = np.cross([0.0, 0.0, 1.0], ux)
        side = int(rng.integers(4))
        d = (ux, uy, -ux, -uy)[side]
        psi = math.atan2(d[1], d[0]) + 0.5 * math.pi * int(rng.integers(4))
        R0 = _rot_z(psi) @ face.R_face
        hull = _geometry(class_name).hull @ R0.T  # block origin at 0, resting at z = face.height
        hull[:, 2] += face.height
        # tipping angle about the near bottom edge (the -d side): the edge's offset from the CoM
        com = R0 @ BLOCK_CLASSES[class_name].com + np.array([0, 0, face.height])
        near = float((hull @ d).min())
        tip = math.atan2(float(com @ d) - near, float(com[2]))
        theta = tip + math.radians(rng.uniform(*r.lean_extra_deg))
        if theta >= math.radians(75.0):
            return None
        k = np.cross(d, [0.0, 0.0, 1.0])
        R = pin.exp3(theta * k) @ R0
        pts = _geometry(class_name).hull @ R.T
        e_partner = float(((partner.hull_world() - partner.centre) @ d).max())
        lateral = np.cross([0.0, 0.0, 1.0], d)
        e_lat = float(np.abs((partner.hull_world() - partner.centre) @ lateral).max())
        shift = rng.uniform(-0.5, 0.5) * e_lat
        along = float(partner.centre @ d) + e_partner + r.lean_gap - float((pts @ d).min())
        pc = pts.mean(axis=0)
        p = partner.centre.copy()
        p += (along - float(p @ d)) * d
        p += (float(partner.centre @ lateral) + shift - float((p + pc) @ lateral)) * lateral
        p[2] = self.table_z + r.lean_drop_height - float(pts[:, 2].min())
        return SceneBlock(class_name, "leaning", p, quat_wxyz(R), self.colour(), leans_on=j)

    def sample(self) -> list[SceneBlock]:
        s, r = self.s, self.rules
        names = self.classes()
        radii = [_geometry(c).radius for c in names]
        need = sum(math.pi * (rad + 0.5 * r.clearance) ** 2 for rad in radii)
        area = _free_area(r, s.kind, self.checker.workcell)
        if need > 0.9 * area:
            raise ValueError(
                f"scene: could not place {len(names)} blocks: they need about {need:.3f} m^2 "
                f"with their clearance, the free area is {area:.3f} m^2 (too many for the free "
                "area?)"
            )
        for _ in range(r.max_restarts):
            placed: list[SceneBlock] = []
            for class_name in names:
                block = self._place(class_name, placed)
                if block is None:
                    break
                placed.append(block)
            else:
                return placed
        raise ValueError(
            f"scene: could not place {len(names)} blocks ({', '.join(names)}) in "
            f"{r.max_restarts} attempts of {r.max_tries_per_block} tries per block "
            "(too many for the free area?)"
        )

    def _place(self, class_name: str, placed: list[SceneBlock]) -> SceneBlock | None:
        margin = self.rules.sample_margin
        for _ in range(self.rules.max_tries_per_block):
            category = self.category(class_name, leaning_ok=bool(placed))
            block = None
            if category == "leaning":
                block = self.leaning(class_name, placed)
            if block is None:
                if category == "leaning":
                    category = self.category(class_name, leaning_ok=False)
                    if category == "leaning":
                        continue
                block = self.resting(class_name, category)
            skip = {block.leans_on} if block.leans_on is not None else set()
            if self.checker.violations(block, placed, skip, margin) is None:
                return block
        return None


def generate_scene(
    settings: SceneSettings,
    seed: int,
    robot: RobotModel,
    workcell: Workcell | None = None,
    sim_settings: SimSettings | None = None,
) -> Scene:
    """A random scene of ``settings.kind`` from ``seed``, dropped and settled in MuJoCo.

    Blocks are placed one by one by rejection sampling (:class:`SpawnRules`); a scene that
    cannot be completed is started over, up to ``max_restarts`` times.  The sampled poses are
    then dropped from ``drop_height`` in a world with the arm at its home configuration and
    settled (:func:`settle`); a settled scene that breaks a rule (a block rolled or tipped
    over) or does not come to rest is drawn anew, up to ``settings.max_attempts`` times.

    Args:
        workcell: the table and mount of the spawn rules (default the robot's).
        sim_settings: physics of the settling world (default :class:`SimSettings`).

    Raises:
        ValueError: the blocks do not fit (raised before anything is simulated), or no
            attempt gave a valid settled scene.
    """
    cell = workcell if workcell is not None else robot.workcell
    rng = np.random.default_rng(seed)
    checker = _Checker(settings.spawn, cell, settings.kind, AnalyticIK(robot), World.Q_HOME.copy())
    sampler = _Sampler(settings, rng, checker)
    problems: list[str] = []
    for _ in range(settings.max_attempts):
        blocks = sampler.sample()
        spawn = Scene(settings.kind, int(seed), tuple(blocks), settled=False)
        world = scene_world(spawn, robot, sim_settings, settings.spawn.drop_height)
        result = settle(world, settings.settle)
        settled = Scene(
            settings.kind, int(seed), _settled_blocks(blocks, result.qpos, world), result.settled
        )
        if not result.settled:
            problems = [f"blocks still moving at {result.max_speed:.4f} m/s"]
            continue
        problems = validate_scene(settled, robot, settings.spawn)
        if not problems:
            return settled
    raise ValueError(
        f"scene: no valid settled scene in {settings.max_attempts} attempts (last: "
        f"{'; '.join(problems)})"
    )


# ----------------------------------------------------------------------------------------------
# YAML scenes


class _YamlBlock(StrictModel):
    """One block of a YAML scene: ``class`` and either ``posture`` (a resting face name of the
    class) with ``xy`` (centre of the block's box, m) and ``yaw`` (rad), or an explicit
    ``position`` (block-frame origin, m) with ``rpy`` (rad, fixed axes X, Y, Z) or ``quat``
    (w, x, y, z)."""

    class_name: str = Field(alias="class")
    posture: str | None = None
    xy: tuple[float, float] | None = None
    yaw: float = 0.0
    position: tuple[float, float, float] | None = None
    rpy: tuple[float, float, float] | None = None
    quat: tuple[float, float, float, float] | None = None
    rgba: tuple[float, float, float, float] | None = None
    leans_on: int | None = Field(None, ge=0)

    @field_validator("class_name")
    @classmethod
    def _known(cls, value: str) -> str:
        if value not in BLOCK_CLASSES:
            raise ValueError(
                f"unknown block class '{value}': expected one of {', '.join(BLOCK_CLASSES)}"
            )
        return value

    @model_validator(mode="after")
    def _one_pose(self) -> _YamlBlock:
        if self.position is not None:
            if self.xy is not None:
                raise ValueError("give either position (with rpy or quat) or posture with xy")
            if self.rpy is not None and self.quat is not None:
                raise ValueError("give rpy or quat, not both")
            if self.quat is not None and not 0.5 < np.linalg.norm(self.quat) < 2.0:
                raise ValueError("quat: expected a unit quaternion (w, x, y, z)")
        elif self.posture is None or self.xy is None:
            raise ValueError("expected a pose: posture with xy (and yaw), or position")
        return self


class _YamlScene(StrictModel):
    kind: Kind
    seed: int | None = None
    settled: bool = False
    blocks: list[_YamlBlock] = Field(min_length=1)


def _obb_overlap(a: SceneBlock, b: SceneBlock, tol: float) -> bool:
    """Whether the body boxes (without studs) of two blocks, shrunk by ``tol``, intersect
    (separating axis test)."""

    def box(blk: SceneBlock):
        X, Y, H = blk.block.size
        half = np.array([X / 2, Y / 2, H / 2]) - tol
        R = blk.rotation
        return R @ np.array([0.0, 0.0, H / 2]) + blk.position, R, half

    ca, Ra, ha = box(a)
    cb, Rb, hb = box(b)
    t = cb - ca
    axes = [Ra[:, i] for i in range(3)] + [Rb[:, i] for i in range(3)]
    axes += [np.cross(Ra[:, i], Rb[:, j]) for i in range(3) for j in range(3)]
    for axis in axes:
        n = np.linalg.norm(axis)
        if n < 1e-9:
            continue
        axis = axis / n
        ra = float(np.sum(ha * np.abs(Ra.T @ axis)))
        rb = float(np.sum(hb * np.abs(Rb.T @ axis)))
        if abs(float(t @ axis)) > ra + rb:
            return False
    return True


def load_scene_yaml(path: str | Path, workcell: Workcell | None = None) -> Scene:
    """A scene with explicit poses from YAML (see :class:`_YamlBlock` for one block)::

        kind: towers
        blocks:
          - {class: X1-Y2-Z2, posture: upright, xy: [0.30, 0.55], yaw: 0.4}
          - {class: X1-Y4-Z1, position: [0.25, 0.35, 0.866], rpy: [0, 0, 1.57]}

    Raises:
        ConfigError: naming the file and the field: bad YAML or fields, an unknown class or
            resting face, a block reaching into the table top (more than 1 mm) or not above
            it, two blocks whose bodies overlap (more than 1 mm).
    """
    cell = workcell if workcell is not None else load_workcell()
    raw = load_yaml_model(path, _YamlScene)
    table = cell.table
    blocks: list[SceneBlock] = []
    for i, yb in enumerate(raw.blocks):
        where = f"blocks.{i}"
        block = BLOCK_CLASSES[yb.class_name]
        rgba = yb.rgba if yb.rgba is not None else PALETTE[i % len(PALETTE)]
        if yb.position is None:
            face = next((f for f in block.resting_faces if f.name == yb.posture), None)
            if face is None:
                names = ", ".join(f.name for f in block.resting_faces)
                raise ConfigError(
                    path, f"{where}.posture", f"a resting face of {block.name}: one of {names}"
                )
            p, R = resting_pose(block.name, face, yb.yaw, np.array(yb.xy), table.top_z)
            posture = face.name
        else:
            p = np.array(yb.position, dtype=float)
            if yb.quat is not None:
                q = np.array(yb.quat, dtype=float)
                R = _mat(q / np.linalg.norm(q))
            else:
                R = pin.rpy.rpyToMatrix(*(yb.rpy if yb.rpy is not None else (0.0, 0.0, 0.0)))
            posture = yb.posture if yb.posture is not None else classify_posture(block, R)
            names = [f.name for f in block.resting_faces] + ["leaning"]
            if posture not in names:
                raise ConfigError(
                    path, f"{where}.posture", f"a resting face of {block.name} or leaning"
                )
        if yb.quat is not None:
            q = np.array(yb.quat, dtype=float)
            n = float(np.linalg.norm(q))
            quat = q if abs(n - 1.0) <= 1e-12 else q / n  # keep a unit quaternion bit for bit
        else:
            quat = quat_wxyz(R)
        sb = SceneBlock(block.name, posture, p, quat, rgba, yb.leans_on)
        low = float(sb.hull_world()[:, 2].min())
        if low < table.top_z - _UNDER_TABLE_TOL:
            raise ConfigError(
                path,
                f"{where}.position",
                f"a pose on or above the table: the block's bottom is at z = {low:.4f} m, "
                f"below the table top at {table.top_z:.3f} m",
            )
        c = sb.centre
        inside = np.all(c[:2] >= table.min_xy) and np.all(c[:2] <= table.max_xy)
        if not inside:
            field_name = f"{where}.position" if yb.position is not None else f"{where}.xy"
            raise ConfigError(path, field_name, "a block centre above the table top")
        for j, other in enumerate(blocks):
            if _obb_overlap(sb, other, _OVERLAP_TOL):
                raise ConfigError(path, where, f"a block apart from block {j} (they overlap)")
        blocks.append(sb)
    for i, b in enumerate(blocks):
        if b.leans_on is not None and b.leans_on >= len(blocks):
            raise ConfigError(path, f"blocks.{i}.leans_on", f"a block index below {len(blocks)}")
    return Scene(raw.kind, raw.seed, tuple(blocks), raw.settled)


def save_scene_yaml(scene: Scene, path: str | Path) -> None:
    """Write ``scene`` as YAML with explicit poses (position, quat); :func:`load_scene_yaml`
    reads it back exactly (floats are written with all their digits)."""
    blocks = []
    for b in scene.blocks:
        entry = {
            "class": b.class_name,
            "posture": b.posture,
            "position": [float(v) for v in b.position],
            "quat": [float(v) for v in b.quat],
            "rgba": [float(v) for v in b.rgba],
        }
        if b.leans_on is not None:
            entry["leans_on"] = int(b.leans_on)
        blocks.append(entry)
    doc = {"kind": scene.kind, "seed": scene.seed, "settled": scene.settled, "blocks": blocks}
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
