"""The run video's overlay: a caption with the supervisor's state and block, and the robot
camera's last frame with the detector's boxes as an inset (bottom right, over the floor,
away from the build).

:class:`VideoOverlay` is a sink of :class:`~qpcastle.record.taps.Tap` (it keeps the last event,
frame and boxes) and the ``overlay`` of :class:`~qpcastle.sim.robot_io.VideoRecorder` (it draws
them on each overview image).  Images are RGB uint8.
"""

from __future__ import annotations

import cv2
import numpy as np

from .rerun_log import class_colour

__all__ = ["VideoOverlay"]


class VideoOverlay:
    """Caption and inset for the overview video.

    Args:
        inset_fraction: the inset's width as a fraction of the video's.
    """

    def __init__(self, inset_fraction: float = 0.3):
        self.inset_fraction = float(inset_fraction)
        self.caption = ""
        self._t = 0.0
        self._inset: np.ndarray | None = None  # the last camera frame with its boxes drawn

    def on_event(self, t: float, ev: dict, progress: bool = True) -> None:
        """The caption: the last event that is a progress line (a state, not a move)."""
        if not progress:
            return
        state, block, detail = ev.get("state", ""), ev.get("block", ""), ev.get("detail", "")
        self.caption = f"{state}  {block}  {detail}".strip()
        self._t = t

    def on_frame(self, t: float, frame) -> None:
        self._inset = np.ascontiguousarray(frame.rgb)

    def on_detections(self, t: float, rgb, detections) -> None:
        img = np.ascontiguousarray(rgb).copy()
        for d in detections:
            x0, y0, x1, y1 = (int(round(float(v))) for v in d.bbox_xyxy)
            colour = class_colour(d.class_name)
            cv2.rectangle(img, (x0, y0), (x1, y1), colour, 3)
            label = f"{d.class_name} {d.score:.2f}"
            cv2.putText(img, label, (x0, max(18, y0 - 6)), cv2.FONT_HERSHEY_SIMPLEX, 0.7,
                        colour, 2, cv2.LINE_AA)  # fmt: skip
        self._inset = img

    def __call__(self, img: np.ndarray, t: float) -> np.ndarray:
        """``img`` (H, W, 3) with the caption (top) and the inset (bottom right) drawn, at
        simulated time ``t`` (s)."""
        out = np.ascontiguousarray(img).copy()
        h, w = out.shape[:2]
        bar = max(28, h // 22)
        out[:bar] = (0.35 * out[:bar]).astype(np.uint8)
        text = f"{t:6.1f} s  {self.caption}"
        scale = bar / 40.0
        cv2.putText(out, text[:110], (10, int(0.72 * bar)), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    (255, 255, 255), max(1, int(2 * scale)), cv2.LINE_AA)  # fmt: skip
        if self._inset is not None:
            iw = int(self.inset_fraction * w)
            ih = int(iw * self._inset.shape[0] / self._inset.shape[1])
            small = cv2.resize(self._inset, (iw, ih), interpolation=cv2.INTER_AREA)
            y0, x0 = h - ih - 10, w - iw - 10
            cv2.rectangle(out, (x0 - 2, y0 - 2), (x0 + iw + 1, y0 + ih + 1), (255, 255, 255), 2)
            out[y0 : y0 + ih, x0 : x0 + iw] = small
        return out
