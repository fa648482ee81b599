"""The benchmarks' sweep engine (Ray) and statistics: intervals, a killed worker, a real sweep."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
sys.path.insert(0, str(BENCH))

import stats  # noqa: E402


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        (0, 10, 0.0, 0.27753),
        (10, 10, 0.72247, 1.0),
        (49, 50, 0.89504, 0.99646),
        (5, 10, 0.23659, 0.76341),
    ],
)
def test_wilson_interval_matches_known_values(k, n, lo, hi):
    got = stats.wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)
    assert got[0] <= k / n <= got[1]


def test_wilson_interval_refuses_impossible_counts_and_has_none_for_no_runs():
    assert stats.wilson_interval(0, 0) is None
    with pytest.raises(ValueError, match="0 <= k <= n"):
        stats.wilson_interval(3, 2)


def test_time_stats_count_missing_values_apart():
    s = stats.time_stats([1.0, 2.0, 3.0, None, 10.0])
    assert s["n"] == 4 and s["n_missing"] == 1
    assert s["mean"] == pytest.approx(4.0) and s["median"] == pytest.approx(2.5)
    assert 3.0 < s["p95"] <= 10.0
    assert stats.time_stats([None])["mean"] is None


ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def local_ray():
    import engine

    engine._init_ray(2, None)
    yield
    ray.shutdown()


def test_a_worker_killed_mid_sweep_is_a_failed_job_and_the_sweep_completes(local_ray):
    """Six jobs of 1.5 s on two actors; one actor's process is killed 0.5 s in: its job
    comes back as a failed row naming the dead worker, a new actor takes the rest, and every
    job has a row."""
    import engine

    def kill_one(pids):
        threading.Timer(0.5, os.kill, (pids[0], signal.SIGKILL)).start()

    def failed(job, reason, tb):
        return {"failed": True, "reason": reason}

    rows = engine.sweep("time:sleep", [(1.5,)] * 6, 2, failed, on_start=kill_one)
    assert len(rows) == 6
    dead = [r for r in rows if r is not None]
    assert len(dead) == 1 and dead[0]["reason"].startswith("worker died")


def test_a_two_seed_single_sweep_on_ray_writes_rates_intervals_and_provenance(tmp_path):
    """task_suite.py, single, seeds 0-1, qp, two Ray workers: every run recorded, the
    success rate inside its Wilson interval, times summarised, provenance filled in."""
    out = tmp_path / "suite.json"
    cmd = [sys.executable, str(BENCH / "task_suite.py"), "--tasks", "single", "--ik", "qp"]
    cmd += ["--seeds", "2", "--workers", "2", "--json", str(out), "--perception-s", "0.5"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    res = json.loads(out.read_text())
    s = res["single"]["qp"]
    assert s["runs"] == 2 and res["progress"]["complete"]
    lo, hi = s["success_ci95"]
    assert lo <= s["success_rate"] <= hi
    assert s["times"]["total_sim_s"]["all"]["n"] == 2
    assert s["times"]["total_sim_s"]["all"]["median"] > 0.0
    prov = res["provenance"]
    assert prov["seeds"] == {"first": 0, "last": 1, "count": 2}
    assert prov["git_commit"] and prov["cpu_count"] >= 1 and prov["date"]
    assert "task_suite.py" in prov["command"]


def test_the_readme_result_tables_are_the_ones_the_results_give():
    """README.md's tables between the results markers are what readme_tables.py generates
    from benchmarks/results/*.json (no figure typed by hand)."""
    import readme_tables

    assert readme_tables.main(["--check"]) == 0


def test_a_task_table_gives_each_rate_with_its_wilson_interval():
    """A suite file without recorded intervals (older files) gets them computed: 49 of 50 is
    98 % with the interval 89.5-99.6 %."""
    import readme_tables

    summary = {"runs": 50, "successes": 49, "clean_successes": 47, "false_success": 0}
    summary["per_run"] = [{"total_sim_s": 20.0 + i} for i in range(50)]
    rows = readme_tables.task_table({"towers": {"qp": summary}}, None)
    line = next(r for r in rows if r.startswith("| towers | dev"))
    assert "49/50 (98 %, 90-100)" in line and "| 47/50 | 0 |" in line
    assert "44.5 / 44.5 / 66.5" in line  # mean / median / p95 of 20..69 s


def test_the_timing_benchmark_runs_its_quick_move_set(tmp_path):
    """traj_compare.py --quick (6 s): the tasks' moves built from the path library, each timed
    by each law (TOPP-RA too where it is installed); the ruckig timing keeps the limits
    (ratios at most 1); the pick and place sequences blended keep them too, are no longer than
    stopped at every waypoint, and take the pick's slow descent at most at 0.15 m/s."""
    out = tmp_path / "traj.json"
    cmd = [sys.executable, str(BENCH / "traj_compare.py"), "--quick", "--json", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    res = json.loads(out.read_text())
    r = res["ruckig"]
    assert r["paths"] >= 10
    assert max(r["max_vel_ratio"], r["max_acc_ratio"], r["max_jerk_ratio"]) <= 1.0 + 1e-6
    seq = res["_details"]["sequences"]["all"]
    assert seq["sequences"] >= 3
    assert max(seq["max_vel_ratio"], seq["max_acc_ratio"], seq["max_jerk_ratio"]) <= 1.0 + 1e-6
    assert seq["blended_s"] < seq["stopped_s"]
    assert seq["zone_peak_speed_m_s"] <= 0.15 * 1.01
    assert seq["max_path_dev_mm"] < 1.0
