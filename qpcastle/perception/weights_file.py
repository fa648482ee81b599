"""The shipped networks' weights files: one torch file per network, a dict holding a format tag,
a version, the block classes it was trained for, its width, the fp16 state dict and the
training metadata.  Read back with every field checked, and errors that name the file."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from ..model.blocks import BLOCK_CLASSES

__all__ = ["load_state", "read_weights", "write_weights"]


def read_weights(path: str | Path, fmt: str, version: int, what: str) -> tuple[dict, dict]:
    """(float32 state dict, file dict) of the ``fmt`` weights file at ``path``.

    Raises:
        FileNotFoundError: no file at ``path`` (the message names it).
        ValueError: unreadable, another format or version, or other block classes (the
            message names the file and says which); ``what`` names the network in messages.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} weights not found: {path}")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise ValueError(f"{what} weights {path}: cannot be read ({exc})") from exc
    if not isinstance(blob, dict) or blob.get("format") != fmt:
        raise ValueError(f"{what} weights {path}: not a {fmt} file")
    if blob.get("version") != version:
        got = blob.get("version")
        raise ValueError(f"{what} weights {path}: version {got}, expected {version}")
    if tuple(blob.get("classes", ())) != tuple(BLOCK_CLASSES):
        raise ValueError(f"{what} weights {path}: trained for other block classes")
    state = {k: v.float() if v.is_floating_point() else v for k, v in blob["state_dict"].items()}
    return state, blob


def load_state(net: nn.Module, state: dict, path: str | Path, what: str) -> nn.Module:
    """``net`` with ``state`` loaded; ValueError naming the file when it does not fit."""
    try:
        net.load_state_dict(state)
    except Exception as exc:
        raise ValueError(f"{what} weights {path}: do not fit the network ({exc})") from exc
    return net


def write_weights(
    path: str | Path, fmt: str, version: int, net: nn.Module, width: int, meta: dict
) -> Path:
    """Write ``net``'s weights (fp16) with the format tag, version, classes, width and
    ``meta``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.half() if v.is_floating_point() else v for k, v in net.state_dict().items()}
    blob = {
        "format": fmt,
        "version": version,
        "classes": list(BLOCK_CLASSES),
        "width": width,
        "state_dict": state,
        "meta": meta,
    }
    torch.save(blob, path)
    return path
