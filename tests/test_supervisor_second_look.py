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


def test_a_block_with_another_over_it_gets_no_look_from_above():
    """The heap of tests/scenes/heap_upright_block_on_a_lying_square_block.yaml as the
    camera reads it: the lying X2-Y2-Z2 under the X1-Y2-Z2, read as its fillet look-alike by
    0.001.  From above the upper block hides it: no second look while that block is over it;
    with the upper block gone, one."""
    from qpcastle.model.blocks import BLOCK_CLASSES

    z0 = 0.866
    side = BLOCK_CLASSES["X2-Y2-Z2-FILLET"].resting_face("end_y+")
    R = pin.utils.rotate("z", 0.4) @ side.R_face
    lower = BlockObservation(
        "X2-Y2-Z2-FILLET", "end_y+", pin.SE3(R, np.array([0.33, 0.45, z0 + side.height])),
        0.9, 0.99, 0.95, 1.0, 900, None, "X2-Y2-Z2", 0.001,
    )  # fmt: skip
    upper = BlockObservation(
        "X1-Y2-Z2", "upright", pin.SE3(pin.utils.rotate("z", 0.4), np.array([0.36, 0.46, 0.929])),
        0.9, 0.99, 0.98, 1.0, 700, None, "X1-Y2-Z2-CHAMFER", 0.4,
    )  # fmt: skip
    look = _looker()
    assert not look.wanted(lower, [lower, upper])
    assert look.wanted(lower, [lower])
