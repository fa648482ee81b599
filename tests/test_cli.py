"""The command line: help, one IK query, bad input exits 2 with one line and no traceback."""

import subprocess
import sys

import numpy as np
import pytest

from qpcastle.cli import main


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "qpcastle", *args], capture_output=True, text=True, timeout=120
    )


def test_help_lists_the_commands():
    res = _run("--help")
    assert res.returncode == 0
    assert "ik" in res.stdout and "demo" in res.stdout


def test_ik_solves_a_reachable_grasp(capsys):
    assert main(["ik", "0.30", "0.60", "0.90", "--yaw", "30", "--solver", "analytic"]) == 0
    assert "success=True" in capsys.readouterr().out


def test_ik_beyond_reach_is_a_failed_task(capsys):
    assert main(["ik", "2.5", "0.35", "0.90", "--solver", "analytic"]) == 1


@pytest.mark.parametrize(
    "content,field",
    [
        ("mount: [1, 2\n", "line"),
        (
            "mount: {position: [0.5, 0.35, 1.8]}\n"
            "table: {min_xy: [0, 0], max_xy: [1, 0.8], top_z: 0.866}\n"
            "box: {center: [0.5, 0.08, 0.94], size: [1.0, -0.15, 0.15]}\n",
            "box",
        ),
        ("mount: {position: [0.5, 0.35]}\n", "mount.position"),
    ],
)
def test_bad_workcell_exits_2_naming_file_and_field(tmp_path, content, field):
    bad = tmp_path / "workcell.yaml"
    bad.write_text(content)
    res = _run("--workcell", str(bad), "ik", "0.3", "0.6", "0.9")
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert str(bad) in res.stderr and field in res.stderr


def test_missing_workcell_file_exits_2(tmp_path):
    res = _run("--workcell", str(tmp_path / "nope.yaml"), "ik", "0.3", "0.6", "0.9")
    assert res.returncode == 2
    assert "nope.yaml" in res.stderr and "Traceback" not in res.stderr


def test_scene_command_writes_the_camera_view(tmp_path, capsys):
    png, yml = tmp_path / "scene.png", tmp_path / "scene.yaml"
    argv = ["scene", "--kind", "single", "--seed", "1", "--width", "160", "--height", "90"]
    assert main([*argv, "--png", str(png), "--yaml", str(yml)]) == 0
    assert png.stat().st_size > 1000 and yml.is_file()
    assert "block 0:" in capsys.readouterr().out


def test_traj_command_writes_npz_and_plot(tmp_path):
    from qpcastle.traj import JointTrajectory

    npz, png = tmp_path / "t.npz", tmp_path / "t.png"
    argv = ["traj", "--from", "0.25", "0.35", "0.95", "0", "--to", "0.80", "0.60", "0.95", "90"]
    assert main([*argv, "--out", str(npz), "--plot", str(png)]) == 0
    traj = JointTrajectory.load_npz(npz)
    assert traj.duration > 0.5 and np.all(np.abs(traj.qd[[0, -1]]) < 1e-9)
    assert png.stat().st_size > 1000
