"""Heaps: a segment that one block on the table does not explain may be a block lying on
another one (a heap of two or three).

The registration fits a block resting on a horizontal plane (:func:`identify`: x, y, yaw and
a resting face on the plane).  A block lying on another rests on the other's top, which is a
horizontal plane too when the block below lies on a face: the top of its box, at one of the
heights a resting face gives a block (:func:`support_heights`: every class's template heights,
and the body heights without studs, on which an interlocked block sits).  So a heap is split
from the top: for each such height h below the segment's top, the points above the plane
table + h are registered as a block resting on it, and the points below the plane as the block
below (on the table, or split again: three high).  A split counts only
when the block below is as high as the plane the upper one rests on (within
``HEIGHT_TOLERANCE``), holds the upper one's centre over its footprint, and the split explains
the segment better than the single block did (its points, weighted by each part's score, by
``margin``).  Only the two planes whose upper block fits best are tried for the block below
(each registration searches every class and face).  Returned bottom-up: the block below
first.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from scipy.spatial import cKDTree

from ..model.blocks import BLOCK_CLASSES
from .identification import identify
from .registration import RegistrationResult, RegistrationSettings
from .templates import distinct_templates, get_template

__all__ = [
    "HEIGHT_TOLERANCE",
    "on_support",
    "split_heap",
    "stands_on_something",
    "support_heights",
    "supports",
]

HEIGHT_TOLERANCE = 0.008  # m: the block below's top and the plane the upper one rests on
_ABOVE = 0.004  # m: points this far above the support plane are the upper block's
_MIN_RISE = 0.015  # m: the upper block stands at least this far above its plane (a Z1 on a side)
_OWN = 0.006  # m: a segment point this near the upper block's fitted surface is its
_SAME_PLANE = 0.0015  # m: support heights this close are tried once
_KEEP = 2  # the planes whose upper block fits best are tried for the block below


@cache
def support_heights() -> tuple[float, ...]:
    """The heights (m, above the table) of the horizontal tops a block resting on a face can
    offer another: each template's height, and each class's body height (an upright block's
    top without its studs: where an interlocked block sits)."""
    hs = sorted(
        {float(t.height) for t in distinct_templates()}
        | {float(b.size[2]) for b in BLOCK_CLASSES.values()}
    )
    merged: list[float] = []  # heights within 1.5 mm are one plane to the registration
    for h in hs:
        if merged and h - merged[-1] < _SAME_PLANE:
            continue
        merged.append(h)
    return tuple(merged)


def _tops(r: RegistrationResult, table_z: float) -> list[float]:
    """The heights (m) above the table of the tops block ``r`` offers: its face's template
    height (upright: also its body's, between the studs)."""
    t = get_template(r.class_name, r.face)
    z0 = float(r.T_world_block.translation[2] - table_z) if r.face == "upright" else 0.0
    tops = [t.height]
    if r.face == "upright":
        tops.append(z0 + float(BLOCK_CLASSES[r.class_name].size[2]))
    return tops


def _explained(seg: np.ndarray, r: RegistrationResult) -> np.ndarray:
    """Which points of ``seg`` lie within ``_OWN`` of block ``r``'s template surface."""
    t = get_template(r.class_name, r.face)
    T_world_template = r.T_world_block * t.T_template_block.inverse()
    surface = t.points @ T_world_template.rotation.T + T_world_template.translation
    d, _ = cKDTree(surface).query(seg, distance_upper_bound=_OWN)
    return np.isfinite(d)


def _in_footprint(block, points: np.ndarray) -> tuple[np.ndarray, float]:
    """(N,) which world points (N, 3) lie over ``block``'s footprint (its face's template
    footprint at its pose, 5 mm wider each side), and the world height (m) of the plane it
    rests on (its template frame's origin)."""
    t = get_template(block.class_name, block.face)
    T = block.T_world_block * t.T_template_block.inverse()
    local = (np.asarray(points, dtype=float).reshape(-1, 3) - T.translation) @ T.rotation
    over = np.all(np.abs(local[:, :2] - t.footprint_centre) <= 0.5 * t.footprint_size + 0.005, 1)
    return over, float(T.translation[2])


def _holds(lower: RegistrationResult, upper: RegistrationResult) -> bool:
    """Whether ``lower``'s footprint holds ``upper``'s centre (xy)."""
    block = BLOCK_CLASSES[upper.class_name]
    c_up = upper.T_world_block.act(np.array([0.0, 0.0, 0.5 * block.size[2]]))
    return bool(_in_footprint(lower, c_up)[0][0])


def _relabel(view, px: np.ndarray | None, mask: np.ndarray, label: int):
    """``view`` with the pixels ``px[mask]`` (row, col) given ``label`` (None: no view)."""
    return view if view is None or px is None else view.relabelled(px[mask], label)


def split_heap(
    seg: np.ndarray,
    px: np.ndarray | None,
    table_z: float,
    single: RegistrationResult | None,
    settings: RegistrationSettings,
    camera_position: np.ndarray | None = None,
    view=None,
    label: int = -1,
    min_score: float = 0.4,
    min_points: int = 40,
    margin: float = 0.05,
    depth: int = 2,
) -> list[RegistrationResult] | None:
    """The blocks of a heap in segment ``seg`` (world, m; ``px``: their pixels, row and col,
    so that each part of the heap occludes the other in the ``view``), bottom-up, if a split
    explains it better than ``single`` (the segment's fit as one block, or None); else None.
    See the module docstring; ``depth``: how many blocks high the heap may be split above the
    one at the bottom."""
    seg = np.asarray(seg, dtype=float)
    if len(seg) < 2 * min_points or depth < 1:
        return None
    top = float(np.percentile(seg[:, 2], 98)) - table_z
    base = (single.score * len(seg)) if single is not None else 0.0
    best, best_value = None, base * (1.0 + margin) + margin * len(seg)
    upper_label = (int(view.labels.max()) + 1) if view is not None else label
    uppers = []
    for h in support_heights():
        if h < _MIN_RISE or h > top - _MIN_RISE:
            continue
        z = table_z + h
        above = seg[:, 2] > z + _ABOVE
        if above.sum() < min_points:
            continue
        v_up = _relabel(view, px, above, upper_label)
        up = identify(seg[above], z, None, camera_position, settings, v_up, upper_label)
        if up is not None and up.score >= min_score:
            uppers.append((up.score, h, above, up))
    uppers.sort(key=lambda e: -e[0])
    for _, h, above, up in uppers[:_KEEP]:
        own = above & _explained(seg, up)
        rest = ~above  # the block below shows nothing above the plane it offers
        if rest.sum() < min_points:
            continue
        v_low = _relabel(view, px, own, upper_label)
        low = identify(seg[rest], table_z, None, camera_position, settings, v_low, label)
        blocks = [low] if low is not None else []
        if low is not None and low.score < 0.8:
            deeper = split_heap(
                seg[rest], None if px is None else px[rest], table_z, low, settings,
                camera_position, v_low, label, min_score, min_points, margin, depth - 1,
            )  # fmt: skip
            blocks = deeper if deeper is not None else blocks
        if not blocks or blocks[-1].score < min_score:
            continue
        below = blocks[-1]
        if min(abs(x - h) for x in _tops(below, table_z)) > HEIGHT_TOLERANCE:
            continue
        if not _holds(below, up):
            continue
        n_rest = int(rest.sum())
        value = up.score * int(own.sum()) + n_rest * sum(b.score for b in blocks) / len(blocks)
        if value > best_value:
            best, best_value = [*blocks, up], value
    return best


def on_support(
    seg: np.ndarray,
    table_z: float,
    single: RegistrationResult | None,
    settings: RegistrationSettings,
    camera_position: np.ndarray | None = None,
    view=None,
    label: int = -1,
    margin: float = 0.05,
) -> RegistrationResult | None:
    """The block of segment ``seg`` (world, m) registered as resting on a block's top, when
    its lowest points lie ``_MIN_RISE`` or more above the table (a block of a heap split off
    the block below by its colour): on each support height within ``HEIGHT_TOLERANCE`` below
    them or ``_ABOVE`` above, the best fit, if it scores ``margin`` better than ``single``
    (the fit on the table, or None); else None.  Such a block must then be found resting
    on another (:func:`supports`)."""
    seg = np.asarray(seg, dtype=float)
    bottom = float(np.percentile(seg[:, 2], 2)) - table_z
    if bottom < _MIN_RISE:
        return None
    best = None
    floor = (single.score if single is not None else 0.0) + margin
    for h in support_heights():
        if not bottom - HEIGHT_TOLERANCE <= h <= bottom + _ABOVE:
            continue
        r = identify(seg, table_z + h, None, camera_position, settings, view, label)
        if r is not None and r.score > floor and (best is None or r.score > best.score):
            best = r
    return best


def supports(lower, upper, table_z: float) -> bool:
    """Whether block ``lower`` (a registration result or an observation: class, face, pose)
    offers a top at the plane block ``upper`` rests on (within ``HEIGHT_TOLERANCE``) and
    holds ``upper``'s centre over its footprint: the physical condition of a block lying on
    another.  A block resting on no face offers no top."""
    try:
        get_template(lower.class_name, lower.face)
        t_up = get_template(upper.class_name, upper.face)
    except ValueError:
        return False
    plane = float(upper.T_world_block.translation[2] - t_up.T_template_block.translation[2])
    h = plane - table_z
    return min(abs(x - h) for x in _tops(lower, table_z)) <= HEIGHT_TOLERANCE and _holds(
        lower, upper
    )


def stands_on_something(
    upper, points: np.ndarray, table_z: float, min_height: float, min_points: int
) -> bool:
    """Whether the frame's ``points`` (N, 3, world m) show something under block ``upper``
    (read resting on a plane above the table): ``min_points`` or more of them within its
    footprint (5 mm wider) between ``min_height`` above the table and 3 mm below its plane.
    What holds a block may be seen too little to be read (a thin plate under two blocks),
    yet its sides show under it."""
    try:
        over, plane = _in_footprint(upper, points)
    except ValueError:
        return False
    z = np.asarray(points)[:, 2]
    below = over & (z > table_z + min_height) & (z < plane - 0.003)
    return int(below.sum()) >= min_points
