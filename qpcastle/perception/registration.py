"""Pose of one observed segment in one template: kiss-icp registration into the template,
then a planar refinement and our own fitness score.

The block rests on the table, so only (x, y, yaw) of the template frame are free (see
:mod:`qpcastle.perception.templates`).  kiss-icp aligns the segment (source, world frame) to the
template's voxel map (target, template frame) in 6 DoF from a hypothesis; the result is then
projected onto the planar subspace and refined there by point-to-point steps solved in closed
form (2-D Kabsch on the xy of matched pairs: z is fixed, so the planar least-squares problem is
exactly the 2-D one).  Which templates to try and from where: :mod:`.footprint`; the class and
face of a segment over all of them: :mod:`.identification`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np
import pinocchio as pin
from kiss_icp.mapping import VoxelHashMap
from kiss_icp.registration import Registration
from pydantic import Field
from scipy.spatial import cKDTree

from ..model.config_io import StrictModel
from .pointcloud import voxel_downsample
from .templates import Template
from .visibility import SceneView, visible_surface

__all__ = [
    "RegistrationResult",
    "RegistrationSettings",
    "refine_free",
    "register",
    "score_pose",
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
    final_iterations: int = Field(
        4,
        ge=0,
        description="planar point-to-point steps after kiss-icp, at most (they stop when a "
        "step moves the pose less than 0.01 mm and 0.006 degrees; run to convergence, the "
        "point-to-point objective pulls a small square block seen from two sides 3 degrees off "
        "in yaw, while a noisy fillet block gains 2 mm: a point-to-plane step is the cure)",
    )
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
    register_margin: float = Field(
        0.15,
        ge=0,
        description="of those, only the ones screened within this of the best screened score",
    )
    screen_iterations: int = Field(1, ge=0, description="planar steps before the first cut")
    screen_keep: int = Field(8, ge=1, description="hypotheses kept after the first cut")
    depth_sigma_0: float = Field(
        0.0008, ge=0, description="the camera's depth noise: sigma = sigma_0 + sigma_2 r^2 (m)"
    )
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
    profile_weight: float = Field(
        0.2,
        ge=0,
        description="a registered fit's ranking value gains profile_weight (agreement - 1) "
        "from its top's profile (perception/profile.py; 0: not weighed)",
    )
    prior_prune: float = Field(
        0.0,
        ge=0,
        le=1,
        description="classes of a prior below this are not tried, unless no other is plausible",
    )


@dataclass(frozen=True)
class RegistrationResult:
    """A registered template.

    T_world_block: block pose (yaw wrapped modulo the class symmetry, see :func:`wrap_yaw`).
    x, y, yaw: template-frame pose on the table (m, rad).
    fitness: fraction of segment points within ``inlier_distance`` of the template;
    coverage: fraction of the template points the camera can see (facing it, not hidden by
    the template itself nor, given the frame, by other objects) within ``inlier_distance`` of
    the segment; rmse_mm: RMS distance of the inliers (mm); score = fitness * coverage.
    runner_up, class_margin: the best other class of a search over several classes and how
    much better this fit ranked (:func:`~qpcastle.perception.identification.identify`; None
    and inf when no other class was tried).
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
    runner_up: str | None = None
    class_margin: float = np.inf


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


#: The planar refinement stops when a step moves the pose less than this (m, rad).
_CONVERGED_M = 1e-5
_CONVERGED_RAD = 1e-4


def _refine_planar(
    seg: np.ndarray,
    template: Template,
    pose: tuple[float, float, float],
    table_z: float,
    iterations: int,
    gate: float,
) -> tuple[float, float, float]:
    """``pose`` (x, y, yaw of the template frame on the table at ``table_z``; m, rad) after at
    most ``iterations`` planar point-to-point steps: each pairs the segment points (N, 3,
    world) with their nearest template points within ``gate`` (m) and solves the 2-D Kabsch
    problem of their xy; it stops early when a step moves the pose less than
    ``_CONVERGED_M`` and ``_CONVERGED_RAD``, or when fewer than 10 pairs are found."""
    x, y, yaw = pose
    tree = template_tree(template)
    for _ in range(iterations):
        R = _rz(yaw)
        previous = yaw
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
        step = max(abs(float(t[0]) - x), abs(float(t[1]) - y))
        turn = abs(float(np.arctan2(np.sin(yaw - previous), np.cos(yaw - previous))))
        x, y = float(t[0]), float(t[1])
        if step < _CONVERGED_M and turn < _CONVERGED_RAD:
            break
    return x, y, yaw


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays (np.cross's generality costs more than the
    product itself on the few hundred rows of a segment)."""
    return np.stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ],
        axis=1,
    )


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
        J = np.hstack([n, _cross_rows(p, n)])
        step = np.linalg.solve(J.T @ J + damping * np.eye(6), -J.T @ r)
        # the segment moves by (t, w) in the template frame: the template by its inverse
        T = T * pin.exp6(pin.Motion(step[:3], step[3:])).inverse()
        if np.linalg.norm(step[:3]) < 1e-5 and np.linalg.norm(step[3:]) < 1e-5:
            break
    return T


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
    surface: Template | None = None,
    nearest=None,
) -> tuple[float, float, float]:
    x, y, yaw = pose
    return score_pose(
        seg, seg_tree, template, pin.SE3(_rz(yaw), np.array([x, y, table_z])),
        camera_position, inlier, view, label, surface, nearest,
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
    surface: Template | None = None,
    nearest=None,
) -> tuple[float, float, float]:
    """(fitness, coverage, rmse in m) of ``template`` at ``T_world_template`` against the
    world segment ``seg`` (N, 3; ``seg_tree`` its KD-tree), see :class:`RegistrationResult`:
    coverage counts only the template points the camera at ``camera_position`` can see
    (facing it, not behind the template's own surface nor, given ``view``, behind another
    object than segment ``label``).  surface: the template's points the coverage is counted
    on (default: the template's own; a coarser sample of it,
    :func:`~qpcastle.perception.templates.coarse`, for a cheaper screening score);
    nearest: what finds the template point nearest a segment point (default the template's
    KD-tree, :func:`template_tree`; its
    :func:`~qpcastle.perception.nearest_field.nearest_field`, for screening)."""
    R = T_world_template.rotation
    origin = T_world_template.translation
    local = (seg - origin) @ R
    tree = template_tree(template) if nearest is None else nearest
    d, _ = tree.query(local, distance_upper_bound=4 * inlier)
    ok = d < inlier
    fitness = float(ok.mean()) if len(d) else 0.0
    rmse = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else np.inf
    surface = template if surface is None else surface
    pts_world, _ = visible_surface(surface, T_world_template, camera_position, view, label)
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
    src = voxel_downsample(seg, s.source_voxel)
    seg_tree = cKDTree(seg)
    vmap = _voxel_map(template, s.voxel_size)
    reg = _registration(s.max_iterations, s.convergence)
    best = None
    for hyp in hypotheses:
        guess = np.linalg.inv(_T_world_template(*hyp, table_z))
        T_template_world = reg.align_points_to_map(src, vmap, guess, s.max_correspondence, s.kernel)
        pose = _planar(np.linalg.inv(T_template_world))
        pose = _refine_planar(
            src, template, pose, table_z, s.final_iterations, 2.0 * s.inlier_distance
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
