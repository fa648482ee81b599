"""A block's collision pieces (convex boxes, cylinders and hulls in the block frame, few and
hollow like the block) and the block added to an MjSpec with them and its render mesh."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from .block_mesh import _circle, render_mesh
from .blocks import (
    _ARC_TOL_COLLISION,
    _CORE_BOTTOM,
    _N_CIRCLE_COLLISION,
    _SHELL,
    _STUD_BEVEL,
    _STUD_COLLISION_GAP,
    _STUD_H,
    _STUD_R,
    _STUD_WALL,
    _WALL,
    COLLISION_GROUP,
    RENDER_GROUP,
    BlockClass,
    _sorted_unique,
)

__all__ = ["Piece", "add_block_to_spec", "collision_pieces"]


@dataclass(frozen=True)
class Piece:
    """A convex collision piece in the block frame (m).

    ``kind`` "box": ``size`` = half-sizes (3,); "cylinder": ``size`` = (radius, half-length, 0),
    axis along the piece z; "mesh": ``vertices`` (K, 3) in the piece frame, of which MuJoCo
    takes the convex hull (``size`` unused, zeros).  ``pos`` (3,) and ``quat`` (w, x, y, z) place
    the piece frame in the block frame.
    """

    kind: Literal["box", "cylinder", "mesh"]
    pos: np.ndarray
    quat: np.ndarray
    size: np.ndarray
    vertices: np.ndarray | None = None


_IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


def _box(x0, x1, y0, y1, z0, z1) -> Piece:
    lo, hi = np.array([x0, y0, z0]), np.array([x1, y1, z1])
    return Piece("box", 0.5 * (lo + hi), _IDENTITY_QUAT.copy(), 0.5 * (hi - lo))


def _hull_piece(points: np.ndarray) -> Piece:
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    return Piece("mesh", centre, _IDENTITY_QUAT.copy(), np.zeros(3), points - centre)


def _plate_pieces(block: BlockClass) -> list[Piece]:
    """Boxes of the flat top plate of a low (Z1) body, leaving square holes under the studs,
    through which the bevelled stud of a block below reaches into the hollow stud."""
    X, _, H = block.size
    y_lo, y_hi = block.profile.flat_range
    z0 = H - _SHELL
    a = _STUD_R - _STUD_WALL
    holes = [(cx - a, cx + a, cy - a, cy + a) for cx, cy in block.studs]
    xs = _sorted_unique([-X / 2, X / 2, *(v for h in holes for v in h[:2])])
    pieces = []
    for x0, x1 in zip(xs[:-1], xs[1:], strict=True):
        cuts = sorted((h[2], h[3]) for h in holes if h[0] < 0.5 * (x0 + x1) < h[1])
        y = y_lo
        for c0, c1 in [*cuts, (y_hi, y_hi)]:
            if c0 - y > 1e-9:
                pieces.append(_box(x0, x1, y, c0, z0, H))
            y = max(y, c1)
    return pieces


def _segments(ys: np.ndarray, zs: np.ndarray):
    """Consecutive point pairs ((y_k, z_k), (y_k+1, z_k+1)) of a polyline."""
    pts = np.column_stack([ys, zs])
    return zip(pts[:-1], pts[1:], strict=True)


def _chain_above(ys: np.ndarray, zs: np.ndarray, z_min: float) -> np.ndarray:
    """The part of the polyline (ys, zs) at or above z_min, with its crossing points (K, 2)."""
    out = []
    for (ya, za), (yb, zb) in _segments(ys, zs):
        if za >= z_min:
            out.append((ya, za))
        if (za - z_min) * (zb - z_min) < 0:
            out.append((ya + (yb - ya) * (z_min - za) / (zb - za), z_min))
    if zs[-1] >= z_min:
        out.append((ys[-1], zs[-1]))
    return np.array(out)


def _prism(x0: float, x1: float, yz: np.ndarray) -> Piece:
    """Convex mesh piece: the polygon yz (K, 2) in the (y, z) plane, extruded over [x0, x1]."""
    return _hull_piece(np.array([(x, y, z) for x in (x0, x1) for y, z in yz]))


def collision_pieces(block: BlockClass) -> list[Piece]:
    """Convex collision pieces of the block (block frame, m), hollow and open at the bottom.

    The hollow is kept only as tall as the studs of a block below reach into it (up to
    ``_CORE_BOTTOM`` = 20 mm); above it a Z2 body is one solid core (a box, or a convex prism
    under a shaped top) over the full footprint, so that a finger pad pressed hard against a
    side cannot push through a 1.2 mm wall into the hollow.  A Z1 body (18.5 mm) is hollow up
    to its 1.2 mm plate, which has square holes under the studs.  Below the core or plate:
    boxes for the walls of a plain block; for a shaped block, convex prisms for the side walls
    (their top follows the profile where it dips below the core) and one thin slab per chord
    of the shaped shell below the core.  The pieces of the body top cover the whole footprint
    and the walls stop under them, so that a block stacked slightly off-centre meets a single
    top face (overlapping pieces there give MuJoCo sideways contact normals).  One convex mesh
    per stud: the tube's outline with its 45-degree bevel, from 1.2 mm above the body top, so
    that the stud tip of a Z1 block below fits under it.  Dividers are left out (no stud
    reaches them).
    """
    X, Y, H = block.size
    prof = block.profile
    ys = prof.samples(_ARC_TOL_COLLISION)
    zs = prof.z(ys)
    has_core = H >= _CORE_BOTTOM + _SHELL
    if has_core:
        z_wall = _CORE_BOTTOM
        if prof.shapes:
            top = _chain_above(ys, zs, z_wall)
            core = np.vstack([top, [(top[-1, 0], z_wall), (top[0, 0], z_wall)]])
            pieces = [_prism(-X / 2, X / 2, core)]
        else:
            pieces = [_box(-X / 2, X / 2, -Y / 2, Y / 2, z_wall, H)]
    else:
        z_wall = H - _SHELL
        pieces = _plate_pieces(block)
    wall = np.vstack(
        [[(-Y / 2, 0.0)], np.column_stack([ys, np.minimum(zs, z_wall)]), [(Y / 2, 0.0)]]
    )
    for sx in (-1, 1):
        x0, x1 = sorted((sx * (X / 2 - _WALL), sx * X / 2))
        pieces.append(
            _prism(x0, x1, wall) if prof.shapes else _box(x0, x1, -Y / 2, Y / 2, 0, z_wall)
        )
    for sy in (-1, 1):
        y0, y1 = sorted((sy * (Y / 2 - _WALL), sy * Y / 2))
        z_end = min(float(prof.z(sy * Y / 2)), z_wall)
        pieces.append(_box(-X / 2 + _WALL, X / 2 - _WALL, y0, y1, 0.0, z_end))
    for s in prof.shapes:
        inside = (ys - s.y_flat) * s.side >= -1e-12
        for (ya, za), (yb, zb) in _segments(ys[inside], zs[inside]):
            tangent = np.array([yb - ya, zb - za]) / math.hypot(yb - ya, zb - za)
            normal = np.array([-tangent[1], tangent[0]])  # up and out of the body
            yz = np.array([[ya, za], [yb, zb]])
            yz = np.vstack([yz, yz - _SHELL * normal])
            if has_core and yz[:, 1].min() >= _CORE_BOTTOM:
                continue  # inside the core
            pieces.append(_prism(-X / 2, X / 2, yz))
    n = _N_CIRCLE_COLLISION
    outline = [
        (_STUD_R, _STUD_COLLISION_GAP),
        (_STUD_R, _STUD_H - _STUD_BEVEL),
        (_STUD_R - _STUD_BEVEL, _STUD_H),
    ]
    for cx, cy in block.studs:
        pts = np.vstack([np.column_stack([_circle(0, 0, r, n), np.full(n, z)]) for r, z in outline])
        pieces.append(Piece("mesh", np.array([cx, cy, H]), _IDENTITY_QUAT.copy(), np.zeros(3), pts))
    return pieces


def add_block_to_spec(
    spec: mujoco.MjSpec,
    body: mujoco.MjsBody,
    block: BlockClass,
    name_prefix: str,
    rgba=(0.8, 0.2, 0.2, 1.0),
    friction=(1.0, 0.005, 0.0001),
    condim: int = 4,
    solref=(0.005, 1.0),
    solimp=None,
) -> list[mujoco.MjsGeom]:
    """Add a block's geoms and inertia to ``body`` of ``spec``; the body frame is the block frame.

    - collision geoms ``<prefix>collision<k>`` (group :data:`COLLISION_GROUP`, drawn only when
      that group is enabled) from :func:`collision_pieces`, with ``friction`` (sliding,
      torsional, rolling), ``condim`` (4: torsional friction on, which keeps a block from
      spinning in a grasp or on the table), ``solref`` and ``solimp`` (None: MuJoCo's
      default).  The default solref (time constant 5 ms, critically damped) is stiffer than
      MuJoCo's 20 ms: with 20 ms a 15 g block dropped 3 mm onto another sinks more than the
      1.2 mm wall thickness into it, the wall-top contact turns sideways and the block ends
      up tilted and low; with 5 ms (keep it >= 2 timesteps) stacks settle at the body height
      even 3 mm off-centre (the stud bevel guides them in);
    - one render geom ``<prefix>visual``: the :func:`render_mesh` (group :data:`RENDER_GROUP`,
      contype = conaffinity = 0, colour ``rgba``);
    - the body's inertia is set explicitly from the solid (mass = ABS density x volume, centre
      of mass, full inertia tensor): geom masses and densities play no part.

    Mesh assets ``qpcastle_<class>_render`` and ``qpcastle_<class>_hull<k>`` are added to the
    spec once and shared by all blocks of a class.  Add a joint (e.g. ``body.add_freejoint()``)
    yourself.

    Returns:
        The geoms added, collision geoms first, the render geom last.
    """
    prefix = f"qpcastle_{block.name}"
    geoms = []
    for k, piece in enumerate(collision_pieces(block)):
        kwargs = {}
        if piece.kind == "mesh":
            mesh_name = f"{prefix}_hull{k}"
            if spec.mesh(mesh_name) is None:
                spec.add_mesh(name=mesh_name, uservert=piece.vertices.ravel().tolist())
            kwargs = dict(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name)
        elif piece.kind == "box":
            kwargs = dict(type=mujoco.mjtGeom.mjGEOM_BOX, size=piece.size.tolist())
        else:
            kwargs = dict(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=piece.size.tolist())
        if solref is not None:
            kwargs["solref"] = list(solref)
        if solimp is not None:
            kwargs["solimp"] = list(solimp)
        geoms.append(
            body.add_geom(
                name=f"{name_prefix}collision{k}",
                pos=piece.pos.tolist(),
                quat=piece.quat.tolist(),
                group=COLLISION_GROUP,
                friction=list(friction),
                condim=condim,
                rgba=[0.5, 0.5, 0.5, 0.5],
                **kwargs,
            )
        )
    render_name = f"{prefix}_render"
    if spec.mesh(render_name) is None:
        vertices, faces = render_mesh(block)
        spec.add_mesh(
            name=render_name, uservert=vertices.ravel().tolist(), userface=faces.ravel().tolist()
        )
    geoms.append(
        body.add_geom(
            name=f"{name_prefix}visual",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=render_name,
            group=RENDER_GROUP,
            contype=0,
            conaffinity=0,
            rgba=list(rgba),
        )
    )
    inertia = block.inertia
    body.explicitinertial = True
    body.mass = block.mass
    body.ipos = block.com.tolist()
    body.fullinertia = [inertia[i, j] for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))]
    return geoms
