"""Trajectory settings (``config/traj.yaml``): path sampling and timing laws."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from ..model.config_io import StrictModel, load_yaml_model

__all__ = ["PathSettings", "ConstantSpeedSettings", "RuckigSettings", "TrajSettings",
           "load_traj_settings"]

DEFAULT_TRAJ_CONFIG = "config/traj.yaml"


class PathSettings(StrictModel):
    """Cartesian path construction and sampling."""

    step_pos: float = Field(0.005, gt=0, description="arc-length sampling step, position (m)")
    step_ang: float = Field(0.05, gt=0, description="sampling step, orientation (rad)")
    angle_weight: float = Field(0.1, gt=0, description="m per rad in the path parameter s")
    bezier_lift: float = Field(0.25, ge=0, description="control points lifted above ends (m)")


class ConstantSpeedSettings(StrictModel):
    """The report's timing law t_i = t_{i-1} + max|dq_i| / v (rad/s)."""

    v_transfer: float = Field(2.0, gt=0)
    v_approach: float = Field(0.5, gt=0)
    v_landing: float = Field(0.3, gt=0)


class RuckigSettings(StrictModel):
    """Jerk-limited timing with ruckig."""

    control_rate_hz: float = Field(500.0, gt=0)


class TrajSettings(StrictModel):
    path: PathSettings = PathSettings()
    constant_speed: ConstantSpeedSettings = ConstantSpeedSettings()
    ruckig: RuckigSettings = RuckigSettings()


def load_traj_settings(path: str | Path = DEFAULT_TRAJ_CONFIG) -> TrajSettings:
    return load_yaml_model(path, TrajSettings)
