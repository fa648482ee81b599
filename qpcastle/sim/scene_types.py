"""Scene data: blocks, postures and the settings of scenes (see :mod:`qpcastle.sim.scenes`).

A :class:`Scene` is plain data (class, posture and pose of each block); where scenes come
from is said in :mod:`qpcastle.sim.scenes`.  In the simulation the blocks are free-joint bodies
named :func:`block_body_name` (``block_<i>_<class>``).

Frames and words.  Poses are those of the block frame (:mod:`qpcastle.model.blocks`: origin at
the centre of the body's bottom face, z up when upright) in the world, position (m) and
quaternion (w, x, y, z).  A block's *box* is its bounding box with studs,
[-X/2, X/2] x [-Y/2, Y/2] x [0, height]; its *centre* is the centre of that box (world); its
*footprint radius* r is the largest horizontal distance from the centre to a box corner (half
the footprint diagonal for a block lying on a face).  A *posture* is the name of a resting face
(``upright``, ``upside_down``, ``side_x+`` ..., ``tilted_<k>``, see
:attr:`~qpcastle.model.blocks.BlockClass.resting_faces`) or ``leaning`` (on no face: tilted
against another block); a block of a *heap* lies on a face on top of another block.  A
posture *category* (what settings allow) groups faces by the canonical face whose down
direction is nearest: upright, upside_down, side (x faces), end (y faces); a Z1 block's tilted
faces count as side or end, a shaped block lying on its slope counts as upside_down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import Literal

import mujoco
import numpy as np
import pinocchio as pin
from pydantic import Field, field_validator, model_validator
from scipy.spatial import ConvexHull

from ..model.block_mesh import render_mesh
from ..model.blocks import BLOCK_CLASSES, BlockClass, RestingFace
from ..model.config_io import StrictModel
from ..model.kinds import TASK_KINDS, Posture, TaskKind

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


def _footprint(class_name: str, R: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre offset (3,) = R c (block origin to box centre) and footprint radius (m)."""
    g = _geometry(class_name)
    c = R @ g.centre
    corners = g.corners @ R.T - c
    return c, float(np.max(np.hypot(corners[:, 0], corners[:, 1])))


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
def faces_by_category(block: BlockClass) -> dict[str, list[RestingFace]]:
    """A class's resting faces by posture category (``upright``, ``side``, ...)."""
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
    rests_on: index of the block it lies on (a heap: castle and towers scenes), else None.
    """

    class_name: str
    posture: str
    position: np.ndarray
    quat: np.ndarray
    rgba: tuple[float, float, float, float] = PALETTE[0]
    leans_on: int | None = None
    rests_on: int | None = None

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
    poses still meet the rules after the drop.  A scene whose blocks would need more than 90 %
    of the free area with ``clearance`` (a castle of many blocks) is spread with the largest
    clearance that fits, down to ``min_clearance`` (the gripper opened for a block, 12 mm wider
    than it on each side with 4 mm pads, still clears a neighbour that far away).

    Blocks are spawned ``drop_height`` above their resting pose.  A leaning block (castle) is
    tilted beyond its tipping angle by ``lean_extra_deg`` (uniform in the range) about a
    horizontal axis, next to a block at least ``lean_partner_min_height`` tall, its lowest
    point ``lean_drop_height`` above the table, its nearest point ``lean_gap`` from the
    neighbour.  A block of a heap (castle, towers) is spawned on a face over the middle of the
    top of a block resting on the table or on one other block (heaps of two or three), at least
    ``heap_edge_margin`` from the table's edges, its lowest point ``heap_drop_height`` above
    that block's highest.
    """

    x_range: tuple[float, float] = (0.04, 0.96)
    y_range: tuple[float, float] = (0.23, 0.76)
    r_min: float = Field(0.15, ge=0)
    final_stand_min_xy: tuple[float, float] = (0.6, 0.5)
    final_stand_kinds: tuple[Kind, ...] = ("single", "per_class", "towers")
    clearance: float = Field(0.06, ge=0)
    min_clearance: float = Field(0.035, ge=0)
    table_margin: float = Field(0.0, ge=0)
    grasp_depth: float = Field(0.01, ge=0)
    approach_height: float = Field(0.15, ge=0)
    sample_margin: float = Field(0.005, ge=0)
    drop_height: float = Field(0.03, ge=0, le=0.2)
    lean_extra_deg: tuple[float, float] = (8.0, 18.0)
    lean_partner_min_height: float = Field(0.03, gt=0)
    lean_drop_height: float = Field(0.003, ge=0)
    lean_gap: float = Field(0.002, ge=0)
    heap_drop_height: float = Field(0.003, ge=0, le=0.05)
    heap_edge_margin: float = Field(0.08, ge=0)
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
        included); castle and towers also ``heap`` (a block lying on another, heaps of two or
        three).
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
        if "heap" in self.postures and self.kind not in ("castle", "towers"):
            raise ValueError("postures: heap is for castle and towers scenes only")
        if "heap" in self.postures and not set(self.postures) - {"leaning", "heap"}:
            raise ValueError("postures: heap needs a resting posture for the blocks of a heap")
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
