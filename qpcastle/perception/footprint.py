"""A segment's footprint on the table: its robust extents and height
(:func:`segment_features`), the depth noise's widening of them (:func:`ray_blur`), which
templates it can be (:func:`plausible`) and the planar poses to register them from
(:func:`hypotheses`).

Frames and units: world xy (m) on the table plane; yaws (rad) from the world x axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .registration import RegistrationSettings, _rz
from .templates import Template

__all__ = [
    "SHORTFALL_WEIGHT",
    "SegmentFeatures",
    "hypotheses",
    "plausible",
    "ray_blur",
    "segment_features",
]


#: Directions (rad, in [0, pi)) along which a segment's extent is measured (2 degree steps).
_N_DIRECTIONS = 90
_DIRECTIONS = np.arange(_N_DIRECTIONS) * (np.pi / _N_DIRECTIONS)
#: Percentile of the projections taken as the segment's extent (robust to depth noise).
_EXTENT_PERCENTILE = 1.0
#: Weight of a segment's shortfall against a footprint (a partial view is smaller), but in
#: the partial-view search (``RegistrationSettings.shortfall_weight``).
SHORTFALL_WEIGHT = 0.5


@dataclass(frozen=True)
class SegmentFeatures:
    """What pruning needs of a segment: footprint rectangle (cv2.minAreaRect of the xy),
    its centre (2,), sides (2,) along its axes u (angle ``angle``, rad) and v, and the height
    of the top above the table (98th percentile, m).

    lo, hi: (K,) robust extent (1st and 99th percentiles, m) of the xy projections on the
    directions ``_DIRECTIONS`` (K angles in [0, pi) from the world x axis): what pruning and
    the yaw hypotheses use (a rectangle fitted to the raw points turns diagonal when depth
    noise along the camera rays blurs a partly seen block).
    blur: (K,) how much of that extent the depth noise adds along each direction (m; zero
    when the camera is not known), see :func:`ray_blur`.
    """

    centre: np.ndarray
    sides: np.ndarray
    angle: float
    height: float
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None
    blur: np.ndarray | float = 0.0


def ray_blur(
    centre: np.ndarray, camera_position: np.ndarray, settings: RegistrationSettings
) -> np.ndarray:
    """(K,) widening (m) of a segment's robust extent along each of ``_DIRECTIONS`` by the
    depth noise beyond what the pruning tolerances allow for, for a segment centred at
    ``centre`` (3,) seen from ``camera_position`` (3,), both world (m).

    A pixel's depth error (standard deviation sigma(r) = sigma_0 + sigma_2 r^2 at range r,
    the stereo camera's model; the range bounds the depth) moves its point along the camera
    ray, whose horizontal part has azimuth phi and is cos(e) of it (e the ray's angle below
    the horizontal).  The 1st and 99th percentiles of a box's projection blurred by Gaussian
    noise lie about one sigma outside its edges for the block widths here, so the extent
    along direction theta grows by about 2 sigma(r) cos(e) |cos(theta - phi)|.  The
    tolerances (``extent_tolerance``, ``overhang_tolerance``) hold up to the range
    ``blur_reference_range``; what is returned is ``blur_sigmas`` (sigma(r) - sigma(r_ref))
    cos(e) |cos(theta - phi)|, zero nearer: 3 mm across a block in the table's far corner
    (r = 1.45 m).  A far block looks wider along the ray than it is, because depth noise
    spreads its points along the camera's rays: there a narrow block (31 mm across) can
    measure 42 mm along the ray and, without this widening, be rejected for sticking out of
    its footprint by more than the 10 mm allowed.  The widening is kept to far ranges:
    allowed at every range, the extra width lets a partly seen block pass for a smaller
    class, which then fits better.
    """
    s = settings
    d = np.asarray(centre, dtype=float) - np.asarray(camera_position, dtype=float)
    r = float(np.linalg.norm(d))
    horizontal = float(np.hypot(d[0], d[1]))
    if r < 1e-9 or horizontal < 1e-9:
        return np.zeros(_N_DIRECTIONS)
    excess = s.depth_sigma_2 * max(r * r - s.blur_reference_range**2, 0.0)
    phi = np.arctan2(d[1], d[0])
    return s.blur_sigmas * excess * (horizontal / r) * np.abs(np.cos(_DIRECTIONS - phi))


def segment_features(
    segment: np.ndarray,
    table_z: float,
    camera_position: np.ndarray | None = None,
    settings: RegistrationSettings | None = None,
) -> SegmentFeatures:
    """Footprint and height of a world segment (N, 3) resting on the table at ``table_z``;
    with the camera's position, the extents' widening by depth noise (:func:`ray_blur`)."""
    xy = np.ascontiguousarray(segment[:, :2], dtype=np.float32)
    (cx, cy), (w, h), angle_deg = cv2.minAreaRect(xy)
    dirs = np.stack([np.cos(_DIRECTIONS), np.sin(_DIRECTIONS)], axis=1)
    proj = segment[:, :2] @ dirs.T  # (N, K)
    lo, hi = np.percentile(proj, [_EXTENT_PERCENTILE, 100.0 - _EXTENT_PERCENTILE], axis=0)
    return SegmentFeatures(
        centre=np.array([cx, cy], dtype=float),
        sides=np.array([w, h], dtype=float),
        angle=float(np.radians(angle_deg)),
        height=float(np.percentile(segment[:, 2], 98) - table_z),
        lo=lo,
        hi=hi,
        blur=(
            0.0
            if camera_position is None
            else ray_blur(segment.mean(axis=0), camera_position, settings or RegistrationSettings())
        ),
    )


def _fit_errors(
    template: Template,
    feat: SegmentFeatures,
    short: float = SHORTFALL_WEIGHT,
    deblur: bool = False,
) -> np.ndarray:
    """Footprint mismatch (m) of the template at yaw ``_DIRECTIONS[k]`` (its x axis along that
    direction) for every k: the most the segment sticks out of the template's footprint, or
    ``short`` times the most it falls short of it (a partial view can only make it smaller).
    ``deblur``: the segment's extents less what depth noise adds to them (``feat.blur``), for
    pruning only (a yaw hypothesis from extents narrowed along one direction is biased: the
    far corner's place read a square X1-Y1-Z2 4 deg off in yaw and 7 deg tilted)."""
    dx, dy = template.footprint_size
    w = feat.hi - feat.lo - (feat.blur if deblur else 0.0)
    w_perp = np.roll(w, -_N_DIRECTIONS // 2)  # extent along direction + pi / 2
    return np.max(np.stack([w - dx, w_perp - dy, short * (dx - w), short * (dy - w_perp)]), axis=0)


def plausible(
    template: Template,
    feat: SegmentFeatures,
    tol: float,
    overhang: float | None = None,
    short: float = SHORTFALL_WEIGHT,
) -> float | None:
    """Extent mismatch (m) of a template and a segment at the best-fitting yaw, None when
    beyond ``tol`` or when the segment sticks out of the footprint by more than ``overhang``
    (m) at every yaw (a segment may be a partial view, smaller, but not larger), its extents
    less what the depth noise adds at its range (:func:`ray_blur`).  ``short``: the weight
    of a shortfall (see :func:`_fit_errors`; 0.45 lets a segment fall 26.7 mm short at a
    12 mm tolerance)."""
    err_xy = float(np.min(_fit_errors(template, feat, short, deblur=True)))
    err_h = abs(feat.height - template.height)
    err = max(err_xy, err_h)
    if overhang is not None and float(np.min(_fit_errors(template, feat, 0.0, True))) > overhang:
        return None
    return err if err <= tol else None


def hypotheses(
    template: Template, feat: SegmentFeatures, partial_shift: float | None = None
) -> list[tuple[float, float, float]]:
    """Planar poses (x, y, yaw) of the template frame to start from: the yaw at which the
    segment's robust extent fits the template's footprint best and its footprint-symmetric
    alternatives (+pi; +-pi/2 for a square footprint), centred on the segment's extent.

    A segment shorter than the footprint along one of its axes by more than
    ``partial_shift`` (m; None: never) may be a partial view of one end: each yaw is also
    tried with the segment's extent against either end of the footprint along that axis,
    the centre moved by half the shortfall.  The camera sees a lying block's low end at a
    grazing angle, so its segment can lack a quarter of the footprint (e.g. 81 mm of a
    106 mm footprint in the robust extent); a hypothesis centred on that short extent starts
    too far from the true pose to converge (one planar step scores it near 0) and a shorter
    class wins, while one placed against the seen end converges (fitness near 1)."""
    err = _fit_errors(template, feat)
    k = int(np.argmin(err))
    psi = float(_DIRECTIONS[k])
    k_perp = (k + _N_DIRECTIONS // 2) % _N_DIRECTIONS
    # centre of the segment's extent box along (psi, psi + pi / 2); the perpendicular
    # direction is direction k_perp, or its opposite when it wrapped past pi
    sign = 1.0 if k < _N_DIRECTIONS // 2 else -1.0
    a = 0.5 * (feat.lo[k] + feat.hi[k])
    b = sign * 0.5 * (feat.lo[k_perp] + feat.hi[k_perp])
    u = np.array([np.cos(psi), np.sin(psi)])
    v = np.array([-np.sin(psi), np.cos(psi)])
    centre = a * u + b * v
    dx, dy = template.footprint_size
    if abs(dx - dy) < 0.008:
        yaws = [psi + j * np.pi / 2 for j in range(4)]
    else:
        yaws = [psi, psi + np.pi]
    # yaws that differ by a symmetry of the template are the same hypothesis
    step = 2.0 * np.pi / len(template.symmetry_yaw)
    distinct: list[float] = []
    for yaw in yaws:
        if not any(
            abs((yaw - other + 0.5 * step) % step - 0.5 * step) < 1e-6 for other in distinct
        ):
            distinct.append(yaw)
    # half the shortfall along the template's x and y axes (at yaw psi they lie along u, v)
    short = np.array([dx - (feat.hi[k] - feat.lo[k]), dy - (feat.hi[k_perp] - feat.lo[k_perp])])
    shifts = [np.zeros(2)]
    if partial_shift is not None:
        for axis in (0, 1):
            if short[axis] > partial_shift:
                for side in (-0.5, 0.5):
                    shifts.append(np.eye(2)[axis] * side * short[axis])
    out = []
    for yaw in distinct:
        R = _rz(yaw)[:2, :2]
        for shift in shifts:
            t = centre + R @ (shift - template.footprint_centre)
            out.append((float(t[0]), float(t[1]), float(yaw)))
    return out
