"""What ``--record`` costs: castle runs with and without a Rerun recording, side by side in one
process, and the recording's size.

Each seed runs twice in turn (without, then with ``--record``; the order swaps every seed),
with fixed perception and planning charges (``--perception-s``, ``--planning-s``) so that both
runs of a seed are the same simulated run and only the wall time differs; no video in either.
Writes JSON (per run: wall s, simulated s, the recording's MB and its entities; the summary:
mean wall without and with, their ratio, the largest recording) and a Markdown table.

    python benchmarks/record_cost.py --seeds 3 --seed-offset 100 \
        --json benchmarks/results/record_cost.json

Targets (issue 32): a castle run with ``--record`` costs at most 15 % more wall time; the
recording of an eight-block castle is at most 200 MB.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import machine_info, provenance, write_json_atomic, write_text_atomic  # noqa: E402


def _run(config: str, seed: int, out: Path, record: Path | None, perception_s: float) -> dict:
    from qpcastle.run import RunOptions, run_task

    t0 = time.perf_counter()
    rep, _ = run_task(
        RunOptions(
            config=config,
            seed=seed,
            out=str(out),
            video=False,
            quiet=True,
            perception_s=perception_s,
            planning_s=0.0,
            record=None if record is None else str(record),
        )
    )
    wall = time.perf_counter() - t0
    row = {
        "seed": seed,
        "record": record is not None,
        "status": rep.status,
        "wall_s": wall,
        "total_sim_s": rep.kpis.get("total_sim_s"),
    }
    if record is not None and record.exists():
        import rerun as rr

        row["recording_mb"] = record.stat().st_size / 1e6
        row["entities"] = len(rr.chunk.RrdReader(record).store().schema().entity_paths())
    return row


def _table(summary: dict, rows: list[dict]) -> str:
    lines = [
        "# What --record costs",
        "",
        f"{summary['seeds']} castle seeds from {summary['first_seed']}, fixed charges "
        f"(perception {summary['perception_s']} s a frame, no planning), no video.",
        "",
        "| seed | status | wall s without | wall s with | ratio | sim s | recording MB |",
        "|---|---|---|---|---|---|---|",
    ]
    by_seed: dict[int, dict] = {}
    for r in rows:
        by_seed.setdefault(r["seed"], {})[r["record"]] = r
    for seed, pair in sorted(by_seed.items()):
        a, b = pair[False], pair[True]
        lines.append(
            f"| {seed} | {b['status']} | {a['wall_s']:.1f} | {b['wall_s']:.1f} | "
            f"{b['wall_s'] / a['wall_s']:.3f} | {b['total_sim_s']:.1f} | "
            f"{b.get('recording_mb', float('nan')):.1f} |"
        )
    lines += [
        "",
        f"Mean wall: {summary['mean_wall_s_without']:.1f} s without, "
        f"{summary['mean_wall_s_with']:.1f} s with (x{summary['wall_ratio']:.3f}; target <= "
        f"1.15); largest recording {summary['max_recording_mb']:.1f} MB (target <= 200).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default="config/castle.yaml")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--seed-offset", type=int, default=100)
    p.add_argument("--perception-s", type=float, default=0.5)
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/record_cost.json"))
    args = p.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    seeds = list(range(args.seed_offset, args.seed_offset + args.seeds))
    rows: list[dict] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="record_cost-") as tmp:
        for k, seed in enumerate(seeds):
            order = (False, True) if k % 2 == 0 else (True, False)
            for rec in order:
                out = Path(tmp) / f"s{seed}-{'rec' if rec else 'plain'}"
                rrd = out / "run.rrd" if rec else None
                rows.append(_run(args.config, seed, out, rrd, args.perception_s))
                r = rows[-1]
                print(
                    f"[{len(rows):2d}/{2 * len(seeds)} {time.perf_counter() - t0:6.0f} s] seed "
                    f"{seed} {'with' if rec else 'without'} --record: {r['status']}, wall "
                    f"{r['wall_s']:.1f} s, sim {r['total_sim_s']:.1f} s"
                    + (f", {r['recording_mb']:.1f} MB" if rec else ""),
                    file=sys.stderr,
                )

    def mean(xs):
        xs = list(xs)
        return sum(xs) / len(xs)

    without = mean(r["wall_s"] for r in rows if not r["record"])
    with_ = mean(r["wall_s"] for r in rows if r["record"])
    summary = {
        "config": args.config,
        "seeds": len(seeds),
        "first_seed": seeds[0],
        "perception_s": args.perception_s,
        "mean_wall_s_without": without,
        "mean_wall_s_with": with_,
        "wall_ratio": with_ / without,
        "max_recording_mb": max(r.get("recording_mb", 0.0) for r in rows),
        "same_sim_time": all(
            abs(a["total_sim_s"] - b["total_sim_s"]) < 1e-6
            for a in rows
            for b in rows
            if a["seed"] == b["seed"] and a["record"] != b["record"]
        ),
    }
    data = {
        "summary": summary,
        "runs": rows,
        "machine": machine_info(),
        "provenance": provenance(seeds, sys.argv),
    }
    write_json_atomic(args.json, data)
    write_text_atomic(args.json.with_suffix(".md"), _table(summary, rows))
    print(_table(summary, rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
