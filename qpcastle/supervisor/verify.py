"""Placement checks with the camera: measure one block near where it should be.

The points of the frame (workcell and arm removed by the :class:`VisionService`) within the
target's footprint circle (+10 mm) and above its bottom (+4 mm: the block below and its studs
are left out) are registered against the class's upright template resting on the target's
bottom plane; the result is compared with the target (position of the block origin in mm,
yaw modulo the class's symmetry in degrees).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES
from ..perception.registration import identify
from ..perception.service import VisionService
from ..perception.templates import get_template
from .planner import footprint_radius

__all__ = ["Measurement", "measure_block", "yaw_error"]


@dataclass(frozen=True)
class Measurement:
    """T_world_block and resting face as measured; pos_err_mm, yaw_err_deg against the
    target; fitness of the registration; n_points of the crop."""

    T_world_block: pin.SE3
    face: str
    pos_err_mm: float
    yaw_err_deg: float
    fitness: float
    n_points: int


def yaw_error(class_name: str, R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Smallest yaw difference (rad) between two upright orientations, modulo the class's
    yaw symmetries."""
    yaw = lambda R: np.arctan2(R[1, 0], R[0, 0])  # noqa: E731
    d = yaw(R_a) - yaw(R_b)
    errs = [abs(np.angle(np.exp(1j * (d - s)))) for s in BLOCK_CLASSES[class_name].symmetry_yaw]
    return float(min(errs))


def measure_block(
    vision: VisionService,
    frame,
    q_arm: np.ndarray,
    gripper_width: float,
    class_name: str,
    T_target: pin.SE3,
    faces: tuple[str, ...] = ("upright",),
    z_bottom: float | None = None,
) -> Measurement | None:
    """The block of ``class_name`` measured near ``T_target``, resting on one of ``faces``
    (default upright) on the plane ``z_bottom`` (default the target's z); None when too few
    points or no fit.  The crop is the footprint circle of the block's largest extent."""
    pts, _ = vision.points(frame, q_arm, gripper_width)
    block = BLOCK_CLASSES[class_name]
    c = T_target.translation
    if faces == ("upright",):
        r, top = footprint_radius(class_name) + 0.010, block.height
    else:
        top = max(block.size[0], block.size[1], block.height)
        r = 0.5 * top + 0.010
    z_b = float(c[2]) if z_bottom is None else float(z_bottom)
    c = T_target.act(np.array([0.0, 0.0, 0.5 * block.height])) if faces != ("upright",) else c
    sel = (
        (np.linalg.norm(pts[:, :2] - c[:2], axis=1) <= r)
        & (pts[:, 2] >= z_b + 0.004)
        & (pts[:, 2] <= z_b + top + 0.02)
    )
    seg = pts[sel]
    if len(seg) < vision.settings.min_points:
        return None
    cam = np.asarray(frame.T_world_camera.translation, dtype=float)
    templates = [get_template(class_name, f) for f in faces]
    res = identify(seg, z_b, templates, cam, vision.settings.registration)
    if res is None:
        return None
    T = res.T_world_block
    return Measurement(
        T,
        res.face,
        1e3 * float(np.linalg.norm(T.translation - T_target.translation)),
        float(np.rad2deg(yaw_error(class_name, T.rotation, T_target.rotation))),
        float(res.fitness),
        int(len(seg)),
    )
