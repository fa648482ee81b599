"""What the world is: the robot, the workcell (no simulation state)."""

from . import dh
from .config_io import ConfigError, StrictModel, load_yaml_model
from .robot import (
    DEFAULT_ROBOT_CONFIG,
    DEFAULT_URDF,
    JOINT_NAMES,
    JointLimits,
    RobotModel,
    RobotSettings,
    SingularityMeasures,
    load_robot_settings,
)
from .workcell import DEFAULT_WORKCELL, Box, Mount, Table, Workcell, Zones, load_workcell

__all__ = [
    "dh",
    "ConfigError",
    "StrictModel",
    "load_yaml_model",
    "DEFAULT_ROBOT_CONFIG",
    "DEFAULT_URDF",
    "DEFAULT_WORKCELL",
    "JOINT_NAMES",
    "JointLimits",
    "RobotModel",
    "RobotSettings",
    "SingularityMeasures",
    "load_robot_settings",
    "Box",
    "Mount",
    "Table",
    "Workcell",
    "Zones",
    "load_workcell",
]
