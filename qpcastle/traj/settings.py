"""Trajectory settings (``config/traj.yaml``): path sampling and timing laws."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from ..model.config_io import StrictModel, load_yaml_model

__all__ = [
    "PathSettings",
    "ConstantSpeedSettings",
    "RuckigSettings",
    "TrajSettings",
    "load_traj_settings",
]

DEFAULT_TRAJ_CONFIG = "config/traj.yaml"


class PathSettings(StrictModel):
    """Cartesian path construction and sampling."""

    step_pos: float = Field(0.005, gt=0, description="arc-length sampling step, position (m)")
    step_ang: float = Field(0.05, gt=0, description="sampling step, orientation (rad)")
    angle_weight: float = Field(0.1, gt=0, description="m per rad in the path parameter s")
    bezier_lift: float = Field(0.25, ge=0, description="control points lifted above ends (m)")
    low_lifts: tuple[float, ...] = Field(
        (0.08, 0.12, 0.16, 0.20),
        description="lower lifts (m) a transfer tries first where it knows the obstacles",
    )
    obstacle_clearance: float = Field(
        0.025, gt=0, description="what a low-lift transfer keeps over known obstacles (m)"
    )
    landing: float = Field(
        0.025,
        ge=0,
        description="vertical line (m) a block lands on onto blocks, and rises on off them",
    )
    track_tol: tuple[Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]] = Field(
        (1e-4, 1e-4),
        description=(
            "an iterative IK's stepping on one path sample stops within this error (m, rad): "
            "a tenth of a millimetre, the arm's own tracking lag"
        ),
    )

    def model_post_init(self, __context) -> None:
        if any(not 0.0 <= h < self.bezier_lift for h in self.low_lifts):
            raise ValueError("low_lifts must lie in [0, bezier_lift)")


class ConstantSpeedSettings(StrictModel):
    """The report's timing law t_i = t_{i-1} + max|dq_i| / v (rad/s)."""

    v_transfer: float = Field(2.0, gt=0)
    v_approach: float = Field(0.5, gt=0)
    v_landing: float = Field(0.3, gt=0)


class RuckigSettings(StrictModel):
    r"""Jerk-limited timing (:mod:`qpcastle.traj.timing`).

    ``ruckig_path`` keeps the shortest verified candidate (``method`` "best") of: the
    time-optimal acceleration-limited parameterisation (accelerations scaled by each of
    ``topp_acceleration_scales``) smoothed by a moving average of ṡ(t) over each of
    ``smoothing_widths`` ("topp_smoothed"), and ruckig profiles with constant s-limits, the
    path's pointwise limits at each of ``uniform_quantiles`` ("uniform").  A candidate over a
    limit is slowed where it exceeds it, up to ``warps`` times, each slow-down reaching
    ``warp_width`` around the excess, before it is stretched as a whole.  Widths are in units
    of the acceleration ramp time :math:`\tau = \max_j a_j / J_j` of the limits timed (the
    time a joint's jerk limit takes to bring it to its acceleration limit), so that they scale
    with the limits.  Its grid in s has ``grid_per_sample`` points per path sample interval,
    clipped to [grid_min, grid_max].
    """

    control_rate_hz: float = Field(500.0, gt=0)
    method: Literal["best", "topp_smoothed", "uniform"] = "best"
    smoothing_widths: list[Annotated[float, Field(gt=0)]] = Field(
        [1.0, 1.33, 2.0], min_length=1, description="moving-average widths (tau)"
    )
    topp_acceleration_scales: list[Annotated[float, Field(gt=0, le=1)]] = Field([1.0], min_length=1)
    uniform_quantiles: list[Annotated[float, Field(ge=0, le=1)]] = Field(
        [0.0, 0.5],
        min_length=1,
        description="the constant-limit profiles' s-limits: these quantiles along the path",
    )
    warps: int = Field(
        8, ge=0, description="local time warps of a candidate before a global stretch"
    )
    warp_width: float = Field(
        1.0, gt=0, description="a warp's slow-down reaches this far (tau) around an excess"
    )
    grid_per_sample: int = Field(2, ge=1)
    grid_min: int = Field(200, ge=2)
    grid_max: int = Field(1000, ge=2)


class TrajSettings(StrictModel):
    path: PathSettings = PathSettings()
    constant_speed: ConstantSpeedSettings = ConstantSpeedSettings()
    ruckig: RuckigSettings = RuckigSettings()


def load_traj_settings(path: str | Path = DEFAULT_TRAJ_CONFIG) -> TrajSettings:
    return load_yaml_model(path, TrajSettings)
