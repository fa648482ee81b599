"""Perception benchmark: class, resting face and 6D pose of every block from one RGB-D frame,
against ground truth on held-out scenes.

    python benchmarks/perception_eval.py --scenes N --seed S --json PATH [--width W --height H]

Scenes: generated from seeds S, S+1, ... (never the detector's training seeds), alternating
per_class (upright, 5 blocks) and towers (5 blocks, lying and upright), depth noise on; every
third frame has the arm moved into view over the table (the joint state goes to the service,
as on the robot).  Rows: ``detector+icp`` (the shipped detector's boxes, then kiss-icp) when
weights exist, and the geometric-only ablation (depth clustering, no detector).

Matching: an observation matches the nearest unmatched true block whose geometric centre is
within 20 mm of the observed one.  Pose error is symmetry-aware: the smallest rotation over the
class's yaw symmetries; "face" is right when the same block axis points up (up to symmetry).
ADD-S 10 %: mean closest-point distance of the surface under the two poses below 10 % of the
block's diameter.  Time per frame: everything after the render.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import machine_info, write_json_atomic  # noqa: E402

from qpcastle.model import RobotModel  # noqa: E402
from qpcastle.model.blocks import BLOCK_CLASSES, render_mesh, surface_points  # noqa: E402
from qpcastle.perception import VisionService  # noqa: E402
from qpcastle.sim import RGBDCamera, SceneSettings, generate_scene, scene_world  # noqa: E402
from qpcastle.sim.truth import block_poses  # noqa: E402

MATCH_MM = 20.0


def _centre_local(name: str) -> np.ndarray:
    V, _ = render_mesh(BLOCK_CLASSES[name])
    return 0.5 * (V.min(axis=0) + V.max(axis=0))


def _sym_rotations(name: str) -> list[np.ndarray]:
    return [pin.rpy.rpyToMatrix(0.0, 0.0, a) for a in BLOCK_CLASSES[name].symmetry_yaw]


def _rot_err_deg(name: str, R_true: np.ndarray, R_obs: np.ndarray) -> float:
    return min(
        float(np.rad2deg(np.linalg.norm(pin.log3(R_true.T @ R_obs @ S))))
        for S in _sym_rotations(name)
    )


def _face_ok(name: str, R_true: np.ndarray, R_obs: np.ndarray) -> bool:
    up_t, up_o = R_true[2, :], R_obs[2, :]  # world z in the block frame
    return any(np.linalg.norm(S @ up_o - up_t) < 0.2 for S in _sym_rotations(name))


def _adds_ok(name: str, T_true: pin.SE3, T_obs: pin.SE3) -> bool:
    P = surface_points(BLOCK_CLASSES[name], 0.004)
    a = P @ T_true.rotation.T + T_true.translation
    b = P @ T_obs.rotation.T + T_obs.translation
    d = cKDTree(b).query(a)[0].mean()
    V, _ = render_mesh(BLOCK_CLASSES[name])
    diameter = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    return bool(d < 0.1 * diameter)


def _arm_in_view(rng, world) -> np.ndarray:
    """A configuration with the gripper over the table (in the camera's view)."""
    q = world.Q_HOME.copy()
    q[0] += rng.uniform(-0.6, 0.6)
    q[1] += rng.uniform(-0.2, 0.2)
    return q


def evaluate(robot, services: dict, n_scenes: int, seed: int, width: int, height: int) -> dict:
    rows = {
        name: {
            "frames": 0,
            "objects": 0,
            "tp": 0,
            "fp": 0,
            "class_ok": 0,
            "face_ok": 0,
            "pos": [],
            "rot": [],
            "adds": 0,
            "times": [],
        }
        for name in services
    }
    rng = np.random.default_rng(seed)
    for k in range(n_scenes):
        kind = "per_class" if k % 2 == 0 else "towers"
        postures = ("upright",) if kind == "per_class" else ("upright", "side", "upside_down")
        scene = generate_scene(
            SceneSettings(kind=kind, n_blocks=5, postures=postures), seed + k, robot
        )
        world = scene_world(scene, robot)
        q_arm = None
        if k % 3 == 2:
            q_arm = _arm_in_view(rng, world)
            world.set_arm_qpos(q_arm)
        with RGBDCamera(world.model, width=width, height=height, seed=seed + k) as cam:
            frame = cam.capture(world.data)
        truth = block_poses(world)
        true = []
        for i, b in enumerate(scene.blocks):
            T = truth[f"block_{i}_{b.class_name}"]
            true.append((b.class_name, T, T.act(_centre_local(b.class_name))))
        for name, service in services.items():
            r = rows[name]
            t0 = time.perf_counter()
            obs = service.observe(
                frame,
                q_arm=q_arm if q_arm is not None else world.arm_qpos(),
                gripper_width=world.gripper.width(world.data),
            )
            r["times"].append(time.perf_counter() - t0)
            r["frames"] += 1
            r["objects"] += len(true)
            free = list(range(len(true)))
            for o in obs:
                c_obs = o.T_world_block.act(_centre_local(o.class_name))
                d = [np.linalg.norm(c_obs - true[j][2]) * 1e3 for j in free]
                if not d or min(d) > MATCH_MM:
                    r["fp"] += 1
                    continue
                j = free.pop(int(np.argmin(d)))
                cname, T, c_true = true[j]
                r["tp"] += 1
                if o.class_name != cname:
                    continue
                r["class_ok"] += 1
                R_o = o.T_world_block.rotation
                r["face_ok"] += _face_ok(cname, T.rotation, R_o)
                r["pos"].append(float(np.linalg.norm(c_obs - c_true) * 1e3))
                r["rot"].append(_rot_err_deg(cname, T.rotation, R_o))
                r["adds"] += _adds_ok(cname, T, o.T_world_block)
        print(f"  scene {k + 1}/{n_scenes}", end="\r", file=sys.stderr, flush=True)
    out = {}
    for name, r in rows.items():

        def stats(v):
            return {
                "median": float(np.median(v)) if v else None,
                "p95": float(np.percentile(v, 95)) if v else None,
            }

        out[name] = {
            "scenes": n_scenes,
            "objects": r["objects"],
            "recall": r["tp"] / max(r["objects"], 1),
            "precision": r["tp"] / max(r["tp"] + r["fp"], 1),
            "class_accuracy": r["class_ok"] / max(r["tp"], 1),
            "face_accuracy": r["face_ok"] / max(r["class_ok"], 1),
            "pos_err_mm": stats(r["pos"]),
            "yaw_err_deg": stats(r["rot"]),
            "adds_10pct": r["adds"] / max(r["objects"], 1),
            "time_per_frame_s": stats(r["times"]),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenes", type=int, default=20)
    p.add_argument("--seed", type=int, default=10_000)
    p.add_argument("--json", type=Path, required=True)
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--weights", type=Path, default=None, help="detector weights (default: shipped)")
    args = p.parse_args(argv)
    robot = RobotModel()
    services = {}
    try:
        from qpcastle.perception.detector import Detector

        det = Detector.load(args.weights) if args.weights else Detector.load()
        services["detector+icp"] = VisionService(robot, detector=det)
    except (ImportError, FileNotFoundError, ValueError, TypeError) as exc:
        print(f"  no detector ({exc}): geometric-only ablation alone", file=sys.stderr)
    services["geometric"] = VisionService(robot)
    t0 = time.perf_counter()
    res = evaluate(robot, services, args.scenes, args.seed, args.width, args.height)
    main_row = res.get("detector+icp", res["geometric"])
    out = dict(main_row) | {
        "ablation": res["geometric"],
        "rows": res,
        "machine": machine_info()
        | {"wall_s": time.perf_counter() - t0, "resolution": [args.width, args.height]},
    }
    write_json_atomic(args.json, out)
    from rich.console import Console
    from rich.table import Table

    t = Table(
        title=f"Perception on {args.scenes} held-out scenes ({args.width}x{args.height}, noise on)"
    )
    for c in (
        "mode",
        "objects",
        "recall",
        "precision",
        "class",
        "face",
        "pos mm med/p95",
        "rot ° med/p95",
        "ADD-S 10%",
        "s/frame med/p95",
    ):
        t.add_column(c, justify="right")

    def f2(d):
        return "—" if d["median"] is None else f"{d['median']:.2f} / {d['p95']:.2f}"

    for name, r in res.items():
        t.add_row(
            name,
            str(r["objects"]),
            f"{r['recall']:.3f}",
            f"{r['precision']:.3f}",
            f"{r['class_accuracy']:.3f}",
            f"{r['face_accuracy']:.3f}",
            f2(r["pos_err_mm"]),
            f2(r["yaw_err_deg"]),
            f"{r['adds_10pct']:.3f}",
            f2(r["time_per_frame_s"]),
        )
    Console(width=150).print(t)
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
