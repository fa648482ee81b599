"""What every part of a running supervisor shares: the task, its settings, the cell, the
motion and skills on it, the perception service, the belief and the targets, the log and
the clock.  Built once per run by :class:`~qpcastle.supervisor.machine.Supervisor`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..cell import ArmInterface, CameraInterface
from ..model.workcell import Workcell
from ..perception.service import VisionService
from .clock import RobotClock
from .config import SupervisorSettings, TaskConfig
from .motion import Motion
from .progress import TargetBook
from .report import EventLog
from .skills import Skills
from .world import WorldModel

__all__ = ["Context"]


@dataclass
class Context:
    """The shared state of one run (see the module docstring).  ``book`` is set once the
    targets are known (after the first perception)."""

    task: TaskConfig
    s: SupervisorSettings
    workcell: Workcell
    arm: ArmInterface
    camera: CameraInterface
    motion: Motion
    vision: VisionService
    skills: Skills
    world: WorldModel
    log: EventLog
    clock: RobotClock
    q_home: np.ndarray
    book: TargetBook | None = None
    #: the camera on the gripper, for second looks (:mod:`.second_look`); None: the cell has none
    wrist: CameraInterface | None = None

    @classmethod
    def offline(
        cls,
        task: TaskConfig,
        settings: SupervisorSettings | None = None,
        workcell: Workcell | None = None,
        book: TargetBook | None = None,
    ) -> Context:
        """A context with a belief and no cell (no arm, camera, motion, vision or skills):
        for the pure rules over the belief (identity, acceptance, turn choices that need no
        reachability) and their tests.  The log discards events; the clock reads 0."""
        from ..model.workcell import load_workcell

        wc = workcell if workcell is not None else load_workcell()

        class _Still:  # an arm that never moves: the clock of an offline belief
            def time(self) -> float:
                return 0.0

            def wait(self, seconds: float) -> None:
                pass

        arm = _Still()
        return cls(
            task,
            settings if settings is not None else SupervisorSettings(),
            wc,
            arm,
            None,
            None,
            None,
            None,
            WorldModel(arm.time),
            lambda *a, **k: None,
            RobotClock(arm, charge_planning=False),
            np.zeros(6),
            book,
        )

    @property
    def table_z(self) -> float:
        return float(self.workcell.table.top_z)

    @property
    def r(self):
        """The recovery policies' budgets."""
        return self.s.recovery
