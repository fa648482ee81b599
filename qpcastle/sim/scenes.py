"""Scenes: which blocks lie where on the table before a task starts.

A :class:`Scene` is plain data (class, posture and pose of each block).  It comes from

- :func:`generate_scene`: a seeded generator for the four task kinds (facts.md sections 2, 4):
  rejection sampling under the seed project's spawn rules (:class:`SpawnRules`), only poses a
  vertical grasp can reach, then the blocks are dropped from 3 cm and left to settle in
  MuJoCo; the scene holds the settled poses.  The same settings and seed give the same scene,
  bit for bit (one seeded ``numpy.random.Generator``; MuJoCo is deterministic);
- :func:`load_scene_yaml`: explicit poses from a YAML file (tests, demos), validated before
  anything is simulated (:class:`~qpcastle.model.ConfigError` naming the file and the field).

This module gathers the scene API; its parts, one concept each: :mod:`.scene_types` (the data,
postures and settings; frames and words are stated there), :mod:`.scene_physics` (bodies in
the world's spec, settling), :mod:`.scene_generate` (the seeded generator and its spawn rules)
and :mod:`.scene_yaml` (YAML scene files).
"""

from __future__ import annotations

from ..model.kinds import POSTURES
from .scene_generate import generate_scene, resting_pose, validate_scene
from .scene_physics import (
    SettleResult,
    add_scene_bodies,
    block_qpos,
    build_scene,
    scene_world,
    settle,
    settle_scene,
)
from .scene_types import (
    KINDS,
    PALETTE,
    Scene,
    SceneBlock,
    SceneSettings,
    SettleSettings,
    SpawnRules,
    block_body_name,
    classify_posture,
    posture_category,
)
from .scene_yaml import load_scene_yaml, save_scene_yaml
from .world import World

__all__ = [
    "KINDS",
    "POSTURES",
    "PALETTE",
    "Scene",
    "SceneBlock",
    "SceneSettings",
    "SettleResult",
    "SettleSettings",
    "SpawnRules",
    "World",
    "add_scene_bodies",
    "block_body_name",
    "block_qpos",
    "build_scene",
    "classify_posture",
    "generate_scene",
    "load_scene_yaml",
    "posture_category",
    "resting_pose",
    "save_scene_yaml",
    "scene_world",
    "settle",
    "settle_scene",
    "validate_scene",
]
