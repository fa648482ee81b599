"""Offline tooling: render (or reuse) the training images and train the block detector.

    python -m qpcastle.perception.train --images 1600 --epochs 30 --seed 0 \
        --out qpcastle/perception/weights/detector.pt

Images are rendered by :mod:`qpcastle.perception.dataset` into shards of 10 scenes
(``views_per_scene`` images each) under ``--cache`` and reused by later runs; the training
scenes use seeds 0, 1, ..., the held-out ones seeds from 100000.  Measured on the 2-core
development machine: about 0.25 s per rendered image (scene generation and settling
included) and about 20 ms per image per training step (272 x 400 input, 2 threads), so the
defaults (1600 images, 30 epochs) take about 7 min to render and 16 min to train.

At the end the held-out set is scored: recall at IoU 0.5 (a ground-truth box matched by any
detection) and class accuracy of the matched detections.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import torch

from .dataset import DatasetSettings, Sample, load_shards, render_samples, write_shards
from .detector import DEFAULT_WEIGHTS, Detector, DetectorNet, box_iou, detection_loss

__all__ = ["evaluate", "main", "render_range", "train"]

_SHARD_SCENES = 10
VAL_SEED0 = 100000


def render_range(seed0: int, n_scenes: int, directory: Path, progress=None) -> list[Path]:
    """Shards for scenes seed0 .. seed0 + n_scenes - 1 (rendered where missing)."""
    from ..model import RobotModel

    robot = RobotModel()
    paths = []
    for s0 in range(seed0, seed0 + n_scenes, _SHARD_SCENES):
        path = Path(directory) / f"scenes_{s0:06d}.npz"
        if not path.exists():
            samples: list[Sample] = []
            for s in range(s0, s0 + _SHARD_SCENES):
                try:
                    samples += render_samples(s, DatasetSettings(), robot)
                except ValueError:  # the generator found no valid scene for this seed
                    continue
            write_shards(samples, directory, path.stem)
        paths.append(path)
        if progress is not None:
            progress()
    return paths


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


def main(argv: list[str] | None = None) -> int:
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--images", type=int, default=1600, help="training images (4 per scene)")
    p.add_argument("--val-images", type=int, default=80, help="held-out images")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--cache", type=Path, default=Path("out/detector_data"))
    p.add_argument("--out", type=Path, default=DEFAULT_WEIGHTS)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    views = DatasetSettings().views_per_scene
    n_train = math.ceil(a.images / views / _SHARD_SCENES) * _SHARD_SCENES
    n_val = math.ceil(a.val_images / views / _SHARD_SCENES) * _SHARD_SCENES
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
        task = bar.add_task("render", total=(n_train + n_val) // _SHARD_SCENES, info="shards")
        train_paths = render_range(0, n_train, a.cache / "train", lambda: bar.advance(task))
        val_paths = render_range(VAL_SEED0, n_val, a.cache / "val", lambda: bar.advance(task))
        train_set = load_shards(train_paths)[: a.images]
        val_set = load_shards(val_paths)[: a.val_images]
        t_render = time.perf_counter() - t0
        steps = a.epochs * math.ceil(len(train_set) / a.batch_size)
        task = bar.add_task("train", total=steps, info="")

        def progress(loss, parts):
            info = f"loss {loss:.3f} " + " ".join(f"{k} {v:.2f}" for k, v in parts.items())
            bar.update(task, advance=1, info=info)

        detector = train(train_set, a.epochs, a.seed, a.batch_size, progress=progress)
    t_train = time.perf_counter() - t0 - t_render
    metrics = evaluate(detector, val_set)
    meta = {
        "images": len(train_set),
        "epochs": a.epochs,
        "seed": a.seed,
        "render_s": round(t_render, 1),
        "train_s": round(t_train, 1),
        **metrics,
    }
    detector.save(a.out, meta)
    print(
        f"saved {a.out} ({a.out.stat().st_size / 1e6:.2f} MB): "
        + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in meta.items())
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
