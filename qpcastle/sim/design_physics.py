r"""A design's physical stability: its blocks stood at their design poses in the simulated
workcell (the arm at home, out of the way), left to settle, then pushed.

The push tilts gravity: for each of the four horizontal directions in turn, a horizontal
component of ``push_accel`` (m/s^2; 0.3 is a tilt of 1.75 degrees) for ``push_time`` (s), then
upright gravity until the blocks are at rest again (:func:`~qpcastle.sim.scene_physics.settle`).
A block moves when, at the end, its frame lies more than ``tol_mm`` from its design pose or is
turned by more than ``tol_deg`` (the angle of R_design^T R).  Same physics as the runs
(``SimSettings``: contacts, friction, solver); deterministic.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from ..model.mjcf import quat_wxyz
from ..model.robot import RobotModel
from .scene_physics import _block_joints, _dof_addresses, block_qpos, scene_world, settle
from .scene_types import Scene, SceneBlock, SettleSettings, _mat
from .settings import SimSettings

__all__ = ["PushSettings", "BlockMotion", "StabilityReport", "design_stability"]


@dataclass(frozen=True)
class PushSettings:
    """The push of :func:`design_stability` and what counts as moving."""

    push_accel: float = 0.3  # m/s^2, horizontal
    push_time: float = 0.3  # s per direction
    tol_mm: float = 1.0
    tol_deg: float = 1.0


@dataclass(frozen=True)
class BlockMotion:
    """How far block ``index`` ended from its design pose: mm and degrees."""

    index: int
    mm: float
    deg: float


@dataclass(frozen=True)
class StabilityReport:
    """``motions`` of every block at the end; ``moved``: those beyond the tolerances, worst
    first; ``settled``: every settle came to rest; ``sim_s``: simulated seconds;
    ``fastest``: (index, m/s) of the block moving fastest at the end (its origin's speed)."""

    motions: tuple[BlockMotion, ...]
    moved: tuple[BlockMotion, ...]
    settled: bool
    sim_s: float
    fastest: tuple[int, float]

    @property
    def stable(self) -> bool:
        return not self.moved and self.settled


def _motions(poses: Sequence[pin.SE3], qpos: np.ndarray) -> list[BlockMotion]:
    out = []
    for i, (T, q) in enumerate(zip(poses, qpos, strict=True)):
        R = _mat(q[3:])
        mm = 1e3 * float(np.linalg.norm(q[:3] - T.translation))
        deg = float(np.rad2deg(np.linalg.norm(pin.log3(T.rotation.T @ R))))
        out.append(BlockMotion(i, mm, deg))
    return out


def design_stability(
    blocks: Sequence[tuple[str, pin.SE3]],
    robot: RobotModel,
    sim_settings: SimSettings | None = None,
    push: PushSettings | None = None,
    settle_settings: SettleSettings | None = None,
) -> StabilityReport:
    """Stand ``blocks`` ((class, T_world_block) each, upright, the body's bottom centre at the
    frame origin) in the workcell, settle, push four ways, and report how far each ended from
    its pose (rules in the module docstring)."""
    push = push if push is not None else PushSettings()
    poses = [T for _, T in blocks]
    scene = Scene(
        "castle",
        None,
        tuple(
            SceneBlock(name, "upright", T.translation, quat_wxyz(T.rotation)) for name, T in blocks
        ),
        True,
    )
    world = scene_world(scene, robot, sim_settings)
    m, d = world.model, world.data
    g = m.opt.gravity.copy()
    t0 = d.time
    settled = settle(world, settle_settings).settled
    n_push = max(1, int(round(push.push_time / m.opt.timestep)))
    for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1)):
        m.opt.gravity[:] = g + push.push_accel * np.array([dx, dy, 0.0])
        mujoco.mj_step(m, d, nstep=n_push)
        m.opt.gravity[:] = g
        settled = settle(world, settle_settings).settled and settled
    motions = _motions(poses, block_qpos(m, d))
    speeds = [float(np.linalg.norm(d.qvel[v : v + 3])) for v in _dof_addresses(m, _block_joints(m))]
    fastest = (int(np.argmax(speeds)), float(max(speeds))) if speeds else (-1, 0.0)
    moved = sorted(
        (b for b in motions if b.mm > push.tol_mm or b.deg > push.tol_deg),
        key=lambda b: -max(b.mm / push.tol_mm, b.deg / push.tol_deg),
    )
    return StabilityReport(tuple(motions), tuple(moved), settled, float(d.time - t0), fastest)
