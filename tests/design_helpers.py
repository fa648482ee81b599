"""Designs written in tests: from (class, x, y, z, yaw_deg) tuples."""

from __future__ import annotations

from qpcastle.design import DesignFile
from qpcastle.supervisor.config import DesignBlock


def make_design(*blocks) -> DesignFile:
    """A design from (class, x, y, z, yaw_deg) tuples (world m, degrees)."""
    keys = ("class", "x", "y", "z", "yaw_deg")
    return DesignFile(
        design=tuple(DesignBlock.model_validate(dict(zip(keys, b, strict=True))) for b in blocks)
    )
