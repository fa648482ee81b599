"""Typed YAML loading at the edge: every stage's settings are a pydantic model filled from YAML.

Errors name the file, the field and what was expected, so the command line can print one line
and exit 2 instead of a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

__all__ = ["ConfigError", "StrictModel", "load_yaml_model", "REPO_ROOT", "resolve_path"]

#: Repository root (the project is installed editable; assets and configs live beside the package).
REPO_ROOT = Path(__file__).resolve().parents[2]

M = TypeVar("M", bound=BaseModel)


class ConfigError(ValueError):
    """Bad configuration: names the file, the field and what was expected."""

    def __init__(self, path: str | Path, field: str, expected: str):
        self.path = str(path)
        self.field = field
        self.expected = expected
        super().__init__(f"{self.path}: field '{field}': {expected}")


class StrictModel(BaseModel):
    """Base of every settings model: unknown keys are errors, instances are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def resolve_path(path: str | Path) -> Path:
    """A path as given, or relative to the repository root when it does not exist as given."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    return REPO_ROOT / p


def load_yaml_model(path: str | Path, model: type[M], section: str | None = None) -> M:
    """Load ``path`` (or one top-level ``section`` of it) into the pydantic ``model``.

    Raises:
        ConfigError: missing file, YAML syntax error, or a field that fails validation.
    """
    p = resolve_path(path)
    if not p.is_file():
        raise ConfigError(path, section or "<file>", "an existing YAML file")
    try:
        raw = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "<file>"
        raise ConfigError(p, where, f"valid YAML ({getattr(exc, 'problem', exc)})") from None
    if raw is None:
        raw = {}
    if section is not None:
        if not isinstance(raw, dict) or section not in raw:
            raise ConfigError(p, section, "a mapping with this section")
        raw = raw[section]
    if not isinstance(raw, dict):
        raise ConfigError(p, section or "<root>", "a mapping")
    try:
        return model.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in ((section,) if section else ()) + tuple(err["loc"]))
        raise ConfigError(p, loc or "<root>", err["msg"]) from None
