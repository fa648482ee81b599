"""What executing a trajectory on the cell's arm took: :class:`MotionOutcome`."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["MotionOutcome"]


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
