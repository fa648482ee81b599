"""IK benchmark: global solve rate and speed (TRAC-IK's protocol), and path tracking through the
singular zones.

    python benchmarks/ik_compare.py [--quick] --json PATH

Global: random reachable configurations (fixed seed) -> FK -> solve from the mid-limits
configuration, 5 ms budget per query, failures counted at their full time.  A query is solved
when every component of the position error (m) and of the world-axes rotation vector (rad) is
within 1e-5 (TRAC-IK's per-component criterion), checked with our Pinocchio FK for every row.
Tracking: the paths of ``tracking_paths.py`` at the control rate; per sample violations of the
keep-outs, the joint limits and arm-table/box contact, tracking errors, time per step.
Writes JSON (atomically) and prints a table.

``--n 1000 10000`` runs the global benchmark at each sample size (``global_by_n``; ``global``
is the largest); ``--busy-other-core`` pins this process to one core and keeps the other busy
with a single-threaded matrix-product loop for the whole run, so that the step times are those
of a loaded machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import machine_info, provenance, save_figure, write_json_atomic  # noqa: E402
from tracking_paths import make_paths  # noqa: E402

from qpcastle.ik import load_ik_settings, make_solver, pose_error  # noqa: E402
from qpcastle.model import RobotModel  # noqa: E402

TOL = 1e-5
BUDGET_S = 0.005


def _stats(times_s: list[float], ok: list[bool]) -> dict:
    t = np.array(times_s) * 1e6
    return {
        "solve_rate": float(np.mean(ok)) if ok else 0.0,
        "mean_us": float(t.mean()),
        "median_us": float(np.median(t)),
        "p99_us": float(np.percentile(t, 99)),
        "n": len(ok),
    }


def _errors(robot, q, T) -> tuple[float, float]:
    """(largest position component error m, largest rotation-vector component rad): TRAC-IK's
    per-component criterion; inf for no answer."""
    if q is None or not np.all(np.isfinite(q)):
        return np.inf, np.inf
    T_q = robot.fk(np.asarray(q, dtype=float))
    dp = np.abs(T.translation - T_q.translation).max()
    dw = np.abs(T_q.rotation @ pin.log3(T_q.rotation.T @ T.rotation)).max()
    return float(dp), float(dw)


def _ok(robot, q, T) -> bool:
    """Solved under TRAC-IK's definition: every twist component within TOL."""
    dp, dw = _errors(robot, q, T)
    return dp <= TOL and dw <= TOL


def _progress(name: str, i: int, n: int) -> None:
    if i % max(1, n // 10) == 0 or i == n:
        print(f"  {name}: {i}/{n}", end="\r", flush=True, file=sys.stderr)


# ----------------------------------------------------------------------------------------
# Global solving
# ----------------------------------------------------------------------------------------
def bench_global(robot: RobotModel, n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    Q = robot.random_configurations(n, rng)
    targets = [robot.fk(q) for q in Q]
    q_mid = robot.limits.mid
    out: dict = {}

    # analytic: timed per call (median and p99 measured), and batched over all poses (the
    # batch's mean time per pose, apart)
    analytic = make_solver("analytic", robot)
    H = np.stack([T.homogeneous for T in targets])
    analytic.solve_batch(H[:10], q_mid)  # warm-up
    t0 = time.perf_counter()
    Qc, okc = analytic.solve_batch(H, q_mid)
    dt = (time.perf_counter() - t0) / n
    ok = [bool(o) and _ok(robot, q, T) for q, o, T in zip(Qc, okc, targets, strict=True)]
    per_call, ok_call = [], []
    for T in targets:
        t1 = time.perf_counter()
        res = analytic.solve(T, q_mid)
        per_call.append(time.perf_counter() - t1)
        ok_call.append(bool(res.success) and _ok(robot, res.q, T))
    Qall, valid = analytic.solve_all(H)
    worst = 0.0
    for T, Qs, vs in zip(targets, Qall, valid, strict=True):
        for q in Qs[vs]:
            worst = max(worst, np.abs(robot.fk(q).homogeneous - T.homogeneous).max())
    out["analytic"] = _stats(per_call, ok_call) | {
        "batched_mean_us": dt * 1e6,
        "batched_solve_rate": float(np.mean(ok)),
        "max_solution_err": float(worst),
        "mean_solutions": float(valid.sum(axis=1).mean()),
    }
    print(
        f"  analytic: {np.median(per_call) * 1e6:.2f} us per call (median), {dt * 1e6:.2f} us/pose"
        f" batched, max error of any returned solution {worst:.1e}",
        file=sys.stderr,
    )

    # iterative solvers of ours
    for name in ("dls", "dls_restarts", "qp"):
        solver = make_solver(name, robot)
        times, oks = [], []
        for i, T in enumerate(targets):
            t0 = time.perf_counter()
            res = solver.solve(T, q_mid, time_budget_s=BUDGET_S)
            times.append(time.perf_counter() - t0)
            oks.append(bool(res.success) and _ok(robot, res.q, T))
            _progress(name, i + 1, n)
        out[name] = _stats(times, oks)
        print(f"  {name}: {out[name]['solve_rate'] * 100:.2f} %            ", file=sys.stderr)

    # peers
    out.update(_peers_global(robot, targets, q_mid))
    return out


def _peers_global(robot: RobotModel, targets: list, q_mid: np.ndarray) -> dict:
    out = {}
    n = len(targets)
    # TRAC-IK on base_link -> tcp of the same URDF; targets in the base_link frame.
    try:
        from trac_ik import TracIK
    except ImportError:
        TracIK = None
    if TracIK is not None:
        tik = TracIK(
            "base_link",
            "tcp",
            str(robot.urdf_path),
            timeout=BUDGET_S,
            epsilon=TOL,
            solver_type="Speed",
        )
        Tinv = robot.T_world_base.inverse()
        times, oks = [], []
        for i, T in enumerate(targets):
            Tb = Tinv * T
            t0 = time.perf_counter()
            q = tik.ik(Tb.translation, Tb.rotation, q_mid)
            times.append(time.perf_counter() - t0)
            oks.append(_ok(robot, q, T))
            _progress("trac_ik", i + 1, n)
        out["trac_ik"] = _stats(times, oks)
        print(f"  trac_ik: {out['trac_ik']['solve_rate'] * 100:.2f} %          ", file=sys.stderr)
    # ur_analytic_ik (C++ closed form) on T_base_tool0, the closest solution to the seed.
    try:
        import ur_analytic_ik
    except ImportError:
        ur_analytic_ik = None
    if ur_analytic_ik is not None:
        T_b = robot.T_world_dhbase.inverse()
        T_tcp_tool0 = robot.T_tool0_tcp.inverse()
        flange = [np.ascontiguousarray((T_b * T * T_tcp_tool0).homogeneous) for T in targets]
        ik = ur_analytic_ik.ur5
        times, oks = [], []
        for M, T in zip(flange, targets, strict=True):
            t0 = time.perf_counter()
            sols = ik.inverse_kinematics_closest(M, *q_mid)
            times.append(time.perf_counter() - t0)
            oks.append(bool(sols) and _ok(robot, sols[0], T))
        out["ur_analytic_ik"] = _stats(times, oks)
        t0 = time.perf_counter()
        for M in flange:
            ik.inverse_kinematics(M)
        out["ur_analytic_ik"]["all_solutions_mean_us"] = (time.perf_counter() - t0) / n * 1e6
    # pink: Pinocchio QP IK, FrameTask on the tcp, iterated until the tolerance or the budget.
    try:
        import pink
        from pink.tasks import FrameTask
    except ImportError:
        pink = None
    if pink is not None:
        task = FrameTask("tcp", position_cost=1.0, orientation_cost=1.0)
        times, oks = [], []
        for i, T in enumerate(targets):
            # the configuration (its data and forward kinematics) is built outside the timed
            # part, as our solvers get their model before they are timed
            conf = pink.Configuration(robot.model, robot.model.createData(), q_mid.copy())
            t0 = time.perf_counter()
            deadline = t0 + BUDGET_S
            task.set_target(T)
            ok = False
            while time.perf_counter() < deadline:
                e = task.compute_error(conf)
                if np.linalg.norm(e[:3]) <= TOL and np.linalg.norm(e[3:]) <= TOL:
                    ok = True
                    break
                v = pink.solve_ik(
                    conf, [task], 1.0, solver="daqp", damping=1e-9, safety_break=False
                )
                conf.integrate_inplace(v, 1.0)
            times.append(time.perf_counter() - t0)
            q = np.clip(conf.q, robot.limits.lower, robot.limits.upper)
            oks.append(ok and _ok(robot, q, T))
            _progress("pink", i + 1, n)
        out["pink"] = _stats(times, oks)
        print(f"  pink: {out['pink']['solve_rate'] * 100:.2f} %            ", file=sys.stderr)
    return out


# ----------------------------------------------------------------------------------------
# Tracking
# ----------------------------------------------------------------------------------------
class ContactChecker:
    """Arm-vs-table/box contact in the MuJoCo model (signed distance below 0 = contact)."""

    def __init__(self, robot: RobotModel):
        import mujoco

        from qpcastle.model import mjcf

        self.mujoco = mujoco
        self.m = mjcf.build_arm_model(robot)
        self.d = mujoco.MjData(self.m)
        obstacles = [self.m.geom(name).id for name in mjcf.OBSTACLE_GEOMS]
        self.pairs = [(int(a), b) for a in mjcf.arm_geom_ids(self.m) for b in obstacles]
        self.qadr = [self.m.jnt_qposadr[self.m.joint(n).id] for n in robot.model.names[1:]]
        self.fromto = np.zeros(6)

    def min_distance(self, q: np.ndarray) -> float:
        self.d.qpos[self.qadr] = q
        self.mujoco.mj_kinematics(self.m, self.d)
        best = np.inf
        for g1, g2 in self.pairs:
            best = min(best, self.mujoco.mj_geomDistance(self.m, self.d, g1, g2, 0.05, self.fromto))
        return best


def _feasible(robot, analytic, path, ko, contact, min_distance, dt, velocity) -> bool:
    """The analytic branch through the path stays outside every keep-out, at least
    ``min_distance`` from the table and the box and within the joint speeds ``velocity``
    (rad/s) at the control period ``dt`` (checked every 5th sample, no branch jump)."""
    q = path.q_start
    max_move = 5 * dt * np.asarray(velocity)
    for T in path.poses[::5]:
        res = analytic.step(T, q, 1e-3)
        if not res.success or np.any(np.abs(res.q - q) > max_move):
            return False
        q = res.q
        m = robot.singularity_measures(q)
        if (
            robot.shoulder_distance(q) < ko.r_shoulder
            or abs(m.wrist) < ko.eps_wrist
            or abs(m.elbow) < ko.eps_elbow
            or contact.min_distance(q) < min_distance
        ):
            return False
    return True


def bench_tracking(robot: RobotModel, n_per_family: int, dt: float) -> tuple[dict, dict, dict]:
    """Returns (results by solver, paths by family, traces of the first shoulder, wrist and
    elbow paths by solver for the plot)."""
    settings = load_ik_settings()
    ko = settings.keepout
    analytic = make_solver("analytic", robot)
    contact = ContactChecker(robot)
    paths = make_paths(
        robot,
        analytic,
        n_per_family=n_per_family,
        dt=dt,
        clearance=contact.min_distance,
        min_clearance=settings.qp.collision_min_distance,
    )
    velocity = robot.limits.velocity * settings.qp.velocity_scale
    feasible = [
        _feasible(robot, analytic, p, ko, contact, settings.qp.collision_min_distance, dt, velocity)
        for p in paths
    ]
    out: dict = {}
    traced = {}
    for fam in ("shoulder", "wrist", "elbow"):
        idx = [i for i, p in enumerate(paths) if p.family == fam]
        if idx:
            traced[idx[0]] = fam
    traces: dict = {fam: {} for fam in traced.values()}
    for name in ("dls", "qp"):
        solver = make_solver(name, robot, settings)
        viol = {"shoulder": 0, "wrist": 0, "elbow": 0}
        depth = {"shoulder": 0.0, "wrist": 0.0, "elbow": 0.0}  # deepest inside (0: never)
        limit_v = 0
        coll_v = 0
        samples = 0
        pos_f, rot_f, pos_all, rot_all = [0.0], [0.0], [0.0], [0.0]
        step_times = []
        from_contact = 0  # samples in contact on paths that start in contact
        contact_starts = 0
        for i, (path, feas) in enumerate(zip(paths, feasible, strict=True)):
            q = path.q_start.copy()
            # a path that starts with the arm in contact is no tracking problem the solver could
            # keep clear of: its contact samples are counted apart
            starts_in_contact = contact.min_distance(q) < 0.0
            contact_starts += starts_in_contact
            trace = []
            for T in path.poses[1:]:
                t0 = time.perf_counter()
                res = solver.step(T, q, dt)
                step_times.append(time.perf_counter() - t0)
                q = res.q
                samples += 1
                m = robot.singularity_measures(q)
                h = {
                    "shoulder": robot.shoulder_distance(q) - ko.r_shoulder,
                    "wrist": abs(m.wrist) - ko.eps_wrist,
                    "elbow": abs(m.elbow) - ko.eps_elbow,
                }
                for zone, v in h.items():
                    viol[zone] += v < 0.0
                    depth[zone] = max(depth[zone], -v)
                limit_v += not robot.within_limits(q)
                touching = contact.min_distance(q) < 0.0
                if starts_in_contact:
                    from_contact += touching
                else:
                    coll_v += touching
                pe, re = pose_error(robot.fk(q), T)
                if i in traced:
                    trace.append((robot.shoulder_distance(q), abs(m.wrist), abs(m.elbow), pe))
                pos_all.append(pe)
                rot_all.append(re)
                if feas:
                    pos_f.append(pe)
                    rot_f.append(re)
            if i in traced:
                traces[traced[i]][name] = np.array(trace)
            _progress(f"tracking {name}", i + 1, len(paths))
        out[name] = {
            "paths": len(paths),
            "feasible_paths": int(sum(feasible)),
            "samples": samples,
            "keepout_violations": int(sum(viol.values())),
            "keepout_violations_by_zone": {k: int(v) for k, v in viol.items()},
            # how deep the deepest sample lies inside each zone: mm (shoulder), |sin q| (others)
            "keepout_worst_depth": {
                "shoulder_mm": float(depth["shoulder"] * 1e3),
                "wrist": float(depth["wrist"]),
                "elbow": float(depth["elbow"]),
            },
            "limit_violations": int(limit_v),
            "collision_violations": int(coll_v),
            "paths_starting_in_contact": int(contact_starts),
            "contact_samples_on_those_paths": int(from_contact),
            "max_pos_err_mm": float(max(pos_f) * 1e3),
            "max_rot_err_deg": float(np.rad2deg(max(rot_f))),
            "max_pos_err_mm_all_paths": float(max(pos_all) * 1e3),
            "max_rot_err_deg_all_paths": float(np.rad2deg(max(rot_all))),
            "mean_step_us": float(np.mean(step_times) * 1e6),
            "p99_step_us": float(np.percentile(step_times, 99) * 1e6),
        }
        print(f"  tracking {name}: done                 ", file=sys.stderr)
    families = sorted({p.family for p in paths})
    paths_info = {
        f: {
            "paths": sum(p.family == f for p in paths),
            "feasible": sum(p.family == f and ok for p, ok in zip(paths, feasible, strict=True)),
        }
        for f in families
    }
    return out, paths_info, traces


# ----------------------------------------------------------------------------------------
_BUSY_LOOP = "import numpy as np\na = np.random.rand(400, 400)\nwhile True:\n    a @ a\n"


@contextmanager
def other_core_busy(enabled: bool):
    """Pin this process to its first allowed core and keep the next one busy (a single-threaded
    numpy matrix-product loop in a child process) until the block ends.  Yields the description
    recorded in the JSON (None when not enabled)."""
    if not enabled:
        yield None
        return
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2:
        raise SystemExit("--busy-other-core: this machine has a single core to run on")
    mine, other = cores[0], cores[1]
    env = os.environ | {
        k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    }
    child = subprocess.Popen([sys.executable, "-c", _BUSY_LOOP], env=env)
    try:
        os.sched_setaffinity(child.pid, {other})
        os.sched_setaffinity(0, {mine})
        yield {
            "bench_core": mine,
            "busy_core": other,
            "load": "single-threaded 400x400 matmul loop",
        }
    finally:
        child.kill()
        child.wait()
        os.sched_setaffinity(0, set(cores))


def print_tables(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console(width=150)
    t = Table(
        title=f"Global IK: {next(iter(result['global'].values()))['n']} random poses, "
        "seed at mid-limits, tol 1e-5, 5 ms budget"
    )
    for c in ("solver", "solve rate %", "mean us", "median us", "p99 us"):
        t.add_column(c, justify="right")
    for name, r in result["global"].items():
        t.add_row(
            name,
            f"{r['solve_rate'] * 100:.2f}",
            f"{r['mean_us']:.1f}",
            f"{r['median_us']:.1f}",
            f"{r['p99_us']:.1f}",
        )
    con.print(t)
    t = Table(title="Tracking at the control rate (keep-outs: shoulder, wrist, elbow)")
    for c in (
        "solver",
        "paths (feasible)",
        "keep-out viol.",
        "worst depth s mm / w / e",
        "limit viol.",
        "collisions",
        "max err mm / deg (feasible)",
        "max err mm (all)",
        "mean / p99 step us",
    ):
        t.add_column(c, justify="right")
    for name in ("dls", "qp"):
        r = result["tracking"][name]
        t.add_row(
            name,
            f"{r['paths']} ({r['feasible_paths']})",
            "{} (s {shoulder}, w {wrist}, e {elbow})".format(
                r["keepout_violations"], **r["keepout_violations_by_zone"]
            ),
            "{shoulder_mm:.3g} / {wrist:.3g} / {elbow:.3g}".format(**r["keepout_worst_depth"]),
            str(r["limit_violations"]),
            f"{r['collision_violations']} (+{r['contact_samples_on_those_paths']} on "
            f"{r['paths_starting_in_contact']} paths starting in contact)",
            f"{r['max_pos_err_mm']:.3f} / {r['max_rot_err_deg']:.3f}",
            f"{r['max_pos_err_mm_all_paths']:.1f}",
            f"{r['mean_step_us']:.0f} / {r['p99_step_us']:.0f}",
        )
    con.print(t)


def plot(result: dict, traces: dict, ko, path: Path, dt: float) -> None:
    """Solve rate and time per solver; the keep-out measure along one path of each zone."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(13, 8.5))
    ax = axes[0, 0]
    names = list(result["global"])
    rates = [result["global"][n]["solve_rate"] * 100 for n in names]
    times = [result["global"][n]["mean_us"] for n in names]
    bars = ax.bar(names, rates, color="tab:blue")
    ax.set_ylabel("solve rate (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"Global IK, {result['global'][names[0]]['n']} poses, 5 ms budget")
    for b, t in zip(bars, times, strict=True):
        ax.text(
            b.get_x() + b.get_width() / 2,
            2,
            f"{t:.0f} us",
            ha="center",
            color="white",
            rotation=90,
            va="bottom",
        )
    ax.tick_params(axis="x", rotation=30)
    panels = [
        ("shoulder", 0, ko.r_shoulder, "wrist-centre distance from joint-1 axis (m)"),
        ("wrist", 1, ko.eps_wrist, "|sin q5|"),
        ("elbow", 2, ko.eps_elbow, "|sin q3|"),
    ]
    for ax, (fam, col, bound, label) in zip(axes.ravel()[1:], panels, strict=True):
        for name, style in (("dls", "tab:red"), ("qp", "tab:green")):
            tr = traces.get(fam, {}).get(name)
            if tr is None:
                continue
            ax.plot(np.arange(len(tr)) * dt, tr[:, col], color=style, label=name)
        ax.axhline(bound, color="k", ls="--", lw=1, label="keep-out boundary")
        ax.set_xlabel("time along the path (s)")
        ax.set_ylabel(label)
        ax.set_title(f"Tracking a path through the {fam} zone")
        ax.legend()
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="small sizes (under 60 s)")
    p.add_argument("--json", type=Path, required=True, help="where to write the JSON result")
    p.add_argument(
        "--n", type=int, nargs="+", help="global queries, one or more sizes (10000, quick 1000)"
    )
    p.add_argument("--paths-per-family", type=int, help="tracking paths per family (10, quick 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plot", type=Path, help="write a PNG: solve rates and zone traces")
    p.add_argument(
        "--busy-other-core",
        action="store_true",
        help="pin to one core and load the other for the whole run",
    )
    args = p.parse_args(argv)
    sizes = sorted(args.n or [1000 if args.quick else 10_000])
    if sizes[0] <= 0:
        p.error("--n: expected positive sample sizes")
    per_family = args.paths_per_family or (3 if args.quick else 10)
    robot = RobotModel()
    t0 = time.perf_counter()
    with other_core_busy(args.busy_other_core) as load:
        by_n = {}
        for n in sizes:
            print(f"global: {n} queries", file=sys.stderr)
            by_n[str(n)] = bench_global(robot, n, args.seed)
        print(f"tracking: {per_family * 5} paths", file=sys.stderr)
        track, paths_info, traces = bench_tracking(robot, per_family, 1.0 / 500.0)
    result = {
        "global": by_n[str(sizes[-1])],
        "global_by_n": by_n,
        # the numeric global solver against TRAC-IK at each sample size, in the same run
        "dls_restarts_minus_trac_ik": {
            n: g["dls_restarts"]["solve_rate"] - g["trac_ik"]["solve_rate"]
            for n, g in by_n.items()
            if "trac_ik" in g
        },
        "tracking": track,
        "tracking_paths": paths_info,
        "machine": machine_info()
        | {"wall_s": time.perf_counter() - t0, "quick": args.quick, "other_core_busy": load},
        "provenance": provenance(None, sys.argv[1:] if argv is None else list(argv)),
    }
    write_json_atomic(args.json, result)
    print_tables(result)
    if args.plot is not None:
        plot(result, traces, load_ik_settings().keepout, args.plot, 1.0 / 500.0)
        print(f"wrote {args.plot}")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
