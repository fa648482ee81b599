"""Names shared by the scene generator and the run configuration: the four tasks and the
posture categories a block can be found in."""

from __future__ import annotations

from typing import Literal

__all__ = ["POSTURES", "TASK_KINDS", "Posture", "TaskKind"]

#: A1 one block, A2 one per class, A3 towers, A4 castle.
TaskKind = Literal["single", "per_class", "towers", "castle"]
#: Upright, upside down, on a side, on an end, leaning on another block, lying on another block
#: (a heap of two or three).
Posture = Literal["upright", "upside_down", "side", "end", "leaning", "heap"]
TASK_KINDS: tuple[str, ...] = ("single", "per_class", "towers", "castle")
POSTURES: tuple[str, ...] = ("upright", "upside_down", "side", "end", "leaning", "heap")
