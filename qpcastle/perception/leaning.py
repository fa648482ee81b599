"""Blocks in any orientation, such as one leaning on another: a 6-DoF registration.

:func:`qpcastle.perception.identification.identify` fits a block resting on a face (x, y and yaw
free).  A block leaning on another rests on an edge, tilted some tens of degrees from every
face, and no planar pose explains it.  Its box faces are still planes, and the planes the
camera sees give its axes:

1. the segment's largest plane (RANSAC, inliers within twice the depth noise at its range, at
   least 2.5 mm) gives one block axis
   n1; the largest plane among the rest whose normal is within ``_ORTHO_DEG`` of
   perpendicular to n1 gives a second, n2 (made exactly perpendicular), else n2 is tried
   every ``_SPIN_DEG`` about n1;
2. the block axes (x, y, z) are each of the 24 proper assignments of (+-n1, +-n2, +-n1 x n2);
   an assignment is kept when the segment's extent along each axis fits within the class's
   box (``extent_tolerance``);
3. the block is placed so that, along each axis, its box face toward the camera lies on the
   segment's extreme points on that side (the faces the camera sees are the ones toward it);
4. each pose is refined in 6 DoF (point to plane, :func:`refine_free`) and scored as the
   planar registration is (fitness x coverage of the visible template points, the other
   segments occluding); a pose whose surface sinks into the table by more than
   ``max_penetration`` is dropped (a block lying on another, in a heap, is one such block
   too: it may rest above the table).

The result names the nearest resting face when the block lies within ``face_tolerance_deg`` of
it, else the face ``leaning``.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from scipy.spatial import cKDTree

from ..model.blocks import BLOCK_CLASSES
from .nearest_field import nearest_field
from .pointcloud import voxel_downsample
from .registration import (
    RegistrationResult,
    RegistrationSettings,
    refine_free,
    score_pose,
)
from .templates import coarse as coarse_template
from .templates import solid_template
from .types import LEANING
from .visibility import SceneView

__all__ = ["LEANING", "identify_free", "box_planes"]


_ORTHO_DEG = 20.0  # a second plane's normal this close to perpendicular to the first
_SPIN_DEG = 15.0  # without a second plane: n2 tried this often about n1 (a box: over 90 deg)
_RANSAC_ITERATIONS = 150
_MIN_PLANE_POINTS = 25
_SCREEN_POINTS = 120  # segment points scoring the unrefined poses
_REFINE_KEEP = 4  # poses of each class refined on a coarse sample
_FULL_KEEP = 2  # of those, poses of each class refined and scored in full
_ROUGH_STEPS = 4  # refinement steps on the coarse sample
_FULL_STEPS = 12  # refinement steps in all


def _symmetric(class_name: str, A: pin.SE3, B: pin.SE3, tol: float = 0.01) -> bool:
    """Whether block poses ``A`` and ``B`` are one up to a yaw symmetry of the class (within
    ``tol`` m in position, about 5 degrees in rotation)."""
    if np.linalg.norm(A.translation - B.translation) > tol:
        return False
    M = A.rotation.T @ B.rotation
    for yaw in BLOCK_CLASSES[class_name].symmetry_yaw:
        c, s_ = math.cos(yaw), math.sin(yaw)
        S = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        if np.trace(S.T @ M) > 1.0 + 2.0 * math.cos(math.radians(5.0)):
            return True
    return False


def _lowest(t, T: pin.SE3) -> float:
    """The lowest world z (m) of template ``t``'s surface at block pose ``T`` (its bounding
    box would not do: the box corners above a block's body, beside its studs, are empty)."""
    return float((t.points @ T.rotation[2]).min() + T.translation[2])


def _plane(points: np.ndarray, inlier: float, rng: np.random.Generator):
    """(normal (3,), inlier mask) of the largest plane of ``points`` (RANSAC), or None."""
    n = len(points)
    if n < _MIN_PLANE_POINTS:
        return None
    # every hypothesis at once: the plane through three random points (a repeated point
    # gives no normal and no hypothesis), its inliers counted
    a, b, c = (points[rng.integers(0, n, _RANSAC_ITERATIONS)] for _ in range(3))
    normals = np.cross(b - a, c - a)
    norm = np.linalg.norm(normals, axis=1)
    good = norm > 1e-9
    if not good.any():
        return None
    normals = normals[good] / norm[good, None]
    offsets = np.einsum("ij,ij->i", normals, a[good])
    counts = (np.abs(points @ normals.T - offsets) < inlier).sum(axis=0)
    k = int(np.argmax(counts))
    if counts[k] < _MIN_PLANE_POINTS:
        return None
    mask = np.abs(points @ normals[k] - offsets[k]) < inlier
    # least-squares normal of the inliers
    q = points[mask] - points[mask].mean(axis=0)
    normal = np.linalg.svd(q, full_matrices=False)[2][-1]
    return normal, np.abs((points - points[mask].mean(axis=0)) @ normal) < inlier


def box_planes(points: np.ndarray, inlier: float, seed: int = 0) -> list[np.ndarray]:
    """Candidate block axis pairs (n1, n2) (each (3,), orthonormal) from the planes of a
    segment (N, 3, m): the largest plane's normal and the next largest near-perpendicular
    plane's, or n1 with n2 spun about it (see the module docstring)."""
    rng = np.random.default_rng(seed)
    first = _plane(points, inlier, rng)
    if first is None:
        return []
    n1, mask = first
    rest = points[~mask]
    second = None
    for _ in range(3):  # the largest remaining plane may be another face of n1's direction
        found = _plane(rest, inlier, rng)
        if found is None:
            break
        n2, m2 = found
        if abs(float(n1 @ n2)) < math.sin(math.radians(_ORTHO_DEG)):
            second = n2
            break
        rest = rest[~m2]
    if second is not None:
        n2 = second - (second @ n1) * n1
        return [np.stack([n1, n2 / np.linalg.norm(n2)])]
    # no second face seen: spin a perpendicular about n1
    u = np.cross(n1, [0.0, 0.0, 1.0] if abs(n1[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n1, u)
    out = []
    for k in range(int(round(90.0 / _SPIN_DEG))):
        a = math.radians(k * _SPIN_DEG)
        out.append(np.stack([n1, math.cos(a) * u + math.sin(a) * v]))
    return out


def _signed_permutations() -> np.ndarray:
    """(24, 3, 3) the proper rotations that permute and flip the axes (the cube's group)."""
    out = []
    for perm in ((0, 1, 2), (1, 2, 0), (2, 0, 1), (1, 0, 2), (0, 2, 1), (2, 1, 0)):
        for signs in np.ndindex(2, 2, 2):
            P = np.zeros((3, 3))
            for col, (row, sg) in enumerate(zip(perm, signs, strict=True)):
                P[row, col] = -1.0 if sg else 1.0
            if np.linalg.det(P) > 0:
                out.append(P)
    return np.array(out)


#: R = basis @ P: block axis k is basis direction j(k) with sign sign(k)
_PERMS = _signed_permutations()
_PERM_J = np.argmax(np.abs(_PERMS), axis=1)  # (24, 3): the basis direction of each block axis
_PERM_SIGN = np.take_along_axis(_PERMS, _PERM_J[:, None, :], axis=1)[:, 0, :]  # (24, 3)


def identify_free(
    segment: np.ndarray,
    table_z: float,
    camera_position: np.ndarray | None = None,
    settings: RegistrationSettings | None = None,
    view: SceneView | None = None,
    label: int = -1,
    classes: tuple[str, ...] | None = None,
    max_penetration: float = 0.004,
    face_tolerance_deg: float = 10.0,
) -> RegistrationResult | None:
    """Class, face and 6-DoF pose of a world segment (N, 3, m) of one block in any
    orientation, or None when no class fits (see the module docstring).  The result's x, y
    are the block origin's, yaw the heading of its x axis; camera_position, view and label
    as in :func:`qpcastle.perception.registration.register`."""
    if camera_position is None and view is not None:
        camera_position = view.camera_position
    s = settings if settings is not None else RegistrationSettings()
    seg = np.asarray(segment, dtype=float).reshape(-1, 3)
    if len(seg) < 2 * _MIN_PLANE_POINTS:
        return None
    n_points = len(seg)
    seg = voxel_downsample(seg, s.score_voxel)
    tree = cKDTree(seg)
    cam = np.asarray(camera_position, dtype=float) if camera_position is not None else None
    centre = seg.mean(axis=0)
    # the planes' inlier band: twice the depth noise at the segment's range, at least 2.5 mm
    r2 = float(np.sum((centre - cam) ** 2)) if cam is not None else 1.0
    plane_inlier = max(0.0025, 2.0 * s.depth_sigma_2 * r2)
    frames = box_planes(seg, plane_inlier)
    # stage 1: every kept (class, axes) placed by its extreme points, scored unrefined on a
    # coarse sample (fitness only, a wide inlier gate); stage 2: the best few of each class
    # refined and scored
    coarse = seg[:: max(1, len(seg) // _SCREEN_POINTS)]
    screened = []
    extents = []  # per frame: its basis (columns n1, n2, n1 x n2) and the 2-98 % extents
    for n1, n2 in frames:
        basis = np.stack([n1, n2, np.cross(n1, n2)], axis=1)
        proj = seg @ basis
        lo_hi = np.percentile(proj, [2, 98], axis=0)
        extents.append((basis, lo_hi[0], lo_hi[1]))
    for name in classes if classes is not None else tuple(BLOCK_CLASSES):
        t = solid_template(name)
        lo, hi = t.points.min(axis=0), t.points.max(axis=0)
        for basis, b_lo, b_hi in extents:
            # the segment's extent along each block axis of every rotation: a basis
            # direction's, signed (24, 3)
            p_lo = np.where(_PERM_SIGN > 0, b_lo[_PERM_J], -b_hi[_PERM_J])
            p_hi = np.where(_PERM_SIGN > 0, b_hi[_PERM_J], -b_lo[_PERM_J])
            fits = np.all(p_hi - p_lo <= (hi - lo) + s.extent_tolerance, axis=1)
            poses = []
            for i in np.flatnonzero(fits):
                R = basis @ _PERMS[i]
                toward = (cam - centre) @ R if cam is not None else np.ones(3)
                poses.append(pin.SE3(R, R @ np.where(toward > 0, p_hi[i] - hi, p_lo[i] - lo)))
            if not poses:
                continue
            # the coarse sample in each pose's block frame, all queried at once
            local = np.concatenate([(coarse - T0.translation) @ T0.rotation for T0 in poses])
            d, _ = nearest_field(t).query(local, distance_upper_bound=2.0 * s.inlier_distance)
            fit = np.isfinite(d).reshape(len(poses), len(coarse)).mean(axis=1)
            screened += [(float(f), name, T0) for f, T0 in zip(fit, poses, strict=True)]
    screened.sort(key=lambda e: -e[0])
    chosen: list = []
    for e in screened:  # the best few of each class (a look-alike must not crowd one out),
        # a rotation that is another's up to the class's symmetry once
        _, name, T0 = e
        same = [c for c in chosen if c[1] == name]
        if len(same) >= _REFINE_KEEP or any(_symmetric(name, c[2], T0) for c in same):
            continue
        chosen.append(e)
    # stage 2: the chosen poses refined a few steps on a coarse sample and scored there (the
    # coarse template's coverage); the best ``_FULL_KEEP`` of each class refined to the end
    # and scored in full
    gate = 2.0 * s.inlier_distance
    seg_coarse = voxel_downsample(seg, s.coarse_voxel)
    coarse_tree = cKDTree(seg_coarse)
    inlier = max(s.inlier_distance, s.coarse_voxel)
    rough = []
    for _, name, T0 in chosen:
        t = solid_template(name)
        T = refine_free(seg_coarse, t, T0, iterations=_ROUGH_STEPS, gate=gate)
        fit, cov, _ = score_pose(
            seg_coarse, coarse_tree, t, T, cam, inlier, view, label,
            coarse_template(t, s.coarse_voxel), nearest_field(t),
        )  # fmt: skip
        rough.append((fit * cov, name, T))
    rough.sort(key=lambda e: -e[0])
    kept: dict[str, int] = {}
    best = None
    for _, name, T0 in rough:
        if kept.get(name, 0) >= _FULL_KEEP:
            continue
        kept[name] = kept.get(name, 0) + 1
        t = solid_template(name)
        T = refine_free(seg, t, T0, iterations=_FULL_STEPS - _ROUGH_STEPS, gate=gate)
        if _lowest(t, T) < table_z - max_penetration:
            continue
        fit, cov, rmse = score_pose(seg, tree, t, T, cam, s.inlier_distance, view, label)
        if best is None or fit * cov > best[0]:
            best = (fit * cov, name, T, fit, cov, rmse)
    if best is None:
        return None
    score, name, T, fit, cov, rmse = best
    R = T.rotation
    face = BLOCK_CLASSES[name].face_of(R, face_tolerance_deg)
    return RegistrationResult(
        class_name=name,
        face=face.name if face is not None else LEANING,
        T_world_block=T,
        x=float(T.translation[0]),
        y=float(T.translation[1]),
        yaw=float(math.atan2(R[1, 0], R[0, 0])),
        fitness=fit,
        coverage=cov,
        rmse_mm=1000.0 * rmse,
        score=score,
        n_points=n_points,
    )
