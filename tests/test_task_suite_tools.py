"""benchmarks/compare_suites.py and task_suite's outcome counts, on hand-written dicts (fast)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

import compare_suites  # noqa: E402
import task_suite  # noqa: E402


def _report(status, placed_ok, required, collisions, **kpis) -> dict:
    score = None if placed_ok is None else {
        "placed_ok": placed_ok, "required": required, "collisions": collisions
    }  # fmt: skip
    return {"status": status, "score": score, "kpis": kpis}


def test_outcome_counts():
    reports = [
        _report("success", 5, 5, 0),  # clean success
        _report("success", 5, 5, 3),  # success with arm contacts
        _report("success", 4, 5, 0),  # false success: ground truth placed 4 of 5
        _report("failed", 3, 5, 0),  # an honest failure
        _report("failed", None, None, None),  # an exception in the worker: no score
        _report("success", 5, 5, None),  # contacts not counted: not clean
    ]
    c = task_suite.outcome_counts(reports)
    assert c == {
        "successes": 3,
        "clean_successes": 1,
        "clean_success_rate": pytest.approx(1 / 6),
        "false_success": 1,
    }
    assert [task_suite.false_success(r) for r in reports] == [0, 0, 1, 0, 0, 0]
    assert task_suite.outcome_counts([])["clean_success_rate"] is None


def test_summarise_adds_fields_and_keeps_old_keys():
    rows = []
    for seed, (rep, planning) in enumerate(
        [(_report("success", 1, 1, 0), 0.5), (_report("success", 0, 1, 2), 1.5)]
    ):
        rep["kpis"] = {"total_sim_s": 4.0 + seed, "planning_s": planning}
        rows.append(
            rep
            | {
                "seed": seed,
                "success": task_suite.gt_success(rep),
                "placed_ok": rep["score"]["placed_ok"],
                "required": 1,
                "reasons": [],
            }
        )
    s = task_suite.summarise(rows)
    assert s["successes"] == 1 and s["success_rate"] == 0.5 and s["collisions"] == 2
    assert s["clean_successes"] == 1 and s["clean_success_rate"] == 0.5
    assert s["false_success"] == 1
    assert s["mean_planning_s"] == pytest.approx(1.0)
    assert [r["false_success"] for r in s["per_run"]] == [False, True]
    for r in rows:
        del r["kpis"]["planning_s"]
    assert task_suite.summarise(rows)["mean_planning_s"] is None
    table = task_suite.markdown_table({"single": {"qp": s}}, ["single"], ["qp"])
    assert "| single | qp | 2 | 1/2 (50%) | 1/2 (50%) | 1 |" in table


DEV = {
    "towers": {
        "qp": {
            "runs": 50,
            "successes": 49,
            "clean_successes": 46,
            "false_success": 1,
            "mean_total_sim_s": 56.54,
            "mean_planning_s": 1.234,
        }
    },
    "castle": {
        "qp": {
            "runs": 50,
            "successes": 48,
            "clean_successes": 47,
            "false_success": 0,
            "mean_total_sim_s": 84.86,
            "mean_planning_s": 2.5,
        }
    },
    "args": {"seeds": 50, "seed_offset": 100},
    "provenance": {
        "git_commit": "0123456789abcdef0123456789abcdef01234567",
        "git_dirty": False,
        "seeds": {"first": 100, "last": 149, "count": 50},
        "date": "2026-01-02T03:04:05+00:00",
    },
    "progress": {"done": 100, "total": 100, "complete": True},
}

# Written before the new keys: clean and false successes from per_run, seeds from args.
HELD_OUT = {
    "towers": {
        "qp": {
            "runs": 4,
            "successes": 2,
            "mean_total_sim_s": 60.04,
            "per_run": [
                {"seed": 1000, "status": "success", "success": True, "collisions": 0},
                {"seed": 1001, "status": "success", "success": True, "collisions": 2},
                {"seed": 1002, "status": "success", "success": False, "collisions": 0},
                {"seed": 1003, "status": "failed", "success": False, "collisions": 0},
            ],
        }
    },
    "args": {"seeds": 4, "seed_offset": 1000},
    "progress": {"done": 4, "total": 4, "complete": True},
}


def test_compare_table():
    text = compare_suites.compare(DEV, HELD_OUT, ("dev", "held-out"), ("dev.json", "ho.json"))
    assert "commit 0123456789, seeds 100..149 (50), 2026-01-02T03:04:05+00:00" in text
    assert "**held-out** (`ho.json`): commit unknown, seeds 1000..1003 (4)" in text
    assert "| success dev | success held-out | clean success dev |" in text
    assert (
        "| towers | qp | 49/50 (98%) | 2/4 (50%) | 46/50 (92%) | 1/4 (25%) | 1 | 1 "
        "| 56.5 | 60.0 | 1.23 | - |"
    ) in text
    assert "| castle | qp | 48/50 (96%) | - | 47/50 (94%) | - | 0 | - | 84.9 | - | 2.50 | - |" in (
        text
    )


def test_compare_main_writes_md(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(DEV | {"provenance": DEV["provenance"] | {"git_dirty": True}}))
    b.write_text(json.dumps(HELD_OUT))
    md = tmp_path / "out" / "cmp.md"
    assert compare_suites.main([str(a), str(b), "--labels", "dev,held-out", "--md", str(md)]) == 0
    printed = capsys.readouterr().out
    assert md.read_text() == printed
    assert "commit 0123456789 (dirty)" in printed
    assert [p.name for p in md.parent.iterdir()] == ["cmp.md"]  # no temp file left


def test_the_design_suite_reports_each_tier_with_its_refusals_and_false_successes(tmp_path):
    """design_suite's figures from hand-written rows: success over the designs built, the
    refused candidates and whether each names a block, simulated seconds per block, false
    successes by ground truth; the table and the grid of designs are written."""
    import design_suite

    design = {"tier": "T1", "seed": 1, "design": [
        {"class": "X2-Y2-Z2", "x": 0.7, "y": 0.62, "z": 0.0, "yaw_deg": 0.0},
        {"class": "X1-Y1-Z2", "x": 0.684, "y": 0.604, "z": 0.0375, "yaw_deg": 0.0},
    ]}  # fmt: skip

    def row(seed, status, placed_ok, sim_s, refusals=()):
        return {
            "tier": "T1", "seed": seed, "built": True, "status": status,
            "success": status == "success" and placed_ok == 2, "placed_ok": placed_ok,
            "required": 2, "blocks": 2, "kpis": {"total_sim_s": sim_s, "wall_s": 10.0},
            "score": {"placed_ok": placed_ok, "required": 2}, "reasons": [],
            "refusals": list(refusals), "design": design,
        }  # fmt: skip

    rows = [
        row(1, "success", 2, 20.0, ["d: field 'design[1]': its centre of mass over the studs"]),
        row(2, "success", 1, 30.0),  # reported a success, ground truth has one block off
        row(3, "failed", 0, 40.0),
    ]
    s = design_suite.summarise(rows)
    assert s["designs"] == 3 and s["refused"] == 1
    assert s["refusals"][0]["names_block"]
    assert s["success_rate"] == pytest.approx(1 / 3)
    assert s["false_success"] == 1
    assert s["placed_ok_rate"] == pytest.approx(0.5)
    assert s["sim_s_per_block"] == pytest.approx(15.0)
    result = {"T1": s}
    assert "| T1 | 3 |" in design_suite.markdown_table(result, ["T1"])
    png = tmp_path / "grid.png"
    design_suite.draw_grid(result, ["T1"], png)
    assert png.stat().st_size > 10_000
