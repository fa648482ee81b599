r"""Buildability: an order in which the gripper can put down every block of a design, and the
pair of faces it holds each one by.

The gripper puts a block down from above, held by its pads on two opposite faces (the closing
axis, tcp x), releases it by opening wider and rises.  In the world frame (m), with u the
closing axis and v across it (both horizontal) and the tcp at height :math:`z_t` over the
point c, it sweeps

- each pad with its finger: :math:`w/2 \le \pm u \le (w + r)/2 +` pad thickness (w the width
  held, r = ``min_release``, the least opening that lets go of the block), :math:`|v| \le`
  half the pad width, from the pad tips :math:`z_t - \text{tip}` upward;
- the housing: :math:`|u|, |v|` within half its size, from :math:`z_t` + the finger length
  upward;
- the block itself: its footprint, from its bottom upward,

each rectangle grown by ``margin`` (dimensions in :mod:`qpcastle.supervisor.clearance`).  A
block ``a`` of the design is in the way of placing ``b`` when its body (footprint up to its
body top) reaches above a swept region's bottom over it: then ``a`` must stand after ``b``.

Studs (19.5 mm high, 13.2 mm in radius) do not forbid a grip.  A stud of the block below
beside a face (the next cell's, 3.3 mm from the face) comes within the 4 mm pad by less than
a millimetre: the pads slide down past it, as when the simulated arm builds a block on the
corner stud of a wider one.  Of two grips, one without studs beside its pads is preferred.
(The pads still open at release by the skills' full ``release_margin``, into such a stud:
with the opening cut to 4 mm, clear of it, the castle column of ``tests/test_faults.py`` was
left off its target, so the opening is not cut.)

The held pose is the pick's: the grasp of the block standing upright on the table
(:func:`~qpcastle.traj.grasps.plan_vertical_grasp`), carried to the target pose.  For a class
with a quarter-turn symmetry the place may close along either pair of faces: each is an
option, and the one with the fewest blocks in its way (none of them under the block) is kept
and given to the place (:attr:`Target.grip_yaws`); one with a block under it in its way (a
support, or a support's support) can never be used.

The order: every support before the block on it, every block before the blocks in its way;
among the blocks that may go next, the lowest, then the first listed (bottom-up, as listed,
where the rules allow).  No such order (a cycle) or no usable option: the design is refused,
naming the lowest block that cannot be placed and what is in its way.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES, STUD_HEIGHT, STUD_RADIUS
from ..traj.grasps import plan_vertical_grasp
from .clearance import (
    FINGER_TOP,
    HOUSING_SIZE,
    PAD_THICKNESS,
    PAD_TIP,
    PAD_WIDTH,
    Obstacle,
    polygons_overlap,
)

__all__ = [
    "Sweep",
    "Step",
    "BuildOrderError",
    "grip_sweeps",
    "build_order",
    "with_steps",
    "in_the_way",
    "axis_gap",
]

_TOL = 0.0005


@dataclass(frozen=True)
class Sweep:
    """What the gripper sweeps putting a block down with one grip: ``yaw`` (rad, world) of its
    closing axis, ``T_world_tcp`` the tcp at release, and the swept regions as (corners (4, 2)
    in world xy, bottom z, whether studs nest there): the two pads first."""

    yaw: float
    T_world_tcp: pin.SE3
    regions: tuple[tuple[np.ndarray, float, bool], ...]

    @property
    def pads(self) -> tuple[tuple[np.ndarray, float, bool], ...]:
        """The two pads' regions."""
        return self.regions[:2]


def axis_gap(a: float, b: float) -> float:
    """The angle (rad, in [0, pi/2]) between two horizontal axes of world yaws ``a`` and ``b``
    (rad): an axis has no direction, so yaws a half turn apart are the same axis."""
    return float(abs(np.remainder(a - b + 0.5 * np.pi, np.pi) - 0.5 * np.pi))


def _pads(T: pin.SE3, w: float, release: float, margin: float):
    u = T.rotation[:2, 0] / np.linalg.norm(T.rotation[:2, 0])
    c, zt = T.translation[:2], float(T.translation[2])
    lo, hi = 0.5 * w - margin, 0.5 * (w + release) + PAD_THICKNESS + margin
    half = 0.5 * PAD_WIDTH + margin
    return (
        (_rect(c, u, lo, hi, half), zt - PAD_TIP, False),
        (_rect(c, u, -hi, -lo, half), zt - PAD_TIP, False),
    )


class BuildOrderError(ValueError):
    """No order in which ``slot`` can be put down: ``blocker`` (a slot) is in its way (None:
    every grip reaches out of the keep-outs or out of reach)."""

    def __init__(self, slot: int, blocker: int | None, what: str):
        super().__init__(what)
        self.slot, self.blocker, self.what = slot, blocker, what


def _rect(c: np.ndarray, u: np.ndarray, lo_u: float, hi_u: float, half_v: float) -> np.ndarray:
    v = np.array([-u[1], u[0]])
    return np.array(
        [
            c + a * u + b * v
            for a, b in ((lo_u, -half_v), (hi_u, -half_v), (hi_u, half_v), (lo_u, half_v))
        ]
    )


def _footprint(class_name: str, T: pin.SE3, grow: float = 0.0) -> np.ndarray:
    """The corners (4, 2) of an upright block's footprint, each side moved out by ``grow``."""
    return Obstacle.of_block(class_name, T).corners_xy(-grow)


def grip_sweeps(
    class_name: str, T_world_block: pin.SE3, table_z: float, release: float, margin: float
) -> list[Sweep]:
    """The sweeps of the grips the place may use for a block of ``class_name`` put down at
    ``T_world_block`` (upright): one per distinct closing axis among the class's yaw
    symmetries (module docstring); ``release``: the opening's growth over the block's width
    (m) the pads sweep, ``margin`` (m) each region is grown by."""
    block = BLOCK_CLASSES[class_name]
    T_table = pin.SE3(T_world_block.rotation, np.r_[T_world_block.translation[:2], table_z])
    plan = plan_vertical_grasp(block, T_table, table_z)
    T_block_tcp = T_table.inverse() * plan.T_world_tcp
    w = plan.width
    out: list[Sweep] = []
    for sym in block.symmetry_yaw:
        T = T_world_block * pin.SE3(pin.utils.rotate("z", float(sym)), np.zeros(3)) * T_block_tcp
        u = T.rotation[:2, 0] / np.linalg.norm(T.rotation[:2, 0])
        yaw = float(np.arctan2(u[1], u[0]) % np.pi)
        if any(axis_gap(yaw, s.yaw) < 1e-3 for s in out):
            continue
        c, zt = T.translation[:2], float(T.translation[2])
        regions = [
            *_pads(T, w, release, margin),
            (
                _rect(
                    c,
                    u,
                    -0.5 * HOUSING_SIZE[0] - margin,
                    0.5 * HOUSING_SIZE[0] + margin,
                    0.5 * HOUSING_SIZE[1] + margin,
                ),
                zt + FINGER_TOP,
                False,
            ),
            (
                _footprint(class_name, T_world_block, margin),
                float(T_world_block.translation[2]),
                True,
            ),
        ]
        out.append(Sweep(yaw, T, tuple(regions)))
    return out


def _pieces(class_name: str, T: pin.SE3) -> list[tuple[np.ndarray, float, bool]]:
    """A standing block as (corners (4, 2), top z, is a stud): its body, and each stud as
    the square around it."""
    block = BLOCK_CLASSES[class_name]
    top = float(T.translation[2] + block.size[2])
    out = [(_footprint(class_name, T), top, False)]
    r = STUD_RADIUS
    sq = np.array([[-r, -r, 0], [r, -r, 0], [r, r, 0], [-r, r, 0]])
    for s in block.studs:
        centre = np.array([s[0], s[1], 0.0])
        out.append((((sq + centre) @ T.rotation.T + T.translation)[:, :2], top + STUD_HEIGHT, True))
    return out


def _in_way(regions, pieces: list[tuple[np.ndarray, float, bool]], studs: bool) -> bool:
    """Whether a piece (a stud too if ``studs``) reaches above a region's bottom over it."""
    for region, bottom, nests in regions:
        for corners, top, stud in pieces:
            if stud and (nests or not studs):
                continue
            if top > bottom + _TOL and polygons_overlap(region, corners):
                return True
    return False


@dataclass(frozen=True)
class Step:
    """One step of a build order: put down block ``index`` held by the grip whose closing
    axis has world yaw ``grip_yaw`` (rad)."""

    index: int
    grip_yaw: float


def build_order(
    blocks: list[tuple[str, pin.SE3, tuple[int, ...], float]],
    table_z: float,
    min_release: float = 0.004,
    margin: float = 0.001,
    usable: Callable[[Sweep], bool] | None = None,
) -> list[Step]:
    """An order in which to put down ``blocks`` ((class, ``T_world_block``, supports as
    indices, z above the table for the order's tie-break)), with each block's grip (rules in
    the module docstring; ``min_release``: the least opening over the block's width that lets
    go of it, m).  ``usable``: whether a grip can be used at all
    (e.g. its pose is reachable); default all.

    Raises:
        BuildOrderError: the lowest block that cannot be put down, and what is in its way.
    """
    n = len(blocks)
    pieces = [_pieces(c, T) for c, T, _, _ in blocks]
    below: list[set[int]] = [set() for _ in range(n)]  # supports, theirs, and so on

    def under(i: int) -> set[int]:
        if not below[i] and blocks[i][2]:
            below[i] = set().union(*({s} | under(s) for s in blocks[i][2]))
        return below[i]

    grips: list[Sweep] = []
    after: list[set[int]] = []  # after[i]: the blocks that must stand after i
    for i, (c, T, _, _) in enumerate(blocks):
        best: tuple[Sweep, set[int], tuple[int, int]] | None = None
        blocked_by = None
        for sweep in grip_sweeps(c, T, table_z, min_release, margin):
            if usable is not None and not usable(sweep):
                continue
            way = {j for j in range(n) if j != i and _in_way(sweep.regions, pieces[j], False)}
            if way & under(i):
                blocked_by = min(way & under(i))
                continue
            grazed = sum(_in_way(sweep.pads, pieces[j], True) for j in range(n) if j != i)
            if best is None or (len(way), grazed) < best[2]:
                best = (sweep, way, (len(way), grazed))
        if best is None:
            what = (
                "a grip whose pads clear the blocks it stands on"
                if blocked_by is not None
                else "a grip the arm reaches outside the keep-outs"
            )
            raise BuildOrderError(i, blocked_by, what)
        grips.append(best[0])
        after.append(best[1])
    return [Step(i, grips[i].yaw) for i in _order(blocks, after)]


def _order(blocks: list, after: list[set[int]]) -> list[int]:
    """A topological order of the blocks (supports first, then ``after``), the lowest and
    first listed first among those ready; raises :class:`BuildOrderError` on a cycle."""
    n = len(blocks)
    waiting = [set(b[2]) for b in blocks]
    for i, later in enumerate(after):
        for j in later:
            waiting[j].add(i)
    ready = [(blocks[i][3], i) for i in range(n) if not waiting[i]]
    heapq.heapify(ready)
    order: list[int] = []
    while ready:
        _, i = heapq.heappop(ready)
        order.append(i)
        for j in range(n):
            if i in waiting[j]:
                waiting[j].discard(i)
                if not waiting[j]:
                    heapq.heappush(ready, (blocks[j][3], j))
    if len(order) < n:
        done = set(order)
        stuck = min((i for i in range(n) if i not in done), key=lambda i: (blocks[i][3], i))
        way = sorted(j for j in after[stuck] if j not in done)
        raise BuildOrderError(
            stuck,
            way[0] if way else min(waiting[stuck]),
            "a build order in which the gripper's pads and housing clear the blocks standing",
        )
    return order


def with_steps(targets: list, steps: list[Step]) -> list:
    """``targets`` (indexed as the blocks given to :func:`build_order`) in the steps' order,
    each with its grip."""
    return [replace(targets[s.index], grip_yaws=(s.grip_yaw,)) for s in steps]


def in_the_way(
    class_name: str,
    T_world_block: pin.SE3,
    standing: list[tuple[int, str, pin.SE3]],
    table_z: float,
    min_release: float = 0.004,
    margin: float = 0.001,
) -> set[int]:
    """The blocks of ``standing`` ((key, class, ``T_world_block``)) in the way of the gripper
    taking a block of ``class_name`` off (or putting it down) at ``T_world_block``: none if one
    of its grips is clear (module docstring), else those in the way of the grip with the
    fewest."""
    pieces = [(k, _pieces(c, T)) for k, c, T in standing]
    best: set[int] | None = None
    for sweep in grip_sweeps(class_name, T_world_block, table_z, min_release, margin):
        way = {k for k, p in pieces if _in_way(sweep.regions, p, False)}
        if best is None or len(way) < len(best):
            best = way
    return best or set()
