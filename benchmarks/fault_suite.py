"""Fault suite: the castle task with each fault injected, against the same seed without one.

    python benchmarks/fault_suite.py --faults bump,knock,slip,dropout,burst,stop --seeds N \\
        --seed-offset S --json PATH [--config config/castle.yaml] [--workers W] \\
        [--address RAY_ADDRESS] [--perception-s X --planning-s Y]

Protocol.  For every seed in ``S .. S+N-1``: one run of the castle configuration without a
fault, and one with each fault of ``--faults`` at its defaults (:mod:`qpcastle.model.faults`;
the supervisor is not told), run on Ray like the task suite (:mod:`engine`,
:func:`task_suite.run_one`).  Success is ground truth at the end of the run after settling
(every target within 5 mm and 5 degrees: :func:`task_suite.gt_success`) with the supervisor
reporting success; a false success is a run the supervisor called a success that ground truth
does not confirm.  A run that crashed is a failed run with its traceback.

JSON: ``{FAULT: {"runs", "successes", "success_rate", "success_ci95", "false_success",
"false_success_ci95", "fired" (runs in which the fault fired), "extra_sim_s" (mean over the
seeds with both runs of the run's total_sim_s minus that of the same seed without the fault),
"blocks_off_table" (blocks below the table top at the end, all runs), "crashes", "failures",
"per_run"}}`` for ``none`` (no fault) and every fault, with ``machine``, ``args`` and
``provenance``; a Markdown table beside it (``.md``).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from common import eta, machine_info, provenance, write_json_atomic, write_text_atomic
from engine import sweep
from stats import rate, time_stats
from task_suite import failed_row as task_failed_row
from task_suite import false_success, gt_success

from qpcastle.model.faults import FAULT_NAMES

DEFAULT_JSON = Path(__file__).resolve().parent / "results" / "fault_suite.json"
NONE = "none"


def run_fault(config: str, seed: int, fault: str, out_root: str, perception_s, planning_s):
    """One castle run with ``fault`` (``none``: without one) in a worker."""
    from task_suite import run_one

    faults = () if fault == NONE else (fault,)
    task = "castle"
    row = run_one(task, "qp", seed, out_root, perception_s, planning_s, faults, config)
    row["fault"] = fault
    return row


def failed_row(job: tuple, reason: str, tb: str | None = None) -> dict:
    config, seed, fault = job[:3]
    row = task_failed_row((Path(config).stem, "qp", seed), reason, tb)
    return row | {"fault": fault, "faults": []}


def summarise(rows: list[dict], baseline: dict[int, dict]) -> dict:
    rows = sorted(rows, key=lambda r: r["seed"])
    n = len(rows)
    ok = [r for r in rows if gt_success(r)]
    false = [r for r in rows if false_success(r)]
    extra = []
    for r in rows:
        b = baseline.get(r["seed"])
        t, t0 = r["kpis"].get("total_sim_s"), (b or {}).get("kpis", {}).get("total_sim_s")
        if t is not None and t0 is not None:
            extra.append(t - t0)
    return {
        "runs": n,
        "successes": len(ok),
        "success_rate": len(ok) / n if n else None,
        "success_ci95": rate(len(ok), n)["ci95"],
        "false_success": len(false),
        "false_success_ci95": rate(len(false), n)["ci95"],
        "fired": sum(any(f["fired"] for f in r.get("faults", [])) for r in rows),
        "extra_sim_s": sum(extra) / len(extra) if extra else None,
        "extra_sim_s_stats": time_stats(extra),
        "total_sim_s": time_stats(r["kpis"].get("total_sim_s") for r in rows),
        "blocks_off_table": sum((r["score"] or {}).get("off_table") or 0 for r in rows),
        "crashes": sum(1 for r in rows if r.get("traceback")),
        "failures": [
            {"seed": r["seed"], "status": r["status"], "reasons": r["reasons"]}
            for r in rows
            if not gt_success(r)
        ],
        "per_run": [
            {
                "seed": r["seed"],
                "status": r["status"],
                "success": gt_success(r),
                "false_success": false_success(r),
                "placed_ok": r["placed_ok"],
                "required": r["required"],
                "total_sim_s": r["kpis"].get("total_sim_s"),
                "wall_s": r["kpis"].get("wall_s"),
                "off_table": (r["score"] or {}).get("off_table"),
                "faults": r.get("faults", []),
                **({"traceback": r["traceback"]} if r.get("traceback") else {}),
            }
            for r in rows
        ],
    }


def build_result(rows: list[dict], faults: list[str], args: dict, t0: float, prov: dict) -> dict:
    baseline = {r["seed"]: r for r in rows if r["fault"] == NONE}
    out: dict = {}
    for f in [NONE, *faults]:
        mine = [r for r in rows if r["fault"] == f]
        if mine:
            out[f] = summarise(mine, baseline)
    out["machine"] = machine_info() | {"wall_s": time.perf_counter() - t0}
    out["args"] = args
    out["provenance"] = prov
    return out


def markdown(result: dict, faults: list[str]) -> str:
    def f(x, spec=".1f"):
        return "-" if x is None else format(x, spec)

    lines = [
        "| fault | runs | fired | success | 95 % interval | false success | extra sim s "
        "| off table | crashes |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in [NONE, *faults]:
        r = result.get(name)
        if r is None:
            continue
        lo, hi = r["success_ci95"] or (None, None)
        ci = "-" if lo is None else f"{100 * lo:.0f}-{100 * hi:.0f} %"
        lines.append(
            f"| {name} | {r['runs']} | {r['fired']} | {r['successes']}/{r['runs']} "
            f"({f(100 * r['success_rate'], '.0f')} %) | {ci} | {r['false_success']} "
            f"| {f(r['extra_sim_s'])} | {r['blocks_off_table']} | {r['crashes']} |"
        )
    return "\n".join(lines) + "\n"


def _faults(value: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in FAULT_NAMES]
    if bad or not items:
        raise argparse.ArgumentTypeError(
            f"unknown fault {', '.join(bad) or '(none)'}: expected some of {', '.join(FAULT_NAMES)}"
        )
    return items


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--faults", type=_faults, default=list(FAULT_NAMES))
    p.add_argument("--config", default="config/castle.yaml")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--seed-offset", type=int, default=100)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--address", default=None)
    p.add_argument("--json", type=Path, default=DEFAULT_JSON)
    p.add_argument("--perception-s", type=float, default=None)
    p.add_argument("--planning-s", type=float, default=None)
    args = p.parse_args(argv)
    if args.seeds < 1 or args.seed_offset < 0 or args.workers < 1:
        p.error("--seeds and --workers must be >= 1 and --seed-offset >= 0")
    if not Path(args.config).is_file():
        p.error(f"--config: no such file '{args.config}'")
    seeds = list(range(args.seed_offset, args.seed_offset + args.seeds))
    argv_list = sys.argv[1:] if argv is None else list(argv)
    arg_dict = {
        "faults": args.faults,
        "config": args.config,
        "seeds": args.seeds,
        "seed_offset": args.seed_offset,
        "workers": args.workers,
        "perception_s": args.perception_s,
        "planning_s": args.planning_s,
        "argv": argv_list,
    }
    prov = provenance(seeds, argv_list) | {"workers": args.workers}
    tmp = tempfile.TemporaryDirectory(prefix="fault_suite-")
    jobs = [
        (args.config, s, f, tmp.name, args.perception_s, args.planning_s)
        for s in seeds
        for f in [NONE, *args.faults]
    ]
    print(
        f"fault suite: {len(jobs)} castle runs ({', '.join([NONE, *args.faults])} x seeds "
        f"{seeds[0]}..{seeds[-1]}) on {args.workers} workers",
        file=sys.stderr,
    )
    rows: list[dict] = []
    t0 = time.perf_counter()

    def on_row(job: tuple, row: dict) -> None:
        rows.append(row)
        fired = [e["what"] for fr in row.get("faults", []) for e in fr["events"]]
        print(
            f"[{len(rows):3d}/{len(jobs)} {eta(len(rows), len(jobs), t0)}] seed {job[1]:<5} "
            f"{job[2]:<8} {'success' if gt_success(row) else row['status'] + ' (not a success)'}"
            f" placed_ok {row['placed_ok']}/{row['required']} sim "
            f"{row['kpis'].get('total_sim_s') or 0:.1f} s"
            + (f"  fired: {'; '.join(fired)[:160]}" if fired else "")
            + (f"  {'; '.join(row['reasons'])[:200]}" if not gt_success(row) else ""),
            file=sys.stderr,
        )
        write_json_atomic(args.json, build_result(rows, args.faults, arg_dict, t0, prov))

    try:
        sweep(
            "fault_suite:run_fault",
            jobs,
            args.workers,
            failed_row,
            on_row,
            address=args.address,
            setup_ref="task_suite:warm_up",
        )
    finally:
        tmp.cleanup()
    result = build_result(rows, args.faults, arg_dict, t0, prov)
    write_json_atomic(args.json, result)
    table = markdown(result, args.faults)
    commit = (prov["git_commit"] or "unknown")[:10] + (" (dirty)" if prov["git_dirty"] else "")
    write_text_atomic(
        args.json.with_suffix(".md"),
        f"# Fault suite\n\n{len(rows)} castle runs ({args.config}), seeds {seeds[0]}..{seeds[-1]}, "
        f"{args.workers} workers, commit {commit}, {prov['date']}. 'extra sim s': the run's "
        f"simulated time minus the same seed's without a fault.\n\n{table}",
    )
    print(table, end="")
    print(f"wrote {args.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
