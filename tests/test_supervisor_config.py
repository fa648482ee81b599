"""Run configuration and castle design validation: bad input exits 2 with a message naming
the file and the field, no traceback, and no report that claims success."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from qpcastle.cli import main
from qpcastle.ik import load_ik_settings, make_solver
from qpcastle.model import RobotModel
from qpcastle.model.config_io import REPO_ROOT, ConfigError
from qpcastle.supervisor.config import load_run_config
from qpcastle.supervisor.motion import Motion
from qpcastle.supervisor.planner import validate_design
from qpcastle.traj import KinematicLimits
from qpcastle.traj.settings import load_traj_settings

CASTLE = REPO_ROOT / "config" / "castle.yaml"


@pytest.fixture(scope="module")
def reach():
    robot = RobotModel()
    ik = load_ik_settings()
    m = Motion(
        robot,
        None,
        make_solver("qp", robot, ik),
        KinematicLimits.from_robot(robot),
        load_traj_settings(),
        ik.keepout,
    )
    return robot, m.reachable


def _castle(**changes) -> dict:
    raw = yaml.safe_load(CASTLE.read_text())
    for k, v in changes.items():
        raw[k] = v
    return raw


def test_shipped_configs_load_and_castle_design_is_valid(reach):
    robot, reachable = reach
    for name in ("castle", "single", "per_class", "towers"):
        cfg = load_run_config(REPO_ROOT / "config" / f"{name}.yaml")
        assert cfg.task.kind == name
    cfg = load_run_config(CASTLE)
    targets = validate_design(cfg.task.design, robot.workcell, reachable, str(CASTLE))
    assert len(targets) == 8
    z = sorted(
        {round(t.T_world_block.translation[2] - robot.workcell.table.top_z, 4) for t in targets}
    )
    assert len(z) >= 2 and z[0] == 0.0  # two levels or more, built bottom-up
    assert [t.T_world_block.translation[2] for t in targets] == sorted(
        t.T_world_block.translation[2] for t in targets
    )
    lintel = next(t for t in targets if t.class_name == "X1-Y4-Z2")
    assert len(lintel.supports) == 2


def _design_with(block: dict) -> list:
    raw = _castle()
    return raw["task"]["design"] + [block]


@pytest.mark.parametrize(
    ("case", "field"),
    [
        ("floating", "task.design[8]"),
        ("overlap", "task.design[8]"),
        ("unreachable", "task.design[8]"),
        ("off_studs", "task.design[8]"),
    ],
)
def test_bad_designs_are_refused(reach, case, field):
    robot, reachable = reach
    cfg = load_run_config(CASTLE)
    extra = {
        # 20 mm above the table with nothing under it
        "floating": {"class": "X1-Y2-Z2", "x": 0.30, "y": 0.65, "z": 0.02, "yaw_deg": 0},
        # into the left keep
        "overlap": {"class": "X1-Y2-Z2", "x": 0.655, "y": 0.62, "z": 0.0, "yaw_deg": 0},
        # on the shoulder axis
        "unreachable": {"class": "X1-Y1-Z2", "x": 0.50, "y": 0.36, "z": 0.0, "yaw_deg": 0},
        # on the keep, 8 mm off its stud grid
        "off_studs": {"class": "X1-Y1-Z2", "x": 0.632, "y": 0.62, "z": 0.0375, "yaw_deg": 0},
    }[case]
    design = cfg.task.model_validate({"kind": "castle", "design": _design_with(extra)}).design
    with pytest.raises(ConfigError) as exc:
        validate_design(design, robot.workcell, reachable, "castle.yaml")
    assert exc.value.field == field
    assert "castle.yaml" in str(exc.value)


def _run_cli(tmp_path: Path, cfg_path: Path, capsys) -> tuple[int, str, dict]:
    report = tmp_path / "report.json"
    code = main(
        [
            "run",
            "--config",
            str(cfg_path),
            "--no-video",
            "--quiet",
            "--report",
            str(report),
            "--out",
            str(tmp_path / "out"),
        ]
    )
    err = capsys.readouterr().err
    data = json.loads(report.read_text()) if report.exists() else {}
    return code, err, data


def _write(tmp_path: Path, raw: dict | str) -> Path:
    p = tmp_path / "cfg.yaml"
    p.write_text(raw if isinstance(raw, str) else yaml.safe_dump(raw, sort_keys=False))
    return p


@pytest.mark.parametrize(
    ("case", "field"),
    [
        ("yaml_syntax", "line"),
        ("unknown_key", "supervisor.retries"),
        ("unknown_class", "task.design.0.class"),
        ("negative_limit", "supervisor.verify_pos_mm"),
        ("floating_block", "task.design[8]"),
        ("overlapping_block", "task.design[8]"),
        ("unreachable_pose", "task.design[8]"),
        ("missing_settings_file", "sim"),
        ("negative_robot_limit", "acceleration_limit"),
    ],
)
def test_cli_bad_input_exits_2_naming_file_and_field(tmp_path, capsys, case, field):
    raw = _castle()
    named = "cfg.yaml"
    if case == "yaml_syntax":
        raw = CASTLE.read_text().replace("kind: castle", "kind: [castle")
    elif case == "unknown_key":
        raw["supervisor"]["retries"] = 3
    elif case == "unknown_class":
        raw["task"]["design"][0]["class"] = "X9-Y9-Z9"
    elif case == "negative_limit":
        raw["supervisor"]["verify_pos_mm"] = -1.0
    elif case == "floating_block":
        raw["task"]["design"].append({"class": "X1-Y2-Z2", "x": 0.3, "y": 0.65, "z": 0.02})
    elif case == "overlapping_block":
        raw["task"]["design"].append({"class": "X1-Y2-Z2", "x": 0.655, "y": 0.62, "z": 0.0})
    elif case == "unreachable_pose":
        raw["task"]["design"].append({"class": "X1-Y1-Z2", "x": 0.5, "y": 0.36, "z": 0.0})
    elif case == "missing_settings_file":
        raw["sim"] = str(tmp_path / "nope.yaml")
    elif case == "negative_robot_limit":
        robot = yaml.safe_load((REPO_ROOT / "config" / "robot.yaml").read_text())
        robot["acceleration_limit"] = [-8.0] * 6
        rp = tmp_path / "robot_bad.yaml"
        rp.write_text(yaml.safe_dump(robot))
        raw["robot"] = str(rp)
        named = "robot_bad.yaml"
    cfg = _write(tmp_path, raw)
    code, err, report = _run_cli(tmp_path, cfg, capsys)
    assert code == 2
    assert "Traceback" not in err
    assert named in err and field in err, err
    assert report.get("status") == "invalid"


def test_cli_missing_config_file_exits_2(tmp_path, capsys):
    code, err, report = _run_cli(tmp_path, tmp_path / "absent.yaml", capsys)
    assert code == 2 and "absent.yaml" in err and "Traceback" not in err
    assert report.get("status") == "invalid"
