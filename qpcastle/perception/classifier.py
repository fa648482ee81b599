"""The detector's second stage: the class of a detected block from a full-resolution RGB-D crop.

The first stage (:mod:`qpcastle.perception.detector`) sees the table at half resolution, where
a 31 mm block is about 8 px wide: enough to find it, not enough to tell the same-size variants
apart (plain, chamfer, twin fillet; plain and fillet), which differ in the studs on top and the
profile of the top's ends.  This stage looks again at each box in the full camera image.

Input (:func:`roi_input`), for a box (x0, y0, x1, y1) of the camera image (px):

- the square window of side ``ROI_GROW`` max(w, h) centred on the box (image parts outside the
  image are zero), resized to ``ROI_SIZE`` x ``ROI_SIZE`` px: RGB in [0, 1], and the depth as
  (z - z_ref) / ``DEPTH_SCALE`` clipped to [-1.5, 1.5] with no return at +1.5, where z_ref is
  the median valid depth of the box's central half (m; the block's own range);
- four scalars: the box's width and height in metres at z_ref (w z_ref / f_x, h z_ref / f_y,
  divided by 0.1 m), z_ref / 1 m, and 1 when the box touches the image border (a block cut by
  the border looks shorter than it is), else 0.

Network (:class:`ClassifierNet`): five 3 x 3 conv-BN-SiLU layers (strides 2, 1, 2, 2, 1; 32
to 128 channels), global average pooling, the scalars concatenated, two linear layers (dropout
0.2 between them in training) to 11 class logits.  ``softmax`` of the logits is the class
distribution the registration takes as its prior
(:func:`qpcastle.perception.identification.identify`, ``prior``).

Weights ship as ``weights/classifier.pt`` (fp16) with the training metadata (scene seed
ranges, held-out accuracy); :meth:`BlockClassifier.load` validates them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from .detector import CLASS_NAMES, _conv
from .weights_file import load_state, read_weights, write_weights

__all__ = [
    "DEFAULT_CLASSIFIER_WEIGHTS",
    "DEPTH_SCALE",
    "ROI_GROW",
    "ROI_SIZE",
    "BlockClassifier",
    "ClassifierNet",
    "roi_input",
]

ROI_SIZE = 48
ROI_GROW = 1.3
DEPTH_SCALE = 0.05
N_SCALARS = 4
DEFAULT_CLASSIFIER_WEIGHTS = Path(__file__).with_name("weights") / "classifier.pt"
_FORMAT = "qpcastle-block-classifier"
_VERSION = 1


def roi_input(
    rgb: np.ndarray, depth: np.ndarray, bbox, fx: float, fy: float
) -> tuple[np.ndarray, np.ndarray]:
    """The classifier's input for box ``bbox`` (x0, y0, x1, y1) image px of an RGB (H, W, 3)
    uint8 and depth (H, W) float (m; NaN or inf: no return) image of focal lengths fx, fy (px):
    (image (4, ROI_SIZE, ROI_SIZE) float32, scalars (N_SCALARS,) float32), see the module
    docstring."""
    import cv2

    H, W = depth.shape
    x0, y0, x1, y1 = (float(v) for v in bbox)
    w, h = max(x1 - x0, 1.0), max(y1 - y0, 1.0)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    # the block's range: the median depth of the box's central half
    r0, r1 = int(max(cy - h / 4, 0)), int(min(cy + h / 4, H - 1)) + 1
    c0, c1 = int(max(cx - w / 4, 0)), int(min(cx + w / 4, W - 1)) + 1
    centre = depth[r0:r1, c0:c1]
    valid = centre[np.isfinite(centre)]
    z_ref = float(np.median(valid)) if valid.size else 1.0
    side = ROI_GROW * max(w, h)
    # the square window, as an affine map of the image onto the ROI_SIZE grid
    s = ROI_SIZE / side
    M = np.array([[s, 0.0, ROI_SIZE / 2 - s * cx], [0.0, s, ROI_SIZE / 2 - s * cy]])
    flags = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    img = cv2.warpAffine(rgb, M, (ROI_SIZE, ROI_SIZE), flags=flags, borderValue=(0, 0, 0))
    z = np.where(np.isfinite(depth), depth, np.float32(np.inf)).astype(np.float32)
    z = np.clip((z - z_ref) / DEPTH_SCALE, -1.5, 1.5)  # inf -> 1.5
    dz = cv2.warpAffine(z, M, (ROI_SIZE, ROI_SIZE), flags=cv2.INTER_NEAREST, borderValue=1.5)
    x = np.concatenate([img.astype(np.float32).transpose(2, 0, 1) / 255.0, dz[None]], axis=0)
    border = float(x0 <= 1.0 or y0 <= 1.0 or x1 >= W - 1.0 or y1 >= H - 1.0)
    scalars = np.array([w * z_ref / fx / 0.1, h * z_ref / fy / 0.1, z_ref, border], np.float32)
    return x.astype(np.float32), scalars


class ClassifierNet(nn.Module):
    """(B, 4, ROI_SIZE, ROI_SIZE) crops and (B, N_SCALARS) scalars → (B, C) class logits."""

    def __init__(self, num_classes: int = len(CLASS_NAMES), width: int = 32):
        super().__init__()
        w = width
        self.width = width
        self.features = nn.Sequential(
            _conv(4, w, 2), _conv(w, 2 * w), _conv(2 * w, 2 * w, 2),
            _conv(2 * w, 4 * w, 2), _conv(4 * w, 4 * w),
        )  # fmt: skip
        self.head = nn.Sequential(
            nn.Linear(4 * w + N_SCALARS, 128), nn.SiLU(), nn.Dropout(0.2),
            nn.Linear(128, num_classes),
        )  # fmt: skip

    def forward(self, x: torch.Tensor, scalars: torch.Tensor) -> torch.Tensor:
        f = self.features(x).mean(dim=(2, 3))
        return self.head(torch.cat([f, scalars], dim=1))


class BlockClassifier:
    """A trained :class:`ClassifierNet`: class distributions of boxes in a camera frame."""

    def __init__(self, net: ClassifierNet, meta: dict | None = None):
        self.net = net.eval()
        self.meta = dict(meta or {})

    @classmethod
    def load(cls, path: str | Path = DEFAULT_CLASSIFIER_WEIGHTS) -> BlockClassifier:
        """Load weights written by :meth:`save`.

        Raises:
            FileNotFoundError: no file at ``path`` (named).
            ValueError: not a classifier weights file, another version, other classes, or
                weights that do not fit the network (the message names the file).
        """
        state, blob = read_weights(path, _FORMAT, _VERSION, "classifier")
        net = ClassifierNet(len(CLASS_NAMES), int(blob.get("width", 32)))
        load_state(net, state, path, "classifier")
        return cls(net, blob.get("meta", {}))

    def save(self, path: str | Path, meta: dict | None = None) -> Path:
        """Write the weights (fp16) with the format tag, the classes and ``meta``."""
        meta = meta if meta is not None else self.meta
        return write_weights(path, _FORMAT, _VERSION, self.net, self.net.width, meta)

    @torch.no_grad()
    def probabilities(self, rgb: np.ndarray, depth: np.ndarray, boxes, fx: float, fy: float):
        """(N, C) class distributions (order :data:`CLASS_NAMES`) of the boxes (N x (x0, y0,
        x1, y1) image px) in one RGB-D frame; one thread (see ``Detector.detect``)."""
        boxes = list(boxes)
        if not boxes:
            return np.zeros((0, len(CLASS_NAMES)))
        xs, ss = zip(*(roi_input(rgb, depth, b, fx, fy) for b in boxes), strict=True)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            logits = self.net(torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ss)))
        finally:
            torch.set_num_threads(threads)
        return torch.softmax(logits, dim=1).numpy().astype(np.float64)
