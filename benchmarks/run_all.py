"""Regenerate the benchmark results: every suite, then the README's tables.

    python benchmarks/run_all.py --quick|--full [--workers W] [--address RAY_ADDRESS]
        [--heldout-offset S] [--only NAME,...]

``--full`` writes ``benchmarks/results/`` (the published figures: IK against its peers, the
timing laws, the grasp suite, perception on 20 scenes, the four tasks on the development seeds
100-149 and on 50 held-out seeds from ``--heldout-offset``, qp IK) and then the README's tables
(:mod:`readme_tables`).  ``--quick`` runs each at a small size into
``benchmarks/results/quick/`` (minutes; the README is left alone), to see that everything
runs.  The suites run on Ray (``--workers``, ``--address``: see :mod:`engine`); each is a
separate process, and one that fails is reported at the end (exit 1) without stopping the
others.  By the evaluation protocol the held-out range is run once, at the end of a piece of
work, and the next report takes the next range.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TASKS = "single,per_class,towers,castle"


def steps(full: bool, out: Path, workers: int, address: str | None, heldout: int) -> dict:
    """The name and command line of every suite."""
    py = [sys.executable]
    ray = ["--workers", str(workers)] + (["--address", address] if address else [])
    q = [] if full else ["--quick"]
    seeds = "50" if full else "3"

    def tasks(offset: int, name: str) -> list[str]:
        return [
            *py, str(HERE / "task_suite.py"), "--tasks", TASKS, "--ik", "qp", "--seeds", seeds,
            "--seed-offset", str(offset), "--json", str(out / name), *ray,
        ]  # fmt: skip

    return {
        "ik": [*py, str(HERE / "ik_compare.py"), *q, "--json", str(out / "ik_compare.json"),
               "--plot", str(out / "ik_compare.png")],
        "traj": [*py, str(HERE / "traj_compare.py"), *q, "--json", str(out / "traj_compare.json"),
                 "--plot", str(out / "traj_compare.png")],
        "grasp": [*py, str(HERE / "grasp_suite.py"), *q, "--json", str(out / "grasp_suite.json"),
                  *ray],
        "perception": [*py, str(HERE / "perception_eval.py"), "--scenes", "20" if full else "4",
                       "--seed", "10000", "--json", str(out / "perception_eval.json"), *ray],
        "tasks_dev": tasks(100, "task_suite_dev.json"),
        "tasks_heldout": tasks(heldout, "task_suite_heldout.json"),
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--quick", action="store_true")
    mode.add_argument("--full", action="store_true")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--address", default=None)
    p.add_argument("--heldout-offset", type=int, default=1100, help="first held-out seed")
    p.add_argument("--only", default=None, help="comma-separated subset of the suites")
    args = p.parse_args(argv)
    out = HERE / "results" if args.full else HERE / "results" / "quick"
    out.mkdir(parents=True, exist_ok=True)
    todo = steps(args.full, out, args.workers, args.address, args.heldout_offset)
    if args.only:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        bad = [n for n in names if n not in todo]
        if bad:
            p.error(f"--only: unknown {', '.join(bad)}: expected some of {', '.join(todo)}")
        todo = {n: todo[n] for n in names}
    failed = []
    t0 = time.perf_counter()
    for k, (name, cmd) in enumerate(todo.items(), 1):
        print(f"[{k}/{len(todo)}] {name}: {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
        t1 = time.perf_counter()
        code = subprocess.run(cmd, cwd=HERE.parent).returncode
        print(f"[{k}/{len(todo)}] {name}: exit {code}, {time.perf_counter() - t1:.0f} s",
              file=sys.stderr)  # fmt: skip
        if code != 0:
            failed.append(name)
    if args.full:
        subprocess.run([sys.executable, str(HERE / "readme_tables.py")], cwd=HERE.parent)
    note = f"; failed: {', '.join(failed)}" if failed else ""
    print(
        f"run_all: {len(todo) - len(failed)}/{len(todo)} suites in "
        f"{time.perf_counter() - t0:.0f} s{note}",
        file=sys.stderr,
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
