"""A picture of a joint trajectory: q, qd, qdd and jerk over time, with the limits."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .limits import KinematicLimits
from .trajectory import JointTrajectory

__all__ = ["plot_trajectory"]

_JOINTS = ("shoulder pan", "shoulder lift", "elbow", "wrist 1", "wrist 2", "wrist 3")


def plot_trajectory(
    traj: JointTrajectory,
    path: str | Path,
    limits: KinematicLimits | None = None,
    title: str | None = None,
) -> Path:
    """Write a PNG with four panels (q rad, qd rad/s, qdd rad/s^2, jerk rad/s^3 against t s);
    the limits, when given, as dashed lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    series = (traj.q, traj.qd, traj.qdd, traj.jerk)
    labels = ("q (rad)", "qd (rad/s)", "qdd (rad/s²)", "jerk (rad/s³)")
    bounds = (
        (None, None, None, None)
        if limits is None
        else (None, limits.velocity, limits.acceleration, limits.jerk)
    )
    for ax, y, lab, lim in zip(axes, series, labels, bounds, strict=True):
        for j in range(6):
            ax.plot(traj.t, y[:, j], color=f"C{j}", lw=1.2, label=_JOINTS[j])
            if lim is not None:
                ax.axhline(lim[j], color=f"C{j}", ls="--", lw=0.6)
                ax.axhline(-lim[j], color=f"C{j}", ls="--", lw=0.6)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    if limits is not None:
        axes[3].set_ylim(-1.3 * np.max(limits.jerk), 1.3 * np.max(limits.jerk))
    axes[0].legend(ncol=3, fontsize=8, loc="best")
    axes[-1].set_xlabel("t (s)")
    law = traj.meta.get("law", "")
    axes[0].set_title(title or f"joint trajectory ({law}), {traj.duration:.3f} s")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
