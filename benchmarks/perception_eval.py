"""Perception benchmark: class, resting face and 6D pose of every block from one RGB-D frame,
against ground truth on generated scenes (development or held-out seeds).

    python benchmarks/perception_eval.py --scenes N --seed S --json PATH [--width W --height H]
        [--workers W] [--address RAY_ADDRESS] [--kinds castle,towers,leaning,heap]
        [--rows detector+icp,boxes+icp,geometric] [--confusion-png PATH]
        [--prior-weight W] [--prior-prune P]   # the registration's use of the class prior

Scenes: generated from seeds S, S+1, ... (never the detector's training seeds), of the
``--kinds`` in turn (default all: ``single``: one upright block; ``per_class``: five upright
blocks of distinct classes; ``towers``: five blocks, lying and upright; ``castle``:
config/castle.yaml's eight blocks in any lying posture; ``leaning``: the same with blocks
leaning on others; ``heap``: six towers blocks with heaps of two or three; results per kind
in ``by_kind``), depth noise on; every
third frame has the arm moved into view over the table (the joint state goes to the service,
as on the robot).  Rows: ``detector+icp`` (the shipped detector's two stages: its boxes, and its
classifier's class prior weighed in registration), the ablations ``boxes+icp`` (the boxes
alone, the class left to kiss-icp registration) and ``geometric`` (depth clustering, no
detector).  Scene seeds lie below the training renders' (``BENCHMARK_SEEDS_BELOW``).

Matching: the (true block, observation) pairs closest first, each used once, whose geometric
centres lie within ``MATCH_MM`` (60 mm: about half the longest block, so that a block seen far
off its pose is a matched block with a large error, not a miss and a false positive).  Every
matched block's position error counts, whatever its class read (``pos_err_mm``; the class-right
ones apart, ``pos_err_class_ok_mm``); true blocks left unmatched are ``misses``, observations
left unmatched ``false_positives``.  ``pos_err_all_mm`` has no matching radius for a
ceiling: every true block's distance to the nearest observation, matched or not (a failed
scene's blocks infinitely far; a statistic that falls on one is None).  ``confusion``: true
class against the class read over the matched blocks, and the misses per class (also drawn
as a PNG beside the JSON); ``mistakes``: each block missed or read as another class (scene
index from the seed, kind, block index, true and read class, the pixels of it the camera
saw).  ``class_accuracy`` is over all true blocks (a miss is a
wrong class); ``face_accuracy`` over the blocks whose class was right.  Pose error is
symmetry-aware: the smallest rotation over the class's yaw symmetries; "face" is right when the
same block axis points up (up to symmetry).  ADD-S 10 %: mean closest-point distance of the
surface under the two poses below 10 % of the block's diameter, over all true blocks.  Time per
frame: everything after the render.  The scenes run on Ray actors (:mod:`engine`), each with
the services built once; a scene that raised or whose worker died is counted in
``failed_scenes`` (its blocks are misses); a seed for which the scene generator finds no
valid scene has nothing to perceive: it is listed in ``ungenerated`` and counts nowhere else.
Rates come with their Wilson 95 % interval.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import eta, machine_info, provenance, write_json_atomic  # noqa: E402
from engine import sweep  # noqa: E402
from stats import rate  # noqa: E402

from qpcastle.model import RobotModel  # noqa: E402
from qpcastle.model.block_mesh import render_mesh, surface_points  # noqa: E402
from qpcastle.model.blocks import BLOCK_CLASSES  # noqa: E402
from qpcastle.perception import VisionService, VisionSettings  # noqa: E402
from qpcastle.perception.train import BENCHMARK_SEEDS_BELOW  # noqa: E402
from qpcastle.sim import RGBDCamera, SceneSettings, generate_scene, scene_world  # noqa: E402
from qpcastle.sim.truth import block_poses  # noqa: E402

MATCH_MM = 60.0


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


ROWS = ("detector+icp", "boxes+icp", "geometric")


def make_services(
    weights: str | None = None,
    classifier: str | None = None,
    rows: tuple = ROWS,
    prior_prune: float | None = None,
    prior_weight: float | None = None,
) -> dict:
    """A worker's vision services of ``rows``: ``detector+icp`` (both detector stages: the
    boxes and the classifier's class prior), ``boxes+icp`` (the boxes alone, the class left
    to registration) and ``geometric`` (depth clustering, no detector), with the robot
    model.  ``prior_prune``, ``prior_weight``: the registration's settings of those names
    (default: its own)."""
    robot = RobotModel()
    services = {}
    settings = VisionSettings()
    given = {"prior_prune": prior_prune, "prior_weight": prior_weight}
    update = {k: v for k, v in given.items() if v is not None}
    if update:
        registration = type(settings.registration)(**(settings.registration.model_dump() | update))
        settings = settings.model_copy(update={"registration": registration})
    try:
        from qpcastle.perception.classifier import BlockClassifier
        from qpcastle.perception.detector import Detector

        det = Detector.load(weights) if weights else Detector.load()
        cls = BlockClassifier.load(classifier) if classifier else BlockClassifier.load()
        if "detector+icp" in rows:
            services["detector+icp"] = VisionService(
                robot, detector=det, settings=settings, classifier=cls
            )
        if "boxes+icp" in rows:
            services["boxes+icp"] = VisionService(robot, detector=det, settings=settings)
    except (ImportError, FileNotFoundError, ValueError, TypeError) as exc:
        print(f"  no detector ({exc}): geometric-only ablation alone", file=sys.stderr)
        cls = None
    if "geometric" in rows or not services:
        services["geometric"] = VisionService(robot)
    return {"robot": robot, "services": services, "classifier": cls}


def classifier_alone(classifier, frame, names: list[str], min_pixels: int = 60) -> list:
    """(true class, class read) of the classifier alone on each block's visible box (from the
    frame's segmentation; blocks of at least ``min_pixels`` visible pixels)."""
    boxes, true = [], []
    for i, name in enumerate(names):
        rows, cols = np.nonzero(frame.segmentation == i)
        if rows.size >= min_pixels:
            boxes.append((cols.min(), rows.min(), cols.max() + 1, rows.max() + 1))
            true.append(name)
    k = frame.intrinsics
    probs = classifier.probabilities(frame.rgb, frame.depth, boxes, k.fx, k.fy)
    return [(t, list(BLOCK_CLASSES)[int(np.argmax(p))]) for t, p in zip(true, probs, strict=True)]


def _match(true: list, obs: list) -> list[tuple[int, int]]:
    """(true index, observation index) pairs, closest centres first, each used once, within
    ``MATCH_MM``."""
    pairs = sorted(
        (float(np.linalg.norm(c_obs - t[2]) * 1e3), i, j)
        for j, (_, c_obs) in enumerate(obs)
        for i, t in enumerate(true)
    )
    used_t, used_o, out = set(), set(), []
    for d, i, j in pairs:
        if d > MATCH_MM or i in used_t or j in used_o:
            continue
        used_t.add(i)
        used_o.add(j)
        out.append((i, j))
    return out


#: The scene kinds of ``--kinds``: the castle ones use config/castle.yaml's eight classes.
_CASTLE_CLASSES = (
    "X2-Y2-Z2", "X2-Y2-Z2", "X1-Y1-Z2", "X1-Y1-Z2", "X1-Y1-Z2", "X1-Y1-Z2", "X1-Y4-Z2",
    "X1-Y2-Z2-TWINFILLET",
)  # fmt: skip
_LYING = ("upright", "side", "upside_down", "end")
SCENE_KINDS = {
    "single": {"kind": "single"},
    "per_class": {"kind": "per_class", "n_blocks": 5, "postures": ("upright",)},
    "towers": {"kind": "towers", "n_blocks": 5, "postures": ("upright", "side", "upside_down")},
    "castle": {"kind": "castle", "classes": _CASTLE_CLASSES, "postures": _LYING},
    "leaning": {"kind": "castle", "classes": _CASTLE_CLASSES, "postures": (*_LYING, "leaning")},
    "heap": {"kind": "towers", "n_blocks": 6, "postures": (*_LYING, "heap")},
}


def scene_settings(kind: str) -> SceneSettings:
    """The generator's settings of the ``--kinds`` entry ``kind``."""
    return SceneSettings(**SCENE_KINDS[kind])


def eval_scene(k: int, seed: int, width: int, height: int, kind: str = "", *, state: dict) -> dict:
    """Scene ``k`` of the sweep from ``seed``, of ``kind`` (default: per_class on even k,
    towers on odd; the arm in view every third): per service, its counts and per-block
    errors."""
    robot, services = state["robot"], state["services"]
    rng = np.random.default_rng([seed, k])
    kind = kind or ("per_class" if k % 2 == 0 else "towers")
    try:
        scene = generate_scene(scene_settings(kind), seed + k, robot)
    except ValueError as exc:  # the generator found no valid scene: nothing to perceive
        return {"scene": k, "kind": kind, "rows": {}, "blocks": 0, "ungenerated": str(exc)}
    world = scene_world(scene, robot)
    q_arm = None
    if k % 3 == 2:
        q_arm = _arm_in_view(rng, world)
        world.set_arm_qpos(q_arm)
    with RGBDCamera(world.model, width=width, height=height, seed=seed + k) as cam:
        frame = cam.capture(world.data)
    truth = block_poses(world)
    visible = [int(np.count_nonzero(frame.segmentation == i)) for i in range(len(scene.blocks))]
    true = []
    for i, b in enumerate(scene.blocks):
        T = truth[f"block_{i}_{b.class_name}"]
        true.append((b.class_name, T, T.act(_centre_local(b.class_name))))
    out = {}
    for name, service in services.items():
        t0 = time.perf_counter()
        obs = service.observe(
            frame,
            q_arm=q_arm if q_arm is not None else world.arm_qpos(),
            gripper_width=world.gripper.width(world.data),
        )
        dt = time.perf_counter() - t0
        seen = [(o, o.T_world_block.act(_centre_local(o.class_name))) for o in obs]
        r = {"objects": len(true), "observations": len(obs), "time_s": dt, "matched": 0}
        r |= {"class_ok": 0, "face_ok": 0, "adds": 0, "pos": [], "pos_class_ok": [], "rot": []}
        # every true block's distance to the nearest observation, matched or not (inf when
        # nothing was seen): position errors with no matching radius as their ceiling
        centres = np.array([c for _, c in seen]).reshape(-1, 3)
        r["pos_all"] = [
            float(np.min(np.linalg.norm(centres - c, axis=1)) * 1e3) if len(centres) else np.inf
            for _, _, c in true
        ]
        r["pairs"] = []  # (true class, read class) of the matched blocks
        r["margins"] = []  # (true class, read class, runner-up, class margin) of the matched
        r["true_classes"] = [c for c, _, _ in true]
        matches = _match(true, seen)
        matched = {i for i, _ in matches}
        # the blocks missed or read as another class, with how much of them the camera saw
        r["mistakes"] = [
            {"block": i, "true": true[i][0], "read": None, "visible_px": visible[i]}
            for i in range(len(true))
            if i not in matched
        ]
        for i, j in matches:
            cname, T, c_true = true[i]
            o, c_obs = seen[j]
            r["matched"] += 1
            r["pairs"].append((cname, o.class_name))
            margin = o.class_margin if np.isfinite(o.class_margin) else None
            r["margins"].append((cname, o.class_name, o.runner_up, margin))
            err = float(np.linalg.norm(c_obs - c_true) * 1e3)
            r["pos"].append(err)
            if o.class_name != cname:
                r["mistakes"].append(
                    {"block": i, "true": cname, "read": o.class_name, "visible_px": visible[i]}
                )
                continue
            r["class_ok"] += 1
            r["pos_class_ok"].append(err)
            R_o = o.T_world_block.rotation
            r["face_ok"] += int(_face_ok(cname, T.rotation, R_o))
            r["rot"].append(_rot_err_deg(cname, T.rotation, R_o))
            r["adds"] += int(_adds_ok(cname, T, o.T_world_block))
        out[name] = r
    alone = []
    if state.get("classifier") is not None:
        alone = classifier_alone(state["classifier"], frame, [b.class_name for b in scene.blocks])
    return {"scene": k, "kind": kind, "rows": out, "blocks": len(true), "classifier": alone}


def failed_scene(job: tuple, reason: str, tb: str | None = None) -> dict:
    kind = job[4] if len(job) > 4 else ""
    spec = SCENE_KINDS[kind or "towers"]
    n = spec.get("n_blocks") or len(spec.get("classes", ())) or 1
    return {
        "scene": job[0],
        "kind": kind,
        "error": reason,
        "traceback": tb,
        "rows": {},
        "blocks": n,
    }


def _stats(v: list[float]) -> dict:
    """median, p95 and max of ``v``; None for none, or for an infinite one (a statistic that
    falls on a block no observation was near)."""

    def finite(x: float) -> float | None:
        return float(x) if np.isfinite(x) else None

    return {
        "median": finite(np.median(v)) if v else None,
        "p95": finite(np.percentile(v, 95)) if v else None,
        "max": finite(np.max(v)) if v else None,
    }


def confusion(rows: list[dict]) -> dict:
    """Per-class confusion of the matched blocks: ``matrix`` rows the true class, columns the
    class read, and ``missed`` (per true class, the blocks not matched), in ``classes``
    order."""
    names = list(BLOCK_CLASSES)
    m = np.zeros((len(names), len(names)), dtype=int)
    for r in rows:
        for t, o in r.get("pairs", []):
            m[names.index(t), names.index(o)] += 1
    per_class = np.zeros(len(names), dtype=int)
    for r in rows:
        for c in r.get("true_classes", []):
            per_class[names.index(c)] += 1
    missed = np.maximum(per_class - m.sum(axis=1), 0)
    return {"classes": names, "matrix": m.tolist(), "missed": missed.tolist()}


def draw_confusion(conf: dict, path: Path, title: str) -> Path:
    """The confusion matrix as a PNG (counts in the cells, rows normalised for the colour),
    written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = conf["classes"]
    m = np.array(conf["matrix"], dtype=float)
    missed = np.array(conf["missed"], dtype=float)
    full = np.concatenate([m, missed[:, None]], axis=1)
    norm = full / np.maximum(full.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(9.5, 8))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(full.shape[0]):
        for j in range(full.shape[1]):
            if full[i, j]:
                ax.text(j, i, f"{int(full[i, j])}", ha="center", va="center", fontsize=7,
                        color="white" if norm[i, j] > 0.5 else "black")  # fmt: skip
    ax.set_xticks(range(len(names) + 1), [*names, "missed"], rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    ax.set_xlabel("class read")
    ax.set_ylabel("true class")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path


#: The class margins at which :func:`margin_table` counts the readings a second look would take.
MARGINS = (0.02, 0.05, 0.1)


def margin_table(margins: list) -> dict:
    """How well the registration's class margin flags its own class errors: per threshold
    m of :data:`MARGINS`, of the matched blocks read as the wrong class and as the right
    one, how many read with a margin below m (those a second look would be asked for), and
    how many errors had the true class as their runner-up."""
    wrong = [x for x in margins if x[0] != x[1]]
    right = [x for x in margins if x[0] == x[1]]

    def low(rows, m):
        return sum(1 for x in rows if x[3] is not None and x[3] < m)

    return {
        "errors": len(wrong),
        "correct": len(right),
        "errors_runner_up_true": sum(1 for x in wrong if x[2] == x[0]),
        "below": {f"{m:g}": {"errors": low(wrong, m), "correct": low(right, m)} for m in MARGINS},
    }


def summarise(scenes: list[dict], names: list[str], n_objects: int) -> dict:
    """Per service, the rates (with Wilson intervals) and error statistics over ``scenes``
    (their per-scene rows; a failed scene's blocks, ``n_objects`` if it does not say, count as
    misses)."""
    out = {}
    for name in names:
        made = [s for s in scenes if not s.get("ungenerated")]
        rows = [s["rows"][name] for s in made if name in s["rows"]]
        failed = len(made) - len(rows)
        lost = sum(s.get("blocks", n_objects) for s in made if name not in s["rows"])
        objects = sum(r["objects"] for r in rows) + lost
        matched = sum(r["matched"] for r in rows)
        observations = sum(r["observations"] for r in rows)
        class_ok = sum(r["class_ok"] for r in rows)
        face_ok = sum(r["face_ok"] for r in rows)
        adds = sum(r["adds"] for r in rows)

        def cat(key: str, rows=rows) -> list[float]:
            return [x for r in rows for x in r[key]]

        rec, cls = rate(matched, objects), rate(class_ok, objects)
        prec, face, adds_r = (
            rate(matched, max(observations, 1)),
            rate(face_ok, max(class_ok, 1)),
            rate(adds, max(objects, 1)),
        )
        # a failed scene's blocks are misses: infinitely far from any observation
        pos_all = cat("pos_all") + [np.inf] * lost
        out[name] = {
            "scenes": len(made),
            "ungenerated_scenes": len(scenes) - len(made),
            "failed_scenes": failed,
            "objects": objects,
            "misses": objects - matched,
            "false_positives": observations - matched,
            "recall": rec["rate"],
            "recall_ci95": rec["ci95"],
            "precision": matched / max(observations, 1),
            "precision_ci95": prec["ci95"],
            "class_accuracy": cls["rate"],
            "class_accuracy_ci95": cls["ci95"],
            "face_accuracy": face_ok / max(class_ok, 1),
            "face_accuracy_ci95": face["ci95"],
            "pos_err_mm": _stats(cat("pos")),
            "pos_err_all_mm": _stats(pos_all),
            "pos_err_class_ok_mm": _stats(cat("pos_class_ok")),
            "yaw_err_deg": _stats(cat("rot")),
            "adds_10pct": adds / max(objects, 1),
            "adds_10pct_ci95": adds_r["ci95"],
            "time_per_frame_s": _stats([r["time_s"] for r in rows]),
            "confusion": confusion(rows),
            "class_margin": margin_table(
                cat("margins") if all("margins" in r for r in rows) else []
            ),
            "mistakes": [
                {"scene": sc["scene"], "kind": sc.get("kind", "")} | m
                for sc in scenes
                if name in sc["rows"]
                for m in sc["rows"][name].get("mistakes", [])
            ],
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
    p.add_argument(
        "--classifier", type=Path, default=None, help="classifier weights (default: shipped)"
    )
    p.add_argument(
        "--prior-prune",
        type=float,
        default=None,
        help="classes the classifier gives less than this are not tried (default: the "
        "registration's setting)",
    )
    p.add_argument(
        "--prior-weight",
        type=float,
        default=None,
        help="weight of the classifier's log-probability in the registration's ranking "
        "(default: the registration's setting)",
    )
    p.add_argument(
        "--rows", default=",".join(ROWS), help=f"comma-separated services ({', '.join(ROWS)})"
    )
    p.add_argument(
        "--confusion-png", type=Path, default=None, help="default: the JSON path with .png"
    )
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="Ray actors")
    p.add_argument("--address", default=None, help="an existing Ray cluster (default: start one)")
    p.add_argument(
        "--kinds",
        default=None,
        help=f"comma-separated scene kinds, in turn (default all: {', '.join(SCENE_KINDS)})",
    )
    args = p.parse_args(argv)
    kinds = (
        [k.strip() for k in args.kinds.split(",") if k.strip()] if args.kinds else list(SCENE_KINDS)
    )
    bad = [k for k in kinds if k not in SCENE_KINDS]
    if bad or (args.kinds is not None and not kinds):
        p.error(f"--kinds: unknown {', '.join(bad) or '(none)'}: expected some of "
                f"{', '.join(SCENE_KINDS)}")  # fmt: skip
    rows = tuple(r.strip() for r in args.rows.split(",") if r.strip())
    if not rows or any(r not in ROWS for r in rows):
        p.error(f"--rows: expected some of {', '.join(ROWS)}, got '{args.rows}'")
    if args.seed + args.scenes > BENCHMARK_SEEDS_BELOW or args.seed < 0:
        p.error(f"--seed: scene seeds must lie in [0, {BENCHMARK_SEEDS_BELOW}) (the detector's "
                "training renders use the seeds above)")  # fmt: skip
    prov = provenance(
        list(range(args.seed, args.seed + args.scenes)),
        sys.argv[1:] if argv is None else list(argv),
    )
    t0 = time.perf_counter()
    jobs = [
        (k, args.seed, args.width, args.height, kinds[k % len(kinds)] if kinds else "")
        for k in range(args.scenes)
    ]
    done = [0]

    def on_row(job: tuple, row: dict) -> None:
        done[0] += 1
        reason = row.get("error") or row.get("ungenerated")
        note = f"  {reason}" if reason else ""
        print(
            f"  scene {done[0]}/{args.scenes} {eta(done[0], args.scenes, t0)}{note}",
            file=sys.stderr,
        )

    weights = str(args.weights) if args.weights else None
    scenes = sweep(
        "perception_eval:eval_scene",
        jobs,
        args.workers,
        failed_scene,
        on_row,
        address=args.address,
        setup_ref="perception_eval:make_services",
        setup_args=(
            weights,
            str(args.classifier) if args.classifier else None,
            rows,
            args.prior_prune,
            args.prior_weight,
        ),
    )
    names = sorted({n for s in scenes for n in s["rows"]}, key=lambda n: ROWS.index(n))
    res = summarise(scenes, names or ["geometric"], 5)
    main_name = names[0] if names else "geometric"
    main_row = res[main_name]
    by_kind = {
        kind: summarise([s for s in scenes if s.get("kind") == kind], [main_name], 5)[main_name]
        for kind in dict.fromkeys(s.get("kind") for s in scenes)
        if kind
    }
    alone = [pair for s in scenes for pair in s.get("classifier", [])]
    right = rate(sum(t == o for t, o in alone), max(len(alone), 1))
    out = dict(main_row) | {
        "classifier_alone": {
            "boxes": len(alone),
            "class_accuracy": right["rate"],
            "class_accuracy_ci95": right["ci95"],
            "confusion": confusion([{"pairs": alone, "true_classes": [t for t, _ in alone]}]),
        },
        "by_kind": by_kind,
        "ablation": res.get("geometric"),
        "rows": res,
        "failures": [{"scene": s["scene"], "error": s["error"]} for s in scenes if s.get("error")],
        "ungenerated": [
            {"scene": s["scene"], "kind": s["kind"], "reason": s["ungenerated"]}
            for s in scenes
            if s.get("ungenerated")
        ],
        "machine": machine_info()
        | {"wall_s": time.perf_counter() - t0, "resolution": [args.width, args.height]},
        "provenance": prov | {"workers": args.workers},
    }
    write_json_atomic(args.json, out)
    png = args.confusion_png or args.json.with_suffix(".png")
    draw_confusion(
        main_row["confusion"], png,
        f"{main_name}: {main_row['objects']} blocks, {args.scenes} scenes from seed {args.seed}",
    )  # fmt: skip
    from rich.console import Console
    from rich.table import Table

    t = Table(
        title=f"Perception on {args.scenes} scenes, seeds {args.seed}-"
        f"{args.seed + args.scenes - 1} ({args.width}x{args.height}, noise on)"
    )
    for c in (
        "mode",
        "objects",
        "recall",
        "precision",
        "class",
        "face",
        "pos mm med/p95",
        "pos all p95",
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
            "—" if r["pos_err_all_mm"]["p95"] is None else f"{r['pos_err_all_mm']['p95']:.2f}",
            f2(r["yaw_err_deg"]),
            f"{r['adds_10pct']:.3f}",
            f2(r["time_per_frame_s"]),
        )
    Console(width=150).print(t)
    if alone:
        print(
            f"the classifier alone, on the true boxes: {right['rate']:.3f} "
            f"({right['ci95'][0]:.3f}-{right['ci95'][1]:.3f}) of {len(alone)}"
        )
    print(f"wrote {args.json} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
