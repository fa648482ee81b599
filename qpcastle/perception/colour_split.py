"""Touching blocks told apart by colour: a segment of several colours is several blocks.

Depth alone cannot split two blocks that touch (a block leaning on another, two lying side by
side): their points form one cluster.  A block is moulded in one colour, so its pixels share one
chromaticity c = (R, G, B) / (R + G + B) on every face: shading scales R, G and B together and
leaves c alone (measured on our renders: a block's c varies by at most 0.02 between its lit and
shaded faces; the palette's colours lie 0.1 and more apart).  So a segment is split into its
colour parts:

1. pixels too dark for a stable chromaticity (R + G + B below ``min_intensity``) are left aside;
2. the others are joined to their 4-neighbours in the image that belong to the segment and whose
   chromaticity differs by less than ``max_step`` (L2): connected components;
3. components of at least ``min_points`` pixels (and ``min_fraction`` of the segment) are
   grouped by colour (a block seen in two pieces, split in the image by a block in
   front of it or by its own shaded inside, is still one block): components whose mean
   chromaticities lie within ``same_colour`` of each other are one part; a smaller component
   of a part's colour joins it, one of another colour (``min_remnant`` pixels or more: what
   shows of a block mostly hidden behind another) is a part of its own;
4. every pixel left aside (dark, or a few pixels of a blend) goes to the part of its nearest
   point in space.

Two touching blocks of one colour stay one segment here (the heap split and the registration
deal with that).  The rule fails for blocks of several colours, which the block set does not
have.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..model.config_io import StrictModel

__all__ = ["ColourSplitSettings", "chromaticity", "colour_parts"]


class ColourSplitSettings(StrictModel):
    """Settings of :func:`colour_parts` (chromaticity is dimensionless, in [0, 1])."""

    enabled: bool = True
    max_step: float = Field(
        0.05, gt=0, description="chromaticity difference (L2) within one block's colour"
    )
    min_intensity: float = Field(
        60.0, ge=0, description="R + G + B (0-765) below which a pixel's colour is not read"
    )
    same_colour: float = Field(
        0.10,
        gt=0,
        description="parts whose mean chromaticities lie this close are one block's colour "
        "(half the palette's closest pair, yellow and orange, 0.18 apart)",
    )
    min_remnant: int = Field(
        15, ge=1, description="pixels of another colour that make a part of their own"
    )
    min_fraction: float = Field(
        0.08, ge=0, le=1, description="a colour part holds at least this share of the segment"
    )


def chromaticity(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) chromaticities and (N,) intensities R + G + B of ``rgb`` (N, 3) (0-255)."""
    c = np.asarray(rgb, dtype=float).reshape(-1, 3)
    s = c.sum(axis=1)
    return c / np.maximum(s, 1e-9)[:, None], s


def colour_parts(
    rgb: np.ndarray,
    px: np.ndarray,
    points: np.ndarray,
    min_points: int,
    settings: ColourSplitSettings | None = None,
) -> list[np.ndarray]:
    """The colour parts of one segment: index arrays into ``px`` (N, 2: row, col of the
    segment's pixels in ``rgb`` (H, W, 3) uint8) and ``points`` (N, 3, world m), largest
    first, together covering every index once.  One part (all indices) when the segment is of
    one colour or too small to split.  See the module docstring."""
    s = settings if settings is not None else ColourSplitSettings()
    n = len(px)
    everything = [np.arange(n)]
    if not s.enabled or n < 2 * min_points:
        return everything
    px = np.asarray(px, dtype=np.int64)
    c, intensity = chromaticity(rgb[px[:, 0], px[:, 1]])
    bright = intensity >= s.min_intensity
    # 4-neighbour edges among the segment's bright pixels of nearly the same colour
    index = np.full(rgb.shape[:2], -1, dtype=np.int64)
    index[px[bright, 0], px[bright, 1]] = np.flatnonzero(bright)
    rows, cols = [], []
    for dr, dc in ((0, 1), (1, 0)):
        a = index[: index.shape[0] - dr, : index.shape[1] - dc]
        b = index[dr:, dc:]
        ok = (a >= 0) & (b >= 0)
        a, b = a[ok], b[ok]
        near = np.linalg.norm(c[a] - c[b], axis=1) < s.max_step
        rows.append(a[near])
        cols.append(b[near])
    r, k = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r)), (r, k)), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    comp = np.where(bright, comp, -1)
    labs, counts = np.unique(comp[comp >= 0], return_counts=True)
    big_enough = max(min_points, s.min_fraction * n)
    big = [lab for lab, count in zip(labs, counts, strict=True) if count >= big_enough]
    if not big:
        return everything
    # components of one colour are one block's (seen in pieces): group them
    means = [c[comp == lab].mean(axis=0) for lab in big]
    group = list(range(len(big)))
    for i in range(len(big)):
        for j in range(i):
            if np.linalg.norm(means[i] - means[j]) < s.same_colour:
                gi, gj = group[i], group[j]
                group = [gj if g == gi else g for g in group]
    part = np.full(n, -1, dtype=np.int64)
    for lab, g in zip(big, group, strict=True):
        part[comp == lab] = g
    colour = {g: c[part == g].mean(axis=0) for g in set(group)}
    # a small component of a part's colour is that block's; of another colour, the remnant of
    # a block mostly hidden (by the block in front of it): a part of its own
    fresh = max(group) + 1
    for lab, count in zip(labs, counts, strict=True):
        if count >= big_enough:
            continue
        mean = c[comp == lab].mean(axis=0)
        dist = {g: float(np.linalg.norm(mean - m)) for g, m in colour.items()}
        g = min(dist, key=dist.get)
        if dist[g] < s.same_colour:
            part[comp == lab] = g
        elif count >= s.min_remnant:
            part[comp == lab] = fresh
            colour[fresh] = mean
            fresh += 1
    if len(colour) < 2:
        return everything
    # what was left aside joins the part of its nearest point in space
    assigned = part >= 0
    _, nearest = cKDTree(points[assigned]).query(points[~assigned])
    part[~assigned] = part[assigned][nearest]
    parts = [np.flatnonzero(part == g) for g in sorted(colour)]
    parts.sort(key=len, reverse=True)
    return parts
