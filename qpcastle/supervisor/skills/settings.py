"""The skills' distances and tolerances (``skills:`` in a run's configuration)."""

from __future__ import annotations

from pydantic import Field

from ...model.config_io import StrictModel

__all__ = ["SkillSettings"]


class SkillSettings(StrictModel):
    """Distances (m) and tolerances of the skills."""

    approach_height: float = Field(0.15, gt=0, description="pre-grasp and lift height")
    open_margin: float = Field(0.024, gt=0, description="opening beyond the block's width")
    squeeze: float = Field(0.012, gt=0, description="close this far inside the block's width")
    grasp_width_tol: float = Field(0.005, gt=0, description="reported width vs expected")
    max_width: float = Field(0.075, gt=0, description="widest side the gripper closes on")
    place_clearance: float = Field(0.002, ge=0, description="block bottom above its support")
    release_margin: float = Field(0.02, gt=0, description="open this much wider to release")
    retreat_height: float = Field(0.10, gt=0, description="straight up after a release")
    reorient_lift: float = Field(0.05, gt=0, description="lift while turning a block")
    reorient_approach: float = Field(0.10, gt=0, description="approach along the tilted axis")
    finger_clearance: float = Field(0.005, ge=0, description="fingertips above the table")
    drop_clearance: float = Field(0.003, ge=0, description="turned block released this high")
    square_tol: float = Field(0.0006, gt=0, description="upright grasp wider: regrasp square")
    square_max_deg: float = Field(
        20.0, ge=0, lt=45, description="upright grasp this far askew (deg): squared, not failed"
    )
    push_gap: float = Field(0.008, gt=0, description="pad behind the block before a tip push")
    push_over_deg: float = Field(15.0, gt=0, lt=45, description="tip push past tipping point")
    push_speed: float = Field(0.15, gt=0, le=1, description="tip push, of the joint speed limits")
    backoff_speed: float = Field(
        0.4,
        gt=0,
        le=1,
        description="back-off from a block turned onto an end, of the joint speed limits",
    )
    push_max_lever: float = Field(0.8, gt=0, description="tip push: COM lever / push height")
    slide_distance: float = Field(
        0.06, gt=0, description="a slide push moves the block this far from the box"
    )
    slow_descent: float = Field(
        0.04,
        ge=0,
        description="a lying block's grasp: the last of the descent on a slow vertical line",
    )
    descent_speed: float = Field(
        0.15,
        gt=0,
        description=(
            "the tcp's speed (m/s) at most on that line, the end of the transfer onto the "
            "grasp (the arm keeps its speed down to it); the line at half the joint limits, "
            "from rest, peaked at about 0.17 m/s"
        ),
    )
    empty_width: float = Field(
        0.003, gt=0, description="closed on nothing, the pads stop at most this far apart"
    )
