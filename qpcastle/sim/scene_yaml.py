"""Scenes from and to YAML files: explicit poses, validated before anything is simulated
(:class:`~qpcastle.model.ConfigError` naming the file and the field).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml
from pydantic import Field, field_validator, model_validator

from ..model.blocks import (
    BLOCK_CLASSES,
)
from ..model.config_io import ConfigError, StrictModel, load_yaml_model
from ..model.mjcf import quat_wxyz
from ..model.workcell import Workcell, load_workcell
from .scene_generate import resting_pose
from .scene_types import (
    _OVERLAP_TOL,
    _UNDER_TABLE_TOL,
    PALETTE,
    Kind,
    Scene,
    SceneBlock,
    _mat,
    classify_posture,
)

# ----------------------------------------------------------------------------------------------
# YAML scenes


class _YamlBlock(StrictModel):
    """One block of a YAML scene: ``class`` and either ``posture`` (a resting face name of the
    class) with ``xy`` (centre of the block's box, m) and ``yaw`` (rad), or an explicit
    ``position`` (block-frame origin, m) with ``rpy`` (rad, fixed axes X, Y, Z) or ``quat``
    (w, x, y, z)."""

    class_name: str = Field(alias="class")
    posture: str | None = None
    xy: tuple[float, float] | None = None
    yaw: float = 0.0
    position: tuple[float, float, float] | None = None
    rpy: tuple[float, float, float] | None = None
    quat: tuple[float, float, float, float] | None = None
    rgba: tuple[float, float, float, float] | None = None
    leans_on: int | None = Field(None, ge=0)
    rests_on: int | None = Field(None, ge=0)

    @field_validator("class_name")
    @classmethod
    def _known(cls, value: str) -> str:
        if value not in BLOCK_CLASSES:
            raise ValueError(
                f"unknown block class '{value}': expected one of {', '.join(BLOCK_CLASSES)}"
            )
        return value

    @model_validator(mode="after")
    def _one_pose(self) -> _YamlBlock:
        if self.position is not None:
            if self.xy is not None:
                raise ValueError("give either position (with rpy or quat) or posture with xy")
            if self.rpy is not None and self.quat is not None:
                raise ValueError("give rpy or quat, not both")
            if self.quat is not None and not 0.5 < np.linalg.norm(self.quat) < 2.0:
                raise ValueError("quat: expected a unit quaternion (w, x, y, z)")
        elif self.posture is None or self.xy is None:
            raise ValueError("expected a pose: posture with xy (and yaw), or position")
        return self


class _YamlScene(StrictModel):
    kind: Kind
    seed: int | None = None
    settled: bool = False
    blocks: list[_YamlBlock] = Field(min_length=1)


def _obb_overlap(a: SceneBlock, b: SceneBlock, tol: float) -> bool:
    """Whether the body boxes (without studs) of two blocks, shrunk by ``tol``, intersect
    (separating axis test)."""

    def box(blk: SceneBlock):
        X, Y, H = blk.block.size
        half = np.array([X / 2, Y / 2, H / 2]) - tol
        R = blk.rotation
        return R @ np.array([0.0, 0.0, H / 2]) + blk.position, R, half

    ca, Ra, ha = box(a)
    cb, Rb, hb = box(b)
    t = cb - ca
    axes = [Ra[:, i] for i in range(3)] + [Rb[:, i] for i in range(3)]
    axes += [np.cross(Ra[:, i], Rb[:, j]) for i in range(3) for j in range(3)]
    for axis in axes:
        n = np.linalg.norm(axis)
        if n < 1e-9:
            continue
        axis = axis / n
        ra = float(np.sum(ha * np.abs(Ra.T @ axis)))
        rb = float(np.sum(hb * np.abs(Rb.T @ axis)))
        if abs(float(t @ axis)) > ra + rb:
            return False
    return True


def load_scene_yaml(path: str | Path, workcell: Workcell | None = None) -> Scene:
    """A scene with explicit poses from YAML (see :class:`_YamlBlock` for one block)::

        kind: towers
        blocks:
          - {class: X1-Y2-Z2, posture: upright, xy: [0.30, 0.55], yaw: 0.4}
          - {class: X1-Y4-Z1, position: [0.25, 0.35, 0.866], rpy: [0, 0, 1.57]}

    Raises:
        ConfigError: naming the file and the field: bad YAML or fields, an unknown class or
            resting face, a block reaching into the table top (more than 1 mm) or not above
            it, two blocks whose bodies overlap (more than 1 mm).
    """
    cell = workcell if workcell is not None else load_workcell()
    raw = load_yaml_model(path, _YamlScene)
    table = cell.table
    blocks: list[SceneBlock] = []
    for i, yb in enumerate(raw.blocks):
        where = f"blocks.{i}"
        block = BLOCK_CLASSES[yb.class_name]
        rgba = yb.rgba if yb.rgba is not None else PALETTE[i % len(PALETTE)]
        if yb.position is None:
            face = next((f for f in block.resting_faces if f.name == yb.posture), None)
            if face is None:
                names = ", ".join(f.name for f in block.resting_faces)
                raise ConfigError(
                    path, f"{where}.posture", f"a resting face of {block.name}: one of {names}"
                )
            p, R = resting_pose(block.name, face, yb.yaw, np.array(yb.xy), table.top_z)
            posture = face.name
        else:
            p = np.array(yb.position, dtype=float)
            if yb.quat is not None:
                q = np.array(yb.quat, dtype=float)
                R = _mat(q / np.linalg.norm(q))
            else:
                R = pin.rpy.rpyToMatrix(*(yb.rpy if yb.rpy is not None else (0.0, 0.0, 0.0)))
            posture = yb.posture if yb.posture is not None else classify_posture(block, R)
            names = [f.name for f in block.resting_faces] + ["leaning", "heap"]
            if posture not in names:
                raise ConfigError(
                    path, f"{where}.posture", f"a resting face of {block.name}, leaning or heap"
                )
        if yb.quat is not None:
            q = np.array(yb.quat, dtype=float)
            n = float(np.linalg.norm(q))
            quat = q if abs(n - 1.0) <= 1e-12 else q / n  # keep a unit quaternion bit for bit
        else:
            quat = quat_wxyz(R)
        sb = SceneBlock(block.name, posture, p, quat, rgba, yb.leans_on, yb.rests_on)
        low = float(sb.hull_world()[:, 2].min())
        if low < table.top_z - _UNDER_TABLE_TOL:
            raise ConfigError(
                path,
                f"{where}.position",
                f"a pose on or above the table: the block's bottom is at z = {low:.4f} m, "
                f"below the table top at {table.top_z:.3f} m",
            )
        c = sb.centre
        inside = np.all(c[:2] >= table.min_xy) and np.all(c[:2] <= table.max_xy)
        if not inside:
            field_name = f"{where}.position" if yb.position is not None else f"{where}.xy"
            raise ConfigError(path, field_name, "a block centre above the table top")
        for j, other in enumerate(blocks):
            if _obb_overlap(sb, other, _OVERLAP_TOL):
                raise ConfigError(path, where, f"a block apart from block {j} (they overlap)")
        blocks.append(sb)
    for i, b in enumerate(blocks):
        for name in ("leans_on", "rests_on"):
            j = getattr(b, name)
            if j is not None and (j >= len(blocks) or j == i):
                raise ConfigError(
                    path, f"blocks.{i}.{name}", f"another block's index, below {len(blocks)}"
                )
    return Scene(raw.kind, raw.seed, tuple(blocks), raw.settled)


def save_scene_yaml(scene: Scene, path: str | Path) -> None:
    """Write ``scene`` as YAML with explicit poses (position, quat); :func:`load_scene_yaml`
    reads it back exactly (floats are written with all their digits)."""
    blocks = []
    for b in scene.blocks:
        entry = {
            "class": b.class_name,
            "posture": b.posture,
            "position": [float(v) for v in b.position],
            "quat": [float(v) for v in b.quat],
            "rgba": [float(v) for v in b.rgba],
        }
        if b.leans_on is not None:
            entry["leans_on"] = int(b.leans_on)
        if b.rests_on is not None:
            entry["rests_on"] = int(b.rests_on)
        blocks.append(entry)
    doc = {"kind": scene.kind, "seed": scene.seed, "settled": scene.settled, "blocks": blocks}
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
