"""Offline tooling: render (or reuse) the training images and train the detector's two stages,
the box finder (:mod:`.detector`) and the block classifier (:mod:`.classifier`).

    python -m qpcastle.perception.train --scenes 600 --val-scenes 60 --stage both --seed 0
    python -m qpcastle.perception.train --cached --stage classifier --threads 1   # from the cache

The defaults (600 + 60 scenes, 20 box-finder epochs, 14 classifier epochs, seed 0) are the
shipped weights' run.

Images are rendered by :mod:`qpcastle.perception.dataset` into shards of 10 scenes
(``views_per_scene`` images each; beside each, the classifier's RoIs) under ``--cache`` and
reused by later runs (``--cached``: train on every shard there).  Training scenes take seeds
from :data:`TRAIN_SEED0`, held-out ones from :data:`VAL_SEED0`; both lie above
:data:`BENCHMARK_SEEDS_BELOW`, below which every benchmark's and test's scene seeds stay, and
the weights' metadata records the ranges used.  Measured on the 2-core development machine:
about 2 s per scene of four 1280 x 720 views (generation and settling included; 660 scenes
in 10 min with ``--workers 2``); with one thread per stage, the detector takes about 0.4 s per
step of 16 images and the classifier 0.25 s per step of 64 crops (each stage about 20 min).

At the end the held-out set is scored: for the box finder, recall at IoU 0.5 (a ground-truth
box matched by any detection) and its own class accuracy on the matched boxes; for the
classifier, accuracy, the accuracy on the look-alike classes and the confusion matrix.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

from .classifier import DEFAULT_CLASSIFIER_WEIGHTS, BlockClassifier, ClassifierNet
from .dataset import (
    DatasetSettings,
    RoiSample,
    Sample,
    load_roi_shards,
    load_shards,
    render_samples,
    write_roi_shard,
    write_shards,
)
from .detector import (
    CLASS_NAMES,
    DEFAULT_WEIGHTS,
    Detector,
    DetectorNet,
    box_iou,
    detection_loss,
)

__all__ = [
    "BENCHMARK_SEEDS_BELOW",
    "TRAIN_SEED0",
    "VAL_SEED0",
    "augment_rois",
    "evaluate",
    "evaluate_classifier",
    "main",
    "render_range",
    "train",
    "train_classifier",
]

_SHARD_SCENES = 10
#: Scene seeds of the training and held-out renders.  Every benchmark and test scene seed lies
#: below BENCHMARK_SEEDS_BELOW, so the two never overlap (tests/test_classifier.py checks the
#: shipped weights' metadata against it).
TRAIN_SEED0 = 10_000_000
VAL_SEED0 = 11_000_000
BENCHMARK_SEEDS_BELOW = 1_000_000


def render_range(
    seed0: int, n_scenes: int, directory: Path, progress=None, workers: int = 1
) -> list[Path]:
    """Shards for scenes seed0 .. seed0 + n_scenes - 1 (rendered where missing, by ``workers``
    processes): detector shards ``scenes_*.npz`` and, beside each, the classifier's
    ``rois_*.npz``.  A shard's content depends on its seeds alone, not on the worker count."""
    starts = list(range(seed0, seed0 + n_scenes, _SHARD_SCENES))
    paths = [Path(directory) / f"scenes_{s0:08d}.npz" for s0 in starts]
    missing = [s0 for s0, path in zip(starts, paths, strict=True) if not path.exists()]
    for _ in range(len(starts) - len(missing)):
        if progress is not None:
            progress()
    if workers > 1 and len(missing) > 1:
        ctx = multiprocessing.get_context("spawn")  # EGL contexts do not survive a fork
        with ProcessPoolExecutor(min(workers, len(missing)), mp_context=ctx) as pool:
            for _ in pool.map(_render_shard, missing, [Path(directory)] * len(missing)):
                if progress is not None:
                    progress()
    else:
        for s0 in missing:
            _render_shard(s0, Path(directory))
            if progress is not None:
                progress()
    return paths


def _render_shard(s0: int, directory: Path) -> None:
    """Render scenes s0 .. s0 + _SHARD_SCENES - 1 into one detector and one classifier shard."""
    from ..model import RobotModel

    robot = RobotModel()
    samples: list[Sample] = []
    rois: list[RoiSample] = []
    for s in range(s0, s0 + _SHARD_SCENES):
        try:
            det, roi = render_samples(s, DatasetSettings(), robot)
        except ValueError:  # the generator found no valid scene for this seed
            continue
        samples += det
        rois += roi
    write_roi_shard(rois, directory, f"rois_{s0:08d}")
    write_shards(samples, directory, f"scenes_{s0:08d}")  # last: its presence marks the shard


def roi_paths(paths: list[Path]) -> list[Path]:
    """The classifier shards beside detector shards ``paths``."""
    return [p.with_name(p.name.replace("scenes_", "rois_")) for p in paths]


def _batch(samples: list[Sample], rng: np.random.Generator):
    xs, targets = [], []
    for s in samples:
        img, boxes = s.image, s.boxes.copy()
        if rng.random() < 0.5:  # a mirrored block is a block of the same class
            img = img[:, ::-1]
            W = img.shape[1]
            boxes[:, [0, 2]] = W - boxes[:, [2, 0]]
        xs.append(torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1))
        targets.append((torch.from_numpy(boxes), torch.from_numpy(s.labels)))
    return torch.stack(xs).float().div(255.0), targets


def evaluate(detector: Detector, samples: list[Sample], iou: float = 0.5) -> dict[str, float]:
    """Recall at ``iou`` and class accuracy of the matched boxes on samples at input size
    (their images are passed to :meth:`Detector.detect` as 400 x 272 'camera' images, which
    the crop then does not cover; so the net is run on them directly)."""
    from .detector import decode, nms

    n_gt = n_hit = n_cls = n_det = 0
    for s in samples:
        x = torch.from_numpy(s.image).permute(2, 0, 1).float().div(255.0)[None]
        with torch.no_grad():
            boxes, obj, cls = (t[0] for t in decode(detector.net(x)))
        prob, label = torch.softmax(cls, -1).max(-1)
        score = torch.sigmoid(obj) * prob
        sel = score >= detector.conf_threshold
        boxes, score, label = boxes[sel], score[sel], label[sel]
        keep = nms(boxes, score, detector.iou_threshold)
        boxes, label = boxes[keep], label[keep]
        n_det += len(keep)
        n_gt += len(s.labels)
        if len(s.labels) == 0 or len(keep) == 0:
            continue
        m = box_iou(torch.from_numpy(s.boxes), boxes)
        best, j = m.max(dim=1)
        hit = best >= iou
        n_hit += int(hit.sum())
        n_cls += int((label[j][hit] == torch.from_numpy(s.labels)[hit]).sum())
    return {
        "recall": n_hit / max(n_gt, 1),
        "class_accuracy": n_cls / max(n_hit, 1),
        "recall_with_class": n_cls / max(n_gt, 1),
        "detections_per_gt": n_det / max(n_gt, 1),
        "n_gt": float(n_gt),
    }


def train(
    train_set: list[Sample],
    epochs: int,
    seed: int,
    batch_size: int = 16,
    lr: float = 2e-3,
    progress=None,
) -> Detector:
    """AdamW with a cosine schedule (one-epoch warm-up) from a fixed seed."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = DetectorNet()
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=5e-4)
    steps_per_epoch = math.ceil(len(train_set) / batch_size)
    total = epochs * steps_per_epoch

    def schedule(step: int) -> float:
        warm = steps_per_epoch
        if step < warm:
            return (step + 1) / warm
        return 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * (step - warm) / max(1, total - warm)))

    sched = torch.optim.lr_scheduler.LambdaLR(opt, schedule)
    net.train()
    for _ in range(epochs):
        order = rng.permutation(len(train_set))
        for b in range(steps_per_epoch):
            x, targets = _batch(
                [train_set[i] for i in order[b * batch_size : (b + 1) * batch_size]], rng
            )
            loss, parts = detection_loss(net(x), targets)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
            opt.step()
            sched.step()
            if progress is not None:
                progress(float(loss.detach()), parts)
    return Detector(net.eval())


def augment_rois(
    x: np.ndarray, scalars: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """A training batch of classifier inputs (B, 4, S, S) and scalars (B, N_SCALARS), changed
    in ways that keep the class: mirrored left-right (p 0.5); shifted by up to 3 px (a box a
    little off); RGB scaled by 0.75-1.25 overall and 0.9-1.1 per channel plus an offset of
    +-0.05 (light and colour); the depth channel offset by +-0.1 (5 mm of z_ref); a rectangle of
    6-18 px covered by a nearer object of random colour (p 0.3, occlusion); the metric box sizes
    scaled by 0.95-1.05 (box jitter).  In place; returns (x, scalars)."""
    n, _, size, _ = x.shape
    flip = rng.random(n) < 0.5
    x[flip] = x[flip, :, :, ::-1]
    for i in range(n):
        dy, dx = rng.integers(-3, 4, size=2)
        x[i] = np.roll(x[i], (int(dy), int(dx)), axis=(1, 2))
        if rng.random() < 0.3:
            h, w = rng.integers(6, 19, size=2)
            r, c = rng.integers(0, size - h + 1), rng.integers(0, size - w + 1)
            x[i, :3, r : r + h, c : c + w] = rng.random((3, 1, 1))
            x[i, 3, r : r + h, c : c + w] = rng.uniform(-1.5, -0.5)
    gain = rng.uniform(0.75, 1.25, (n, 1, 1, 1)) * rng.uniform(0.9, 1.1, (n, 3, 1, 1))
    x[:, :3] = np.clip(x[:, :3] * gain + rng.uniform(-0.05, 0.05, (n, 1, 1, 1)), 0.0, 1.0)
    x[:, 3] = np.clip(x[:, 3] + rng.uniform(-0.1, 0.1, (n, 1, 1)), -1.5, 1.5)
    scalars[:, :2] *= rng.uniform(0.95, 1.05, (n, 2)).astype(np.float32)
    return np.ascontiguousarray(x), scalars


def train_classifier(
    x: np.ndarray,
    scalars: np.ndarray,
    labels: np.ndarray,
    epochs: int,
    seed: int,
    batch_size: int = 64,
    lr: float = 3e-3,
    progress=None,
) -> BlockClassifier:
    """AdamW with a one-cycle schedule from a fixed seed, cross-entropy with label smoothing
    0.05, each batch augmented by :func:`augment_rois`."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = ClassifierNet()
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=5e-4)
    steps_per_epoch = math.ceil(len(labels) / batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=lr, total_steps=epochs * steps_per_epoch, pct_start=0.1
    )
    loss_fn = torch.nn.CrossEntropyLoss(label_smoothing=0.05)
    net.train()
    for _ in range(epochs):
        order = rng.permutation(len(labels))
        for b in range(steps_per_epoch):
            idx = order[b * batch_size : (b + 1) * batch_size]
            xb, sb = augment_rois(x[idx].astype(np.float32), scalars[idx].copy(), rng)
            logits = net(torch.from_numpy(xb), torch.from_numpy(sb))
            loss = loss_fn(logits, torch.from_numpy(labels[idx]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            if progress is not None:
                progress(float(loss.detach()), {})
    return BlockClassifier(net.eval())


@torch.no_grad()
def evaluate_classifier(
    classifier: BlockClassifier, x: np.ndarray, scalars: np.ndarray, labels: np.ndarray
) -> dict:
    """Accuracy, the confusion matrix (rows: true class, columns: read) and the accuracy on
    the look-alike classes of held-out RoIs."""
    from .dataset import LOOK_ALIKES

    pred = []
    for b in range(0, len(labels), 256):
        logits = classifier.net(
            torch.from_numpy(x[b : b + 256].astype(np.float32)),
            torch.from_numpy(scalars[b : b + 256]),
        )
        pred.append(logits.argmax(1).numpy())
    pred = np.concatenate(pred) if pred else np.zeros(0, np.int64)
    n = len(CLASS_NAMES)
    confusion = np.zeros((n, n), dtype=np.int64)
    np.add.at(confusion, (labels, pred), 1)
    alike = np.isin(labels, [CLASS_NAMES.index(c) for g in LOOK_ALIKES for c in g])
    return {
        "class_accuracy": float((pred == labels).mean()) if len(labels) else 0.0,
        "look_alike_accuracy": float((pred[alike] == labels[alike]).mean()) if alike.any() else 0.0,
        "rois": int(len(labels)),
        "confusion": confusion.tolist(),
    }


def _seed_ranges(paths: list[Path]) -> list[list[int]]:
    """[first, last] scene seed ranges (inclusive, merged) of shards named by their first
    seed."""
    starts = sorted(int(p.stem.split("_")[1]) for p in paths)
    out: list[list[int]] = []
    for s0 in starts:
        if out and out[-1][1] + 1 == s0:
            out[-1][1] = s0 + _SHARD_SCENES - 1
        else:
            out.append([s0, s0 + _SHARD_SCENES - 1])
    return out


def main(argv: list[str] | None = None) -> int:
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenes", type=int, default=600, help="training scenes (4 views each)")
    p.add_argument("--val-scenes", type=int, default=60, help="held-out scenes")
    p.add_argument("--cached", action="store_true", help="train on the shards already rendered")
    p.add_argument("--stage", choices=("both", "detector", "classifier"), default="both")
    p.add_argument("--epochs", type=int, default=20, help="detector epochs")
    p.add_argument("--classifier-epochs", type=int, default=14)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--threads", type=int, default=2, help="torch threads for training")
    p.add_argument("--workers", type=int, default=2, help="rendering processes")
    p.add_argument("--cache", type=Path, default=Path("out/detector_data"))
    p.add_argument("--out", type=Path, default=DEFAULT_WEIGHTS)
    p.add_argument("--classifier-out", type=Path, default=DEFAULT_CLASSIFIER_WEIGHTS)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[info]}"),
    )
    t0 = time.perf_counter()
    with Progress(*columns) as bar:
        if a.cached:
            train_paths = sorted((a.cache / "train").glob("scenes_*.npz"))
            val_paths = sorted((a.cache / "val").glob("scenes_*.npz"))
        else:
            n_train = math.ceil(a.scenes / _SHARD_SCENES) * _SHARD_SCENES
            n_val = math.ceil(a.val_scenes / _SHARD_SCENES) * _SHARD_SCENES
            task = bar.add_task("render", total=(n_train + n_val) // _SHARD_SCENES, info="")

            def advance():
                bar.advance(task)

            train_paths = render_range(TRAIN_SEED0, n_train, a.cache / "train", advance, a.workers)
            val_paths = render_range(VAL_SEED0, n_val, a.cache / "val", advance, a.workers)
        t_render = time.perf_counter() - t0
        seeds = {
            "train_scene_seeds": _seed_ranges(train_paths),
            "val_scene_seeds": _seed_ranges(val_paths),
        }
        for r0, r1 in seeds["train_scene_seeds"] + seeds["val_scene_seeds"]:
            if r0 < BENCHMARK_SEEDS_BELOW:
                raise SystemExit(f"training scene seeds {r0}-{r1} overlap the benchmarks' range")

        def progress_of(task):
            def progress(loss, parts):
                info = f"loss {loss:.3f} " + " ".join(f"{k} {v:.2f}" for k, v in parts.items())
                bar.update(task, advance=1, info=info)

            return progress

        if a.stage in ("both", "detector"):
            train_set, val_set = load_shards(train_paths), load_shards(val_paths)
            steps = a.epochs * math.ceil(len(train_set) / a.batch_size)
            task = bar.add_task("train detector", total=steps, info="")
            t1 = time.perf_counter()
            detector = train(train_set, a.epochs, a.seed, a.batch_size, progress=progress_of(task))
            meta = {
                "images": len(train_set),
                "epochs": a.epochs,
                "seed": a.seed,
                **seeds,
                "render_s": round(t_render, 1),
                "train_s": round(time.perf_counter() - t1, 1),
                **evaluate(detector, val_set),
            }
            detector.save(a.out, meta)
            bar.console.print(f"saved {a.out}: " + _summary(meta))
        if a.stage in ("both", "classifier"):
            x, sc, y = load_roi_shards(roi_paths(train_paths))
            vx, vsc, vy = load_roi_shards(roi_paths(val_paths))
            steps = a.classifier_epochs * math.ceil(len(y) / 64)
            task = bar.add_task("train classifier", total=steps, info="")
            t1 = time.perf_counter()
            classifier = train_classifier(
                x, sc, y, a.classifier_epochs, a.seed, progress=progress_of(task)
            )
            meta = {
                "rois": int(len(y)),
                "epochs": a.classifier_epochs,
                "seed": a.seed,
                **seeds,
                "train_s": round(time.perf_counter() - t1, 1),
                "val": evaluate_classifier(classifier, vx, vsc, vy),
            }
            classifier.save(a.classifier_out, meta)
            bar.console.print(f"saved {a.classifier_out}: " + _summary(meta))
    return 0


def _summary(meta: dict) -> str:
    def fmt(v):
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    flat = {k: v for k, v in meta.items() if k != "val"}
    flat.update({k: v for k, v in meta.get("val", {}).items() if k != "confusion"})
    return ", ".join(f"{k} {fmt(v)}" for k, v in flat.items())


if __name__ == "__main__":
    raise SystemExit(main())
