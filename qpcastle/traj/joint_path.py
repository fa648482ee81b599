"""JointPath: a geometric joint path q(s) (no timing), the input of every timing law.

``s`` is the path parameter, increasing from 0 to ``length``.  For a path converted from a
Cartesian one, s is the Cartesian arc length in the combined metric of the sampling
(metres + ``angle_weight`` x radians); for a joint-space move it is the joint-space distance.
Between samples q(s) is a quintic interpolating B-spline (continuous up to the fourth
derivative, so a jerk-limited timing law sees no kinks), or linear for two samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import make_interp_spline

__all__ = ["JointPath"]


@dataclass(frozen=True)
class JointPath:
    """Samples of a joint path and their interpolant.

    s: (M,) strictly increasing path parameter, s[0] = 0.
    q: (M, 6) joint positions (rad) at s.
    T_world_tcp: (M, 4, 4) the Cartesian poses the samples reach, or None (joint-space move).
    kind: what made it ("line", "bezier", "joint", ...).
    """

    s: np.ndarray
    q: np.ndarray
    T_world_tcp: np.ndarray | None = None
    kind: str = "joint"
    _spline: object = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        s = np.asarray(self.s, dtype=float)
        q = np.asarray(self.q, dtype=float)
        if s.ndim != 1 or s.size < 2:
            raise ValueError(f"s: expected shape (M,) with M >= 2, got {s.shape}")
        if q.shape != (s.size, 6):
            raise ValueError(f"q: expected shape ({s.size}, 6), got {q.shape}")
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(q))):
            raise ValueError("s, q: contain NaN or infinite entries")
        if abs(s[0]) > 0.0 or np.any(np.diff(s) <= 0.0):
            raise ValueError("s: must start at 0 and increase strictly (repeated samples?)")
        if self.T_world_tcp is not None and np.shape(self.T_world_tcp) != (s.size, 4, 4):
            raise ValueError(f"T_world_tcp: expected shape ({s.size}, 4, 4)")
        k = 5 if s.size >= 6 else (3 if s.size >= 4 else 1)
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "_spline", make_interp_spline(s, q, k=k, axis=0))

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def __call__(self, s: float | np.ndarray, nu: int = 0) -> np.ndarray:
        """q(s) (nu = 0) or its nu-th derivative with respect to s; shape (..., 6)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        return self._spline(s, nu)

    @classmethod
    def joint_move(cls, q0: np.ndarray, q1: np.ndarray) -> JointPath:
        """A straight line in joint space from q0 to q1 (s: the joint-space distance, rad).

        Raises:
            ValueError: q0 == q1 (a zero-length move), or bad shapes.
        """
        q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
        if q0.shape != (6,) or q1.shape != (6,):
            raise ValueError("joint move: q0 and q1 must have shape (6,)")
        d = float(np.linalg.norm(q1 - q0))
        if not np.isfinite(d):
            raise ValueError("joint move: q0 and q1 must be finite")
        if d <= 1e-12:
            raise ValueError("joint move: zero-length move (q0 == q1)")
        return cls(np.array([0.0, d]), np.stack([q0, q1]), None, "joint")
