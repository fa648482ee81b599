r"""Random castle designs by difficulty tier, built on the 32 mm stud grid.

Tiers (the published block-assembly tiers):

- ``T1``: a stack of two;
- ``T2``: one or two towers, three to five blocks high;
- ``T3``: 3-D layouts of three to twelve blocks, with at least one bridge (a block on two or
  more blocks) or overhang (a block with part of its footprint over nothing);
- ``T4``: twelve to twenty blocks over four levels or more, every class allowed.

The generator works on a height map of grid cells over a build area (world xy, m): a block of
``(nx, ny)`` cells at yaw 0 or 90 degrees covers a rectangle of cells and rests at the highest
top among them (a Z2 body is 37.5 mm, a Z1 18.5 mm).  A placement is kept when

- its footprint lies in the area and none of its cells is under a rounded top (the chamfer and
  fillet classes close their cells: nothing stands on them);
- its centre of mass lies over the cells it rests on (the support polygon: the convex hull of
  those 32 mm squares) by ``com_margin`` (4 mm, twice the validator's rule);
- the gripper's pads, which close along the block's narrow axis and come down past its faces to
  ``pad_clearance`` (6 mm) above its bottom, meet nothing: what stands in the cells beside its
  two faces on that axis, studs included (19.5 mm above a flat top), reaches no higher than
  that, and it stands in no such cells of a block built after it (the build order is bottom-up:
  by z, then as listed).

Every design is then checked as any design is (:mod:`qpcastle.design.check`): the generator
proposes, the checks decide.  Deterministic in ``seed``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..model.blocks import BLOCK_CLASSES, STUD_HEIGHT, BlockClass
from ..supervisor.config import DesignBlock
from .file import DesignFile

__all__ = ["TIERS", "BuildArea", "generate_design", "ROUNDED_CLASSES", "FLAT_CLASSES"]

TIERS = ("T1", "T2", "T3", "T4")
CELL = 0.032  # m, the stud pitch
#: classes whose top is rounded or chamfered: nothing may stand on them
ROUNDED_CLASSES = tuple(n for n in BLOCK_CLASSES if n.endswith(("CHAMFER", "FILLET")))
FLAT_CLASSES = tuple(n for n in BLOCK_CLASSES if n not in ROUNDED_CLASSES)
_Z_TOL = 1e-6


@dataclass(frozen=True)
class BuildArea:
    """Where designs are built: ``cells`` (nx, ny) grid cells of 32 mm whose corner ``origin``
    (world xy, m) is the area's low corner.  The default lies on the far side of the table,
    0.30-0.55 m from the shoulder axis, where the gatehouse of ``config/castle.yaml`` stands."""

    origin: tuple[float, float] = (0.56, 0.56)
    cells: tuple[int, int] = (12, 6)


@dataclass
class _Placed:
    class_name: str
    i: int  # low cell index along x
    j: int  # low cell index along y
    w: int  # cells along x
    h: int  # cells along y
    yaw_deg: float
    z: float  # bottom above the table top (m)
    pads: set = field(default_factory=set)  # cells the pads come down through

    @property
    def cells(self) -> set[tuple[int, int]]:
        return {
            (a, b) for a in range(self.i, self.i + self.w) for b in range(self.j, self.j + self.h)
        }

    @property
    def top(self) -> float:
        return self.z + block_height(self.class_name)


class _Grid:
    """The height map (m above the table top; inf: closed under a rounded top)."""

    def __init__(self, area: BuildArea, com_margin: float, pad_clearance: float):
        self.area = area
        self.top = np.zeros(area.cells)
        self.placed: list[_Placed] = []
        self.com_margin = com_margin
        self.pad_clearance = pad_clearance

    def footprint(self, block: BlockClass, yaw_deg: float) -> tuple[int, int]:
        nx, ny = block.cells
        return (nx, ny) if yaw_deg == 0 else (ny, nx)

    def pad_cells(self, i: int, j: int, w: int, h: int, yaw_deg: float) -> list[tuple[int, int]]:
        """The cells beside the two faces the pads close on (the block's x axis: world x at yaw
        0, world y at yaw 90), along the whole face."""
        if yaw_deg == 0:
            return [(i - 1, jj) for jj in range(j, j + h)] + [(i + w, jj) for jj in range(j, j + h)]
        return [(ii, j - 1) for ii in range(i, i + w)] + [(ii, j + h) for ii in range(i, i + w)]

    def reach(self, a: int, b: int) -> float:
        """How high what stands in cell (a, b) reaches (m): its top, with the stud on it."""
        top = float(self.top[a, b])
        return top + STUD_HEIGHT if 0.0 < top < np.inf else top

    def try_place(self, name: str, i: int, j: int, yaw_deg: float) -> _Placed | None:
        block = BLOCK_CLASSES[name]
        w, h = self.footprint(block, yaw_deg)
        nx, ny = self.area.cells
        if i < 0 or j < 0 or i + w > nx or j + h > ny:
            return None
        cells = self.top[i : i + w, j : j + h]
        z = float(cells.max())
        if not np.isfinite(z):
            return None
        p = _Placed(name, i, j, w, h, yaw_deg, z, set(self.pad_cells(i, j, w, h, yaw_deg)))
        for a, b in p.pads:
            if 0 <= a < nx and 0 <= b < ny and self.reach(a, b) > z + self.pad_clearance:
                return None
        mine = p.cells
        stud_top = p.top + STUD_HEIGHT
        for other in self.placed:  # built after this one, and this one stands in its pads' way
            if other.z > z + _Z_TOL and stud_top > other.z + self.pad_clearance:
                if mine & other.pads:
                    return None
        if z > _Z_TOL and not self._supported(p):
            return None
        return p

    def _supported(self, p: _Placed) -> bool:
        """p's centre of mass lies ``com_margin`` inside the cells it rests on."""
        resting = [(a, b) for a, b in p.cells if abs(self.top[a, b] - p.z) <= _Z_TOL]
        corners = np.array(
            [
                ((a + da) * CELL, (b + db) * CELL)
                for a, b in resting
                for da in (0, 1)
                for db in (0, 1)
            ]
        )
        c = np.array([(p.i + p.w / 2) * CELL, (p.j + p.h / 2) * CELL])
        com = np.asarray(BLOCK_CLASSES[p.class_name].com[:2])
        if p.yaw_deg != 0:
            com = np.array([-com[1], com[0]])
        try:
            hull = ConvexHull(corners)
        except (QhullError, ValueError):  # fewer than three distinct corners: no area
            return False
        return bool(
            np.all(hull.equations[:, :2] @ (c + com) + hull.equations[:, 2] <= -self.com_margin)
        )

    def commit(self, p: _Placed) -> None:
        self.top[p.i : p.i + p.w, p.j : p.j + p.h] = (
            np.inf if p.class_name in ROUNDED_CLASSES else p.top
        )
        self.placed.append(p)

    def levels(self) -> int:
        return len({round(p.z, 4) for p in self.placed})

    def has_bridge_or_overhang(self) -> bool:
        """Some block rests on two or more blocks, or has part of its footprint over none."""
        for p in self.placed:
            if p.z <= _Z_TOL:
                continue
            under = [q for q in self.placed if abs(q.top - p.z) <= _Z_TOL and p.cells & q.cells]
            covered = set().union(*(q.cells for q in under))
            if len(under) >= 2 or not p.cells <= covered:
                return True
        return False


def _random_spot(
    grid: _Grid, name: str, rng: np.random.Generator, tries: int = 200
) -> _Placed | None:
    nx, ny = grid.area.cells
    for _ in range(tries):
        yaw = float(rng.choice([0.0, 90.0]))
        w, h = grid.footprint(BLOCK_CLASSES[name], yaw)
        if w > nx or h > ny:
            continue
        p = grid.try_place(
            name, int(rng.integers(0, nx - w + 1)), int(rng.integers(0, ny - h + 1)), yaw
        )
        if p is not None:
            return p
    return None


def _on_top(grid: _Grid, name: str, below: _Placed, rng: np.random.Generator) -> _Placed | None:
    """A placement of ``name`` resting on ``below``: positions whose footprint overlaps it, in
    random order."""
    block = BLOCK_CLASSES[name]
    options = []
    for yaw in (0.0, 90.0):
        w, h = grid.footprint(block, yaw)
        for i in range(below.i - w + 1, below.i + below.w):
            for j in range(below.j - h + 1, below.j + below.h):
                options.append((i, j, yaw))
    rng.shuffle(options)
    for i, j, yaw in options:
        p = grid.try_place(name, i, j, yaw)
        if p is not None and abs(p.z - below.top) <= _Z_TOL:
            return p
    return None


def block_height(name: str) -> float:
    return float(BLOCK_CLASSES[name].size[2])


def _tower(grid: _Grid, height: int, rng: np.random.Generator) -> bool:
    base = _random_spot(grid, str(rng.choice(FLAT_CLASSES)), rng)
    if base is None:
        return False
    grid.commit(base)
    last = base
    for k in range(1, height):
        pool = FLAT_CLASSES if k < height - 1 else tuple(BLOCK_CLASSES)
        for _ in range(20):
            p = _on_top(grid, str(rng.choice(pool)), last, rng)
            if p is not None:
                break
        else:
            return False
        grid.commit(p)
        last = p
    return True


def _layout(
    grid: _Grid, n: int, classes: tuple[str, ...], rng: np.random.Generator, up_bias: float
) -> bool:
    """``n`` blocks: each either on top of a random placed block (probability ``up_bias``)
    or anywhere in the area."""
    for _ in range(n):
        for _attempt in range(30):
            name = str(rng.choice(classes))
            standing = [p for p in grid.placed if p.class_name not in ROUNDED_CLASSES]
            if standing and rng.random() < up_bias:
                # prefer the highest blocks, to build up levels
                tops = np.array([p.z for p in standing])
                weights = np.exp((tops - tops.max()) / 0.03)
                below = standing[int(rng.choice(len(standing), p=weights / weights.sum()))]
                p = _on_top(grid, name, below, rng)
            else:
                p = _random_spot(grid, name, rng)
            if p is not None:
                grid.commit(p)
                break
        else:
            return False
    return True


def generate_design(
    tier: str,
    seed: int,
    area: BuildArea | None = None,
    com_margin: float = 0.004,
    pad_clearance: float = 0.006,
    max_tries: int = 200,
    candidate: int = 0,
) -> DesignFile:
    """A random design of ``tier`` from ``seed`` (rules in the module docstring); ``candidate``
    k > 0 draws the k-th other design of the same seed (when the checks refuse one).

    Raises:
        ValueError: an unknown tier, or no design of the tier found in ``max_tries`` (an area
            too small for it).
    """
    if tier not in TIERS:
        raise ValueError(f"tier: expected one of {', '.join(TIERS)}, got {tier!r}")
    area = area if area is not None else BuildArea()
    rng = np.random.default_rng([seed, TIERS.index(tier), candidate])
    for _ in range(max_tries):
        grid = _Grid(area, com_margin, pad_clearance)
        if tier == "T1":
            ok = _tower(grid, 2, rng)
        elif tier == "T2":
            ok = all(
                _tower(grid, int(rng.integers(3, 6)), rng) for _ in range(int(rng.integers(1, 3)))
            )
        elif tier == "T3":
            ok = _layout(
                grid, int(rng.integers(3, 13)), FLAT_CLASSES + ROUNDED_CLASSES[:1], rng, 0.6
            )
            ok = ok and grid.has_bridge_or_overhang()
        else:
            ok = _layout(grid, int(rng.integers(12, 21)), tuple(BLOCK_CLASSES), rng, 0.75)
            ok = ok and grid.levels() >= 4
        if ok:
            return DesignFile(tier=tier, seed=seed, design=_blocks(grid))
    raise ValueError(
        f"no {tier} design found in {max_tries} tries in an area of {area.cells} cells"
    )


def _blocks(grid: _Grid) -> tuple[DesignBlock, ...]:
    """The placed blocks as design entries, in build order (by z, then as placed)."""
    ox, oy = grid.area.origin
    order = sorted(range(len(grid.placed)), key=lambda k: (round(grid.placed[k].z, 6), k))
    out = []
    for k in order:
        p = grid.placed[k]
        out.append(
            DesignBlock.model_validate(
                {
                    "class": p.class_name,
                    "x": round(ox + (p.i + p.w / 2) * CELL, 6),
                    "y": round(oy + (p.j + p.h / 2) * CELL, 6),
                    "z": round(p.z, 6),
                    "yaw_deg": p.yaw_deg,
                }
            )
        )
    return tuple(out)
