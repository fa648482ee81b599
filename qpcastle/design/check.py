"""Is a design valid: the geometric rules, the arm's reach, and physical stability.

1. The rules of :func:`qpcastle.supervisor.planner.validate_design`: on the table and outside
   the shoulder zone, no overlap, every block body on body over the studs below with its centre
   of mass over them, a vertical grasp and its approach reachable outside the keep-outs, and a
   build order (:mod:`qpcastle.supervisor.build_order`): every block put down with the pads and
   housing clear of the blocks standing by then.
2. Stability, physically (:func:`qpcastle.sim.design_physics.design_stability`): settled alone
   in the simulated workcell and pushed four ways, every block stays within 1 mm and 1 degree.

The first broken rule is a :class:`~qpcastle.model.config_io.ConfigError` naming the file and
``design[i]``, the block; a valid design gives its targets in build order (bottom-up).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..model.config_io import ConfigError
from ..supervisor.planner import Target, validate_design
from .file import DesignFile
from .generate import generate_design

if TYPE_CHECKING:
    from ..sim.design_physics import PushSettings, StabilityReport

__all__ = ["DesignCell", "CheckResult", "check_design", "generate_valid_design"]


@dataclass
class DesignCell:
    """The models a check needs, loaded once from the stage settings files
    (:class:`qpcastle.run.CellModels`, with the run's qp IK and keep-outs): ``cell`` the
    workcell, ``model`` the robot, ``sim_settings`` the physics, ``reachable`` the motion
    planner's reach test."""

    workcell: str = "config/workcell.yaml"
    robot: str = "config/robot.yaml"
    sim: str = "config/sim.yaml"
    traj: str = "config/traj.yaml"
    ik: str = "config/ik.yaml"

    def __post_init__(self) -> None:
        from ..run import CellModels

        models = CellModels.load(self.workcell, self.robot, self.sim, self.traj, self.ik, "qp")
        self.cell = models.workcell
        self.model = models.robot
        self.sim_settings = models.sim_settings
        self.reachable = models.motion(None).reachable


@dataclass(frozen=True)
class CheckResult:
    """A valid design's targets in build order, and how far its blocks moved when pushed
    (None: physics not checked)."""

    targets: list[Target]
    stability: StabilityReport | None


def check_design(
    design: DesignFile,
    source: str | Path = "<design>",
    cell: DesignCell | None = None,
    physics: bool = True,
    reach: bool = True,
    push: PushSettings | None = None,
) -> CheckResult:
    """Check ``design`` (rules in the module docstring); ``source`` is the file named in errors.

    Raises:
        ConfigError: the first broken rule, naming ``design[i]``.
    """
    cell = cell if cell is not None else DesignCell()
    targets = validate_design(
        design.design, cell.cell, cell.reachable if reach else None, str(source), "design"
    )
    report = None
    if physics:
        from ..sim.design_physics import design_stability

        by_slot = sorted(targets, key=lambda t: t.slot)
        report = design_stability(
            [(t.class_name, t.T_world_block) for t in by_slot],
            cell.model,
            cell.sim_settings,
            push,
        )
        if report.moved:
            worst = report.moved[0]
            raise ConfigError(
                source,
                f"design[{worst.index}]",
                "a block that stays within 1 mm and 1 degree of its pose when the design is "
                f"settled alone and pushed (it moved {worst.mm:.1f} mm, {worst.deg:.1f} deg)",
            )
        if not report.settled:
            i, v = report.fastest
            raise ConfigError(
                source,
                f"design[{i}]",
                f"a block that comes to rest when the design is settled alone (it still moves "
                f"at {v * 1e3:.1f} mm/s)",
            )
    return CheckResult(targets, report)


def generate_valid_design(
    tier: str,
    seed: int,
    cell: DesignCell | None = None,
    candidates: int = 20,
    on_refused: Callable[[str], None] | None = None,
) -> tuple[DesignFile, CheckResult, int]:
    """The first of ``seed``'s candidate designs of ``tier`` that passes every check:
    (design, its check, how many candidates were refused before it).  ``on_refused`` is
    given each refusal's reason.

    Raises:
        ValueError: all ``candidates`` refused (the last refusal's reason).
    """
    cell = cell if cell is not None else DesignCell()
    last = None
    for k in range(candidates):
        design = generate_design(tier, seed, candidate=k)
        try:
            return design, check_design(design, f"{tier} seed {seed}", cell), k
        except ConfigError as exc:
            last = exc
            if on_refused is not None:
                on_refused(str(exc))
    raise ValueError(f"no valid {tier} design of seed {seed} in {candidates} candidates: {last}")
