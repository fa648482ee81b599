"""A design drawn alone in 3-D: each block's body as a box (its class's extents, at its
pose), coloured by class and numbered as in the file, the table top as the floor."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..model.blocks import BLOCK_CLASSES
from .file import DesignFile

__all__ = ["draw_design"]

_FACES = ((0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))


def _box(class_name: str, x: float, y: float, z: float, yaw_deg: float) -> np.ndarray:
    """(8, 3) corners (m, table-top frame) of the block's body."""
    X, Y, Z = BLOCK_CLASSES[class_name].size
    c, s = np.cos(np.deg2rad(yaw_deg)), np.sin(np.deg2rad(yaw_deg))
    R = np.array([[c, -s], [s, c]])
    xy = np.array([[-X, -Y], [X, -Y], [X, Y], [-X, Y]]) / 2 @ R.T + [x, y]
    return np.r_[np.c_[xy, np.full(4, z)], np.c_[xy, np.full(4, z + Z)]]


def draw_design(design: DesignFile, png: str | Path, title: str | None = None, ax=None):
    """Draw ``design`` into ``ax`` (a 3-D axes) or, if None, a new figure written to ``png``
    (atomically).  Returns the axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    own = ax is None
    if own:
        fig = plt.figure(figsize=(6, 5))
        ax = fig.add_subplot(projection="3d")
    colours = {n: plt.cm.tab20(i % 20) for i, n in enumerate(BLOCK_CLASSES)}
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for i, b in enumerate(design.design):
        P = _box(b.class_name, b.x, b.y, b.z, b.yaw_deg)
        lo, hi = np.minimum(lo, P.min(axis=0)), np.maximum(hi, P.max(axis=0))
        faces = [[P[k] for k in f] for f in _FACES]
        ax.add_collection3d(
            Poly3DCollection(faces, facecolor=colours[b.class_name], edgecolor="k", lw=0.4)
        )
        top = P[4:].mean(axis=0)
        ax.text(*top, str(i), fontsize=7, ha="center")
    span = float((hi[:2] - lo[:2]).max()) + 0.04  # a design has one block or more
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - span / 2, mid[0] + span / 2)
    ax.set_ylim(mid[1] - span / 2, mid[1] + span / 2)
    z_top = max(float(hi[2]) + 0.02, 0.06)
    ax.set_zlim(0.0, z_top)
    ax.set_box_aspect((1.0, 1.0, max(z_top / span, 0.25)))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z above table (m)")
    label = title or " ".join(
        str(v)
        for v in (design.tier, f"seed {design.seed}" if design.seed is not None else None)
        if v
    )
    ax.set_title(f"{label} ({len(design.design)} blocks)".strip())
    if own:
        from ..sim.robot_io import write_bytes_atomic

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        write_bytes_atomic(Path(png), buf.getvalue())
    return ax
