"""The MuJoCo arm + workcell model agrees with the Pinocchio model and the workcell config."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from qpcastle.model import JOINT_NAMES, RobotModel
from qpcastle.model.mjcf import (
    ARM_LINKS,
    OBSTACLE_GEOMS,
    TCP_PROBE_GEOM,
    arm_geom_ids,
    arm_geom_names,
    build_arm_model,
    build_arm_spec,
)

LINK_BODIES = (*ARM_LINKS, "tcp", "base")


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel()


@pytest.fixture(scope="module")
def model(robot) -> mujoco.MjModel:
    return build_arm_model(robot)


def test_fk_of_sites_and_bodies_equals_pinocchio(robot, model):
    data = mujoco.MjData(model)
    rng = np.random.default_rng(20240611)
    worst_pos, worst_rot = 0.0, 0.0
    for q in robot.random_configurations(1000, rng):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        T = robot.fk(q, "tcp")
        worst_pos = max(worst_pos, np.abs(data.site("tcp").xpos - T.translation).max())
        worst_rot = max(worst_rot, np.abs(data.site("tcp").xmat.reshape(3, 3) - T.rotation).max())
        wc = robot.wrist_centre(q)
        worst_pos = max(worst_pos, np.abs(data.site("wrist_centre").xpos - wc).max())
        for body in LINK_BODIES:
            T = robot.fk(q, body)
            b = data.body(body)
            worst_pos = max(worst_pos, np.abs(b.xpos - T.translation).max())
            worst_rot = max(worst_rot, np.abs(b.xmat.reshape(3, 3) - T.rotation).max())
    assert worst_pos <= 1e-9  # m
    assert worst_rot <= 1e-9  # rotation matrix entries


def test_joints_are_the_urdf_joints_in_pinocchio_order(robot, model):
    names = tuple(model.joint(i).name for i in range(model.njnt))
    assert names == JOINT_NAMES
    assert model.nq == model.nv == 6
    assert list(model.jnt_qposadr) == list(range(6))

    urdf = ET.parse(robot.urdf_path).getroot()
    for i, name in enumerate(JOINT_NAMES):
        limit = urdf.find(f"joint[@name='{name}']/limit")
        assert model.jnt_limited[i]
        assert model.jnt_range[i, 0] == pytest.approx(float(limit.get("lower")), abs=1e-12)
        assert model.jnt_range[i, 1] == pytest.approx(float(limit.get("upper")), abs=1e-12)
    np.testing.assert_allclose(model.jnt_range[:, 0], robot.limits.lower, atol=1e-12)
    np.testing.assert_allclose(model.jnt_range[:, 1], robot.limits.upper, atol=1e-12)


def test_base_at_the_ceiling_mount(robot, model):
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    T = robot.workcell.T_world_base
    np.testing.assert_allclose(data.body("base_link").xpos, T.translation, atol=1e-12)
    np.testing.assert_allclose(data.body("base_link").xmat.reshape(3, 3), T.rotation, atol=1e-12)
    assert data.body("base_link").xmat.reshape(3, 3)[2, 2] == pytest.approx(-1.0)  # z down


def test_table_and_box_at_the_workcell_pose(robot, model):
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    cell = robot.workcell
    expected = {
        "table": (cell.table.center, cell.table.size),
        "box": (np.array(cell.box.center), np.array(cell.box.size)),
    }
    for name, (centre, size) in expected.items():
        g = model.geom(name)
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_BOX
        assert g.bodyid[0] == 0  # static, on the world body
        np.testing.assert_allclose(data.geom(name).xpos, centre, atol=1e-12)
        np.testing.assert_allclose(data.geom(name).xmat, np.eye(3).ravel(), atol=1e-12)
        np.testing.assert_allclose(g.size, 0.5 * size, atol=1e-12)
    top = data.geom("table").xpos[2] + model.geom("table").size[2]
    assert top == pytest.approx(cell.table.top_z, abs=1e-12)
    assert set(OBSTACLE_GEOMS) <= {model.geom(i).name for i in range(model.ngeom)}


def test_arm_geoms_are_listed_by_link(model):
    names = arm_geom_names(model)
    assert len(names) == len(ARM_LINKS)  # no probe by default
    ids = arm_geom_ids(model)
    for link, name, gid in zip(ARM_LINKS, names, ids, strict=True):
        assert model.geom(name).id == gid
        assert model.body(model.geom_bodyid[gid]).name == link
    assert arm_geom_names(model, ["forearm_link", "tool0"]) == (
        "forearm_link_collision",
        "tool0_collision",
    )
    with pytest.raises(ValueError):
        arm_geom_names(model, ["table"])


def test_tcp_probe_only_on_request(robot):
    model = build_arm_model(robot, tcp_probe_radius=0.005)
    assert arm_geom_names(model)[-1] == TCP_PROBE_GEOM
    probe = model.geom(TCP_PROBE_GEOM)
    assert model.body(probe.bodyid[0]).name == "tcp"
    assert probe.size[0] == pytest.approx(0.005)
    for bad in (0.0, -0.01, float("nan")):
        with pytest.raises(ValueError):
            build_arm_spec(robot, tcp_probe_radius=bad)


def test_spec_is_composable(robot):
    spec = build_arm_spec(robot)
    assert isinstance(spec, mujoco.MjSpec)
    marker = spec.worldbody.add_body(name="marker", pos=[0.2, 0.3, 0.9])
    marker.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0])
    spec.body("tcp").add_site(name="extra")
    model = spec.compile()
    assert model.nq == 6
    assert model.body("marker").id > 0 and model.site("extra").id >= 0
