"""Which readings the supervisor looks at again from the wrist camera (the rule over the
belief, no cell): a small margin to a look-alike of the same box, a class the task may use,
a wrist camera to look with, once per block.  The look itself, end to end with physics and
the wrist camera's frames: tests/test_supervisor_run.py."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from qpcastle.perception.types import BlockObservation
from qpcastle.supervisor.config import SupervisorSettings, TaskConfig
from qpcastle.supervisor.context import Context
from qpcastle.supervisor.second_look import SecondLook

SINGLE = TaskConfig(kind="single")


def _seen(cls: str, runner_up: str | None, margin: float) -> BlockObservation:
    T = pin.SE3(np.eye(3), np.array([0.45, 0.70, 0.866]))
    return BlockObservation(cls, "upright", T, 0.9, 0.95, 0.9, 1.0, 400, None, runner_up, margin)


_A_CAMERA = object()  # the rule only asks whether the cell has a wrist camera


def _looker(wrist=_A_CAMERA, **settings) -> SecondLook:
    ctx = Context.offline(SINGLE, settings=SupervisorSettings(**settings))
    return SecondLook(dataclasses.replace(ctx, wrist=wrist))


def test_a_small_margin_to_a_look_alike_asks_for_a_second_look():
    look = _looker()
    assert look.wanted(_seen("X2-Y2-Z2", "X2-Y2-Z2-FILLET", 0.01))
    assert look.wanted(_seen("X1-Y2-Z2-CHAMFER", "X1-Y2-Z2-TWINFILLET", 0.049))


def test_a_clear_margin_or_a_runner_up_of_another_size_asks_for_none():
    look = _looker()
    assert not look.wanted(_seen("X2-Y2-Z2", "X2-Y2-Z2-FILLET", 0.05))
    assert not look.wanted(_seen("X1-Y2-Z2", "X1-Y1-Z2", 0.01))  # not a look-alike
    assert not look.wanted(_seen("X1-Y2-Z2", None, float("inf")))


def test_no_wrist_camera_or_a_zero_margin_setting_means_no_second_look():
    assert not _looker(wrist=None).wanted(_seen("X2-Y2-Z2", "X2-Y2-Z2-FILLET", 0.01))
    off = _looker(second_look_margin=0.0)
    assert not off.wanted(_seen("X2-Y2-Z2", "X2-Y2-Z2-FILLET", 0.01))


def test_a_view_pose_looks_straight_down_from_the_set_height_above_the_block():
    look = _looker(second_look_height=0.3)
    o = _seen("X2-Y2-Z2", "X2-Y2-Z2-FILLET", 0.01)
    poses = look.view_poses(o)
    assert len(poses) == 4
    for T in poses:
        assert np.allclose(T.rotation[:, 2], [0.0, 0.0, -1.0])  # tool z down
        assert abs(T.translation[2] - (look.c.table_z + 0.3)) < 1e-9
    # the quarter turns are distinct yaws about the same point
    xs = [T.rotation[:, 0] for T in poses]
    assert all(abs(float(xs[i] @ xs[(i + 1) % 4])) < 1e-9 for i in range(4))
    assert np.ptp([T.translation[:2] for T in poses], axis=0).max() < 1e-12
