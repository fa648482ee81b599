"""Statistics every sweep reports: rates with their Wilson interval, times as mean, median and p95.

A rate ``k / n`` over seeded episodes is a binomial proportion; its 95 % interval is Wilson's
score interval (it stays inside [0, 1] and is not degenerate at 0/n or n/n, unlike the normal
approximation):

    centre = (p + z^2 / 2n) / (1 + z^2 / n),
    half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2),

with p = k / n and z = 1.959964 (the 97.5 % normal quantile).  Times are summarised over all
runs and over the successful runs separately, each as ``{"n", "mean", "median", "p95"}``; a run
without a value (a crashed one) is counted in ``n_missing``, never averaged as zero.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

__all__ = ["Z95", "rate", "time_stats", "wilson_interval"]

Z95 = 1.959963984540054


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval (lo, hi) of the proportion ``k`` of ``n`` (None when n = 0)."""
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"wilson_interval: need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return None
    p = k / n
    d = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z / d * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n))
    # exact at the ends (rounding would otherwise leave 1e-17 outside [0, 1])
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def rate(k: int, n: int) -> dict:
    """``{"count", "runs", "rate", "ci95"}`` of ``k`` of ``n`` (rate and interval None at n=0)."""
    ci = wilson_interval(k, n)
    return {
        "count": int(k),
        "runs": int(n),
        "rate": k / n if n else None,
        "ci95": None if ci is None else [ci[0], ci[1]],
    }


def time_stats(values: Iterable[float | None]) -> dict:
    """``{"n", "n_missing", "mean", "median", "p95"}`` of the values that are not None
    (seconds, as given); the statistics are None when there is none."""
    vals = list(values)
    xs = np.array([float(v) for v in vals if v is not None], dtype=float)
    if len(xs) == 0:
        return {"n": 0, "n_missing": len(vals), "mean": None, "median": None, "p95": None}
    return {
        "n": int(len(xs)),
        "n_missing": len(vals) - int(len(xs)),
        "mean": float(xs.mean()),
        "median": float(np.median(xs)),
        "p95": float(np.percentile(xs, 95.0)),
    }
