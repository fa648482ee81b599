"""The block detector: a small single-stage, anchor-free, grid-based detector of the YOLO family.

Input.  The table window :data:`CROP_UV` of the camera image (normalised (u, v) corners; the
blocks, the box and the arm's working space lie inside it) resized to :data:`INPUT_HW`
(272 x 400 px: half resolution for the 1280 x 720 camera), RGB scaled to [0, 1].

Network.  A CNN backbone of 3 x 3 convolutions with BatchNorm and SiLU (strides 2, 4, 8, 16),
the stride-16 features upsampled and fused with the stride-8 ones, and a 1 x 1 head on the
stride-8 grid (34 x 50 cells).  Each cell (i, j) with centre c = ((j + 0.5) s, (i + 0.5) s),
s = 8 px, predicts

    objectness o (logit), box (tx, ty, tw, th), class logits z (11,)
    cx = c_x + s (4 sigmoid(tx) - 2),  cy = c_y + s (4 sigmoid(ty) - 2)   (within 2 cells)
    w = P exp(tw),  h = P exp(th)                                           (prior P = 32 px)

and its score for class k is sigmoid(o) softmax(z)_k.  One forward pass gives every cell's
box; :meth:`Detector.detect` keeps boxes with score >= 0.25 (the best class per cell) and runs
class-agnostic non-maximum suppression at IoU 0.45 (one block gives one box even where two
classes compete for it).

Training targets (:func:`detection_loss`).  Centre sampling: a cell is positive for a ground-
truth box when its centre lies inside the box and within 1.5 cells of the box centre (the cell
holding the centre always is); a cell claimed by several boxes takes the smallest.  Loss =
BCE(objectness, all cells) + 5 GIoU loss + 1 L1 on the (cx, cy, log w, log h) residuals in
cells + CE(classes), the latter three over the positives, each summed and divided by the
number of positives (YOLOX's normalisation).

Weights ship with the package (:data:`DEFAULT_WEIGHTS`, fp16) and are loaded with
:meth:`Detector.load`; nothing is downloaded or trained at run time.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..model.blocks import BLOCK_CLASSES
from .weights_file import load_state, read_weights, write_weights

__all__ = [
    "CROP_UV",
    "DEFAULT_WEIGHTS",
    "INPUT_HW",
    "Detection",
    "Detector",
    "DetectorNet",
    "box_iou",
    "decode",
    "detection_loss",
    "nms",
]

#: Normalised (u, v) corners (top-left, bottom-right) of the window the detector sees.
CROP_UV = ((0.25, 88.0 / 360.0), (0.875, 1.0))
#: Network input (H, W) in px.
INPUT_HW = (272, 400)
STRIDE = 8
BOX_PRIOR = 32.0
CLASS_NAMES = tuple(BLOCK_CLASSES)
DEFAULT_WEIGHTS = Path(__file__).with_name("weights") / "detector.pt"
_FORMAT = "qpcastle-detector"
_VERSION = 1


@dataclass(frozen=True)
class Detection:
    """A detected block: ``bbox_xyxy`` (4,) full-image pixels (x0, y0, x1, y1), the class name
    of :data:`~qpcastle.model.blocks.BLOCK_CLASSES`, and its score in [0, 1]."""

    bbox_xyxy: np.ndarray
    class_name: str
    score: float


# ----------------------------------------------------------------------------------------------
# The network


def _conv(c_in: int, c_out: int, stride: int = 1, k: int = 3) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, k, stride, k // 2, bias=False), nn.BatchNorm2d(c_out), nn.SiLU()
    )


class DetectorNet(nn.Module):
    """Backbone, neck and head (see the module docstring).  ``forward`` maps images (B, 3, H, W)
    in [0, 1] to raw outputs (B, 5 + C, H / 8, W / 8): objectness logit, tx, ty, tw, th, class
    logits."""

    def __init__(self, num_classes: int = len(CLASS_NAMES), width: int = 48):
        super().__init__()
        w = width
        self.num_classes = num_classes
        self.width = width
        self.stem = nn.Sequential(_conv(3, 16, 2), _conv(16, 32, 2))  # stride 4
        self.p3 = nn.Sequential(_conv(32, w, 2), _conv(w, w))  # stride 8
        self.p4 = nn.Sequential(_conv(w, 2 * w, 2), _conv(2 * w, 2 * w), _conv(2 * w, 2 * w))
        self.fuse = nn.Sequential(_conv(3 * w, w, k=1), _conv(w, w), _conv(w, w))
        self.head = nn.Conv2d(w, 5 + num_classes, 1)
        with torch.no_grad():  # start with a low objectness prior (few cells hold a block)
            self.head.bias.zero_()
            self.head.bias[0] = -4.6

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        p3 = self.p3(self.stem(x))
        p4 = self.p4(p3)
        up = F.interpolate(p4, size=p3.shape[-2:], mode="nearest")
        return self.head(self.fuse(torch.cat([p3, up], dim=1)))


def _grid(h: int, w: int, device=None) -> tuple[torch.Tensor, torch.Tensor]:
    ys, xs = torch.meshgrid(
        torch.arange(h, device=device), torch.arange(w, device=device), indexing="ij"
    )
    return (xs.float() + 0.5) * STRIDE, (ys.float() + 0.5) * STRIDE


def decode(raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Raw outputs (B, 5 + C, h, w) → boxes (B, h w, 4) xyxy input px, objectness logits
    (B, h w), class logits (B, h w, C)."""
    B, _, h, w = raw.shape
    cx0, cy0 = _grid(h, w, raw.device)
    t = raw.flatten(2).transpose(1, 2)  # (B, hw, 5 + C)
    cx = cx0.flatten() + STRIDE * (4.0 * torch.sigmoid(t[..., 1]) - 2.0)
    cy = cy0.flatten() + STRIDE * (4.0 * torch.sigmoid(t[..., 2]) - 2.0)
    bw = BOX_PRIOR * torch.exp(t[..., 3].clamp(-6.0, 4.0))
    bh = BOX_PRIOR * torch.exp(t[..., 4].clamp(-6.0, 4.0))
    boxes = torch.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], dim=-1)
    return boxes, t[..., 0], t[..., 5:]


# ----------------------------------------------------------------------------------------------
# Boxes


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU matrix (N, M) of xyxy boxes a (N, 4) and b (M, 4)."""
    lt = torch.maximum(a[:, None, :2], b[None, :, :2])
    rb = torch.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    area_a = (a[:, 2:] - a[:, :2]).clamp(min=0).prod(-1)
    area_b = (b[:, 2:] - b[:, :2]).clamp(min=0).prod(-1)
    return inter / (area_a[:, None] + area_b[None, :] - inter).clamp(min=1e-9)


def nms(
    boxes: torch.Tensor,
    scores: torch.Tensor,
    iou_threshold: float = 0.45,
    class_ids: torch.Tensor | None = None,
) -> torch.Tensor:
    """Greedy non-maximum suppression: indices of the kept boxes, by decreasing score.

    A box is dropped when its IoU with a kept, higher-scoring box exceeds ``iou_threshold``;
    with ``class_ids``, only boxes of the same class suppress each other.
    """
    if boxes.numel() == 0:
        return torch.zeros(0, dtype=torch.long)
    order = torch.argsort(scores, descending=True)
    iou = box_iou(boxes[order], boxes[order])
    if class_ids is not None:
        c = class_ids[order]
        iou = iou * (c[:, None] == c[None, :])
    suppressed = torch.zeros(len(order), dtype=torch.bool)
    keep = []
    for i in range(len(order)):
        if suppressed[i]:
            continue
        keep.append(i)
        suppressed |= iou[i] > iou_threshold
    return order[torch.tensor(keep, dtype=torch.long)]


# ----------------------------------------------------------------------------------------------
# Training loss


def assign_targets(gt_boxes: torch.Tensor, h: int, w: int, radius: float = 1.5):
    """Centre sampling for one image: (h w,) index of the assigned ground-truth box per cell,
    -1 for negatives.  ``gt_boxes`` (M, 4) xyxy input px."""
    cx0, cy0 = (g.flatten() for g in _grid(h, w, gt_boxes.device))
    assigned = torch.full((h * w,), -1, dtype=torch.long, device=gt_boxes.device)
    if len(gt_boxes) == 0:
        return assigned
    gcx = (gt_boxes[:, 0] + gt_boxes[:, 2]) / 2
    gcy = (gt_boxes[:, 1] + gt_boxes[:, 3]) / 2
    inside = (
        (cx0[None] > gt_boxes[:, None, 0])
        & (cx0[None] < gt_boxes[:, None, 2])
        & (cy0[None] > gt_boxes[:, None, 1])
        & (cy0[None] < gt_boxes[:, None, 3])
    )
    near = ((cx0[None] - gcx[:, None]).abs() < radius * STRIDE) & (
        (cy0[None] - gcy[:, None]).abs() < radius * STRIDE
    )
    pos = inside & near
    centre_cell = (gcy // STRIDE).long().clamp(0, h - 1) * w + (gcx // STRIDE).long().clamp(
        0, w - 1
    )
    pos[torch.arange(len(gt_boxes)), centre_cell] = True
    area = (gt_boxes[:, 2:] - gt_boxes[:, :2]).prod(-1)
    cost = torch.where(pos, area[:, None], torch.full_like(pos, float("inf"), dtype=area.dtype))
    best, idx = cost.min(dim=0)
    assigned[torch.isfinite(best)] = idx[torch.isfinite(best)]
    return assigned


def _giou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    lt = torch.maximum(a[:, :2], b[:, :2])
    rb = torch.minimum(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    union = (a[:, 2:] - a[:, :2]).prod(-1) + (b[:, 2:] - b[:, :2]).prod(-1) - inter
    iou = inter / union.clamp(min=1e-9)
    hull = (torch.maximum(a[:, 2:], b[:, 2:]) - torch.minimum(a[:, :2], b[:, :2])).prod(-1)
    return iou - (hull - union) / hull.clamp(min=1e-9)


def detection_loss(raw: torch.Tensor, targets: list[tuple[torch.Tensor, torch.Tensor]]):
    """Loss of a batch (module docstring).  ``targets``: per image (boxes (M, 4) xyxy input px,
    labels (M,) class indices).  Returns (total, dict of the parts as floats)."""
    B, _, h, w = raw.shape
    boxes, obj, cls = decode(raw)
    t = raw.flatten(2).transpose(1, 2)
    obj_target = torch.zeros_like(obj)
    pred_b, gt_b, pred_c, gt_c, pred_t, gt_t = [], [], [], [], [], []
    cx0, cy0 = (g.flatten() for g in _grid(h, w, raw.device))
    for i, (gb, gl) in enumerate(targets):
        a = assign_targets(gb, h, w)
        pos = a >= 0
        if not pos.any():
            continue
        obj_target[i, pos] = 1.0
        g = gb[a[pos]]
        pred_b.append(boxes[i, pos])
        gt_b.append(g)
        pred_c.append(cls[i, pos])
        gt_c.append(gl[a[pos]])
        gcx, gcy = (g[:, 0] + g[:, 2]) / 2, (g[:, 1] + g[:, 3]) / 2
        gw, gh = (g[:, 2] - g[:, 0]).clamp(min=1), (g[:, 3] - g[:, 1]).clamp(min=1)
        pred_t.append(
            torch.stack(
                [
                    4.0 * torch.sigmoid(t[i, pos, 1]) - 2.0,
                    4.0 * torch.sigmoid(t[i, pos, 2]) - 2.0,
                    t[i, pos, 3],
                    t[i, pos, 4],
                ],
                -1,
            )
        )
        gt_t.append(
            torch.stack(
                [
                    (gcx - cx0[pos]) / STRIDE,
                    (gcy - cy0[pos]) / STRIDE,
                    torch.log(gw / BOX_PRIOR),
                    torch.log(gh / BOX_PRIOR),
                ],
                -1,
            )
        )
    n_pos = max(1, sum(len(p) for p in pred_b))
    l_obj = F.binary_cross_entropy_with_logits(obj, obj_target, reduction="sum") / n_pos
    if pred_b:
        pb, gb_, pt, gt_ = (torch.cat(x) for x in (pred_b, gt_b, pred_t, gt_t))
        l_box = (1.0 - _giou(pb, gb_)).sum() / n_pos
        l_l1 = (pt - gt_).abs().sum() / n_pos
        l_cls = F.cross_entropy(torch.cat(pred_c), torch.cat(gt_c), reduction="sum") / n_pos
    else:
        l_box = l_l1 = l_cls = raw.sum() * 0.0
    total = l_obj + 5.0 * l_box + l_l1 + l_cls
    parts = {
        k: float(v.detach())
        for k, v in (("obj", l_obj), ("giou", l_box), ("l1", l_l1), ("cls", l_cls))
    }
    return total, parts


# ----------------------------------------------------------------------------------------------
# Inference


def crop_window(height: int, width: int) -> tuple[int, int, int, int]:
    """(row0, col0, row1, col1) of :data:`CROP_UV` in an image of this size (px)."""
    (u0, v0), (u1, v1) = CROP_UV
    return (
        int(round(v0 * height)),
        int(round(u0 * width)),
        int(round(v1 * height)),
        int(round(u1 * width)),
    )


def input_crop(image: np.ndarray, interpolation: int | None = None) -> np.ndarray:
    """The :data:`CROP_UV` window of a camera-sized image (H, W[, C]) at the network's input
    size :data:`INPUT_HW`, resized with ``interpolation`` (default ``cv2.INTER_AREA``; nearest
    for label images)."""
    import cv2

    r0, c0, r1, c1 = crop_window(*image.shape[:2])
    crop = image[r0:r1, c0:c1]
    H, W = INPUT_HW
    if crop.shape[:2] != (H, W):
        flags = cv2.INTER_AREA if interpolation is None else interpolation
        crop = cv2.resize(crop, (W, H), interpolation=flags)
    return crop


def preprocess(rgb: np.ndarray) -> tuple[torch.Tensor, float, float, int, int]:
    """Camera image (H, W, 3) uint8 → input (1, 3, 272, 400), and the map back to the image:
    x_image = col0 + x_input sx, y_image = row0 + y_input sy; returns (x, sx, sy, col0, row0)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb: expected an (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}")
    r0, c0, r1, c1 = crop_window(*rgb.shape[:2])
    crop = input_crop(rgb)
    H, W = INPUT_HW
    x = torch.from_numpy(np.ascontiguousarray(crop)).permute(2, 0, 1).float().div(255.0)[None]
    return x, (c1 - c0) / W, (r1 - r0) / H, c0, r0


class Detector:
    """Trained :class:`DetectorNet` with its pre- and post-processing (CPU inference).

    Args:
        net: the network (put in eval mode here).
        conf_threshold: minimum score sigmoid(o) max softmax(z) of a kept box.
        iou_threshold: NMS overlap above which the lower-scoring box is dropped.
    """

    def __init__(self, net: DetectorNet, conf_threshold: float = 0.25, iou_threshold: float = 0.45):
        self.net = net.eval()
        self.conf_threshold = float(conf_threshold)
        self.iou_threshold = float(iou_threshold)

    # -- weights -----------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path = DEFAULT_WEIGHTS, **kwargs) -> Detector:
        """Load weights written by :meth:`save`.

        Raises:
            FileNotFoundError: no file at ``path`` (the message names it).
            ValueError: the file is not a detector weights file or does not fit the network
                (truncated, corrupt, another format; the message names it).
        """
        state, blob = read_weights(path, _FORMAT, _VERSION, "detector")
        net = DetectorNet(num_classes=len(CLASS_NAMES), width=int(blob.get("width", 48)))
        load_state(net, state, path, "detector")
        return cls(net, **kwargs)

    def save(self, path: str | Path, meta: dict | None = None) -> Path:
        """Write the weights (fp16) with the format tag, classes and ``meta``."""
        return write_weights(path, _FORMAT, _VERSION, self.net, self.net.width, meta or {})

    # -- inference ---------------------------------------------------------------------------
    @torch.no_grad()
    def detect(self, rgb: np.ndarray) -> list[Detection]:
        """Blocks in a camera image (H, W, 3) uint8, by decreasing score, boxes in image px.

        Runs on one thread: the network is small (about 10 ms a frame), and torch's worker
        threads spin for a core that another process may hold (0.4 s a frame measured on the
        2-core machine with one core busy)."""
        x, sx, sy, c0, r0 = preprocess(rgb)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            pred = self.net(x)
        finally:
            torch.set_num_threads(threads)
        boxes, obj, cls = decode(pred)
        boxes, obj, cls = boxes[0], obj[0], cls[0]
        prob, label = torch.softmax(cls, -1).max(-1)
        score = torch.sigmoid(obj) * prob
        sel = score >= self.conf_threshold
        boxes, score, label = boxes[sel], score[sel], label[sel]
        keep = nms(boxes, score, self.iou_threshold)
        H, W = INPUT_HW
        out = []
        for k in keep.tolist():
            b = boxes[k].clamp(min=0).numpy().astype(np.float64)
            b[[0, 2]] = np.minimum(b[[0, 2]], W) * sx + c0
            b[[1, 3]] = np.minimum(b[[1, 3]], H) * sy + r0
            out.append(Detection(b, CLASS_NAMES[int(label[k])], float(score[k])))
        return out
