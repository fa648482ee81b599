"""The robot's clock, charged honestly: the arm holds still while the computer thinks.

A real cell's arm waits for every camera frame to be processed and for every motion to be
planned (IK conversion, timing, clearance checks) before it moves.  The simulated arm does
not wait by itself, so :class:`RobotClock` makes it: it charges each perception's compute time
(:meth:`RobotClock.perceive`) and the planning compute since the arm last acted
(:meth:`RobotClock.planning`, called by :class:`ClockedArm` just before each motion or
gripper command) as :meth:`ArmInterface.wait` on the robot's clock.  With a fixed charge per
frame (``perception_charge_s``) and per command (``planning_charge_s``) a seeded run is
repeatable whatever the machine's load.
"""

from __future__ import annotations

import time

from ..cell import ArmInterface

__all__ = ["ClockedArm", "RobotClock"]


class RobotClock:
    """Charges compute time to the robot's clock (s).

    Args:
        arm: the arm whose clock is charged (its ``wait``).
        perception_charge_s: a fixed charge per perception (None: its measured compute).
        planning_charge_s: a fixed charge per arm command (None: the measured compute since
            the arm last acted).
        charge_planning: False charges no planning at all (the arm moves as soon as asked).
    """

    def __init__(
        self,
        arm: ArmInterface,
        perception_charge_s: float | None = None,
        planning_charge_s: float | None = None,
        charge_planning: bool = True,
    ):
        self.arm = arm
        self.perception_charge_s = perception_charge_s
        self.planning_charge_s = planning_charge_s
        self.charge_planning = charge_planning
        self.perception_s = 0.0
        self.planning_s = 0.0
        self._mark = time.perf_counter()

    def perceive(self, fn, *args):
        """``fn(*args)``, a perception: what was computed before it since the arm last acted
        is planning (charged first), then its own compute time is charged as perception."""
        self.planning()
        w0 = time.perf_counter()
        out = fn(*args)
        dt = self.perception_charge_s or time.perf_counter() - w0
        self.arm.wait(dt)
        self.perception_s += dt
        self._mark = time.perf_counter()
        return out

    def planning(self) -> None:
        """Charge the compute since the arm last acted (or the fixed charge) as planning."""
        now = time.perf_counter()
        dt = now - self._mark if self.planning_charge_s is None else self.planning_charge_s
        self._mark = now
        if self.charge_planning and dt > 0.0:
            self.arm.wait(dt)
            self.planning_s += dt
            self._mark = time.perf_counter()

    def acted(self) -> None:
        """The arm finished a command: planning time counts from now."""
        self._mark = time.perf_counter()


class ClockedArm:
    """An :class:`ArmInterface` that charges the planning compute to ``clock`` before every
    trajectory and gripper command of ``arm``."""

    def __init__(self, arm: ArmInterface, clock: RobotClock):
        self._arm = arm
        self.clock = clock

    def joint_positions(self):
        return self._arm.joint_positions()

    def gripper_width(self) -> float:
        return self._arm.gripper_width()

    def execute(self, traj, gripper_width=None, contact: bool = False):
        self.clock.planning()
        try:
            return self._arm.execute(traj, gripper_width, contact=contact)
        finally:
            self.clock.acted()

    def move_gripper(self, width: float) -> float:
        self.clock.planning()
        try:
            return self._arm.move_gripper(width)
        finally:
            self.clock.acted()

    def wait(self, seconds: float) -> None:
        self._arm.wait(seconds)

    def time(self) -> float:
        return self._arm.time()
