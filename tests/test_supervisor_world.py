"""The world model: blocks tracked across perceptions by identity, with their pose history."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpcastle.perception.types import BlockObservation
from qpcastle.supervisor.planner import Target
from qpcastle.supervisor.world import WorldModel

Z0 = 0.866


def _seen(name: str, x: float, y: float, yaw_deg: float = 0.0, conf: float = 0.9):
    R = pin.utils.rotate("z", np.deg2rad(yaw_deg))
    return BlockObservation(
        name, "upright", pin.SE3(R, np.array([x, y, Z0])), conf, 0.9, 0.9, 1, 500
    )


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _world():
    clock = _Clock()
    return WorldModel(clock), clock


def test_a_block_seen_twice_is_one_block():
    w, clock = _world()
    w.perceived([_seen("X1-Y2-Z2", 0.40, 0.60)], np.zeros((0, 3)), 0.0)
    clock.t = 3.0
    w.perceived([_seen("X1-Y2-Z2", 0.401, 0.599)], np.zeros((0, 3)), 1.0)
    assert len(w.tracks) == 1
    tr = w.tracks[0]
    assert (tr.first_seen, tr.last_seen) == (0.0, 3.0) and not tr.missing
    assert [h[0] for h in tr.history] == [0.0, 3.0]


def test_two_observations_of_one_block_in_one_frame_are_one_observation():
    """The same block read as two classes 5 mm apart: the more confident one is kept."""
    w, _ = _world()
    a, b = _seen("X1-Y2-Z2", 0.40, 0.60, conf=0.8), _seen("X1-Y3-Z2", 0.405, 0.60, conf=0.9)
    assert w.perceived([a, b], np.zeros((0, 3)), 0.0) == [b]
    assert len(w.tracks) == 1


def test_a_block_that_moved_30mm_is_tracked():
    w, clock = _world()
    w.perceived([_seen("X1-Y1-Z2", 0.30, 0.50), _seen("X2-Y2-Z2", 0.60, 0.50)], np.zeros((0, 3)), 0)
    first = {tr.observation.class_name: tr.id for tr in w.tracks}
    clock.t = 5.0
    w.perceived([_seen("X1-Y1-Z2", 0.33, 0.50), _seen("X2-Y2-Z2", 0.60, 0.50)], np.zeros((0, 3)), 1)
    assert len(w.tracks) == 2
    moved = next(tr for tr in w.tracks if tr.id == first["X1-Y1-Z2"])
    assert 1e3 * (moved.history[-1][1] - moved.history[0][1]) == pytest.approx(30.0)
    assert moved.last_seen == 5.0 and not moved.missing


def test_a_block_a_skill_carried_far_keeps_its_identity():
    """A relocation moves a block 0.3 m: the located observation replaces the old one and
    keeps its track (the next perception then matches it where it was put)."""
    w, clock = _world()
    old = _seen("X1-Y2-Z2", 0.30, 0.50)
    w.perceived([old], np.zeros((0, 3)), 0.0)
    clock.t = 8.0
    new = _seen("X1-Y2-Z2", 0.60, 0.50)
    assert w.track(old, new) is new
    assert w.observations == [new]
    assert w.track_of(new) is w.track_of(old)
    w.perceived([_seen("X1-Y2-Z2", 0.601, 0.50)], np.zeros((0, 3)), 1.0)
    assert len(w.tracks) == 1 and not w.tracks[0].missing


def test_a_block_gone_is_missing():
    w, _ = _world()
    w.perceived([_seen("X1-Y1-Z2", 0.30, 0.50), _seen("X2-Y2-Z2", 0.60, 0.50)], np.zeros((0, 3)), 0)
    w.perceived([_seen("X2-Y2-Z2", 0.60, 0.50)], np.zeros((0, 3)), 1.0)
    assert [tr.observation.class_name for tr in w.missing] == ["X1-Y1-Z2"]


def test_a_block_standing_on_a_placed_one_is_part_of_the_build():
    """What the camera sees on a placed block's footprint is that block (or the build)."""
    w, _ = _world()
    T = pin.SE3(np.eye(3), np.array([0.80, 0.70, Z0]))
    w.place(Target(0, "X2-Y2-Z2", T, (), "X2-Y2-Z2#0"), T)
    seen = [_seen("X2-Y2-Z2-FILLET", 0.81, 0.70), _seen("X1-Y1-Z2", 0.40, 0.50)]
    assert [o.class_name for o in w.perceived(seen, np.zeros((0, 3)), 0.0)] == ["X1-Y1-Z2"]
    assert w.measured[0] is T
    assert len(w.obstacles()) == 2  # the block seen and the placed one


def test_points_standing_on_the_table_are_kept_for_free_spots():
    w, _ = _world()
    pts = np.array([[0.5012, 0.5012, Z0 + 0.01]] * 3 + [[0.7, 0.7, Z0 + 0.01]])  # one lone point
    w.perceived([], pts, 0.0)
    assert w.stands_near(np.array([0.5, 0.5]), 0.01)
    assert not w.stands_near(np.array([0.7, 0.7]), 0.01)
