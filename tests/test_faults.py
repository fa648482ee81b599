"""Faults injected into the simulation (qpcastle.sim.faults) and the supervisor's recovery from
them: each injector fires and is logged; a dead frame is captured again; a block knocked off
the build is found by the final check and put back; a block that slips out of the grip is
found and placed.  The supervisor is never told of a fault: the assertions use the report
(its score and its fault log are the simulation's, outside the supervisor)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
import yaml
from joint_moves import quintic

from qpcastle.cell import CameraIntrinsics, Frame
from qpcastle.model.faults import FaultSpec
from qpcastle.model.workcell import load_workcell
from qpcastle.perception.frame_check import FrameCheckSettings, depth_noise_mm, frame_problem
from qpcastle.run import RunOptions, run_task
from qpcastle.sim import Executor
from qpcastle.sim.faults import FaultInjector
from qpcastle.sim.robot_io import SimCamera
from qpcastle.sim.scenes import load_scene_yaml, scene_world
from qpcastle.sim.truth import block_poses
from qpcastle.supervisor.clock import RobotClock
from qpcastle.supervisor.config import RecoverySettings
from qpcastle.supervisor.looking import Observer

SCENES = Path(__file__).parent / "scenes"
COLUMN = [  # the two-block column of test_a_castle_is_built_among_blocks_the_design_does_not_use
    {"class": "X2-Y2-Z2", "x": 0.780, "y": 0.620, "z": 0.0},
    {"class": "X1-Y1-Z2", "x": 0.764, "y": 0.604, "z": 0.0375},
]


@pytest.fixture(scope="module")
def cell(robot):
    """A world of the column scene's four blocks, its executor and its camera."""
    scene = load_scene_yaml(SCENES / "castle_column_with_distractors.yaml", load_workcell())
    world = scene_world(scene, robot)
    return world, Executor(world), SimCamera(world, seed=3)


def _injector(cell, robot, specs, targets=()):
    world, executor, camera = cell
    return FaultInjector(world, executor, camera, specs, 5, list(targets), robot).attach()


def _target_of_block(world, name: str) -> tuple[str, pin.SE3]:
    """A target exactly where block ``name`` stands now (it counts as built)."""
    return name.split("_", 2)[2], block_poses(world)[name]


# -- frames ------------------------------------------------------------------------------------
def test_a_rendered_frame_passes_the_frame_check_and_a_dead_or_noisy_one_does_not(cell, robot):
    """The depth noise estimated from a rendered frame is the camera's few mm (2 to 6 mm:
    0.8 mm + 1.5e-3 z^2 at 1 to 1.9 m); a dead frame (dropout) has no depth, a burst frame
    reads near its 40 mm; both are logged as fired."""
    world, _, camera = cell
    good = camera.capture()
    assert 1.0 <= depth_noise_mm(good.depth) <= 6.0
    assert frame_problem(good) == ""
    inj = _injector(cell, robot, [FaultSpec(name="dropout", rate=1.0, times=1)])
    try:
        dead = camera.capture()
        assert "depth on 0 %" in frame_problem(dead)
        assert frame_problem(camera.capture()) == ""  # fired once only
    finally:
        inj.detach()
    inj = _injector(cell, robot, [FaultSpec(name="burst", rate=1.0, times=1, noise_mm=40.0)])
    try:
        noisy = camera.capture()
        assert 30.0 <= depth_noise_mm(noisy.depth) <= 50.0
        assert "depth noise" in frame_problem(noisy)
    finally:
        inj.detach()
    assert [r["fired"] for r in inj.report()] == [1]
    assert inj.report()[0]["events"][0]["what"].startswith("frame 1")


def test_a_frame_that_cannot_be_read_is_captured_again():
    """The supervisor's frames: a dead one and a noisy one are captured again (each frame a
    frame period on the robot's clock, each retake logged); the third frame, readable, is
    used."""
    rng = np.random.default_rng(1)
    h, w = 48, 64
    K = CameraIntrinsics(width=w, height=h, fx=60.0, fy=60.0, cx=32.0, cy=24.0)

    def frame(depth, rgb=128):
        return Frame(
            np.full((h, w, 3), rgb, np.uint8), depth.astype(np.float32), K, pin.SE3.Identity(), 0.0
        )

    plane = 1.2 + 0.001 * rng.standard_normal((h, w))
    frames = [
        frame(np.full((h, w), np.nan), rgb=0),
        frame(plane + 0.05 * rng.standard_normal((h, w))),
        frame(plane),
    ]
    waited, logged = [], []
    ctx = SimpleNamespace(
        camera=SimpleNamespace(capture=lambda: frames.pop(0)),
        vision=SimpleNamespace(settings=SimpleNamespace(frame_check=FrameCheckSettings())),
        r=RecoverySettings(),
        arm=SimpleNamespace(wait=waited.append),
        log=lambda *a, **k: logged.append(a),
    )
    ctx.clock = RobotClock(ctx.arm)
    got = Observer(ctx).frame()
    assert np.allclose(got.depth, plane.astype(np.float32))
    assert len(waited) == 3 and all(0.03 <= s <= 0.2 for s in waited)
    assert [a[0] for a in logged] == ["RETAKE", "RETAKE"]


# -- the arm and the blocks --------------------------------------------------------------------
def test_an_injected_protective_stop_halts_a_move_midway(cell, robot):
    """A stop on the first move of at least 1 s: the move ends 30 to 70 % of the way, the
    executor says why, and the injector logs when."""
    world, executor, _ = cell
    q0 = world.arm_qpos().copy()
    traj = quintic(q0, q0 + np.array([0.3, -0.2, 0.2, 0.0, 0.0, 0.0]), duration=2.0)
    inj = _injector(cell, robot, [FaultSpec(name="stop", after=1)])
    try:
        res = executor.execute(traj)
    finally:
        inj.detach()
    assert "protective stop" in res.stopped
    ev = inj.report()[0]["events"]
    assert len(ev) == 1
    into = float(ev[0]["what"].split()[2])
    assert 0.6 - 0.01 <= into <= 1.4 + 0.01
    back = executor.execute(quintic(world.arm_qpos().copy(), q0, duration=1.0))
    assert back.stopped == ""  # it fired once


def test_a_bump_pushes_a_table_block_within_its_range_and_a_knock_takes_the_top_block_off(
    cell, robot
):
    """With one block counted as built (a target where it stands): the bump pushes another
    block 30-60 mm, turned 15-60 deg, onto a free place of the table; the knock takes the
    built block off, onto the table at least 0.12 m from the target.  Both logged."""
    world, executor, _ = cell
    state = world.state()
    before = block_poses(world)
    built = "block_0_X2-Y2-Z2"
    target = _target_of_block(world, built)
    inj = _injector(
        cell,
        robot,
        [FaultSpec(name="bump", after=1), FaultSpec(name="knock", after=1)],
        [target],
    )
    try:
        executor.settle(0.5)
    finally:
        inj.detach()
    rep = inj.report()
    assert [r["fired"] for r in rep] == [1, 1], rep
    after = block_poses(world)
    moved = {
        n: 1e3 * float(np.linalg.norm(after[n].translation[:2] - before[n].translation[:2]))
        for n in before
    }
    table_z = world.robot.workcell.table.top_z
    knocked = after[built].translation
    assert np.linalg.norm(knocked[:2] - target[1].translation[:2]) >= 0.12
    assert knocked[2] < table_z + 0.08  # on the table, not on another block
    bumped = [n for n, d in moved.items() if n != built and d > 5.0]
    assert len(bumped) == 1, moved
    assert 25.0 <= moved[bumped[0]] <= 75.0  # the push, the turn about its centre, settling
    world.restore(state)


# -- recovery, end to end ----------------------------------------------------------------------
def _castle_column(tmp_path: Path, faults: list[dict]) -> Path:
    raw = {
        "seed": 0,
        "task": {"kind": "castle", "design": COLUMN},
        "scene": {"file": str(SCENES / "castle_column_with_distractors.yaml")},
        "faults": faults,
    }
    cfg = tmp_path / "castle.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    return cfg


def _run(tmp_path: Path, cfg: Path, **kw):
    return run_task(
        RunOptions(
            config=str(cfg),
            out=str(tmp_path / "out"),
            video=False,
            quiet=True,
            perception_s=0.5,
            planning_s=0.1,  # fixed charges: the same simulated run every time
            **kw,
        )
    )


def _events(tmp_path: Path) -> list[dict]:
    return [json.loads(x) for x in (tmp_path / "out" / "events.jsonl").open()]


def test_a_block_knocked_off_the_finished_build_is_found_by_the_final_check_and_put_back(
    tmp_path,
):
    """The column's top block is knocked off once both blocks stand (after its verification):
    the final check of the build finds it missing, it is placed again, and ground truth has
    both within 5 mm / 5 deg at the end."""
    rep, code = _run(tmp_path, _castle_column(tmp_path, [{"name": "knock"}]))
    assert rep.faults[0]["fired"] == 1, rep.faults
    ev = _events(tmp_path)
    rebuilt = [e for e in ev if e["state"] == "REBUILD"]
    assert [e["block"] for e in rebuilt] == [rep.blocks[1].label]
    assert code == 0 and rep.status == "success", rep.message
    assert rep.score["placed_ok"] == rep.score["required"] == 2
    assert rep.blocks[1].rebuilds == 1
    assert rep.faults[0]["events"][0]["response"]["state"] == "REBUILD"
    knocked_at = rep.faults[0]["events"][0]["t"]
    last_done = max(
        e["t"] for e in ev if e["state"] == "DONE" and e["block"] == rep.blocks[1].label
    )
    assert last_done > knocked_at  # verified again after the knock


def _single_with(tmp_path: Path, block: dict, fault: dict):
    """The single task on a scene of ``block`` alone with ``fault``: (report, exit code)."""
    scene = tmp_path / "scene.yaml"
    scene.write_text(yaml.safe_dump({"kind": "single", "blocks": [block]}))
    raw = {"seed": 0, "task": {"kind": "single"}, "scene": {"file": str(scene)}, "faults": [fault]}
    cfg = tmp_path / "run.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    return _run(tmp_path, cfg)


def test_a_block_let_go_as_it_lands_on_the_build_is_verified_at_its_target(tmp_path):
    """The column's top block: a protective stop as it comes down onto the keep (within 3 mm
    above its target), the arm backs off and lets go.  The supervisor looks for it at its
    target first (the perception leaves out what stands on the build, so a look at the table
    does not find it), verifies it there and does not search the table: ground truth has
    both within 5 mm / 5 deg."""
    cfg = _castle_column(tmp_path, [{"name": "stop", "during": "landing", "after": 2}])
    rep, code = _run(tmp_path, cfg)
    assert rep.faults[0]["fired"] == 1, rep.faults
    top = rep.blocks[1].label
    ev = [e for e in _events(tmp_path) if e["block"] == top]
    stop = next(i for i, e in enumerate(ev) if e["state"] == "STOP")
    after = [e["state"] for e in ev[stop:]]
    assert "LOCATE" in after and "let go at its target" in ev[stop + after.index("LOCATE")][
        "detail"]  # fmt: skip
    assert after.index("VERIFY") < after.index("DONE")
    assert "PERCEIVE" not in after[: after.index("DONE")]  # verified, not searched for
    assert code == 0 and rep.status == "success", rep.message
    assert rep.score["placed_ok"] == rep.score["required"] == 2
    assert rep.score["max_pos_err_mm"] <= 5.0 and rep.score["max_yaw_err_deg"] <= 5.0


def test_a_block_that_slips_out_of_the_grip_is_found_and_placed(tmp_path):
    """Single task: the block slips out of the grip during its first carry; the supervisor
    notices (no block at its target, or the gripper closing on nothing), finds it where it
    fell and places it: ground truth within 5 mm / 5 deg."""
    block = {"class": "X1-Y2-Z2", "posture": "upright", "xy": [0.35, 0.45], "yaw": 0.5}
    rep, code = _single_with(tmp_path, block, {"name": "slip", "after": 1})
    assert rep.faults[0]["fired"] == 1, rep.faults
    assert code == 0 and rep.status == "success", rep.to_dict()
    assert rep.score["placed_ok"] == 1
    assert rep.score["max_pos_err_mm"] <= 5.0 and rep.score["max_yaw_err_deg"] <= 5.0


def test_dead_frames_at_a_third_of_the_captures_are_retaken_and_the_block_placed(tmp_path):
    """Single task with a third of the frames dead (dropout at rate 0.34): every dead frame is
    captured again, none read as an empty table; the block is placed."""
    block = {"class": "X2-Y2-Z2", "posture": "upright", "xy": [0.30, 0.40], "yaw": 0.2}
    rep, code = _single_with(tmp_path, block, {"name": "dropout", "rate": 0.34})
    fired = rep.faults[0]["fired"]
    assert fired >= 1, rep.faults
    retakes = [e for e in _events(tmp_path) if e["state"] == "RETAKE"]
    assert len(retakes) == fired
    # the report says how each was answered: a retake, within a frame period of it
    for e in rep.faults[0]["events"]:
        assert e["response"]["state"] == "RETAKE" and 0.0 <= e["response"]["after_s"] <= 0.5
    assert code == 0 and rep.status == "success", rep.message
    assert rep.score["placed_ok"] == 1


def test_a_design_target_whose_block_was_not_seen_is_run_again_when_it_is_seen(
    tmp_path, monkeypatch
):
    """The camera misses the column's X2-Y2-Z2 keep (no reading, no unread segment) until its
    target has failed as "no block of this class seen", and the X1-Y1-Z2 on it as "a block
    below it failed"; then it sees it again.  The final check's round runs both targets
    again (REBUILD, tried again) and ground truth has both within 5 mm / 5 deg at the end."""
    from qpcastle.perception.service import VisionService
    from qpcastle.supervisor.progress import NOT_SEEN, TargetProgress

    state = {"hidden": True}
    end = TargetProgress.end

    def ended(self, status, reason=""):
        if reason == NOT_SEEN:
            state["hidden"] = False
        return end(self, status, reason)

    observe = VisionService.observe_scene

    def missing_keep(self, *a, **k):
        out, rejected, pts = observe(self, *a, **k)
        if state["hidden"]:
            return [o for o in out if o.class_name != "X2-Y2-Z2"], [], pts
        return out, rejected, pts

    monkeypatch.setattr(TargetProgress, "end", ended)
    monkeypatch.setattr(VisionService, "observe_scene", missing_keep)
    rep, code = _run(tmp_path, _castle_column(tmp_path, []))
    ev = _events(tmp_path)
    failed = [e["block"] for e in ev if e["state"] == "FAILED"]
    assert failed[:2] == [rep.blocks[0].label, rep.blocks[1].label]
    again = [e["block"] for e in ev if e["state"] == "REBUILD" and "tried again" in e["detail"]]
    assert again == [rep.blocks[0].label, rep.blocks[1].label]
    assert code == 0 and rep.status == "success", rep.message
    assert rep.score["placed_ok"] == rep.score["required"] == 2
    assert rep.score["max_pos_err_mm"] <= 5.0 and rep.score["max_yaw_err_deg"] <= 5.0


def test_each_fault_event_is_given_the_first_recovery_after_it():
    """The report's fault events carry the supervisor's first recovery event at or after
    them (moves and verifications are not recoveries), with the seconds it took; none after
    it: None."""
    from qpcastle.eval import with_responses

    faults = [
        {"fault": "stop", "fired": 1, "events": [{"fault": "stop", "t": 10.0, "what": "x"}]},
        {"fault": "bump", "fired": 1, "events": [{"fault": "bump", "t": 30.0, "what": "y"}]},
    ]
    events = [
        {"t": 9.0, "state": "RETRY", "block": "a", "detail": "before"},
        {"t": 10.2, "state": "MOVE", "block": "line", "detail": "stopped"},
        {"t": 10.2, "state": "STOP", "block": "a", "detail": "protective stop"},
        {"t": 12.0, "state": "RETRY", "block": "a", "detail": "later"},
        {"t": 31.0, "state": "DONE", "block": "b", "detail": ""},
    ]
    out = with_responses(faults, events)
    r = out[0]["events"][0]["response"]
    assert r["state"] == "STOP" and r["after_s"] == pytest.approx(0.2)
    assert out[1]["events"][0]["response"] is None
    assert faults[0]["events"][0].get("response") is None  # the input is not changed
