"""The two small interfaces through which the supervisor talks to a robot cell.

The supervisor sees only what a real robot's controller sees: joint positions, the gripper's
reported opening, camera frames and its own clock.  :mod:`qpcastle.sim.robot_io` implements
both for the MuJoCo world; a driver for a real UR5 and camera would implement the same.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..traj.trajectory import JointTrajectory

__all__ = ["ArmInterface", "CameraInterface", "MotionOutcome"]


@dataclass(frozen=True)
class MotionOutcome:
    """What executing a trajectory took and how well it was tracked.

    duration_s: time the motion (and any settling) took on the robot's clock (s).
    max_tcp_err_mm: largest tcp position tracking error during the motion (mm).
    max_torque_ratio: largest |joint torque| / the joint's torque limit during the motion
    (1.0: a drive saturated; a real UR5 reports its joint currents).
    stopped: why the controller's protective stop halted the motion where the arm was ("" if
    it ran to its end; a UR5 reports a protective stop and its cause).
    """

    duration_s: float
    max_tcp_err_mm: float
    max_torque_ratio: float = 0.0
    stopped: str = ""


class ArmInterface(Protocol):
    """The arm and its gripper.  Lengths in m, angles in rad, times in s of the robot's clock."""

    def joint_positions(self) -> np.ndarray:
        """Encoder joint positions (6,) (rad)."""
        ...

    def gripper_width(self) -> float:
        """Opening between the pads as the gripper reports it (m)."""
        ...

    def execute(
        self, traj: JointTrajectory, gripper_width: float | None = None, contact: bool = False
    ) -> MotionOutcome:
        """Run ``traj`` (it starts at the current joint positions); if ``gripper_width`` is
        given, the gripper moves toward it during the motion.  ``contact``: the fingers push
        something on purpose (the protective stop watches the arm's tracking only)."""
        ...

    def move_gripper(self, width: float) -> float:
        """Drive the gripper toward ``width`` (m) until it stops; returns the reported width."""
        ...

    def wait(self, seconds: float) -> None:
        """Hold still for ``seconds`` (s)."""
        ...

    def time(self) -> float:
        """The robot's clock (s)."""
        ...


class CameraInterface(Protocol):
    """An RGB-D camera: each call returns a frame with ``rgb``, ``depth`` (m), ``intrinsics``
    and ``T_world_camera`` (see :class:`qpcastle.sim.camera.CameraFrame`)."""

    def capture(self): ...
