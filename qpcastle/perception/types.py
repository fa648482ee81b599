"""Types that perception hands to the rest of the system."""

from __future__ import annotations

from dataclasses import dataclass

import pinocchio as pin

__all__ = ["LEANING", "BlockObservation"]

#: The face of a block resting on no face (leaning on another; its pose is the full 6-DoF one).
LEANING = "leaning"


@dataclass(frozen=True, eq=False)
class BlockObservation:
    """One block seen on the table.

    class_name: a class of :data:`qpcastle.model.blocks.BLOCK_CLASSES`; face: its resting face
    (:attr:`BlockClass.resting_faces` name), or :data:`LEANING` for a block resting on none.
    T_world_block: pose of the block frame in the world (m); the yaw is wrapped modulo the
        class's yaw symmetry for the upright and upside-down faces.
    confidence: 0-1 (fitness times coverage of the registration, times the detector score
        when a detector found the block).
    fitness: fraction of the segment's points explained by the template; coverage: fraction of
    the template's camera-facing points seen; rmse_mm: RMS residual of the inliers (mm);
    n_points: points of the segment.  bbox_px: (u0, v0, u1, v1) detector box, if any.
    runner_up: the best other class the registration tried, class_margin how much better
    this class ranked (score units, fitness times coverage; None and inf when no other class
    was tried): a small margin to a look-alike asks for a second look.
    """

    class_name: str
    face: str
    T_world_block: pin.SE3
    confidence: float
    fitness: float
    coverage: float
    rmse_mm: float
    n_points: int
    bbox_px: tuple[float, float, float, float] | None = None
    runner_up: str | None = None
    class_margin: float = float("inf")
