"""Ground-truth scoring of a run (the supervisor never sees this).

After the run the gripper is away and the world settles for ``settle_s`` (2 s); then each target
is matched to the true block of its class nearest to it (each block used once):

- ``placed_ok``: targets whose block is within 5 mm (origin, 3-D) and 5 degrees of its target:
  yaw about z modulo the class's symmetries, and the block's z axis within 5 degrees of up;
- ``max_pos_err_mm`` / ``max_yaw_err_deg`` over the targets (worst matched block);
- ``off_table``: blocks whose origin is below the table top by more than 1 cm (fell off);
- ``collisions``: onsets of contact of an arm link (not the fingers or pads) with the table, the
  box or any block, counted by :class:`ContactMonitor` at every control tick.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES
from ..model.mjcf import OBSTACLE_GEOMS, arm_geom_ids
from ..sim.executor import Executor
from ..sim.truth import block_poses
from ..sim.world import World

__all__ = ["ContactMonitor", "score_run"]


class ContactMonitor:
    """Counts contacts of arm links with the table, the box and blocks (onsets per pair)."""

    def __init__(self, world: World):
        self.world = world
        m = world.model
        self.is_arm = np.zeros(m.ngeom, dtype=bool)
        self.is_arm[arm_geom_ids(m)] = True
        geom = mujoco.mjtObj.mjOBJ_GEOM
        block_bodies = [world.body_id(n) for n in world.free_bodies()]
        self.is_other = np.isin(m.geom_bodyid, block_bodies)
        self.is_other[[mujoco.mj_name2id(m, geom, n) for n in OBSTACLE_GEOMS]] = True
        self.active: set[tuple[int, int]] = set()
        self.count = 0
        self.pairs: dict[str, int] = {}

    def attach(self, executor: Executor) -> None:
        executor.tick_callbacks.append(self.check)

    def check(self) -> None:
        """One control tick: the arm-other contact pairs now (vectorised over the contacts:
        this runs at the control rate)."""
        d = self.world.data
        m = self.world.model
        g = d.contact.geom[: d.ncon]
        if len(g) == 0:
            self.active = set()
            return
        a, b = g[:, 0], g[:, 1]
        fwd = self.is_arm[a] & self.is_other[b]
        rev = self.is_arm[b] & self.is_other[a]
        now = {(int(x), int(y)) for x, y in zip(a[fwd], b[fwd], strict=True)}
        now |= {(int(x), int(y)) for x, y in zip(b[rev], a[rev], strict=True)}
        for pair in now - self.active:
            self.count += 1
            key = f"{m.geom(pair[0]).name}-{m.geom(pair[1]).name}"
            self.pairs[key] = self.pairs.get(key, 0) + 1
        self.active = now


def score_run(
    world: World,
    executor: Executor,
    targets: list[tuple[str, pin.SE3]],
    monitor: ContactMonitor | None = None,
    settle_s: float = 2.0,
    pos_tol_mm: float = 5.0,
    angle_tol_deg: float = 5.0,
) -> dict:
    """Score the world against ``targets`` ((class, T_world_block) each); see the module
    docstring.  Steps the world for ``settle_s`` first."""
    executor.settle(settle_s)
    poses = block_poses(world)
    table_z = world.robot.workcell.table.top_z
    free = {n: T for n, T in poses.items()}
    rows = []
    for cls, T_t in targets:
        same = [(n, T) for n, T in free.items() if n.split("_", 2)[2] == cls]
        if not same:
            rows.append({"class": cls, "ok": False, "pos_err_mm": None, "yaw_err_deg": None})
            continue
        n, T = min(same, key=lambda nt: np.linalg.norm(nt[1].translation - T_t.translation))
        del free[n]
        pos = 1e3 * float(np.linalg.norm(T.translation - T_t.translation))
        yaw = float(np.rad2deg(BLOCK_CLASSES[cls].yaw_error(T.rotation, T_t.rotation)))
        tilt = float(np.rad2deg(np.arccos(np.clip(T.rotation[2, 2], -1.0, 1.0))))
        ok = pos <= pos_tol_mm and yaw <= angle_tol_deg and tilt <= angle_tol_deg
        rows.append(
            {
                "class": cls,
                "body": n,
                "ok": ok,
                "pos_err_mm": pos,
                "yaw_err_deg": yaw,
                "tilt_deg": tilt,
            }
        )
    errs = [r for r in rows if r["pos_err_mm"] is not None]
    return {
        "required": len(targets),
        "placed_ok": int(sum(r["ok"] for r in rows)),
        "max_pos_err_mm": max((r["pos_err_mm"] for r in errs), default=None),
        "max_yaw_err_deg": max((r["yaw_err_deg"] for r in errs), default=None),
        "off_table": int(sum(T.translation[2] < table_z - 0.01 for T in poses.values())),
        "collisions": int(monitor.count) if monitor is not None else None,
        "collision_pairs": dict(monitor.pairs) if monitor is not None else {},
        "targets": rows,
    }
