"""JointTrajectory: a timed joint path sampled at the control rate, with the Cartesian path it
came from.  Plain data: arrays in, arrays out; ``.npz`` on disk."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["JointTrajectory"]


@dataclass(frozen=True)
class JointTrajectory:
    """Samples of a joint trajectory.

    t: (K,) time (s), strictly increasing, t[0] = 0.
    q, qd, qdd: (K, 6) position (rad), velocity (rad/s), acceleration (rad/s^2).
    T_world_tcp: (K, 4, 4) the Cartesian path at the same samples (the target tcp poses), or None
        for joint-space moves.
    meta: free-form description (timing law, limits, path kind...), JSON-compatible values.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    T_world_tcp: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.size < 1:
            raise ValueError(f"t: expected shape (K,) with K >= 1, got {t.shape}")
        if not np.all(np.isfinite(t)) or (t.size > 1 and np.any(np.diff(t) <= 0.0)):
            raise ValueError("t: must be finite and strictly increasing")
        for name in ("q", "qd", "qdd"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (t.size, 6):
                raise ValueError(f"{name}: expected shape ({t.size}, 6), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name}: contains NaN or infinite entries")
        if self.T_world_tcp is not None and np.shape(self.T_world_tcp) != (t.size, 4, 4):
            raise ValueError(f"T_world_tcp: expected shape ({t.size}, 4, 4)")

    @property
    def duration(self) -> float:
        """Duration (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def jerk(self) -> np.ndarray:
        """(K, 6) jerk (rad/s^3) by finite differences of qdd (zero for a single sample)."""
        if self.t.size < 2:
            return np.zeros_like(self.qdd)
        return np.gradient(self.qdd, self.t, axis=0)

    def split(self, k: int) -> tuple[JointTrajectory, JointTrajectory]:
        """The samples up to ``k`` and those after it (its times from 0), for a move run in
        two parts without a stop: at the control rate, the first part's last tick leads
        into the second part's first sample (0 < ``k`` < K - 1)."""
        n = self.t.size
        if not 0 < k < n - 1:
            raise ValueError(f"split: k must lie in (0, {n - 1}), got {k}")

        def part(sl: slice) -> JointTrajectory:
            T = None if self.T_world_tcp is None else self.T_world_tcp[sl]
            t = self.t[sl]
            return JointTrajectory(t - t[0], self.q[sl], self.qd[sl], self.qdd[sl], T, self.meta)

        return part(slice(0, k + 1)), part(slice(k + 1, n))

    def save_npz(self, path: str | Path) -> Path:
        """Write the trajectory to ``path`` (.npz) atomically."""
        import json

        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        arrays = {"t": self.t, "q": self.q, "qd": self.qd, "qdd": self.qdd}
        if self.T_world_tcp is not None:
            arrays["T_world_tcp"] = self.T_world_tcp
        arrays["meta"] = np.array(json.dumps(self.meta))
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".npz")
        os.close(fd)
        try:
            np.savez(tmp, **arrays)
            os.replace(tmp, p)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return p

    @classmethod
    def load_npz(cls, path: str | Path) -> JointTrajectory:
        """Read a trajectory written by :meth:`save_npz`."""
        import json

        with np.load(path) as z:
            T = z["T_world_tcp"] if "T_world_tcp" in z.files else None
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
            return cls(z["t"], z["q"], z["qd"], z["qdd"], T, meta)
