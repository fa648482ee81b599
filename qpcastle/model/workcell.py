"""The workcell: ceiling mount of the UR5, table, electronics box and the zones about the
shoulder axis (facts.md section 2).

World frame: origin at a table corner, z up, metres.  ``T_world_base`` is the pose of the
robot's ``base_link`` in the world (upside down: base z points down).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
from pydantic import Field, model_validator

from .config_io import StrictModel, load_yaml_model

__all__ = ["Mount", "Table", "Box", "Zones", "Workcell", "load_workcell", "DEFAULT_WORKCELL"]

DEFAULT_WORKCELL = "config/workcell.yaml"

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


class Mount(StrictModel):
    """Pose of the robot's base_link in the world: position (m) and roll-pitch-yaw
    (rad, fixed axes X then Y then Z)."""

    position: Vec3
    rpy: Vec3 = (np.pi, 0.0, 0.0)

    @property
    def T_world_base(self) -> pin.SE3:
        return pin.SE3(pin.rpy.rpyToMatrix(*self.rpy), np.array(self.position, dtype=float))


class Table(StrictModel):
    """Axis-aligned table top: x in [min_x, max_x], y in [min_y, max_y], top surface at top_z."""

    min_xy: Vec2
    max_xy: Vec2
    top_z: float
    thickness: float = Field(0.04, gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> Table:
        if not all(a < b for a, b in zip(self.min_xy, self.max_xy, strict=True)):
            raise ValueError("min_xy must be below max_xy in x and y")
        return self

    @property
    def center(self) -> np.ndarray:
        """Centre of the table slab (m, world)."""
        c = 0.5 * (np.array(self.min_xy) + np.array(self.max_xy))
        return np.array([c[0], c[1], self.top_z - 0.5 * self.thickness])

    @property
    def size(self) -> np.ndarray:
        """Full extents of the table slab (m)."""
        return np.array([*(np.array(self.max_xy) - np.array(self.min_xy)), self.thickness])


class Box(StrictModel):
    """Axis-aligned box on the table: centre (m, world) and full extents (m)."""

    center: Vec3
    size: tuple[float, float, float]

    @model_validator(mode="after")
    def _positive(self) -> Box:
        if min(self.size) <= 0:
            raise ValueError("size must be positive in x, y and z")
        return self


class Zones(StrictModel):
    """Radii (m) about the shoulder axis, the vertical line through the mount."""

    r_unreachable: float = Field(0.15, gt=0)
    r_vertical_only: float = Field(0.30, gt=0)
    r_relocate_min: float = Field(0.40, gt=0)


class Workcell(StrictModel):
    mount: Mount
    table: Table
    box: Box
    zones: Zones = Zones()

    @property
    def T_world_base(self) -> pin.SE3:
        return self.mount.T_world_base


def load_workcell(path: str | Path = DEFAULT_WORKCELL) -> Workcell:
    """Load and validate the workcell YAML (errors name the file and the field)."""
    return load_yaml_model(path, Workcell)
