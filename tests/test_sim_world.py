"""The simulated workcell: kinematics agree with Pinocchio, the servos track, the gripper reports
widths, and friction grasps hold through a fast pick, carry and turn (no weld)."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from joint_moves import quintic

from qpcastle.ik import make_solver
from qpcastle.model import ConfigError, load_yaml_model
from qpcastle.model.mjcf import ARM_LINKS, collision_geom_name
from qpcastle.sim import (
    ArmServoSettings,
    CameraSettings,
    Executor,
    Scene,
    SceneBlock,
    SimSettings,
    World,
    add_box_block,
    load_sim_settings,
)
from qpcastle.sim.scenes import scene_world, settle
from qpcastle.sim.truth import block_pose, block_poses
from qpcastle.traj.paths import grasp_pose

TABLE_TOP = 0.866
BLOCK = (0.031, 0.063, 0.057)  # X1-Y2-Z2 body with studs, as a box (m)
BLOCK_XY = (0.30, 0.55)


@pytest.fixture(scope="module")
def ik(robot):
    return make_solver("analytic", robot)


def q_at(ik, x, y, z, yaw, q_ref) -> np.ndarray:
    res = ik.solve(grasp_pose(x, y, z, yaw), q_ref)
    assert res.success
    return res.q


def T_tcp_body(world: World, name: str) -> pin.SE3:
    world.forward()
    T_world_tcp = pin.SE3(world.tcp_rotation(), world.tcp_position())
    return T_world_tcp.inverse() * block_pose(world, name)


@pytest.fixture(scope="module")
def world(robot) -> World:
    return World(robot)


# -- model ------------------------------------------------------------------------------------
def test_tcp_site_equals_pinocchio_fk_with_gripper(robot, world, rng):
    data = mujoco.MjData(world.model)
    worst_p, worst_R = 0.0, 0.0
    for q in robot.random_configurations(300, rng):
        data.qpos[:6] = q
        mujoco.mj_kinematics(world.model, data)
        T = robot.fk(q)
        worst_p = max(worst_p, np.abs(data.site_xpos[world.tcp_site_id] - T.translation).max())
        R = data.site_xmat[world.tcp_site_id].reshape(3, 3)
        worst_R = max(worst_R, np.abs(R - T.rotation).max())
    assert worst_p <= 1e-9
    assert worst_R <= 1e-9


def test_arm_links_never_collide_with_each_other(world):
    m = world.model
    ids = [
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, collision_geom_name(n)) for n in ARM_LINKS
    ]
    for i in ids:
        for j in ids:
            assert not (m.geom_contype[i] & m.geom_conaffinity[j])
    table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table")
    assert all(m.geom_contype[table] & m.geom_conaffinity[i] for i in ids)


def test_no_welds_only_the_finger_coupling(world):
    m = world.model
    assert m.neq == 1 and m.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    assert m.nmocap == 0


def test_camera_at_the_seed_pose(world):
    m = world.model
    cam = world.settings.camera
    cid = world.camera_id
    assert cid >= 0 and m.camera(cid).name == "rgbd"
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    np.testing.assert_allclose(data.cam_xpos[cid], (-0.40, 0.475, 1.45), atol=1e-12)
    axis = -data.cam_xmat[cid].reshape(3, 3)[:, 2]  # MuJoCo cameras look along -z
    np.testing.assert_allclose(axis, (np.cos(np.pi / 6), 0.0, -np.sin(np.pi / 6)), atol=1e-12)
    hfov = 2 * np.arctan(np.tan(np.radians(m.cam_fovy[cid]) / 2) * cam.width / cam.height)
    assert hfov == pytest.approx(1.7633, abs=1e-9)
    assert (cam.width, cam.height) == (1280, 720)
    np.testing.assert_allclose(cam.K[0, 0], cam.width / 2 / np.tan(1.7633 / 2))
    assert m.vis.map.znear * m.stat.extent == pytest.approx(0.02)
    T = cam.T_world_camera  # OpenCV optical frame: z forward
    np.testing.assert_allclose(T.rotation[:, 2], axis, atol=1e-12)


def test_the_wrist_camera_rides_on_the_flange_looking_along_its_z(robot, world, ik, rng):
    """The wrist camera's optical frame is the flange's (Pinocchio's tool0) moved by the
    mount offset, its optical axis the flange's z, its image x the flange's x, for any arm
    configuration; a frame of it sees the table from the set distance."""
    from qpcastle.sim.robot_io import SimCamera

    wrist = world.settings.wrist_camera
    cam = SimCamera(world, wrist=True, seed=0)
    try:
        for q in robot.random_configurations(5, rng):
            world.set_arm_qpos(q)
            world.forward()
            T_flange = robot.fk(q, "tool0")
            T = cam.capture().T_world_camera
            np.testing.assert_allclose(
                T.translation, T_flange.act(np.array(wrist.position)), atol=1e-9
            )
            np.testing.assert_allclose(T.rotation[:, 2], T_flange.rotation[:, 2], atol=1e-9)
            np.testing.assert_allclose(T.rotation[:, 0], T_flange.rotation[:, 0], atol=1e-9)
        # the tcp 0.25 m over the table, tool down: the table lies the camera's height
        # above it (the tcp's plus its 0.07 m above the tcp) away along the axis
        q = q_at(ik, 0.45, 0.45, TABLE_TOP + 0.25, 0.3, world.Q_HOME)
        world.set_arm_qpos(q)
        world.forward()
        f = cam.capture()
        assert (f.intrinsics.width, f.intrinsics.height) == (wrist.width, wrist.height)
        h, w = f.depth.shape
        centre = np.nanmedian(f.depth[h // 2 - 5 : h // 2 + 5, w // 2 - 5 : w // 2 + 5])
        above_tcp = robot.T_tool0_tcp.translation[2] - wrist.position[2]
        assert abs(centre - (0.25 + above_tcp)) < 0.002
    finally:
        cam.close()


def test_full_hd_camera_by_config(robot):
    w = World(robot, SimSettings(camera=CameraSettings(width=1920, height=1080)))
    assert (w.model.vis.global_.offwidth, w.model.vis.global_.offheight) == (1920, 1080)
    fovy = np.radians(w.model.cam_fovy[w.camera_id])
    assert 2 * np.arctan(np.tan(fovy / 2) * 16 / 9) == pytest.approx(1.7633, abs=1e-9)


# -- settings ---------------------------------------------------------------------------------
def test_config_file_is_the_default():
    assert load_sim_settings() == SimSettings()


@pytest.mark.parametrize(
    "text, field",
    [
        ("timestep: -0.002\n", "timestep"),
        ("timestepp: 0.002\n", "timestepp"),
        ("gripper:\n  open_width: 0.06\n", "gripper.open_width"),
        ("gripper:\n  colour: red\n", "gripper.colour"),
        ("arm:\n  kp: [1, 1, 1, 1, 1, -1]\n", "arm"),
        ("control_rate_hz: 300\n", "<root>"),
        ("timestep: 0.004\n", "<root>"),  # the pads' contact damping would be unstable
    ],
)
def test_bad_settings_are_config_errors(tmp_path, text, field):
    path = tmp_path / "sim.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_yaml_model(path, SimSettings)
    assert err.value.field == field


# -- arm servos -------------------------------------------------------------------------------
@pytest.mark.parametrize("feedforward", ["inverse_dynamics", "velocity"])
def test_quintic_moves_tracked_within_1mm_and_torque_limits(robot, rng, feedforward):
    w = World(robot, SimSettings(arm=ArmServoSettings(feedforward=feedforward)))
    ex = Executor(w)
    limit = w.torque_limit
    home = w.arm_qpos()
    for k in range(4):  # out by 0.5 rad per joint (random signs) and back, 1 s each
        q0 = w.arm_qpos()
        q1 = home + rng.choice([-0.5, 0.5], 6) if k % 2 == 0 else home
        traj = quintic(q0, q1, 1.0)
        res = ex.execute(traj, settle_s=0.2)
        assert res.max_tcp_err_mm <= 1.0
        assert res.final_tcp_err_mm <= 0.1
        assert res.max_torque_ratio < 1.0  # never saturated
        assert np.all(np.abs(w.arm_torque()) <= limit + 1e-9)
        forcerange = w.model.actuator_forcerange[w.arm_actuator_ids]
        force = w.data.actuator_force[w.arm_actuator_ids]
        assert np.all((force >= forcerange[:, 0]) & (force <= forcerange[:, 1]))
        assert res.duration_s == pytest.approx(traj.duration + 0.2, abs=3e-3)


def test_trajectory_far_from_the_arm_is_refused(robot):
    w = World(robot)
    q0 = w.arm_qpos() + 0.1
    with pytest.raises(ValueError):
        Executor(w).execute(quintic(q0, q0 + 0.1, 0.5))


def test_state_restore_reproduces_bit_for_bit(robot):
    w = World(robot)
    ex = Executor(w)
    q0 = w.arm_qpos()
    traj = quintic(q0, q0 + 0.2, 0.4)
    snapshot = w.state()
    ex.execute(traj)
    first = w.data.qpos.copy()
    w.restore(snapshot)
    ex.execute(traj)
    np.testing.assert_array_equal(w.data.qpos, first)


# -- gripper ----------------------------------------------------------------------------------
def test_gripper_opens_wider_than_85mm(robot):
    w = World(robot)
    assert w.gripper.width(w.data) >= 0.085
    ex = Executor(w)
    assert ex.move_gripper(0.0) == pytest.approx(0.0, abs=2e-4)
    assert ex.move_gripper(w.gripper.open_width) >= 0.085


def test_gripper_moves_during_a_trajectory(robot):
    w = World(robot)
    ex = Executor(w)
    q0 = w.arm_qpos()
    ex.execute(quintic(q0, q0 + 0.2, 0.5), gripper_width=0.05, settle_s=0.1)
    assert ex.gripper_width() == pytest.approx(0.05, abs=2e-4)
    assert not w.gripper.is_holding(w.data)


def _block_world(robot, ik, mass=0.02, size=BLOCK):
    x, y = BLOCK_XY
    zc = TABLE_TOP + size[2] / 2

    def add(spec):
        add_box_block(spec, "block", size, (x, y, zc + 5e-4), mass=mass, friction=1.0)

    w = World(robot, add_bodies=add)
    q_pre = q_at(ik, x, y, zc + 0.15, 0.0, World.Q_HOME)
    w.set_arm_qpos(q_pre)
    return w, q_pre, zc


def test_closing_on_a_31mm_block_reports_its_width(robot, ik):
    w, q_pre, zc = _block_world(robot, ik)
    ex = Executor(w)
    ex.settle(0.1)
    ex.execute(quintic(q_pre, q_at(ik, *BLOCK_XY, zc, 0.0, q_pre), 0.6), settle_s=0.05)
    width = ex.move_gripper(0.0, timeout=1.5)
    assert width == pytest.approx(0.031, abs=1.5e-3)
    assert w.gripper.is_holding(w.data)
    assert w.gripper.squeeze_force(w.data) == pytest.approx(w.settings.gripper.max_force)


@pytest.fixture(scope="module")
def grasp_run(robot, ik):
    """Pick the block, lift 0.15 m, carry 0.4 m at full speed, turn 90 degrees about the
    approach axis, then open the gripper in the air."""
    w, q_pre, zc = _block_world(robot, ik)
    ex = Executor(w)
    x, y = BLOCK_XY
    ex.settle(0.1)
    t0 = w.time
    results = []
    q_g = q_at(ik, x, y, zc, 0.0, q_pre)
    results.append(ex.execute(quintic(q_pre, q_g, 0.6), settle_s=0.05))
    width = ex.move_gripper(0.0, timeout=1.5)
    ex.settle(0.05)
    T0 = T_tcp_body(w, "block")
    q_lift = q_at(ik, x, y, zc + 0.15, 0.0, q_g)
    q_carry = q_at(ik, x + 0.4, y, zc + 0.15, 0.0, q_lift)
    q_turn = q_at(ik, x + 0.4, y, zc + 0.15, np.pi / 2, q_carry)
    moves = [quintic(q_g, q_lift), quintic(q_lift, q_carry), quintic(q_carry, q_turn)]
    for traj in moves[:-1]:
        results.append(ex.execute(traj))
    results.append(ex.execute(moves[-1], settle_s=0.2))
    T1 = T_tcp_body(w, "block")
    z_held = block_pose(w, "block").translation[2]
    ex.move_gripper(w.gripper.open_width)
    ex.settle(0.4)
    wall = sum(r.wall_s for r in results)
    sim = sum(r.duration_s for r in results)
    return {
        "width": width,
        "T0": T0,
        "T1": T1,
        "moves": moves,
        "results": results,
        "z_held": z_held,
        "z_released": block_pose(w, "block").translation[2],
        "zc": zc,
        "rtf": sim / wall,
        "sim_s": w.time - t0,
    }


def test_grasp_holds_through_lift_carry_and_turn(grasp_run):
    g = grasp_run
    carry = g["moves"][1]
    assert carry.duration <= 1.0
    assert np.abs(carry.qd).max() > 2.0  # rad/s: a fast carry
    slip = g["T0"].inverse() * g["T1"]
    slip_mm = 1e3 * np.linalg.norm(g["T1"].translation - g["T0"].translation)
    slip_deg = np.degrees(np.linalg.norm(pin.log3(slip.rotation)))
    print(f"grasp slip {slip_mm:.3f} mm, {slip_deg:.3f} deg")
    assert slip_mm <= 2.0
    assert slip_deg <= 2.0
    for res in g["results"]:
        assert res.max_tcp_err_mm <= 1.0
        assert res.max_torque_ratio < 1.0


def test_released_block_falls_it_stays_dynamic(grasp_run):
    g = grasp_run
    assert g["z_held"] > g["zc"] + 0.14
    assert g["z_released"] < g["z_held"] - 0.1  # fell ...
    assert TABLE_TOP < g["z_released"] < g["zc"] + 0.005  # ... onto the table


def test_real_time_factor(grasp_run, record_property):
    rtf = grasp_run["rtf"]
    record_property("real_time_factor", rtf)
    print(f"real-time factor {rtf:.1f} (arm + gripper + 1 block, rendering off)")
    assert rtf > 2.0


# -- protective stop --------------------------------------------------------------------------
def _descent_onto_a_block(robot, ik, dx: float, width: float):
    """A settled upright X1-Y2-Z2 (yaw 0: 31.5 mm along x), the gripper open to ``width`` and
    the tcp ``dx`` (m) off the block's centre along the closing axis (x), 0.15 m above the
    grasp height of 28.5 mm; returns the world, its executor, the 0.6 s descent to the grasp
    height and the block's frame name."""
    x, y = BLOCK_XY
    blk = SceneBlock("X1-Y2-Z2", "upright", np.array([x, y, TABLE_TOP]), (1.0, 0.0, 0.0, 0.0))
    w = scene_world(Scene("single", None, (blk,), settled=False), robot, drop_height=0.002)
    assert settle(w).settled
    zg = TABLE_TOP + 0.0285
    q_pre = q_at(ik, x + dx, y, zg + 0.15, 0.0, World.Q_HOME)
    w.set_arm_qpos(q_pre)
    ex = Executor(w)
    ex.move_gripper(width)
    ex.settle(0.1)
    return w, ex, quintic(q_pre, q_at(ik, x + dx, y, zg, 0.0, q_pre), 0.6), "block_0_X1-Y2-Z2"


@pytest.mark.parametrize(
    "dx, width, cause",
    [
        # the +x pad (inner face at tcp + 45 mm) lands flat on the block's top: the arm is held
        (-0.046, 0.090, "the tcp held back"),
        # the -x pad (inner face at tcp - 12.5 mm) lands on the top by the block's +x edge,
        # beside the studs, which push it in
        (0.0275, 0.025, "a finger pushed in"),
    ],
)
def test_a_descent_onto_a_block_stops_where_it_meets_it(robot, ik, dx, width, cause):
    """A pad that lands on the block instead of beside it halts the descent (the protective
    stop) before it shoves the block: the arm backs off and holds, the pad above the block's
    top less 5 mm, and the block stands where it stood within 3 mm (with the pad 2.5 mm
    farther out and the fingers unchecked, the studs squeezed them to 12 mm and pressed the
    block 7 mm into the table before the arm's lag stopped it; the back-off then shot the
    block 44 mm aside)."""
    w, ex, traj, name = _descent_onto_a_block(robot, ik, dx, width)
    p0 = block_pose(w, name).translation
    res = ex.execute(traj, settle_s=0.2)
    assert cause in res.stopped
    assert res.final_tcp_err_mm <= 1.0  # held where it stopped
    pad_bottom = w.tcp_position()[2] - 0.012
    assert pad_bottom > TABLE_TOP + 0.057 - 0.005
    T = block_pose(w, name)
    assert np.linalg.norm(T.translation - p0) <= 3e-3
    assert T.rotation[2, 2] > np.cos(np.deg2rad(2.0))  # still upright


def test_a_contact_move_is_stopped_by_the_arm_only(robot, ik):
    """In a contact move (a tip-over push) the fingers may be pushed, and the arm lags by more
    than a free move may (1.5 mm): the descent of the finger case above runs to its end
    (the pads squeezed to 6 mm, the arm 7.7 mm behind, under the contact limit of 10 mm)."""
    w, ex, traj, _ = _descent_onto_a_block(robot, ik, 0.0275, 0.025)
    res = ex.execute(traj, contact=True)
    assert res.stopped == ""
    assert res.max_tcp_err_mm > 3.0


def test_truth_lists_the_free_bodies(robot):
    def add(spec):
        add_box_block(spec, "a", (0.03, 0.03, 0.03), (0.2, 0.5, 0.9))
        add_box_block(spec, "b", (0.03, 0.06, 0.03), (0.7, 0.5, 0.9), quat=(0, 0, 0, 1))

    w = World(robot, add_bodies=add)
    poses = block_poses(w)
    assert set(poses) == {"a", "b"} == set(w.free_bodies())
    np.testing.assert_allclose(poses["a"].translation, (0.2, 0.5, 0.9))
    np.testing.assert_allclose(poses["b"].rotation, np.diag([-1.0, -1.0, 1.0]), atol=1e-12)
    with pytest.raises(KeyError):
        block_pose(w, "tool0")
