"""The Pinocchio model against the DH formulas, finite differences and the det J factorisation."""

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.model import ConfigError, RobotModel, dh, load_workcell
from qpcastle.model.workcell import Workcell


def test_fk_matches_dh_at_1000_configurations(robot, rng):
    Q = robot.random_configurations(1000, rng)
    T_dh = dh.fk_base_tool0(Q)
    T_wb = robot.T_world_dhbase.homogeneous
    worst = 0.0
    for q, T in zip(Q, T_dh, strict=True):
        T_pin = robot.fk(q, "tool0").homogeneous
        worst = max(worst, np.abs(T_pin - T_wb @ T).max())
    assert worst < 1e-9


def test_base_is_mounted_upside_down_at_the_ceiling(robot):
    T = robot.T_world_base
    np.testing.assert_allclose(T.translation, [0.50, 0.35, 1.80], atol=1e-12)
    np.testing.assert_allclose(T.rotation[:, 2], [0.0, 0.0, -1.0], atol=1e-12)


def test_tcp_is_150_mm_beyond_the_flange_along_the_approach_axis(robot, rng):
    q = robot.random_configurations(1, rng)[0]
    T0, Tt = robot.fk(q, "tool0"), robot.fk(q)
    np.testing.assert_allclose(
        Tt.translation - T0.translation, 0.150 * T0.rotation[:, 2], atol=1e-12
    )


def test_jacobian_matches_finite_differences(robot, rng):
    eps = 1e-7
    for q in robot.random_configurations(20, rng):
        J = robot.jacobian(q)
        T = robot.fk(q)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = eps
            Tp = robot.fk(q + dq)
            v = (Tp.translation - T.translation) / eps
            w = pin.log3(Tp.rotation @ T.rotation.T) / eps  # world-axes angular velocity
            np.testing.assert_allclose(J[:3, j], v, atol=1e-5)
            np.testing.assert_allclose(J[3:, j], w, atol=1e-5)


def test_wrist_centre_jacobian_matches_finite_differences(robot, rng):
    eps = 1e-7
    q = robot.random_configurations(1, rng)[0]
    Jw = robot.wrist_centre_jacobian(q)
    p = robot.wrist_centre(q)
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = eps
        np.testing.assert_allclose(Jw[:, j], (robot.wrist_centre(q + dq) - p) / eps, atol=1e-5)


def test_singularity_factorisation_equals_det_j(robot, rng):
    for q in robot.random_configurations(200, rng):
        det = np.linalg.det(robot.jacobian(q))
        assert robot.singularity_measures(q).det == pytest.approx(det, abs=1e-9)


@pytest.mark.parametrize("joint,value", [(2, 0.0), (2, np.pi), (4, 0.0), (4, np.pi)])
def test_elbow_and_wrist_singularities_drop_the_rank(robot, rng, joint, value):
    q = robot.random_configurations(1, rng)[0]
    q[joint] = value
    assert np.linalg.svd(robot.jacobian(q), compute_uv=False)[-1] < 1e-9


def test_shoulder_singularity_puts_the_wrist_centre_at_distance_d4(robot):
    # Solve a2 c2 + a3 c23 + d5 s234 = 0 for q4 with q2, q3 fixed.
    q = np.array([0.4, -1.2, -0.6, 0.0, 0.9, 0.3])
    a2, a3, d5 = dh.A[1], dh.A[2], dh.D[4]
    s234 = -(a2 * np.cos(q[1]) + a3 * np.cos(q[1] + q[2])) / d5
    assert abs(s234) <= 1.0
    q[3] = np.arcsin(s234) - q[1] - q[2]
    assert robot.singularity_measures(q).shoulder == pytest.approx(0.0, abs=1e-12)
    assert robot.shoulder_distance(q) == pytest.approx(dh.D[3], abs=1e-9)
    assert np.linalg.svd(robot.jacobian(q), compute_uv=False)[-1] < 1e-9


def test_shoulder_distance_is_the_radial_distance_of_the_wrist_centre(robot, rng):
    for q in robot.random_configurations(50, rng):
        m = robot.singularity_measures(q).shoulder
        assert robot.shoulder_distance(q) == pytest.approx(np.hypot(m, dh.D[3]), abs=1e-9)


def test_workcell_config_rejects_bad_fields(tmp_path):
    bad = tmp_path / "workcell.yaml"
    bad.write_text(
        "mount: {position: [0.5, 0.35, 1.8]}\n"
        "table: {min_xy: [1.0, 0.0], max_xy: [0.0, 0.8], top_z: 0.866}\n"
        "box: {center: [0.5, 0.08, 0.94], size: [1.0, 0.15, 0.15]}\n"
    )
    with pytest.raises(ConfigError) as err:
        load_workcell(bad)
    assert err.value.field == "table"
    assert str(bad) in str(err.value)


def test_workcell_config_rejects_unknown_keys_and_missing_files(tmp_path):
    bad = tmp_path / "w.yaml"
    bad.write_text("mount: {position: [0.5, 0.35, 1.8], tilt: 3}\n")
    with pytest.raises(ConfigError) as err:
        load_workcell(bad)
    assert err.value.field == "mount.tilt"
    with pytest.raises(ConfigError):
        load_workcell(tmp_path / "missing.yaml")


def test_robot_needs_an_existing_urdf(tmp_path):
    with pytest.raises(FileNotFoundError):
        RobotModel(urdf=tmp_path / "none.urdf")


def test_default_workcell_matches_the_facts():
    w: Workcell = load_workcell()
    assert w.table.top_z == pytest.approx(0.866)
    np.testing.assert_allclose(w.box.center, [0.50, 0.08, 0.94])
    assert w.zones.r_unreachable == pytest.approx(0.15)
