"""Design suite: generated castle designs of each difficulty tier, each built once, run on Ray.

    python benchmarks/design_suite.py --tiers T1,T2,T3,T4 --designs N --seed-offset S \\
        --json PATH [--workers W] [--perception-s S] [--planning-s S] [--png PATH] \
        [--md PATH] [--keep-runs DIR] [--address A]

Protocol.  For every tier and every design seed ``S .. S+N-1`` a worker draws the seed's first
valid design (:func:`qpcastle.design.check.generate_valid_design`: the generator's candidates
in turn until one passes the rules, the arm's reach, the build order and the physical
stability check, each refusal recorded with its reason), writes it as a design file and builds
it once with the castle task (``config/castle.yaml`` with ``--design``, the qp solver; the
scene is generated from the same seed: the design's blocks in any posture), on the engine of
:mod:`engine`.  Success is :func:`task_suite.gt_success` (the supervisor says success and
ground truth places every block within 5 mm and 5 degrees); ``false_success`` counts reported
successes ground truth does not confirm.  The robot's clock charges the compute it waits for,
measured (the default: two workers on two cores slow each other) or fixed per frame and per
arm command (``--perception-s``, ``--planning-s``: the same run every time).

JSON, per tier: ``designs`` (built), ``refused`` (candidate designs the checks refused on the
way, with ``refusals``: reason and whether it names a block), ``success_rate`` with
``success_ci95`` (Wilson), ``placed_ok_rate`` (mean fraction of blocks placed within
tolerance), ``sim_s_per_block`` (the run's simulated time over its blocks, mean over the
runs), ``false_success``, ``blocks`` (mean per design), ``failures`` and ``per_run``; plus
``machine``, ``args`` and ``provenance`` (:mod:`common`).  Written atomically after every
run.  A Markdown table (``.md`` next to the JSON) and a PNG grid of the designs drawn with
their outcome (``.png`` next to the JSON, or ``--png``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import task_suite  # noqa: E402
from common import (  # noqa: E402
    add_sweep_args,
    eta,
    machine_info,
    provenance,
    runs_folder,
    save_figure,
    write_json_atomic,
    write_text_atomic,
)
from engine import sweep  # noqa: E402
from stats import rate  # noqa: E402
from task_suite import _csv, _fmt, _mean, failure_list, false_success, run_one  # noqa: E402

TIERS = ("T1", "T2", "T3", "T4")
#: success-rate targets of issue 28, held-out design seeds
TARGET = {"T1": 0.95, "T2": 0.95, "T3": 0.95, "T4": 0.90}
SIM_S_PER_BLOCK_TARGET = 10.0
DEFAULT_JSON = Path(__file__).resolve().parent / "results" / "design_suite.json"


def warm_up():
    """A worker's set-up, once: the task suite's (templates, detector), and the design
    checker's models (:class:`qpcastle.design.check.DesignCell`), its state."""
    from qpcastle.design.check import DesignCell

    task_suite.warm_up()
    return DesignCell()


def run_design(
    tier: str,
    seed: int,
    out_root: str,
    perception_s: float | None = None,
    planning_s: float | None = None,
    state=None,
) -> dict:
    """One design in a worker: draw the seed's first valid design of ``tier`` (``state``: the
    design checker), build it (never raises: an exception becomes a failed row);
    ``perception_s``, ``planning_s``: fixed compute charges (None: measured)."""
    from qpcastle.design import save_design
    from qpcastle.design.check import generate_valid_design
    from qpcastle.model.config_io import ConfigError

    t0 = time.perf_counter()
    out = Path(out_root) / f"{tier}-{seed}"
    out.mkdir(parents=True, exist_ok=True)
    refusals: list[str] = []
    try:
        design, _, _ = generate_valid_design(tier, seed, state, on_refused=refusals.append)
    except (ValueError, ConfigError) as exc:
        return {
            "tier": tier, "seed": seed, "built": False, "success": False, "status": "refused",
            "reasons": [str(exc)], "refusals": refusals, "blocks": None, "kpis": {},
            "placed_ok": 0, "required": None, "score": None, "design": None,
        }  # fmt: skip
    path = save_design(out / "design.yaml", design)
    row = run_one(
        "castle", "qp", seed, out_root, perception_s, planning_s, design=str(path),
        out=str(out / "run"),
    )  # fmt: skip
    row.update(
        tier=tier,
        built=True,
        refusals=refusals,
        blocks=len(design.design),
        design=design.model_dump(by_alias=True, mode="json"),
    )
    row["kpis"].setdefault("wall_s", time.perf_counter() - t0)
    return row


def failed_row(job: tuple, reason: str, tb: str | None = None) -> dict:
    tier, seed = job[:2]
    return {
        "tier": tier, "seed": seed, "built": True, "success": False, "status": "failed",
        "reasons": [reason], "traceback": tb, "refusals": [], "blocks": None, "kpis": {},
        "placed_ok": 0, "required": None, "score": None, "design": None,
    }  # fmt: skip


def summarise(rows: list[dict]) -> dict:
    """One tier's figures (module docstring)."""
    rows = sorted(rows, key=lambda r: r["seed"])
    built = [r for r in rows if r["built"]]
    ok = [r for r in built if r["success"]]
    refusals = [x for r in rows for x in r["refusals"]]
    n = len(built)
    return {
        "designs": n,
        "refused": len(refusals),
        "refusals": [{"reason": x, "names_block": "design[" in x} for x in refusals],
        "no_valid_design": [r["seed"] for r in rows if not r["built"]],
        "success_rate": len(ok) / n if n else None,
        "success_ci95": rate(len(ok), n)["ci95"],
        "placed_ok_rate": _mean(
            (r["placed_ok"] or 0) / r["required"] if r.get("required") else 0.0 for r in built
        ),
        "sim_s_per_block": _mean(
            r["kpis"].get("total_sim_s") / r["blocks"]
            for r in built
            if r["blocks"] and r["kpis"].get("total_sim_s") is not None
        ),
        "false_success": sum(false_success(r) for r in built),
        "blocks": _mean(r["blocks"] for r in built),
        "mean_wall_s": _mean(r["kpis"].get("wall_s") for r in built),
        "failures": failure_list(rows),
        "per_run": [
            {
                "seed": r["seed"],
                "status": r["status"],
                "success": r["success"],
                "blocks": r["blocks"],
                "placed_ok": r["placed_ok"],
                "required": r["required"],
                "total_sim_s": r["kpis"].get("total_sim_s"),
                "wall_s": r["kpis"].get("wall_s"),
                "max_pos_err_mm": (r["score"] or {}).get("max_pos_err_mm"),
                "max_yaw_err_deg": (r["score"] or {}).get("max_yaw_err_deg"),
                "collisions": (r["score"] or {}).get("collisions"),
                "refused_candidates": len(r["refusals"]),
                "design": r["design"],
                **({"traceback": r["traceback"]} if r.get("traceback") else {}),
            }
            for r in rows
        ],
    }


def build_result(rows, tiers, args_dict, total, t0, prov) -> dict:
    result: dict = {t: summarise([r for r in rows if r["tier"] == t]) for t in tiers}
    result = {t: s for t, s in result.items() if s["per_run"]}
    result["machine"] = machine_info() | {"wall_s": time.perf_counter() - t0}
    result["args"] = args_dict
    result["provenance"] = prov
    result["progress"] = {"done": len(rows), "total": total, "complete": len(rows) == total}
    return result


def markdown_table(result: dict, tiers) -> str:
    head = (
        "| tier | designs | blocks (mean) | refused candidates | success | 95 % CI | placed ok "
        "| sim s / block | false success | wall s | target |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for t in tiers:
        s = result.get(t)
        if s is None or not s["designs"]:
            continue
        ci = s["success_ci95"]
        lines.append(
            f"| {t} | {s['designs']} | {_fmt(s['blocks'])} | {s['refused']} "
            f"| {_fmt(100 * s['success_rate'], '.0f', '%')} "
            f"| {100 * ci[0]:.0f}-{100 * ci[1]:.0f} % "
            f"| {_fmt(100 * s['placed_ok_rate'], '.0f', '%')} | {_fmt(s['sim_s_per_block'])} "
            f"| {s['false_success']} | {_fmt(s['mean_wall_s'])} "
            f"| >= {100 * TARGET[t]:.0f} %, <= {SIM_S_PER_BLOCK_TARGET:.0f} s/block, 0 false |"
        )
    return "\n".join(lines) + "\n"


def draw_grid(result: dict, tiers, png: Path) -> None:
    """Every built design drawn (:func:`qpcastle.design.draw.draw_design`), titled with its
    tier, seed and outcome (green: success; red: not)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from qpcastle.design import DesignFile
    from qpcastle.design.draw import draw_design

    runs = [(t, r) for t in tiers if t in result for r in result[t]["per_run"] if r["design"]]
    if not runs:
        return
    cols = min(6, len(runs))
    rows = math.ceil(len(runs) / cols)
    fig = plt.figure(figsize=(3.2 * cols, 3.0 * rows))
    for k, (t, r) in enumerate(runs):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        outcome = (
            f"ok, {r['total_sim_s']:.0f} s"
            if r["success"]
            else f"{r['placed_ok']}/{r['required']} placed"
        )
        draw_design(DesignFile.model_validate(r["design"]), png, f"{t} seed {r['seed']}", ax=ax)
        ax.set_title(f"{t} seed {r['seed']}: {outcome}", fontsize=8,
                     color="tab:green" if r["success"] else "tab:red")  # fmt: skip
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.set_zlabel("")
        ax.tick_params(labelsize=5)
    fig.tight_layout()
    save_figure(fig, png, dpi=60)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--tiers",
        type=lambda v: _csv(v, TIERS, "tier"),
        default=list(TIERS),
        help=f"comma-separated subset of {','.join(TIERS)} (default: all)",
    )
    p.add_argument("--designs", type=int, default=5, help="design seeds per tier")
    p.add_argument("--seed-offset", type=int, default=0, help="first design seed")
    p.add_argument(
        "--perception-s",
        type=float,
        default=None,
        help="fixed perception charge per frame (s; default: measured)",
    )
    p.add_argument(
        "--planning-s",
        type=float,
        default=None,
        help="fixed planning charge per arm command (s; default: measured)",
    )
    add_sweep_args(p, DEFAULT_JSON)
    p.add_argument("--png", type=Path, default=None, help="default: the JSON path with .png")
    args = p.parse_args(argv)
    if args.designs < 1 or args.seed_offset < 0 or args.workers < 1:
        p.error("--designs and --workers must be >= 1 and --seed-offset >= 0")
    md_path = args.md or args.json.with_suffix(".md")
    png_path = args.png or args.json.with_suffix(".png")
    seeds = list(range(args.seed_offset, args.seed_offset + args.designs))
    # the largest designs first: the sweep ends on short runs
    jobs = [(t, s) for t in reversed(args.tiers) for s in seeds]
    args_dict = {
        "tiers": args.tiers,
        "designs": args.designs,
        "seed_offset": args.seed_offset,
        "workers": args.workers,
        "perception_s": args.perception_s,
        "planning_s": args.planning_s,
        "argv": sys.argv[1:] if argv is None else list(argv),
    }
    prov = provenance(seeds, args_dict["argv"])
    t0 = time.perf_counter()
    rows: list[dict] = []
    out_root, tmp = runs_folder(args.keep_runs, "design_suite-")
    print(
        f"design suite: {len(jobs)} designs ({', '.join(args.tiers)} x seeds "
        f"{seeds[0]}..{seeds[-1]}) on {args.workers} workers",
        file=sys.stderr,
    )

    def on_row(job: tuple, row: dict) -> None:
        rows.append(row)
        tier, seed = job[:2]
        print(
            f"[{len(rows):3d}/{len(jobs)} {eta(len(rows), len(jobs), t0)}] {tier} seed {seed:<5} "
            f"{row['blocks'] or '-':>2} blocks {row['status']:<8} placed_ok "
            f"{row['placed_ok']}/{row['required']} sim {_fmt(row['kpis'].get('total_sim_s'))} s "
            f"wall {_fmt(row['kpis'].get('wall_s'))} s, {len(row['refusals'])} refused"
            + ("" if row["success"] else f"  {'; '.join(row['reasons'])[:200]}"),
            file=sys.stderr,
        )
        write_json_atomic(args.json, build_result(rows, args.tiers, args_dict, len(jobs), t0, prov))

    interrupted = False
    try:
        sweep(
            "design_suite:run_design",
            [(t, s, out_root, args.perception_s, args.planning_s) for t, s in jobs],
            args.workers,
            failed_row,
            on_row,
            address=args.address,
            setup_ref="design_suite:warm_up",
        )
    except KeyboardInterrupt:
        interrupted = True
        print("interrupted: writing what finished", file=sys.stderr)
    finally:
        if tmp is not None:
            tmp.cleanup()
    result = build_result(rows, args.tiers, args_dict, len(jobs), t0, prov)
    write_json_atomic(args.json, result)
    table = markdown_table(result, args.tiers)
    commit = (prov["git_commit"] or "unknown")[:10] + (" (dirty)" if prov["git_dirty"] else "")
    write_text_atomic(
        md_path,
        f"# Design suite\n\n{len(rows)}/{len(jobs)} designs, seeds {seeds[0]}..{seeds[-1]}, "
        f"{args.workers} workers, commit {commit}, {prov['date']}; qp solver; sim s: the "
        f"robot's clock.\n\n{table}",
    )
    draw_grid(result, args.tiers, png_path)
    print(table, end="")
    print(f"wrote {args.json}, {md_path} and {png_path}", file=sys.stderr)
    return 130 if interrupted else 0


if __name__ == "__main__":
    sys.exit(main())
