"""The two small interfaces through which the supervisor talks to a robot cell.

The supervisor sees only what a real robot's controller sees: joint positions, the gripper's
reported opening, camera frames and its own clock.  :mod:`qpcastle.sim.robot_io` implements
both for the MuJoCo world; a driver for a real UR5 and camera would implement the same.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..traj.trajectory import JointTrajectory
from .frame import Frame
from .outcome import MotionOutcome

__all__ = ["ArmInterface", "CameraInterface"]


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
    """An RGB-D camera of the cell."""

    def capture(self) -> Frame:
        """One frame of the current scene (:class:`~qpcastle.cell.frame.Frame`: ``rgb``,
        ``depth`` (m), ``intrinsics``, ``T_world_camera`` and ``time``; no ground truth)."""
        ...
