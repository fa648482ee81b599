"""The seeded scene generator: rejection sampling under the spawn rules, vertical-grasp reach,
then the blocks dropped and settled (see :mod:`qpcastle.sim.scenes`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..ik.analytic import AnalyticIK
from ..model.blocks import (
    BLOCK_CLASSES,
    RestingFace,
)
from ..model.mjcf import quat_wxyz
from ..model.robot import RobotModel
from ..model.workcell import Workcell
from ..traj.paths import grasp_pose
from .scene_physics import _settled_blocks, scene_world, settle
from .scene_types import (
    _ON_TABLE_TOL,
    PALETTE,
    Scene,
    SceneBlock,
    SceneSettings,
    SpawnRules,
    _footprint,
    _geometry,
    _rot_z,
    faces_by_category,
)
from .settings import SimSettings
from .world import World

# ----------------------------------------------------------------------------------------------
# Spawn rules


@dataclass
class SpawnChecker:
    """The spawn rules of one scene kind, with an extra ``margin`` (m) on each (also where a
    fault of :mod:`qpcastle.sim.faults` may put a block)."""

    rules: SpawnRules
    workcell: Workcell
    kind: str
    ik: AnalyticIK
    q_ref: np.ndarray
    shoulder_xy: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.shoulder_xy = np.array(self.workcell.T_world_base.translation[:2])

    def violations(
        self, block: SceneBlock, others: Sequence[SceneBlock], skip: set[int], margin: float
    ) -> str | None:
        """Why ``block`` breaks a rule next to ``others`` (indices in ``skip``: no clearance
        check), or None."""
        r = self.rules
        c = block.centre
        radius = block.footprint_radius
        if np.hypot(*(c[:2] - self.shoulder_xy)) < r.r_min + margin:
            return "in the unreachable zone about the shoulder axis"
        sx, sy = r.final_stand_min_xy
        if self.kind in r.final_stand_kinds and c[0] > sx - margin and c[1] > sy - margin:
            return "on the final stand"
        table = self.workcell.table
        xy = block.corners_world()[:, :2]
        lo = np.array(table.min_xy) - r.table_margin + margin
        hi = np.array(table.max_xy) + r.table_margin - margin
        if np.any(xy < lo) or np.any(xy > hi):
            return "off the table"
        for j, o in enumerate(others):
            if j in skip:
                continue
            gap = np.hypot(*(c[:2] - o.centre[:2]))
            if gap < radius + o.footprint_radius + r.clearance + margin:
                return f"too close to block {j}"
        if not self.reachable(block):
            return "out of reach of a vertical grasp"
        return None

    def reachable(self, block: SceneBlock) -> bool:
        """A vertical grasp at the block's top and its approach have IK solutions."""
        top = float(block.hull_world()[:, 2].max())
        c = block.centre
        yaw = math.atan2(block.rotation[1, 0], block.rotation[0, 0])
        zs = (top - self.rules.grasp_depth, top + self.rules.approach_height)
        T = np.array([grasp_pose(c[0], c[1], z, yaw).homogeneous for z in zs])
        _, ok = self.ik.solve_batch(T, self.q_ref)
        return bool(np.all(ok))


def spawn_checker(
    robot: RobotModel,
    kind: str,
    rules: SpawnRules | None = None,
    workcell: Workcell | None = None,
) -> SpawnChecker:
    """The :class:`SpawnChecker` of scene kind ``kind`` in ``workcell`` (default the
    robot's); reach checked from the home pose."""
    rules = rules if rules is not None else SpawnRules()
    cell = workcell if workcell is not None else robot.workcell
    return SpawnChecker(rules, cell, kind, AnalyticIK(robot), World.Q_HOME.copy())


def validate_scene(
    scene: Scene,
    robot: RobotModel,
    rules: SpawnRules | None = None,
    margin: float = 0.0,
) -> list[str]:
    """The spawn rules a scene breaks (empty: none), for each block against those before it
    (a leaning block and the block it leans on, and the blocks of a heap, are exempt from the
    clearance rule), and each block on the table (its lowest point within 2 mm of the table
    top), but a block of a heap on the block below it (above the table)."""
    checker = spawn_checker(robot, scene.kind, rules)
    top = robot.workcell.table.top_z
    problems = []
    for i, b in enumerate(scene.blocks):
        skip = {j for j in range(i) if _paired(b, j) or _paired(scene.blocks[j], i)}
        skip |= _heap_of(scene.blocks, i)
        why = checker.violations(b, scene.blocks[:i], skip, margin)
        if why:
            problems.append(f"block {i} ({b.class_name}): {why}")
        low = float(b.hull_world()[:, 2].min())
        if b.rests_on is not None:
            if low < top + _ON_TABLE_TOL:
                problems.append(f"block {i} ({b.class_name}): on the table, not on its heap")
        elif abs(low - top) > _ON_TABLE_TOL:
            problems.append(
                f"block {i} ({b.class_name}): lowest point {low:.4f} m, not on the table"
            )
    return problems


# ----------------------------------------------------------------------------------------------
# Generation


def _paired(b: SceneBlock, j: int) -> bool:
    """Whether ``b`` leans on or lies on block ``j``."""
    return j in (b.leans_on, b.rests_on)


def _heap_of(blocks, i: int) -> set[int]:
    """The other blocks of block ``i``'s heap (those it lies on and those lying on it, over
    every level)."""
    links = {(k, b.rests_on) for k, b in enumerate(blocks) if b.rests_on is not None}
    heap, grew = {i}, True
    while grew:
        more = {a for a, b in links if b in heap} | {b for a, b in links if a in heap}
        grew = not more <= heap
        heap |= more
    return heap - {i}


def resting_pose(
    class_name: str, face: RestingFace, yaw: float, xy: np.ndarray, table_z: float
) -> tuple[np.ndarray, np.ndarray]:
    """Position and rotation of a block on ``face`` at ``yaw`` with its centre above ``xy``."""
    R = _rot_z(yaw) @ face.R_face
    c, _ = _footprint(class_name, R)
    p = np.array([xy[0] - c[0], xy[1] - c[1], table_z + face.height])
    return p, R


def _free_area(rules: SpawnRules, kind: str, workcell: Workcell) -> float:
    """Area (m^2) of the sampling rectangle outside the shoulder zone and the final stand."""
    (x0, x1), (y0, y1) = rules.x_range, rules.y_range
    n = 200
    xs = np.linspace(x0, x1, n)
    ys = np.linspace(y0, y1, n)
    X, Y = np.meshgrid(xs, ys)
    sxy = workcell.T_world_base.translation[:2]
    free = np.hypot(X - sxy[0], Y - sxy[1]) >= rules.r_min
    if kind in rules.final_stand_kinds:
        sx, sy = rules.final_stand_min_xy
        free &= ~((X > sx) & (Y > sy))
    return float(free.mean() * (x1 - x0) * (y1 - y0))


def fitted_clearance(settings: SceneSettings, workcell: Workcell) -> SpawnRules:
    """The spawn rules of a scene of the given classes with the largest clearance, at most
    ``clearance`` and at least ``min_clearance``, whose footprint circles grown by half of it
    take at most 90 % of the free area (see :class:`SpawnRules`)."""
    r = settings.spawn
    radii = np.array([_geometry(c).radius for c in settings.class_list])
    area = 0.9 * _free_area(r, settings.kind, workcell)

    def need(c: float) -> float:
        return float(np.sum(np.pi * (radii + 0.5 * c) ** 2))

    if need(r.clearance) <= area or need(r.min_clearance) > area:
        return r
    lo, hi = r.min_clearance, r.clearance
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if need(mid) <= area else (lo, mid)
    return r.model_copy(update={"clearance": lo})


class _Sampler:
    def __init__(self, settings: SceneSettings, rng: np.random.Generator, checker: SpawnChecker):
        self.s = settings
        self.rules = settings.spawn
        self.rng = rng
        self.checker = checker
        self.table_z = checker.workcell.table.top_z

    def classes(self) -> list[str]:
        s, rng = self.s, self.rng
        names = s.class_list
        if s.kind == "single":
            return [names[rng.integers(len(names))]]
        if s.kind == "per_class":
            unique = list(dict.fromkeys(names))
            n = s.n_blocks if s.n_blocks is not None else len(unique)
            return [unique[k] for k in rng.permutation(len(unique))[:n]]
        if s.kind == "towers":
            return [names[k] for k in rng.integers(len(names), size=s.n_blocks)]
        return list(names)

    def category(self, class_name: str, leaning_ok: bool) -> str:
        faces = faces_by_category(BLOCK_CLASSES[class_name])
        options = [
            p for p in self.s.postures if p in faces or (p in ("leaning", "heap") and leaning_ok)
        ]
        if not options:
            options = ["upright"]
        return options[self.rng.integers(len(options))]

    def face(self, class_name: str, category: str) -> RestingFace:
        faces = faces_by_category(BLOCK_CLASSES[class_name])[category]
        return faces[self.rng.integers(len(faces))]

    def colour(self) -> tuple[float, ...]:
        return PALETTE[self.rng.integers(len(PALETTE))]

    def resting(self, class_name: str, category: str) -> SceneBlock:
        r, rng = self.rules, self.rng
        face = self.face(class_name, category)
        yaw = rng.uniform(0.0, 2 * math.pi)
        xy = np.array([rng.uniform(*r.x_range), rng.uniform(*r.y_range)])
        p, R = resting_pose(class_name, face, yaw, xy, self.table_z)
        return SceneBlock(class_name, face.name, p, quat_wxyz(R), self.colour())

    def leaning(self, class_name: str, placed: list[SceneBlock]) -> SceneBlock | None:
        """A block tilted against one of ``placed`` (None: no block to lean on)."""
        r, rng = self.rules, self.rng
        partners = [
            j
            for j, o in enumerate(placed)
            if o.posture != "leaning"
            and o.hull_world()[:, 2].max() - self.table_z >= r.lean_partner_min_height
            and not any(b.leans_on == j for b in placed)
        ]
        if not partners:
            return None
        j = partners[rng.integers(len(partners))]
        partner = placed[j]
        base_options = [p for p in self.s.postures if p != "leaning"]
        faces = faces_by_category(BLOCK_CLASSES[class_name])
        base_options = [p for p in base_options if p in faces] or ["upright"]
        face = self.face(class_name, base_options[rng.integers(len(base_options))])
        # the partner's horizontal axes; lean across one of its four sides
        Rp = partner.rotation
        ux = Rp[:, 0] - Rp[2, 0] * np.array([0, 0, 1.0])
        if np.linalg.norm(ux[:2]) < 1e-6:
            ux = Rp[:, 1] - Rp[2, 1] * np.array([0, 0, 1.0])
        ux /= np.linalg.norm(ux)
        uy = np.cross([0.0, 0.0, 1.0], ux)
        side = int(rng.integers(4))
        d = (ux, uy, -ux, -uy)[side]
        psi = math.atan2(d[1], d[0]) + 0.5 * math.pi * int(rng.integers(4))
        R0 = _rot_z(psi) @ face.R_face
        hull = _geometry(class_name).hull @ R0.T  # block origin at 0, resting at z = face.height
        hull[:, 2] += face.height
        # tipping angle about the near bottom edge (the -d side): the edge's offset from the CoM
        com = R0 @ BLOCK_CLASSES[class_name].com + np.array([0, 0, face.height])
        near = float((hull @ d).min())
        tip = math.atan2(float(com @ d) - near, float(com[2]))
        theta = tip + math.radians(rng.uniform(*r.lean_extra_deg))
        if theta >= math.radians(75.0):
            return None
        k = np.cross(d, [0.0, 0.0, 1.0])
        R = pin.exp3(theta * k) @ R0
        pts = _geometry(class_name).hull @ R.T
        e_partner = float(((partner.hull_world() - partner.centre) @ d).max())
        lateral = np.cross([0.0, 0.0, 1.0], d)
        e_lat = float(np.abs((partner.hull_world() - partner.centre) @ lateral).max())
        shift = rng.uniform(-0.5, 0.5) * e_lat
        along = float(partner.centre @ d) + e_partner + r.lean_gap - float((pts @ d).min())
        pc = pts.mean(axis=0)
        p = partner.centre.copy()
        p += (along - float(p @ d)) * d
        p += (float(partner.centre @ lateral) + shift - float((p + pc) @ lateral)) * lateral
        p[2] = self.table_z + r.lean_drop_height - float(pts[:, 2].min())
        return SceneBlock(class_name, "leaning", p, quat_wxyz(R), self.colour(), leans_on=j)

    def heaped(self, class_name: str, placed: list[SceneBlock]) -> SceneBlock | None:
        """A block lying on a face on top of one of ``placed`` (a block resting on the table
        or on one other block: heaps of two or three; ``heap_edge_margin`` from the table's
        edges; None if there is none), its centre over the middle 30 % of that block's top,
        ``heap_drop_height`` above it."""
        r, rng = self.rules, self.rng
        carried = {b.rests_on for b in placed}
        table = self.checker.workcell.table
        lo, hi = np.array(table.min_xy), np.array(table.max_xy)

        def inland(o: SceneBlock) -> bool:  # what slides off a heap stays on the table
            xy = o.hull_world()[:, :2]
            return bool(
                np.all(xy >= lo + r.heap_edge_margin) and np.all(xy <= hi - r.heap_edge_margin)
            )

        partners = [
            j
            for j, o in enumerate(placed)
            if o.posture != "leaning"
            and j not in carried
            and not any(b.leans_on == j for b in placed)
            and (o.rests_on is None or placed[o.rests_on].rests_on is None)
            and inland(o)
        ]
        if not partners:
            return None
        j = partners[rng.integers(len(partners))]
        under = placed[j]
        options = [p for p in self.s.postures if p not in ("leaning", "heap")]
        faces = faces_by_category(BLOCK_CLASSES[class_name])
        options = [p for p in options if p in faces] or ["upright"]
        face = self.face(class_name, options[rng.integers(len(options))])
        hull = under.hull_world()
        half = 0.5 * (hull[:, :2].max(axis=0) - hull[:, :2].min(axis=0))
        xy = under.centre[:2] + rng.uniform(-0.3, 0.3, 2) * half
        p, R = resting_pose(class_name, face, rng.uniform(0.0, 2 * math.pi), xy, 0.0)
        low = float((_geometry(class_name).hull @ R.T)[:, 2].min() + p[2])
        p[2] += float(hull[:, 2].max()) + r.heap_drop_height - low
        return SceneBlock(class_name, "heap", p, quat_wxyz(R), self.colour(), rests_on=j)

    def sample(self) -> list[SceneBlock]:
        s, r = self.s, self.rules
        names = self.classes()
        radii = [_geometry(c).radius for c in names]
        need = sum(math.pi * (rad + 0.5 * r.clearance) ** 2 for rad in radii)
        area = _free_area(r, s.kind, self.checker.workcell)
        if need > 0.9 * area:
            raise ValueError(
                f"scene: could not place {len(names)} blocks: they need about {need:.3f} m^2 "
                f"with their clearance, the free area is {area:.3f} m^2 (too many for the free "
                "area?)"
            )
        for _ in range(r.max_restarts):
            placed: list[SceneBlock] = []
            for class_name in names:
                block = self._place(class_name, placed)
                if block is None:
                    break
                placed.append(block)
            else:
                return placed
        raise ValueError(
            f"scene: could not place {len(names)} blocks ({', '.join(names)}) in "
            f"{r.max_restarts} attempts of {r.max_tries_per_block} tries per block "
            "(too many for the free area?)"
        )

    def _place(self, class_name: str, placed: list[SceneBlock]) -> SceneBlock | None:
        margin = self.rules.sample_margin
        for _ in range(self.rules.max_tries_per_block):
            category = self.category(class_name, leaning_ok=bool(placed))
            block = None
            if category == "leaning":
                block = self.leaning(class_name, placed)
            elif category == "heap":
                block = self.heaped(class_name, placed)
            if block is None:
                if category in ("leaning", "heap"):
                    category = self.category(class_name, leaning_ok=False)
                    if category in ("leaning", "heap"):
                        continue
                block = self.resting(class_name, category)
            skip = {j for j in (block.leans_on, block.rests_on) if j is not None}
            if block.rests_on is not None:
                skip |= _heap_of([*placed, block], len(placed))
            if self.checker.violations(block, placed, skip, margin) is None:
                return block
        return None


def generate_scene(
    settings: SceneSettings,
    seed: int,
    robot: RobotModel,
    workcell: Workcell | None = None,
    sim_settings: SimSettings | None = None,
) -> Scene:
    """A random scene of ``settings.kind`` from ``seed``, dropped and settled in MuJoCo.

    Blocks are placed one by one by rejection sampling (:class:`SpawnRules`); a scene that
    cannot be completed is started over, up to ``max_restarts`` times.  The sampled poses are
    then dropped from ``drop_height`` in a world with the arm at its home configuration and
    settled (:func:`settle`); a settled scene that breaks a rule (a block rolled or tipped
    over) or does not come to rest is drawn anew, up to ``settings.max_attempts`` times.

    Args:
        workcell: the table and mount of the spawn rules (default the robot's).
        sim_settings: physics of the settling world (default :class:`SimSettings`).

    Raises:
        ValueError: the blocks do not fit (raised before anything is simulated), or no
            attempt gave a valid settled scene.
    """
    rng = np.random.default_rng(seed)
    if settings.kind == "castle":  # the classes are given: spread them as they fit
        settings = settings.model_copy(
            update={"spawn": fitted_clearance(settings, workcell or robot.workcell)}
        )
    checker = spawn_checker(robot, settings.kind, settings.spawn, workcell)
    sampler = _Sampler(settings, rng, checker)
    problems: list[str] = []
    for _ in range(settings.max_attempts):
        blocks = sampler.sample()
        spawn = Scene(settings.kind, int(seed), tuple(blocks), settled=False)
        world = scene_world(spawn, robot, sim_settings, settings.spawn.drop_height)
        result = settle(world, settings.settle)
        settled = Scene(
            settings.kind, int(seed), _settled_blocks(blocks, result.qpos, world), result.settled
        )
        if not result.settled:
            problems = [f"blocks still moving at {result.max_speed:.4f} m/s"]
            continue
        problems = validate_scene(settled, robot, settings.spawn)
        if not problems:
            return settled
    raise ValueError(
        f"scene: no valid settled scene in {settings.max_attempts} attempts (last: "
        f"{'; '.join(problems)})"
    )
