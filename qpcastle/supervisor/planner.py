"""Planning without motion: castle design validation, target poses of the tasks, assignment of
observed blocks to targets, and free spots for relocated blocks.

Frames and units: world frame (m), yaw about world z (rad unless named ``_deg``), block poses
``T_world_block`` with the origin at the bottom centre of the body.  A design block's (x, y) is
the centre of its body's bounding box (for every class the block-frame origin projects there).

Design rules (:func:`validate_design`), each a :class:`~qpcastle.model.config_io.ConfigError`
naming ``task.design[i]``:
- the block lies on the table (inside the top, off the electronics box, outside the unreachable
  zone);
- no two blocks' bodies overlap (oriented boxes, 1 mm tolerance);
- every block stands on the table (z = 0) or on the body tops of blocks below (z equal to their
  top within 1 mm), body on body: each stud of a supporting block under its footprint sits in
  one of its 32 mm cells (within 2 mm), and its centre of mass lies over the support polygon,
  the convex hull of the stud cells (32 mm squares) under it, by at least 2 mm;
- a vertical grasp of the block at its pose and its approach from above are reachable with
  the IK outside the keep-outs;
- it can be built (:mod:`qpcastle.supervisor.build_order`): an order exists in which the
  gripper puts every block down, its pads and housing clear of the blocks standing; the
  targets come in that order, each with the grip to use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull, cKDTree

from ..model.blocks import BLOCK_CLASSES, BlockClass
from ..model.config_io import ConfigError
from ..model.workcell import Workcell
from ..perception.types import BlockObservation
from ..traj.grasps import plan_vertical_grasp
from .build_order import BuildOrderError, axis_gap, build_order, with_steps
from .clearance import Obstacle, polygons_overlap
from .config import DesignBlock, TaskConfig

__all__ = [
    "Target",
    "design_targets",
    "task_targets",
    "validate_design",
    "assign",
    "free_spot",
    "footprint_radius",
]

_CELL = 0.032
_Z_TOL = 0.001
_NEST_TOL = 0.002
_COM_MARGIN = 0.002


@dataclass(frozen=True)
class Target:
    """Where one block goes: slot index, class, pose (``T_world_block``), the slots it stands
    on (indices; empty: the table), a label for reports, and the yaws (rad, world, modulo a
    half turn) of the closing axes the gripper may hold it by when putting it down (empty:
    any; see :mod:`qpcastle.supervisor.build_order`)."""

    slot: int
    class_name: str
    T_world_block: pin.SE3
    supports: tuple[int, ...]
    label: str
    grip_yaws: tuple[float, ...] = ()

    def grip_axes(self) -> tuple[int, ...]:
        """The block axes (0: x, 1: y) a grasp may close along for the block to be put down
        by one of ``grip_yaws``, under the class's symmetry yaws (empty: any): the axis
        whose direction at the target, turned by a symmetry yaw, is within 45 degrees of a
        grip's closing axis (modulo a half turn)."""
        if not self.grip_yaws:
            return ()
        R = self.T_world_block.rotation
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        axes = set()
        for s in BLOCK_CLASSES[self.class_name].symmetry_yaw:
            for g in self.grip_yaws:
                axes.add(int(axis_gap(g, yaw + s) > 0.25 * np.pi))
        return tuple(sorted(axes))


def _pose(block: BlockClass, x: float, y: float, z_bottom: float, yaw: float) -> pin.SE3:
    return pin.SE3(pin.utils.rotate("z", float(yaw)), np.array([x, y, z_bottom]))


def _corners_xy(block: BlockClass, T: pin.SE3, shrink: float = 0.0) -> np.ndarray:
    X, Y = block.size[0] / 2 - shrink, block.size[1] / 2 - shrink
    local = np.array([[-X, -Y, 0], [X, -Y, 0], [X, Y, 0], [-X, Y, 0]])
    return (local @ T.rotation.T + T.translation)[:, :2]


def footprint_radius(class_name: str) -> float:
    """Half the diagonal of the class's footprint (m)."""
    X, Y, _ = BLOCK_CLASSES[class_name].size
    return 0.5 * float(np.hypot(X, Y))


def _cells_world(block: BlockClass, T: pin.SE3) -> np.ndarray:
    nx, ny = block.cells
    xs = (np.arange(nx) - (nx - 1) / 2) * _CELL
    ys = (np.arange(ny) - (ny - 1) / 2) * _CELL
    local = np.array([[x, y, 0.0] for x in xs for y in ys])
    return (local @ T.rotation.T + T.translation)[:, :2]


def _inside(poly: np.ndarray, p: np.ndarray, margin: float = 0.0) -> bool:
    """p inside the convex polygon (any vertex order), at least ``margin`` from its edges."""
    hull = ConvexHull(poly)
    # hull.equations: n . x + d <= 0 inside, n unit
    return bool(np.all(hull.equations[:, :2] @ p + hull.equations[:, 2] <= -margin))


def design_targets(design: tuple[DesignBlock, ...], table_z: float) -> list[Target]:
    """Targets of a design in build order (bottom-up, then as listed), with their supports;
    world poses with the table top at ``table_z`` (m)."""
    poses = []
    for d in design:
        block = BLOCK_CLASSES[d.class_name]
        poses.append((block, _pose(block, d.x, d.y, 0.0, np.deg2rad(d.yaw_deg)), d))
    out = []
    for i, (block, T, d) in enumerate(poses):
        supports = []
        for j, (b2, T2, d2) in enumerate(poses):
            if j != i and abs(d2.z + b2.size[2] - d.z) <= _Z_TOL:
                if polygons_overlap(_corners_xy(block, T), _corners_xy(b2, T2)):
                    supports.append(j)
        out.append((d.z, i, block, T, tuple(supports), d))
    order = sorted(out, key=lambda r: (r[0], r[1]))
    return [
        Target(
            i,
            d.class_name,
            pin.SE3(T.rotation, T.translation + np.array([0.0, 0.0, table_z + z])),
            sup,
            f"{d.class_name}@({d.x:.3f},{d.y:.3f},{d.z:.4f})",
        )
        for z, i, block, T, sup, d in order
    ]


def validate_design(
    design: tuple[DesignBlock, ...],
    workcell: Workcell,
    reachable,
    source: str = "<config>",
    field: str = "task.design",
) -> list[Target]:
    """Check a castle design (rules in the module docstring) and return its targets (with
    world z) in build order.

    Args:
        reachable: callable(T_world_tcp) -> bool, e.g. :meth:`Motion.reachable`; None: the
            reach rule is not checked.
        source: the file named in errors; field: the design's field there.

    Raises:
        ConfigError: the first broken rule, naming ``<field>[i]``.
    """
    z0 = float(workcell.table.top_z)
    targets = design_targets(design, z0)
    err = _DesignErrors(source, field)
    _check_on_table(targets, workcell, err)
    _check_no_overlap(targets, err)
    _check_supports(targets, z0, err)
    if reachable is not None:
        _check_reach(targets, z0, reachable, err)
    return _in_build_order(targets, z0, reachable, err)


@dataclass(frozen=True)
class _DesignErrors:
    """Makes the ConfigError of a broken design rule, naming ``<field>[i]`` in ``source``."""

    source: str
    field: str

    def __call__(self, i: int, what: str) -> ConfigError:
        return ConfigError(self.source, f"{self.field}[{i}]", what)


def _check_on_table(targets: list[Target], workcell: Workcell, err: _DesignErrors) -> None:
    """Each footprint (world xy, m) inside the table top, and its circle (half the diagonal)
    outside the unreachable zone around the shoulder axis."""
    table = workcell.table
    o = np.array(workcell.mount.position[:2], dtype=float)
    c, half = np.asarray(workcell.box.center[:2]), 0.5 * np.asarray(workcell.box.size[:2])
    box_xy = c + half * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
    for t in targets:
        block = BLOCK_CLASSES[t.class_name]
        T = t.T_world_block
        xy = _corners_xy(block, T)
        if np.any(xy < np.array(table.min_xy)) or np.any(xy > np.array(table.max_xy)):
            raise err(t.slot, "a footprint inside the table top")
        if polygons_overlap(xy, box_xy):
            raise err(t.slot, "a footprint off the electronics box")
        if np.linalg.norm(T.translation[:2] - o) < workcell.zones.r_unreachable + footprint_radius(
            t.class_name
        ):
            raise err(t.slot, "a position outside the unreachable zone around the shoulder axis")


def _check_no_overlap(targets: list[Target], err: _DesignErrors) -> None:
    """No two bodies overlap: of two blocks whose z spans (world, m) overlap by more than
    1 mm, the footprints (oriented boxes in world xy, each shrunk by 0.5 mm) do not."""
    for a in targets:
        ba = BLOCK_CLASSES[a.class_name]
        za = a.T_world_block.translation[2]
        for b in targets:
            if b.slot <= a.slot:
                continue
            bb = BLOCK_CLASSES[b.class_name]
            zb = b.T_world_block.translation[2]
            if za + ba.size[2] - _Z_TOL <= zb or zb + bb.size[2] - _Z_TOL <= za:
                continue
            if polygons_overlap(
                _corners_xy(ba, a.T_world_block, 0.0005), _corners_xy(bb, b.T_world_block, 0.0005)
            ):
                raise err(
                    max(a.slot, b.slot),
                    f"no overlap with {err.field}[{min(a.slot, b.slot)}]",
                )


def _check_supports(targets: list[Target], z0: float, err: _DesignErrors) -> None:
    """Each block above the table top (``z0``, world m) stands body on body on the blocks
    below, its centre of mass (world xy) over their studs by ``_COM_MARGIN``."""
    by_slot = {t.slot: t for t in targets}
    for t in targets:
        block = BLOCK_CLASSES[t.class_name]
        z = t.T_world_block.translation[2] - z0
        if z <= _Z_TOL:
            continue
        if not t.supports:
            raise err(t.slot, f"support at z = {z:.4f} m (the table, or a block body top below)")
        region = _support_region(t, by_slot, err)
        com = t.T_world_block.act(block.com)[:2]
        if len(region) < 3 or not _inside(np.array(region), com, _COM_MARGIN):
            raise err(t.slot, "its centre of mass over the studs of the blocks below")


def _studs_xy(target: Target) -> np.ndarray:
    """The stud centres (N, 2) of a target's block in world xy (m)."""
    lb = BLOCK_CLASSES[target.class_name]
    studs = np.c_[lb.studs, np.zeros(len(lb.studs))]
    return (studs @ target.T_world_block.rotation.T + target.T_world_block.translation)[:, :2]


def _support_region(t: Target, by_slot: dict[int, Target], err: _DesignErrors) -> list[np.ndarray]:
    """The corners (world xy, m) of the 32 mm cells of the supports' studs under ``t``'s
    footprint; raises if such a stud sits in none of ``t``'s cells (within 2 mm)."""
    block = BLOCK_CLASSES[t.class_name]
    foot = _corners_xy(block, t.T_world_block)
    cells = _cells_world(block, t.T_world_block)
    region = []
    for j in t.supports:
        for s in _studs_xy(by_slot[j]):
            if not _inside(foot, s, -1e-9):
                continue
            if np.min(np.linalg.norm(cells - s, axis=1)) > _NEST_TOL:
                raise err(
                    t.slot,
                    f"body on body: a stud of {err.field}[{j}] under it, in one of its cells",
                )
            h = _CELL / 2
            region += [s + np.array([dx, dy]) for dx in (-h, h) for dy in (-h, h)]
    return region


def _grasp_reachable(T_world_tcp: pin.SE3, reachable) -> bool:
    """The vertical grasp ``T_world_tcp`` and its approach 0.15 m above are ``reachable``, as
    given or turned half a turn about the tcp z."""
    pre = pin.SE3(T_world_tcp.rotation, T_world_tcp.translation + [0, 0, 0.15])
    flip = pin.SE3(pin.utils.rotate("z", np.pi), np.zeros(3))
    return any(
        reachable(T) and reachable(P)
        for T, P in ((T_world_tcp, pre), (T_world_tcp * flip, pre * flip))
    )


def _check_reach(targets: list[Target], z0: float, reachable, err: _DesignErrors) -> None:
    """Each block's vertical grasp (world ``T_world_tcp``) and its approach 0.15 m above are
    ``reachable``, with the grasp as planned or turned half a turn about the tcp z."""
    for t in targets:
        plan = plan_vertical_grasp(BLOCK_CLASSES[t.class_name], t.T_world_block, z0)
        if not _grasp_reachable(plan.T_world_tcp, reachable):
            raise err(t.slot, "a pose the arm reaches with a vertical grasp outside the keep-outs")


def _in_build_order(
    targets: list[Target], z0: float, reachable, err: _DesignErrors
) -> list[Target]:
    """The targets in an order they can be built in, each with its grip (reachable ones only
    when ``reachable`` is given)."""
    usable = None if reachable is None else (lambda s: _grasp_reachable(s.T_world_tcp, reachable))
    blocks = [
        (
            t.class_name,
            t.T_world_block,
            tuple(k for k, x in enumerate(targets) if x.slot in t.supports),
            round(float(t.T_world_block.translation[2]), 4),
        )
        for t in targets
    ]
    try:
        steps = build_order(blocks, z0, usable=usable)
    except BuildOrderError as exc:
        slot = targets[exc.slot].slot
        way = (
            ""
            if exc.blocker is None
            else f" ({err.field}[{targets[exc.blocker].slot}] is in its way)"
        )
        raise err(slot, exc.what + way) from None
    return with_steps(targets, steps)


def task_targets(task: TaskConfig, class_names: list[str], workcell: Workcell) -> list[Target]:
    """Targets of tasks A1-A3 for the observed blocks' classes (in the given order): each class
    at its place on the final stand, at ``place_yaw_deg``; towers stack the blocks of a class
    at its place, each on the body top of the one before; single: the first class only."""
    if task.kind == "single":
        class_names = class_names[:1]
    z0 = float(workcell.table.top_z)
    yaw = np.deg2rad(task.place_yaw_deg)
    count: dict[str, int] = {}
    out = []
    for name in class_names:
        if name not in task.places:
            raise ValueError(f"no place on the final stand for class {name}")
        k = count.get(name, 0)
        if task.kind != "towers" and k > 0:
            continue
        count[name] = k + 1
        block = BLOCK_CLASSES[name]
        x, y = task.places[name]
        below = tuple(t.slot for t in out if t.class_name == name)
        T = _pose(block, x, y, z0 + k * block.size[2], yaw)
        out.append(Target(len(out), name, T, below[-1:], f"{name}#{k}"))
    return out


def assign(
    targets: list[Target], observations: list[BlockObservation]
) -> dict[int, BlockObservation | None]:
    """An observed block for each target slot: same class, not used twice, upright ones first
    (no turning), then the nearest to the target.  None where none is left."""
    free = list(observations)
    out: dict[int, BlockObservation | None] = {}
    for t in targets:
        same = [o for o in free if o.class_name == t.class_name]
        if not same:
            out[t.slot] = None
            continue
        p = t.T_world_block.translation[:2]
        best = min(
            same,
            key=lambda o: (
                o.face != "upright",
                np.linalg.norm(o.T_world_block.translation[:2] - p),
            ),
        )
        free.remove(best)
        out[t.slot] = best
    return out


def free_spot(
    class_name: str,
    near_xy: np.ndarray,
    occupied: list[tuple[np.ndarray, float]],
    workcell: Workcell,
    r_min: float,
    box_clearance: float,
    clearance: float,
    keep_clear: tuple[tuple[float, float, float, float], ...],
    step: float = 0.01,
    count: int | None = None,
    spacing: float = 0.06,
    edge_margin: float = 0.035,
    points_xy: np.ndarray | None = None,
    footprint: Obstacle | None = None,
    boxes: list[Obstacle] = (),
) -> np.ndarray | None:
    """The free spot (world xy, m) nearest to ``near_xy`` for a block of ``class_name``: at
    least ``r_min`` from the shoulder axis, its footprint on the table with ``edge_margin``
    to spare (a turn moves a block a few cm; a failed grasp may push it), ``box_clearance``
    from the box, ``clearance`` from the circles ``occupied`` ((centre xy, radius)), from
    the footprints ``boxes`` and from the points ``points_xy`` ((N, 2): what else was seen
    standing on the table), outside the ``keep_clear`` rectangles.  None if there is none.
    With ``count``: up to that many spots (K, 2), nearest first, ``spacing`` (m) apart.

    The block's footprint is its circle (half its diagonal), or with ``footprint`` (the
    block's footprint as it lies, :class:`Obstacle`) that rectangle moved to the spot,
    turned as it is: the spot is its centre, and its gap to a footprint of ``boxes``, to the
    points, the box and the ``keep_clear`` rectangles is measured from that rectangle (a
    long block fits along a gap its circle does not); from the table's edges, from its
    circle (a turn there may swing it round)."""
    t = workcell.table
    r = footprint_radius(class_name)
    if footprint is None:
        half = np.array([r, r])
    else:  # its axis-aligned half extents
        half = np.abs(footprint.corners_xy() - footprint.xy).max(axis=0)
    lo = np.array(t.min_xy) + r + edge_margin  # its circle: a turn may swing it round
    hi = np.array(t.max_xy) - r - edge_margin
    xs = np.arange(lo[0], hi[0] + 1e-9, step)
    ys = np.arange(lo[1], hi[1] + 1e-9, step)
    P = np.array(np.meshgrid(xs, ys)).reshape(2, -1).T
    o = np.array(workcell.mount.position[:2], dtype=float)
    ok = np.linalg.norm(P - o, axis=1) >= r_min
    box = workcell.box
    box_hi_y = box.center[1] + box.size[1] / 2
    ok &= P[:, 1] - half[1] >= box_hi_y + box_clearance
    hx, hy = half
    for x0, y0, x1, y1 in keep_clear:
        ok &= ~(
            (P[:, 0] + hx > x0) & (P[:, 0] - hx < x1) & (P[:, 1] + hy > y0) & (P[:, 1] - hy < y1)
        )
    for c, rc in occupied:
        ok &= np.linalg.norm(P - np.asarray(c)[:2], axis=1) >= r + rc + clearance
    if footprint is not None:
        for b in boxes:
            idx = np.flatnonzero(ok)
            ok[idx[_rect_gaps(P[idx], footprint, b) < clearance]] = False
    if points_xy is not None and len(points_xy) and ok.any():
        pts = np.asarray(points_xy, dtype=float)
        idx = np.flatnonzero(ok)
        d, _ = cKDTree(pts).query(P[idx])
        if footprint is None:
            ok[idx[d < r + clearance]] = False
        else:  # the points near its circle, measured to its rectangle moved there
            for i in idx[d < r + clearance]:
                gap = _box_distance(pts - P[i] + footprint.xy, footprint)
                ok[i] = bool(gap.min() >= clearance)
    if not ok.any():
        return None if count is None else np.zeros((0, 2))
    P = P[ok]
    P = P[np.argsort(np.linalg.norm(P - np.asarray(near_xy)[:2], axis=1))]
    if count is None:
        return P[0]
    chosen = [P[0]]
    for q in P[1:]:
        if len(chosen) >= count:
            break
        if min(np.linalg.norm(q - c) for c in chosen) >= spacing:
            chosen.append(q)
    return np.array(chosen)


def _boundary(ob: Obstacle, step: float = 0.01) -> np.ndarray:
    """Points (M, 2) along the edges of ``ob``'s footprint, at most ``step`` (m) apart,
    relative to its centre."""
    c = ob.corners_xy() - ob.xy
    out = []
    for a, b in zip(c, np.roll(c, -1, axis=0), strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        out.append(a + np.linspace(0.0, 1.0, n, endpoint=False)[:, None] * (b - a))
    return np.vstack(out)


def _box_distance(q: np.ndarray, ob: Obstacle) -> np.ndarray:
    """Distances (...) of points ``q`` (..., 2; world) to ``ob``'s footprint rectangle (0
    inside)."""
    local = (q - ob.xy) @ ob.axes
    return np.linalg.norm(np.maximum(np.abs(local) - ob.half, 0.0), axis=-1)


def _rect_gaps(P: np.ndarray, mine: Obstacle, other: Obstacle) -> np.ndarray:
    """The gaps (N,) between ``mine``'s footprint moved to centres ``P`` (N, 2) and
    ``other``'s: the least distance from the edge points of either to the other rectangle
    (0 where they overlap; two rectangles crossing without a corner inside the other share
    edge points, so their gap is 0 too)."""
    a = _box_distance(P[:, None, :] + _boundary(mine)[None], other).min(axis=1)
    edge = _boundary(other) + other.xy  # (M, 2), world
    b = _box_distance(edge[None] - P[:, None, :] + mine.xy, mine).min(axis=1)
    return np.minimum(a, b)
