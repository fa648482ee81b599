"""Frames taken while the arm moves: the camera sees a block once the arm is out of its way.

A cell's camera streams; the supervisor need not wait for the arm to stop to see a block the
arm has just let go of.  A move given a block to look at (:meth:`Motion.line
<qpcastle.supervisor.motion.Motion.line>` ``look_at``) is cut at the first control sample
from which the arm leaves the camera's view of it (:meth:`Sight.first_clear`): the arm runs
to that sample, the frame is taken (:meth:`Sight.snap`: the camera's next frame, no wait: the
arm keeps moving), and the rest of the move follows at once; the perception of that frame then
computes beside the rest of the move (:class:`~qpcastle.supervisor.clock.RobotClock`).

*Out of view* is judged twice.  Before: the segments from the camera's centre to the block's
box (its eight corners and its top's centre, 1 cm short of them) cross none of the
self-filter's bodies (the arm's capsules and the gripper's box,
:class:`~qpcastle.perception.pointcloud.SelfFilter`) at the planned configuration.  After: the
frame is used only if, among its points in the image rectangle of the block's box, the
self-filter at the configuration read when the frame was taken finds no arm point
(:meth:`Sight.usable`); else the supervisor takes a frame at rest, as it would without one.

Frames: world (m); the block box is the class's body with studs, bottom centre at the pose's
origin, z up.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..cell import Frame
from ..model.blocks import BLOCK_CLASSES
from ..perception.pointcloud import SelfFilter, depth_to_points

__all__ = ["MovingFrame", "Sight", "block_box_points"]

#: how many points each camera-to-block segment is sampled at
_RAY_SAMPLES = 24
#: the segments stop this short of the block (m): its own points are not the arm's
_SHORT = 0.01


def block_box_points(class_name: str, T_world_block: pin.SE3) -> np.ndarray:
    """The eight corners of the box of ``class_name`` (body and studs) at ``T_world_block``
    and the centre of its top (9, 3) (world, m)."""
    b = BLOCK_CLASSES[class_name]
    hx, hy, h = 0.5 * b.size[0], 0.5 * b.size[1], b.height
    local = np.array(
        [[sx * hx, sy * hy, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, h)]
        + [[0.0, 0.0, h]]
    )
    return local @ T_world_block.rotation.T + T_world_block.translation


@dataclass(frozen=True)
class MovingFrame:
    """A frame taken during a move: the frame, the joint positions (rad) and gripper width (m)
    read when it was taken, the block looked at (class, pose), and ``rest_s`` (s), how long
    the move ran on after it (the perception's compute runs beside that)."""

    frame: Frame
    q: np.ndarray
    gripper_width: float
    class_name: str
    T_world_block: pin.SE3
    rest_s: float

    def shows(self, class_name: str, T_world_block: pin.SE3, tol: float = 0.01) -> bool:
        """Whether this frame was taken for ``class_name`` at ``T_world_block`` (within
        ``tol`` m)."""
        d = np.linalg.norm(self.T_world_block.translation - T_world_block.translation)
        return class_name == self.class_name and float(d) <= tol


class Sight:
    """The fixed camera as a moving arm uses it.

    Args:
        snap: the camera's next frame, taken without waiting (the arm is moving).
        eye: the camera's optical centre (3,) (world, m).
        self_filter: the perception's self-filter (the arm's bodies).
        stride: samples of a trajectory tested apart (20 ms at 500 Hz).
    """

    def __init__(
        self,
        snap: Callable[[], Frame],
        eye: np.ndarray,
        self_filter: SelfFilter,
        stride: int = 10,
    ):
        self.snap = snap
        self.eye = np.asarray(eye, dtype=float).reshape(3)
        self.self_filter = self_filter
        self.stride = int(stride)

    def _rays(self, targets: np.ndarray) -> np.ndarray:
        """Points (M, 3) along the segments from the eye to ``targets``, ``_SHORT`` short."""
        d = targets - self.eye
        n = np.linalg.norm(d, axis=1, keepdims=True)
        ends = self.eye + d * (1.0 - _SHORT / n)
        s = np.linspace(0.0, 1.0, _RAY_SAMPLES)[None, :, None]
        return (self.eye + s * (ends - self.eye)[:, None, :]).reshape(-1, 3)

    def clear(self, q: np.ndarray, gripper_width: float, targets: np.ndarray) -> bool:
        """Whether at joint positions ``q`` (rad) and opening ``gripper_width`` (m) no segment
        from the eye to ``targets`` (world, m) crosses the arm's bodies."""
        rays = self._rays(np.asarray(targets, dtype=float).reshape(-1, 3))
        return bool(np.all(self.self_filter.keep_mask(rays, q, gripper_width)))

    def first_clear(self, q: np.ndarray, gripper_width: float, targets: np.ndarray) -> int | None:
        """The first of the samples ``q`` (K, 6) (every ``stride``-th, and not the first or
        the last) from which the camera sees ``targets`` past the arm; None if none (the
        view clears only at the end, or never)."""
        for k in range(self.stride, len(q) - 1, self.stride):
            if self.clear(q[k], gripper_width, targets):
                return k
        return None

    def usable(self, mf: MovingFrame) -> bool:
        """Whether the self-filter, at the configuration read when ``mf`` was taken, finds no
        arm point among the frame's points in the image rectangle of the block's box: the
        arm was out of the camera's view of it."""
        f = mf.frame
        T_cam_world = f.T_world_camera.inverse()
        box = block_box_points(mf.class_name, mf.T_world_block)
        uv = f.intrinsics.project(box @ T_cam_world.rotation.T + T_cam_world.translation)
        if not np.all(np.isfinite(uv)):
            return False
        h, w = f.depth.shape
        u0, v0 = np.clip(np.floor(uv.min(axis=0)).astype(int), 0, [w - 1, h - 1])
        u1, v1 = np.clip(np.ceil(uv.max(axis=0)).astype(int), 0, [w - 1, h - 1])
        mask = np.zeros((h, w), dtype=bool)
        mask[v0 : v1 + 1, u0 : u1 + 1] = True
        pts = depth_to_points(f.depth, f.intrinsics, f.T_world_camera, mask=mask)
        if len(pts) == 0:
            return False
        return bool(np.all(self.self_filter.keep_mask(pts, mf.q, mf.gripper_width)))
