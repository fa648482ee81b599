"""The design file: a castle design on its own, as ``python -m qpcastle design`` reads and
writes it.

```yaml
tier: T3          # optional: the generator's tier
seed: 12          # optional: the generator's seed
design:           # as task.design of a run configuration (qpcastle.supervisor.config)
  - {class: X2-Y2-Z2, x: 0.640, y: 0.620, z: 0.0, yaw_deg: 0}
```

x, y: world position (m) of the block's centre; z: its bottom above the table top (m);
yaw about world z (degrees); every block in its natural posture.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import Field

from ..model.config_io import StrictModel, load_yaml_model
from ..supervisor.config import DesignBlock
from ..supervisor.report import write_text_atomic

__all__ = ["DesignFile", "load_design", "save_design"]

Tier = Literal["T1", "T2", "T3", "T4"]


class DesignFile(StrictModel):
    """A design and, when generated, its tier and seed."""

    tier: Tier | None = None
    seed: int | None = None
    design: tuple[DesignBlock, ...] = Field(min_length=1)


def load_design(path: str | Path) -> DesignFile:
    """Read a design file.

    Raises:
        ConfigError: missing file, bad YAML, or a field that fails validation (named).
    """
    return load_yaml_model(path, DesignFile)


def save_design(path: str | Path, design: DesignFile) -> Path:
    """Write ``design`` as YAML (atomically: never half-written), one block per line."""
    head = {k: v for k, v in (("tier", design.tier), ("seed", design.seed)) if v is not None}
    lines = [yaml.safe_dump(head, sort_keys=False).strip()] if head else []
    lines.append("design:")
    for b in design.design:
        lines.append(
            f"  - {{class: {b.class_name}, x: {b.x:.4f}, y: {b.y:.4f}, z: {b.z:.4f}, "
            f"yaw_deg: {b.yaw_deg:g}}}"
        )
    return write_text_atomic(path, "\n".join(lines) + "\n")
