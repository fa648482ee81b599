"""Per-class, per-resting-face template point clouds, generated from :mod:`qpcastle.model.blocks`.

Template frame: the block resting on the table in posture ``face`` with yaw 0; origin on the
table top (z = 0 is the table surface) below the block-frame origin, axes parallel to the
world's.  So ``T_template_block = (R_face, (0, 0, face.height))`` and a block seen at table
position (x, y) and yaw psi has ``T_world_block = T_world_template(x, y, psi) * T_template_block``
with ``T_world_template = (Rz(psi), (x, y, table_top_z))``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cache

import numpy as np
import pinocchio as pin

from ..model.block_mesh import render_mesh, sample_surface, surface_points
from ..model.blocks import BLOCK_CLASSES, BlockClass, get_block_class
from .pointcloud import voxel_indices

__all__ = [
    "Template",
    "all_templates",
    "coarse",
    "distinct_templates",
    "get_template",
    "solid_template",
]

#: The resting faces with the block's z axis vertical (its walls are vertical).
VERTICAL_FACES = ("upright", "upside_down")

#: Template points whose normal points more downward than this (n_z < -0.3) are dropped: the
#: camera above the table never sees them.
_MIN_NORMAL_Z = -0.3


@dataclass(frozen=True, eq=False)
class Template:
    """The surface a camera above the table can see of one class in one resting face.

    points: (P, 3) template-frame points (m), normals: (P, 3) outward unit normals.
    T_template_block: block frame in the template frame.
    footprint_centre: (2,) centre of the xy bounding box (m, template frame);
    footprint_size: (2,) its extents along template x and y (m); height: top of the block
    above the table (m).  symmetry_yaw: the class's yaw symmetries (rad, about the block z axis;
    they are template-z symmetries only for the upright and upside-down faces).  spacing: the
    point spacing (m).

    Upright, the camera sees only the outer surface; in any other face it may look into the
    open bottom, so the template holds every surface of the solid (the rim, the inside of the
    walls, the underside of the top plate, the dividers, the inside of the studs) and the
    scoring decides per view which of them are visible
    (:func:`qpcastle.perception.visibility.self_visible`).
    """

    class_name: str
    face: str
    points: np.ndarray
    normals: np.ndarray
    T_template_block: pin.SE3
    footprint_centre: np.ndarray
    footprint_size: np.ndarray
    height: float
    symmetry_yaw: tuple[float, ...]
    spacing: float = 0.002

    @property
    def lying(self) -> bool:
        """Whether the block rests on a side, an end or a tilted face (its z axis is not
        vertical)."""
        return self.face not in VERTICAL_FACES


def _template_symmetries(face: str, symmetry_yaw: tuple[float, ...]) -> tuple[float, ...]:
    # a yaw symmetry about the block z axis is a symmetry about the template z axis only when
    # the block z axis is vertical (upright / upside down)
    if face in VERTICAL_FACES:
        return tuple(symmetry_yaw)
    return (0.0,)


def _all_surface_points(
    block: BlockClass, spacing: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Points on every surface of the block's solid (m, block frame) and their outward
    normals: area-weighted samples of :func:`render_mesh` (fixed ``seed``), thinned to one
    per cube of edge ``spacing``."""
    vertices, faces = render_mesh(block)
    return sample_surface(vertices[faces], spacing, seed)


@cache
def get_template(class_name: str, face: str, spacing: float = 0.002) -> Template:
    """The template of ``class_name`` resting on ``face`` (built once and cached)."""
    block = get_block_class(class_name)
    rest = block.resting_face(face)
    if face == "upright":
        pts, nrm = surface_points(block, spacing, with_normals=True)
    else:
        pts, nrm = _all_surface_points(block, spacing)
    R = np.asarray(rest.R_face, dtype=float)
    p = pts @ R.T + np.array([0.0, 0.0, rest.height])
    n = nrm @ R.T
    # the support face and what touches the table: never seen
    keep = (n[:, 2] >= _MIN_NORMAL_Z) & ((p[:, 2] > 5e-4) | (n[:, 2] > 0.5))
    p, n = p[keep], n[keep]
    lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
    for a in (p, n):
        a.flags.writeable = False
    return Template(
        class_name=class_name,
        face=face,
        points=p,
        normals=n,
        T_template_block=pin.SE3(R, np.array([0.0, 0.0, rest.height])),
        footprint_centre=0.5 * (lo + hi),
        footprint_size=hi - lo,
        height=float(p[:, 2].max()),
        symmetry_yaw=_template_symmetries(face, block.symmetry_yaw),
        spacing=spacing,
    )


@cache
def solid_template(class_name: str, spacing: float = 0.002) -> Template:
    """Every surface of ``class_name``'s solid in the block frame (face ``free``,
    ``T_template_block`` the identity): the template of a block in any orientation, such as
    one leaning on another (:mod:`qpcastle.perception.leaning`).  Footprint and height are
    those of the block's bounding box in its own frame."""
    block = get_block_class(class_name)
    p, n = _all_surface_points(block, spacing)
    lo, hi = p.min(axis=0), p.max(axis=0)
    for a in (p, n):
        a.flags.writeable = False
    return Template(
        class_name=class_name,
        face="free",
        points=p,
        normals=n,
        T_template_block=pin.SE3.Identity(),
        footprint_centre=0.5 * (lo[:2] + hi[:2]),
        footprint_size=hi[:2] - lo[:2],
        height=float(hi[2]),
        symmetry_yaw=(0.0,),
        spacing=spacing,
    )


@cache
def coarse(template: Template, spacing: float) -> Template:
    """``template`` thinned to one point per cube of edge ``spacing`` (m) (the same surface,
    sampled more sparsely: the screening stage of a search scores many poses on it, the
    final scores are on the full template).  The template itself when ``spacing`` is not
    coarser than its own."""
    if spacing <= template.spacing:
        return template
    keep = voxel_indices(template.points, spacing)
    p, n = template.points[keep], template.normals[keep]
    for a in (p, n):
        a.flags.writeable = False
    return dataclasses.replace(template, points=p, normals=n, spacing=spacing)


def all_templates(
    classes: tuple[str, ...] | None = None, faces: tuple[str, ...] | None = None
) -> list[Template]:
    """Templates of every (class, resting face), optionally only of some classes or faces."""
    out = []
    for name in classes if classes is not None else tuple(BLOCK_CLASSES):
        for rest in BLOCK_CLASSES[name].resting_faces:
            if faces is None or rest.name in faces:
                out.append(get_template(name, rest.name))
    return out


def _equivalent(a: Template, b: Template) -> bool:
    """Whether two faces of one class look the same: a class symmetry S (a yaw about the
    block z axis) and a yaw about the world z axis take one resting rotation onto the other
    (so the two templates are the same points up to a rotation about the template z axis)."""
    if a.class_name != b.class_name:
        return False
    Ra, Rb = a.T_template_block.rotation, b.T_template_block.rotation
    if abs(a.T_template_block.translation[2] - b.T_template_block.translation[2]) > 1e-6:
        return False
    for yaw in BLOCK_CLASSES[a.class_name].symmetry_yaw:
        S = pin.rpy.rpyToMatrix(0.0, 0.0, yaw)
        M = Rb @ S @ Ra.T
        if M[2, 2] > 1.0 - 1e-9:
            return True
    return False


def distinct_templates(classes: tuple[str, ...] | None = None) -> list[Template]:
    """:func:`all_templates` without the faces that look the same as an earlier face of the
    class (e.g. ``side_x-`` of a class with a half-turn symmetry is ``side_x+`` turned by pi).
    A block resting on a dropped face is reported with the kept face's name and the pose that
    is the same up to the class's symmetry."""
    out: list[Template] = []
    for t in all_templates(classes):
        if not any(_equivalent(k, t) for k in out):
            out.append(t)
    return out
