"""Two task-suite results side by side (e.g. the development seeds and held-out seeds).

    python benchmarks/compare_suites.py A.json B.json [--labels dev,held-out] [--md PATH]

``A.json`` and ``B.json`` are written by ``benchmarks/task_suite.py``.  Prints a Markdown
table, one row per task and IK solver found in either file, with for each file: the success
(runs that succeeded by ground truth), the clean success (successes with no arm contact), the
false successes (reported a success, not one by ground truth), the mean simulated time of all
runs and the mean planning time (``-`` where the file has none).  The header names each file's
commit (``dirty`` when its working tree differed from it) and seed range.  Files written before
``task_suite.py`` recorded clean and false successes have them recomputed from their
``per_run`` rows; those without provenance take the seed range from ``args`` and show the
commit as unknown.  ``--md`` also writes the table there (atomically).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from qpcastle.supervisor.report import write_text_atomic

__all__ = ["compare", "load", "suite_info", "task_stats"]

#: Top-level keys of a task-suite JSON that are not tasks.
NOT_TASKS = ("machine", "args", "progress", "provenance")


def load(path: str | Path) -> dict:
    return json.loads(Path(path).read_text())


def task_stats(summary: dict) -> dict:
    """The compared numbers of one task and solver's summary (``result[task][ik]``)."""
    runs = summary.get("runs") or 0
    per_run = summary.get("per_run") or []
    clean = summary.get("clean_successes")
    if clean is None:
        clean = sum(1 for r in per_run if r.get("success") and r.get("collisions") == 0)
    false = summary.get("false_success")
    if false is None:
        false = sum(1 for r in per_run if r.get("status") == "success" and not r.get("success"))
    return {
        "runs": runs,
        "successes": summary.get("successes") or 0,
        "clean_successes": clean,
        "false_success": false,
        "mean_total_sim_s": summary.get("mean_total_sim_s"),
        "mean_planning_s": summary.get("mean_planning_s"),
    }


def suite_info(result: dict) -> dict:
    """Commit, dirtiness, seed range and date of a task-suite result (None where unknown)."""
    prov = result.get("provenance") or {}
    args = result.get("args") or {}
    seeds = prov.get("seeds")
    if seeds is None and "seed_offset" in args and "seeds" in args:
        first = int(args["seed_offset"])
        seeds = {"first": first, "last": first + int(args["seeds"]) - 1, "count": args["seeds"]}
    progress = result.get("progress") or {}
    return {
        "commit": prov.get("git_commit"),
        "dirty": prov.get("git_dirty"),
        "seeds": seeds,
        "date": prov.get("date"),
        "done": progress.get("done"),
        "total": progress.get("total"),
    }


def _tasks(result: dict) -> list[tuple[str, str]]:
    return [
        (task, ik)
        for task, per_ik in result.items()
        if task not in NOT_TASKS and isinstance(per_ik, dict)
        for ik in per_ik
    ]


def _frac(k: int, n: int) -> str:
    return f"{k}/{n} ({100 * k / n:.0f}%)" if n else "-"


def _num(x, spec: str = ".1f") -> str:
    return "-" if x is None else f"{x:{spec}}"


def _header_line(label: str, path: str, result: dict) -> str:
    info = suite_info(result)
    commit = info["commit"][:10] if info["commit"] else "unknown"
    if info["dirty"]:
        commit += " (dirty)"
    s = info["seeds"]
    seeds = f"seeds {s['first']}..{s['last']} ({s['count']})" if s else "seeds unknown"
    parts = [f"commit {commit}", seeds]
    if info["date"]:
        parts.append(info["date"])
    if info["done"] is not None:
        parts.append(f"{info['done']}/{info['total']} runs done")
    return f"- **{label}** (`{path}`): " + ", ".join(parts)


def compare(
    a: dict, b: dict, labels: tuple[str, str] = ("A", "B"), paths: tuple[str, str] = ("", "")
) -> str:
    """The Markdown comparison of two task-suite results ``a`` and ``b``."""
    la, lb = labels
    keys = _tasks(a) + [k for k in _tasks(b) if k not in _tasks(a)]
    cols = []
    for what in ("success", "clean success", "false success", "sim s", "planning s"):
        cols += [f"{what} {la}", f"{what} {lb}"]
    head = "| task | IK | " + " | ".join(cols) + " |"
    lines = [
        "# Task suites compared",
        "",
        _header_line(la, paths[0], a),
        _header_line(lb, paths[1], b),
        "",
        "Success: by ground truth; clean: a success with no arm contact; false success: "
        "reported a success, not one by ground truth; sim s: mean simulated time of all runs; "
        "planning s: mean planning compute charged to the robot's clock.",
        "",
        head,
        "|" + "---|" * (head.count("|") - 1),
    ]
    for task, ik in keys:
        sa, sb = (
            task_stats(r[task][ik]) if ik in r.get(task, {}) else None for r in (a, b)
        )  # fmt: skip

        def pair(f, sa=sa, sb=sb):
            return [f(s) if s is not None else "-" for s in (sa, sb)]

        cells = (
            pair(lambda s: _frac(s["successes"], s["runs"]))
            + pair(lambda s: _frac(s["clean_successes"], s["runs"]))
            + pair(lambda s: str(s["false_success"]))
            + pair(lambda s: _num(s["mean_total_sim_s"]))
            + pair(lambda s: _num(s["mean_planning_s"], ".2f"))
        )
        lines.append(f"| {task} | {ik} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("a", type=Path, help="first task_suite JSON")
    p.add_argument("b", type=Path, help="second task_suite JSON")
    p.add_argument("--labels", default="A,B", help="two comma-separated labels (default: A,B)")
    p.add_argument("--md", type=Path, default=None, help="also write the table here")
    args = p.parse_args(argv)
    labels = tuple(x.strip() for x in args.labels.split(","))
    if len(labels) != 2 or not all(labels):
        p.error("--labels takes two comma-separated labels")
    try:
        a, b = load(args.a), load(args.b)
    except (OSError, json.JSONDecodeError) as exc:
        print(f"compare_suites: {exc}", file=sys.stderr)
        return 2
    text = compare(a, b, labels, (str(args.a), str(args.b)))
    print(text, end="")
    if args.md is not None:
        write_text_atomic(args.md, text)
        print(f"wrote {args.md}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
