"""The state machine end to end on small fixed scenes, physics on (each run: seconds).

The supervisor sees camera frames, joint states and the gripper's width only; the assertions
use the report (its score is ground truth, computed outside the supervisor)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from qpcastle.perception.service import VisionService
from qpcastle.run import RunOptions, run_task
from qpcastle.sim import robot_io


def _config(tmp_path: Path, scene: dict | None, kind: str = "single", seed: int = 0) -> Path:
    raw = {"seed": seed, "task": {"kind": kind}, "scene": {"postures": ["upright"]}}
    if scene is not None:
        sp = tmp_path / "scene.yaml"
        sp.write_text(yaml.safe_dump(scene))
        raw["scene"] = {"file": str(sp)}
    p = tmp_path / "run.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


def _run(tmp_path: Path, cfg: Path):
    rep, code = run_task(
        RunOptions(
            config=str(cfg), out=str(tmp_path / "out"), video=False, quiet=True, perception_s=0.5
        )
    )
    return rep, code


def _run_saved(tmp_path: Path, scene: str, kind: str):
    """A run of task ``kind`` on the saved scene ``tests/scenes/<scene>``."""
    path = Path(__file__).parent / "scenes" / scene
    cfg = tmp_path / "run.yaml"
    cfg.write_text(
        yaml.safe_dump({"seed": 0, "task": {"kind": kind}, "scene": {"file": str(path)}})
    )
    return _run(tmp_path, cfg)


def _run_blocks(tmp_path: Path, *blocks: dict, kind: str = "single"):
    """A run of task ``kind`` on a scene of ``blocks`` (scene-file entries)."""
    return _run(tmp_path, _config(tmp_path, {"kind": kind, "blocks": list(blocks)}, kind=kind))


def _alter_perception(monkeypatch, first=lambda out: out, later=lambda out: out) -> None:
    """The scene perception's observations passed through ``first`` on its first call and
    through ``later`` after it."""
    observe = VisionService.observe_scene
    calls = {"n": 0}

    def altered(self, *a, **k):
        out, rejected, pts = observe(self, *a, **k)
        calls["n"] += 1
        return (first if calls["n"] == 1 else later)(out), rejected, pts

    monkeypatch.setattr(VisionService, "observe_scene", altered)


def _at_first_close(monkeypatch, move) -> dict:
    """Just before the gripper first closes, ``move`` changes the scene's first block: it is
    given that block's free-joint qpos (position, then quaternion) to change in place.
    Returns a dict whose ``"moved"`` says it happened."""
    original = robot_io.SimArm.move_gripper
    state = {"moved": False}

    def move_gripper(self, width):
        if not state["moved"] and width < self.gripper_width() - 1e-3:
            w = self.world
            adr = w.model.jnt_qposadr[int(np.flatnonzero(w.model.jnt_type == 0)[0])]
            move(w.data.qpos[adr : adr + 7])
            w.forward()
            state["moved"] = True
        return original(self, width)

    monkeypatch.setattr(robot_io.SimArm, "move_gripper", move_gripper)
    return state


def _events(tmp_path: Path) -> list[dict]:
    return [json.loads(x) for x in (tmp_path / "out" / "events.jsonl").open()]


def _first_action(events: list[dict]) -> dict:
    """The first event in which the arm acts on a block."""
    return next(e for e in events if e["state"] in ("RELOCATE", "REORIENT", "PICK"))


def _assert_placed(rep, code):
    assert code == 0, rep.to_dict()
    assert rep.status == "success"
    sc = rep.score
    assert sc["placed_ok"] == sc["required"] == 1
    assert sc["max_pos_err_mm"] <= 5.0 and sc["max_yaw_err_deg"] <= 5.0
    assert sc["collisions"] == 0
    assert rep.blocks[0].measured_pos_err_mm <= 4.0


def _assert_replanned(rep, code, seen_as: str, is_: str):
    """The one block, first taken for ``seen_as``, re-identified as ``is_`` before its pick
    (``seen_as``'s target dropped, not failed) and placed at ``is_``'s place within 5 mm."""
    assert code == 0 and rep.status == "success", rep.to_dict()
    assert rep.score["placed_ok"] == rep.score["required"] == 1
    assert rep.score["max_pos_err_mm"] <= 5.0
    assert [(b.class_name, b.status) for b in rep.blocks] == [
        (seen_as, "dropped"),
        (is_, "done"),
    ]


def test_single_block_end_to_end(tmp_path):
    rep, code = _run(tmp_path, _config(tmp_path, None, seed=0))
    _assert_placed(rep, code)
    k = rep.kpis
    assert 0 < k["perception_s"] < k["total_sim_s"]
    assert k["motion_s"] <= k["total_sim_s"] <= 12.0  # simulated seconds
    assert 0.05 < k["max_torque_ratio"] < 0.9  # the drives worked, with margin to their limits
    assert k["max_tcp_err_mm"] < 1.0
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["status"] == "success" and report["config_hash"]
    states = [json.loads(x)["state"] for x in (tmp_path / "out" / "events.jsonl").open()]
    for s in ("PERCEIVE", "PLAN", "PICK", "PLACE", "VERIFY", "DONE", "END"):
        assert s in states


def test_lying_block_is_turned_upright_then_placed(tmp_path):
    rep, code = _run_blocks(
        tmp_path, {"class": "X1-Y2-Z2", "posture": "side_x+", "xy": [0.30, 0.62], "yaw": 0.5}
    )
    _assert_placed(rep, code)
    assert rep.blocks[0].turns >= 1 and not rep.blocks[0].relocated


@pytest.mark.parametrize("posture", ["side_x+", "upright"])
def test_lying_block_in_the_inner_zone_is_relocated_first(tmp_path, posture):
    """0.21 m from the shoulder axis, inside the 0.30 m vertical-only zone: a lying block is
    moved out before its turn (no tilted grasp there); an upright one is carried to its
    target by the same vertical grasp."""
    rep, code = _run_blocks(
        tmp_path, {"class": "X1-Y2-Z2", "posture": posture, "xy": [0.68, 0.46], "yaw": 0.3}
    )
    _assert_placed(rep, code)
    b = rep.blocks[0]
    if posture == "upright":
        assert not b.relocated and b.turns == 0
    else:
        assert b.relocated and b.turns >= 1
    events = _events(tmp_path)
    first_move = next(e for e in events if e["state"] in ("RELOCATE", "REORIENT", "PICK"))
    assert first_move["state"] == ("PICK" if posture == "upright" else "RELOCATE")


def test_lying_block_near_the_table_edge_is_moved_in_before_its_turn(tmp_path):
    """An X1-Y2-Z2 on its side, its body's centre 40 mm from the table's edge (x = 0): turned
    upright in the gripper it would stand 31.5 mm (half its length) either side of that
    centre, so it is first relocated to a free spot at least that far (and 10 mm) in."""
    rep, code = _run_blocks(
        tmp_path, {"class": "X1-Y2-Z2", "posture": "side_x+", "xy": [0.04, 0.60], "yaw": 1.5708}
    )
    _assert_placed(rep, code)
    b = rep.blocks[0]
    assert b.relocated and b.turns >= 1
    events = _events(tmp_path)
    moves = [e for e in events if e["state"] in ("RELOCATE", "REORIENT", "PICK")]
    assert moves[0]["state"] == "RELOCATE" and "table's edge" in moves[0]["detail"]
    spot = next(e["detail"] for e in moves if e["detail"].startswith("to ("))
    x, y = (float(v) for v in spot[4 : spot.index(")")].split(","))
    assert min(x, y, 1.0 - x, 0.8 - y) >= 0.0315 + 0.01 - 1e-9


def test_flat_block_by_the_edge_is_pushed_over_where_it_lies(tmp_path):
    """An X1-Y4-Z1 on its long side, 55 mm from the table's edge (y = 0.8), its open bottom
    toward the table's middle: nearer the edge than half its length and 10 mm, but the
    tip-over push lands it on the table (its own check), so it is pushed there and not first
    relocated by a grasp across its studs (towers 139: such a grasp slipped and the retreat
    dragged the block off the table)."""
    rep, code = _run_blocks(
        tmp_path, {"class": "X1-Y4-Z1", "posture": "tilted_2", "xy": [0.55, 0.745], "yaw": -1.5708}
    )
    _assert_placed(rep, code)
    b = rep.blocks[0]
    assert not b.relocated and b.turns >= 1
    first = _first_action(_events(tmp_path))
    assert first["state"] == "REORIENT" and "tip-over push" in first["detail"]


def test_failed_grasp_is_detected_and_retried(tmp_path, monkeypatch):
    """The block is pushed 8 cm away just before the first close: the gripper closes on air,
    reports it, and the supervisor perceives again and picks the block where it now is."""

    def push(qpos):
        qpos[1] += 0.08  # y: clear of the pads

    state = _at_first_close(monkeypatch, push)
    rep, code = _run_blocks(
        tmp_path, {"class": "X1-Y2-Z2", "posture": "upright", "xy": [0.25, 0.60], "yaw": 0.2}
    )
    assert state["moved"]
    _assert_placed(rep, code)
    assert rep.blocks[0].attempts == 2
    assert rep.blocks[0].held == 1  # the grasp on air held nothing


def test_a_grasp_that_lands_a_pad_on_the_block_stops_and_is_retried(tmp_path, monkeypatch):
    """The first perception is made to read the block 24 mm off along its x axis (the
    closing axis): the descent lands the -x pad on the block's top.  The protective stop
    halts it (the arm does not press the block into the table or shove it); the supervisor
    backs off, perceives again and picks the block where it stands (without the stop, the
    descent knocked it onto its side 9 cm away, and the run failed)."""
    off = pin.SE3(np.eye(3), np.array([0.024, 0.0, 0.0]))
    _alter_perception(
        monkeypatch,
        first=lambda out: [replace(o, T_world_block=o.T_world_block * off) for o in out],
    )
    rep, code = _run_blocks(
        tmp_path, {"class": "X1-Y2-Z2", "posture": "upright", "xy": [0.30, 0.60], "yaw": 0.3}
    )
    _assert_placed(rep, code)
    assert rep.kpis["protective_stops"] == 1
    assert rep.blocks[0].attempts == 2
    events = _events(tmp_path)
    assert any(e["state"] == "STOP" for e in events)
    # every move is in the event log, the stopped one with its cause
    stopped = [e for e in events if e["state"] == "MOVE" and "protective stop" in e["detail"]]
    assert [e["block"] for e in stopped] == ["transfer"]
    picks = [e["detail"] for e in events if e["state"] == "PICK"]
    xy = np.array([float(v) for v in picks[1].split("(")[1].rstrip(")").split(",")])
    assert np.linalg.norm(xy - [0.30, 0.60]) <= 0.005  # where it stood


def test_a_lying_block_by_the_box_is_moved_by_a_grasp_across_its_studs(tmp_path):
    """Castle 147: an X2-Y2-Z2 on its side, 6 cm from the box.  Its grasps across x put the
    housing's long side 5 mm from the box (no vertical grasp, no tilted grasp for a turn):
    it is moved away from the box by a grasp across its studs, then turned and placed."""
    rep, code = _run_blocks(
        tmp_path, {"class": "X2-Y2-Z2", "posture": "side_x+", "xy": [0.155, 0.232], "yaw": -2.637}
    )
    _assert_placed(rep, code)
    assert rep.blocks[0].relocated
    first = _first_action(_events(tmp_path))
    assert first["state"] == "RELOCATE"


def test_a_lying_block_misread_is_not_batted_off_the_table_by_the_grasp(tmp_path):
    """Towers 125's X1-Y2-Z1, alone: stood on its end by the box, leaning; the camera reads it
    leaning the other way (tilted_0 for tilted_1).  The relocation grasp's pads meet it on the
    way down.  At the transfer's speed (about 0.6 m/s there) that touch, one control tick
    long, shot the block 0.5 m, off the table, and the run failed.  The last 40 mm of a lying
    block's descent are a slow vertical line: the same grasp holds it, and it is relocated,
    turned upright and placed."""
    rep, code = _run_blocks(
        tmp_path,
        {
            "class": "X1-Y2-Z1",
            "position": [0.13839, 0.24401, 0.89985],
            "quat": [-0.45589, 0.52841, 0.54227, -0.46785],
        },
    )
    _assert_placed(rep, code)
    assert rep.score["off_table"] == 0
    b = rep.blocks[0]
    assert b.relocated and b.relocations == 1  # the first relocation grasp held it


def test_a_block_lost_at_its_relocation_grasp_fails_its_target(tmp_path, monkeypatch):
    """A lying block in the inner zone is relocated; as its grasp closes, the block is put
    on the floor (as pads shot blocks off the table in towers 125, 140 and 148).  The table
    is then clear, but the block was seen where the grasp went: the target fails (it had
    been dropped as never there, and the run reported a success)."""

    def throw(qpos):
        qpos[:3] = [-0.5, 0.4, 0.1]  # the floor

    state = _at_first_close(monkeypatch, throw)
    rep, code = _run_blocks(
        tmp_path,
        {"class": "X1-Y2-Z2", "posture": "side_x+", "xy": [0.70, 0.50], "yaw": 0.3},
        kind="per_class",
    )
    assert state["moved"]
    assert code == 1 and rep.status == "failed"
    b = rep.blocks[0]
    assert b.status == "failed" and "lost at its relocation" in b.reason
    assert b.relocations == 1 and b.held == 0


@pytest.mark.parametrize("ik", ["dls"])
def test_single_with_the_reports_dls_solver(tmp_path, ik):
    cfg = _config(tmp_path, None, seed=1)
    rep, code = run_task(
        RunOptions(
            config=str(cfg),
            ik=ik,
            out=str(tmp_path / "o"),
            video=False,
            quiet=True,
            perception_s=0.5,
        )
    )
    assert rep.ik == "dls"
    _assert_placed(rep, code)


def test_a_block_taken_for_its_look_alike_is_replanned_before_the_pick(tmp_path, monkeypatch):
    """The first perception is made to take an upright X2-Y2-Z2-FILLET for an X2-Y2-Z2 (as
    it does for one lying on its side): before the pick the block is measured with its
    class's look-alikes as rivals, found to be the fillet, and placed at the fillet's place
    (the plain block's target is dropped, not failed)."""
    _alter_perception(
        monkeypatch, first=lambda out: [replace(o, class_name="X2-Y2-Z2") for o in out]
    )
    rep, code = _run_blocks(
        tmp_path, {"class": "X2-Y2-Z2-FILLET", "posture": "upright", "xy": [0.45, 0.70], "yaw": 0.4}
    )
    _assert_replanned(rep, code, "X2-Y2-Z2", "X2-Y2-Z2-FILLET")


def test_a_reading_that_cannot_tell_look_alikes_apart_gets_a_second_look(tmp_path, monkeypatch):
    """The first perception is made to read an upright X2-Y2-Z2-FILLET as an X2-Y2-Z2 by a
    margin of 0.01 over the fillet: the arm takes the wrist camera over the block, whose
    close reading (the fillet, by a clear margin) replaces the first one before any target
    is planned on it; the fillet is placed at its place, no target dropped."""
    _alter_perception(
        monkeypatch,
        first=lambda out: [
            replace(o, class_name="X2-Y2-Z2", runner_up="X2-Y2-Z2-FILLET", class_margin=0.01)
            for o in out
        ],
    )
    rep, code = _run_blocks(
        tmp_path, {"class": "X2-Y2-Z2-FILLET", "posture": "upright", "xy": [0.45, 0.70], "yaw": 0.4}
    )
    looks = [e for e in _events(tmp_path) if e["state"] == "SECOND_LOOK"]
    assert len(looks) == 1 and "-> X2-Y2-Z2-FILLET/upright" in looks[0]["detail"], looks
    margin = float(looks[0]["detail"].split("margin ")[-1].split(" ")[0])
    assert margin > 0.05
    assert code == 0 and rep.status == "success", rep.to_dict()
    assert [(b.class_name, b.status) for b in rep.blocks] == [("X2-Y2-Z2-FILLET", "done")]
    assert rep.score["placed_ok"] == 1 and rep.score["max_pos_err_mm"] <= 5.0


def test_a_long_block_taken_for_a_short_one_is_replanned_before_the_pick(tmp_path, monkeypatch):
    """Towers 145: an X1-Y3-Z2-FILLET (95 mm long) far from the camera was read as an
    X1-Y2-Z2-CHAMFER (63 mm), picked, placed and accepted at the CHAMFER's place.  The first
    perception is made to read one so, centred 16 mm toward one end: before the pick the
    block is measured on its footprint stretched to the longer classes' of its width and
    height, found to be the FILLET, and placed at the FILLET's place."""
    shift = pin.SE3(np.eye(3), np.array([0.0, 0.016, 0.0]))

    def as_chamfer(out):
        return [
            replace(o, class_name="X1-Y2-Z2-CHAMFER", T_world_block=o.T_world_block * shift)
            for o in out
        ]

    _alter_perception(monkeypatch, first=as_chamfer)
    rep, code = _run_blocks(
        tmp_path, {"class": "X1-Y3-Z2-FILLET", "posture": "upright", "xy": [0.45, 0.60], "yaw": 0.4}
    )
    _assert_replanned(rep, code, "X1-Y2-Z2-CHAMFER", "X1-Y3-Z2-FILLET")
    seen = [e["detail"] for e in _events(tmp_path) if e["state"] == "REIDENTIFY"]
    assert seen == ["X1-Y2-Z2-CHAMFER/upright -> X1-Y3-Z2-FILLET/upright"]


def test_twinfillet_on_its_fillet_is_tipped_upright_in_one_turn(tmp_path):
    """An X1-Y2-Z2-TWINFILLET resting on a fillet is three turns from upright, the first onto
    its stud tops, from which it rolls back (castles 105 and 134 lost their top block so).  A
    quarter tip leaves it 33 deg from upright and it settles there: one turn."""
    rep, code = _run_blocks(
        tmp_path,
        {"class": "X1-Y2-Z2-TWINFILLET", "posture": "tilted_0", "xy": [0.45, 0.70], "yaw": 3.0},
    )
    _assert_placed(rep, code)
    assert rep.blocks[0].turns == 1
    events = _events(tmp_path)
    turn = next(e for e in events if e["state"] == "REORIENT")
    assert turn["detail"].startswith("tilted_0 -> unstable")


def test_a_block_by_the_box_whose_grasp_keeps_less_than_the_usual_margin_is_picked(tmp_path):
    """per_class 117: an upright X1-Y1-Z2 in the inner zone, 60 mm from the box; its best
    vertical grasp keeps the housing 10.4-11.3 mm from the box (the yaw read varies), short
    of the usual 12 mm but outside the QP's 10 mm, and the block is too short to shift the
    grasp along: it is picked so, at the first attempt (five failed before)."""
    rep, code = _run_blocks(
        tmp_path, {"class": "X1-Y1-Z2", "posture": "upright", "xy": [0.33, 0.231], "yaw": -0.868}
    )
    _assert_placed(rep, code)
    assert rep.blocks[0].attempts == 1 and not rep.blocks[0].relocated


def test_an_arm_that_cannot_go_home_fails_its_target_and_the_run_reports(tmp_path, monkeypatch):
    """Towers 103: after a turn's line was refused at the shoulder keep-out's boundary the way
    home was refused too, and the MotionError ended the run with no report.  Here the pick is
    made to fail, the camera then to see nothing, and every move home to be refused: the
    target fails with that reason, and the report (status failed, exit 1) is written."""
    from qpcastle.supervisor.motion import Motion, MotionError
    from qpcastle.supervisor.skills import SkillError, Skills

    def no_pick(self, obs, strict=True, across=None, plan=None):
        raise SkillError("grasp check: made to fail")

    def no_home(self, q_home, gripper_width=None):
        raise MotionError("path not followable (made to fail)")

    _alter_perception(monkeypatch, later=lambda out: [])  # the camera sees nothing after
    monkeypatch.setattr(Skills, "pick", no_pick)
    monkeypatch.setattr(Motion, "home", no_home)
    rep, code = _run_blocks(
        tmp_path, {"class": "X1-Y2-Z2", "posture": "upright", "xy": [0.45, 0.70], "yaw": 0.4}
    )
    assert code == 1 and rep.status == "failed"
    assert rep.blocks[0].status == "failed"
    assert rep.blocks[0].reason.startswith("the arm cannot go home")
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["status"] == "failed" and report["kpis"]["total_sim_s"] > 0


def test_ctrl_c_midway_writes_an_interrupted_report_with_the_outcomes_so_far(tmp_path, monkeypatch):
    """Ctrl-C during the first place: the report is written (status interrupted, exit 1),
    with the block's outcome so far and the simulated time spent."""
    from qpcastle.supervisor.skills import Skills

    def ctrl_c(self, *a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(Skills, "place", ctrl_c)
    rep, code = _run(tmp_path, _config(tmp_path, None, seed=0))
    assert code == 1 and rep.status == "interrupted"
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["status"] == "interrupted" and report["blocks"][0]["held"] == 1
    assert 0.5 < report["kpis"]["total_sim_s"] < 12.0


def test_a_castle_is_built_among_blocks_the_design_does_not_use(tmp_path):
    """The supervisor is given the design, not the scene: two blocks of classes the design
    lacks lie on the table (tests/scenes/castle_column_with_distractors.yaml).  The column is
    built, placed within the scoring's 5 mm / 5 deg, with no block off the table and no arm
    contact."""
    scene = Path(__file__).parent / "scenes" / "castle_column_with_distractors.yaml"
    raw = {
        "seed": 0,
        "task": {
            "kind": "castle",
            "design": [
                {"class": "X2-Y2-Z2", "x": 0.780, "y": 0.620, "z": 0.0},
                {"class": "X1-Y1-Z2", "x": 0.764, "y": 0.604, "z": 0.0375},
            ],
        },
        "scene": {"file": str(scene)},
    }
    cfg = tmp_path / "castle.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    rep, code = _run(tmp_path, cfg)
    assert code == 0 and rep.status == "success", rep.message
    assert rep.score["placed_ok"] == rep.score["required"] == 2
    assert rep.score["max_pos_err_mm"] <= 5.0 and rep.score["max_yaw_err_deg"] <= 5.0
    assert rep.score["off_table"] == 0
    assert rep.score["collisions"] == 0  # the arm touched no block it was not handling


@pytest.mark.parametrize(
    "scene", ["upright_square_block_hugging_the_box.yaml", "upright_chamfer_hugging_the_box.yaml"]
)
def test_an_upright_block_out_of_every_vertical_grasp_by_the_box_is_carried_away_tilted(
    tmp_path, scene
):
    """An upright block 15 mm from the box: no vertical grasp keeps the housing off the box
    (the first pick is refused before the arm moves), so a grasp tilted about its closing
    axis, the housing leaning away from the box, carries it to a free spot, upright; it is
    then picked as usual and placed within 5 mm and 5 deg, with no arm contact."""
    path = Path(__file__).parent / "scenes" / scene
    raw = {"seed": 0, "task": {"kind": "single"}, "scene": {"file": str(path)}}
    cfg = tmp_path / "run.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    rep, code = _run(tmp_path, cfg)
    _assert_placed(rep, code)
    events = _events(tmp_path)
    first = _first_action(events)
    assert first["state"] == "PICK"
    carried = [e for e in events if e["state"] == "RELOCATE" and "tilted grasp" in e["detail"]]
    assert len(carried) == 1
    assert rep.blocks[0].relocated and rep.blocks[0].held == 1
    assert not any(e["state"] == "STOP" for e in events)


def test_a_class_read_on_two_blocks_in_per_class_is_looked_at_again_turned(tmp_path):
    """A2 has one block of each class.  An upright CHAMFER lies along the camera's view with
    its slope turned away, hidden behind its own full-height end: the first perception reads
    it as an X1-Y1-Z2, the class of another block (tests/scenes/
    chamfer_hidden_slope_beside_a_square_block.yaml).  A block of the class read twice is
    turned 90 degrees where it stands before any is placed; seen again, the CHAMFER is read
    as itself and every block goes to its own class's place, within 5 mm and 5 deg.  The
    look after the last target is from home."""
    rep, code = _run_saved(tmp_path, "chamfer_hidden_slope_beside_a_square_block.yaml", "per_class")
    events = _events(tmp_path)
    first_seen = next(e for e in events if e["state"] == "SEEN")["detail"]
    turned = [
        e for e in events if e["state"] == "RELOCATE" and "read on more than one" in e["detail"]
    ]
    if "CHAMFER" in first_seen:
        # read as itself at once (in any orientation, perception/leaning.py): nothing turned
        assert first_seen.count("X1-Y1-Z2/") == 1 and not turned
    else:
        assert first_seen.count("X1-Y1-Z2/") == 2
        assert 1 <= len(turned) <= 3
    assert code == 0 and rep.status == "success", rep.message
    # the table is judged after the last target on a frame taken from home (the arm out of
    # the camera's view)
    look = next(
        i
        for i, e in enumerate(events)
        if e["state"] == "PERCEIVE" and e["block"] == "after the last target"
    )
    done = max(i for i, e in enumerate(events[:look]) if e["state"] == "DONE")
    assert any(e["state"] == "MOVE" and e["detail"].endswith("(home)") for e in events[done:look])
    sc = rep.score
    assert sc["placed_ok"] == sc["required"] == 3
    assert sc["max_pos_err_mm"] <= 5.0 and sc["max_yaw_err_deg"] <= 5.0
    assert sc["off_table"] == 0


def test_leaning_blocks_are_laid_down_on_the_table_first_then_every_block_is_placed(tmp_path):
    """A block leaning on another (tests/scenes/leaning_block_on_a_lying_square_block.yaml),
    read in 6 DoF as leaning: before any target, it is carried keeping its pose and put
    down with its low edge on the table, where it falls onto a face (LAY_DOWN, no failure),
    and the table is perceived again; then both blocks are placed within 5 mm / 5 deg by
    ground truth."""
    rep, code = _run_saved(tmp_path, "leaning_block_on_a_lying_square_block.yaml", "towers")
    events = _events(tmp_path)
    acts = [
        e for e in events if e["state"] in ("LAY_DOWN", "UNHEAP", "PICK", "RELOCATE", "REORIENT")
    ]
    lay = [e for e in acts if e["state"] == "LAY_DOWN"]
    assert [e["state"] for e in acts[: len(lay)]] == ["LAY_DOWN"] * len(lay)
    assert [e["block"].split()[0] for e in lay] == ["X1-Y1-Z2"]
    assert not any("failed" in e["detail"] for e in lay)
    seen = [e["detail"] for e in events if e["state"] == "SEEN"]
    assert seen[0].count("/leaning") == 1 and "/leaning" not in seen[len(lay)]
    assert code == 0 and rep.status == "success", rep.message
    assert rep.score["placed_ok"] == rep.score["required"] == 2
    assert rep.score["max_pos_err_mm"] <= 5.0 and rep.score["max_yaw_err_deg"] <= 5.0


def test_a_block_lying_on_another_is_taken_to_the_table_first(tmp_path):
    """A heap of two (tests/scenes/heap_upright_block_on_a_lying_square_block.yaml): before any
    target, the upright block lying on the other is carried to the table (its grasp mid-block,
    above the block below); then every block is placed, within 5 mm / 5 deg by ground truth,
    the arm touching nothing it was not handling."""
    rep, code = _run_saved(tmp_path, "heap_upright_block_on_a_lying_square_block.yaml", "towers")
    events = _events(tmp_path)
    acts = [e for e in events if e["state"] in ("UNHEAP", "PICK", "RELOCATE", "REORIENT")]
    assert acts[0]["state"] == "UNHEAP" and acts[0]["block"].startswith("X1-Y2-Z2 ")
    assert not any("failed" in e["detail"] for e in events if e["state"] == "UNHEAP")
    assert code == 0 and rep.status == "success", rep.message
    assert rep.score["placed_ok"] == rep.score["required"] == 3
    assert rep.score["max_pos_err_mm"] <= 5.0 and rep.score["max_yaw_err_deg"] <= 5.0
    assert rep.score["collisions"] == 0


def test_a_block_lying_too_near_another_for_the_pads_is_pushed_clear_then_built(tmp_path):
    """Two X1-Y1-Z2 lying on their sides 6 mm apart
    (tests/scenes/two_small_blocks_lying_side_by_side_6mm_apart.yaml): the open pads of every
    grasp of either would come down on the other (without this rule the relocation's grasp
    came down on it, a protective stop, five times over).  The first is pushed along the
    other's side by the slide distance before any grasp, with no protective stop in the
    run; then both are turned and stacked, within 5 mm / 5 deg by ground truth."""
    rep, code = _run_saved(tmp_path, "two_small_blocks_lying_side_by_side_6mm_apart.yaml", "towers")
    events = _events(tmp_path)
    acts = [e for e in events if e["state"] in ("PICK", "RELOCATE", "REORIENT", "STOP")]
    pushes = [e for e in acts if "pads would come down" in e["detail"]]
    assert len(pushes) >= 1 and "pushed 60 mm" in pushes[0]["detail"]
    assert acts.index(pushes[0]) <= 1  # before any grasp of a block
    assert not any(e["state"] == "STOP" for e in events)
    assert rep.kpis["protective_stops"] == 0
    assert code == 0 and rep.status == "success", rep.message
    assert rep.score["placed_ok"] == rep.score["required"] == 2
    assert rep.score["max_pos_err_mm"] <= 5.0 and rep.score["max_yaw_err_deg"] <= 5.0
