"""The robot's clock, charged honestly: the arm holds still while the computer thinks.

A real cell's arm waits for every camera frame to be processed and for every motion to be
planned (IK conversion, timing, clearance checks) before it moves.  The simulated arm does
not wait by itself, so :class:`RobotClock` makes it: it charges each perception's compute time
(:meth:`RobotClock.perceive`) and the planning compute since the arm last acted
(:meth:`RobotClock.planning`, called by :class:`ClockedArm` just before each motion or
gripper command) as :meth:`ArmInterface.wait` on the robot's clock.  With a fixed charge per
frame (``perception_charge_s``) and per command (``planning_charge_s``) a seeded run is
repeatable whatever the machine's load.

A perception whose result the next motion does not wait for (``perceive(..., overlap=True)``:
a placement's check, taken where the arm retreated, while the arm goes on to the next block)
runs beside that motion, as a cell whose perception has a core of its own runs it: its compute
is not charged at once but held as *pending*; each trajectory then executed takes its duration
off it, and whatever is left is charged before the next gripper command or perception (the
decision and the camera wait for the result) or at :meth:`RobotClock.settle`.  A caller whose
overlapped result turns out to change the plan (a placement that failed its check) settles at
once: charged in full, as if the arm had waited (the cost of a move begun and turned back is
left out; such checks are rare).

Planning is pipelined: the plan of the next command starts from where the current one leaves
the arm (its commanded end, which the servos hold: :meth:`Motion.start_q
<qpcastle.supervisor.motion.Motion>`), not from what it measures, so a cell computes it while
the current trajectory or gripper command runs.  The planning compute measured after a command
is therefore charged only where it exceeds that command's duration on the robot's clock
(:attr:`RobotClock.planning_hidden_s` keeps what it hid).  A perception the plan waits for ends
the pipeline: what is planned after it (the move to the block it located) depends on its result
and is charged in full.  A plan that the command's outcome turns out to void (a protective stop,
a gripper that closed on nothing) was computed in vain beside it: nobody waited for it, and the
recovery's plan is charged as any other.

A camera frame (:meth:`RobotClock.capture`) costs the robot one frame period
(``frame_period_s``: the next frame of a camera streaming at that rate), not the simulator's
render time, which a real camera does not spend on the cell's computer.
"""

from __future__ import annotations

import time

from ..cell import ArmInterface

__all__ = ["ClockedArm", "RobotClock"]


class RobotClock:
    """Charges compute time to the robot's clock (s).

    ``perception_s`` and ``planning_s`` are what the arm waited for; ``overlapped_s`` the
    perception compute that ran beside motion (or a planning wait) and was not charged;
    ``planning_hidden_s`` the planning compute that ran beside the command before it.

    Args:
        arm: the arm whose clock is charged (its ``wait``).
        perception_charge_s: a fixed charge per perception (None: its measured compute).
        planning_charge_s: a fixed charge per arm command (None: the measured compute since
            the arm last acted).
        charge_planning: False charges no planning at all (the arm moves as soon as asked).
        frame_period_s: what a camera frame costs the robot's clock (s; a ZED2 at full
            resolution streams at 15 Hz).
    """

    def __init__(
        self,
        arm: ArmInterface,
        perception_charge_s: float | None = None,
        planning_charge_s: float | None = None,
        charge_planning: bool = True,
        frame_period_s: float = 1.0 / 15.0,
    ):
        self.arm = arm
        self.frame_period_s = frame_period_s
        self.perception_charge_s = perception_charge_s
        self.planning_charge_s = planning_charge_s
        self.charge_planning = charge_planning
        self.perception_s = 0.0
        self.planning_s = 0.0
        self.pending_s = 0.0
        self.overlapped_s = 0.0
        self.planning_hidden_s = 0.0
        self._credit = 0.0  # robot time of the last command, beside which the next plan runs
        self._mark = time.perf_counter()

    def perceive(self, fn, *args, overlap: bool = False, beside_s: float = 0.0):
        """``fn(*args)``, a perception: what was computed before it since the arm last acted
        is planning (charged first; so is a pending perception's remainder), then its own
        compute time is charged as perception, or, with ``overlap``, held as pending: the
        next motion runs while it computes (see the module's docstring).  ``beside_s`` (s):
        its frame was taken that long before the arm's last move ended (:meth:`snap`), and
        that much of its compute ran beside the move."""
        self.settle()
        self.planning()
        w0 = time.perf_counter()
        out = fn(*args)
        dt = self.perception_charge_s or time.perf_counter() - w0
        hidden = min(dt, max(0.0, float(beside_s)))
        self.overlapped_s += hidden
        dt -= hidden
        if overlap:
            self.pending_s = dt
        else:
            self.arm.wait(dt)
            self.perception_s += dt
            self._credit = 0.0  # what is planned next waits for this result
        self._mark = time.perf_counter()
        return out

    def capture(self, camera):
        """A frame from ``camera`` with the arm at rest: :meth:`snap`, and one frame period
        waited for it."""
        frame = self.snap(camera)
        self.arm.wait(self.frame_period_s)
        self.moved(self.frame_period_s)
        return frame

    def snap(self, camera):
        """A frame from ``camera`` while the arm moves: the camera streams, so the arm does
        not wait for it; the render's own compute is left out of the planning measured."""
        w0 = time.perf_counter()
        frame = camera.capture()
        self._mark += time.perf_counter() - w0
        return frame

    def kpis(self) -> dict[str, float]:
        """What the clock charged and hid (s): ``perception_s``, ``perception_overlapped_s``,
        ``planning_s``, ``planning_hidden_s``."""
        return {
            "perception_s": self.perception_s,
            "perception_overlapped_s": self.overlapped_s,
            "planning_s": self.planning_s,
            "planning_hidden_s": self.planning_hidden_s,
        }

    def moved(self, duration_s: float) -> None:
        """``duration_s`` (s) of the robot's clock went by (a trajectory ran, or the arm
        waited for planning): a pending perception computed beside it."""
        done = min(self.pending_s, max(0.0, float(duration_s)))
        self.pending_s -= done
        self.overlapped_s += done

    def settle(self) -> None:
        """Charge what is left of a pending perception (its result is needed now)."""
        if self.pending_s > 0.0:
            self.arm.wait(self.pending_s)
            self.perception_s += self.pending_s
            self.pending_s = 0.0

    def planning(self) -> None:
        """Charge the compute since the arm last acted (or the fixed charge) as planning,
        less what of it ran beside the last command (its duration; see the module's
        docstring)."""
        now = time.perf_counter()
        dt = now - self._mark if self.planning_charge_s is None else self.planning_charge_s
        self._mark = now
        if not self.charge_planning or dt <= 0.0:
            return
        hidden = min(dt, self._credit)
        self._credit -= hidden
        self.planning_hidden_s += hidden
        dt -= hidden
        if dt > 0.0:
            self.arm.wait(dt)
            self.moved(dt)  # a pending perception computes on while the arm waits
            self.planning_s += dt
            self._mark = time.perf_counter()

    def acted(self, busy_s: float = 0.0) -> None:
        """The arm finished a command that took ``busy_s`` (s) of the robot's clock: planning
        time counts from now, and the next plan, computed beside that command, is charged
        only beyond ``busy_s``."""
        self._credit = max(0.0, float(busy_s))
        self._mark = time.perf_counter()


class ClockedArm:
    """An :class:`ArmInterface` that charges the planning compute to ``clock`` before every
    trajectory and gripper command of ``arm``."""

    def __init__(self, arm: ArmInterface, clock: RobotClock):
        self._arm = arm
        self.clock = clock
        #: how long the last gripper command took (s), without the charges waited before it
        self.gripper_s = 0.0

    def joint_positions(self):
        return self._arm.joint_positions()

    def gripper_width(self) -> float:
        return self._arm.gripper_width()

    def execute(self, traj, gripper_width=None, contact: bool = False):
        self.clock.planning()
        t0 = self._arm.time()
        try:
            out = self._arm.execute(traj, gripper_width, contact=contact)
            self.clock.moved(out.duration_s)
            return out
        finally:
            self.clock.acted(self._arm.time() - t0)

    def move_gripper(self, width: float) -> float:
        self.clock.settle()
        self.clock.planning()
        t0 = self._arm.time()
        try:
            return self._arm.move_gripper(width)
        finally:
            self.gripper_s = self._arm.time() - t0
            self.clock.acted(self.gripper_s)

    def wait(self, seconds: float) -> None:
        self._arm.wait(seconds)

    def time(self) -> float:
        return self._arm.time()
