"""Pose and class of one observed segment: kiss-icp registration into the templates, then a
planar refinement and our own fitness score.

The block rests on the table, so only (x, y, yaw) of the template frame are free (see
:mod:`qpcastle.perception.templates`).  kiss-icp aligns the segment (source, world frame) to the
template's voxel map (target, template frame) in 6 DoF from a hypothesis; the result is then
projected onto the planar subspace and refined there by point-to-point steps solved in closed
form (2-D Kabsch on the xy of matched pairs: z is fixed, so the planar least-squares problem is
exactly the 2-D one).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache

import cv2
import numpy as np
import pinocchio as pin
from kiss_icp.mapping import VoxelHashMap
from kiss_icp.registration import Registration
from pydantic import Field
from scipy.spatial import cKDTree

from ..model.config_io import StrictModel
from .templates import Template, distinct_templates
from .visibility import SceneView, self_visible

__all__ = [
    "RegistrationResult",
    "RegistrationSettings",
    "SegmentFeatures",
    "identify",
    "refine_free",
    "register",
    "score_pose",
    "segment_features",
    "template_tree",
    "wrap_yaw",
]


class RegistrationSettings(StrictModel):
    """Registration and scoring of a segment against the templates (lengths in m)."""

    voxel_size: float = Field(0.004, gt=0, description="kiss-icp voxel map of the template")
    source_voxel: float = Field(0.003, gt=0, description="segment downsampling")
    max_correspondence: float = Field(0.012, gt=0, description="kiss-icp correspondence gate")
    kernel: float = Field(0.004, gt=0, description="kiss-icp robust kernel scale")
    max_iterations: int = Field(30, ge=1)
    convergence: float = Field(1e-5, gt=0)
    refine_iterations: int = Field(4, ge=0, description="planar point-to-point steps")
    inlier_distance: float = Field(0.004, gt=0, description="fitness: a point is explained")
    extent_tolerance: float = Field(0.012, gt=0, description="footprint and height pruning")
    overhang_tolerance: float = Field(
        0.010, gt=0, description="pruning: how far the segment may stick out of the footprint"
    )
    shortfall_weight: float = Field(
        0.45,
        gt=0,
        le=1,
        description="pruning, partial-view search: weight of the segment's shortfall",
    )
    partial_shift: float = Field(
        0.008,
        gt=0,
        description="a segment this much shorter than a footprint is also tried at its ends",
    )
    partial_below_fitness: float = Field(
        0.9,
        ge=0,
        le=1,
        description="a best fit below this fitness is searched again as a partial view",
    )
    partial_margin: float = Field(
        0.1, ge=0, description="by how much the partial-view search must score better"
    )
    coarse_voxel: float = Field(0.004, gt=0, description="segment downsampling, stage 1")
    score_voxel: float = Field(0.002, gt=0, description="segment downsampling for scoring")
    max_candidates: int = Field(3, ge=1, description="coarse poses refined by kiss-icp")
    screen_iterations: int = Field(1, ge=0, description="planar steps before the first cut")
    screen_keep: int = Field(8, ge=1, description="hypotheses kept after the first cut")
    depth_sigma_2: float = Field(
        0.0015, ge=0, description="the camera's depth noise: sigma = sigma_0 + sigma_2 r^2 (1/m)"
    )
    blur_sigmas: float = Field(
        2.0,
        ge=0,
        description="a segment's extent along the viewing ray, widened by this many sigmas",
    )
    blur_reference_range: float = Field(
        1.0, ge=0, description="the tolerances allow for the noise up to this range (m)"
    )
    prior_weight: float = Field(
        0.05,
        ge=0,
        description="a class prior p adds prior_weight ln(max(p, prior_min)) to a fit's score "
        "when fits are ranked",
    )
    prior_min: float = Field(1e-3, gt=0, le=1, description="the prior's floor in that term")
    prior_prune: float = Field(
        0.0,
        ge=0,
        le=1,
        description="classes of a prior below this are not tried, unless no other is plausible",
    )


#: Directions (rad, in [0, pi)) along which a segment's extent is measured (2 degree steps).
_N_DIRECTIONS = 90
_DIRECTIONS = np.arange(_N_DIRECTIONS) * (np.pi / _N_DIRECTIONS)
#: Percentile of the projections taken as the segment's extent (robust to depth noise).
_EXTENT_PERCENTILE = 1.0
#: Weight of a segment's shortfall against a footprint (a partial view is smaller), but in
#: the partial-view search (``RegistrationSettings.shortfall_weight``).
_SHORTFALL_WEIGHT = 0.5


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


@dataclass(frozen=True)
class RegistrationResult:
    """A registered template.

    T_world_block: block pose (yaw wrapped modulo the class symmetry, see :func:`wrap_yaw`).
    x, y, yaw: template-frame pose on the table (m, rad).
    fitness: fraction of segment points within ``inlier_distance`` of the template;
    coverage: fraction of the template points the camera can see (facing it, not hidden by
    the template itself nor, given the frame, by other objects) within ``inlier_distance`` of
    the segment; rmse_mm: RMS distance of the inliers (mm); score = fitness * coverage.
    """

    class_name: str
    face: str
    T_world_block: pin.SE3
    x: float
    y: float
    yaw: float
    fitness: float
    coverage: float
    rmse_mm: float
    score: float
    n_points: int


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_yaw(yaw: float, symmetry_yaw: tuple[float, ...]) -> float:
    """``yaw`` (rad) wrapped into [0, step) for a symmetry group of ``len(symmetry_yaw)``
    equally spaced yaws (step = 2 pi / n), into (-pi, pi] when there is no symmetry."""
    n = len(symmetry_yaw)
    if n <= 1:
        return float(np.arctan2(np.sin(yaw), np.cos(yaw)))
    step = 2.0 * np.pi / n
    return float(np.mod(yaw, step))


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
    short: float = _SHORTFALL_WEIGHT,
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


def _voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    cell = np.floor(points / voxel).astype(np.int64)
    _, first = np.unique(cell, axis=0, return_index=True)
    return points[np.sort(first)]


@cache
def _voxel_map(template: Template, voxel_size: float) -> VoxelHashMap:
    vmap = VoxelHashMap(voxel_size=voxel_size, max_distance=10.0, max_points_per_voxel=64)
    vmap.add_points(np.array(template.points, dtype=np.float64))
    return vmap


@cache
def template_tree(template: Template) -> cKDTree:
    """A KD-tree of ``template``'s points (built once per template)."""
    return cKDTree(template.points)


@lru_cache(maxsize=4)
def _registration(max_iterations: int, convergence: float) -> Registration:
    return Registration(max_iterations, convergence, max_num_threads=1)


def _T_world_template(x: float, y: float, yaw: float, table_z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rz(yaw)
    T[:3, 3] = (x, y, table_z)
    return T


def _planar(T_world_template: np.ndarray) -> tuple[float, float, float]:
    R = T_world_template[:3, :3]
    # yaw of the projection onto the table plane of the rotated template x axis
    yaw = float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1]))
    return float(T_world_template[0, 3]), float(T_world_template[1, 3]), yaw


def _refine_planar(
    seg: np.ndarray,
    template: Template,
    pose: tuple[float, float, float],
    table_z: float,
    iterations: int,
    gate: float,
) -> tuple[float, float, float]:
    x, y, yaw = pose
    tree = template_tree(template)
    for _ in range(iterations):
        R = _rz(yaw)
        local = (seg - np.array([x, y, table_z])) @ R  # world -> template frame
        d, idx = tree.query(local, distance_upper_bound=gate)
        ok = np.isfinite(d)
        if ok.sum() < 10:
            break
        # solve for the planar motion taking the template points onto the segment points
        q = seg[ok, :2]
        p = template.points[idx[ok], :2]
        pc, qc = p.mean(axis=0), q.mean(axis=0)
        H = (p - pc).T @ (q - qc)
        yaw = float(np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1]))
        t = qc - _rz(yaw)[:2, :2] @ pc
        x, y = float(t[0]), float(t[1])
    return x, y, yaw


def refine_free(
    segment: np.ndarray,
    template: Template,
    T_world_template: pin.SE3,
    iterations: int = 15,
    gate: float = 0.004,
    damping: float = 1e-6,
) -> pin.SE3:
    """The template frame freed from the table: a 6-DoF point-to-plane refinement of a
    registered pose, for a block that may not rest flat (seated askew on the studs below).

    Each step pairs every segment point p (in the template frame at the current pose) with
    its nearest template point q (normal n) within ``gate`` (m) and solves the linearised
    problem min sum (n . (p + t + w x p - q))^2 + damping |(t, w)|^2 for the small motion
    (t, w) (w: rotation vector), which is applied to the segment as its inverse moves the
    template; the rotation centre is the template origin (on the table, below the block).
    Only the points the camera sees enter, so a side not seen leaves the motion along it to
    the damping.  Returns ``T_world_template`` refined (unchanged when fewer than 20 pairs are
    found).
    """
    tree = template_tree(template)
    seg = np.asarray(segment, dtype=float).reshape(-1, 3)
    T = pin.SE3(T_world_template)
    for _ in range(iterations):
        local = (seg - T.translation) @ T.rotation  # world -> template frame
        d, idx = tree.query(local, distance_upper_bound=gate)
        ok = np.isfinite(d)
        if ok.sum() < 20:
            break
        p, q, n = local[ok], template.points[idx[ok]], template.normals[idx[ok]]
        r = np.einsum("ij,ij->i", n, p - q)
        J = np.hstack([n, np.cross(p, n)])
        step = np.linalg.solve(J.T @ J + damping * np.eye(6), -J.T @ r)
        # the segment moves by (t, w) in the template frame: the template by its inverse
        T = T * pin.exp6(pin.Motion(step[:3], step[3:])).inverse()
        if np.linalg.norm(step[:3]) < 1e-5 and np.linalg.norm(step[3:]) < 1e-5:
            break
    return T


def _hypotheses(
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


def _score(
    seg: np.ndarray,
    seg_tree: cKDTree,
    template: Template,
    pose,
    table_z: float,
    camera_position: np.ndarray | None,
    inlier: float,
    view: SceneView | None = None,
    label: int = -1,
) -> tuple[float, float, float]:
    x, y, yaw = pose
    return score_pose(
        seg, seg_tree, template, pin.SE3(_rz(yaw), np.array([x, y, table_z])),
        camera_position, inlier, view, label,
    )  # fmt: skip


def score_pose(
    seg: np.ndarray,
    seg_tree: cKDTree,
    template: Template,
    T_world_template: pin.SE3,
    camera_position: np.ndarray | None,
    inlier: float,
    view: SceneView | None = None,
    label: int = -1,
) -> tuple[float, float, float]:
    """(fitness, coverage, rmse in m) of ``template`` at ``T_world_template`` against the
    world segment ``seg`` (N, 3; ``seg_tree`` its KD-tree), see :class:`RegistrationResult`:
    coverage counts only the template points the camera at ``camera_position`` can see
    (facing it, not behind the template's own surface nor, given ``view``, behind another
    object than segment ``label``)."""
    R = T_world_template.rotation
    origin = T_world_template.translation
    local = (seg - origin) @ R
    d, _ = template_tree(template).query(local, distance_upper_bound=4 * inlier)
    ok = d < inlier
    fitness = float(ok.mean()) if len(d) else 0.0
    rmse = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else np.inf
    pts_world = template.points @ R.T + origin
    if camera_position is not None:
        # the template points the camera can see: facing it, not behind the template's own
        # surface, not behind another object of the frame
        n_world = template.normals @ R.T
        facing = np.einsum("ij,ij->i", n_world, camera_position - pts_world) > 0
        pts_world = pts_world[facing]
        pts_world = pts_world[self_visible(pts_world, camera_position, template.spacing)]
        if view is not None:
            pts_world = pts_world[~view.occluded(pts_world, label)]
    if len(pts_world) == 0:
        return fitness, 0.0, rmse
    dt, _ = seg_tree.query(pts_world, distance_upper_bound=inlier)
    coverage = float(np.isfinite(dt).mean())
    return fitness, coverage, rmse


def _result(
    template: Template, pose, table_z: float, fitness: float, coverage: float, rmse: float, n: int
) -> RegistrationResult:
    x, y, yaw = pose
    yaw_rep = wrap_yaw(yaw, template.symmetry_yaw)
    T_world_template = pin.SE3(_rz(yaw_rep), np.array([x, y, table_z]))
    return RegistrationResult(
        class_name=template.class_name,
        face=template.face,
        T_world_block=T_world_template * template.T_template_block,
        x=x,
        y=y,
        yaw=yaw_rep,
        fitness=fitness,
        coverage=coverage,
        rmse_mm=1000.0 * rmse,
        score=fitness * coverage,
        n_points=n,
    )


def register(
    segment: np.ndarray,
    template: Template,
    hypotheses: list[tuple[float, float, float]],
    table_z: float,
    camera_position: np.ndarray | None = None,
    settings: RegistrationSettings | None = None,
    n_points: int | None = None,
    view: SceneView | None = None,
    label: int = -1,
) -> RegistrationResult:
    """Register a world segment (N, 3) (m) to ``template`` from each planar hypothesis
    (x, y, yaw) of the template frame on the table at ``table_z``; the best by score.

    camera_position: (3,) world position of the camera, for the coverage term (only the
    template points it can see count: facing it and not hidden by the template itself);
    None: all template points count (default: the view's camera).  view: the frame, so that
    template points behind other objects do not count either; label: the segment's label in
    ``view.labels``.
    """
    if camera_position is None and view is not None:
        camera_position = view.camera_position
    s = settings if settings is not None else RegistrationSettings()
    seg = np.asarray(segment, dtype=np.float64).reshape(-1, 3)
    if len(seg) == 0 or not hypotheses:
        raise ValueError("register: expected a non-empty segment and at least one hypothesis")
    src = _voxel_downsample(seg, s.source_voxel)
    seg_tree = cKDTree(seg)
    vmap = _voxel_map(template, s.voxel_size)
    reg = _registration(s.max_iterations, s.convergence)
    best = None
    for hyp in hypotheses:
        guess = np.linalg.inv(_T_world_template(*hyp, table_z))
        T_template_world = reg.align_points_to_map(src, vmap, guess, s.max_correspondence, s.kernel)
        pose = _planar(np.linalg.inv(T_template_world))
        pose = _refine_planar(
            src, template, pose, table_z, s.refine_iterations, 2.0 * s.inlier_distance
        )
        fit, cov, rmse = _score(
            seg,
            seg_tree,
            template,
            pose,
            table_z,
            camera_position,
            s.inlier_distance,
            view,
            label,
        )
        if best is None or fit * cov > best[0]:
            best = (fit * cov, pose, fit, cov, rmse)
    _, pose, fit, cov, rmse = best
    n = len(seg) if n_points is None else n_points
    return _result(template, pose, table_z, fit, cov, rmse, n)


def _plausible(
    template: Template,
    feat: SegmentFeatures,
    tol: float,
    overhang: float | None = None,
    short: float = _SHORTFALL_WEIGHT,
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


def _prior_term(prior: dict[str, float] | None, class_name: str, s: RegistrationSettings) -> float:
    """prior_weight ln(max(p, prior_min)) of a class under ``prior`` (0 without one)."""
    if prior is None:
        return 0.0
    return s.prior_weight * float(np.log(max(prior.get(class_name, 0.0), s.prior_min)))


def identify(
    segment: np.ndarray,
    table_z: float,
    candidates: list[Template] | None = None,
    camera_position: np.ndarray | None = None,
    settings: RegistrationSettings | None = None,
    view: SceneView | None = None,
    label: int = -1,
    prior: dict[str, float] | None = None,
) -> RegistrationResult | None:
    """Class, face and pose of a world segment (N, 3) resting on the table at ``table_z``.

    Candidates (default every class and face, less the faces that look like another,
    :func:`distinct_templates`) are pruned by robust footprint extent and height; each
    plausible one gets 1-4 yaw hypotheses (the best-fitting yaw of the footprint and its
    footprint symmetries, less the template's own symmetries), refined in the plane and
    scored, the ``screen_keep`` best after ``screen_iterations`` steps (stage 1); the
    ``max_candidates`` best are registered with kiss-icp (stage 2) and the best score wins.
    A best fit below ``partial_below_fitness`` is searched again as a possible partial view
    of a lying block (the camera sees a lying block's low end at a grazing angle; upright and
    upside down, its walls are vertical): the lying templates only, pruned with the lighter
    ``shortfall_weight``, the hypotheses also at the footprint's ends (:func:`_hypotheses`,
    ``partial_shift``); that result wins only if it scores ``partial_margin`` better.  A long
    block's end explains a short block's segment about as well as the short block does:
    over every template and by any margin, the search lets a long block explain a short one
    beside other blocks by a small margin (about 0.05 in score, where a true partial view
    wins by about 0.2), and reads weakly fitted tilted blocks as upright ones of another
    class; hence the lying templates only, and the margin.
    None when no candidate is plausible.  camera_position, view and label: as in
    :func:`register`.

    prior: a class distribution (the detector's second stage,
    :class:`~qpcastle.perception.classifier.BlockClassifier`), None: uniform.  Fits are ranked
    by score + ``prior_weight`` ln(max(p, ``prior_min``)) (a log-linear pool of the geometric
    evidence and the image's): a class the image rules out (p = 0.001) needs a score 0.35
    better than one it is sure of, while two classes the image cannot tell apart are ranked by
    geometry alone.  Classes below ``prior_prune`` are not tried when another is plausible.
    The returned score stays the geometric one.
    """
    if camera_position is None and view is not None:
        camera_position = view.camera_position
    s = settings if settings is not None else RegistrationSettings()
    seg = np.asarray(segment, dtype=np.float64).reshape(-1, 3)
    if len(seg) < 10:
        return None
    n_points = len(seg)
    seg = _voxel_downsample(seg, s.score_voxel)
    feat = segment_features(seg, table_z, camera_position, s)
    pool = candidates if candidates is not None else distinct_templates()
    # stage 1: every hypothesis of every plausible template, planar refinement only (cheap):
    # a few steps for all, then the rest of the steps for the ``screen_keep`` best
    seg_coarse = _voxel_downsample(seg, s.coarse_voxel)
    coarse_tree = cKDTree(seg_coarse)
    gate = 3.0 * s.inlier_distance
    inlier = max(s.inlier_distance, s.coarse_voxel)

    # the partial-view search re-screens the hypotheses the first search screened, and may
    # re-register its poses: each (template, pose, steps) is screened once, each pose
    # registered once
    screened: dict = {}
    registered: dict = {}

    def bonus(t: Template) -> float:
        return _prior_term(prior, t.class_name, s)

    def screen(t: Template, pose, iterations: int):
        key = (t, pose, iterations)
        if key not in screened:
            refined = _refine_planar(seg_coarse, t, pose, table_z, iterations, gate)
            fit, cov, _ = _score(
                seg_coarse,
                coarse_tree,
                t,
                refined,
                table_z,
                camera_position,
                inlier,
                view,
                label,
            )
            screened[key] = (fit * cov, t, refined)
        return screened[key]

    def search(short: float, partial_shift: float | None, among) -> RegistrationResult | None:
        plausible = [
            t
            for t in among
            if _plausible(t, feat, s.extent_tolerance, s.overhang_tolerance, short) is not None
        ]
        if prior is not None and s.prior_prune > 0:
            likely = [t for t in plausible if prior.get(t.class_name, 0.0) >= s.prior_prune]
            plausible = likely or plausible
        coarse = [
            screen(t, hyp, min(s.screen_iterations, s.refine_iterations))
            for t in plausible
            for hyp in _hypotheses(t, feat, partial_shift)
        ]
        coarse.sort(key=lambda e: -(e[0] + bonus(e[1])))
        rest = max(s.refine_iterations - s.screen_iterations, 0)
        coarse = [screen(t, pose, rest) for _, t, pose in coarse[: s.screen_keep]]
        coarse.sort(key=lambda e: -(e[0] + bonus(e[1])))
        # stage 2: kiss-icp from the best few
        best = None
        for _, t, pose in coarse[: s.max_candidates]:
            if (t, pose) not in registered:
                registered[t, pose] = register(
                    seg,
                    t,
                    [pose],
                    table_z,
                    camera_position,
                    s,
                    n_points=n_points,
                    view=view,
                    label=label,
                )
            r = registered[t, pose]
            if best is None or r.score + bonus(t) > best[0]:
                best = (r.score + bonus(t), r)
        return None if best is None else best[1]

    best = search(_SHORTFALL_WEIGHT, None, pool)
    lying = [t for t in pool if t.lying]
    if best is not None and best.fitness < s.partial_below_fitness and lying:
        # a weak fit: maybe a partial view of a longer lying block (see _hypotheses)
        again = search(s.shortfall_weight, s.partial_shift, lying)
        if again is not None:
            gain = again.score - best.score
            gain += _prior_term(prior, again.class_name, s) - _prior_term(prior, best.class_name, s)
            if gain > s.partial_margin:
                best = again
    return best
