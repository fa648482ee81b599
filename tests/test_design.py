"""Designs on their own: the tiered generator, the checks (rules, reach, physical stability),
the design file and the drawing."""

from __future__ import annotations

import subprocess
import sys

import pytest
from design_helpers import make_design

from qpcastle.design import generate_design, load_design, save_design
from qpcastle.design.check import DesignCell, check_design, generate_valid_design
from qpcastle.design.draw import draw_design
from qpcastle.design.generate import CELL
from qpcastle.model.config_io import ConfigError


@pytest.fixture(scope="module")
def cell() -> DesignCell:
    return DesignCell()


_design = make_design


@pytest.mark.parametrize(
    "tier,n_min,n_max", [("T1", 2, 2), ("T2", 3, 10), ("T3", 3, 12), ("T4", 12, 20)]
)
def test_a_generated_design_of_each_tier_passes_every_check(cell, tier, n_min, n_max):
    design, result, _ = generate_valid_design(tier, seed=3, cell=cell)
    assert n_min <= len(design.design) <= n_max
    assert len(result.targets) == len(design.design)
    # settled alone and pushed four ways, no block ends 1 mm or 1 degree from its pose
    assert max(m.mm for m in result.stability.motions) <= 1.0
    assert max(m.deg for m in result.stability.motions) <= 1.0
    if tier == "T4":
        levels = {round(b.z, 4) for b in design.design}
        assert len(levels) >= 4


def test_generation_is_deterministic_in_its_seed():
    assert generate_design("T3", 7) == generate_design("T3", 7)
    assert generate_design("T3", 7) != generate_design("T3", 8)


def test_a_staircase_whose_blocks_each_rest_on_studs_but_whose_top_overhangs_falls_and_is_refused(
    cell,
):
    """Five X1-Y4-Z2 along x, each one cell further out than the one below: every block's own
    centre of mass is 32 mm inside the studs under it (the rules accept it), but the four
    upper blocks' joint centre of mass lies 80 mm out, beyond the base's 64 mm: it tips."""
    x0, y, h = 0.62, 0.64, 0.0375
    design = _design(*[("X1-Y4-Z2", x0 + k * CELL, y, k * h, 90.0) for k in range(5)])
    check_design(design, "staircase", cell, physics=False)  # the rules alone pass it
    with pytest.raises(ConfigError, match=r"moved \d+\.\d mm") as exc:
        check_design(design, "staircase", cell)
    assert exc.value.field in {f"design[{k}]" for k in range(1, 5)}


def test_a_cantilever_beyond_its_support_is_refused_naming_the_block(cell):
    """An X1-Y4-Z2 resting on one X1-Y1-Z2 by its end cell: its centre of mass 48 mm beyond."""
    design = _design(
        ("X1-Y1-Z2", 0.70, 0.62, 0.0, 0.0),
        ("X1-Y4-Z2", 0.70 + 1.5 * CELL, 0.62, 0.0375, 90.0),
    )
    with pytest.raises(ConfigError, match="centre of mass") as exc:
        check_design(design, "cantilever", cell, physics=False)
    assert exc.value.field == "design[1]"


def test_a_floating_block_is_refused_naming_it(cell):
    design = _design(("X2-Y2-Z2", 0.70, 0.62, 0.0, 0.0), ("X1-Y2-Z2", 0.85, 0.62, 0.0375, 0.0))
    with pytest.raises(ConfigError, match="support at z") as exc:
        check_design(design, "floating", cell, physics=False)
    assert exc.value.field == "design[1]"


def test_a_block_on_the_electronics_box_is_refused_naming_it(cell):
    """The box stands on the table's near edge (y 0.005-0.155 m): a footprint inside the table
    top there lies under the box."""
    design = _design(("X2-Y2-Z2", 0.70, 0.62, 0.0, 0.0), ("X1-Y1-Z2", 0.30, 0.10, 0.0, 0.0))
    with pytest.raises(ConfigError, match="off the electronics box") as exc:
        check_design(design, "on the box", cell, physics=False)
    assert exc.value.field == "design[1]"


def test_a_design_file_round_trips_and_is_drawn(tmp_path):
    design = generate_design("T2", 4)
    path = save_design(tmp_path / "d.yaml", design)
    assert load_design(path) == design
    png = tmp_path / "d.png"
    draw_design(design, png)
    assert png.stat().st_size > 10_000


def test_the_command_line_says_which_field_of_a_bad_design_file_is_wrong(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("design:\n  - {class: X9-Y9, x: 0.7, y: 0.6, z: 0.0}\n")
    out = subprocess.run(
        [sys.executable, "-m", "qpcastle", "design", "check", str(bad)],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2
    assert "bad.yaml" in out.stderr and "design.0.class" in out.stderr
    assert "Traceback" not in out.stderr
