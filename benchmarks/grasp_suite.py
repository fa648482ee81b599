"""Grasp benchmark: every block class in every stable resting posture, picked by friction alone.

    python benchmarks/grasp_suite.py [--quick] --json PATH [--workers W] [--address ADDR]

For each (class, posture): the block rests on the table at a fixed spot; with its true pose
(no perception here) the motion core plans a vertical grasp across the block's narrower
horizontal side, the arm approaches, the gripper closes (force-limited), lifts 0.15 m, carries
0.4 m at full speed (ruckig under the UR5 limits), rotates 90 degrees about the approach axis,
puts the block down and releases it.  Slip is the block's pose relative to the tcp, from the
moment the fingers closed to just before release (max over the segment ends), in mm and degrees.
Tower: four X1-Y2-Z2 stacked and left alone for 5 s; drift is the largest block displacement.
rtf: simulated time over wall time of all the physics stepping (rendering off). A posture whose
grasp fails is then given to the supervisor (:func:`skill_case`: the single task on that block
alone, perception and the turning skills included); every case says what handles it
(``handled_by``: ``grasp``, ``turn`` when the supervisor turned it upright and placed it, or
``none``), and the summary counts them (``grasped``, ``turned``, ``handled``, ``not_handled``);
``--turn-all`` gives every posture but upright to the supervisor (``given_to_the_supervisor``,
``supervisor_placed``, ``supervisor_failed``). The cases run on ``W`` Ray actors
(:mod:`engine`), each with its own :class:`Runner`; a case that raised or whose worker died is
a failed case with the reason. Provenance (commit, command, machine, start time) is recorded in
the JSON.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import eta, machine_info, provenance, write_json_atomic  # noqa: E402
from engine import sweep  # noqa: E402
from stats import rate  # noqa: E402

from qpcastle.ik import make_solver, pose_error  # noqa: E402
from qpcastle.model import RobotModel  # noqa: E402
from qpcastle.model.blocks import BLOCK_CLASSES  # noqa: E402
from qpcastle.model.mjcf import quat_wxyz  # noqa: E402
from qpcastle.sim import Executor, Scene, SceneBlock, World  # noqa: E402
from qpcastle.sim.scenes import resting_pose, scene_world, settle  # noqa: E402
from qpcastle.sim.truth import block_pose  # noqa: E402
from qpcastle.traj import (  # noqa: E402
    KinematicLimits,
    LinePath,
    approach_path,
    retreat_path,
    to_joint_path,
)
from qpcastle.traj.grasps import plan_vertical_grasp  # noqa: E402
from qpcastle.traj.timing import ruckig_joint_move, ruckig_path  # noqa: E402

SPOT = np.array([0.30, 0.60])  # where each block rests (0.32 m from the shoulder axis)
CARRY = np.array([0.40, 0.0, 0.0])  # carried along +x
PAD_HALF = 0.012  # half the pad height (m): the lowest tcp height above the table is this + 1 mm


def _resting(class_name: str, face, yaw: float, table_z: float) -> SceneBlock:
    """The block on ``face`` at ``yaw``, its footprint centred on SPOT."""
    p, R = resting_pose(class_name, face, yaw, SPOT, table_z)
    return SceneBlock(class_name, face.name, p, quat_wxyz(R))


class Runner:
    def __init__(self, robot: RobotModel):
        self.robot = robot
        self.qp = make_solver("qp", robot)
        self.analytic = make_solver("analytic", robot)
        self.limits = KinematicLimits.from_robot(robot)
        self.sim_s = 0.0
        self.wall_s = 0.0

    def _run(self, ex: Executor, traj, width=None):
        res = ex.execute(traj, gripper_width=width)
        self.sim_s += res.duration_s
        self.wall_s += res.wall_s
        return res

    def _line(self, ex: Executor, path):
        jp = to_joint_path(path, self.qp, ex.joint_positions())
        return self._run(ex, ruckig_path(jp, self.limits))

    def _gripper(self, ex: Executor, width: float) -> float:
        t0, w0 = ex.world.data.time, time.perf_counter()
        out = ex.move_gripper(width, timeout=1.5)
        self.sim_s += ex.world.data.time - t0
        self.wall_s += time.perf_counter() - w0
        return out

    def _rel(self, world: World, name: str) -> pin.SE3:
        T_tcp = pin.SE3(world.tcp_rotation(), world.tcp_position())
        return T_tcp.inverse() * block_pose(world, name)

    def case(self, class_name: str, face, yaw: float = 0.3) -> dict:
        table_z = self.robot.workcell.table.top_z
        blk = _resting(class_name, face, yaw, table_z)
        scene = Scene("towers", None, (blk,), settled=False)
        world = scene_world(scene, self.robot, drop_height=0.002)
        settle(world)
        name = f"block_0_{class_name}"
        ex = Executor(world)
        T_block0 = block_pose(world, name)
        plan = plan_vertical_grasp(BLOCK_CLASSES[class_name], T_block0, table_z)
        T_grasp, width = plan.T_world_tcp, plan.width
        row = {"class": class_name, "posture": face.name, "width_mm": width * 1e3}
        try:
            # Pre-grasp 0.15 m above: a joint move from home, ruckig 6-DoF.
            T_pre = pin.SE3(T_grasp.rotation, T_grasp.translation + [0, 0, 0.15])
            candidates = [T_pre, T_pre * pin.SE3(pin.rpy.rpyToMatrix(0, 0, np.pi), np.zeros(3))]
            q_pre, best = None, np.inf
            for T in candidates:
                r = self.analytic.solve(T, world.arm_qpos())
                if r.success and self.robot.shoulder_distance(r.q) > 0.16:
                    d = np.abs(r.q - world.arm_qpos()).max()
                    if d < best:
                        q_pre, best, T_pre = r.q, d, T
            if q_pre is None:
                raise ValueError("no IK solution for the pre-grasp")
            T_grasp = pin.SE3(T_pre.rotation, T_grasp.translation)
            self._run(ex, ruckig_joint_move(world.arm_qpos(), q_pre, self.limits))
            self._line(ex, approach_path(T_grasp, 0.15))
            reported = self._gripper(ex, max(width - 0.012, 0.0))
            row["reported_width_mm"] = reported * 1e3
            held = reported > width - 0.004
            ref = self._rel(world, name)
            rels = []
            self._line(ex, retreat_path(T_grasp, 0.15))
            rels.append(self._rel(world, name))
            T_up = T_pre
            T_far = pin.SE3(T_up.rotation, T_up.translation + CARRY)
            self._line(ex, LinePath(T_up, T_far))
            rels.append(self._rel(world, name))
            T_rot = T_far * pin.SE3(pin.rpy.rpyToMatrix(0, 0, np.pi / 2), np.zeros(3))
            self._line(ex, LinePath(T_far, T_rot))
            rels.append(self._rel(world, name))
            T_place = pin.SE3(T_rot.rotation, T_rot.translation - [0, 0, 0.15 - 0.002])
            self._line(ex, approach_path(T_place, 0.15 - 0.002))
            rels.append(self._rel(world, name))
            self._gripper(ex, min(width + 0.02, world.gripper.open_width))
            self._line(ex, retreat_path(T_place, 0.10))
            t0, w0 = world.data.time, time.perf_counter()
            ex.settle(0.5)
            self.sim_s += world.data.time - t0
            self.wall_s += time.perf_counter() - w0
            errs = [pose_error(ref, r) for r in rels]  # (m, rad) of each pose against ref
            slip_mm = max(e[0] for e in errs) * 1e3
            slip_deg = np.rad2deg(max(e[1] for e in errs))
            T_end = block_pose(world, name)
            # Where the gripper put it (the grasp-relative pose at closing, at the place pose)
            # and which block axis points up (the posture must survive the 90-degree turn).
            expected = (T_place * ref).translation
            dxy = np.linalg.norm((T_end.translation - expected)[:2]) * 1e3
            z_axis_change = np.rad2deg(
                np.arccos(np.clip(T_end.rotation[2, :] @ T_block0.rotation[2, :], -1, 1))
            )
            row |= {
                "slip_mm": float(slip_mm),
                "slip_deg": float(slip_deg),
                "placed_offset_mm": float(dxy),
                "posture_change_deg": float(z_axis_change),
                "success": bool(
                    held and slip_mm <= 2.0 and slip_deg <= 2.0 and z_axis_change <= 5.0
                ),
            }
        except ValueError as exc:
            row |= {"success": False, "slip_mm": None, "slip_deg": None, "error": str(exc)}
        return row

    def tower(self, n: int = 4, seconds: float = 5.0) -> dict:
        table_z = self.robot.workcell.table.top_z
        up = BLOCK_CLASSES["X1-Y2-Z2"].resting_face("upright")
        blocks = []
        for k in range(n):
            b = _resting("X1-Y2-Z2", up, 0.3, table_z)
            blocks.append(
                SceneBlock(
                    b.class_name,
                    "upright",
                    b.position + [0, 0, k * BLOCK_CLASSES["X1-Y2-Z2"].size[2]],
                    b.quat,
                )
            )
        world = scene_world(
            Scene("towers", None, tuple(blocks), settled=False), self.robot, drop_height=0.001
        )
        settle(world)
        names = [f"block_{k}_X1-Y2-Z2" for k in range(n)]
        before = [block_pose(world, nm) for nm in names]
        w0, t0 = time.perf_counter(), world.data.time
        world.step(int(round(seconds / world.model.opt.timestep)))
        self.sim_s += world.data.time - t0
        self.wall_s += time.perf_counter() - w0
        after = [block_pose(world, nm) for nm in names]
        drift = max(
            np.linalg.norm(a.translation - b.translation)
            for a, b in zip(after, before, strict=True)
        )
        tilt = max(np.rad2deg(np.arccos(np.clip(a.rotation[2, 2], -1, 1))) for a in after)
        pitch = [
            (after[k + 1].translation[2] - after[k].translation[2]) * 1e3 for k in range(n - 1)
        ]
        return {
            "blocks": n,
            "standing": bool(tilt < 2.0),
            "drift_mm": float(drift * 1e3),
            "max_tilt_deg": float(tilt),
            "pitch_mm": [float(p) for p in pitch],
        }


def print_table(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="Grasp suite: lift 0.15 m, carry 0.4 m, rotate 90°, put down (friction only)")
    for c in (
        "class",
        "posture",
        "ok",
        "handled by",
        "width mm",
        "reported mm",
        "slip mm",
        "slip °",
        "placed off mm",
    ):
        t.add_column(c, justify="right")

    def f(x, fmt="{:.2f}"):
        return "—" if x is None else fmt.format(x)

    for r in result["cases"]:
        t.add_row(
            r["class"],
            r["posture"],
            "yes" if r["success"] else "NO",
            r.get("handled_by", "-"),
            f(r["width_mm"], "{:.1f}"),
            f(r.get("reported_width_mm"), "{:.1f}"),
            f(r.get("slip_mm")),
            f(r.get("slip_deg")),
            f(r.get("placed_offset_mm"), "{:.1f}"),
        )
    Console(width=130).print(t)
    tw = result["tower"]
    if tw.get("drift_mm") is None:
        print(f"tower: not run ({tw.get('error')}); rtf {result['rtf']:.1f}")
        return
    print(
        f"tower: {tw['blocks']} blocks, standing={tw['standing']}, drift {tw['drift_mm']:.3f} mm,"
        f" pitch {tw['pitch_mm']} mm; rtf {result['rtf']:.1f}"
    )


def make_runner() -> Runner:
    """A worker's :class:`Runner` (its solvers built once)."""
    return Runner(RobotModel())


def run_job(
    kind: str, class_name: str = "", face_name: str = "", out_root: str = "", *, state: Runner
) -> dict:
    """One job on a worker's runner: a grasp case (``kind`` "case"), the tower ("tower") or a
    posture turned by the supervisor's skills ("skill", :func:`skill_case`), with the physics
    time it stepped (``sim_s``, ``physics_wall_s``; not for "skill")."""
    if kind == "skill":
        return skill_case(class_name, face_name, out_root)
    s0, w0 = state.sim_s, state.wall_s
    if kind == "tower":
        row = state.tower()
    else:
        row = state.case(class_name, BLOCK_CLASSES[class_name].resting_face(face_name))
    return row | {"sim_s": state.sim_s - s0, "physics_wall_s": state.wall_s - w0}


def skill_case(class_name: str, face_name: str, out_root: str) -> dict:
    """A block the friction grasp cannot carry in this posture, given to the supervisor: the
    single task (perception, the turning skills, pick, place; qp IK, fixed charges) on a scene
    of that block alone, resting on ``face_name`` at the grasp cases' spot.  Which skills
    turned it (the REORIENT events: turns and tip pushes), and whether it was placed
    (ground truth)."""
    import json

    import yaml

    from qpcastle.run import RunOptions, run_task

    out = Path(out_root) / f"{class_name}-{face_name}"
    out.mkdir(parents=True, exist_ok=True)
    scene = {
        "kind": "single",
        "blocks": [{"class": class_name, "posture": face_name, "xy": SPOT.tolist(), "yaw": 0.3}],
    }
    (out / "scene.yaml").write_text(yaml.safe_dump(scene))
    cfg = {"seed": 0, "task": {"kind": "single"}, "scene": {"file": str(out / "scene.yaml")}}
    (out / "run.yaml").write_text(yaml.safe_dump(cfg))
    rep, _ = run_task(
        RunOptions(
            str(out / "run.yaml"), out=str(out), video=False, quiet=True, perception_s=0.2,
            planning_s=0.0,
        )
    )  # fmt: skip
    events = [json.loads(x) for x in (out / "events.jsonl").open()]
    turns = [e["detail"] for e in events if e["state"] == "REORIENT"]
    score = rep.score or {}
    placed = rep.status == "success" and score.get("placed_ok") == score.get("required") == 1
    return {
        "class": class_name,
        "posture": face_name,
        "success": bool(placed and turns),
        "status": rep.status,
        "turns": turns,
        "reason": "" if placed else (rep.message or "; ".join(b.reason for b in rep.blocks)),
        "sim_s": rep.kpis.get("total_sim_s"),
    }


def failed_row(job: tuple, reason: str, tb: str | None = None) -> dict:
    kind, class_name, face_name = job[:3]
    if kind == "skill":
        return {"class": class_name, "posture": face_name, "success": False, "status": "failed",
                "turns": [], "reason": reason, "traceback": tb}  # fmt: skip
    if kind == "tower":
        return {"blocks": None, "standing": False, "drift_mm": None, "error": reason}
    return {
        "class": class_name, "posture": face_name, "width_mm": None, "success": False,
        "slip_mm": None, "slip_deg": None, "error": reason, "traceback": tb,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="upright and one lying posture per class")
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("--classes", help="comma-separated subset of classes")
    p.add_argument(
        "--turn-all",
        action="store_true",
        help="give every posture but upright to the supervisor, not only those the grasp fails",
    )
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="Ray actors")
    p.add_argument("--address", default=None, help="an existing Ray cluster (default: start one)")
    args = p.parse_args(argv)
    prov = provenance(None, sys.argv[1:] if argv is None else list(argv))
    classes = args.classes.split(",") if args.classes else list(BLOCK_CLASSES)
    jobs = []
    for cname in classes:
        faces = BLOCK_CLASSES[cname].resting_faces
        if args.quick:
            faces = [f for f in faces if f.name == "upright"] + [
                f for f in faces if f.name != "upright"
            ][:1]
        jobs += [("case", cname, face.name) for face in faces]
    jobs.append(("tower", "", ""))
    t0 = time.perf_counter()
    done = [0]

    def on_row(job: tuple, row: dict) -> None:
        done[0] += 1
        what = "tower" if job[0] == "tower" else f"{job[1]:22s} {job[2]:12s}"
        ok = row.get("standing") if job[0] == "tower" else row.get("success")
        print(
            f"  [{done[0]:2d}/{len(jobs)} {eta(done[0], len(jobs), t0)}] {what} "
            f"{'ok' if ok else 'FAILED'} slip {row.get('slip_mm')} mm {row.get('slip_deg')} deg "
            f"{row.get('error', '')}",
            file=sys.stderr,
        )

    rows = sweep(
        "grasp_suite:run_job",
        jobs,
        args.workers,
        failed_row,
        on_row,
        address=args.address,
        setup_ref="grasp_suite:make_runner",
    )
    cases, tower = rows[:-1], rows[-1]
    # what the grasp cannot carry, the supervisor's turning skills must handle
    tmp = tempfile.TemporaryDirectory(prefix="grasp_suite-")
    skill_jobs = [
        ("skill", c["class"], c["posture"], tmp.name)
        for c in cases
        if not c["success"] or (args.turn_all and c["posture"] != "upright")
    ]
    print(f"  {len(skill_jobs)} postures to the turning skills (the single task)", file=sys.stderr)
    skills = sweep(
        "grasp_suite:run_job",
        skill_jobs,
        args.workers,
        failed_row,
        lambda job, row: print(
            f"  skill {job[1]:22s} {job[2]:12s} "
            f"{'turned and placed' if row['success'] else 'FAILED'}"
            f" {'; '.join(row['turns'])[:120]} {row['reason'][:160]}",
            file=sys.stderr,
        ),
        address=args.address,
        setup_ref="grasp_suite:make_runner",
    ) if skill_jobs else []  # fmt: skip
    tmp.cleanup()
    by_case = {(r["class"], r["posture"]): r for r in skills}
    for c in cases:
        sk = by_case.get((c["class"], c["posture"]))
        turned = sk is not None and sk["success"]
        c["handled_by"] = "grasp" if c["success"] else ("turn" if turned else "none")
        if sk is not None:
            c["skill"] = sk
    handled = sum(c["handled_by"] != "none" for c in cases)
    sim_s = sum(r.get("sim_s") or 0.0 for r in rows)
    phys = sum(r.get("physics_wall_s") or 0.0 for r in rows)
    ok = sum(bool(c["success"]) for c in cases)
    result = {
        "cases": cases,
        "tower": tower,
        "rtf": sim_s / max(phys, 1e-9),
        "summary": {
            "cases": len(cases),
            "succeeded": ok,
            "success": rate(ok, len(cases)),
            "max_slip_mm": max(
                (c["slip_mm"] for c in cases if c.get("slip_mm") is not None), default=None
            ),
            "max_slip_deg": max(
                (c["slip_deg"] for c in cases if c.get("slip_deg") is not None), default=None
            ),
            "sim_s": sim_s,
            "physics_wall_s": phys,
            "grasped": ok,
            "turned": sum(c["handled_by"] == "turn" for c in cases),
            "given_to_the_supervisor": len(skills),
            "supervisor_placed": sum(r["success"] for r in skills),
            "supervisor_failed": [
                f"{r['class']} {r['posture']}: {r['reason'][:120]}"
                for r in skills
                if not r["success"]
            ],
            "handled": rate(handled, len(cases)),
            "not_handled": [
                f"{c['class']} {c['posture']}" for c in cases if c["handled_by"] == "none"
            ],
        },
        "machine": machine_info() | {"wall_s": time.perf_counter() - t0, "quick": args.quick},
        "provenance": prov | {"workers": args.workers},
    }
    write_json_atomic(args.json, result)
    print_table(result)
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
