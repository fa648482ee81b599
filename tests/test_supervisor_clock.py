"""The robot's clock: compute charged as waits, a placement's check computed beside the next
move (seconds of the robot's clock, with fixed charges)."""

from dataclasses import dataclass

import pytest

from qpcastle.supervisor.clock import ClockedArm, RobotClock


@dataclass
class _Out:
    duration_s: float


class _Arm:
    """An arm whose trajectories are their durations (s) and whose clock only waits and moves."""

    def __init__(self):
        self.t = 0.0

    def execute(self, traj, gripper_width=None, contact=False):
        self.t += traj
        return _Out(traj)

    def move_gripper(self, width):
        self.t += 0.25
        return width

    def wait(self, seconds):
        self.t += seconds

    def time(self):
        return self.t

    def joint_positions(self):
        return None

    def gripper_width(self):
        return 0.0


def _clocked(charge: float = 0.5):
    arm = _Arm()
    clock = RobotClock(arm, perception_charge_s=charge, charge_planning=False)
    return arm, clock, ClockedArm(arm, clock)


def test_a_perception_the_next_move_does_not_wait_for_runs_beside_it():
    arm, clock, clocked = _clocked(0.5)
    assert clock.perceive(lambda: "seen", overlap=True) == "seen"
    assert arm.t == 0.0  # nothing charged yet
    clocked.execute(2.0)  # the next move is longer than the perception
    clocked.move_gripper(0.03)
    assert arm.t == pytest.approx(2.25)
    assert clock.perception_s == 0.0 and clock.overlapped_s == pytest.approx(0.5)


def test_what_a_short_move_leaves_of_it_is_charged_before_the_gripper_acts():
    arm, clock, clocked = _clocked(0.5)
    clock.perceive(lambda: None, overlap=True)
    clocked.execute(0.2)
    clocked.move_gripper(0.03)  # waits the 0.3 s left first
    assert arm.t == pytest.approx(0.2 + 0.3 + 0.25)
    assert clock.perception_s == pytest.approx(0.3) and clock.overlapped_s == pytest.approx(0.2)


def test_a_perception_after_it_or_a_settle_charges_the_rest():
    arm, clock, clocked = _clocked(0.5)
    clock.perceive(lambda: None, overlap=True)
    clock.perceive(lambda: None)  # one camera, one perception at a time
    assert arm.t == pytest.approx(1.0) and clock.perception_s == pytest.approx(1.0)
    clock.perceive(lambda: None, overlap=True)
    clock.settle()  # the result changes the plan: the arm waited for it
    clocked.execute(2.0)
    assert arm.t == pytest.approx(3.5) and clock.overlapped_s == 0.0


class _SlowCamera:
    """A camera whose frames take 0.2 s of compute to render."""

    def capture(self):
        import time

        time.sleep(0.2)
        return "frame"


def test_a_frame_costs_a_frame_period_not_its_render():
    arm = _Arm()
    clock = RobotClock(arm, perception_charge_s=0.5, frame_period_s=1.0 / 15.0)
    clocked = ClockedArm(arm, clock)
    assert clock.capture(_SlowCamera()) == "frame"
    clocked.execute(1.0)  # the planning measured before it leaves the render out
    assert arm.t == pytest.approx(1.0 + 1.0 / 15.0, abs=0.05)
    assert clock.planning_s < 0.05


def _planned(charge: float):
    """An arm and its clock charging ``charge`` s of planning per command, perception 0.5 s."""
    arm = _Arm()
    clock = RobotClock(arm, perception_charge_s=0.5, planning_charge_s=charge)
    return arm, clock, ClockedArm(arm, clock)


def test_the_next_move_is_planned_while_the_arm_moves():
    arm, clock, clocked = _planned(0.3)
    clocked.execute(1.0)  # the first plan: nothing ran before it
    assert arm.t == pytest.approx(1.3) and clock.planning_s == pytest.approx(0.3)
    clocked.execute(1.0)  # planned beside the 1 s move before it
    clocked.move_gripper(0.03)  # and the gripper's plan beside that move
    assert arm.t == pytest.approx(1.3 + 1.0 + 0.25)
    assert clock.planning_s == pytest.approx(0.3)
    assert clock.planning_hidden_s == pytest.approx(0.6)


def test_planning_longer_than_the_move_before_it_is_charged_beyond_it():
    arm, clock, clocked = _planned(0.4)
    clocked.move_gripper(0.03)  # 0.4 s charged, then 0.25 s closing
    clocked.execute(1.0)  # 0.25 s of its plan ran beside the gripper, 0.15 s waited
    assert arm.t == pytest.approx(0.4 + 0.25 + 0.15 + 1.0)
    assert clock.planning_s == pytest.approx(0.55)
    assert clocked.gripper_s == pytest.approx(0.25)  # the gripper's own time, no charge


def test_a_move_planned_from_what_the_camera_saw_waits_for_its_plan():
    arm, clock, clocked = _planned(0.3)
    clocked.execute(1.0)
    clock.perceive(lambda: "located")  # its plan (0.3 s) ran beside the move
    clocked.execute(1.0)  # planned from the perception's result: charged in full
    assert arm.t == pytest.approx(0.3 + 1.0 + 0.5 + 0.3 + 1.0)
    assert clock.planning_s == pytest.approx(0.6) and clock.planning_hidden_s == pytest.approx(0.3)
