"""Recording a run: a short run with ``--record`` writes a Rerun recording that reads back with
rerun's own API and holds every entity the recording promises, and a 1280 x 720 video with one
frame per 1/fps s of the simulated time it covers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import rerun as rr

from qpcastle.run import RunOptions, run_task


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("recorded")
    rrd = out / "run.rrd"
    rep, code = run_task(
        RunOptions(
            config="config/single.yaml",
            seed=3,
            out=str(out),
            record=str(rrd),
            quiet=True,
            perception_s=0.5,
            planning_s=0.0,
        )
    )
    return rep, code, rrd


def test_a_recorded_run_reads_back_with_every_entity(recorded):
    rep, code, rrd = recorded
    assert code == 0 and rep.status == "success"
    assert rep.files["recording"] == str(rrd) and rrd.stat().st_size > 0
    assert not list(rrd.parent.glob(".*.tmp"))  # written whole, under its name
    store = rr.chunk.RrdReader(rrd).store()
    schema = store.schema()
    paths = set(schema.entity_paths())
    wanted = {
        "/world/camera",  # the camera's pose and pinhole
        "/world/camera/image",  # its colour frames
        "/world/camera/image/detections",  # the detector's boxes
        "/world/camera_depth/depth",  # its depth
        "/world/cloud",  # the points after the filters
        "/world/segments",  # the point sets read as blocks
        "/world/belief/blocks",  # the estimated block poses
        "/world/design/targets",  # the targets
        "/world/plan/tcp",  # the planned tcp paths
        "/log/events",  # the supervisor's states
        "/arm/q/joint1",  # the joint trajectory
        "/arm/tcp_lag_mm",  # tracking errors
        "/kpi/total_sim_s",  # the KPIs
        "/world/sim/wrist_3_link",  # the arm moving
        "/world/sim/finger_left",  # the gripper
    }
    assert wanted <= paths, sorted(wanted - paths)
    assert any(p.startswith("/world/sim/block_") for p in paths)  # the blocks themselves
    kinds = set(schema.archetypes())
    for a in ("Pinhole", "EncodedImage", "DepthImage", "Boxes2D", "Boxes3D", "Points3D",
              "LineStrips3D", "TextLog", "Scalars", "Transform3D", "Mesh3D"):  # fmt: skip
        assert f"rerun.archetypes.{a}" in kinds, a
    # the timeline is the robot's clock: the last KPI is logged at the run's end
    assert "sim" in {c.name for c in schema.index_columns()}


def _positions(store, entity: str) -> np.ndarray:
    """The recorded positions (N, 3) (m) of ``entity``'s transform over time."""
    out = []
    for chunk in store.stream().to_chunks():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        col = rb.column(rb.schema.get_field_index("Transform3D:translation")).to_pylist()
        out += [v[0] for v in col if v]
    return np.array(out)


def test_the_recording_moves_the_arm_and_the_block_it_placed(recorded):
    """The flange travels the run's moves (sampled 25 times a simulated second) and the
    block's body, picked up, ends at least 0.1 m from where it lay."""
    rep, code, rrd = recorded
    store = rr.chunk.RrdReader(rrd).store()
    flange = _positions(store, "/world/sim/tool0")
    assert len(flange) > 25 * 0.5 * rep.kpis["total_sim_s"]  # 25 samples a simulated second
    assert np.linalg.norm(np.diff(flange, axis=0), axis=1).sum() > 0.5  # m travelled
    (block,) = [p for p in store.schema().entity_paths() if p.count("/") == 3
                and p.startswith("/world/sim/block_")]  # fmt: skip
    b = _positions(store, block)
    assert np.linalg.norm(b[-1] - b[0]) > 0.1  # picked up and placed elsewhere


def test_the_video_is_1280_by_720_with_one_frame_per_period(recorded):
    rep, code, rrd = recorded
    v = rep.video
    assert (v["width"], v["height"]) == (1280, 720)
    cap = cv2.VideoCapture(rep.files["video"])
    try:
        size = (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        ok, first = cap.read()
    finally:
        cap.release()
    assert size == (1280, 720) and ok
    # a frame at 0, 1/fps, 2/fps ... up to the simulated seconds the video covers
    expected = math.floor(v["seconds"] * v["fps"] + 1e-6) + 1
    assert abs(frames - expected) <= 1 and frames == v["frames"]
    assert v["seconds"] >= rep.kpis["total_sim_s"]
    # the caption bar is drawn over the top of every frame: darker than the scene below it
    assert float(np.mean(first[:20])) < float(np.mean(first[40:200]))
