"""The search for turns that bring a lying block upright: sequences of turns between the
class's resting faces (:func:`reorientation_plans`) and, where there is none, tipping turns
that leave the block to settle by itself (:func:`tipping_turns`).  See :mod:`.turn`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...model.blocks import BlockClass
from .geometry import UP, angle_about, extent, rot, surface

__all__ = [
    "TIP_ROLL",
    "TURN_MAX_DEG",
    "Turn",
    "reorientation_plan",
    "reorientation_plans",
    "tipping_turns",
]

TURN_MAX_DEG = 105.0  # the largest turn (deg) a tilted grasp takes, onto a face or tipping
TIP_ROLL = 0.005  # a tipped block's centre of mass this far (m) past its landing edge rolls on


@dataclass(frozen=True)
class Turn:
    """One re-orientation turn: block axis ``axis`` (0, 1, 2 = x, y, z) held horizontal
    between the pads, turned by ``angle`` (rad, right-handed about the axis as it points in the
    world); ``width``: the block's extent along the axis (m); ``face``: the resting face after."""

    axis: int
    angle: float
    width: float
    face: str


def _turns(block: BlockClass, R: np.ndarray, max_width: float) -> list[tuple[Turn, np.ndarray]]:
    """The single turns from orientation ``R`` onto a resting face, and the orientation
    each leaves."""
    out = []
    for k in range(3):
        a = R[:, k]
        if abs(a[2]) > np.sin(np.deg2rad(15.0)):
            continue
        width = extent(block, k)
        if width > max_width:
            continue
        a = np.array([a[0], a[1], 0.0]) / np.linalg.norm(a[:2])
        for j in range(3):
            if j == k:
                continue
            for s in (1.0, -1.0):
                v = s * R[:, j]
                if np.linalg.norm(v - (v @ a) * a) < 0.5:
                    continue
                theta = angle_about(a, v, UP)  # block axis j (or -j) up
                if not np.deg2rad(5.0) < abs(theta) <= np.deg2rad(100.0):
                    continue
                face = block.face_of(rot(a, theta) @ R, 12.0)
                if face is None:
                    continue
                # Onto the face itself, not onto the nearest principal axis: a long Z1 block
                # stood exactly on its end topples back (its face leans 8 deg on a stud rim).
                theta = angle_about(a, R @ face.down, -UP)
                if not np.deg2rad(5.0) < abs(theta) <= np.deg2rad(TURN_MAX_DEG):
                    continue
                out.append((Turn(k, theta, width, face.name), rot(a, theta) @ R))
    return out


def reorientation_plans(
    block: BlockClass, R_world_block: np.ndarray, max_width: float = 0.075, max_turns: int = 3
) -> list[list[Turn]]:
    """Every shortest sequence of turns that brings the block upright ([[]] if it is), by
    breadth-first search over the class's resting faces: fewest turns about the stud axis,
    then smallest total turn angle first.
    Empty when no sequence of at most ``max_turns`` exists."""
    R0 = np.asarray(R_world_block, dtype=float)
    if R0[:, 2] @ UP > np.cos(np.deg2rad(10.0)):
        return [[]]
    frontier: list[tuple[list[Turn], np.ndarray]] = [([], R0)]
    for _ in range(max_turns):
        found, nxt = [], []
        for plan, R in frontier:
            for turn, R1 in _turns(block, R, max_width):
                p = [*plan, turn]
                if R1[:, 2] @ UP > np.cos(np.deg2rad(10.0)):
                    found.append(p)
                else:
                    nxt.append((p, R1))
        if found:
            # Turns about the stud axis grip studs and the open bottom: the last choice.
            return sorted(
                found, key=lambda p: (sum(t.axis == 2 for t in p), sum(abs(t.angle) for t in p))
            )
        frontier = nxt
    return []


def _roll_margin(block: BlockClass, R: np.ndarray, a: np.ndarray, theta: float) -> float:
    """How far (m) the centre of mass of a block turned by ``theta`` about the horizontal
    axis ``a`` (from orientation ``R``) lies beyond the edge it first touches the table on,
    in the turn's direction (it rolls on that way when put down); negative when it lies
    short of the edge or beyond the other one (it rolls back), 0 when over the contact (it
    rests there).  Quasi-static: the lowest points (2 mm band) are the contact."""
    R1 = rot(a, theta) @ R
    pts = surface(block, 0.002) @ R1.T
    com = R1 @ block.com
    low = pts[pts[:, 2] <= pts[:, 2].min() + 0.002]
    u = np.sign(theta) * np.cross(a, UP)  # horizontal: the way the turn swings the top
    lo, hi = float((low @ u).min()), float((low @ u).max())
    c = float(com @ u)
    if c > hi:
        return c - hi
    return -(lo - c) if c < lo else 0.0


def tipping_turns(block: BlockClass, R_world_block: np.ndarray, max_width: float = 0.075):
    """Last resort when no sequence of turns between resting faces exists (a block resting on
    its chamfer or fillet, mostly upside down): turns about a horizontal axis that fits the
    gripper, best first.  The block is put down in a posture that is not a resting face and
    settles by itself (the task's "repeat until upright"); ``face`` is ``"unstable"``.

    About each such axis ``a``, both ways: the quarter turn, or, the way that brings the stud
    axis up, the least turn from 90 to ``TURN_MAX_DEG`` deg (5 deg steps) that puts it down
    on a face it rests on, or leaves the centre of mass ``TIP_ROLL`` beyond the edge it
    lands on (:func:`_roll_margin`), so that it rolls on, upright.  An X2-Y2-Z2-FILLET on its
    fillet turned a quarter has its centre of mass 0.3 mm beyond that edge and falls back
    onto the fillet, however often it is tipped so; at 100 deg, 7.8 mm beyond, it settles
    upright.  (Dropped 3 mm in MuJoCo every 10 deg, the slope faces settle as this
    margin says: X1-Y3-Z2-FILLET rolls back from 80 deg, -0.2 mm, and on from 90 deg,
    5.3 mm.)  The other classes' slope faces keep their quarter tip (5.3 mm or more past the
    edge), and so do blocks tipped from a face they rest on (a quarter turn puts them on
    another): a larger turn tilts the gripper further for nothing."""
    R = np.asarray(R_world_block, dtype=float)
    out = []
    for k in range(3):
        a = R[:, k]
        if abs(a[2]) > np.sin(np.deg2rad(15.0)) or extent(block, k) > max_width:
            continue
        a = np.array([a[0], a[1], 0.0]) / np.linalg.norm(a[:2])
        up = np.sign(angle_about(a, R[:, 2], UP)) or 1.0
        for sign in (1.0, -1.0):
            theta = sign * np.pi / 2
            if sign == up:
                for deg in np.arange(90.0, TURN_MAX_DEG + 1e-9, 5.0):
                    theta = sign * np.deg2rad(deg)
                    if block.face_of(rot(a, theta) @ R, 12.0) is not None:
                        break  # put down on a face it rests on (upright, or as a turn would)
                    if _roll_margin(block, R, a, theta) >= TIP_ROLL:
                        break
            z1 = (rot(a, theta) @ R)[:, 2]
            if z1[2] > R[2, 2] + 0.1:
                out.append((float(z1[2]), Turn(k, float(theta), extent(block, k), "unstable")))
    return [t for _, t in sorted(out, key=lambda x: -x[0])]


def reorientation_plan(
    block: BlockClass, R_world_block: np.ndarray, max_width: float = 0.075, max_turns: int = 3
) -> list[Turn] | None:
    """The best of :func:`reorientation_plans` ([] if upright), None if there is none."""
    plans = reorientation_plans(block, R_world_block, max_width, max_turns)
    return plans[0] if plans else None
