"""Whether a camera frame can be read at all: a dead frame (no depth, a black image) or one of
implausibly heavy depth noise is captured again, never read as "no blocks here".

Depth noise is estimated from the frame itself: along each row, the second difference
d(u-1) - 2 d(u) + d(u+1) vanishes on any plane seen head-on and is small on slanted ones and
on the few edge pixels, while independent per-pixel noise of standard deviation sigma gives
it a standard deviation of sqrt(6) sigma.  So the noise is 1.4826 median|second difference| /
sqrt(6) (the median absolute deviation scaled to a standard deviation), over the pixels whose
three depths are valid.  A camera like the ZED2 gives 2 to 5 mm at this cell's distances
(:class:`qpcastle.sim.camera.DepthNoise`); ``max_depth_noise_mm`` sits at three times the
farthest of those.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ..cell import Frame
from ..model.config_io import StrictModel

__all__ = ["FrameCheckSettings", "depth_noise_mm", "frame_problem"]


class FrameCheckSettings(StrictModel):
    """What a readable frame has (see the module docstring); ``enabled`` False reads every
    frame."""

    enabled: bool = True
    min_valid_depth: float = Field(0.5, gt=0.0, le=1.0, description="fraction of pixels")
    min_mean_intensity: float = Field(4.0, ge=0.0, le=255.0, description="mean of the image")
    max_depth_noise_mm: float = Field(15.0, gt=0.0, description="estimated noise (mm)")


def depth_noise_mm(depth: np.ndarray, row_step: int = 4) -> float:
    """The depth noise's standard deviation (mm) estimated from every ``row_step``-th row of
    ``depth`` (m, NaN where none; see the module docstring); NaN without valid triples."""
    d = np.asarray(depth, dtype=np.float64)[::row_step]
    second = d[:, :-2] - 2.0 * d[:, 1:-1] + d[:, 2:]
    second = second[np.isfinite(second)]
    if not second.size:
        return float("nan")
    return 1e3 * 1.4826 * float(np.median(np.abs(second))) / np.sqrt(6.0)


def frame_problem(frame: Frame, settings: FrameCheckSettings | None = None) -> str:
    """Why ``frame`` cannot be read ("" if it can): too little depth, a black image, or depth
    noise over the limit."""
    s = settings if settings is not None else FrameCheckSettings()
    if not s.enabled:
        return ""
    valid = float(np.isfinite(frame.depth).mean())
    if valid < s.min_valid_depth:
        return f"depth on {100 * valid:.0f} % of the pixels"
    mean = float(frame.rgb.mean())
    if mean < s.min_mean_intensity:
        return f"a black image (mean {mean:.1f})"
    noise = depth_noise_mm(frame.depth)
    if not noise <= s.max_depth_noise_mm:
        return f"depth noise {noise:.1f} mm"
    return ""
