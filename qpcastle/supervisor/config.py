"""The run configuration: one YAML file (``config/castle.yaml`` and friends) filled into the
pydantic root model :class:`RunConfig`.

The root names the stage settings files (workcell, robot, simulation, trajectories, IK), holds
the perception, scene, task and supervisor settings inline, and is strict: unknown keys, wrong
types and out-of-range values are :class:`~qpcastle.model.config_io.ConfigError` naming the
file and the field.  Units: m, degrees where a name ends in ``_deg``, s.

Task (``task.kind``): ``single`` (A1), ``per_class`` (A2), ``towers`` (A3) or ``castle`` (A4).
A castle design (``task.design``) lists ``{class, x, y, z, yaw_deg}``: x, y the world position
of the block's centre, z the height of its bottom above the table top, yaw about world z, the
block in its natural posture (validated against geometry and reach by
:func:`qpcastle.supervisor.planner.validate_design`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from ..model.blocks import BLOCK_CLASSES
from ..model.config_io import ConfigError, StrictModel, load_yaml_model, resolve_path
from ..model.faults import FaultSpec
from ..model.kinds import Posture, TaskKind
from ..perception.service import VisionSettings
from .skills import SkillSettings

__all__ = [
    "DEFAULT_PLACES",
    "DesignBlock",
    "IKChoice",
    "PerceptionConfig",
    "RecoverySettings",
    "RunConfig",
    "SceneConfig",
    "SupervisorSettings",
    "TaskConfig",
    "config_hash",
    "load_run_config",
]


#: The final stand of tasks A1-A3 (facts.md section 2): centre (x, y) of each class's place.
DEFAULT_PLACES: dict[str, tuple[float, float]] = {
    "X1-Y1-Z2": (0.9655, 0.774),
    "X1-Y2-Z1": (0.885, 0.774),
    "X1-Y2-Z2": (0.79, 0.774),
    "X1-Y2-Z2-CHAMFER": (0.69, 0.774),
    "X1-Y2-Z2-TWINFILLET": (0.947, 0.708),
    "X1-Y3-Z2": (0.83, 0.708),
    "X1-Y3-Z2-FILLET": (0.69, 0.708),
    "X1-Y4-Z1": (0.91, 0.65),
    "X1-Y4-Z2": (0.72, 0.65),
    "X2-Y2-Z2": (0.947, 0.575),
    "X2-Y2-Z2-FILLET": (0.85, 0.575),
}


def _known_class(name: str) -> str:
    if name not in BLOCK_CLASSES:
        raise ValueError(
            f"unknown block class '{name}': expected one of {', '.join(BLOCK_CLASSES)}"
        )
    return name


class IKChoice(StrictModel):
    """The IK solver that converts Cartesian paths, and its settings file."""

    solver: Literal["qp", "dls"] = "qp"
    config: str = "config/ik.yaml"


class PerceptionConfig(StrictModel):
    """detector: use the shipped (or ``weights``) detector and its second stage, the block
    classifier (``classifier_weights``; ``classifier``: false leaves the class to the
    registration alone), else geometric-only mode; depth_noise: the simulated camera's noise;
    settings: :class:`VisionSettings`."""

    detector: bool = True
    weights: str | None = None
    classifier: bool = True
    classifier_weights: str | None = None
    depth_noise: bool = True
    settings: VisionSettings = VisionSettings()


class SceneConfig(StrictModel):
    """The scene: generated from the run's seed (``postures``, ``n_blocks``, ``classes``;
    castle: the design's blocks plus ``distractors`` random ones), or loaded from ``file``.
    ``clear_final_stand``: no block spawns on the final stand (x > 0.6 and y > 0.5), in castle
    scenes too (the seed's rule for A1-A3); the supervisor clears the build area either way."""

    file: str | None = None
    postures: tuple[Posture, ...] = ("upright",)
    n_blocks: int | None = Field(None, ge=1, le=20)
    classes: tuple[str, ...] | Literal["all"] = "all"
    distractors: int = Field(0, ge=0, le=6)
    clear_final_stand: bool = True

    @field_validator("classes")
    @classmethod
    def _classes(cls, v):
        return v if v == "all" else tuple(_known_class(n) for n in v)


class DesignBlock(StrictModel):
    """One block of a castle design (see the module docstring)."""

    class_name: str = Field(alias="class")
    x: float
    y: float
    z: float = Field(ge=0.0)
    yaw_deg: float = 0.0

    @field_validator("class_name")
    @classmethod
    def _class(cls, v):
        return _known_class(v)


class TaskConfig(StrictModel):
    """kind; design (castle only), or design_file: a design file to read it from
    (:mod:`qpcastle.design.file`, e.g. written by ``python -m qpcastle design generate``);
    places: each class's spot on the final stand (A1-A3) and place_yaw_deg its yaw."""

    kind: TaskKind
    design: tuple[DesignBlock, ...] | None = None
    design_file: str | None = None
    places: dict[str, tuple[float, float]] = Field(default_factory=lambda: dict(DEFAULT_PLACES))
    place_yaw_deg: float = 90.0

    @field_validator("places")
    @classmethod
    def _places(cls, v):
        for name in v:
            _known_class(name)
        return v

    @model_validator(mode="after")
    def _design(self) -> TaskConfig:
        if self.design and self.design_file:
            raise ValueError("design: either a design or a design_file, not both")
        if self.kind == "castle" and not (self.design or self.design_file):
            raise ValueError("design: a castle task needs a non-empty design or a design_file")
        if self.kind != "castle" and (self.design or self.design_file):
            raise ValueError("design: only castle tasks take a design")
        return self


class RecoverySettings(StrictModel):
    """The budgets of the supervisor's recovery policies, per target (see
    :mod:`qpcastle.supervisor.states` for where each applies).

    searches: moves a castle block not seen is searched for with (its first grasp may miss
        and push the block).
    slides: pushes of a block by the box, out of every grasp, straight away from the box.
    pushes_apart: pushes of a block lying so near another that the pads of every grasp of
        it would come down on that one, straight away from it.
    box_carries: relocations of an upright block by the box that no vertical grasp reaches,
        by a tilted grasp, to a free spot away from the box.
    tip_pushes: tip-over pushes of a block whose stud axis lies horizontal (then turns).
    tip_after_turns: turns started from one face after which the block is tipped instead
        (it fell back onto that face: a tipping turn settles it by itself).
    turn_refusals: a turn (axis, direction) the arm refused midway this often with the block
        where it lies now is not tried again there.
    room_moves: relocations of a block too near other blocks or an edge to turn it.
    lay_downs: put-downs of a block leaning on another (resting on no face), after which it
        has failed.
    reach_moves: relocations of a block to where its turn is in reach (a spot where the turn
        is just in reach may not be once the block is put there a few mm and degrees off).
    reach_yaw_deg: such a spot is first choice when the turn stays in reach with the block
        put this far either way about the vertical.
    stop_backoff: after a protective stop the arm backs this far (m) along its approach axis
        before it opens (a pad may be pressed onto a block).
    repick_mm: a placed block measured this near its target is picked again from there.
    doubt_after_off: A1-A3, a block placed off its target this many times has its class
        checked against its look-alikes and longer classes, every face (0: never).
    frame_retakes: a frame that cannot be read (dead, black, implausibly noisy:
        :mod:`qpcastle.perception.frame_check`) is captured again this many times at most.
    rebuilds: rounds of the final check of the build: before the task ends, every placed
        block is measured again and what is missing or off is rebuilt (the blocks on it too),
        then checked again.
    """

    searches: int = Field(2, ge=0, le=5)
    slides: int = Field(1, ge=0, le=3)
    pushes_apart: int = Field(2, ge=0, le=5)
    box_carries: int = Field(1, ge=0, le=3)
    tip_pushes: int = Field(2, ge=0, le=5)
    tip_after_turns: int = Field(2, ge=1, le=5)
    turn_refusals: int = Field(2, ge=1, le=5)
    room_moves: int = Field(1, ge=0, le=3)
    reach_moves: int = Field(2, ge=0, le=5)
    lay_downs: int = Field(2, ge=0, le=5)
    reach_yaw_deg: float = Field(6.0, ge=0, le=45)
    stop_backoff: float = Field(0.03, ge=0, le=0.1)
    repick_mm: float = Field(25.0, gt=0, le=60)
    doubt_after_off: int = Field(2, ge=0, le=10)
    frame_retakes: int = Field(5, ge=0, le=50)
    rebuilds: int = Field(2, ge=0, le=5)


class SupervisorSettings(StrictModel):
    """The state machine's bounds and tolerances.

    max_attempts: tries per block (a failed grasp, a placement off target or a lost block
        each cost one); max_turns: re-orientation turns per block.
    verify_pos_mm, verify_yaw_deg: a placement is accepted when the camera measures it this
        close to its target (the scoring tolerance is 5 mm and 5 degrees), upright, with at
        least ``verify_min_fitness`` of its cropped points explained by the template (a
        tilted block fitted with the upright template explains about 0.6 of them, an upright
        one 0.85); a located block needs that fitness too.  verify_absent_fraction: the
        final check judges a placed block it does not find missing only when the camera sees
        past that much of its visible surface (free space where it stands); less, it is
        hidden behind or under other blocks.
    confirm_lying_below_fitness: A1-A3, a lying block read this weakly (fitness) has its
        class checked on a new frame before its first turn, against the longer classes of
        its width and height and its look-alikes, if there are longer ones (a long block on
        a shaped face, partly seen, fits a shorter class at fitness 0.8; turned as that
        class, it is thrown off the table).
    verify_yaw_repeat_deg, verify_yaw_bias_deg: a placement off in yaw only, by at most
        ``verify_yaw_deg + verify_yaw_bias_deg``, is accepted when the placement before it
        was off in yaw only too and the camera read the block's yaw within
        ``verify_yaw_repeat_deg`` of the same: re-placing by a squared grasp at the target's
        yaw did not change the reading, which is then the camera's (the yaw of a small
        square block is biased by up to 3.5 degrees beside its neighbours).
    verify_top_mm: and the top of the block at most this far above where a seated block's
        top would be (seated blocks measured -0.5 to +2.4 mm over 330 placements, a lintel
        resting on the studs of its columns +5.1 mm).
    verify_rise_mm: and the measured tilt lifting one end of its longest side at most this
        far (:attr:`Measurement.rise_mm`; seated blocks read up to 4.8 mm, an
        X1-Y3-Z2-FILLET seated 5.5 deg askew on its tower 8.7 mm).
    verify_tilt_repeat_deg: a placement off by its tilt only, lifting its end at most twice
        ``verify_rise_mm``, is accepted when the placement before it was off by its tilt
        only too and read within this of the same tilt: re-placing did not change how it
        seats there (a FILLET on another block read 3.9-4.8 deg five placements running,
        4.2 deg in truth, within the scoring's 5).
    verify_support_pos_mm: a block that others will stand on must be measured this close to
        where it was put (its studs must enter their cells), and within ``verify_pos_mm`` of
        its design.
    follow_support_mm: a block standing on placed blocks is put where their measured poses
        say it fits (their mean offset from the design, at most this far), not at the
        design pose: the studs below must enter its cells.  So is a block on the table that
        will stand under a bridge (a block on two supports or more) with placed ones: the
        bridge's cells must take all their studs.
    search_min_fitness: a castle block not seen is searched for among the segments no block
        was accepted for; it is moved nearer the camera if one fits its class this well.
    search_tolerance: the search prunes its class's faces by footprint, height and overhang
        this loosely (m; perception's own: 10-12 mm).  A far block looks wider than it is:
        depth noise spreads its points along the camera's rays (a block 1.3 m from the
        camera sticks out of its templates' footprints by 11-12 mm).
    box_clearance: blocks closer than this to the electronics box (m, in y) are relocated
        before they are turned (the arm must not tilt toward the box).
    spot_clearance: gap (m) kept between a relocated block's footprint and other blocks.
    keep_clear: rectangles (x0, y0, x1, y1) where no block is relocated to (the final stand
        of tasks A1-A3).
    design_clearance: a castle's blocks are relocated this far (m) from every footprint of
        its design (its axis-aligned bounding rectangle) instead of out of ``keep_clear``: the
        build stands where its design says, wherever that is, and the rest of the table is
        free (the pads open 14 mm beyond a face; the rest is a put-down's landing error).
    crowded_clearance: on a table with no spot that keeps ``spot_clearance`` from the blocks
        and ``design_clearance`` from the design, the nearest spot that keeps this much (m)
        from both is taken (the pads' 14 mm and 6 mm of landing error): a large design's
        scene holds up to twenty blocks, and a lying block in the inner zone must be moved
        out of it to be turned.
    perception_charge_s: simulated seconds charged for each perception call (the arm holds
        still that long) instead of its measured compute time, which varies with the
        machine's load: with it set, a seed's run is repeatable.  None: the measured time.
    charge_planning: the arm also waits for the planning compute before each command (IK
        conversion, timing, clearance checks), as a real arm does.
    planning_charge_s: simulated seconds charged per arm command instead of the measured
        planning compute (with ``perception_charge_s``: a repeatable run).
    frames_in_motion: a block a skill just let go of is seen from a frame taken during the
        move away from it, once the arm is out of the camera's view
        (:mod:`qpcastle.supervisor.sight`), not from one taken when the arm has stopped.
    second_look_margin: a block read as one class by a margin below this (score units) over
        a look-alike of its size is looked at again from the wrist camera, where the cell
        has one (:mod:`qpcastle.supervisor.second_look`; 0: never).
    second_look_height: the tcp's height above the table for that look (m; the camera,
        0.07 m above the tcp, then sees the block from about this high).
    recovery: the recovery policies' budgets (:class:`RecoverySettings`).
    """

    max_attempts: int = Field(5, ge=1, le=10)
    max_turns: int = Field(6, ge=1, le=8)
    verify_pos_mm: float = Field(4.0, gt=0)
    verify_yaw_deg: float = Field(4.0, gt=0)
    verify_yaw_repeat_deg: float = Field(1.5, ge=0)
    verify_yaw_bias_deg: float = Field(3.0, ge=0)
    verify_min_fitness: float = Field(0.75, gt=0, le=1)
    verify_absent_fraction: float = Field(
        0.3,
        gt=0,
        le=1,
        description="final check: a placed block not found is missing when the camera sees "
        "past this much of its visible surface",
    )
    confirm_lying_below_fitness: float = Field(0.9, ge=0, le=1)
    verify_top_mm: float = Field(3.0, gt=0)
    verify_rise_mm: float = Field(6.0, gt=0)
    verify_tilt_repeat_deg: float = Field(1.0, ge=0)
    verify_support_pos_mm: float = Field(2.0, gt=0)
    follow_support_mm: float = Field(3.0, ge=0)
    search_min_fitness: float = Field(0.55, gt=0, le=1)
    search_tolerance: float = Field(0.02, gt=0, le=0.05)
    box_clearance: float = Field(0.08, ge=0)
    spot_clearance: float = Field(0.04, ge=0)
    keep_clear: tuple[tuple[float, float, float, float], ...] = ((0.58, 0.48, 1.0, 0.8),)
    design_clearance: float = Field(0.06, ge=0)
    crowded_clearance: float = Field(0.02, ge=0)
    perception_charge_s: float | None = Field(None, gt=0, le=10)
    charge_planning: bool = True
    planning_charge_s: float | None = Field(None, ge=0, le=10)
    frames_in_motion: bool = True
    second_look_margin: float = Field(0.05, ge=0, le=1)
    second_look_height: float = Field(0.25, ge=0.15, le=0.5)
    recovery: RecoverySettings = RecoverySettings()
    skills: SkillSettings = SkillSettings()


class RunConfig(StrictModel):
    """The root of a run's YAML (see the module docstring)."""

    seed: int = Field(0, ge=0)
    workcell: str = "config/workcell.yaml"
    robot: str = "config/robot.yaml"
    sim: str = "config/sim.yaml"
    traj: str = "config/traj.yaml"
    ik: IKChoice = IKChoice()
    perception: PerceptionConfig = PerceptionConfig()
    scene: SceneConfig = SceneConfig()
    task: TaskConfig
    supervisor: SupervisorSettings = SupervisorSettings()
    #: faults injected into the simulation (qpcastle.model.faults; the supervisor is not told)
    faults: list[FaultSpec] = []


def load_run_config(path: str | Path) -> RunConfig:
    """Load and validate a run configuration; the settings files it names must exist.

    Raises:
        ConfigError: naming the file and the field.
    """
    cfg = load_yaml_model(path, RunConfig)
    for field in ("workcell", "robot", "sim", "traj"):
        if not resolve_path(getattr(cfg, field)).is_file():
            raise ConfigError(
                path, field, f"an existing settings file (got '{getattr(cfg, field)}')"
            )
    if not resolve_path(cfg.ik.config).is_file():
        raise ConfigError(path, "ik.config", f"an existing settings file (got '{cfg.ik.config}')")
    for field in ("weights", "classifier_weights"):
        w = getattr(cfg.perception, field)
        if w is not None and not resolve_path(w).is_file():
            raise ConfigError(path, f"perception.{field}", f"an existing weights file (got '{w}')")
    d = cfg.task.design_file
    if d is not None and not resolve_path(d).is_file():
        raise ConfigError(path, "task.design_file", f"an existing design file (got '{d}')")
    f = cfg.scene.file
    if f is not None and not resolve_path(f).is_file():
        raise ConfigError(path, "scene.file", f"an existing scene YAML file (got '{f}')")
    return cfg


def config_hash(cfg: RunConfig) -> str:
    """SHA-256 (first 16 hex digits) of the validated configuration, seed included."""
    return hashlib.sha256(cfg.model_dump_json(by_alias=True).encode()).hexdigest()[:16]
