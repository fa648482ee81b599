"""The top's profile: what tells a chamfered, a filleted and a plain block of one size apart,
weighed on its own.

Look-alikes differ in the height of their upward faces over part of their footprint (a
chamfer's 30-degree slope drops 18.5 mm over the end unit; a fillet's quarter circle 18.5 mm
over 18.5 mm; the plain block's top is flat).  The registration's fitness and coverage see
that difference among every other point of the segment, and within their 4 mm inlier gate: a
slope within 7 mm of its ridge lies within the gate of a flat top.  The profile agreement asks
the question directly, on the template's upward faces the camera can see (world normal more
than 60 degrees up): at each such point's table position, is the segment's surface at the
template's height?

    agreement = #{p : |z_seg(p_xy) - z_p| <= tol} / #{p : the segment has a point within
    ``reach`` of p_xy}

with z_seg(p_xy) the height of one of the segment's few points nearest p in the table plane
(any of them: beside a stud or a wall the others lie higher or lower at that xy) and ``tol``
twice the depth noise at the point's range (at least 2 mm).  A point where the segment shows
nothing (hidden, or beyond its edge) does not count either way: coverage already charges for
what is missing.  The ranking of :func:`~qpcastle.perception.identification.identify` adds
``profile_weight`` (agreement - 1) to a registered fit's value.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial import cKDTree

from .templates import Template
from .visibility import SceneView, visible_surface

__all__ = ["profile_agreement"]

#: Upward faces: world normal z at least this (60 degrees from the vertical, a chamfer's
#: 30-degree slope and most of a fillet's arc included).
_UP = 0.5
#: Fewer template points than this with the segment under them: no verdict (None).
_MIN_POINTS = 15
#: The segment points nearest a template point in the plane, any of which may confirm it.
_NEIGHBOURS = 4


def profile_agreement(
    seg_xy_tree: cKDTree,
    seg_z: np.ndarray,
    surface: Template,
    T_world_template: pin.SE3,
    camera_position: np.ndarray | None,
    sigma_0: float,
    sigma_2: float,
    view: SceneView | None = None,
    label: int = -1,
    reach: float = 0.0025,
) -> float | None:
    """The fraction (see the module docstring) of ``surface``'s visible upward points at
    ``T_world_template`` whose height the segment confirms; ``seg_xy_tree``: a KD-tree of the
    segment's xy (m, world), ``seg_z`` its heights; the depth noise sigma_0 + sigma_2 r^2 (m)
    at range r sets the tolerance.  None when fewer than ``_MIN_POINTS`` points have the
    segment under them."""
    pts, nrm = visible_surface(surface, T_world_template, camera_position, view, label)
    up = nrm[:, 2] >= _UP
    pts = pts[up]
    if len(pts) < _MIN_POINTS:
        return None
    # the segment's few points nearest each one in the plane: one of them at its height
    # confirms it (beside a stud or a wall, others lie higher or lower at the same xy)
    d, idx = seg_xy_tree.query(pts[:, :2], k=_NEIGHBOURS, distance_upper_bound=reach)
    near = np.isfinite(d)
    under = near.any(axis=1)
    if under.sum() < _MIN_POINTS:
        return None
    z = np.append(seg_z, np.inf)[idx][under]  # (M, k), inf where no neighbour
    p = pts[under]
    if camera_position is not None:
        r2 = np.sum((p - camera_position) ** 2, axis=1)
    else:
        r2 = np.ones(len(p))
    tol = np.maximum(0.002, 2.0 * (sigma_0 + sigma_2 * r2))
    return float(np.mean(np.any(np.abs(z - p[:, 2:3]) <= tol[:, None], axis=1)))
