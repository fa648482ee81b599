"""Trajectory benchmark: the report's constant-speed law, our ruckig path timing and TOPP-RA on
the same joint paths, under the same limits; and the pick and place sequences as the tasks run
them, blended into one move against stopped at every waypoint.

    python benchmarks/traj_compare.py [--quick] [--acceleration A --jerk J] --json PATH [--plot PNG]

Moves: the tasks' own (transfers from the spawn area to the final stand by Bézier paths that go
around the shoulder axis, vertical approaches and landings, 45-degree re-orientations, homing
joint moves) plus a fixed random set of table-top lines.  Every Cartesian move is converted once
to a JointPath with the QP IK; each timing law then times that same joint path.

Limits for every method: the UR5 speed limits and, on every joint, the acceleration and jerk
limits of config/robot.yaml (18 rad/s^2, 400 rad/s^3), or those given (the earlier reports
used 8 and 80).
Ratios are peak |value| / limit over all samples of a 1 kHz resampling (jerk: finite differences
of the acceleration); null where the method has no such limit.  Path deviation: distance of the
FK tcp position from the Cartesian polyline of the path (mm).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import machine_info, provenance, save_figure, write_json_atomic  # noqa: E402
from tracking_paths import Q_HOME  # noqa: E402

from qpcastle.ik import make_solver  # noqa: E402
from qpcastle.ik.settings import load_ik_settings  # noqa: E402
from qpcastle.model import RobotModel  # noqa: E402
from qpcastle.model.robot import load_robot_settings  # noqa: E402
from qpcastle.supervisor.skills.settings import SkillSettings  # noqa: E402
from qpcastle.traj import JointPath, KinematicLimits  # noqa: E402
from qpcastle.traj import paths as P  # noqa: E402
from qpcastle.traj import task_paths as TP  # noqa: E402
from qpcastle.traj.convert import to_joint_path  # noqa: E402
from qpcastle.traj.settings import load_traj_settings  # noqa: E402
from qpcastle.traj.timing import (  # noqa: E402
    SpeedZone,
    constant_speed,
    limit_ratios,
    ruckig_joint_move,
    ruckig_path,
)

EVAL_HZ = 1000.0

#: Final-stand places of facts.md section 2 (x, y), yaw pi/2.
STAND = [
    (0.9655, 0.774),
    (0.885, 0.774),
    (0.79, 0.774),
    (0.69, 0.774),
    (0.947, 0.708),
    (0.83, 0.708),
    (0.69, 0.708),
    (0.91, 0.65),
    (0.72, 0.65),
    (0.947, 0.575),
    (0.85, 0.575),
]


class Move:
    """One benchmark move: a joint path (and its Cartesian samples) and the report's speed."""

    def __init__(self, name: str, kind: str, path: JointPath, v_const: float):
        self.name, self.kind, self.path, self.v_const = name, kind, path, v_const


def _spawn_point(rng, robot, r_min=0.40):
    axis = robot.shoulder_axis[0][:2]
    while True:
        p = rng.uniform([0.04, 0.23], [0.96, 0.76])
        if np.linalg.norm(p - axis) >= r_min and not (p[0] > 0.6 and p[1] > 0.5):
            return p


def make_moves(robot, n_random: int, n_task: int, seed: int = 11) -> list[Move]:
    """The fixed move set: ``n_task`` of each task move kind and ``n_random`` random lines."""
    rng = np.random.default_rng(seed)
    settings = load_traj_settings()
    cs = settings.constant_speed
    qp = make_solver("qp", robot)
    analytic = make_solver("analytic", robot)
    top = robot.workcell.table.top_z
    q_home = Q_HOME
    moves: list[Move] = []

    def seed_q(T):
        res = analytic.solve(T, q_home)
        return res.q if res.success else None

    def add(name, kind, cart, v):
        q0 = seed_q(cart.pose(0.0))
        if q0 is None:
            return False
        try:
            jp = to_joint_path(cart, qp, q0, settings.path)
        except ValueError as exc:  # infeasible under the keep-outs: not a benchmark move
            print(f"  skipped {name}: {exc}", file=sys.stderr)
            return False
        moves.append(Move(name, kind, jp, v))
        return True

    k = attempt = 0
    while (
        k < n_task and attempt < 10 * n_task
    ):  # transfer: spawn point -> stand place, around the base when needed
        a = _spawn_point(rng, robot)
        b = STAND[(k + attempt) % len(STAND)]
        attempt += 1
        T0 = P.grasp_pose(a[0], a[1], top + 0.15, rng.uniform(-np.pi / 2, np.pi / 2))
        T1 = P.grasp_pose(b[0], b[1], top + 0.15, np.pi / 2)
        k += add(f"transfer_{k}", "transfer", TP.transfer_path(robot, T0, T1), cs.v_transfer)
    k = 0
    while k < n_task:  # approach (descend 0.15 m to a grasp) and landing at a stand place
        a = _spawn_point(rng, robot)
        T = P.grasp_pose(a[0], a[1], top + 0.03, rng.uniform(-np.pi / 2, np.pi / 2))
        k += add(f"approach_{k}", "approach", TP.approach_path(T, 0.15), cs.v_approach)
    k = attempt = 0
    while k < n_task and attempt < 10 * n_task:
        b = STAND[(3 * k + attempt) % len(STAND)]
        attempt += 1
        T = P.grasp_pose(b[0], b[1], top + 0.03, np.pi / 2)
        k += add(f"landing_{k}", "landing", TP.approach_path(T, 0.15), cs.v_landing)
    k = 0
    while k < n_task:  # re-orientation: from a 45-degree grasp, rotate 90 degrees while lifting
        a = _spawn_point(rng, robot, 0.45)
        yaw = rng.uniform(-np.pi / 2, np.pi / 2)
        g = P.grasp_pose(a[0], a[1], top + 0.04, yaw)
        tilt = pin.SE3(pin.rpy.rpyToMatrix(np.deg2rad(45.0), 0.0, 0.0), np.zeros(3))
        T0 = g * tilt
        T1 = pin.SE3(
            T0.rotation @ pin.rpy.rpyToMatrix(np.deg2rad(-90.0), 0.0, 0.0),
            T0.translation + np.array([0.0, 0.0, 0.08]),
        )
        k += add(f"reorient_{k}", "reorient", P.LinePath(T0, T1), cs.v_approach)
    k = 0
    while k < n_random:  # random table-top lines, far enough from the axis
        a, b = _spawn_point(rng, robot, 0.35), _spawn_point(rng, robot, 0.35)
        if np.linalg.norm(a - b) < 0.1:
            continue
        z = top + rng.uniform(0.05, 0.3, size=2)
        T0 = P.grasp_pose(a[0], a[1], z[0], rng.uniform(-np.pi / 2, np.pi / 2))
        T1 = P.grasp_pose(b[0], b[1], z[1], rng.uniform(-np.pi / 2, np.pi / 2))
        k += add(f"random_{k}", "random", TP.transfer_path(robot, T0, T1), cs.v_transfer)
    for k in range(n_task):  # homing: joint-space moves
        q0 = seed_q(P.grasp_pose(*_spawn_point(rng, robot), top + 0.1, rng.uniform(-1.5, 1.5)))
        if q0 is not None and np.linalg.norm(q0 - q_home) > 1e-6:
            moves.append(
                Move(f"home_{k}", "joint", JointPath.joint_move(q0, q_home), cs.v_transfer)
            )
    return moves


# ----------------------------------------------------------------------------------------
def _evaluate(robot, move: Move, t, q, qd, qdd, limits: KinematicLimits, has: tuple) -> dict:
    """Ratios on the 1 kHz samples, path deviation (mm)."""
    jerk = np.gradient(qdd, t, axis=0) if len(t) > 2 else np.zeros_like(qdd)
    r = {
        "duration_s": float(t[-1] - t[0]),
        "vel_ratio": float(np.max(np.abs(qd) / limits.velocity)),
        "acc_ratio": float(np.max(np.abs(qdd) / limits.acceleration)),
        "jerk_ratio": float(np.max(np.abs(jerk) / limits.jerk)),
    }
    for key, flag in zip(("vel_ratio", "acc_ratio", "jerk_ratio"), has, strict=True):
        if not flag:
            r["observed_" + key] = r.pop(key)
            r[key] = None
    # A joint-space move has no Cartesian path to keep (homing): no deviation is measured.
    r["path_dev_mm"] = None if move.kind == "joint" else _path_deviation_mm(robot, move.path, q)
    return r


def _path_deviation_mm(robot, path: JointPath, q: np.ndarray) -> float:
    """Largest distance (mm) of the tcp from the path's Cartesian polyline (from its joint
    samples' FK for joint moves)."""
    if path.T_world_tcp is not None:
        pts = path.T_world_tcp[:, :3, 3]
    else:
        pts = np.array([robot.fk(qq).translation for qq in path(np.linspace(0, path.length, 200))])
    a, b = pts[:-1], pts[1:]
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    worst = 0.0
    for qq in q[:: max(1, len(q) // 400)]:
        p = robot.fk(qq).translation
        u = np.clip(np.einsum("ij,ij->i", p - a, ab) / L2, 0.0, 1.0)
        d = np.linalg.norm(a + u[:, None] * ab - p, axis=1).min()
        worst = max(worst, d)
    return float(worst * 1e3)


def run_constant_speed(move: Move, limits: KinematicLimits):
    t0 = time.perf_counter()
    traj = constant_speed(move.path, move.v_const, rate_hz=EVAL_HZ)
    dt = time.perf_counter() - t0
    return traj.t, traj.q, traj.qd, traj.qdd, dt, (True, False, False)


def run_ruckig(move: Move, limits: KinematicLimits):
    t0 = time.perf_counter()
    if move.kind == "joint":
        traj = ruckig_joint_move(move.path.q[0], move.path.q[-1], limits, rate_hz=EVAL_HZ)
    else:
        traj = ruckig_path(move.path, limits, rate_hz=EVAL_HZ)
    dt = time.perf_counter() - t0
    return traj.t, traj.q, traj.qd, traj.qdd, dt, (True, True, True)


def run_toppra(move: Move, limits: KinematicLimits):
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    toppra.setup_logging("WARNING")
    t0 = time.perf_counter()
    path = toppra.SplineInterpolator(move.path.s, move.path.q)
    vel = constraint.JointVelocityConstraint(np.stack([-limits.velocity, limits.velocity], 1))
    acc = constraint.JointAccelerationConstraint(
        np.stack([-limits.acceleration, limits.acceleration], 1)
    )
    grid = np.linspace(0.0, move.path.length, max(100, min(400, len(move.path.s))))
    inst = algo.TOPPRA([vel, acc], path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    jt = inst.compute_trajectory(0.0, 0.0)
    dt = time.perf_counter() - t0
    if jt is None:
        return None
    t = np.arange(0.0, jt.duration, 1.0 / EVAL_HZ)
    t = np.append(t, jt.duration) if t[-1] < jt.duration else t
    return t, jt(t), jt(t, 1), jt(t, 2), dt, (True, True, False)


# ----------------------------------------------------------------------------------------
# blended sequences: a pick and a place as the tasks run them, as one move and stopped at
# every waypoint
#: The lift of the sequences' curves (m): one of traj.yaml's low lifts.
SEQ_LIFT = 0.12


class Sequence:
    """One pick or place: its waypoints' pieces (Cartesian paths, in order) and the speed
    zone of its end (length m, speed m/s; None: none).  ``blended`` is the one path through
    them; the stopped variant times each piece from rest to rest (the last piece gets the
    zone's cap over its length when it is the zone)."""

    def __init__(self, name, kind, pieces, blended, end_zone):
        self.name, self.kind, self.pieces, self.blended = name, kind, pieces, blended
        self.end_zone = end_zone


def make_sequences(robot, n: int, seed: int = 12) -> list[Sequence]:
    """``n`` each of: picks (from above the last place, retreated, onto a lying block's grasp
    on the table: transfer, then the slow vertical end), places (from that grasp: up the
    landing line, transfer, down the landing line onto a stand place) and whole cycles from
    a release to the next grasp (up the retreat, transfer, the slow end; the tasks still
    stop at the retreat's top, where the camera checks the placement)."""
    rng = np.random.default_rng(seed)
    top = robot.workcell.table.top_z
    r_keep = load_ik_settings().keepout.r_shoulder
    # as the tasks run them: the pick's slow end of the descent, the landing line a place
    # rises and lands on, the retreat after a release
    skills = SkillSettings()
    descent, landing = skills.slow_descent, load_traj_settings().path.landing
    zone = (descent, skills.descent_speed)
    seqs: list[Sequence] = []
    for k in range(n):
        a = _spawn_point(rng, robot)
        b = STAND[k % len(STAND)]
        c = STAND[(k + 5) % len(STAND)]
        grasp = P.grasp_pose(a[0], a[1], top + 0.03, rng.uniform(-np.pi / 2, np.pi / 2))
        start = P.grasp_pose(c[0], c[1], top + 0.03 + skills.retreat_height, np.pi / 2)
        place = P.grasp_pose(b[0], b[1], top + 0.05, np.pi / 2)
        above = TP.approach_path(grasp, descent)
        curve = TP.transfer_path(robot, start, above.start, SEQ_LIFT, r_keep, eased=True)
        seqs.append(
            Sequence(
                f"pick_{k}",
                "pick",
                [curve, above],
                TP.transfer_path(robot, start, grasp, SEQ_LIFT, r_keep, land=descent),
                zone,
            )
        )
        up = TP.retreat_path(grasp, landing)
        down = TP.approach_path(place, landing)
        curve = TP.transfer_path(robot, up.end, down.start, SEQ_LIFT, r_keep, eased=True)
        blended = TP.transfer_path(
            robot, grasp, place, SEQ_LIFT, r_keep, rise=landing, land=landing
        )
        seqs.append(Sequence(f"place_{k}", "place", [up, curve, down], blended, None))
        released = P.grasp_pose(c[0], c[1], top + 0.03, np.pi / 2)
        retreat = TP.retreat_path(released, skills.retreat_height)
        curve = TP.transfer_path(robot, retreat.end, above.start, SEQ_LIFT, r_keep, eased=True)
        blended = TP.transfer_path(
            robot, released, grasp, SEQ_LIFT, r_keep, rise=skills.retreat_height, land=descent
        )
        seqs.append(Sequence(f"cycle_{k}", "cycle", [retreat, curve, above], blended, zone))
    return seqs


def _zone(jp: JointPath, end_zone, whole: bool = False) -> list[SpeedZone]:
    """The end zone of ``jp`` (its last end_zone[0] m, or all of it if ``whole``)."""
    if end_zone is None:
        return []
    return [SpeedZone.last(jp, jp.length if whole else end_zone[0], end_zone[1])]


def bench_sequences(
    robot, seqs: list[Sequence], limits: KinematicLimits, plot_path: Path | None = None
) -> dict:
    """Each sequence converted by the QP IK (the stopped pieces each from the last one's
    end) and timed by ruckig_path, blended and stopped: durations, the limit ratios on the
    samples, the path deviation of the blended move (mm), and the peak tcp speed in the
    end zone (m/s)."""
    settings = load_traj_settings()
    qp, analytic = make_solver("qp", robot), make_solver("analytic", robot)
    rows = []
    shown = None  # the first place: drawn, blended against stopped
    for i, sq in enumerate(seqs):
        res = analytic.solve(sq.blended.start, Q_HOME)
        if not res.success:
            continue
        try:
            jp = to_joint_path(sq.blended, qp, res.q, settings.path)
            blended = ruckig_path(jp, limits, EVAL_HZ, settings.ruckig, _zone(jp, sq.end_zone))
            stopped, q = [], res.q
            for k, piece in enumerate(sq.pieces):
                jpk = to_joint_path(piece, qp, q, settings.path)
                last = k == len(sq.pieces) - 1
                zones = _zone(jpk, sq.end_zone, whole=True) if last else []
                stopped.append(ruckig_path(jpk, limits, EVAL_HZ, settings.ruckig, zones))
                q = jpk.q[-1]
        except ValueError as exc:
            print(f"  skipped {sq.name}: {exc}", file=sys.stderr)
            continue
        if shown is None and sq.kind == "place":
            shown = (sq, blended, stopped)
        r = limit_ratios(blended, limits)
        zone_speed = None
        if sq.end_zone is not None:
            p, v = _tcp_speed(robot, blended)
            end = sq.blended.end.translation
            low = (p[1:, 2] <= end[2] + sq.end_zone[0] - 1e-4) & (
                np.linalg.norm(p[1:, :2] - end[:2], axis=1) < 1e-3
            )  # on the slow line above the grasp
            zone_speed = float(v[low].max())
        rows.append(
            {
                "name": sq.name,
                "kind": sq.kind,
                "blended_s": blended.duration,
                "stopped_s": float(sum(t.duration for t in stopped)),
                "vel_ratio": r["velocity"],
                "acc_ratio": r["acceleration"],
                "jerk_ratio": r["jerk"],
                "path_dev_mm": _path_deviation_mm(robot, jp, blended.q),
                "zone_peak_speed_m_s": zone_speed,
                "stops": len(sq.pieces) - 1,
            }
        )
        print(f"  sequences: {i + 1}/{len(seqs)}", end="\r", file=sys.stderr, flush=True)
    print("  sequences: done            ", file=sys.stderr)
    if plot_path is not None and shown is not None:
        plot_sequence(robot, *shown, plot_path)
    out = {}
    for kind in ("pick", "place", "cycle", "all"):
        sel = [r for r in rows if kind == "all" or r["kind"] == kind]
        if not sel:
            continue
        b = sum(r["blended_s"] for r in sel)
        s = sum(r["stopped_s"] for r in sel)
        speeds = [r["zone_peak_speed_m_s"] for r in sel if r["zone_peak_speed_m_s"] is not None]
        out[kind] = {
            "sequences": len(sel),
            "blended_s": b,
            "stopped_s": s,
            "blended_over_stopped": b / s,
            "max_vel_ratio": max(r["vel_ratio"] for r in sel),
            "max_acc_ratio": max(r["acc_ratio"] for r in sel),
            "max_jerk_ratio": max(r["jerk_ratio"] for r in sel),
            "max_path_dev_mm": max(r["path_dev_mm"] for r in sel),
            "zone_peak_speed_m_s": max(speeds) if speeds else None,
        }
    return {"summary": out, "rows": rows}


METHODS = {"constant_speed": run_constant_speed, "ruckig": run_ruckig, "toppra": run_toppra}


def bench(robot, moves: list[Move], limits: KinematicLimits) -> tuple[dict, dict]:
    out, per_move = {}, {}
    for name, fn in METHODS.items():
        if name == "toppra":
            try:
                import toppra  # noqa: F401
            except ImportError:
                print(
                    "  toppra not installed (pip install -e '.[bench]'): skipped", file=sys.stderr
                )
                continue
        rows = []
        for i, m in enumerate(moves):
            res = fn(m, limits)
            if res is None:
                print(f"  {name}: no solution on {m.name}", file=sys.stderr)
                continue
            t, q, qd, qdd, dt, has = res
            row = _evaluate(robot, m, t, q, qd, qdd, limits, has) | {"compute_ms": dt * 1e3}
            rows.append((m, row))
            per_move.setdefault(m.name, {"kind": m.kind})[name] = row
            print(f"  {name}: {i + 1}/{len(moves)}", end="\r", file=sys.stderr, flush=True)
        print(f"  {name}: done            ", file=sys.stderr)

        def peak(key, rows=rows):
            vals = [r[key] for _, r in rows if r.get(key) is not None]
            return float(max(vals)) if vals else None

        out[name] = {
            "paths": len(rows),
            "total_duration_s": float(sum(r["duration_s"] for _, r in rows)),
            "max_vel_ratio": peak("vel_ratio"),
            "max_acc_ratio": peak("acc_ratio"),
            "max_jerk_ratio": peak("jerk_ratio"),
            "max_path_dev_mm": peak("path_dev_mm"),
            "mean_compute_ms": float(np.mean([r["compute_ms"] for _, r in rows])),
            "max_compute_over_duration": float(
                max(r["compute_ms"] * 1e-3 / max(r["duration_s"], 1e-9) for _, r in rows)
            ),
        }
    return out, per_move


def print_table(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    res = result["methods"]
    lim = result["limits"]
    ref = res.get("toppra", {}).get("total_duration_s")
    t = Table(
        title=f"Timing laws on {res['ruckig']['paths']} moves (UR5 speeds, "
        f"{lim['acceleration']:g} rad/s², {lim['jerk']:g} rad/s³), ratios on 1 kHz samples"
    )
    for c in (
        "method",
        "paths",
        "total s",
        "× TOPP-RA",
        "vel",
        "acc",
        "jerk",
        "dev mm",
        "compute ms",
    ):
        t.add_column(c, justify="right")

    def f(x, fmt="{:.3f}"):
        return "—" if x is None else fmt.format(x)

    for name, r in res.items():
        t.add_row(
            name,
            str(r["paths"]),
            f(r["total_duration_s"], "{:.2f}"),
            f(r["total_duration_s"] / ref if ref else None, "{:.3f}"),
            f(r["max_vel_ratio"]),
            f(r["max_acc_ratio"]),
            f(r["max_jerk_ratio"]),
            f(r["max_path_dev_mm"], "{:.4f}"),
            f(r["mean_compute_ms"], "{:.2f}"),
        )
    console = Console(width=130)
    console.print(t)
    seq = Table(title="Pick and place sequences: one blended move against stopped at waypoints")
    for c in ("sequence", "n", "blended s", "stopped s", "ratio", "vel", "acc", "jerk", "dev mm"):
        seq.add_column(c, justify="right")
    seq.add_column("zone peak m/s", justify="right")
    for kind, r in result["sequences"].items():
        seq.add_row(
            kind,
            str(r["sequences"]),
            f(r["blended_s"], "{:.2f}"),
            f(r["stopped_s"], "{:.2f}"),
            f(r["blended_over_stopped"]),
            f(r["max_vel_ratio"]),
            f(r["max_acc_ratio"]),
            f(r["max_jerk_ratio"]),
            f(r["max_path_dev_mm"], "{:.4f}"),
            f(r["zone_peak_speed_m_s"]),
        )
    console.print(seq)


def plot(robot, moves, limits, path: Path) -> None:
    """q, qd, qdd and jerk over time of one transfer, ruckig against constant speed and TOPP-RA."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = next(mv for mv in moves if mv.kind == "transfer")
    fig, axes = plt.subplots(4, 1, figsize=(11, 11), sharex=True)
    styles = {"constant_speed": ":", "ruckig": "-", "toppra": "--"}
    for name, fn in METHODS.items():
        try:
            res = fn(m, limits)
        except ImportError:
            continue
        if res is None:
            continue
        t, q, qd, qdd, _, _ = res
        jerk = np.gradient(qdd, t, axis=0)
        series = (q, qd, qdd, jerk) if name != "constant_speed" else (q, qd)
        for ax, y in zip(axes, series, strict=False):
            for j in range(6):
                ax.plot(
                    t,
                    y[:, j],
                    styles[name],
                    color=f"C{j}",
                    lw=1.2,
                    label=f"{name}" if j == 0 else None,
                )
    for ax, lab, lim in zip(
        axes,
        ("q (rad)", "qd (rad/s)", "qdd (rad/s²)", "jerk (rad/s³)"),
        (None, limits.velocity[0], limits.acceleration[0], limits.jerk[0]),
        strict=True,
    ):
        ax.set_ylabel(lab)
        if lim is not None:
            ax.axhline(lim, color="k", lw=0.8)
            ax.axhline(-lim, color="k", lw=0.8)
    axes[2].set_ylim(-1.5 * limits.acceleration[0], 1.5 * limits.acceleration[0])
    axes[3].set_ylim(-1.5 * limits.jerk[0], 1.5 * limits.jerk[0])
    axes[2].set_title("constant speed not drawn below: its acceleration jumps without bound")
    axes[0].legend(loc="upper right")
    axes[0].set_title(
        f"{m.name}: joints 1-6 (colours); constant speed ':', ruckig '-', TOPP-RA '--'"
    )
    axes[3].set_xlabel("t (s)")
    save_figure(fig, path)


def _tcp_speed(robot, traj) -> tuple[np.ndarray, np.ndarray]:
    """(tcp positions (K + 1, 3), tcp speed in m/s per interval (K,)) of a trajectory, by
    finite differences of its FK."""
    p = np.array([robot.fk(q).translation for q in traj.q])
    return p, np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(traj.t)


def plot_sequence(robot, sq: Sequence, blended, stopped, path: Path) -> None:
    """The tcp speed over time of one place sequence: the blended move against its pieces
    each from rest to rest, one after the other."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4))
    _, v = _tcp_speed(robot, blended)
    ax.plot(blended.t[1:], v, "-", color="C0", lw=1.5, label=f"blended: {blended.duration:.2f} s")
    t0, total = 0.0, sum(p.duration for p in stopped)
    for k, piece in enumerate(stopped):
        _, v = _tcp_speed(robot, piece)
        label = f"stopped at each waypoint: {total:.2f} s" if k == 0 else None
        ax.plot(t0 + piece.t[1:], v, "--", color="C3", lw=1.2, label=label)
        t0 += piece.duration
        ax.axvline(t0, color="C3", lw=0.5, alpha=0.5)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("tcp speed (m/s)")
    ax.set_title(f"{sq.name}: up the landing line, transfer, down the landing line")
    ax.legend(loc="lower center")
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="small move set (under a minute)")
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("--plot", type=Path, help="PNG of q, qd, qdd, jerk of one transfer")
    p.add_argument("--acceleration", type=float, help="rad/s^2 (default: config/robot.yaml)")
    p.add_argument("--jerk", type=float, help="rad/s^3 (default: config/robot.yaml)")
    args = p.parse_args(argv)
    robot = RobotModel()
    limits = KinematicLimits.from_robot(
        robot, load_robot_settings(), acceleration=args.acceleration, jerk=args.jerk
    )
    acc, jerk = float(limits.acceleration.max()), float(limits.jerk.max())
    t0 = time.perf_counter()
    n_task, n_random = (2, 4) if args.quick else (8, 24)
    print(f"building moves ({n_task} per task kind, {n_random} random)", file=sys.stderr)
    moves = make_moves(robot, n_random=n_random, n_task=n_task)
    methods, per_move = bench(robot, moves, limits)
    n_seq = 3 if args.quick else 12
    print(f"building {n_seq} picks, places and release-to-grasp cycles", file=sys.stderr)
    seq_png = None if args.plot is None else args.plot.with_name(args.plot.stem + "_place.png")
    sequences = bench_sequences(robot, make_sequences(robot, n_seq), limits, seq_png)
    result = {
        "methods": methods,
        "sequences": sequences["summary"],
        "moves": per_move,
        "sequence_rows": sequences["rows"],
        "limits": {"velocity": limits.velocity.tolist(), "acceleration": acc, "jerk": jerk},
        "machine": machine_info() | {"wall_s": time.perf_counter() - t0, "quick": args.quick},
        "provenance": provenance(None, sys.argv[1:] if argv is None else list(argv)),
    }
    # The JSON shape: {NAME: {...}} at the top, with the details beside it.
    out = dict(methods) | {"_details": result}
    write_json_atomic(args.json, out)
    print_table(result)
    if args.plot:
        plot(robot, moves, limits, args.plot)
        print(f"wrote {args.plot}")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
