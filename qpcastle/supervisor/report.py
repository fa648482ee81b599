"""Run reports and event logs.

:class:`RunReport` is written as JSON atomically (temporary file + rename), also on failure or
Ctrl-C, so a reader never sees half a report.  :class:`EventLog` appends one JSON object per
line (JSONL) for every state the machine enters, and prints a progress line.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

__all__ = ["BlockOutcome", "EventLog", "RunReport", "write_json_atomic", "write_text_atomic"]

Status = Literal["success", "failed", "interrupted", "invalid"]


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file and a rename (never half-written)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=path.suffix, dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_json_atomic(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented JSON to ``path`` via a temporary file and a rename."""
    return write_text_atomic(path, json.dumps(data, indent=2) + "\n")


@dataclass
class BlockOutcome:
    """One target of the task: slot, label, class; status ``done`` or ``failed`` (or
    ``pending`` if the run stopped first); attempts (grasp/place tries), held (grasps whose
    width check passed), turns (re-orientation turns), relocations (relocation grasps tried),
    relocated (one of them carried it); reason of a failure; the camera's last measurement
    of the placed block against its target (mm, degrees); rebuilds: times the final check of
    the build found it missing or off and it was placed again.  A record for the report, derived
    from :class:`~qpcastle.supervisor.progress.TargetProgress` (which steers the run)."""

    slot: int
    label: str
    class_name: str
    status: str = "pending"
    attempts: int = 0
    held: int = 0
    turns: int = 0
    relocations: int = 0
    relocated: bool = False
    reason: str = ""
    measured_pos_err_mm: float | None = None
    measured_yaw_err_deg: float | None = None
    rebuilds: int = 0


@dataclass
class RunReport:
    """What a run did.  KPIs: ``perception_s`` (time spent perceiving, on the robot's clock),
    ``perception_overlapped_s`` (perception compute that ran beside motion, not charged),
    ``planning_s`` (waiting for planning's compute, on the robot's clock),
    ``motion_s`` (moving arm and gripper), ``total_sim_s`` (the whole run on the robot's
    clock), ``wall_s``; ``score`` is filled by the evaluation (ground truth), outside the
    supervisor, and so are ``faults`` (the faults injected into a simulated run: per fault
    its trigger, how often it fired, and each firing's time and what it did).  ``video``:
    the overview video's ``width`` and ``height`` (px), ``fps``, ``frames`` and the simulated
    ``seconds`` it covers (empty without one)."""

    status: Status
    task: str
    seed: int
    config: str
    config_hash: str
    ik: str
    blocks: list[BlockOutcome] = field(default_factory=list)
    kpis: dict[str, float] = field(default_factory=dict)
    score: dict[str, Any] | None = None
    message: str = ""
    files: dict[str, str] = field(default_factory=dict)
    faults: list[dict[str, Any]] = field(default_factory=list)
    video: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)

    def write(self, path: str | Path) -> Path:
        return write_json_atomic(path, self.to_dict())


class EventLog:
    """JSONL events (``t`` robot clock s, ``wall`` s since start, ``state``, ``block``,
    ``detail``) and a progress line per state on stderr (``quiet`` to silence; events logged
    with ``progress=False``, such as every move, go to the file only).  ``sinks``: callables
    given every event (dict) and its ``progress`` flag as it is logged (a recording's text
    log, the video's caption)."""

    def __init__(self, path: str | Path | None, clock, quiet: bool = False):
        self.path = Path(path) if path is not None else None
        self.clock = clock
        self.quiet = quiet
        self._wall0 = time.perf_counter()
        self.events: list[dict] = []
        self.sinks: list = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "w")  # noqa: SIM115 - closed in close()
        else:
            self._f = None

    def __call__(
        self, state: str, block: str = "", detail: str = "", progress: bool = True
    ) -> None:
        ev = {
            "t": round(float(self.clock()), 4),
            "wall": round(time.perf_counter() - self._wall0, 3),
            "state": state,
            "block": block,
            "detail": detail,
        }
        self.events.append(ev)
        for sink in self.sinks:
            sink(ev, progress)
        if self._f is not None:
            self._f.write(json.dumps(ev) + "\n")
            self._f.flush()
        if progress and not self.quiet:
            print(f"[{ev['t']:8.2f} s] {state:<10} {block:<34} {detail}", file=sys.stderr)

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
