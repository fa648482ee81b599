"""Clearance of the gripper, and of the block it holds, from the blocks the supervisor knows of.

A transfer may fly lower than its default Bézier lift where nothing it knows of is in the way
(:meth:`qpcastle.supervisor.motion.Motion.transfer`).  What is in the way is described here in
the simplest terms that are still tight around a block:

- an :class:`Obstacle` is a block seen by the camera or placed by the supervisor, as a box
  standing on the table: its footprint is a rectangle in a frame turned by the block's yaw
  (the bounding rectangle of its corners), up to the height of its highest corner;
- :class:`Carried` is a cloud of points in the tcp frame (z the approach axis, x the closing
  axis): the pads and fingers at the gripper's opening, the housing (0.13 x 0.06 m, 0.06 to
  0.15 m behind the tcp) and, when holding one, a 3 x 3 x 3 grid over the held block's box.

A pose of the tcp clears an obstacle when no point of :class:`Carried` lies over the obstacle's
footprint grown by ``margin`` lower than ``gap`` above its top.  Lengths in m, world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES

__all__ = ["Carried", "Obstacle", "clears", "polygons_overlap", "shared_volume"]


def polygons_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex polygons (K, 2) overlap (separating axis test; touching is not
    overlapping)."""
    for poly in (a, b):
        for i in range(len(poly)):
            e = poly[(i + 1) % len(poly)] - poly[i]
            n = np.array([-e[1], e[0]])
            pa, pb = a @ n, b @ n
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                return False
    return True


#: The gripper's dimensions in the tcp frame (m; z the approach axis, the tcp between the
#: pads' centres): pads ``PAD_THICKNESS`` thick outside the opening and ``PAD_WIDTH`` wide, their
#: tips ``PAD_TIP`` past the tcp; the finger bars reach ``FINGER_TOP`` behind the tcp into the
#: housing, the flange's box of ``HOUSING_SIZE`` (along the closing axis, across it) from
#: ``FINGER_TOP`` to ``HOUSING_TOP`` behind the tcp.
PAD_THICKNESS, PAD_WIDTH, PAD_TIP = 0.004, 0.022, 0.012
FINGER_TOP, HOUSING_TOP, HOUSING_SIZE = 0.06, 0.15, (0.13, 0.06)
#: Their points (pad centres 2 mm outside the opening).  The housing is sampled at most 33 mm
#: apart: narrower than any block's footprint grown by the 5 mm margin, so no block can fit
#: between two samples unseen (the narrowest, a block stood on its end, is 31 mm wide: with
#: 65 mm between samples it fitted between them).
_PAD_Y = (-0.5 * PAD_WIDTH, 0.0, 0.5 * PAD_WIDTH)
_FINGER_Z = (PAD_TIP, -0.02, -FINGER_TOP)
_HOUSING = [
    (x, y, z)
    for x in np.linspace(-0.5 * HOUSING_SIZE[0], 0.5 * HOUSING_SIZE[0], 5)
    for y in (-0.5 * HOUSING_SIZE[1], 0.0, 0.5 * HOUSING_SIZE[1])
    for z in (-FINGER_TOP, -0.5 * (FINGER_TOP + HOUSING_TOP), -HOUSING_TOP)
]


@dataclass(frozen=True)
class Obstacle:
    """A block standing on the table: footprint centre ``xy`` (2,), footprint axes ``axes``
    (2, 2; columns, unit, horizontal), half extents ``half`` (2,) along them, and ``top``
    (world z of its highest point)."""

    xy: np.ndarray
    axes: np.ndarray
    half: np.ndarray
    top: float

    @classmethod
    def of_block(cls, class_name: str, T_world_block: pin.SE3) -> Obstacle:
        """The box of a block of ``class_name`` at ``T_world_block``, footprint axes along
        its x axis seen from above (its y axis where x points up or down)."""
        c = BLOCK_CLASSES[class_name].box_points(T_world_block, 2)
        R = T_world_block.rotation
        u = R[:2, 0] if np.linalg.norm(R[:2, 0]) > 0.3 else R[:2, 1]
        u = u / np.linalg.norm(u)
        axes = np.column_stack([u, [-u[1], u[0]]])
        local = c[:, :2] @ axes
        lo, hi = local.min(axis=0), local.max(axis=0)
        return cls(axes @ (0.5 * (lo + hi)), axes, 0.5 * (hi - lo), float(c[:, 2].max()))

    def corners_xy(self, shrink: float = 0.0) -> np.ndarray:
        """The footprint's corners (4, 2), each side moved in by ``shrink`` (m)."""
        h = np.maximum(self.half - shrink, 0.0)
        signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
        return self.xy + (signs * h) @ self.axes.T

    def matches(self, other: Obstacle) -> bool:
        """Whether ``other`` is this obstacle: the same footprint centre and top (the same
        block seen or put at the same pose)."""
        return bool(np.allclose(self.xy, other.xy) and np.isclose(self.top, other.top))

    def near(self, other: Obstacle, tol: float = 0.012) -> bool:
        """Whether ``other``'s footprint centre lies within ``tol`` (m) of this one's: the
        same block, seen in another frame or tracked (two blocks side by side on the table
        are 15 mm apart or more)."""
        return bool(np.linalg.norm(self.xy - other.xy) <= tol)

    def overlaps(self, other: Obstacle, shrink: float = 0.0) -> bool:
        """Whether the two footprints, each shrunk by ``shrink`` (m), overlap."""
        return polygons_overlap(self.corners_xy(shrink), other.corners_xy(shrink))


@dataclass(frozen=True)
class Carried:
    """Points (N, 3) in the tcp frame of the gripper and what it holds."""

    points: np.ndarray

    @classmethod
    def gripper(cls, opening: float) -> Carried:
        """The empty gripper open to ``opening`` (m between the pads)."""
        x = 0.5 * (opening + PAD_THICKNESS)
        fingers = [(s * x, y, z) for s in (-1.0, 1.0) for y in _PAD_Y for z in _FINGER_Z]
        return cls(np.array(fingers + _HOUSING, dtype=float))

    def holding(self, class_name: str, T_tcp_block: pin.SE3) -> Carried:
        """With a block of ``class_name`` held at ``T_tcp_block``."""
        block = BLOCK_CLASSES[class_name].box_points(T_tcp_block, 3)
        return Carried(np.vstack([self.points, block]))


def clears(
    poses: np.ndarray, carried: Carried, obstacles: list[Obstacle], gap: float, margin: float
) -> bool:
    """Whether at every tcp pose of ``poses`` (M, 4, 4) each point of ``carried`` that lies
    over an obstacle's footprint grown by ``margin`` is at least ``gap`` above its top."""
    if not obstacles or len(poses) == 0:
        return True
    pts = np.einsum("mij,nj->mni", poses[:, :3, :3], carried.points) + poses[:, None, :3, 3]
    for ob in obstacles:
        local = (pts[..., :2] - ob.xy) @ ob.axes
        over = np.all(np.abs(local) < ob.half + margin, axis=-1)
        if np.any(over & (pts[..., 2] < ob.top + gap)):
            return False
    return True


def shared_volume(
    a: str, T_a: pin.SE3, b: str, T_b: pin.SE3, shrink: float = 0.002, n: int = 5
) -> float:
    """The fraction of block ``a``'s body (at ``T_a``) inside block ``b``'s body (at ``T_b``)
    shrunk by ``shrink`` on every side: of the centres of an n x n x n grid of cells over it.
    Bodies only: the studs of a block nest inside the body stacked on it, so a stack shares no
    body volume.  Two solid blocks cannot share volume: two observations that do are one
    block seen twice."""
    sa, sb = np.asarray(BLOCK_CLASSES[a].size), np.asarray(BLOCK_CLASSES[b].size)
    c = (np.arange(n) + 0.5) / n - 0.5
    g = np.meshgrid(c, c, c + 0.5, indexing="ij")
    body = np.stack([x.ravel() for x in g], axis=1) * sa
    world = body @ T_a.rotation.T + T_a.translation
    local = (world - T_b.translation) @ T_b.rotation  # in b's frame
    lo = np.array([-0.5 * sb[0], -0.5 * sb[1], 0.0]) + shrink
    hi = np.array([0.5 * sb[0], 0.5 * sb[1], sb[2]]) - shrink
    return float(np.mean(np.all((local > lo) & (local < hi), axis=1)))
