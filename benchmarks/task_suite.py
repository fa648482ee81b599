"""Task suite: the four end-to-end tasks, each IK solver, many seeds, run on Ray.

    python benchmarks/task_suite.py --tasks single,per_class,towers,castle --seeds N \\
        --seed-offset S --workers W --json PATH [--ik qp,dls] [--md PATH] [--keep-runs DIR] \\
        [--address RAY_ADDRESS]

Protocol.  For every task (configuration ``config/<task>.yaml``), every IK solver (default
``qp`` and ``dls``) and every seed in ``S .. S+N-1``, one run of the whole pipeline
(:func:`qpcastle.run.run_task`: scene generated from the seed, perception, planning, motion in
simulation, ground-truth scoring) is made with video off and the event log quiet, each in its
own output folder (a temporary one unless ``--keep-runs`` names a folder).  Runs go to ``W``
Ray actors (:mod:`engine`: Ray started on this machine with ``W`` CPUs, or the cluster at
``--address``; each actor sets ``MUJOCO_GL=egl`` unless set and limits torch to one thread, so
W workers use about W cores) and builds every registration template once before its first run
(:func:`warm_up`: no run's perception time pays for them).

A run counts as a success only when the supervisor reports ``success`` *and* ground truth
agrees: ``score.placed_ok == score.required`` (:func:`gt_success`).  A *clean* success is a
success with no arm contact (``score.collisions == 0``: no onset of contact of an arm link with
the table, the box or a block); a *false success* is a run the supervisor reported as a
success that ground truth does not confirm (``placed_ok < required``; :func:`false_success`,
the run report's message says so too).  An exception inside a worker, or a worker that died
under its run (killed, out of memory), is recorded as a failed run with the error as its reason
and the traceback in ``per_run``: it counts in every rate.  Rates come with their Wilson 95 %
interval (``success_ci95``, ``clean_success_ci95``, ``false_success_ci95``: :mod:`stats`).
Times are the report's KPIs: ``total_sim_s`` (the whole task on the robot's clock, which is
what the seed project's times and the targets are about), ``perception_s`` and ``motion_s``
(its parts), ``wall_s`` (this machine's wall clock, which depends on the load of the machine:
compare it only between runs of one sweep), and ``planning_s`` where the report has it (the
planning compute charged to the robot's clock).

Output: one progress line per finished run on stderr; the JSON (written atomically after every
finished run, so an interrupted sweep leaves what it did): per task and solver the number of
runs, the success rate, ``clean_successes`` and ``clean_success_rate``, ``false_success`` (a
count), means over all runs (``mean_total_sim_s`` also over the successful ones only,
``mean_total_sim_s_success``; ``mean_planning_s`` over the runs whose report has
``planning_s``, null when none has), ``times``: for ``total_sim_s``, ``perception_s``,
``planning_s``, ``motion_s`` and ``wall_s``, ``{"all": ..., "successes": ...}`` each with n,
mean, median and p95 (:func:`stats.time_stats`), the mean fraction of required blocks placed within
tolerance, the total of arm collisions, the largest |joint torque| / torque limit of any run
(``max_torque_ratio``), the failures (seed, status, reasons) and every run's numbers
(``per_run``, with ``clean_success``, ``false_success`` and ``planning_s``); ``machine``
(benchmarks/common.py), ``args`` and ``provenance``: the git commit (``git_commit``,
``git_dirty``, ``git_dirty_paths``), the seed range (``seeds``: first, last, count), the date
(``date``, UTC, when the sweep started), the machine (``platform``, ``cpu_count``) and the
command line (``command``).  A Markdown table, one row per task and solver, with the seed
project's time for the task and the target, is printed and written next to the JSON (``.md``)
or to ``--md``.  ``benchmarks/compare_suites.py`` puts two such JSON files side by side.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (  # noqa: E402
    add_sweep_args,
    eta,
    machine_info,
    provenance,
    runs_folder,
    write_json_atomic,
    write_text_atomic,
)
from engine import sweep  # noqa: E402
from stats import rate, time_stats  # noqa: E402

TASKS = ("single", "per_class", "towers", "castle")  # in the order of their work per run
IK_SOLVERS = ("qp", "dls")

# The seed project's time for each task (robot clock), and the target, in seconds.
SEED_PROJECT = {
    "single": "35-40 s (vision 11-15 s + motion 24-25 s)",
    "per_class": "98 s (5 blocks)",
    "towers": "260 s (5 blocks)",
    "castle": "460 s (8 blocks)",
}
TARGET_S = {"single": 8.0, "per_class": 30.0, "towers": 60.0, "castle": 120.0}

DEFAULT_JSON = Path(__file__).resolve().parent / "results" / "task_suite.json"


# -- worker ------------------------------------------------------------------------------------


def warm_up() -> None:
    """A worker's set-up, once: every registration template and its lookup table built and the
    shipped detector and classifier loaded (all are cached in the process), so that no run
    pays for them."""
    from qpcastle.perception.classifier import DEFAULT_CLASSIFIER_WEIGHTS, BlockClassifier
    from qpcastle.perception.detector import DEFAULT_WEIGHTS, Detector
    from qpcastle.perception.identification import prepare
    from qpcastle.run import load_weights

    prepare()
    load_weights(DEFAULT_WEIGHTS, Detector)
    load_weights(DEFAULT_CLASSIFIER_WEIGHTS, BlockClassifier)


def run_one(
    task: str,
    ik: str,
    seed: int,
    out_root: str,
    perception_s=None,
    planning_s=None,
    faults=(),
    config: str | None = None,
    design: str | None = None,
    out: str | None = None,
    record: str | None = None,
) -> dict:
    """One run in a worker; never raises (an exception becomes a failed run).  ``faults``:
    names of faults injected into the simulation; ``config``: the run configuration
    (default ``config/<task>.yaml``); ``design``: a design file the castle builds instead of
    the configuration's; ``out``: the run's folder (default one under ``out_root`` named
    after the task, solver, seed and faults); ``record``: a folder for the run's Rerun
    recording (``<task>-<ik>-<seed>.rrd``; None: none)."""
    t0 = time.perf_counter()
    row: dict = {"task": task, "ik": ik, "seed": seed}
    try:
        from qpcastle.run import RunOptions, run_task

        rep, code = run_task(
            RunOptions(
                config=config or f"config/{task}.yaml",
                seed=seed,
                ik=ik,
                out=out or f"{out_root}/{task}-{ik}-{seed}" + "".join(f"-{f}" for f in faults),
                video=False,
                quiet=True,
                perception_s=perception_s,
                planning_s=planning_s,
                faults=tuple(faults),
                design=design,
                record=None if record is None else f"{record}/{task}-{ik}-{seed}.rrd",
            )
        )
    except Exception as exc:  # noqa: BLE001 - recorded, the sweep goes on
        row = failed_row(
            (task, ik, seed), f"exception: {type(exc).__name__}: {exc}", traceback.format_exc(6)
        )
        row["kpis"] = {"wall_s": time.perf_counter() - t0}
        return row
    score = rep.score or {}
    placed_ok, required = score.get("placed_ok"), score.get("required")
    success = gt_success({"status": rep.status, "score": score})
    reasons = [
        f"{b.label or b.class_name}: {b.reason}" if b.reason else f"{b.label}: {b.status}"
        for b in rep.blocks
        if b.status != "done"
    ]
    if rep.message:
        reasons.append(rep.message)
    if not success and not reasons and rep.status == "success":
        reasons.append(f"ground truth: placed_ok {placed_ok}/{required}")
    row.update(
        status=rep.status,
        success=success,
        code=code,
        placed_ok=placed_ok,
        required=required,
        kpis=dict(rep.kpis),
        score=dict(score) if score else None,
        reasons=reasons,
        faults=list(rep.faults),
    )
    return row


def failed_row(job: tuple, reason: str, tb: str | None = None) -> dict:
    """The row of a run that did not finish (``job``: task, IK solver, seed, ...): failed,
    nothing placed, ``reason`` and the traceback ``tb`` recorded."""
    task, ik, seed = job[:3]
    return {
        "task": task, "ik": ik, "seed": seed, "status": "failed", "success": False,
        "code": None, "placed_ok": 0, "required": None, "kpis": {}, "score": None,
        "reasons": [reason], "traceback": tb,
    }  # fmt: skip


# -- outcomes (pure functions of report dicts) -------------------------------------------------


def gt_success(rep: dict) -> bool:
    """A success: the supervisor reported ``success`` and ground truth placed every required
    block (``score.placed_ok == score.required``).  ``rep``: a run report's dict (or a row of
    this suite: the same ``status`` and ``score`` keys)."""
    score = rep.get("score") or {}
    placed_ok, required = score.get("placed_ok"), score.get("required")
    return rep.get("status") == "success" and placed_ok is not None and placed_ok == required


def false_success(rep: dict) -> bool:
    """The supervisor reported ``success`` but ground truth does not confirm it
    (``placed_ok < required``, or no score)."""
    return rep.get("status") == "success" and not gt_success(rep)


def clean_success(rep: dict) -> bool:
    """A success with no arm contact: ``score.collisions == 0`` (a run whose contacts were
    not counted is not clean)."""
    return gt_success(rep) and (rep.get("score") or {}).get("collisions") == 0


def outcome_counts(reports: list[dict]) -> dict:
    """Successes, clean successes (rate too) and false successes over ``reports`` (run
    report dicts, or rows of this suite)."""
    n = len(reports)
    clean = sum(clean_success(r) for r in reports)
    return {
        "successes": sum(gt_success(r) for r in reports),
        "clean_successes": clean,
        "clean_success_rate": clean / n if n else None,
        "false_success": sum(false_success(r) for r in reports),
    }


# -- aggregation -------------------------------------------------------------------------------


def _mean(xs) -> float | None:
    xs = [float(x) for x in xs if x is not None]
    return sum(xs) / len(xs) if xs else None


def failure_list(rows: list[dict]) -> list[dict]:
    """Seed, status and reasons of each row that is not a success."""
    return [
        {"seed": r["seed"], "status": r["status"], "reasons": r["reasons"]}
        for r in rows
        if not r["success"]
    ]


def summarise(rows: list[dict]) -> dict:
    rows = sorted(rows, key=lambda r: r["seed"])
    ok = [r for r in rows if r["success"]]

    def kpi(r, k):
        return r["kpis"].get(k)

    fractions = [(r["placed_ok"] or 0) / r["required"] if r.get("required") else 0.0 for r in rows]
    collisions = [(r["score"] or {}).get("collisions") for r in rows]
    counts = outcome_counts(rows)
    n = len(rows)
    return {
        "runs": n,
        "successes": len(ok),
        "success_rate": len(ok) / n if rows else None,
        "success_ci95": rate(len(ok), n)["ci95"],
        "clean_successes": counts["clean_successes"],
        "clean_success_rate": counts["clean_success_rate"],
        "clean_success_ci95": rate(counts["clean_successes"], n)["ci95"],
        "false_success": counts["false_success"],
        "false_success_ci95": rate(counts["false_success"], n)["ci95"],
        "times": {
            k: {
                "all": time_stats(kpi(r, k) for r in rows),
                "successes": time_stats(kpi(r, k) for r in ok),
            }
            for k in ("total_sim_s", "perception_s", "planning_s", "motion_s", "wall_s")
        },
        "mean_total_sim_s": _mean(kpi(r, "total_sim_s") for r in rows),
        "mean_total_sim_s_success": _mean(kpi(r, "total_sim_s") for r in ok),
        "max_total_sim_s_success": max(
            (kpi(r, "total_sim_s") for r in ok if kpi(r, "total_sim_s") is not None),
            default=None,
        ),
        "mean_perception_s": _mean(kpi(r, "perception_s") for r in rows),
        "mean_motion_s": _mean(kpi(r, "motion_s") for r in rows),
        "mean_planning_s": _mean(kpi(r, "planning_s") for r in rows),
        "mean_wall_s": _mean(kpi(r, "wall_s") for r in rows),
        "mean_placed_ok_fraction": _mean(fractions),
        "collisions": sum(c for c in collisions if c is not None),
        "runs_with_collisions": sum(1 for c in collisions if c),
        "max_torque_ratio": max((kpi(r, "max_torque_ratio") or 0.0 for r in rows), default=None),
        "failures": failure_list(rows),
        "per_run": [
            {
                "seed": r["seed"],
                "status": r["status"],
                "success": r["success"],
                "clean_success": clean_success(r),
                "false_success": false_success(r),
                "placed_ok": r["placed_ok"],
                "required": r["required"],
                **{
                    k: r["kpis"].get(k)
                    for k in (
                        "perception_s",
                        "motion_s",
                        "planning_s",
                        "total_sim_s",
                        "max_torque_ratio",
                    )
                },
                "wall_s": r["kpis"].get("wall_s"),
                "max_pos_err_mm": (r["score"] or {}).get("max_pos_err_mm"),
                "max_yaw_err_deg": (r["score"] or {}).get("max_yaw_err_deg"),
                "collisions": (r["score"] or {}).get("collisions"),
                **({"traceback": r["traceback"]} if r.get("traceback") else {}),
            }
            for r in rows
        ],
    }


def build_result(rows, tasks, iks, args_dict, total, t0, prov: dict | None = None) -> dict:
    result: dict = {}
    for task in tasks:
        per_ik = {}
        for ik in iks:
            mine = [r for r in rows if r["task"] == task and r["ik"] == ik]
            if mine:
                per_ik[ik] = summarise(mine)
        if per_ik:
            result[task] = per_ik
    result["machine"] = machine_info() | {"wall_s": time.perf_counter() - t0}
    result["args"] = args_dict
    if prov is not None:
        result["provenance"] = prov
    result["progress"] = {"done": len(rows), "total": total, "complete": len(rows) == total}
    return result


# -- table -------------------------------------------------------------------------------------


def _fmt(x, spec=".1f", unit="") -> str:
    return "-" if x is None else f"{x:{spec}}{unit}"


def markdown_table(result: dict, tasks, iks) -> str:
    head = (
        "| task | IK | runs | success | clean success | false success | placed ok | sim s (all) "
        "| sim s (successes) | perception s | motion s | planning s | wall s | collisions "
        "| seed project | target | meets |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for task in tasks:
        for ik in iks:
            s = result.get(task, {}).get(ik)
            if s is None:
                continue
            target = TARGET_S[task]
            t_ok = s["mean_total_sim_s_success"]
            meets = "-"
            if s["successes"]:
                meets = "yes" if (t_ok is not None and t_ok <= target) else "no"
                if s["success_rate"] < 1.0:
                    meets += f" ({s['successes']}/{s['runs']} succeeded)"
            placed = _fmt(100 * s["mean_placed_ok_fraction"], ".0f", "%")
            lines.append(
                f"| {task} | {ik} | {s['runs']} | {s['successes']}/{s['runs']} "
                f"({100 * s['success_rate']:.0f}%) "
                f"| {s['clean_successes']}/{s['runs']} ({100 * s['clean_success_rate']:.0f}%) "
                f"| {s['false_success']} | {placed} "
                f"| {_fmt(s['mean_total_sim_s'])} | {_fmt(t_ok)} "
                f"| {_fmt(s['mean_perception_s'])} | {_fmt(s['mean_motion_s'])} "
                f"| {_fmt(s.get('mean_planning_s'))} "
                f"| {_fmt(s['mean_wall_s'])} | {s['collisions']} "
                f"| {SEED_PROJECT[task]} | <= {target:.0f} s | {meets} |"
            )
    return "\n".join(lines) + "\n"


# -- main --------------------------------------------------------------------------------------


def _pids_file(path: Path | None):
    """A callback writing the workers' process ids to ``path`` (one per line; for the test
    that kills a worker mid-sweep), or None."""
    if path is None:
        return None
    return lambda pids: path.write_text("\n".join(map(str, pids)) + "\n")


def _csv(value: str, allowed, what: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in allowed]
    if bad or not items:
        raise argparse.ArgumentTypeError(
            f"unknown {what} {', '.join(bad) or '(none)'}: expected some of {', '.join(allowed)}"
        )
    return items


def main(argv: list[str] | None = None) -> int:
    from qpcastle.ik import SOLVER_NAMES

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--tasks",
        type=lambda v: _csv(v, TASKS, "task"),
        default=list(TASKS),
        help=f"comma-separated subset of {','.join(TASKS)} (default: all)",
    )
    p.add_argument(
        "--ik",
        type=lambda v: _csv(v, SOLVER_NAMES, "IK solver"),
        default=list(IK_SOLVERS),
        help=f"comma-separated subset of {','.join(SOLVER_NAMES)} (default: qp,dls)",
    )
    p.add_argument("--seeds", type=int, default=5, help="number of seeds per task and solver")
    p.add_argument("--seed-offset", type=int, default=0, help="first seed")
    add_sweep_args(p, DEFAULT_JSON)
    p.add_argument("--pids-file", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument(
        "--perception-s",
        type=float,
        default=None,
        help="charge this many simulated s per camera frame, not the measured compute time "
        "(repeatable runs; default: measured)",
    )
    p.add_argument(
        "--planning-s",
        type=float,
        default=None,
        help="charge this many simulated s per arm command, not the measured planning "
        "compute (0: none; default: measured)",
    )
    p.add_argument(
        "--record",
        metavar="DIR",
        default=None,
        help="write a Rerun recording of every run to DIR/<task>-<ik>-<seed>.rrd",
    )
    p.add_argument(
        "--config",
        action="append",
        default=[],
        metavar="TASK=PATH",
        help="run configuration of a task (default config/<task>.yaml; repeatable), e.g. "
        "castle=config/castle_leaning.yaml",
    )
    args = p.parse_args(argv)
    configs: dict[str, str] = {}
    for item in args.config:
        task, _, path = item.partition("=")
        if task not in TASKS or not path:
            p.error(
                f"--config: expected TASK=PATH with TASK one of {','.join(TASKS)}, got {item!r}"
            )
        if not Path(path).is_file():
            p.error(f"--config: no such file {path!r}")
        configs[task] = path
    if args.seeds < 1 or args.seed_offset < 0 or args.workers < 1:
        p.error("--seeds and --workers must be >= 1 and --seed-offset >= 0")
    md_path = args.md if args.md is not None else args.json.with_suffix(".md")
    seeds = list(range(args.seed_offset, args.seed_offset + args.seeds))
    jobs = [(t, ik, s) for t in args.tasks for ik in args.ik for s in seeds]
    args_dict = {
        "tasks": args.tasks,
        "ik": args.ik,
        "seeds": args.seeds,
        "seed_offset": args.seed_offset,
        "workers": args.workers,
        "perception_s": args.perception_s,
        "planning_s": args.planning_s,
        "configs": configs,
        "argv": sys.argv[1:] if argv is None else list(argv),
    }
    prov = provenance(seeds, args_dict["argv"])
    t0 = time.perf_counter()
    rows: list[dict] = []
    out_root, tmp = runs_folder(args.keep_runs, "task_suite-")
    print(
        f"task suite: {len(jobs)} runs ({', '.join(args.tasks)} x {', '.join(args.ik)} x "
        f"seeds {seeds[0]}..{seeds[-1]}) on {args.workers} workers",
        file=sys.stderr,
    )
    interrupted = False

    def on_row(job: tuple, row: dict) -> None:
        task, ik, seed = job[:3]
        rows.append(row)
        k = row["kpis"]
        print(
            f"[{len(rows):3d}/{len(jobs)} {eta(len(rows), len(jobs), t0)}] {task:<9} {ik:<3} "
            f"seed {seed:<4} {row['status']:<11}{'' if row['success'] else ' (not a success)'} "
            f"placed_ok {row['placed_ok']}/{row['required']} "
            f"sim {_fmt(k.get('total_sim_s'))} s wall {_fmt(k.get('wall_s'))} s"
            + (f"  {'; '.join(row['reasons'])[:200]}" if not row["success"] else ""),
            file=sys.stderr,
        )
        write_json_atomic(
            args.json, build_result(rows, args.tasks, args.ik, args_dict, len(jobs), t0, prov)
        )

    # longest runs first (castle .. single, by TASKS' order of work): a sweep's last jobs are
    # then short ones, and no worker idles while the other finishes a castle
    jobs.sort(key=lambda j: -TASKS.index(j[0]))
    work = [
        (
            t,
            ik,
            s,
            out_root,
            args.perception_s,
            args.planning_s,
            (),
            configs.get(t),
            None,
            None,
            None if args.record is None else str(Path(args.record).resolve()),
        )
        for t, ik, s in jobs
    ]
    try:
        sweep(
            "task_suite:run_one",
            work,
            args.workers,
            failed_row,
            on_row,
            address=args.address,
            setup_ref="task_suite:warm_up",
            on_start=_pids_file(args.pids_file),
        )
    except KeyboardInterrupt:
        interrupted = True
        print("interrupted: writing what finished", file=sys.stderr)
    finally:
        if tmp is not None:
            tmp.cleanup()
    result = build_result(rows, args.tasks, args.ik, args_dict, len(jobs), t0, prov)
    write_json_atomic(args.json, result)
    table = markdown_table(result, args.tasks, args.ik)
    commit = (prov["git_commit"] or "unknown")[:10] + (" (dirty)" if prov["git_dirty"] else "")
    write_text_atomic(
        md_path,
        f"# Task suite\n\n{len(rows)}/{len(jobs)} runs, seeds {seeds[0]}..{seeds[-1]}, "
        f"{args.workers} workers, commit {commit}, {prov['date']}; times are the robot's "
        f"clock (sim) unless marked wall. 'clean success': a success with no arm contact; "
        f"'false success': reported a success, not one by ground truth. "
        f"'meets': mean sim time of the successful runs within the target.\n\n{table}",
    )
    print(table, end="")
    print(f"wrote {args.json} and {md_path}", file=sys.stderr)
    return 130 if interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
