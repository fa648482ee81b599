"""Block geometry generated in code from a :class:`~qpcastle.model.blocks.BlockClass`: the render
mesh (closed, consistently oriented triangles of the hollow solid; its volume and bounding box
match the reference meshes within about 1 %), mass properties, and points sampled on the outer
visible surface (registration templates).  Frames and units as in :mod:`qpcastle.model.blocks`.
"""

from __future__ import annotations

import math

import numpy as np

from .blocks import (
    _N_CIRCLE,
    _SHELL,
    _STUD_BEVEL,
    _STUD_H,
    _STUD_R,
    _STUD_WALL,
    _TAG_BOTTOM,
    _TAG_INNER,
    _TAG_OUTER,
    BlockClass,
    _cavities,
    _sorted_unique,
    _stud_top_rect,
    _top_cells_x,
)

__all__ = ["mass_properties", "render_mesh", "sample_surface", "surface_points"]

# ----------------------------------------------------------------------------------------------
# Render mesh


def _circle(cx: float, cy: float, r: float, n: int) -> np.ndarray:
    t = 2 * np.pi * np.arange(n) / n
    return np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], axis=1)


def _ccw_area(tris: np.ndarray) -> np.ndarray:
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    return 0.5 * (
        (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    )


def _strip(bottom: np.ndarray, top: np.ndarray) -> np.ndarray:
    """Triangles (T,3,2), counter-clockwise, of the region between two chains that both run
    from the smallest u to the largest: ``bottom`` below ``top`` (u, v) = columns 0, 1."""
    tris = []
    i = j = 0
    while i < len(bottom) - 1 or j < len(top) - 1:
        advance_bottom = j == len(top) - 1 or (
            i < len(bottom) - 1 and bottom[i + 1, 0] <= top[j + 1, 0]
        )
        if advance_bottom:
            tris.append((bottom[i], bottom[i + 1], top[j]))
            i += 1
        else:
            tris.append((bottom[i], top[j + 1], top[j]))
            j += 1
    return np.array(tris)


def _quads(us: np.ndarray, vs: np.ndarray, skip: set[tuple[int, int]] = frozenset()) -> np.ndarray:
    """Two counter-clockwise triangles per grid cell (i, j) of the breaks us x vs."""
    tris = []
    for i in range(len(us) - 1):
        for j in range(len(vs) - 1):
            if (i, j) in skip:
                continue
            p00, p10 = (us[i], vs[j]), (us[i + 1], vs[j])
            p11, p01 = (us[i + 1], vs[j + 1]), (us[i], vs[j + 1])
            tris.append((p00, p10, p11))
            tris.append((p00, p11, p01))
    return np.array(tris, dtype=float).reshape(-1, 3, 2)


def _ring(rect: tuple[float, float, float, float], centre, r: float, n: int) -> np.ndarray:
    """Counter-clockwise triangles (T,3,2) of a rectangle (x0, x1, y0, y1) minus the polygon
    ``_circle(centre, r, n)``: each circle segment is fanned to its nearest corner."""
    x0, x1, y0, y1 = rect
    corners = np.array([(x1, y1), (x0, y1), (x0, y0), (x1, y0)])  # counter-clockwise
    pts = _circle(centre[0], centre[1], r, n)
    mids = 0.5 * (pts + np.roll(pts, -1, axis=0))
    owner = np.argmin(np.linalg.norm(mids[:, None, :] - corners[None], axis=2), axis=1)
    tris = [(pts[(k + 1) % n], pts[k], corners[owner[k]]) for k in range(n)]
    for k in range(n):  # where the owner changes, close the gap to the next corner
        a, b = owner[k - 1], owner[k]
        if a != b:
            if (a + 1) % 4 != b:
                raise RuntimeError("ring triangulation: corners not visited in order")
            tris.append((corners[a], corners[b], pts[k]))
    return np.array(tris)


class _MeshBuilder:
    """Collects triangles (3D, outward) with a tag each."""

    def __init__(self) -> None:
        self.tris: list[np.ndarray] = []
        self.tags: list[np.ndarray] = []

    def add(self, tris2d: np.ndarray, lift, outward: np.ndarray, tag: int) -> None:
        """Add counter-clockwise 2D triangles lifted to 3D by ``lift`` ((T,3,2) -> (T,3,3)),
        flipped as a whole if their normals point against ``outward``."""
        if len(tris2d) == 0:
            return
        if np.any(_ccw_area(tris2d) <= 1e-14):
            raise RuntimeError("degenerate or inverted triangle in a planar face")
        tris = lift(tris2d)
        n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        if np.sum(n @ outward) < 0:
            tris = tris[:, ::-1]
        self.tris.append(tris)
        self.tags.append(np.full(len(tris), tag))

    def add_radial(self, tris: np.ndarray, axis_xy, sign: float, tag: int) -> None:
        """Add 3D triangles of a surface of revolution, oriented along +-(radial + axial)."""
        c = tris.mean(axis=1)
        ref = np.zeros_like(c)
        ref[:, :2] = c[:, :2] - axis_xy
        n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        flip = np.einsum("ij,ij->i", n, ref) * sign < 0
        tris = np.where(flip[:, None, None], tris[:, ::-1], tris)
        self.tris.append(tris)
        self.tags.append(np.full(len(tris), tag))

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tris = np.concatenate(self.tris)
        keys = np.round(tris.reshape(-1, 3) * 1e9).astype(np.int64)
        unique, inverse = np.unique(keys, axis=0, return_inverse=True)
        vertices = unique.astype(float) * 1e-9
        faces = inverse.reshape(-1, 3)
        return vertices, faces, np.concatenate(self.tags)


def _lift_xy(z):
    """(x, y) -> (x, y, z(y)) with z a constant or a callable of y."""

    def lift(t):
        zz = z(t[..., 1]) if callable(z) else np.full(t.shape[:-1], z)
        return np.concatenate([t, zz[..., None]], axis=-1)

    return lift


def _lift_x(x: float):
    """(y, z) -> (x, y, z)."""
    return lambda t: np.stack([np.full(t.shape[:-1], x), t[..., 0], t[..., 1]], axis=-1)


def _lift_y(y: float):
    """(x, z) -> (x, y, z)."""
    return lambda t: np.stack([t[..., 0], np.full(t.shape[:-1], y), t[..., 1]], axis=-1)


def _revolve(cx, cy, loops: list[tuple[float, float]], n: int) -> np.ndarray:
    """Triangles between consecutive circles (radius, z) about the vertical axis (cx, cy)."""
    rings = [np.column_stack([_circle(cx, cy, r, n), np.full(n, z)]) for r, z in loops]
    tris = []
    for a, b in zip(rings[:-1], rings[1:], strict=True):
        a1, b1 = np.roll(a, -1, axis=0), np.roll(b, -1, axis=0)
        tris.append(np.stack([a, a1, b1], axis=1))
        tris.append(np.stack([a, b1, b], axis=1))
    return np.concatenate(tris)


def _disk(cx: float, cy: float, r: float, n: int) -> np.ndarray:
    """Counter-clockwise 2D triangles (T,3,2) fanning the polygon ``_circle`` from its centre."""
    pts = _circle(cx, cy, r, n)
    centre = np.broadcast_to(np.array([cx, cy]), pts.shape)
    return np.stack([centre, pts, np.roll(pts, -1, axis=0)], axis=1)


def _build_render_mesh(block: BlockClass) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    X, Y, H = block.size
    prof = block.profile
    ez = np.array([0.0, 0.0, 1.0])
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.array([0.0, 1.0, 0.0])
    n = _N_CIRCLE
    r_in = _STUD_R - _STUD_WALL
    mb = _MeshBuilder()

    # Body top z = f(y): a grid whose stud cells are rectangles around a hole of the stud.
    rects = [_stud_top_rect(block, s) for s in block.studs]
    xt = _sorted_unique([v for a, b in _top_cells_x(block) for v in (a, b)])
    yt = _sorted_unique([*prof.samples(), *(v for r in rects for v in r[2:])])
    stud_cells = {}
    for k, (x0, x1, y0, y1) in enumerate(rects):
        i, j = int(np.searchsorted(xt, x0 - 1e-12)), int(np.searchsorted(yt, y0 - 1e-12))
        if not (np.isclose(xt[i + 1], x1) and np.isclose(yt[j + 1], y1)):
            raise RuntimeError(f"{block.name}: stud rectangle is not one cell of the top grid")
        stud_cells[(i, j)] = k
    mb.add(_quads(xt, yt, set(stud_cells)), _lift_xy(prof.z), ez, _TAG_OUTER)
    for k in stud_cells.values():
        mb.add(_ring(rects[k], block.studs[k], _STUD_R, n), _lift_xy(H), ez, _TAG_OUTER)

    # Bottom: the footprint minus the hollow cells.
    cav = _cavities(block)
    xb = _sorted_unique([-X / 2, X / 2, *(v for c in cav for v in c[:2])])
    yb = _sorted_unique([-Y / 2, Y / 2, *(v for c in cav for v in c[2:])])
    holes = {
        (int(np.searchsorted(xb, c[0] - 1e-12)), int(np.searchsorted(yb, c[2] - 1e-12)))
        for c in cav
    }
    mb.add(_quads(xb, yb, holes), _lift_xy(0.0), -ez, _TAG_BOTTOM)

    # Outer sides x = +-X/2 (profile on top) and ends y = +-Y/2.
    zt = prof.z(yt)
    for sx in (-1, 1):
        bottom = np.column_stack([yb, np.zeros_like(yb)])
        mb.add(_strip(bottom, np.column_stack([yt, zt])), _lift_x(sx * X / 2), sx * ex, _TAG_OUTER)
    for sy in (-1, 1):
        z_end = float(prof.z(sy * Y / 2))
        bottom = np.column_stack([xb, np.zeros_like(xb)])
        top = np.column_stack([xt, np.full_like(xt, z_end)])
        mb.add(_strip(bottom, top), _lift_y(sy * Y / 2), sy * ey, _TAG_OUTER)

    # Hollow cells: ceiling g(y) (with the hole under a stud) and four walls.
    inner_lo, inner_hi = prof.inner_flat_range
    for xa, xb_, ya, yb_ in cav:
        studs = [s for s in block.studs if xa < s[0] < xb_ and ya < s[1] < yb_]
        ys = list(prof.inner_samples(ya, yb_))
        if studs:  # at most one stud per cell: the hole is one cell of the ceiling grid
            hole = (xa, xb_, max(ya, inner_lo), min(yb_, inner_hi))
            ys += [hole[2], hole[3]]
        yc = _sorted_unique(ys)
        xc = np.array([xa, xb_])
        skip = set()
        if studs:
            (cx, cy), j = studs[0], int(np.searchsorted(yc, hole[2] - 1e-12))
            if len(studs) > 1 or not np.isclose(yc[j + 1], hole[3]):
                raise RuntimeError(f"{block.name}: ceiling hole is not one cell")
            if min(cx - xa, xb_ - cx, cy - hole[2], hole[3] - cy) <= r_in:
                raise RuntimeError(f"{block.name}: stud hole does not fit in its cell")
            skip = {(0, j)}
            mb.add(_ring(hole, (cx, cy), r_in, n), _lift_xy(H - _SHELL), -ez, _TAG_INNER)
        mb.add(_quads(xc, yc, skip), _lift_xy(prof.inner_z), -ez, _TAG_INNER)
        zc = prof.inner_z(yc)
        bottom = np.array([[ya, 0.0], [yb_, 0.0]])
        for x, out in ((xa, ex), (xb_, -ex)):
            mb.add(_strip(bottom, np.column_stack([yc, zc])), _lift_x(x), out, _TAG_INNER)
        for y, out in ((ya, ey), (yb_, -ey)):
            z = float(prof.inner_z(y))
            quad = np.array([[[xa, 0.0], [xb_, 0.0], [xb_, z]], [[xa, 0.0], [xb_, z], [xa, z]]])
            mb.add(quad, _lift_y(y), out, _TAG_INNER)

    # Studs: outer tube, 45-degree bevel, flat top; inside the same, 1.2 mm in along the normal.
    z_bevel = H + _STUD_H - _STUD_BEVEL
    z_top = H + _STUD_H
    r_top = _STUD_R - _STUD_BEVEL
    z_cap = z_top - _STUD_WALL
    z_in_bevel = z_bevel - _STUD_WALL * (math.sqrt(2) - 1)
    r_cap = r_in - (z_cap - z_in_bevel)
    for cx, cy in block.studs:
        axis = np.array([cx, cy])
        outer = _revolve(cx, cy, [(_STUD_R, H), (_STUD_R, z_bevel), (r_top, z_top)], n)
        mb.add_radial(outer, axis, +1.0, _TAG_OUTER)
        mb.add(_disk(cx, cy, r_top, n), _lift_xy(z_top), ez, _TAG_OUTER)
        inner = _revolve(cx, cy, [(r_in, H - _SHELL), (r_in, z_in_bevel), (r_cap, z_cap)], n)
        mb.add_radial(inner, axis, -1.0, _TAG_INNER)
        mb.add(_disk(cx, cy, r_cap, n), _lift_xy(z_cap), -ez, _TAG_INNER)

    return mb.finish()


def render_mesh(block: BlockClass) -> tuple[np.ndarray, np.ndarray]:
    """Closed triangle mesh of the block's solid (hollow body, plate, dividers, hollow studs).

    Returns:
        vertices (V, 3) in m, block frame, and faces (F, 3) int indices, counter-clockwise seen
        from outside (outward normals).  Every edge is shared by exactly two faces.  The
        arrays are read-only (cached).
    """
    vertices, faces, _ = block._mesh
    return vertices, faces


def mass_properties(
    vertices: np.ndarray, faces: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume (m^3), centroid (3,) and inertia tensor (3x3, about the centroid, for unit
    density) of the solid bounded by a closed, outward-oriented triangle mesh (Eberly's
    polyhedral mass properties: divergence theorem on each triangle)."""
    t = vertices[faces]
    v0, v1, v2 = t[:, 0], t[:, 1], t[:, 2]
    d = np.cross(v1 - v0, v2 - v0)
    w0, w1, w2 = v0.T, v1.T, v2.T  # (3, F): rows x, y, z
    temp0 = w0 + w1
    f1 = temp0 + w2
    temp1 = w0 * w0
    temp2 = temp1 + w1 * temp0
    f2 = temp2 + w2 * f1
    f3 = w0 * temp1 + w1 * temp2 + w2 * f2
    g0 = f2 + w0 * (f1 + w0)
    g1 = f2 + w1 * (f1 + w1)
    g2 = f2 + w2 * (f1 + w2)
    dx, dy, dz = d.T
    volume = np.sum(dx * f1[0]) / 6.0
    first = np.array([np.sum(dx * f2[0]), np.sum(dy * f2[1]), np.sum(dz * f2[2])]) / 24.0
    second = np.array([np.sum(dx * f3[0]), np.sum(dy * f3[1]), np.sum(dz * f3[2])]) / 60.0
    xy = np.sum(dx * (w0[1] * g0[0] + w1[1] * g1[0] + w2[1] * g2[0])) / 120.0
    yz = np.sum(dy * (w0[2] * g0[1] + w1[2] * g1[1] + w2[2] * g2[1])) / 120.0
    zx = np.sum(dz * (w0[0] * g0[2] + w1[0] * g1[2] + w2[0] * g2[2])) / 120.0
    c = first / volume
    xx, yy, zz = second - volume * c**2  # second moments about the centroid
    xy -= volume * c[0] * c[1]
    yz -= volume * c[1] * c[2]
    zx -= volume * c[2] * c[0]
    inertia = np.array([[yy + zz, -xy, -zx], [-xy, zz + xx, -yz], [-zx, -yz, xx + yy]])
    return float(volume), c, inertia


def sample_surface(
    tris: np.ndarray, spacing: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Points on the triangles ``tris`` (T, 3, 3) (m) about ``spacing`` apart and their unit
    normals (right-handed vertex order): dense area-weighted samples (fixed ``seed``; 8 per
    spacing² of area) thinned to one per cube of edge ``spacing``, the sample nearest the
    cube's centre.  Degenerate (zero-area) triangles are skipped."""
    cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    areas = 0.5 * np.linalg.norm(cross, axis=1)
    ok = areas > 0
    tris, cross, areas = tris[ok], cross[ok], areas[ok]
    normals = cross / (2 * areas[:, None])
    rng = np.random.default_rng(seed)
    count = max(1, math.ceil(8 * areas.sum() / spacing**2))
    idx = rng.choice(len(tris), size=count, p=areas / areas.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    t = tris[idx]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    cell = np.floor(pts / spacing).astype(np.int64)
    dist = np.linalg.norm(pts - (cell + 0.5) * spacing, axis=1)
    order = np.lexsort((dist, cell[:, 2], cell[:, 1], cell[:, 0]))
    c_sorted = cell[order]
    first = np.concatenate([[True], np.any(np.diff(c_sorted, axis=0) != 0, axis=1)])
    chosen = order[first]
    return pts[chosen], normals[idx[chosen]]


def surface_points(
    block: BlockClass,
    spacing: float,
    *,
    include_bottom: bool = False,
    with_normals: bool = False,
    seed: int = 0,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Points on the outer visible surface of the block (m, block frame): body top and shaped
    surfaces, outer sides and ends, stud tubes, bevels and tops; not the hidden inside.

    Dense area-weighted samples (fixed ``seed``) thinned to one point per cube of edge
    ``spacing`` (the sample nearest the cube's centre), so neighbours lie about ``spacing``
    apart.

    Args:
        spacing: point spacing (m), > 0.
        include_bottom: also the rim of the open bottom (z = 0), seen when the block lies on
            a side or upside down.
        with_normals: also return the outward unit normals (P, 3).

    Returns:
        (P, 3) points, or (points, normals) with ``with_normals``.
    """
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing: expected a positive length (m), got {spacing}")
    vertices, faces, tags = block._mesh
    keep = (tags == _TAG_OUTER) | ((tags == _TAG_BOTTOM) & include_bottom)
    pts, normals = sample_surface(vertices[faces[keep]], spacing, seed)
    return (pts, normals) if with_normals else pts
