"""The skills' plan step is pure: on hand-built observations, with an arm that only reports
standing at home (and fails the test if anything asks it to move), each plan says where the
gripper goes and what it leaves, or refuses with a reason."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from motion_helpers import qp_motion

from qpcastle.model import RobotModel
from qpcastle.model.blocks import BLOCK_CLASSES
from qpcastle.perception.types import BlockObservation
from qpcastle.sim.world import World
from qpcastle.supervisor.motion import ProtectiveStop
from qpcastle.supervisor.skills import (
    Missed,
    PickPlan,
    Refusal,
    Skills,
    SkillSettings,
    Slide,
    TurnPlan,
    Unreachable,
    attempt,
    plan_pick,
    plan_slide,
    plan_turn,
    reorientation_plans,
)
from qpcastle.supervisor.skills.geometry import centre_xy

ROBOT = RobotModel()
TABLE = ROBOT.workcell.table
Z0 = TABLE.top_z


class _StillArm:
    """An arm standing at home that must not move: any motion fails the test."""

    def joint_positions(self) -> np.ndarray:
        return World.Q_HOME.copy()

    def gripper_width(self) -> float:
        return 0.085

    def time(self) -> float:
        return 0.0

    def execute(self, *a, **k):
        raise AssertionError("a plan moved the arm")

    def move_gripper(self, width: float) -> float:
        raise AssertionError("a plan moved the gripper")

    def wait(self, seconds: float) -> None:
        raise AssertionError("a plan waited")


@pytest.fixture(scope="module")
def ctx() -> Skills:
    motion = qp_motion(ROBOT, _StillArm())
    return Skills(motion, ROBOT.workcell, SkillSettings(), 0.085)


def _seen(cls: str, face: str, xy, yaw: float) -> BlockObservation:
    f = BLOCK_CLASSES[cls].resting_face(face)
    T = pin.SE3(pin.utils.rotate("z", yaw) @ f.R_face, np.r_[xy, Z0 + f.height])
    return BlockObservation(cls, face, T, 1.0, 1.0, 1.0, 0.0, 0)


def _deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle (deg) between two vectors."""
    c = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.rad2deg(np.arccos(np.clip(c, -1.0, 1.0))))


def test_an_upright_block_in_reach_is_picked_from_straight_above_its_centre(ctx):
    obs = _seen("X1-Y2-Z2", "upright", (0.40, 0.55), 0.2)
    plan = plan_pick(ctx, obs)
    assert isinstance(plan, PickPlan) and plan.poses
    T = plan.poses[0]
    off_mm = np.linalg.norm(T.translation[:2] - centre_xy(obs)) * 1e3
    assert off_mm < 1.0, f"grasp {off_mm:.2f} mm off the block's centre"
    assert _deg(T.rotation[:, 2], np.array([0.0, 0.0, -1.0])) < 1.0  # tool axis straight down
    assert T.translation[2] > obs.T_world_block.translation[2]  # above the block's bottom
    assert plan.descent == 0.0  # upright on the table: no slow line
    # across the block's 31 mm, the pads' closing axis horizontal
    assert plan.grasp.width * 1e3 == pytest.approx(31.0, abs=1.0)
    assert abs(np.rad2deg(np.arcsin(T.rotation[2, 0]))) < 1.0


def test_a_block_on_the_build_is_picked_with_its_pads_above_the_studs_beside_it(ctx):
    """An X1-Y1-Z2 on a corner stud of an X2-Y2-Z2 keep (its bottom 37.5 mm up): the keep's
    free studs stand 19.5 mm above its top in the cells beside the block, 3.3 mm from its
    faces, less than a pad's 4 mm.  The pads' lower edges (12 mm below the tcp) come at
    least 2 mm above those studs; the same block on the table is held at the middle of its
    57 mm, stud included (the pads' lower edges 16.5 mm up, among the studs of a block below
    if it stood on one)."""
    on_table = _seen("X1-Y1-Z2", "upright", (0.60, 0.55), 0.3)
    up = 0.0375
    T = on_table.T_world_block
    on_keep = BlockObservation(
        "X1-Y1-Z2", "upright", pin.SE3(T.rotation, T.translation + [0, 0, up]), 1.0, 1.0,
        1.0, 0.0, 0,
    )  # fmt: skip
    low = plan_pick(ctx, on_table).poses[0].translation[2] - 0.012 - Z0
    high = plan_pick(ctx, on_keep).poses[0].translation[2] - 0.012 - (Z0 + up)
    assert low * 1e3 == pytest.approx(57.0 / 2 - 12.0, abs=0.5)  # mid-height on the table
    assert high * 1e3 >= 19.5 + 2.0 - 0.1  # above the studs beside it on the keep
    assert high * 1e3 <= 37.5 - 12.0 + 0.1  # the pads still hold 12 mm of its faces


def test_a_pick_for_a_design_target_closes_along_the_axis_its_place_holds_it_by(ctx):
    """An X1-Y2-Z2 to be put down at a yaw of 90 degrees, held by a grip closing along world
    x there: that is the block's y axis (its 63 mm), so the pick closes across 63 mm, not the
    31 mm it would choose alone.  A square class may be held either way."""
    from qpcastle.supervisor.planner import Target

    at = pin.SE3(pin.utils.rotate("z", np.pi / 2), np.array([0.80, 0.62, Z0]))
    t = Target(0, "X1-Y2-Z2", at, (), "t", grip_yaws=(0.0,))
    assert t.grip_axes() == (1,)
    assert Target(0, "X2-Y2-Z2", at, (), "t", grip_yaws=(0.0,)).grip_axes() == (0, 1)
    obs = _seen("X1-Y2-Z2", "upright", (0.40, 0.55), 0.2)
    alone = plan_pick(ctx, obs)
    along = plan_pick(ctx, obs, axes=t.grip_axes())
    assert alone.grasp.width * 1e3 == pytest.approx(31.0, abs=1.0)
    assert along.grasp.width * 1e3 == pytest.approx(63.0, abs=1.0)
    y = obs.T_world_block.rotation[:, 1]
    assert (
        _deg(along.poses[0].rotation[:, 0], y) < 1.0
        or _deg(-along.poses[0].rotation[:, 0], y) < 1.0
    )


def test_a_block_out_of_reach_is_refused_before_the_arm_moves(ctx):
    far = _seen("X1-Y2-Z2", "upright", (2.0, 0.55), 0.2)
    plan = plan_pick(ctx, far)
    assert isinstance(plan, Refusal) and plan.skill == "pick"
    assert "reachable" in plan.reason
    with pytest.raises(Unreachable, match="reachable"):  # the facade raises it, as before
        ctx.pick(far)


def test_a_turn_plan_predicts_an_upright_landing_on_the_table(ctx):
    obs = _seen("X1-Y2-Z2", "side_x+", (0.45, 0.60), 0.3)
    turn = reorientation_plans(BLOCK_CLASSES["X1-Y2-Z2"], obs.T_world_block.rotation)[0][0]
    assert turn.face == "upright"
    plan = plan_turn(ctx, obs, turn)
    assert isinstance(plan, TurnPlan) and plan.options
    lo, hi = np.array(TABLE.min_xy), np.array(TABLE.max_xy)
    inside_mm = 1e3 * min((plan.landing - lo).min(), (hi - plan.landing).min())
    assert inside_mm > 10.0, f"lands {inside_mm:.1f} mm inside the table's edge"
    moved = plan.T_after.translation[:2] - obs.T_world_block.translation[:2]
    moved_mm = 1e3 * np.linalg.norm(moved)
    assert moved_mm < 50.0  # put down about where it lay
    assert _deg(plan.T_after.rotation[:, 2], np.array([0.0, 0.0, 1.0])) < 1.0  # upright
    assert abs(plan.T_after.translation[2] - Z0) * 1e3 < 1.0  # its bottom on the table


def test_a_slide_plan_pushes_a_block_by_the_box_away_from_it(ctx):
    """A small block on its side 67 mm from the box at the table's near end, out of every
    grasp: the slide pushes it away from the box, along +y."""
    obs = _seen("X1-Y1-Z2", "side_x+", (0.0584, 0.2461), np.deg2rad(-29.5))
    plan = plan_slide(ctx, obs)
    assert isinstance(plan, Slide)
    assert plan.d[1] > 0.9 and abs(plan.d[2]) < 1e-12
    moved = plan.T_after.translation - obs.T_world_block.translation
    assert np.linalg.norm(moved) * 1e3 == pytest.approx(60.0, abs=0.1)
    assert _deg(plan.T_after.rotation[:, 2], obs.T_world_block.rotation[:, 2]) < 1e-6
    assert _deg(plan.T_start.rotation[:, 2], np.array([0.0, 0.0, -1.0])) < 1.0  # tool down
    travel = (plan.T_end.translation - plan.T_start.translation) @ plan.d
    assert travel * 1e3 == pytest.approx(68.0, abs=0.1)  # push_gap, then the 60 mm
    assert plan.T_start.translation[1] < obs.T_world_block.translation[1]  # on the box's side


def test_an_upright_block_hugging_the_box_is_moved_by_a_grasp_tilted_away_from_it(ctx):
    """An upright X1-Y1-Z2 15 mm from the box (its far side at y = 0.155): no vertical grasp
    keeps the housing off the box, so the pick is refused; a relocation's pick (not strict)
    tilts the grasp 20-40 deg about its closing axis, which lies along the box, the tool
    axis turned toward the box (the housing leaning away), the open pads 12 mm or more off
    the box and above the table."""
    from qpcastle.supervisor.skills.turn import fingertips

    obs = _seen("X1-Y1-Z2", "upright", (0.20, 0.186), 0.0)
    assert isinstance(plan_pick(ctx, obs), Refusal)
    plan = plan_pick(ctx, obs, strict=False)
    assert isinstance(plan, PickPlan) and plan.poses
    box_far_y = ROBOT.workcell.box.center[1] + 0.5 * ROBOT.workcell.box.size[1]
    for T in plan.poses:
        tilt = _deg(T.rotation[:, 2], np.array([0.0, 0.0, -1.0]))
        assert 19.0 < tilt < 41.0
        assert abs(T.rotation[1, 0]) < 0.02  # closing along the box (world x)
        assert T.rotation[1, 2] < 0.0  # the tool axis toward the box: the housing away
        tips = fingertips(T, plan.grasp.width + ctx.s.open_margin)
        assert (tips[:, 1].min() - box_far_y) * 1e3 >= 12.0
        assert (tips[:, 2].min() - Z0) * 1e3 >= 4.9


def test_a_failure_on_the_robot_comes_back_as_a_result_through_attempt(ctx):
    def missed(ctx, plan):
        raise Missed("the gripper closed on nothing")

    def stopped(ctx, plan):
        raise ProtectiveStop("lag")

    failed = attempt(missed, ctx, None)
    assert failed.status == "failed" and failed.pose_after is None
    assert failed.reason == "the gripper closed on nothing"
    assert attempt(stopped, ctx, None).status == "stopped"
