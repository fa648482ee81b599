"""Settings of the IK solvers (``config/ik.yaml``): one pydantic model per solver."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from ..model.config_io import StrictModel, load_yaml_model

__all__ = ["DLSSettings", "QPSettings", "KeepoutSettings", "IKSettings", "load_ik_settings"]

DEFAULT_IK_CONFIG = "config/ik.yaml"


class DLSSettings(StrictModel):
    """The seed report's differential IK (facts.md section 5)."""

    gain: float = Field(1.0, gt=0)
    sigma_min: float = Field(0.001, gt=0, description="J^-1 when sigma_min(J) >= this")
    damping: float = Field(0.04, gt=0, description="k of J^T (J J^T + k^2 I)^-1")
    max_step: float = Field(0.032, gt=0, description="max |dq| per iteration (rad)")
    tol_intermediate: float = Field(0.005, gt=0, description="stop on |dT|_F below (path points)")
    tol_final: float = Field(0.001, gt=0, description="stop on |dT|_F below (last point)")
    max_iterations: int = Field(2000, gt=0)


class KeepoutSettings(StrictModel):
    """Keep-out zones of the QP IK (barriers h(q) >= 0)."""

    r_shoulder: float = Field(0.15, gt=0, description="wrist centre distance from joint-1 axis (m)")
    eps_wrist: float = Field(0.10, gt=0, lt=1, description="|sin q5| >= eps_wrist")
    eps_elbow: float = Field(0.10, gt=0, lt=1, description="|sin q3| >= eps_elbow")
    gain: float = Field(0.5, gt=0, le=1, description="barrier gain: h(q+dq) >= (1-gain) h(q)")


class QPSettings(StrictModel):
    """mink QP IK: FrameTask + PostureTask under limits."""

    solver: Literal["daqp", "osqp", "quadprog", "proxqp", "clarabel"] = "daqp"
    position_cost: float = Field(1.0, ge=0)
    orientation_cost: float = Field(1.0, ge=0)
    posture_cost: float = Field(1e-3, ge=0)
    damping: float = Field(1e-6, ge=0)
    gain: float = Field(1.0, gt=0, le=1)
    velocity_scale: float = Field(1.0, gt=0, le=1)
    collision_min_distance: float = Field(0.01, ge=0)
    collision_detection_distance: float = Field(0.10, gt=0)
    collision_gain: float = Field(
        0.5, gt=0, le=1, description="gap d - d_min may shrink by this fraction per step"
    )
    tcp_probe_radius: float = Field(
        0.005, ge=0, description="sphere at the tcp kept off table and box (m); 0: none"
    )
    tol_position: float = Field(1e-5, gt=0, description="success: |p error| below (m)")
    tol_orientation: float = Field(1e-5, gt=0, description="success: rotation error below (rad)")
    max_iterations: int = Field(100, gt=0, description="QP steps per solve")
    solve_dt: float = Field(
        0.1, gt=0, description="virtual step duration in solve (s): speed limit x solve_dt per step"
    )

    @model_validator(mode="after")
    def _detection_beyond_min(self) -> QPSettings:
        if self.collision_detection_distance <= self.collision_min_distance:
            raise ValueError("collision_detection_distance must exceed collision_min_distance")
        return self


class IKSettings(StrictModel):
    dls: DLSSettings = DLSSettings()
    qp: QPSettings = QPSettings()
    keepout: KeepoutSettings = KeepoutSettings()


def load_ik_settings(path: str | Path = DEFAULT_IK_CONFIG) -> IKSettings:
    return load_yaml_model(path, IKSettings)
