"""Planning without motion: re-orientation turn search, tower targets, free spots."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.model import load_workcell
from qpcastle.model.blocks import BLOCK_CLASSES
from qpcastle.supervisor.config import TaskConfig
from qpcastle.supervisor.planner import footprint_radius, free_spot, task_targets
from qpcastle.supervisor.skills import reorientation_plan

WORKCELL = load_workcell()


def _face_R(cls: str, face: str, yaw: float = 0.4) -> np.ndarray:
    R_face = np.asarray(BLOCK_CLASSES[cls].resting_face(face).R_face)
    return pin.utils.rotate("z", yaw) @ R_face


@pytest.mark.parametrize(
    ("cls", "face", "turns"),
    [
        ("X1-Y2-Z2", "upright", 0),
        ("X1-Y2-Z2", "side_x+", 1),  # a quarter turn about the 63 mm axis
        ("X1-Y2-Z2", "upside_down", 2),  # over an end, both about the 31 mm axis
        ("X1-Y4-Z2", "side_x-", 2),  # the 127 mm axis does not fit: via the end
        ("X1-Y2-Z1", "tilted_2", 1),
        ("X2-Y2-Z2-FILLET", "end_y+", 1),
    ],
)
def test_reorientation_plan_reaches_upright(cls, face, turns):
    block = BLOCK_CLASSES[cls]
    R = _face_R(cls, face)
    plan = reorientation_plan(block, R, max_width=0.075)
    assert plan is not None and len(plan) == turns
    for t in plan:
        assert t.width <= 0.075
        a = R[:, t.axis]
        assert abs(a[2]) < np.sin(np.deg2rad(15))  # the closing axis is horizontal
        a = np.r_[a[:2], 0.0] / np.linalg.norm(a[:2])
        R = pin.exp3(a * t.angle) @ R
        assert t.face in [f.name for f in block.resting_faces]
    assert R[2, 2] > np.cos(np.deg2rad(10))  # upright at the end


def test_tower_targets_stack_at_body_pitch():
    task = TaskConfig(kind="towers")
    names = ["X1-Y2-Z2", "X2-Y2-Z2", "X1-Y2-Z2", "X1-Y2-Z2"]
    ts = task_targets(task, names, WORKCELL)
    stack = [t for t in ts if t.class_name == "X1-Y2-Z2"]
    z = [t.T_world_block.translation[2] - WORKCELL.table.top_z for t in stack]
    assert np.allclose(np.diff(z), 0.0375) and z[0] == 0.0
    assert stack[1].supports == (stack[0].slot,)
    xy = stack[2].T_world_block.translation[:2]
    assert np.allclose(xy, (0.79, 0.774))
    # per_class keeps one target per class
    assert len(task_targets(TaskConfig(kind="per_class"), names, WORKCELL)) == 2


def test_free_spot_keeps_zones_and_clearances():
    occupied = [(np.array([0.20, 0.62]), 0.04), (np.array([0.25, 0.70]), 0.04)]
    near = np.array([0.62, 0.40])  # a block in the inner zone
    p = free_spot("X1-Y2-Z2", near, occupied, WORKCELL, 0.40, 0.08, 0.04, ((0.58, 0.48, 1, 0.8),))
    assert p is not None
    axis = np.array(WORKCELL.mount.position[:2])
    r = footprint_radius("X1-Y2-Z2")
    assert np.linalg.norm(p - axis) >= 0.40
    for c, rc in occupied:
        assert np.linalg.norm(p - c) >= r + rc + 0.04 - 1e-9
    assert p[1] - r >= 0.155 + 0.08 - 1e-9
    assert not (p[0] + r > 0.58 and p[1] + r > 0.48)


@pytest.mark.parametrize("cls", ["X1-Y2-Z2-CHAMFER", "X1-Y3-Z2-FILLET", "X2-Y2-Z2-FILLET"])
def test_block_on_its_slope_has_no_turn_sequence_but_is_tipped_up(cls):
    from qpcastle.supervisor.skills import reorientation_plans, tipping_turns

    block = BLOCK_CLASSES[cls]
    R = _face_R(cls, "tilted_0")
    assert R[2, 2] < -0.5  # mostly upside down, on the chamfer or fillet
    assert reorientation_plans(block, R, 0.075) == []
    turns = tipping_turns(block, R, 0.075)
    assert turns and all(t.face == "unstable" and t.width <= 0.075 for t in turns)
    a = R[:, turns[0].axis]
    a = np.r_[a[:2], 0.0] / np.linalg.norm(a[:2])
    z_after = (pin.exp3(a * turns[0].angle) @ R)[2, 2]
    assert z_after > R[2, 2] + 0.5  # a quarter turn raises the stud axis


def test_turn_plans_avoid_the_stud_axis_when_they_can():
    from qpcastle.supervisor.skills import reorientation_plans

    block = BLOCK_CLASSES["X1-Y2-Z2"]
    for face in ("upside_down", "side_x+", "end_y-"):
        plans = reorientation_plans(block, _face_R("X1-Y2-Z2", face), 0.075)
        assert plans and all(t.axis != 2 for t in plans[0])


def test_one_block_taken_for_two_classes_is_kept_once():
    from qpcastle.perception.types import BlockObservation
    from qpcastle.supervisor.world import distinct

    def obs(cls, x, conf):
        T = pin.SE3(np.eye(3), np.array([x, 0.5, 0.866]))
        return BlockObservation(cls, "upright", T, conf, conf, 1.0, 0.0, 100)

    a, b, c = obs("X1-Y4-Z2", 0.300, 0.9), obs("X1-Y4-Z1", 0.310, 0.6), obs("X2-Y2-Z2", 0.4, 0.8)
    assert distinct([b, a, c]) == [a, c]  # 10 mm apart: the more confident; order kept
    assert distinct([a, c]) == [a, c]


def test_free_spot_keeps_clear_of_points_no_block_accounts_for():
    """Castle 130: a block relocated onto an upside-down X1-Y2-Z2-TWINFILLET that no detector
    box held pushed it off the table.  What the camera saw standing on the table keeps the
    spot's footprint ``clearance`` away, seen as a block or not."""
    near = np.array([0.90, 0.31])
    args = ("X1-Y1-Z2", near, [], WORKCELL, 0.40, 0.08, 0.04, ())
    assert np.linalg.norm(free_spot(*args) - near) < 0.01  # nothing there: where asked (grid)
    g = np.linspace(-0.015, 0.015, 7)
    unseen = np.array([(0.90 + a, 0.30 + b) for a in g for b in g])  # 31 mm square of points
    p = free_spot(*args, points_xy=unseen)
    r = footprint_radius("X1-Y1-Z2")
    d = np.min(np.linalg.norm(unseen - p, axis=1))
    assert r + 0.04 - 1e-9 <= d <= r + 0.04 + 0.015


@pytest.mark.parametrize("yaw_deg, fits", [(0.0, True), (90.0, False)])
def test_a_long_block_finds_a_spot_along_a_corridor_its_circle_does_not_fit(yaw_deg, fits):
    """Two rows of X2-Y2-Z2 blocks (63 mm) across the far half of the table, leaving a
    corridor 75 mm wide along x at y = 0.60: an X1-Y4-Z2 (31 x 127 mm) lying along it keeps
    22 mm from both rows and is put there, 20 mm asked; its circle (65 mm radius) would need
    the corridor 170 mm wide.  Turned across the corridor it does not fit."""
    from qpcastle.supervisor.clearance import Obstacle

    z0 = WORKCELL.table.top_z
    rows = [
        Obstacle.of_block("X2-Y2-Z2", pin.SE3(np.eye(3), np.array([x, y, z0])))
        for x in np.arange(0.03, 1.0, 0.064)
        for y in (0.60 - 0.0375 - 0.0315, 0.60 + 0.0375 + 0.0315)
    ]
    T = pin.SE3(pin.utils.rotate("z", np.deg2rad(90.0 + yaw_deg)), np.array([0.3, 0.45, z0]))
    mine = Obstacle.of_block("X1-Y4-Z2", T)
    args = ("X1-Y4-Z2", np.array([0.7, 0.6]), [], WORKCELL, 0.40, 0.08, 0.02, ())
    p = free_spot(*args, footprint=mine, boxes=rows)
    if not fits:
        # a spot may remain beyond the rows' ends or off their half of the table, not between
        assert p is None or not 0.50 < p[1] < 0.70
        return
    assert p is not None and abs(p[1] - 0.60) < 0.005
    circles = [(b.xy, footprint_radius("X2-Y2-Z2")) for b in rows]
    q = free_spot("X1-Y4-Z2", np.array([0.7, 0.6]), circles, WORKCELL, 0.40, 0.08, 0.02, ())
    assert q is None or not 0.50 < q[1] < 0.70  # its circle: nowhere between the rows
