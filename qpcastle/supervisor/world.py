"""The world model: the supervisor's one belief about the blocks.

What the camera saw at the last perception (:attr:`WorldModel.observations`: one observation
per block, outside the placed ones), what the skills moved since (an observation replaced by
the located one, :meth:`WorldModel.track`), what is placed and how the camera measured it,
where each target's block was last seen, what stands on the table (occupied xy cells, seen as
a block or not) and the blocks of no class the task has, which may be misread blocks.  Every
observation belongs to a :class:`BlockTrack`: the same block seen again (within
``match_radius`` of where a track was last seen) or moved by a skill keeps its identity and
its pose history; a track not seen at the last perception is missing.

The motion planner's obstacles and the free-spot search's occupied footprints come from here,
so every part of the supervisor avoids the same blocks.  Frames: world (table corner, z up,
m); xy distances are in the table plane.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..perception.types import BlockObservation
from .clearance import Obstacle, shared_volume
from .planner import Target, footprint_radius

__all__ = ["BlockTrack", "WorldModel", "distinct", "occupied_cells"]

#: what stands on the table, for free spots: xy cells (m) and the points one must hold
CELL = 0.005
CELL_POINTS = 3


def occupied_cells(pts: np.ndarray) -> np.ndarray:
    """Centres (K, 2) of the ``CELL``-square xy cells holding at least ``CELL_POINTS`` of the
    world points ``pts`` (N, 3) that stand on the table (lone noisy points do not)."""
    if not len(pts):
        return np.zeros((0, 2))
    ij = np.floor(pts[:, :2] / CELL).astype(np.int64)
    cells, counts = np.unique(ij, axis=0, return_counts=True)
    return (cells[counts >= CELL_POINTS] + 0.5) * CELL


def distinct(obs: list[BlockObservation], d_min: float = 0.02) -> list[BlockObservation]:
    """One observation per block: of two whose origins lie within ``d_min`` (m, xy) of each
    other, or whose bodies share a fifth of either's volume (one block taken for two classes,
    or a far tilted block fitted at two places along its length), the more confident one; in
    the order seen."""
    kept: list[BlockObservation] = []
    for o in sorted(obs, key=lambda o: -o.confidence):
        p = o.T_world_block.translation[:2]
        if all(
            np.linalg.norm(p - x.T_world_block.translation[:2]) >= d_min
            and max(
                shared_volume(o.class_name, o.T_world_block, x.class_name, x.T_world_block),
                shared_volume(x.class_name, x.T_world_block, o.class_name, o.T_world_block),
            )
            < 0.2
            for x in kept
        ):
            kept.append(o)
    return [o for o in obs if any(o is x for x in kept)]


def xy_dist(o: BlockObservation, p: np.ndarray) -> float:
    """Distance (m) in the table plane from ``o``'s origin to the point ``p`` (2 or 3,)."""
    return float(np.linalg.norm(o.T_world_block.translation[:2] - np.asarray(p)[:2]))


def xy_text(o: BlockObservation) -> str:
    """``o``'s origin as "(x, y)" in m, for the event log."""
    x, y = o.T_world_block.translation[:2]
    return f"({x:.3f}, {y:.3f})"


@dataclass
class BlockTrack:
    """One block as the world model follows it: ``id``, its latest observation, the robot
    times (s) it was first and last seen, and its pose history ((t, x, y, z), one per
    observation); ``missing``: not seen at the last perception."""

    id: int
    observation: BlockObservation
    first_seen: float
    last_seen: float
    history: list[tuple[float, float, float, float]] = field(default_factory=list)
    missing: bool = False

    def _add(self, o: BlockObservation, t: float) -> None:
        self.observation, self.last_seen, self.missing = o, t, False
        self.history.append((t, *map(float, o.T_world_block.translation)))


class WorldModel:
    """The belief (see the module docstring).

    Args:
        clock: the robot's clock (s), for the tracks' times.
        match_radius: an observation within this (m, xy) of where a track was last seen is
            that block seen again (the nearest unmatched track first); blocks are at least a
            footprint apart, so the same block moved by less than this keeps its identity.
    """

    def __init__(self, clock=lambda: 0.0, match_radius: float = 0.04):
        self.clock = clock
        self.match_radius = float(match_radius)
        self.observations: list[BlockObservation] = []
        self.placed: list[Target] = []
        self.measured: dict[int, pin.SE3] = {}  # placed slots: the pose the camera accepted
        self.last_seen: dict[int, np.ndarray] = {}  # slot: where its block was last seen
        self.scene_xy = np.zeros((0, 2))  # what stood on the table at the last perception
        self.perceived_at = 0.0  # the arm's motion time (s) at the last perception
        self.misfits: list[BlockObservation] = []  # blocks seen as no class the task has
        self.tracks: list[BlockTrack] = []
        self._track_of: list[tuple[BlockObservation, BlockTrack]] = []

    # -- updates ---------------------------------------------------------------------------
    def perceived(
        self,
        observations: list[BlockObservation],
        points: np.ndarray,
        motion_s: float,
        foreign=lambda name: False,
    ) -> list[BlockObservation]:
        """A perception of the whole table: the observations (outside the placed blocks, one
        per block) replace those seen before, ``points`` (N, 3) are what stands on the table,
        ``motion_s`` the arm's motion time then.  A block seen
        as a class ``foreign`` accepts (none the task has) is remembered as a misfit: it may
        be a task block misread.  Returns the kept observations."""
        self.observations = distinct([o for o in observations if not self.in_build(o)])
        self.scene_xy = occupied_cells(points)
        self.perceived_at = float(motion_s)
        for o in self.observations:
            if foreign(o.class_name):
                p = o.T_world_block.translation
                self.misfits = [x for x in self.misfits if xy_dist(x, p) > 0.03]
                self.misfits.append(o)
        self._associate(float(self.clock()))
        return self.observations

    def track(self, old: BlockObservation, new: BlockObservation | None):
        """A block moved (or was measured again): its observation ``new`` replaces ``old``
        among those seen (free spots and turning room keep clear of where it is now) and
        keeps ``old``'s identity.  Returns ``new``."""
        self.observations = [x for x in self.observations if x is not old]
        if new is not None and not any(x is new for x in self.observations):
            self.observations.append(new)
            tr = self.track_of(old)
            if tr is not None:
                tr._add(new, float(self.clock()))
                self._track_of.append((new, tr))
        return new

    def place(self, t: Target, T_measured: pin.SE3) -> None:
        """``t``'s block is placed, measured by the camera at ``T_measured``."""
        self.placed.append(t)
        self.measured[t.slot] = T_measured

    def unplace(self, t: Target) -> None:
        """``t``'s block is no longer taken as placed (it is to be placed again)."""
        self.placed = [x for x in self.placed if x.slot != t.slot]
        self.measured.pop(t.slot, None)

    def saw_at(self, slot: int, o: BlockObservation | pin.SE3) -> None:
        """Where the block of target ``slot`` was last seen (or last put)."""
        T = o.T_world_block if isinstance(o, BlockObservation) else o
        self.last_seen[slot] = np.array(T.translation, dtype=float)

    def _associate(self, t: float) -> None:
        """Each kept observation joins the nearest unmatched track within ``match_radius``,
        else starts a new one; tracks not matched are missing."""
        free = list(self.tracks)
        for tr in self.tracks:
            tr.missing = True
        for o in self.observations:
            p = o.T_world_block.translation[:2]
            near = [
                (float(np.linalg.norm(np.array(tr.history[-1][1:3]) - p)), i)
                for i, tr in enumerate(free)
            ]
            near = [(d, i) for d, i in near if d <= self.match_radius]
            if near:
                tr = free.pop(min(near)[1])
            else:
                tr = BlockTrack(len(self.tracks), o, t, t)
                self.tracks.append(tr)
            tr._add(o, t)
            self._track_of.append((o, tr))

    # -- queries ---------------------------------------------------------------------------
    def track_of(self, o: BlockObservation) -> BlockTrack | None:
        """The track an observation belongs to (None for one the model never held)."""
        return next((tr for x, tr in reversed(self._track_of) if x is o), None)

    @property
    def missing(self) -> list[BlockTrack]:
        """The blocks seen before but not at the last perception (nor placed since)."""
        return [tr for tr in self.tracks if tr.missing]

    def nearest(self, p: np.ndarray, radius: float, class_name: str | None = None):
        """The observation (of ``class_name``, if given) nearest to ``p`` in xy, if within
        ``radius`` (m); else None."""
        cands = [o for o in self.observations if class_name in (None, o.class_name)]
        if not cands:
            return None
        best = min(cands, key=lambda o: xy_dist(o, p))
        return best if xy_dist(best, p) <= radius else None

    def within(self, p: np.ndarray, radius: float) -> list[BlockObservation]:
        """The observations whose origins lie within ``radius`` (m, xy) of ``p``."""
        return [o for o in self.observations if xy_dist(o, p) <= radius]

    def in_build(self, o: BlockObservation) -> bool:
        """Whether an observation's footprint overlaps a placed target's by more than 5 mm on
        each side: no other block can stand there, so it is that block, or a part of the
        build taken for another class."""
        seen = Obstacle.of_block(o.class_name, o.T_world_block)
        return any(
            seen.overlaps(Obstacle.of_block(t.class_name, t.T_world_block), 0.005)
            for t in self.placed
        )

    def obstacles(self) -> list[Obstacle]:
        """The blocks seen and the placed targets, as obstacles to the arm's transfers."""
        known = [(o.class_name, o.T_world_block) for o in self.observations]
        known += [(t.class_name, t.T_world_block) for t in self.placed]
        return [Obstacle.of_block(name, T) for name, T in known]

    def occupied(self, skip) -> list[tuple[np.ndarray, float]]:
        """Footprint circles (centre xy, radius; m) of the blocks seen (but those ``skip``
        accepts) and of the placed targets."""
        return [
            (x.T_world_block.translation[:2], footprint_radius(x.class_name))
            for x in self.observations
            if not skip(x)
        ] + [(t.T_world_block.translation[:2], footprint_radius(t.class_name)) for t in self.placed]

    def footprints(self, skip) -> list[Obstacle]:
        """The footprint rectangles (:class:`Obstacle`) of the blocks seen (but those
        ``skip`` accepts) and of the placed targets."""
        return [Obstacle.of_block(x.class_name, x.T_world_block) for x in self.observations
                if not skip(x)] + [
            Obstacle.of_block(t.class_name, t.T_world_block) for t in self.placed
        ]  # fmt: skip

    def unexplained(self, margin: float) -> np.ndarray:
        """The cells (K, 2) of what stood on the table at the last perception that lie
        outside every footprint circle of :meth:`occupied`, widened by ``margin`` (m: the
        depth noise and the cells' size): something stands there that no block seen or
        placed accounts for."""
        cells = self.scene_xy
        for c, r in self.occupied(lambda x: False):
            if not len(cells):
                break
            cells = cells[np.linalg.norm(cells - c, axis=1) > r + margin]
        return cells

    def stands_near(self, xy: np.ndarray, radius: float) -> bool:
        """Whether the last perception found points standing within ``radius`` (m) of ``xy``."""
        cells = self.scene_xy
        return bool(len(cells)) and float(np.min(np.linalg.norm(cells - xy, axis=1))) <= radius
