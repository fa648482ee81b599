"""A scene in MuJoCo: its blocks added to the world's spec as free bodies, and left to settle.

Bodies are named ``block_<i>_<class>`` (joint ``block_<i>_<class>_free``); see
:mod:`qpcastle.sim.scenes` for the frames.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from ..model.block_collision import add_block_to_spec
from ..model.robot import RobotModel
from .scene_types import (
    _ON_TABLE_TOL,
    Scene,
    SceneBlock,
    SettleSettings,
    _geometry,
    _mat,
    block_body_name,
    classify_posture,
)
from .settings import SimSettings
from .world import ENV_BIT, World

# ----------------------------------------------------------------------------------------------
# Building the simulation


def add_scene_bodies(
    spec: mujoco.MjSpec, scene: Scene, drop_height: float = 0.0
) -> list[mujoco.MjsBody]:
    """Add the scene's blocks to ``spec`` as free-joint bodies ``block_<i>_<class>`` at their
    poses, raised by ``drop_height`` (m).

    Also turns off the compiler's ``discardvisual`` (on in the URDF, whose compiler settings
    the spec inherits): it would drop the blocks' render meshes (contype = conaffinity = 0).
    """
    spec.compiler.discardvisual = False
    bodies = []
    for i, b in enumerate(scene.blocks):
        name = block_body_name(i, b.class_name)
        body = spec.worldbody.add_body(
            name=name,
            pos=(b.position + np.array([0.0, 0.0, drop_height])).tolist(),
            quat=b.quat.tolist(),
        )
        body.add_freejoint(name=f"{name}_free")
        for geom in add_block_to_spec(spec, body, b.block, f"{name}_", rgba=b.rgba):
            if geom.contype != 0:
                geom.contype = ENV_BIT
                geom.conaffinity = ENV_BIT
        bodies.append(body)
    return bodies


def build_scene(scene: Scene, drop_height: float = 0.0) -> Callable[[mujoco.MjSpec], None]:
    """The ``add_bodies`` hook of :class:`~qpcastle.sim.world.World` that adds ``scene``
    (see :func:`add_scene_bodies`)."""

    def hook(spec: mujoco.MjSpec) -> None:
        add_scene_bodies(spec, scene, drop_height)

    return hook


def scene_world(
    scene: Scene,
    robot: RobotModel,
    settings: SimSettings | None = None,
    drop_height: float = 0.0,
    q0: np.ndarray | None = None,
) -> World:
    """A :class:`World` with the scene's blocks (raised by ``drop_height``), at rest."""
    return World(robot, settings, add_bodies=build_scene(scene, drop_height), q0=q0)


def _block_joints(model: mujoco.MjModel) -> list[tuple[int, int, str]]:
    """(block index, free-joint qpos address, class name) of the scene blocks, by index."""
    out = []
    for j in np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE):
        name = model.body(int(model.jnt_bodyid[j])).name
        if not name.startswith("block_"):
            continue
        index, _, class_name = name.removeprefix("block_").partition("_")
        out.append((int(index), int(model.jnt_qposadr[j]), class_name))
    out.sort()
    if [i for i, _, _ in out] != list(range(len(out))):
        raise ValueError("scene block bodies must be numbered 0, 1, ... without gaps")
    return out


def block_qpos(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(N, 7) free-joint coordinates (position, quaternion w x y z) of the scene blocks."""
    joints = _block_joints(model)
    return np.array([data.qpos[a : a + 7] for _, a, _ in joints]).reshape(-1, 7)


@dataclass(frozen=True)
class SettleResult:
    """Outcome of :func:`settle`: ``qpos`` (N, 7) final block coordinates, ``settled`` (came to
    rest in time), ``sim_time`` (s simulated), ``max_speed`` (m/s, the fastest block point at
    the end), ``wall_s`` (s)."""

    qpos: np.ndarray
    settled: bool
    sim_time: float
    max_speed: float
    wall_s: float


def _dof_addresses(model: mujoco.MjModel, joints) -> list[int]:
    by_qpos = {int(model.jnt_qposadr[j]): int(model.jnt_dofadr[j]) for j in range(model.njnt)}
    return [by_qpos[a] for _, a, _ in joints]


def settle(world: World, settings: SettleSettings | None = None) -> SettleResult:
    """Run the physics with the current controls (the arm held where it is, out of the way)
    until the scene blocks are at rest (see :class:`SettleSettings`) or ``max_time`` has
    passed.  Deterministic: the same model and state give the same result, bit for bit."""
    s = settings if settings is not None else SettleSettings()
    m, d = world.model, world.data
    joints = _block_joints(m)
    rho = [float(np.max(np.linalg.norm(_geometry(c).corners, axis=1))) for _, _, c in joints]
    dofs = _dof_addresses(m, joints)
    dt = m.opt.timestep
    n_total = int(math.ceil(s.max_time / dt))
    t0 = d.time
    wall0 = time.perf_counter()
    quiet = 0.0
    steps = 0
    speed = math.inf
    settled = False
    while steps < n_total:
        n = min(s.check_every_steps, n_total - steps)
        mujoco.mj_step(m, d, nstep=n)
        steps += n
        speed = 0.0
        for r, v in zip(rho, dofs, strict=True):
            lin = d.qvel[v : v + 3]
            ang = d.qvel[v + 3 : v + 6]
            speed = max(speed, math.sqrt(lin @ lin) + math.sqrt(ang @ ang) * r)
        if speed < s.speed_tol and steps * dt >= s.min_time:
            quiet += n * dt
            if quiet >= s.quiet_time - 1e-12:
                settled = True
                break
        else:
            quiet = 0.0
    return SettleResult(
        qpos=block_qpos(m, d),
        settled=settled,
        sim_time=float(d.time - t0),
        max_speed=float(speed),
        wall_s=time.perf_counter() - wall0,
    )


def _settled_blocks(
    blocks: Sequence[SceneBlock], qpos: np.ndarray, world: World
) -> tuple[SceneBlock, ...]:
    out = []
    for i, (b, q) in enumerate(zip(blocks, qpos, strict=True)):
        R = _mat(q[3:])
        posture = classify_posture(b.block, R)
        leans_on = b.leans_on
        if posture == "leaning" and leans_on is None:
            leans_on = _touching_block(world, i)
        rests_on = b.rests_on
        if rests_on is not None and _lowest_z(b.class_name, q) < _table_z(world) + _ON_TABLE_TOL:
            # it slid off its heap onto the table: beside the block it lay on, if it touches it
            rests_on = None
            if leans_on is None and _touching_block(world, i) == b.rests_on:
                leans_on = b.rests_on
        out.append(
            SceneBlock(
                class_name=b.class_name,
                posture=posture,
                position=q[:3].copy(),
                quat=q[3:].copy(),
                rgba=b.rgba,
                leans_on=leans_on,
                rests_on=rests_on,
            )
        )
    return tuple(out)


def _lowest_z(class_name: str, qpos: np.ndarray) -> float:
    """The lowest point (m, world) of a block at free-joint coordinates ``qpos``."""
    return float(SceneBlock(class_name, "", qpos[:3], qpos[3:]).hull_world()[:, 2].min())


def _table_z(world: World) -> float:
    return float(world.robot.workcell.table.top_z)


def _touching_block(world: World, index: int) -> int | None:
    """Index of a scene block in contact with block ``index``, if any."""
    m, d = world.model, world.data
    own = world.body_id(block_body_name(index, _block_joints(m)[index][2]))
    for c in d.contact[: d.ncon]:
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        other = b2 if b1 == own else b1 if b2 == own else None
        if other is not None and m.body(other).name.startswith("block_"):
            return int(m.body(other).name.split("_")[1])
    return None


def settle_scene(
    scene: Scene,
    robot: RobotModel,
    sim_settings: SimSettings | None = None,
    settings: SettleSettings | None = None,
    drop_height: float = 0.0,
) -> tuple[Scene, SettleResult]:
    """Drop the scene's blocks from ``drop_height`` (m) above their poses in a fresh world and
    let them settle; returns the scene at its settled poses (postures re-classified,
    ``settled`` True only if they came to rest) and the :class:`SettleResult`."""
    world = scene_world(scene, robot, sim_settings, drop_height)
    result = settle(world, settings)
    blocks = _settled_blocks(scene.blocks, result.qpos, world)
    return Scene(scene.kind, scene.seed, blocks, result.settled), result
