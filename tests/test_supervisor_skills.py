"""Skills that sense through the gripper and the physics: squaring an askew grasp by the width
the gripper reports, and tipping a flat block lying on its long side over with a push."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import yaml
from motion_helpers import qp_motion

from qpcastle.model import RobotModel
from qpcastle.model.block_mesh import surface_points
from qpcastle.model.blocks import BLOCK_CLASSES
from qpcastle.model.mjcf import quat_wxyz
from qpcastle.perception.types import BlockObservation
from qpcastle.run import RunOptions, run_task
from qpcastle.sim import World
from qpcastle.sim.robot_io import SimArm
from qpcastle.sim.scenes import (
    Scene,
    SceneBlock,
    classify_posture,
    resting_pose,
    scene_world,
    settle,
)
from qpcastle.sim.truth import block_poses
from qpcastle.supervisor.clearance import Obstacle
from qpcastle.supervisor.skills import (
    Missed,
    SkillError,
    Skills,
    SkillSettings,
    StillHeld,
    Unreachable,
    askew_angle,
    askew_width,
    reorientation_plans,
    tipping_turns,
)
from qpcastle.supervisor.skills import pick as pick_mod
from qpcastle.supervisor.skills.base import Refusal
from qpcastle.supervisor.skills.geometry import above_table, lifted
from qpcastle.supervisor.skills.grip import within_reach
from qpcastle.supervisor.skills.pick import both_ways, grasp_plans
from qpcastle.supervisor.skills.turn import put_down, turned_up
from qpcastle.traj.settings import load_traj_settings

ROBOT = RobotModel()
Z0 = ROBOT.workcell.table.top_z


@pytest.mark.parametrize("deg", [2.0, 5.0, 8.0, 12.0])
def test_askew_angle_from_the_reported_width(deg):
    """Pads 22 mm wide on the faces of a 31 mm block turned by theta touch them with their
    edges: they stand (31 + 22 sin theta) / cos theta apart."""
    t = np.deg2rad(deg)
    reported = (0.031 + 0.022 * np.sin(t)) / np.cos(t)
    assert abs(np.rad2deg(askew_angle(reported, 0.031)) - deg) < 0.2
    assert askew_angle(0.0305, 0.031) == 0.0
    assert askew_width(0.031, t) == pytest.approx(reported)


def _skills(world: World | None = None) -> Skills:
    world = World(ROBOT) if world is None else world
    motion = qp_motion(ROBOT, SimArm(world))
    return Skills(motion, ROBOT.workcell, SkillSettings(), world.gripper.open_width)


def _lying(cls: str, face: str, xy, yaw: float) -> BlockObservation:
    f = BLOCK_CLASSES[cls].resting_face(face)
    T = pin.SE3(pin.utils.rotate("z", yaw) @ f.R_face, np.r_[xy, Z0 + f.height])
    return BlockObservation(cls, face, T, 1.0, 1.0, 1.0, 0.0, 0)


def test_push_plan_tips_a_flat_block_over_its_open_side():
    sk = _skills()
    obs = _lying("X1-Y4-Z1", "tilted_2", (0.55, 0.72), 0.4)
    push = sk.push_plan(obs)
    zb = obs.T_world_block.rotation[:, 2]
    d = -zb[:2] / np.linalg.norm(zb[:2])
    assert np.allclose(push.d[:2], d, atol=1e-9)  # from the studs toward the open bottom
    start, end = push.T_start.translation, push.ways[-1].translation
    travel = (end - start)[:2] @ d
    assert 0.02 < travel < 0.08  # m: past the tipping point, short of where it lands
    assert np.linalg.norm(np.cross(np.r_[d, 0.0], end - start)[2]) < 1e-6  # along d only
    z_after = push.T_after.rotation[:, 2]
    assert z_after[2] > np.cos(np.deg2rad(10.0))  # predicted upright
    assert abs(push.T_after.translation[2] - Z0) < 0.002  # on the table


def test_push_plan_refuses_a_block_that_would_slide():
    """X1-Y3-Z2 on its side: centre of mass 1.04 push heights behind the pivot (> mu = 1)."""
    sk = _skills()
    with pytest.raises(SkillError, match="slide"):
        sk.push_plan(_lying("X1-Y3-Z2", "side_x+", (0.55, 0.72), 0.4))


def _config(tmp_path, blocks):
    sp = tmp_path / "scene.yaml"
    sp.write_text(yaml.safe_dump({"kind": "single", "blocks": blocks}))
    p = tmp_path / "run.yaml"
    p.write_text(
        yaml.safe_dump({"seed": 0, "task": {"kind": "single"}, "scene": {"file": str(sp)}})
    )
    return p


def _run(tmp_path, cfg):
    return run_task(
        RunOptions(
            config=str(cfg), out=str(tmp_path / "out"), video=False, quiet=True, perception_s=0.5
        )
    )


def test_flat_block_on_its_long_side_is_pushed_over_then_placed(tmp_path):
    blocks = [{"class": "X1-Y4-Z1", "posture": "tilted_3", "xy": [0.55, 0.75], "yaw": 2.0}]
    rep, code = _run(tmp_path, _config(tmp_path, blocks))
    assert code == 0, rep.to_dict()
    sc = rep.score
    assert sc["placed_ok"] == sc["required"] == 1
    assert sc["max_pos_err_mm"] <= 5.0 and sc["max_yaw_err_deg"] <= 5.0
    events = (tmp_path / "out" / "events.jsonl").read_text()
    assert "tip-over push" in events


def test_a_lying_block_out_of_reach_by_the_box_is_pushed_away_then_turned_and_placed(tmp_path):
    """Castle 143's X1-Y1-Z2 (see the slide push test below), alone: it can be neither
    relocated nor turned where it lies; pushed away from the box, it is, and it is placed."""
    blocks = [{"class": "X1-Y1-Z2", "posture": "side_x+", "xy": [0.080, 0.234], "yaw": -0.515}]
    rep, code = _run(tmp_path, _config(tmp_path, blocks))
    assert code == 0, rep.to_dict()
    assert rep.score["placed_ok"] == 1 and rep.score["max_pos_err_mm"] <= 5.0
    events = (tmp_path / "out" / "events.jsonl").read_text()
    assert events.count("away from the box") == 1


@pytest.mark.parametrize("deg", [7.0, 14.0])
def test_an_askew_grasp_is_squared_before_the_place(tmp_path, monkeypatch, deg):
    """The camera's yaw is made ``deg`` wrong at the pick: the pads hold the small square
    block askew, the width says so, and the regrasp squares it (placed within 3 deg).  At 14
    deg (castle 110) the pads stand about 37 mm apart on the 31 mm block, beyond the 5 mm of
    the width check: still squared, not failed."""
    original = Skills.pick
    calls = {"square": 0}
    square = pick_mod.square_up

    def pick(self, obs, strict=True, across=None, plan=None):
        if strict and obs.face == "upright" and calls["square"] == 0:
            T = obs.T_world_block
            R = pin.utils.rotate("z", np.deg2rad(deg)) @ T.rotation
            obs = BlockObservation(
                obs.class_name, obs.face, pin.SE3(R, T.translation), 1, 1, 1, 0, 0
            )
            plan = None  # planned again from the wrong yaw
        return original(self, obs, strict, across, plan)

    def spy(*a, **k):
        calls["square"] += 1
        return square(*a, **k)

    monkeypatch.setattr(Skills, "pick", pick)
    monkeypatch.setattr(pick_mod, "square_up", spy)
    blocks = [{"class": "X1-Y1-Z2", "posture": "upright", "xy": [0.30, 0.62], "yaw": 0.3}]
    rep, code = _run(tmp_path, _config(tmp_path, blocks))
    assert calls["square"] >= 1
    assert code == 0, rep.to_dict()
    assert rep.score["placed_ok"] == 1
    assert rep.score["max_yaw_err_deg"] <= 3.0


def _settled_face(cls: str, R: np.ndarray) -> str:
    """Put a block with orientation R 1 mm above the table, at rest; its face after 1.5 s."""
    low = float((surface_points(BLOCK_CLASSES[cls], 0.002) @ R.T)[:, 2].min())
    p = np.array([0.55, 0.75, Z0 - low + 0.001])
    world = scene_world(
        Scene("towers", None, (SceneBlock(cls, "leaning", p, quat_wxyz(R)),), False), ROBOT
    )
    world.step(int(1.5 / world.model.opt.timestep))
    return classify_posture(BLOCK_CLASSES[cls], next(iter(block_poses(world).values())).rotation)


def test_an_upside_down_long_flat_block_is_turned_onto_its_leaning_end():
    """An X1-Y4-Z1 stood exactly on its end topples back upside down (its centre of mass is
    on the stud side of the end face); its end face leans 8 deg onto a stud rim, and the
    first turn of the plan from upside down goes onto that face (81.7 deg, not 90), where it
    stays."""
    cls = "X1-Y4-Z1"
    block = BLOCK_CLASSES[cls]
    R0 = block.resting_face("upside_down").R_face
    first = reorientation_plans(block, R0)[0][0]
    assert first.axis == 0 and first.face in ("tilted_0", "tilted_1")
    assert 80.0 < abs(np.rad2deg(first.angle)) < 84.0
    R1 = pin.exp3(R0[:, 0] * first.angle) @ R0
    assert _settled_face(cls, R1) == first.face
    R90 = pin.exp3(R0[:, 0] * np.sign(first.angle) * np.pi / 2) @ R0
    assert _settled_face(cls, R90) == "upside_down"


@pytest.mark.parametrize(
    "cls, face",
    [
        ("X1-Y2-Z2-CHAMFER", "tilted_0"),
        ("X1-Y2-Z2-TWINFILLET", "tilted_0"),
        ("X1-Y2-Z2-TWINFILLET", "tilted_1"),
        ("X1-Y3-Z2-FILLET", "tilted_0"),
        ("X2-Y2-Z2-FILLET", "tilted_0"),
    ],
)
def test_a_tipping_turn_leaves_a_block_on_its_slope_where_it_settles_upright(cls, face):
    """Every resting face with no short turn sequence: the first tipping turn, about the
    block's centre of mass, put down 1 mm above the table: it settles upright (MuJoCo).  An
    X2-Y2-Z2-FILLET on its fillet turned only a quarter (its centre of mass 0.3 mm past the
    edge it lands on) falls back onto the fillet (towers 143: six such turns, then failed):
    its tip turns further."""
    block = BLOCK_CLASSES[cls]
    R0 = block.resting_face(face).R_face
    tip = tipping_turns(block, R0)[0]
    a = R0[:, tip.axis]
    a = np.r_[a[:2], 0.0] / np.linalg.norm(a[:2])
    assert _settled_face(cls, pin.exp3(a * tip.angle) @ R0) == "upright"
    quarter = pin.exp3(a * np.sign(tip.angle) * np.pi / 2) @ R0
    if cls == "X2-Y2-Z2-FILLET":
        assert 95.0 <= abs(np.rad2deg(tip.angle)) <= 105.0
        assert _settled_face(cls, quarter) == face
    else:  # the quarter tip, as before
        assert abs(np.rad2deg(tip.angle)) == pytest.approx(90.0)


def test_a_grasp_that_closes_on_nothing_is_a_miss():
    """No block where the camera said: pads closing across the block's x or y reach the
    commanded width; a turn, a pick and a relocation raise :class:`Missed`, the gripper left
    open.  (Before, a turn or a relocation went on with anything over 8 mm between the
    pads.)"""
    sk = _skills()
    lying = _lying("X1-Y2-Z2", "side_x+", (0.45, 0.60), 0.3)
    turn = reorientation_plans(BLOCK_CLASSES["X1-Y2-Z2"], lying.T_world_block.rotation)[0][0]
    with pytest.raises(Missed):
        sk.turn(lying, turn)
    assert sk.motion.arm.gripper_width() > turn.width
    with pytest.raises(Missed):
        sk.pick(_lying("X1-Y2-Z2", "upright", (0.40, 0.55), 0.2))
    with pytest.raises(Missed):
        sk.relocate(lying, np.array([0.30, 0.60]))


def test_a_gripper_that_still_holds_a_block_is_not_empty():
    """Closed after a release, the pads meet (under 3 mm apart); with a block between them
    they stop on it: :class:`StillHeld` (towers 147: a block rode home on an open finger,
    hidden from the camera, and the run reported a clear table)."""
    up = _lying("X1-Y2-Z2", "upright", (0.45, 0.60), 0.3)
    block = SceneBlock(
        "X1-Y2-Z2", "upright", up.T_world_block.translation, quat_wxyz(up.T_world_block.rotation)
    )
    world = scene_world(Scene("single", None, (block,), settled=False), ROBOT, drop_height=0.001)
    settle(world)
    sk = _skills(world)
    sk.pick(up)
    with pytest.raises(StillHeld, match="closes at 3[01]"):
        sk.check_empty()
    assert sk.motion.arm.gripper_width() > 0.025  # left as it was: the block still held
    sk.motion.gripper(sk.open_width)  # dropped from the lift
    T = sk.motion.tcp_pose()
    sk.motion.line(pin.SE3(T.rotation, T.translation + np.array([0.0, 0.0, 0.10])))
    sk.check_empty()  # nothing between the pads any more
    assert sk.motion.arm.gripper_width() == pytest.approx(sk.open_width, abs=0.002)


def test_a_fillet_block_on_its_side_is_turned_about_its_studs_on_its_stud_row(tmp_path):
    """An X1-Y3-Z2-FILLET on its side turns only about its stud axis (across its length it
    is too wide): the pads hold it on its stud cap, not on the fillet's slope (held at its
    centre, the pad slid off the slope six times running); it stands on its end, then
    turns upright and is placed."""
    blocks = [{"class": "X1-Y3-Z2-FILLET", "posture": "side_x+", "xy": [0.56, 0.67], "yaw": 0.3}]
    rep, code = _run(tmp_path, _config(tmp_path, blocks))
    assert code == 0, rep.to_dict()
    assert rep.score["placed_ok"] == 1 and rep.score["max_yaw_err_deg"] <= 5.0
    events = (tmp_path / "out" / "events.jsonl").read_text()
    assert events.count("about z") == 1  # one turn about the studs, not repeated


def test_push_plan_refuses_to_tip_a_block_off_the_table():
    """An X1-Y4-Z1 standing on its end 3.5 cm from the table's edge, its open bottom toward
    the edge: tipped over it would land 12 cm long across the edge; in the middle of the
    table the same push is planned."""
    sk = _skills()
    yaw = np.pi / 2  # the push direction (its -z) points to -x, toward the edge at x = 0
    with pytest.raises(SkillError, match="off the table"):
        sk.push_plan(_lying("X1-Y4-Z1", "tilted_0", (0.035, 0.40), yaw))
    push = sk.push_plan(_lying("X1-Y4-Z1", "tilted_0", (0.45, 0.60), yaw))
    assert push.d[0] < -0.99


@pytest.mark.parametrize(
    "from_z, to_z, rise, land",
    [(0.0, 0.0375, 0.0, 0.025), (0.0375, 0.0, 0.025, 0.0), (0.0, 0.0, 0.0, 0.0)],
)
def test_a_block_goes_onto_and_off_studs_on_vertical_lines(from_z, to_z, rise, land):
    """A place transfer lands on a 25 mm vertical line onto blocks (their 19.5 mm studs enter
    its cells) and rises on one off the blocks it was picked from; on the table, neither."""
    from types import SimpleNamespace

    from qpcastle.supervisor.skills import Held

    got = {}

    class Motion_:
        traj = load_traj_settings()
        arm = SimpleNamespace(gripper_width=lambda: 0.031, time=lambda: 0.0)

        def goal_configuration(self, T, q_ref=None, clearance=None):
            return np.zeros(6)  # every pose within reach

        def transfer(self, cands, carried=None, rise=0.0, land=0.0, skip=None):
            got.update(rise=rise, land=land, skip=skip)
            return cands[0]

        def gripper(self, w):
            return w

        def tcp_pose(self):
            return pin.SE3.Identity()

        def line(self, T, *a, **k):
            pass

    skills = Skills(Motion_(), ROBOT.workcell, SkillSettings(), 0.085)
    seen = BlockObservation(
        "X1-Y1-Z2", "upright", pin.SE3(np.eye(3), np.array([0.5, 0.6, Z0 + from_z])), 1, 1, 1, 0, 0
    )
    source = Obstacle.of_block("X1-Y1-Z2", seen.T_world_block)
    held = Held(
        "X1-Y1-Z2", pin.SE3.Identity(), 0.031, above_table(skills, seen.T_world_block), source
    )
    skills.place(held, pin.SE3(np.eye(3), np.array([0.8, 0.62, Z0 + to_z])))
    skip = got.pop("skip")
    assert got == {"rise": rise, "land": land}
    # The transfer's clearance leaves out the block itself where it was seen, and only it: a
    # block of the same class 40 mm beside it still counts.
    beside = Obstacle.of_block(
        "X1-Y1-Z2", pin.SE3(np.eye(3), seen.T_world_block.translation + np.array([0.04, 0.0, 0.0]))
    )
    assert skip(source) and not skip(beside)


def _housing_hits(sk: Skills, obs: BlockObservation, turn, option, ob: Obstacle) -> bool:
    """Whether the flange's housing box (0.13 x 0.06 x 0.09 m, 0.06-0.15 m behind the tcp),
    sampled 10 mm apart, passes over ``ob`` below its top on any leg of the turn ``option``."""
    from qpcastle.supervisor.clearance import Carried, clears
    from qpcastle.traj.paths import LinePath

    g = [np.linspace(-0.065, 0.065, 14), np.linspace(-0.03, 0.03, 7), np.linspace(-0.15, -0.06, 10)]
    box = Carried(np.array(np.meshgrid(*g)).reshape(3, -1).T)
    T_pre, T, theta, x = option
    T_up = turned_up(sk, T, x, theta, obs)
    T_down, back = put_down(sk, T_up, T.inverse() * obs.T_world_block, obs, turn.width)
    for a, b in ((T_pre, T), (T, T_up), (T_up, T_down), (T_down, back)):
        _, poses = LinePath(a, b).sample(0.005, 0.05, 0.1)
        if not clears(poses, box, [ob], 0.0, 0.0):
            return True
    return False


@pytest.mark.parametrize("yaw, hazard", [(1.108, True), (0.0, False)])
def test_a_turn_keeps_the_housing_off_a_block_stood_on_its_end(yaw, hazard):
    """Castle 125: turning an upside-down X1-Y1-Z2 0.13 m from an X1-Y4-Z2 stood on its end
    (127 mm tall, as the supervisor knew it), the housing hit that one on the put-down and
    knocked it off the table.  Turned that way, both grasps of the turn pass over the tall
    block: with it known, none is offered; turned another way the turn stays."""
    sk = _skills()
    axes = np.array([[0.9672, 0.2539], [-0.2539, 0.9672]])
    tall = Obstacle(np.array([0.0524, 0.6161]), axes, np.array([0.0155, 0.0285]), 0.993)
    obs = _lying("X1-Y1-Z2", "upside_down", (0.178, 0.589), yaw)
    turn = reorientation_plans(BLOCK_CLASSES["X1-Y1-Z2"], obs.T_world_block.rotation, 0.075)[0][0]
    free = sk.turn_poses(obs, turn)
    assert free and [_housing_hits(sk, obs, turn, o, tall) for o in free] == [hazard] * len(free)
    sk.motion.obstacles = lambda: [tall]
    if hazard:
        with pytest.raises(SkillError):
            sk.turn_poses(obs, turn)
    else:
        assert len(sk.turn_poses(obs, turn)) == len(free)


def test_a_block_picked_off_two_columns_comes_down_on_a_vertical_line_and_lifts_alone():
    """Castles 127 and 139: the re-pick of an X1-Y4-Z2 lying across two columns of
    X1-Y1-Z2s was stopped in its transfer (a 1.5 mm lag; a finger pushed open to 61 mm):
    the low curve over the castle still turns the wrist as the pads pass the block's top,
    6 mm from its sides.  The grasp now ends on a vertical line at the grasp's orientation
    that starts with the pads' lower edges 10 mm above the body, the end of the transfer
    itself taken at most at the descent speed; the block is held across its 31 mm and
    lifted off the columns, which stay where they stood."""
    from qpcastle.perception.service import VisionService
    from qpcastle.sim.robot_io import SimCamera
    from qpcastle.supervisor.verify import measure_block

    lower = [("X1-Y1-Z2", x, z) for x in (0.732, 0.828) for z in (0.0, 0.0375)]
    blocks = []
    for cls, x, z in lower:
        p, R = resting_pose(cls, BLOCK_CLASSES[cls].resting_face("upright"), 0.0, (x, 0.62), Z0)
        blocks.append(SceneBlock(cls, "upright", p + np.array([0.0, 0.0, z]), quat_wxyz(R)))
    lintel = "X1-Y4-Z2"
    p, R = resting_pose(
        lintel, BLOCK_CLASSES[lintel].resting_face("upright"), np.pi / 2, (0.78, 0.62), Z0
    )
    blocks.append(SceneBlock(lintel, "upright", p + np.array([0.0, 0.0, 0.0753]), quat_wxyz(R)))
    world = scene_world(Scene("castle", None, tuple(blocks), settled=False), ROBOT)
    settle(world)
    before = block_poses(world)
    cam = SimCamera(world, seed=3)
    frame = cam.capture()
    cam.close()
    target = pin.SE3(pin.utils.rotate("z", np.pi / 2), np.array([0.78, 0.62, Z0 + 0.075]))
    m = measure_block(VisionService(ROBOT), frame, world.arm_qpos(), 0.09, lintel, target)
    assert m is not None and m.pos_err_mm < 2.0
    sk = _skills(world)
    executed = []
    real_execute = sk.motion.arm.execute

    def record(traj, *a, **k):
        executed.append(traj)
        return real_execute(traj, *a, **k)

    sk.motion.arm.execute = record
    held = sk.pick(m.observation(lintel))
    assert abs(held.width - 0.031) < 0.001
    traj = executed[-1]  # the move that ended the descent: the transfer, blended into it
    assert np.all(traj.qd[-1] == 0.0)  # at rest where the gripper closes
    p = np.array([ROBOT.fk(q).translation for q in traj.q])
    R_end = ROBOT.fk(traj.q[-1]).rotation
    body_top = before[f"block_4_{lintel}"].translation[2] + BLOCK_CLASSES[lintel].size[2]
    # the pads' lower edges (12 mm below the tcp) 9.5 mm above the body and below: on a
    # vertical line at the grasp's orientation, at most descent_speed
    low = p[:, 2] - 0.012 <= body_top + 0.0095
    assert low.sum() > 50
    assert np.max(np.linalg.norm(p[low, :2] - p[-1, :2], axis=1)) < 5e-4
    for k in np.flatnonzero(low)[::10]:
        R = ROBOT.fk(traj.q[k]).rotation
        assert np.rad2deg(np.linalg.norm(pin.log3(R.T @ R_end))) < 0.5
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(traj.t)
    assert speed[low[1:]].max() <= SkillSettings().descent_speed * 1.01
    assert speed.max() > 2 * SkillSettings().descent_speed  # it did not crawl all the way
    sk.motion.line(lifted(sk.motion.tcp_pose(), 0.05))
    after = block_poses(world)
    assert (
        after[f"block_4_{lintel}"].translation[2] - before[f"block_4_{lintel}"].translation[2]
        > 0.045
    )
    for name, T in before.items():
        if lintel not in name:
            assert np.linalg.norm(after[name].translation - T.translation) < 5e-4


def test_a_turn_whose_put_down_brings_the_housing_onto_a_neighbour_is_refused():
    """Castle 138: an X1-Y1-Z2 on its side, its origin at (0.132, 0.521), turned upright
    about y beside an upside-down X1-Y4-Z2 at (0.069, 0.438) (57 mm tall, known).  Every
    grasp of the turn brings the housing down over that block on the put-down, a vertical
    line whose samples all lie near its ends: those were left out of the check, and the
    housing pushed the X1-Y4-Z2 off the table.  The legs are now checked whole: with the
    neighbour known the turn is refused."""
    sk = _skills()
    f = BLOCK_CLASSES["X1-Y1-Z2"].resting_face("side_x+")
    # the yaw that puts the block's z axis (origin to centre) toward (0.139, 0.549)
    want = np.arctan2(0.028, 0.007)
    yaw = min(
        np.deg2rad(np.arange(-180.0, 180.0, 1.0)),
        key=lambda y: abs(
            np.angle(np.exp(1j * want) / complex(*(pin.utils.rotate("z", y) @ f.R_face)[:2, 2]))
        ),
    )
    obs = _lying("X1-Y1-Z2", "side_x+", (0.132, 0.521), yaw)
    turn = next(
        p[0]
        for p in reorientation_plans(BLOCK_CLASSES["X1-Y1-Z2"], obs.T_world_block.rotation, 0.075)
        if p[0].face == "upright"
    )
    neighbour = Obstacle.of_block(
        "X1-Y4-Z2", pin.SE3(pin.utils.rotate("x", np.pi), np.array([0.069, 0.438, Z0 + 0.0565]))
    )
    free = sk.turn_poses(obs, turn)
    assert free and all(_housing_hits(sk, obs, turn, o, neighbour) for o in free)
    sk.motion.obstacles = lambda: [neighbour]
    with pytest.raises(SkillError):
        sk.turn_poses(obs, turn)


def test_a_long_block_turned_up_from_its_end_lands_where_the_turn_predicts():
    """Castle 105: an X1-Y4-Z2 stood on its end 87 mm from the y = 0.8 edge was turned
    upright and lay over that edge.  On its end (127 mm tall) the pads hold it 13 mm below
    its top, 51 mm above its middle, so the turn puts it down about 50 mm aside, not where
    it stood.  Turned in MuJoCo, it settles upright within 10 mm of
    :meth:`Skills.turned_pose`, and inside the footprint :meth:`Skills.turn_landing`
    predicts."""
    cls = "X1-Y4-Z2"
    p, R = resting_pose(cls, BLOCK_CLASSES[cls].resting_face("end_y+"), 0.4, (0.22, 0.62), Z0)
    block = SceneBlock(cls, "end_y+", p, quat_wxyz(R))
    world = scene_world(Scene("single", None, (block,), settled=False), ROBOT, drop_height=0.001)
    settle(world)
    T0 = next(iter(block_poses(world).values()))
    obs = BlockObservation(cls, "end_y+", T0, 1.0, 1.0, 1.0, 0.0, 0)
    turn = reorientation_plans(BLOCK_CLASSES[cls], T0.rotation)[0][0]
    assert turn.face == "upright"
    sk = _skills(world)
    predicted = sk.turned_pose(obs, turn)
    landing = sk.turn_landing(obs, turn)
    sk.turn(obs, turn)
    world.step(int(1.0 / world.model.opt.timestep))
    T1 = next(iter(block_poses(world).values()))
    assert classify_posture(BLOCK_CLASSES[cls], T1.rotation) == "upright"
    moved = np.linalg.norm(Skills.centre_xy(obs) - Skills.centre_xy(_seen_as(cls, T1)))
    assert moved > 0.04  # put down well aside of where it stood
    err = np.linalg.norm(T1.translation[:2] - predicted.translation[:2])
    assert err < 0.010, f"landed {err * 1e3:.1f} mm from the prediction"
    c = Skills.centre_xy(_seen_as(cls, T1))
    assert np.all(c >= landing.min(axis=0)) and np.all(c <= landing.max(axis=0))


def _seen_as(cls: str, T: pin.SE3) -> BlockObservation:
    return BlockObservation(cls, "upright", T, 1.0, 1.0, 1.0, 0.0, 0)


@pytest.mark.parametrize("xy, kept", [((0.353, 0.723), [90]), ((0.50, 0.60), [-90, 90])])
def test_a_turn_sequence_that_would_put_a_long_block_over_the_edge_is_not_chosen(xy, kept):
    """Castle 105: an upside-down X1-Y4-Z2, its length across the y = 0.8 edge 77 mm away,
    is turned upright in two quarter turns about its x axis, by way of an end, either way
    round.  The second turn puts it down about 50 mm aside (see above), toward the edge
    one way, away from it the other: only that way is kept.  In the middle of the table
    both are."""
    import dataclasses

    from qpcastle.supervisor.config import SupervisorSettings, TaskConfig
    from qpcastle.supervisor.context import Context
    from qpcastle.supervisor.looking import Observer
    from qpcastle.supervisor.moving import Mover
    from qpcastle.supervisor.turning import TurnPolicy

    sk = _skills()
    task = TaskConfig(kind="towers")
    ctx = Context.offline(task, SupervisorSettings(skills=sk.s), ROBOT.workcell)
    ctx = dataclasses.replace(ctx, skills=sk, motion=sk.motion)
    eyes = Observer(ctx)
    turns = TurnPolicy(ctx, eyes, Mover(ctx, eyes))
    obs = _lying("X1-Y4-Z2", "upside_down", xy, np.pi)
    plans = turns.turn_plans(obs)
    assert sorted(round(np.rad2deg(p[0].angle)) for p in plans) == [-90, 90]
    for plan in plans:
        assert len(plan) == 2 and {t.axis for t in plan} == {0}
    assert [round(np.rad2deg(p[0].angle)) for p in turns.landing_plans(obs, plans)] == kept
    assert turns.lands_on_table(obs)


def test_a_lying_block_by_the_box_out_of_every_grasp_is_pushed_away_from_it():
    """Castle 143: an X1-Y1-Z2 on its side at (0.058, 0.246), 67 mm from the box at the
    table's end, its studs toward the end.  Every vertical grasp brings the housing 6 mm
    from the box (the arm keeps 10 mm), so it could be neither relocated nor turned, and
    the castle failed.  The slide push lands the closed gripper behind it on the box side,
    the housing along the box, and pushes it 60 mm away along +y (MuJoCo): it slides,
    stays on its side, and its vertical grasp is then in reach."""
    cls = "X1-Y1-Z2"
    obs = _lying(cls, "side_x+", (0.0584, 0.2461), np.deg2rad(-29.5))
    block = SceneBlock(
        cls, "side_x+", obs.T_world_block.translation, quat_wxyz(obs.T_world_block.rotation)
    )
    world = scene_world(Scene("single", None, (block,), settled=False), ROBOT, drop_height=0.001)
    settle(world)
    T0 = next(iter(block_poses(world).values()))
    obs = BlockObservation(cls, "side_x+", T0, 1.0, 1.0, 1.0, 0.0, 0)
    sk = _skills(world)

    def grasps(o: BlockObservation) -> list:
        poses = [T for T, _ in both_ways(grasp_plans(sk, o))]
        return within_reach(sk, poses, 0.012)

    assert grasps(obs) == []
    with pytest.raises(Unreachable):
        sk.pick(obs, strict=False)
    plan = sk.slide_plan(obs)
    assert plan.d == pytest.approx([0.0, 1.0, 0.0])
    sk.slide(obs, plan)
    world.step(int(1.0 / world.model.opt.timestep))
    T1 = next(iter(block_poses(world).values()))
    assert classify_posture(BLOCK_CLASSES[cls], T1.rotation).startswith("side")
    moved = T1.translation[:2] - T0.translation[:2]
    assert moved[1] > 0.040 and abs(moved[0]) < 0.02
    assert T1.translation[0] > 0.02  # still on the table
    assert grasps(BlockObservation(cls, "side_x+", T1, 1.0, 1.0, 1.0, 0.0, 0))


def _wrist_gap(world: World, q: np.ndarray) -> float:
    """Smallest MuJoCo distance (m) of the forearm's and wrist's collision geoms from the
    scene's blocks at arm configuration ``q``."""
    import mujoco

    world.set_arm_qpos(q)
    world.forward()
    m, d = world.model, world.data
    links = [
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_collision")
        for n in ("forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")
    ]
    blocks = [g for g in range(m.ngeom) if m.body(int(m.geom_bodyid[g])).name.startswith("block")]
    fromto = np.zeros(6)
    return min(mujoco.mj_geomDistance(m, d, a, b, 0.2, fromto) for a in links for b in blocks)


@pytest.mark.parametrize("yaw_deg, refused", [(270.0, True), (0.0, False)])
def test_a_turn_keeps_the_wrist_off_a_long_block_stood_on_its_end(yaw_deg, refused):
    """Castles 133 and 148: an X1-Y1-Z2 on its side at (0.495, 0.786) turned upright
    beyond an X1-Y4-Z2 stood on its end 0.22 m from the axis (127 mm tall, known): the
    tilted wrist 1 touched that block's top (8 and 10 contacts).  Turned the way that
    brings the wrist over it, every grasp of the turn comes within 2 mm of it (MuJoCo's
    distance, at the pre-grasp, the grasp or the turned lift), and with it known none is
    offered; turned another way, the grasps stay and keep more than 2 mm from it."""
    cls, tall_cls = "X1-Y1-Z2", "X1-Y4-Z2"
    p, R = resting_pose(
        tall_cls, BLOCK_CLASSES[tall_cls].resting_face("end_y-"), 0.0, (0.519, 0.565), Z0
    )
    world = scene_world(
        Scene("castle", None, (SceneBlock(tall_cls, "end_y-", p, quat_wxyz(R)),), False), ROBOT
    )
    tall = Obstacle.of_block(tall_cls, pin.SE3(R, p))
    sk = _skills()
    obs = _lying(cls, "side_x+", (0.495, 0.786), np.deg2rad(yaw_deg))
    turn = reorientation_plans(BLOCK_CLASSES[cls], obs.T_world_block.rotation, 0.075)[0][0]
    free = sk.turn_poses(obs, turn)
    gaps = []
    for T_pre, T, theta, x in free:
        q_pre = sk.motion.goal_configuration(T_pre, None, 0.03)
        q = sk.motion.goal_configuration(T, q_pre)
        q_up = sk.motion.goal_configuration(turned_up(sk, T, x, theta, obs), q)
        gaps.append(min(_wrist_gap(world, v) for v in (q_pre, q, q_up)))
    sk.motion.obstacles = lambda: [tall]
    if refused:
        assert all(g < 0.002 for g in gaps), gaps
        with pytest.raises(SkillError):
            sk.turn_poses(obs, turn)
    else:
        assert all(g > 0.002 for g in gaps), gaps
        assert len(sk.turn_poses(obs, turn)) == len(free)


@pytest.mark.parametrize("gap_mm, blocked", [(6.0, True), (40.0, False)])
def test_a_grasp_whose_open_pads_would_come_down_on_a_block_beside_is_crowded(gap_mm, blocked):
    """Two X1-Y1-Z2 on their sides, their 31 mm y faces ``gap_mm`` apart: 6 mm apart, the
    pads (opened 24 mm wider than the block, 4 mm thick) of every vertical grasp of the first
    would come down on the second: the plan is crowded, the blocker named; 40 mm apart, a
    grasp clears it.  The block's own observation never blocks it."""
    sk = _skills()
    a = _lying("X1-Y1-Z2", "side_x+", (0.40, 0.55), 0.0)
    ya = a.T_world_block.rotation[:, 1]  # the block's y axis, horizontal
    b = _lying("X1-Y1-Z2", "side_x+", (0.40, 0.55), 0.0)
    b = BlockObservation(
        "X1-Y1-Z2",
        "side_x+",
        pin.SE3(
            b.T_world_block.rotation, b.T_world_block.translation + (0.031 + gap_mm * 1e-3) * ya
        ),
        1.0,
        1.0,
        1.0,
        0.0,
        0,
    )
    mine, other = (Obstacle.of_block(o.class_name, o.T_world_block) for o in (a, b))
    sk.motion.obstacles = lambda: [mine, other]
    plan = pick_mod.plan_pick(sk, a, strict=False)
    assert plan.crowded is blocked
    got = pick_mod.pads_blocker(sk, a, plan.poses[0], plan.grasp.width)
    assert (got is not None) is blocked
    if blocked:
        assert np.allclose(got.xy, other.xy) and sk.crowding(a) is not None
    else:
        assert sk.crowding(a) is None


def test_a_block_tilted_with_no_axis_near_horizontal_has_no_vertical_grasp_and_no_crash():
    """A block leaning with every axis 30 deg or more off the horizontal (tilted 40 deg about
    x, then 40 deg about y): no vertical grasp closes across it.  The pick is refused before
    the arm moves (a Refusal; :meth:`Skills.pick` raises Unreachable), as a block to be moved
    too, and crowding has no grasp to judge; none of them raises anything else."""
    sk = _skills()
    R = pin.utils.rotate("y", np.deg2rad(40.0)) @ pin.utils.rotate("x", np.deg2rad(40.0))
    assert np.all(np.abs(R[2, :]) > np.sin(np.deg2rad(20.0)))  # no axis near horizontal
    o = BlockObservation(
        "X1-Y1-Z2", "leaning", pin.SE3(R, np.array([0.40, 0.55, Z0 + 0.01])), 1, 1, 1, 0.0, 0
    )
    assert grasp_plans(sk, o) == []
    for strict in (True, False):
        assert isinstance(pick_mod.plan_pick(sk, o, strict=strict), Refusal)
        assert sk.crowding(o, strict) is None
    with pytest.raises(Unreachable):
        sk.pick(o, strict=False)


def test_a_move_starts_where_the_last_was_commanded_to_end_while_the_servos_hold_it():
    """The next move's plan does not wait for the encoders: it starts at the last move's
    commanded end (the servos hold it within 0.1 mm of the tcp), unless the arm was moved
    off it by more than the hold tolerance (then where the encoders read)."""
    world = World(ROBOT)
    sk = _skills(world)
    m = sk.motion
    T0 = m.tcp_pose()
    out = m.line(pin.SE3(T0.rotation, T0.translation + np.array([0.05, 0.0, -0.05])))
    assert out is not None and not out.stopped
    q_cmd, q_read = m.start_q(), m.arm.joint_positions()
    assert not np.array_equal(q_cmd, q_read)  # the encoders read a hair off the command
    off_mm = 1e3 * np.linalg.norm(ROBOT.fk(q_cmd).translation - ROBOT.fk(q_read).translation)
    assert off_mm < 0.1
    pushed = q_read + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.01])  # 10 mrad on wrist 3
    world.set_arm_qpos(pushed)
    assert np.allclose(m.start_q(), pushed)
