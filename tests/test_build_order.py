"""Buildability: the order a design is built in, the grip each block is put down with, and the
designs no order builds, each refused naming the block (qpcastle.supervisor.build_order)."""

from __future__ import annotations

import numpy as np
import pytest
from design_helpers import make_design

from qpcastle.design import DesignFile
from qpcastle.design.check import DesignCell, check_design
from qpcastle.design.generate import CELL
from qpcastle.model.config_io import ConfigError
from qpcastle.supervisor.config import load_run_config
from qpcastle.supervisor.planner import validate_design


@pytest.fixture(scope="module")
def cell() -> DesignCell:
    return DesignCell()


_design = make_design


def _targets(design: DesignFile, cell: DesignCell):
    return check_design(design, "d", cell, physics=False).targets


def _grip_deg(t) -> float:
    return float(np.rad2deg(t.grip_yaws[0])) % 180.0


def test_a_two_block_stack_is_built_bottom_up_held_across_its_narrow_faces(cell):
    """An X1-Y2-Z2 on an X1-Y2-Z2, both at yaw 0 (31 mm along world x, 63 mm along y): the
    pads close along x, where nothing of the lower block sticks out under them."""
    t = _targets(
        _design(("X1-Y2-Z2", 0.70, 0.62, 0.0375, 0.0), ("X1-Y2-Z2", 0.70, 0.62, 0.0, 0.0)), cell
    )
    assert [x.slot for x in t] == [1, 0]
    assert all(_grip_deg(x) == pytest.approx(0.0, abs=0.1) for x in t)


def test_the_gatehouse_is_buildable_in_its_listed_order(cell):
    cfg = load_run_config("config/castle.yaml")
    t = validate_design(cfg.task.design, cell.cell, cell.reachable)
    assert [x.slot for x in t] == list(range(8))
    # the lintel and the rounded top (yaw 90) are held across their 31 mm, along world y
    assert _grip_deg(t[6]) == pytest.approx(90.0, abs=0.1)
    assert _grip_deg(t[7]) == pytest.approx(90.0, abs=0.1)


def test_a_square_block_on_a_longer_one_is_held_across_it_clear_of_the_studs_beside_it(cell):
    """An X1-Y1-Z2 on the middle of an X1-Y3-Z2 (long along world y): closed along y its pads
    would come down on the support's studs 16.5 mm beyond its faces (19.5 mm high); the
    quarter-turn symmetric block is held along x instead."""
    t = _targets(
        _design(("X1-Y3-Z2", 0.70, 0.64, 0.0, 0.0), ("X1-Y1-Z2", 0.70, 0.64, 0.0375, 0.0)), cell
    )
    assert _grip_deg(t[1]) == pytest.approx(0.0, abs=0.1)


def test_a_block_beside_a_row_of_studs_below_is_held_by_its_only_grip(cell):
    """An X1-Y2-Z2 along x on one row of an X2-Y2-Z2's studs: its only grip closes along y,
    the far pad 3.3 mm from the other row of studs (the pads slide down past them)."""
    t = _targets(
        _design(("X2-Y2-Z2", 0.70, 0.64, 0.0, 0.0), ("X1-Y2-Z2", 0.70, 0.624, 0.0375, 90.0)), cell
    )
    assert [x.slot for x in t] == [0, 1]
    assert _grip_deg(t[1]) == pytest.approx(90.0, abs=0.1)


def test_a_block_whose_pads_would_hit_a_neighbour_is_refused_naming_it(cell):
    """Two X1-Y2-Z2 one cell apart along x, their closing axis (1 mm between their faces):
    whichever stands first, the other's pad has no room."""
    design = _design(("X1-Y2-Z2", 0.70, 0.62, 0.0, 0.0), ("X1-Y2-Z2", 0.70 + CELL, 0.62, 0.0, 0.0))
    with pytest.raises(ConfigError, match="build order") as exc:
        check_design(design, "d", cell, physics=False)
    assert exc.value.field == "design[0]"
    assert "design[1] is in its way" in str(exc.value)


def test_a_low_block_beside_a_taller_one_is_put_down_first(cell):
    """An X1-Y2-Z1 (18.5 mm) whose pads close along x, beside an X1-Y2-Z2 (37.5 mm) across
    that axis: the low block's pad would come down on the tall one, so it goes first though
    listed second; the tall one's pads close along y, away from it."""
    design = _design(
        ("X1-Y2-Z2", 0.664, 0.624, 0.0, 90.0),  # x 0.632-0.696, y 0.608-0.640
        ("X1-Y2-Z1", 0.616, 0.640, 0.0, 0.0),  # x 0.600-0.632, y 0.608-0.672
    )
    t = _targets(design, cell)
    assert [x.slot for x in t] == [1, 0]


def test_an_unreachable_block_is_refused_naming_it(cell):
    """A table top 1.6 m long: a block at x = 1.45 m lies on it, 1.1 m from the shoulder axis
    (the UR5 reaches 0.85 m)."""
    table = cell.cell.table.model_copy(update={"max_xy": (1.6, cell.cell.table.max_xy[1])})
    wide = cell.cell.model_copy(update={"table": table})
    design = _design(("X2-Y2-Z2", 0.70, 0.62, 0.0, 0.0), ("X1-Y1-Z2", 1.45, 0.40, 0.0, 0.0))
    with pytest.raises(ConfigError, match="a pose the arm reaches") as exc:
        validate_design(design.design, wide, cell.reachable, "d", "design")
    assert exc.value.field == "design[1]"


def test_a_block_rebuilt_takes_off_what_stands_on_it_and_what_was_put_down_in_its_way(cell):
    """The final check reopens a block: what stands on it comes off too, and so does a block
    put down after it whose body stands where its gripper comes down (the tall X1-Y2-Z2
    beside the low X1-Y2-Z1 along the low one's closing axis); a block put down before it
    stays."""
    from qpcastle.supervisor.build_check import coming_off
    from qpcastle.supervisor.progress import TargetProgress

    design = _design(
        ("X1-Y2-Z2", 0.664, 0.624, 0.0, 90.0),  # tall, beside the low one's pad
        ("X1-Y2-Z1", 0.616, 0.640, 0.0, 0.0),  # low, put down first
        ("X1-Y1-Z2", 0.648, 0.624, 0.0375, 0.0),  # on the tall one
    )
    done = [TargetProgress(t) for t in _targets(design, cell)]
    assert [p.slot for p in done] == [1, 0, 2]
    z0 = cell.cell.table.top_z
    off = {1: "off its target"}
    coming_off(off, done, z0)
    assert set(off) == {0, 1, 2}
    assert "in the gripper's way" in off[0]  # (the one on it is in the way too: its finger)
    off = {0: "off its target"}
    coming_off(off, done, z0)
    assert set(off) == {0, 2}  # the low block was put down before: it stays
    assert "below it" in off[2]
