"""What every benchmark script shares: the machine description, provenance, atomic output,
progress and figures."""

from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = [
    "eta",
    "machine_info",
    "provenance",
    "save_figure",
    "write_json_atomic",
    "write_text_atomic",
]

_ROOT = Path(__file__).resolve().parent.parent


def machine_info() -> dict:
    import importlib.metadata as md

    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for pkg in ("numpy", "pin", "mink", "mujoco", "daqp", "pytracik", "ur-analytic-ik", "pin-pink"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": versions,
    }


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in its folder and a rename: a
    reader sees the old file or the new one, never half of one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def write_json_atomic(path: Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data, indent=2))


def add_sweep_args(p, default_json: Path) -> None:
    """The options every sweep takes: ``--workers``, ``--address``, ``--json``, ``--md``,
    ``--keep-runs``."""
    p.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1, help="Ray actors (default: cores)"
    )
    p.add_argument("--address", default=None, help="an existing Ray cluster (default: start one)")
    p.add_argument("--json", type=Path, default=default_json)
    p.add_argument("--md", type=Path, default=None, help="default: the JSON path with .md")
    p.add_argument("--keep-runs", type=Path, default=None, help="keep each run's folder here")


def runs_folder(keep: Path | None, prefix: str):
    """Where a sweep's runs write their folders: ``keep`` (created) if given, else a
    temporary folder.  Returns (path as a string, the TemporaryDirectory to clean up or
    None)."""
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
        return str(keep.resolve()), None
    tmp = tempfile.TemporaryDirectory(prefix=prefix)
    return tmp.name, tmp


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=_ROOT, capture_output=True, text=True, timeout=30, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout


def provenance(seeds: list[int] | None, argv: list[str]) -> dict:
    """Where the numbers come from: the commit (and whether the working tree differed from it:
    modified or untracked files, listed), the seeds (first, last, count), the start time (UTC),
    the machine (platform, cores, CPU model) and the command line."""
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain")
    dirty = None if status is None else [line[3:] for line in status.splitlines() if line]
    return {
        "git_commit": commit.strip() if commit else None,
        "git_dirty": None if dirty is None else bool(dirty),
        "git_dirty_paths": dirty,
        "seeds": (
            None if not seeds else {"first": seeds[0], "last": seeds[-1], "count": len(seeds)}
        ),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "cpu": machine_info()["cpu"],
        "command": shlex.join([Path(sys.executable).name, sys.argv[0], *argv]),
    }


def eta(done: int, total: int, t0: float) -> str:
    """``elapsed / estimated total`` (h:mm:ss) after ``done`` of ``total`` jobs begun at
    ``t0`` (time.perf_counter)."""

    def hms(s: float) -> str:
        s = int(round(s))
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"

    el = time.perf_counter() - t0
    return f"{hms(el)}/{hms(el * total / done) if done else '?'}"


def save_figure(fig, path: Path, dpi: int = 90) -> None:
    """Write a matplotlib figure to ``path`` (PNG) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
