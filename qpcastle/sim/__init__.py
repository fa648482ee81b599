"""The simulated workcell (MuJoCo): world assembly, gripper, execution of joint trajectories,
and ground truth for scoring.

``truth`` is not re-exported: only scoring code imports it (``qpcastle.sim.truth``).
"""

from .camera import CameraFrame, CameraIntrinsics, DepthNoise, RGBDCamera
from .executor import ExecutionResult, Executor, sample_trajectory
from .gripper import Gripper, add_gripper
from .scenes import (
    Scene,
    SceneBlock,
    SceneSettings,
    generate_scene,
    load_scene_yaml,
    save_scene_yaml,
    scene_world,
)
from .settings import (
    DEFAULT_SIM_CONFIG,
    ArmServoSettings,
    CameraSettings,
    GripperSettings,
    SimSettings,
    load_sim_settings,
)
from .world import ARM_ACTUATORS, World, WorldState, add_box_block, build_world_spec

__all__ = [
    "CameraFrame",
    "CameraIntrinsics",
    "DepthNoise",
    "RGBDCamera",
    "Scene",
    "SceneBlock",
    "SceneSettings",
    "generate_scene",
    "load_scene_yaml",
    "save_scene_yaml",
    "scene_world",
    "ExecutionResult",
    "Executor",
    "sample_trajectory",
    "Gripper",
    "add_gripper",
    "DEFAULT_SIM_CONFIG",
    "ArmServoSettings",
    "CameraSettings",
    "GripperSettings",
    "SimSettings",
    "load_sim_settings",
    "ARM_ACTUATORS",
    "World",
    "WorldState",
    "add_box_block",
    "build_world_spec",
]
