"""Ray scaling: the same task sweep with one worker and with two, and the ratio of their wall
times (issue 26's target: two workers take at most 0.55 of one worker's time).

    python benchmarks/ray_scaling.py [--tasks single,per_class,towers,castle] [--seeds 8] \\
        [--seed-offset 100] [--workers 1,2] [--json benchmarks/results/ray_scaling.json] \\
        [--runs-dir DIR] [--reuse]

Each worker count runs ``task_suite.py`` once, one after the other, with the same command but
``--workers`` (qp IK, measured perception and planning charges), into ``DIR/workers<W>.json``;
``--reuse`` takes those files where they exist instead of running again.  The wall time is
that of the whole command (Ray's start, the actors' set-up and every run: what a user waits
for), from the task suite's JSON (``machine.wall_s``).  Run it on a quiet machine: anything
else on the cores counts against the two-worker run.  JSON: per worker count the wall time,
the runs and successes per task, and the ratio of each wall time to the first's; a Markdown
table beside it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from common import provenance, write_json_atomic, write_text_atomic

HERE = Path(__file__).resolve().parent
TARGET = 0.55


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", default="single,per_class,towers,castle")
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--seed-offset", type=int, default=100)
    p.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    p.add_argument("--json", type=Path, default=HERE / "results" / "ray_scaling.json")
    p.add_argument("--runs-dir", type=Path, default=None, help="default: next to --json")
    p.add_argument("--reuse", action="store_true", help="keep sweeps already in --runs-dir")
    args = p.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",")]
    runs = args.runs_dir or args.json.with_suffix("")
    runs.mkdir(parents=True, exist_ok=True)
    sweeps = {}
    for w in counts:
        out = runs / f"workers{w}.json"
        cmd = [
            sys.executable, str(HERE / "task_suite.py"), "--tasks", args.tasks, "--ik", "qp",
            "--seeds", str(args.seeds), "--seed-offset", str(args.seed_offset),
            "--workers", str(w), "--json", str(out),
        ]  # fmt: skip
        if not (args.reuse and out.is_file()):
            print(f"ray scaling: {w} worker(s): {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
            code = subprocess.run(cmd, cwd=HERE.parent).returncode
            if code != 0:
                print(f"ray scaling: the sweep with {w} workers exited {code}", file=sys.stderr)
                return 1
        sweeps[w] = json.loads(out.read_text())
    base = sweeps[counts[0]]["machine"]["wall_s"]
    tasks = args.tasks.split(",")
    result = {
        "target_ratio": TARGET,
        "sweeps": {
            str(w): {
                "wall_s": s["machine"]["wall_s"],
                "ratio": s["machine"]["wall_s"] / base,
                "commit": s["provenance"]["git_commit"],
                "date": s["provenance"]["date"],
                "runs": {t: s[t]["qp"]["runs"] for t in tasks if t in s},
                "successes": {t: s[t]["qp"]["successes"] for t in tasks if t in s},
                "mean_wall_s_per_run": {t: s[t]["qp"]["mean_wall_s"] for t in tasks if t in s},
            }
            for w, s in sweeps.items()
        },
        "provenance": provenance(
            list(range(args.seed_offset, args.seed_offset + args.seeds)),
            sys.argv[1:] if argv is None else list(argv),
        ),
    }
    last = result["sweeps"][str(counts[-1])]
    result["met"] = last["ratio"] <= TARGET
    write_json_atomic(args.json, result)
    lines = ["| workers | wall s | ratio | runs | successes |", "|---|---|---|---|---|"]
    for w, r in result["sweeps"].items():
        lines.append(
            f"| {w} | {r['wall_s']:.0f} | {r['ratio']:.2f} | {sum(r['runs'].values())} "
            f"| {sum(r['successes'].values())} |"
        )
    table = "\n".join(lines) + "\n"
    write_text_atomic(
        args.json.with_suffix(".md"),
        f"# Ray scaling\n\n{args.tasks} x {args.seeds} seeds from {args.seed_offset}, qp; "
        f"target: {TARGET} x the first's wall time.\n\n{table}",
    )
    print(table, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
