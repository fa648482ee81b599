"""A template's nearest-point lookup table: the nearest-neighbour queries of the screening stage
at the cost of an array index.

A search screens thousands of (template, pose) pairs per frame, and each asks, for every
segment point in the template frame, which template point lies nearest (the planar refinement's
correspondences, the fitness).  A KD-tree answers that in about a microsecond a point; a grid
over the template's bounding box (grown by ``margin``) whose every cell of edge ``cell`` holds
the index of the template point nearest the cell (a Euclidean distance transform of the cells
that hold a point) answers it by indexing.  The answer is the nearest point of the nearest
occupied cell: at most about ``sqrt(3) cell`` farther than the true nearest point.  The final
scores and the registration keep the KD-tree
(:func:`~qpcastle.perception.registration.template_tree`).
"""

from __future__ import annotations

from functools import cache

import numpy as np
from scipy import ndimage

from .templates import Template

__all__ = ["NearestField", "nearest_field"]


class NearestField:
    """Nearest template point of any template-frame point within ``margin`` (m) of the
    template's bounding box, on cells of edge ``cell`` (m); :meth:`query` answers as
    :meth:`scipy.spatial.cKDTree.query` with ``distance_upper_bound`` does."""

    def __init__(self, points: np.ndarray, cell: float, margin: float) -> None:
        self.points = np.asarray(points, dtype=float)
        self.cell = float(cell)
        self.origin = self.points.min(axis=0) - margin
        top = self.points.max(axis=0) + margin
        self.shape = tuple(int(v) for v in np.ceil((top - self.origin) / cell) + 1)
        ijk = self._cells(self.points)
        occupied = np.zeros(self.shape, dtype=bool)
        occupied[tuple(ijk.T)] = True
        owner = np.zeros(self.shape, dtype=np.int32)
        owner[tuple(ijk.T)] = np.arange(len(self.points), dtype=np.int32)
        nearest = ndimage.distance_transform_edt(
            ~occupied, return_distances=False, return_indices=True
        )
        self.table = owner[tuple(nearest)]

    def _cells(self, x: np.ndarray) -> np.ndarray:
        return np.floor((x - self.origin) / self.cell).astype(np.int64)

    def query(
        self, x: np.ndarray, distance_upper_bound: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """(distance (N,), index (N,)) of the nearest template point of each point (N, 3)
        (template frame, m); inf and ``len(points)`` where it is not nearer than
        ``distance_upper_bound`` or the point lies outside the table."""
        x = np.asarray(x, dtype=float).reshape(-1, 3)
        ijk = self._cells(x)
        inside = np.all((ijk >= 0) & (ijk < self.shape), axis=1)
        idx = np.full(len(x), len(self.points), dtype=np.int64)
        d = np.full(len(x), np.inf)
        if inside.any():
            near = self.table[tuple(ijk[inside].T)]
            dist = np.linalg.norm(x[inside] - self.points[near], axis=1)
            ok = dist < distance_upper_bound
            sel = np.flatnonzero(inside)[ok]
            idx[sel], d[sel] = near[ok], dist[ok]
        return d, idx


@cache
def nearest_field(template: Template, cell: float = 0.0015, margin: float = 0.02) -> NearestField:
    """The :class:`NearestField` of ``template``'s points (built once per template)."""
    return NearestField(template.points, cell, margin)
