r"""The joint-range and speed limits of one QP step as box bounds on its displacement.

For hinge joints with ranges :math:`[q_{min}, q_{max}]` and speed limits :math:`v_{max}`, a
step :math:`\Delta q` of duration dt from q is bounded by

.. math::

    \max(-v_{max} dt,\; \gamma (q_{min} - q)) \;\le\; \Delta q \;\le\;
    \min(v_{max} dt,\; \gamma (q_{max} - q)),

the rows of :class:`mink.ConfigurationLimit` (gain γ, default 0.95, its own) and
:class:`mink.VelocityLimit` joined per joint.  Given to the QP solver as bounds rather than
as 24 general inequality rows, they cost it nothing to handle (DAQP treats simple bounds
apart).  For q within its range the box contains Δq = 0.
"""

from __future__ import annotations

import numpy as np

__all__ = ["JointBox"]


class JointBox:
    """Box bounds (lb, ub) of a step's displacement (rad) from joint ranges and speeds.

    Args:
        lower, upper: joint ranges (rad), shape (n,), lower < upper.
        velocity: speed limits (rad/s), shape (n,), positive.
        gain: γ in (0, 1]: the fraction of the distance to a range end one step may cover.
    """

    def __init__(
        self, lower: np.ndarray, upper: np.ndarray, velocity: np.ndarray, gain: float = 0.95
    ):
        self.lower = np.asarray(lower, dtype=float).copy()
        self.upper = np.asarray(upper, dtype=float).copy()
        self.velocity = np.asarray(velocity, dtype=float).copy()
        n = self.lower.shape
        if self.upper.shape != n or self.velocity.shape != n or len(n) != 1:
            raise ValueError("lower, upper and velocity: expected three (n,) arrays")
        if not np.all(self.lower < self.upper):
            raise ValueError("lower must be below upper for every joint")
        if not np.all(self.velocity > 0.0):
            raise ValueError("velocity: expected positive speed limits (rad/s)")
        if not (np.isfinite(gain) and 0.0 < gain <= 1.0):
            raise ValueError(f"gain: expected a value in (0, 1], got {gain}")
        self.gain = float(gain)

    def bounds(self, q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(lb, ub) of Δq for a step of ``dt`` (s) from q (rad)."""
        v = self.velocity * dt
        lb = np.maximum(-v, self.gain * (self.lower - q))
        ub = np.minimum(v, self.gain * (self.upper - q))
        return lb, ub
