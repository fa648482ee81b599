"""Test helper: a rest-to-rest quintic joint move (the tests' trajectory that no planner made)."""

from __future__ import annotations

import numpy as np

from qpcastle.traj.trajectory import JointTrajectory

ACC_LIMIT = 8.0  # rad/s^2, config/robot.yaml
SPEED_LIMIT = 3.1  # rad/s, just under the UR5's 3.15


def quintic(q0: np.ndarray, q1: np.ndarray, duration: float | None = None) -> JointTrajectory:
    """Rest-to-rest quintic joint move at 500 Hz; by default as fast as the UR5's speed and
    config's acceleration limits allow."""
    dq = np.asarray(q1) - np.asarray(q0)
    if duration is None:
        a = float(np.abs(dq).max())
        duration = max(np.sqrt(5.7735 * a / ACC_LIMIT), 1.875 * a / SPEED_LIMIT, 0.2)
    t = np.arange(int(np.ceil(duration * 500)) + 1) / 500.0
    s = t / t[-1]
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    pd = (30 * s**2 - 60 * s**3 + 30 * s**4) / t[-1]
    pdd = (60 * s - 180 * s**2 + 120 * s**3) / t[-1] ** 2
    return JointTrajectory(t, q0 + p[:, None] * dq, pd[:, None] * dq, pdd[:, None] * dq)
