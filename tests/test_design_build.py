"""Designs built: a generated design from its file, end to end in simulation; castle scenes of
up to twenty blocks; a design file named by the run configuration."""

from __future__ import annotations

import yaml

from qpcastle.design import generate_design, save_design
from qpcastle.design.check import DesignCell, generate_valid_design
from qpcastle.run import RunOptions, run_task
from qpcastle.sim.scene_generate import fitted_clearance
from qpcastle.sim.scenes import SceneSettings, SpawnRules, generate_scene, validate_scene


def test_a_generated_two_tower_design_is_built_end_to_end_from_its_file(tmp_path):
    """T2, seed 100: the generator's first design that passes every check (rules, reach, build
    order, physics), written as a design file and built with ``--design`` from a scene of the
    same seed (its blocks in any posture): every block within the scoring's 5 mm and 5
    degrees, ground truth agreeing with the supervisor, no arm contact."""
    design, result, _ = generate_valid_design("T2", 100, DesignCell())
    assert 3 <= len(design.design) <= 10
    path = save_design(tmp_path / "t2.yaml", design)
    rep, code = run_task(
        RunOptions(
            config="config/castle.yaml",
            design=str(path),
            seed=100,
            out=str(tmp_path / "out"),
            video=False,
            quiet=True,
            perception_s=0.5,
        )
    )
    assert code == 0 and rep.status == "success", rep.message
    assert rep.score["placed_ok"] == rep.score["required"] == len(design.design)
    assert rep.score["max_pos_err_mm"] <= 5.0 and rep.score["max_yaw_err_deg"] <= 5.0
    assert rep.score["collisions"] == 0
    # the blocks were put down in the order the check found
    assert [b.label for b in rep.blocks] == [t.label for t in result.targets]


def test_a_bad_block_in_a_design_file_named_by_the_configuration_is_exit_2_naming_the_file(
    tmp_path,
):
    """task.design_file: the design's errors name the design file and design[i]; nothing
    moves (exit 2 before the scene is made)."""
    d = tmp_path / "floating.yaml"
    d.write_text(
        "design:\n  - {class: X2-Y2-Z2, x: 0.70, y: 0.62, z: 0.0}\n"
        "  - {class: X1-Y2-Z2, x: 0.85, y: 0.62, z: 0.0375}\n"
    )
    raw = yaml.safe_load(open("config/castle.yaml"))
    raw["task"] = {"kind": "castle", "design_file": str(d)}
    cfg = tmp_path / "run.yaml"
    cfg.write_text(yaml.safe_dump(raw))
    rep, code = run_task(RunOptions(config=str(cfg), out=str(tmp_path / "out"), video=False,
                                    quiet=True))  # fmt: skip
    assert code == 2 and rep.status == "invalid"
    assert "floating.yaml" in rep.message and "design[1]" in rep.message


def test_a_castle_scene_of_twenty_blocks_is_spread_on_the_table_with_the_clearance_that_fits():
    """Twenty blocks (a T4 design's) need more than 90 % of the free area at the usual 60 mm
    between footprint circles: the scene is spread with less, no less than 35 mm, and every
    block lies on the table that far from every other (footprint circles)."""
    design = generate_design("T4", 2)
    classes = tuple(b.class_name for b in design.design)
    assert len(classes) == 20
    settings = SceneSettings(
        kind="castle",
        classes=classes,
        postures=("upright", "side", "upside_down", "end"),
        spawn=SpawnRules(),
    )
    from qpcastle.run import CellModels

    m = CellModels.load(
        "config/workcell.yaml", "config/robot.yaml", "config/sim.yaml", "config/traj.yaml",
        "config/ik.yaml", "qp",
    )  # fmt: skip
    rules = fitted_clearance(settings, m.workcell)
    assert 0.035 <= rules.clearance < 0.06
    scene = generate_scene(settings, 1, m.robot, sim_settings=m.sim_settings)
    assert scene.settled and len(scene.blocks) == 20
    # every spawn rule holds with that clearance, settled (a heap's or leaning pair's blocks
    # are exempt from it, as in every castle scene)
    assert validate_scene(scene, m.robot, rules) == []
