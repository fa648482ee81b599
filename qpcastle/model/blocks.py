"""The 11 block classes (Mega Bloks-like bricks) and the geometry generated from them in code.

Units and frames.  Lengths in metres, masses in kg, angles in radians.  The *block frame* has
its origin at the centre of the bottom face of the body, z up in the natural (upright) posture,
x along the short side X and y along the long side Y; for the shaped variants (CHAMFER and
FILLET) the shaped end is -y (TWINFILLET is shaped at both ends).  Everything below is in the
block frame unless a name says otherwise (``R_face`` maps block-frame vectors to the world).

What a block is made of (measured on the seed's reference meshes, facts.md section 3):
- a hollow body, open at the bottom: outer walls 1.2 mm thick, the top plate (or the shaped
  shell of a variant) 1.2 mm thick measured along its normal, and 1.0 mm dividers across the
  full height between the 32 mm cells (none in TWINFILLET);
- studs: hollow tubes of outer diameter 26.48 mm and 1.2 mm wall, 19.5 mm tall above the body
  top, with a 45-degree bevel over their top 4 mm that ends in a flat top of diameter 18.48 mm
  closed by a 1.2 mm cap.  The plate is open under each stud (a hole of the tube's inner
  diameter), so the stud of a block below nests inside the body above: a stacked block rests
  with its body bottom on the lower body's top, and the stacking pitch is the body height
  (37.5 mm for Z2, 18.5 mm for Z1: there the lower stud's bevel reaches into the hollow stud);
- the body top z = f(y) of a variant (:class:`TopProfile`): CHAMFER a 30-degree plane from
  z = 19.0 mm at y = -31.5 mm to the top at y = +0.5 mm; TWINFILLET two quarter circles of
  radius 18 mm at both ends; X1-Y3-Z2-FILLET one convex arc of radius 115.6 mm from z = 18.5 mm
  at y = -47.5 mm, tangent to the top at y = +16 mm; X2-Y2-Z2-FILLET a quarter circle of
  radius 18.5 mm over y in [-31.5, -13] mm.

Generated geometry (no mesh file is shipped or loaded), in modules of its own:
- :mod:`.block_mesh`: ``render_mesh`` (a closed, consistently oriented triangle mesh of the
  hollow solid; its volume and bounding box match the reference meshes within about 1 %),
  ``mass_properties`` and ``surface_points`` (the outer visible surface, for registration
  templates);
- :mod:`.block_collision`: ``collision_pieces`` (a few convex pieces for MuJoCo) and
  ``add_block_to_spec`` (the collision geoms, one render geom and the inertia of the solid,
  added to a body of a ``mujoco.MjSpec``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

__all__ = [
    "ABS_DENSITY",
    "BLOCK_CLASSES",
    "BlockClass",
    "COLLISION_GROUP",
    "FACE_NAMES",
    "ProfileShape",
    "RENDER_GROUP",
    "RestingFace",
    "STUD_HEIGHT",
    "STUD_RADIUS",
    "TopProfile",
    "get_block_class",
]

#: Density of ABS (kg/m^3); the mass of a block is this times the volume of its solid.
ABS_DENSITY = 1050.0
#: MuJoCo geom groups: collision pieces (hidden in the viewer by default) and the render mesh.
COLLISION_GROUP = 3
RENDER_GROUP = 2
#: Names of the canonical resting postures, see :class:`RestingFace`.
FACE_NAMES = ("upright", "upside_down", "side_x+", "side_x-", "end_y+", "end_y-")

# Dimensions measured on the reference meshes (m).
_PITCH = 0.032  # stud / cell pitch; a block is n * pitch - 1 mm long
_CLEARANCE = 0.001
_WALL = 0.0012  # outer walls
_SHELL = 0.0012  # top plate and shaped shell, along the normal
_DIVIDER = 0.001  # between cells, full height
_STUD_R = 0.01324  # outer radius of the stud tube
_STUD_WALL = 0.0012
_STUD_H = 0.0195  # above the body top
_STUD_BEVEL = 0.004  # 45-degree bevel at the top: flat top radius _STUD_R - _STUD_BEVEL
_Z1, _Z2 = 0.0185, 0.0375  # body heights
#: A stud's outer radius and how far it stands above the body top (m).
STUD_RADIUS, STUD_HEIGHT = _STUD_R, _STUD_H

# Tessellation.
_N_CIRCLE = 32  # render mesh: segments per stud circle (multiple of 4: 4-fold symmetric)
_N_CIRCLE_COLLISION = 16
_ARC_TOL = 5e-5  # render mesh: chord error of the fillet arcs (m)
_ARC_TOL_COLLISION = 5e-4
# Collision studs start this far above the body top: in a Z1 block the bevel of the stud
# below reaches 1 mm above the body top, inside the (hollow) stud.
_STUD_COLLISION_GAP = 0.0012
# Collision bodies are solid above this height: the studs of a block below reach 19.5 mm in.
_CORE_BOTTOM = _STUD_H + 0.0005

_MIN_SUPPORT_MARGIN = 0.002  # a resting posture needs the CoM this far inside its support (m)

_TAG_OUTER, _TAG_BOTTOM, _TAG_INNER = 0, 1, 2


# ----------------------------------------------------------------------------------------------
# Body-top profile


@dataclass(frozen=True)
class ProfileShape:
    """A shaped end of the body top, a function of y only (extruded along x).

    ``side`` -1: the shape spans y from -Y/2 to ``y_flat``; +1: from ``y_flat`` to +Y/2.
    ``kind`` "slope": the plane z = H - slope * |y - y_flat|; "arc": the convex circular arc of
    centre (``y_flat``, ``z_centre``) and ``radius``, tangent to the flat top z = H at
    ``y_flat`` (so ``z_centre = H - radius``).  Lengths in m, block frame.
    """

    side: Literal[-1, 1]
    kind: Literal["slope", "arc"]
    y_flat: float
    slope: float = 0.0
    radius: float = 0.0
    z_centre: float = 0.0


@dataclass(frozen=True)
class TopProfile:
    """The body top z = f(y) (m, block frame) over y in [-Y/2, Y/2]: flat at the body height H
    except for at most one :class:`ProfileShape` per end.  The shell under it is ``_SHELL``
    thick along the normal, so the underside (the ceiling of the hollow) is g(y)."""

    body_height: float
    half_length: float
    shapes: tuple[ProfileShape, ...] = ()

    def __post_init__(self) -> None:
        sides = [s.side for s in self.shapes]
        if len(set(sides)) != len(sides):
            raise ValueError("TopProfile: at most one shape per end")

    @property
    def flat_range(self) -> tuple[float, float]:
        """Interval of y where the top is flat (z = H)."""
        lo, hi = -self.half_length, self.half_length
        for s in self.shapes:
            if s.side < 0:
                lo = max(lo, s.y_flat)
            else:
                hi = min(hi, s.y_flat)
        return lo, hi

    @property
    def inner_flat_range(self) -> tuple[float, float]:
        """Interval of y where the underside of the top is flat (z = H - shell)."""
        lo, hi = -math.inf, math.inf
        for s in self.shapes:
            y = s.y_flat
            if s.kind == "slope":
                y += s.side * -_SHELL * (math.hypot(1.0, s.slope) - 1.0) / s.slope
            if s.side < 0:
                lo = max(lo, y)
            else:
                hi = min(hi, y)
        return lo, hi

    def z(self, y: np.ndarray | float) -> np.ndarray:
        """Body top f(y) (m)."""
        y = np.asarray(y, dtype=float)
        z = np.full(y.shape, self.body_height)
        for s in self.shapes:
            d = s.side * (y - s.y_flat)  # distance into the shaped end, >= 0 there
            on = d > 0
            if s.kind == "slope":
                zs = self.body_height - s.slope * d
            else:
                zs = s.z_centre + np.sqrt(np.maximum(s.radius**2 - d**2, 0.0))
            z = np.where(on, np.minimum(z, zs), z)
        return z

    def inner_z(self, y: np.ndarray | float) -> np.ndarray:
        """Underside of the top g(y) (m): the body top offset inward by the shell thickness."""
        y = np.asarray(y, dtype=float)
        z = np.full(y.shape, self.body_height - _SHELL)
        for s in self.shapes:
            d = s.side * (y - s.y_flat)
            if s.kind == "slope":
                zs = self.body_height - s.slope * d - _SHELL * math.hypot(1.0, s.slope)
                z = np.minimum(z, zs)
            else:
                r = s.radius - _SHELL
                zs = s.z_centre + np.sqrt(np.maximum(r**2 - d**2, 0.0))
                z = np.where(d > 0, np.minimum(z, zs), z)
        return z

    def _arc_angles(self, s: ProfileShape, tol: float) -> np.ndarray:
        reach = self.half_length - s.side * s.y_flat
        theta_max = math.asin(min(1.0, reach / s.radius))
        step = 2.0 * math.acos(1.0 - tol / s.radius)
        n = max(2, math.ceil(theta_max / step))
        return np.linspace(0.0, theta_max, n + 1)

    def samples(self, tol: float = _ARC_TOL) -> np.ndarray:
        """Breakpoints y (sorted, m) of the polyline approximating f within chord error tol."""
        ys = [-self.half_length, self.half_length]
        for s in self.shapes:
            ys.append(s.y_flat)
            if s.kind == "arc":
                ys.extend(s.y_flat + s.side * s.radius * np.sin(self._arc_angles(s, tol)))
        return _sorted_unique(np.clip(ys, -self.half_length, self.half_length))

    def inner_samples(self, y_lo: float, y_hi: float, tol: float = _ARC_TOL) -> np.ndarray:
        """Breakpoints y in [y_lo, y_hi] (sorted, m) of the polyline approximating g."""
        ys = [y_lo, y_hi, *self.inner_flat_range]
        for s in self.shapes:
            if s.kind == "arc":
                r = s.radius - _SHELL
                ys.extend(s.y_flat + s.side * r * np.sin(self._arc_angles(s, tol)))
        ys = np.asarray(ys)
        return _sorted_unique(ys[(ys >= y_lo) & (ys <= y_hi)])


def _sorted_unique(values, tol: float = 1e-9) -> np.ndarray:
    v = np.sort(np.asarray(values, dtype=float))
    keep = np.concatenate([[True], np.diff(v) > tol])
    return v[keep]


# ----------------------------------------------------------------------------------------------
# Block classes


@dataclass(frozen=True)
class RestingFace:
    """A stable resting posture of a block on a horizontal table.

    ``R_face`` (3x3) maps block-frame vectors to the world with the block resting on the table
    (any yaw about the world z axis, applied on the left, gives another valid pose);
    ``height`` (m) is the height of the block-frame origin above the table in that posture;
    ``down`` is the block-frame outward normal of the supporting face; ``margin`` (m) is the
    distance from the projected centre of mass to the nearest edge of the support polygon.
    """

    name: str
    R_face: np.ndarray
    height: float
    down: np.ndarray
    margin: float


@dataclass(frozen=True, eq=False)
class BlockClass:
    """One of the block classes: what the block is, in the block frame (m, kg, rad).

    Fields:
        name: class name, e.g. "X1-Y2-Z2".
        size: (X, Y, body height) of the body without the studs.
        studs: (N, 2) stud centres (x, y) on the body top.
        variant: None, "CHAMFER", "TWINFILLET" or "FILLET".
        symmetry_yaw: yaw angles (rad, in [0, 2 pi)) about the block z axis that map the block
            onto itself in its natural posture.
        profile: the body-top shape f(y).
        dividers: whether 1 mm walls separate the cells of the hollow body.
        cells: number of 32 mm cells along x and y (the "X" and "Y" of the name).

    Derived (computed once, from the generated solid): ``height`` (with studs), ``volume``,
    ``mass`` (ABS), ``com``, ``inertia`` (about the CoM, block axes) and ``resting_faces``.
    Equality is identity: use the instances of :data:`BLOCK_CLASSES`.
    """

    name: str
    size: tuple[float, float, float]
    studs: np.ndarray
    variant: str | None
    symmetry_yaw: tuple[float, ...]
    profile: TopProfile
    dividers: bool = True
    cells: tuple[int, int] = (1, 1)

    def __post_init__(self) -> None:
        if len(self.size) != 3 or min(self.size) <= 0:
            raise ValueError(f"{self.name}: size must be three positive lengths, got {self.size}")
        studs = np.array(self.studs, dtype=float).reshape(-1, 2)
        studs.flags.writeable = False
        object.__setattr__(self, "studs", studs)
        if self.variant not in (None, "CHAMFER", "TWINFILLET", "FILLET"):
            raise ValueError(f"{self.name}: unknown variant '{self.variant}'")
        if any(not 0.0 <= a < 2 * math.pi for a in self.symmetry_yaw) or 0.0 not in (
            self.symmetry_yaw
        ):
            raise ValueError(f"{self.name}: symmetry_yaw must contain 0 and lie in [0, 2 pi)")

    def box_points(self, T: pin.SE3, n: int = 2) -> np.ndarray:
        """A grid of n x n x n points (n^3, 3) over the bounding box, studs included (the
        block frame's origin is its bottom centre), at pose ``T`` (m, in T's frame); n = 2:
        the corners."""
        x, y = 0.5 * self.size[0], 0.5 * self.size[1]
        g = np.meshgrid(
            np.linspace(-x, x, n), np.linspace(-y, y, n), np.linspace(0.0, self.height, n)
        )
        return np.stack([a.ravel() for a in g], axis=1) @ T.rotation.T + T.translation

    def face_of(self, R_world_block: np.ndarray, tol_deg: float) -> RestingFace | None:
        """The resting face whose down direction (block frame) is nearest to the block's
        actual down direction (world -z in the block frame), if within ``tol_deg``."""
        down = -np.asarray(R_world_block, dtype=float)[2, :]
        best, best_dot = None, math.cos(math.radians(tol_deg))
        for face in self.resting_faces:
            d = float(np.dot(down, face.down))
            if d >= best_dot:
                best, best_dot = face, d
        return best

    def yaw_error(self, R_a: np.ndarray, R_b: np.ndarray) -> float:
        """Smallest yaw difference (rad, in [0, pi]) between two orientations with the block z
        axis up (3x3, block to world), modulo the class's yaw symmetries."""
        d = math.atan2(R_a[1, 0], R_a[0, 0]) - math.atan2(R_b[1, 0], R_b[0, 0])
        return min(abs(math.remainder(d - s, 2 * math.pi)) for s in self.symmetry_yaw)

    @property
    def height(self) -> float:
        """Height with the studs (m)."""
        return self.size[2] + (_STUD_H if len(self.studs) else 0.0)

    @cached_property
    def _mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from .block_mesh import _build_render_mesh  # the mesh module builds on this one

        vertices, faces, tags = _build_render_mesh(self)
        for a in (vertices, faces, tags):
            a.flags.writeable = False
        return vertices, faces, tags

    @cached_property
    def _mass_props(self) -> tuple[float, np.ndarray, np.ndarray]:
        from .block_mesh import mass_properties

        return mass_properties(*self._mesh[:2])

    @property
    def volume(self) -> float:
        """Volume of the solid (m^3)."""
        return self._mass_props[0]

    @property
    def mass(self) -> float:
        """Mass (kg): ABS density times the volume of the solid."""
        return ABS_DENSITY * self.volume

    @property
    def com(self) -> np.ndarray:
        """Centre of mass (m, block frame)."""
        return self._mass_props[1].copy()

    @property
    def inertia(self) -> np.ndarray:
        """Inertia tensor (kg m^2, 3x3) about the centre of mass, in block axes."""
        return ABS_DENSITY * self._mass_props[2]

    @cached_property
    def resting_faces(self) -> tuple[RestingFace, ...]:
        """The stable resting postures: the canonical ones of :data:`FACE_NAMES` that are
        stable, then any other stable face of the convex hull ("tilted_<k>")."""
        return _resting_faces(self)

    def resting_face(self, name: str) -> RestingFace:
        """The resting posture called ``name``; ValueError if the block has no such stable
        posture."""
        for face in self.resting_faces:
            if face.name == name:
                return face
        names = ", ".join(f.name for f in self.resting_faces)
        raise ValueError(f"{self.name}: no stable resting face '{name}': expected one of {names}")

    def __repr__(self) -> str:
        return f"BlockClass({self.name!r})"


def _make_class(
    nx: int,
    ny: int,
    body_height: float,
    variant: str | None = None,
    studs: list[tuple[float, float]] | None = None,
    shapes: tuple[ProfileShape, ...] = (),
    dividers: bool = True,
) -> BlockClass:
    z = "Z1" if body_height == _Z1 else "Z2"
    name = f"X{nx}-Y{ny}-{z}" + (f"-{variant}" if variant else "")
    X, Y = nx * _PITCH - _CLEARANCE, ny * _PITCH - _CLEARANCE
    if studs is None:
        xs = (np.arange(nx) - (nx - 1) / 2) * _PITCH
        ys = (np.arange(ny) - (ny - 1) / 2) * _PITCH
        studs = [(x, y) for y in ys for x in xs]
    if variant is None or variant == "TWINFILLET":
        n_sym = 4 if nx == ny else 2
    else:
        n_sym = 1
    symmetry = tuple(2 * math.pi * k / n_sym for k in range(n_sym))
    return BlockClass(
        name=name,
        size=(X, Y, body_height),
        studs=np.array(studs, dtype=float),
        variant=variant,
        symmetry_yaw=symmetry,
        profile=TopProfile(body_height, Y / 2, shapes),
        dividers=dividers,
        cells=(nx, ny),
    )


def _arc(side: int, y_flat: float, radius: float) -> ProfileShape:
    return ProfileShape(side, "arc", y_flat, radius=radius, z_centre=_Z2 - radius)


_U = _PITCH / 2  # 16 mm: stud offset from the centre line of a two-cell block
BLOCK_CLASSES: dict[str, BlockClass] = {
    c.name: c
    for c in (
        _make_class(1, 1, _Z2),
        _make_class(1, 2, _Z1),
        _make_class(1, 2, _Z2),
        _make_class(
            1,
            2,
            _Z2,
            "CHAMFER",
            studs=[(0.0, _U)],
            shapes=(ProfileShape(-1, "slope", _DIVIDER / 2, slope=math.tan(math.radians(30))),),
        ),
        _make_class(
            1,
            2,
            _Z2,
            "TWINFILLET",
            studs=[(0.0, 0.0)],
            shapes=(_arc(-1, -0.0135, 0.018), _arc(1, 0.0135, 0.018)),
            dividers=False,
        ),
        _make_class(1, 3, _Z2),
        _make_class(1, 3, _Z2, "FILLET", studs=[(0.0, 2 * _U)], shapes=(_arc(-1, _U, 0.1156),)),
        _make_class(1, 4, _Z1),
        _make_class(1, 4, _Z2),
        _make_class(2, 2, _Z2),
        _make_class(
            2, 2, _Z2, "FILLET", studs=[(-_U, _U), (_U, _U)], shapes=(_arc(-1, -0.013, 0.0185),)
        ),
    )
}


def get_block_class(name: str) -> BlockClass:
    """The block class called ``name`` (e.g. "X1-Y2-Z2").

    Raises:
        ValueError: no such class; the message names it and lists the known ones.
    """
    try:
        return BLOCK_CLASSES[name]
    except KeyError:
        known = ", ".join(BLOCK_CLASSES)
        raise ValueError(f"unknown block class '{name}': expected one of {known}") from None


# ----------------------------------------------------------------------------------------------
# Cells of the hollow body


def _cell_ranges(n: int, half: float, dividers: bool) -> list[tuple[float, float]]:
    """Inner extents of the hollow cells along one axis (m)."""
    if not dividers:
        return [(-half + _WALL, half - _WALL)]
    walls = [(k - n / 2) * _PITCH for k in range(1, n)]
    lows = [-half + _WALL] + [w + _DIVIDER / 2 for w in walls]
    highs = [w - _DIVIDER / 2 for w in walls] + [half - _WALL]
    return list(zip(lows, highs, strict=True))


def _top_cells_x(block: BlockClass) -> list[tuple[float, float]]:
    """x extents of the top surface between the x dividers (m)."""
    X = block.size[0]
    nx = block.cells[0]
    if nx == 1 or not block.dividers:
        return [(-X / 2, X / 2)]
    walls = [(k - nx / 2) * _PITCH for k in range(1, nx)]
    lows = [-X / 2] + [w + _DIVIDER / 2 for w in walls]
    highs = [w - _DIVIDER / 2 for w in walls] + [X / 2]
    return list(zip(lows, highs, strict=True))


def _stud_top_rect(block: BlockClass, stud: np.ndarray) -> tuple[float, float, float, float]:
    """Rectangle (x0, x1, y0, y1) of the flat body top that carries one stud (m)."""
    cx, cy = stud
    x0, x1 = next((a, b) for a, b in _top_cells_x(block) if a <= cx <= b)
    lo, hi = block.profile.flat_range
    half = (_PITCH - _DIVIDER) / 2
    y0, y1 = max(cy - half, lo), min(cy + half, hi)
    if min(cx - x0, x1 - cx, cy - y0, y1 - cy) <= _STUD_R:
        raise ValueError(f"{block.name}: stud at {stud} does not fit on the flat top")
    return x0, x1, y0, y1


def _cavities(block: BlockClass) -> list[tuple[float, float, float, float]]:
    X, Y, _ = block.size
    nx, ny = block.cells
    xs = _cell_ranges(nx, X / 2, block.dividers)
    ys = _cell_ranges(ny, Y / 2, block.dividers)
    return [(xa, xb, ya, yb) for ya, yb in ys for xa, xb in xs]


# ----------------------------------------------------------------------------------------------
# Resting postures


def _canonical_rotations() -> dict[str, np.ndarray]:
    rot = pin.utils.rotate
    return {
        "upright": np.eye(3),
        "upside_down": rot("x", math.pi),
        "side_x+": rot("y", math.pi / 2),  # +x face down
        "side_x-": rot("y", -math.pi / 2),
        "end_y+": rot("x", -math.pi / 2),  # +y end down
        "end_y-": rot("x", math.pi / 2),
    }


def _support_margin(points_2d: np.ndarray, p: np.ndarray) -> float:
    """Signed distance (m) from p to the boundary of the convex hull of points_2d, > 0 inside."""
    if len(points_2d) < 3:
        return -math.inf
    try:
        hull = ConvexHull(points_2d)
    except Exception:  # collinear support: an edge, not a face
        return -math.inf
    return float(-np.max(hull.equations[:, :2] @ p + hull.equations[:, 2]))


def _resting_faces(block: BlockClass) -> tuple[RestingFace, ...]:
    """Stable postures: faces of the convex hull of the solid on which the block can lie with
    its centre of mass at least _MIN_SUPPORT_MARGIN inside the support polygon."""
    from .block_mesh import render_mesh

    vertices = render_mesh(block)[0]
    com = block.com
    hull = ConvexHull(vertices)
    normals = _distinct_directions(hull.equations[:, :3])
    canonical = _canonical_rotations()
    down_canonical = {name: R.T @ np.array([0.0, 0.0, -1.0]) for name, R in canonical.items()}
    faces: list[RestingFace] = []
    extra: list[RestingFace] = []
    for normal in normals:
        name = next((k for k, d in down_canonical.items() if float(d @ normal) > 1 - 1e-9), None)
        if name is not None:
            R = canonical[name]
        else:
            R = pin.Quaternion.FromTwoVectors(normal, np.array([0.0, 0.0, -1.0])).matrix()
        world = vertices @ R.T
        z_min = world[:, 2].min()
        support = world[world[:, 2] < z_min + 1e-7, :2]
        margin = _support_margin(support, (R @ com)[:2])
        if margin < _MIN_SUPPORT_MARGIN:
            continue
        face = RestingFace(
            name=name or "",
            R_face=R,
            height=float(-z_min),
            down=np.asarray(normal, dtype=float),
            margin=margin,
        )
        (faces if name else extra).append(face)
    faces.sort(key=lambda f: FACE_NAMES.index(f.name))
    extra.sort(key=lambda f: (-round(f.margin, 6), *np.round(f.down, 6)))
    extra = [
        RestingFace(f"tilted_{k}", f.R_face, f.height, f.down, f.margin)
        for k, f in enumerate(extra)
    ]
    return tuple(faces + extra)


def _distinct_directions(normals: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """The distinct unit vectors of ``normals`` (in order of first appearance)."""
    kept: list[np.ndarray] = []
    for n in normals:
        if not any(float(n @ k) > 1 - tol for k in kept):
            kept.append(n)
    return np.array(kept)
