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
from .templates import Template, all_templates

__all__ = [
    "RegistrationResult",
    "RegistrationSettings",
    "SegmentFeatures",
    "identify",
    "register",
    "segment_features",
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
    coarse_voxel: float = Field(0.004, gt=0, description="segment downsampling, stage 1")
    score_voxel: float = Field(0.002, gt=0, description="segment downsampling for scoring")
    max_candidates: int = Field(3, ge=1, description="coarse poses refined by kiss-icp")


@dataclass(frozen=True)
class SegmentFeatures:
    """What pruning needs of a segment: footprint rectangle (cv2.minAreaRect of the xy),
    its centre (2,), sides (2,) along its axes u (angle ``angle``, rad) and v, and the height
    of the top above the table (98th percentile, m)."""

    centre: np.ndarray
    sides: np.ndarray
    angle: float
    height: float


@dataclass(frozen=True)
class RegistrationResult:
    """A registered template.

    T_world_block: block pose (yaw wrapped modulo the class symmetry, see :func:`wrap_yaw`).
    x, y, yaw: template-frame pose on the table (m, rad).
    fitness: fraction of segment points within ``inlier_distance`` of the template;
    coverage: fraction of the template's camera-facing points within ``inlier_distance`` of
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


def segment_features(segment: np.ndarray, table_z: float) -> SegmentFeatures:
    """Footprint and height of a world segment (N, 3) resting on the table at ``table_z``."""
    xy = np.ascontiguousarray(segment[:, :2], dtype=np.float32)
    (cx, cy), (w, h), angle_deg = cv2.minAreaRect(xy)
    return SegmentFeatures(
        centre=np.array([cx, cy], dtype=float),
        sides=np.array([w, h], dtype=float),
        angle=float(np.radians(angle_deg)),
        height=float(np.percentile(segment[:, 2], 98) - table_z),
    )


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
def _tree(template: Template) -> cKDTree:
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
    tree = _tree(template)
    for _ in range(iterations):
        R = _rz(yaw)
        local = (seg - np.array([x, y, table_z])) @ R  # world -> template frame
        d, idx = tree.query(local, distance_upper_bound=gate)
        ok = np.isfinite(d)
        if ok.sum() < 10:
            break
        # solve for the planar motion taking the template points onto the segment points
        q = seg[ok, :2] - 0.0
        p = template.points[idx[ok], :2]
        pc, qc = p.mean(axis=0), q.mean(axis=0)
        H = (p - pc).T @ (q - qc)
        yaw = float(np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1]))
        t = qc - _rz(yaw)[:2, :2] @ pc
        x, y = float(t[0]), float(t[1])
    return x, y, yaw


def _hypotheses(template: Template, feat: SegmentFeatures) -> list[tuple[float, float, float]]:
    dx, dy = template.footprint_size
    w, h = feat.sides
    u = feat.angle
    long_axis = u if w >= h else u + np.pi / 2
    if abs(dx - dy) < 0.008 or abs(w - h) < 0.008:
        yaws = [u + k * np.pi / 2 for k in range(4)]
    elif dx >= dy:
        yaws = [long_axis, long_axis + np.pi]
    else:
        yaws = [long_axis - np.pi / 2, long_axis + np.pi / 2]
    out = []
    for yaw in yaws:
        t = feat.centre - _rz(yaw)[:2, :2] @ template.footprint_centre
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
) -> tuple[float, float, float]:
    x, y, yaw = pose
    R = _rz(yaw)
    origin = np.array([x, y, table_z])
    local = (seg - origin) @ R
    d, _ = _tree(template).query(local, distance_upper_bound=4 * inlier)
    ok = d < inlier
    fitness = float(ok.mean()) if len(d) else 0.0
    rmse = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else np.inf
    pts_world = template.points @ R.T + origin
    if camera_position is not None:
        n_world = template.normals @ R.T
        facing = np.einsum("ij,ij->i", n_world, camera_position - pts_world) > 0
        pts_world = pts_world[facing]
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
) -> RegistrationResult:
    """Register a world segment (N, 3) (m) to ``template`` from each planar hypothesis
    (x, y, yaw) of the template frame on the table at ``table_z``; the best by score.

    camera_position: (3,) world position of the camera, for the coverage term (only the
    template points facing it count); None: all template points count.
    """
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
            seg, seg_tree, template, pose, table_z, camera_position, s.inlier_distance
        )
        if best is None or fit * cov > best[0]:
            best = (fit * cov, pose, fit, cov, rmse)
    _, pose, fit, cov, rmse = best
    n = len(seg) if n_points is None else n_points
    return _result(template, pose, table_z, fit, cov, rmse, n)


def _plausible(template: Template, feat: SegmentFeatures, tol: float) -> float | None:
    """Extent mismatch (m) of a template and a segment, None when beyond ``tol``."""
    dims = np.sort(template.footprint_size)
    sides = np.sort(feat.sides)
    # a partial view can only make the footprint smaller, noise slightly larger
    err_xy = np.maximum(sides - dims, 0.5 * (dims - sides))
    err_h = abs(feat.height - template.height)
    err = max(float(err_xy.max()), err_h)
    return err if err <= tol else None


def identify(
    segment: np.ndarray,
    table_z: float,
    candidates: list[Template] | None = None,
    camera_position: np.ndarray | None = None,
    settings: RegistrationSettings | None = None,
) -> RegistrationResult | None:
    """Class, face and pose of a world segment (N, 3) resting on the table at ``table_z``.

    Candidates (default every class and face) are pruned by footprint and height; each
    plausible one gets 2-4 yaw hypotheses from the footprint rectangle, refined in the plane
    and scored (stage 1); the ``max_candidates`` best are registered with kiss-icp (stage 2)
    and the best score wins.  None when no candidate is plausible.
    """
    s = settings if settings is not None else RegistrationSettings()
    seg = np.asarray(segment, dtype=np.float64).reshape(-1, 3)
    if len(seg) < 10:
        return None
    n_points = len(seg)
    seg = _voxel_downsample(seg, s.score_voxel)
    feat = segment_features(seg, table_z)
    pool = candidates if candidates is not None else all_templates()
    plausible = [t for t in pool if _plausible(t, feat, s.extent_tolerance) is not None]
    if not plausible:
        return None
    # stage 1: every hypothesis of every plausible template, planar refinement only (cheap)
    seg_coarse = _voxel_downsample(seg, s.coarse_voxel)
    coarse_tree = cKDTree(seg_coarse)
    coarse = []
    for t in plausible:
        for hyp in _hypotheses(t, feat):
            pose = _refine_planar(
                seg_coarse, t, hyp, table_z, s.refine_iterations, 3.0 * s.inlier_distance
            )
            fit, cov, _ = _score(
                seg_coarse,
                coarse_tree,
                t,
                pose,
                table_z,
                camera_position,
                max(s.inlier_distance, s.coarse_voxel),
            )
            coarse.append((fit * cov, t, pose))
    coarse.sort(key=lambda e: -e[0])
    # stage 2: kiss-icp from the best few
    best = None
    for _, t, pose in coarse[: s.max_candidates]:
        r = register(seg, t, [pose], table_z, camera_position, s, n_points=n_points)
        if best is None or r.score > best.score:
            best = r
    return best
