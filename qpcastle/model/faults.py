"""The faults a simulated run can be given: their names, when each fires and how strong it is.

Data only: :mod:`qpcastle.sim.faults` injects them into the simulation; the supervisor is never
told (it must notice each fault from what the cell reports: frames, encoders, the gripper's
width).  A run's configuration lists them under ``faults:`` and the command line adds one per
``--fault NAME``.

When each fires (``after``; its default in brackets):

- ``bump``: a block lying on the table is pushed ``distance_mm`` and turned ``turn_deg``, once
  ``after`` blocks stand at their targets [2] (by ground truth), with the tcp at least 0.2 m
  from it (someone bumped the table);
- ``knock``: the topmost block of the build is knocked off onto the table, once ``after``
  blocks stand at their targets [all the task's targets] and the tcp is 0.2 m from that block;
- ``slip``: the block held falls out of the gripper during the ``after``-th carry [2], in a
  vertical grasp with the tcp at least 0.06 m above the table and 0.15 m from every target
  (its grip's friction fails);
- ``dropout``: a dead camera frame (no depth, a black image), each frame with probability
  ``rate`` from the ``after``-th frame on [1];
- ``burst``: a frame with heavy depth noise (``noise_mm`` standard deviation), each frame with
  probability ``rate`` from the ``after``-th frame on [1];
- ``stop``: a protective stop at a random point of the ``after``-th arm move of at least 1 s
  [3] (the safety system's; the arm holds where it stopped); with ``during: landing``, as the
  block held comes down onto a target of its class, in the ``after``-th such landing: its
  centre within 10 mm (xy) of the target and 0 to 3 mm above its height (the force sensor
  trips as the block meets the build).

Each fires at most ``times`` times (default: once; dropout and burst: on every frame the rate
picks), its randomness drawn from the run's seed.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from .config_io import StrictModel

__all__ = ["FAULT_NAMES", "FaultName", "FaultSpec"]

FaultName = Literal["bump", "knock", "slip", "dropout", "burst", "stop"]
FAULT_NAMES: tuple[str, ...] = ("bump", "knock", "slip", "dropout", "burst", "stop")

#: ``after`` when not given (knock: None, all the task's targets).
DEFAULT_AFTER: dict[str, int | None] = {
    "bump": 2,
    "knock": None,
    "slip": 2,
    "dropout": 1,
    "burst": 1,
    "stop": 3,
}


class FaultSpec(StrictModel):
    """One fault (see the module docstring)."""

    name: FaultName
    after: int | None = Field(None, ge=1, description="the trigger count (see the module)")
    times: int | None = Field(None, ge=1, description="how often it fires at most")
    rate: float = Field(0.25, gt=0.0, le=1.0, description="dropout, burst: per frame")
    distance_mm: tuple[float, float] = (30.0, 60.0)  # bump: how far the block is pushed
    turn_deg: tuple[float, float] = (15.0, 60.0)  # bump: how far it is turned (either way)
    noise_mm: float = Field(40.0, gt=0.0, le=500.0, description="burst: depth noise (mm)")
    during: Literal["move", "landing"] = Field("move", description="stop: when it fires")

    @model_validator(mode="after")
    def _ranges(self) -> FaultSpec:
        if self.during != "move" and self.name != "stop":
            raise ValueError("during: only a stop has it")
        for name in ("distance_mm", "turn_deg"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi:
                raise ValueError(f"{name}: expected (low, high) with 0 <= low <= high")
        return self

    @property
    def most(self) -> int:
        """How often it fires at most."""
        if self.times is not None:
            return self.times
        return 1_000_000 if self.name in ("dropout", "burst") else 1

    def trigger(self, targets: int) -> int:
        """The trigger count of this fault in a task of ``targets`` targets."""
        if self.after is not None:
            return self.after
        default = DEFAULT_AFTER[self.name]
        return targets if default is None else default
