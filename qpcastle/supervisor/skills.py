"""Skills: the motion recipes that pick, place, re-orient and relocate one block, from what the
camera measured (a :class:`~qpcastle.perception.BlockObservation`) and what the gripper reports.

Frames: ``T_world_block`` the block frame (origin at the body's bottom centre, z up in the
natural posture), ``T_world_tcp`` the tcp (z the approach axis, x the closing axis).  A held
block is described by ``T_tcp_block``, measured at grasp time (the fingers centre the block
along tcp x, so that component is taken as zero).  Lengths in m, angles in rad.

Re-orientation (the seed's "approach tilted 45°, grip, rotate 90°, put down, repeat until
upright", generalised): the gripper closes along a horizontal block axis a; the block is turned
by theta about a, the tcp tilting from -theta/2 to +theta/2 about its closing axis (45° each side
for a quarter turn), so that another block axis comes vertical and the block lands on a stable
resting face.  :func:`reorientation_plan` searches the shortest sequence of such turns to the
upright posture over the class's resting faces (the turn axis must fit the gripper); one turn is
executed per call and the block is perceived again after it.  A block on a slope with no such
sequence is tipped instead (:func:`tipping_turns`), and settles by itself.

Every grasp checks the width the gripper reports: pads across the block's x or y that reach
the commanded width (``squeeze`` inside the block's) met nothing (:class:`Missed`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin
from pydantic import Field

from ..model.blocks import BLOCK_CLASSES, BlockClass, surface_points
from ..model.config_io import StrictModel
from ..model.workcell import Workcell
from ..perception.types import BlockObservation
from ..traj.grasps import GraspPlan, plan_vertical_grasp
from ..traj.paths import LinePath
from .clearance import Carried, Obstacle
from .motion import Motion, ProtectiveStop

__all__ = [
    "Held",
    "Push",
    "Missed",
    "Slide",
    "SkillError",
    "Unreachable",
    "SkillSettings",
    "Skills",
    "StillHeld",
    "askew_angle",
    "askew_width",
    "Turn",
    "reorientation_plan",
    "reorientation_plans",
    "tipping_turns",
]

_UP = np.array([0.0, 0.0, 1.0])
# the arm's clearance (m) from the table and the box a grasp may keep when none keeps the usual
# 12 mm: the QP IK holds 10 mm (ik.yaml collision_min_distance)
_TIGHT_CLEARANCE = 0.0102
# A grasp across a block's x or y holds something when the pads stop this far (m) or more
# short of the commanded width (``squeeze`` inside the block): 58 such turns that held their
# block (towers 105, 115, 125, 140, 143; castles 101-104, at 0.2 s per frame) stopped 11.0-12.4 mm
# short.  Across the studs a pad may enter the open bottom and still hold (see ``Skills._grip``),
# so there a miss is not told by the width (towers 143: six turns across the studs of an
# upside-down X1-Y4-Z1 read as a lying X1-Y4-Z2, 26 mm off, stopped 0.0-0.2 mm short).  Pads
# that stop 1 mm short touch something (castle 120: a turn of an upside-down X1-Y4-Z2, held
# 20.0 mm apart against 19.0 commanded): not a miss.
_HELD_MIN = 0.0005
_TURN_MAX_DEG = 105.0  # the largest turn (deg) a tilted grasp takes, onto a face or tipping
_TIP_ROLL = 0.005  # a tipped block's centre of mass this far (m) past its landing edge rolls on


class SkillSettings(StrictModel):
    """Distances (m) and tolerances of the skills."""

    approach_height: float = Field(0.15, gt=0, description="pre-grasp and lift height")
    open_margin: float = Field(0.024, gt=0, description="opening beyond the block's width")
    squeeze: float = Field(0.012, gt=0, description="close this far inside the block's width")
    grasp_width_tol: float = Field(0.005, gt=0, description="reported width vs expected")
    max_width: float = Field(0.075, gt=0, description="widest side the gripper closes on")
    place_clearance: float = Field(0.002, ge=0, description="block bottom above its support")
    release_margin: float = Field(0.02, gt=0, description="open this much wider to release")
    retreat_height: float = Field(0.10, gt=0, description="straight up after a release")
    reorient_lift: float = Field(0.05, gt=0, description="lift while turning a block")
    reorient_approach: float = Field(0.10, gt=0, description="approach along the tilted axis")
    finger_clearance: float = Field(0.005, ge=0, description="fingertips above the table")
    drop_clearance: float = Field(0.003, ge=0, description="turned block released this high")
    square_tol: float = Field(0.0006, gt=0, description="upright grasp wider: regrasp square")
    square_max_deg: float = Field(
        20.0, ge=0, lt=45, description="upright grasp this far askew (deg): squared, not failed"
    )
    push_gap: float = Field(0.008, gt=0, description="pad behind the block before a tip push")
    push_over_deg: float = Field(15.0, gt=0, lt=45, description="tip push past tipping point")
    push_speed: float = Field(0.15, gt=0, le=1, description="tip push, of the joint speed limits")
    backoff_speed: float = Field(
        0.4,
        gt=0,
        le=1,
        description="back-off from a block turned onto an end, of the joint speed limits",
    )
    push_max_lever: float = Field(0.8, gt=0, description="tip push: COM lever / push height")
    slide_distance: float = Field(
        0.06, gt=0, description="a slide push moves the block this far from the box"
    )
    slow_descent: float = Field(
        0.04,
        ge=0,
        description="a lying block's grasp: the last of the descent on a slow vertical line",
    )
    descent_speed: float = Field(
        0.5, gt=0, le=1, description="that line's speed, of the joint speed limits"
    )
    empty_width: float = Field(
        0.003, gt=0, description="closed on nothing, the pads stop at most this far apart"
    )


class SkillError(RuntimeError):
    """A skill that failed on the robot (e.g. the gripper closed on nothing)."""


class Unreachable(SkillError):
    """A skill refused before the arm moved: none of its grasp poses is reachable."""


class DescentStopped(ProtectiveStop):
    """A grasp's descent halted by the protective stop before the gripper closed: a pad met
    something where the block was thought to be, the block or another one."""


class Missed(SkillError):
    """A grasp across the block's x or y that closed on nothing: the pads reached the
    commanded width (nothing stopped them), so the block is not where, or not what, the
    camera said."""


class StillHeld(RuntimeError):
    """The gripper, closed after a release, stops on something: a block still hangs on a
    finger (not a :class:`SkillError`: no retry frees it, and the arm's clearance model does
    not know what it carries)."""


@dataclass(frozen=True)
class Held:
    """A block in the gripper: class, T_tcp_block, the width the gripper reports (m);
    on_blocks: it was picked off other blocks (their studs in its cells); source: the obstacle
    it was where it was picked (the supervisor's view of it stays there until it is seen
    again: a transfer's clearance leaves it out)."""

    class_name: str
    T_tcp_block: pin.SE3
    width: float
    on_blocks: bool = False
    source: Obstacle | None = None


@dataclass(frozen=True)
class Turn:
    """One re-orientation turn: block axis ``axis`` (0, 1, 2 = x, y, z) held horizontal
    between the pads, turned by ``angle`` (rad, right-handed about the axis as it points in the
    world); ``width``: the block's extent along the axis (m); ``face``: the resting face after."""

    axis: int
    angle: float
    width: float
    face: str


@dataclass(frozen=True)
class Slide:
    """A slide push straight away from the box: the closed gripper, tool axis down and closing
    axis across ``d``, lands at ``T_start`` (its pads' leading edges ``gap`` behind the block,
    their lower edges just above the table) and moves along ``d`` (horizontal, unit) to
    ``T_end``, pushing the block ``distance`` (m); ``T_after``: the block pose predicted (moved
    by ``distance`` along ``d``; a block pushed on a corner also turns, by up to 45 deg about
    the vertical, until its face lies on the pads)."""

    T_start: pin.SE3
    T_end: pin.SE3
    d: np.ndarray
    distance: float
    T_after: pin.SE3


@dataclass(frozen=True)
class Push:
    """A tip-over push: the closed gripper, tool axis down, lands at ``T_start`` (its front pad
    ``push_gap`` behind the block's stud side) and moves in straight lines through ``ways``,
    forward along the horizontal push direction ``d`` (the block's -z, from its studs toward
    its open bottom) and up, tipping the block about its front lower edge so that its z axis
    comes up.  ``T_after``: the predicted block pose (a quarter turn about that edge)."""

    T_start: pin.SE3
    ways: tuple[pin.SE3, ...]
    d: np.ndarray
    T_after: pin.SE3


@lru_cache(maxsize=64)
def _surface(block: BlockClass, spacing: float) -> np.ndarray:
    """:func:`surface_points` of ``block`` (block frame, read-only), computed once per class
    and spacing (2 mm takes 33 ms, and the turn planning asks many times per decision)."""
    pts = surface_points(block, spacing)
    pts.flags.writeable = False
    return pts


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    return pin.exp3(np.asarray(axis, dtype=float) * float(angle))


def _extent(block: BlockClass, k: int) -> float:
    return float(block.size[k]) if k < 2 else float(block.height)


def _turns(block: BlockClass, R: np.ndarray, max_width: float) -> list[tuple[Turn, np.ndarray]]:
    out = []
    for k in range(3):
        a = R[:, k]
        if abs(a[2]) > np.sin(np.deg2rad(15.0)):
            continue
        width = _extent(block, k)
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
                theta = _angle_about(a, v, _UP)  # block axis j (or -j) up
                if not np.deg2rad(5.0) < abs(theta) <= np.deg2rad(100.0):
                    continue
                face = block.face_of(_rot(a, theta) @ R, 12.0)
                if face is None:
                    continue
                # Onto the face itself, not onto the nearest principal axis: a long Z1 block
                # stood exactly on its end topples back (its face leans 8 deg on a stud rim).
                theta = _angle_about(a, R @ face.down, -_UP)
                if not np.deg2rad(5.0) < abs(theta) <= np.deg2rad(_TURN_MAX_DEG):
                    continue
                out.append((Turn(k, theta, width, face.name), _rot(a, theta) @ R))
    return out


def _stud_row_y(block: BlockClass, turn: Turn) -> float:
    """Where along the block's y the pads hold it for a turn: its centre; for a turn about
    the stud axis of a shaped block (a pad on its top), the stud row nearest the centre of
    mass, so that the pad presses a flat stud cap and not the slope (at the centre of an
    X1-Y3-Z2-FILLET it slides off the fillet and the block stays lying)."""
    if turn.axis != 2 or block.variant is None or not len(block.studs):
        return 0.0
    ys = block.studs[:, 1]
    return float(ys[np.argmin(np.abs(ys - block.com[1]))])


def _turn_axis(obs: BlockObservation, turn: Turn) -> tuple[np.ndarray, np.ndarray]:
    """The turn's closing axis (world, the block axis ``turn.axis`` made horizontal, unit)
    and the point it passes through, where the pads hold the block (world, m): the block's
    middle, at the stud row of :func:`_stud_row_y`, but no lower than 13 mm below its top
    (on a tall block the pads hold it high, so that the housing stays clear of it; a long
    block on its end, held 51 mm above its middle, is put down that far aside)."""
    block = BLOCK_CLASSES[obs.class_name]
    T_b = obs.T_world_block
    a = T_b.rotation[:, turn.axis].copy()
    a[2] = 0.0
    centre = T_b.act(np.array([0.0, _stud_row_y(block, turn), 0.5 * block.height]))
    top = float((_surface(block, 0.004) @ T_b.rotation.T + T_b.translation)[:, 2].max())
    centre[2] = max(centre[2], top - 0.013)
    return a / np.linalg.norm(a), centre


def _turned(obs: BlockObservation, turn: Turn) -> tuple[pin.SE3, np.ndarray]:
    """``obs``'s block pose turned by ``turn.angle`` about the turn's closing axis through
    the grasp point (:func:`_turn_axis`), before it is lowered, and the block's surface
    points there (N, 3, world, m)."""
    T_b = obs.T_world_block
    a, c = _turn_axis(obs, turn)
    R = _rot(a, turn.angle)
    T = pin.SE3(R @ T_b.rotation, R @ (T_b.translation - c) + c)
    return T, _surface(BLOCK_CLASSES[obs.class_name], 0.004) @ T.rotation.T + T.translation


def _angle_about(a: np.ndarray, v: np.ndarray, w: np.ndarray) -> float:
    """The angle (rad) of the rotation about the unit axis ``a`` that brings the part of
    ``v`` perpendicular to ``a`` onto that of ``w``."""
    v = v - (v @ a) * a
    w = w - (w @ a) * a
    return float(np.arctan2(a @ np.cross(v, w), v @ w))


def reorientation_plans(
    block: BlockClass, R_world_block: np.ndarray, max_width: float = 0.075, max_turns: int = 3
) -> list[list[Turn]]:
    """Every shortest sequence of turns that brings the block upright ([[]] if it is), by
    breadth-first search over the class's resting faces: fewest turns about the stud axis,
    then smallest total turn angle first.
    Empty when no sequence of at most ``max_turns`` exists."""
    R0 = np.asarray(R_world_block, dtype=float)
    if R0[:, 2] @ _UP > np.cos(np.deg2rad(10.0)):
        return [[]]
    frontier: list[tuple[list[Turn], np.ndarray]] = [([], R0)]
    for _ in range(max_turns):
        found, nxt = [], []
        for plan, R in frontier:
            for turn, R1 in _turns(block, R, max_width):
                p = [*plan, turn]
                if R1[:, 2] @ _UP > np.cos(np.deg2rad(10.0)):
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
    R1 = _rot(a, theta) @ R
    pts = _surface(block, 0.002) @ R1.T
    com = R1 @ block.com
    low = pts[pts[:, 2] <= pts[:, 2].min() + 0.002]
    u = np.sign(theta) * np.cross(a, _UP)  # horizontal: the way the turn swings the top
    lo, hi = float((low @ u).min()), float((low @ u).max())
    c = float(com @ u)
    if c > hi:
        return c - hi
    return -(lo - c) if c < lo else 0.0


def tipping_turns(block: BlockClass, R_world_block: np.ndarray, max_width: float = 0.075):
    """Last resort when no sequence of turns between resting faces exists (a block resting on
    its chamfer or fillet, mostly upside down): turns about a horizontal axis that fits the
    gripper, best first.  The block is put down in a posture that is not a resting face and
    settles by itself (the seed's "repeat until upright"); ``face`` is ``"unstable"``.

    About each such axis ``a``, both ways: the quarter turn, or, the way that brings the stud
    axis up, the least turn from 90 to ``_TURN_MAX_DEG`` deg (5 deg steps) that puts it down
    on a face it rests on, or leaves the centre of mass ``_TIP_ROLL`` beyond the edge it
    lands on (:func:`_roll_margin`), so that it rolls on, upright.  An X2-Y2-Z2-FILLET on its
    fillet turned a quarter has its centre of mass 0.3 mm beyond that edge and falls back
    onto the fillet (towers 143: six turns, then failed); at 100 deg, 7.8 mm beyond, it
    settles upright.  (Dropped 3 mm in MuJoCo every 10 deg, the slope faces settle as this
    margin says: X1-Y3-Z2-FILLET rolls back from 80 deg, -0.2 mm, and on from 90 deg,
    5.3 mm.)  The other classes' slope faces keep their quarter tip (5.3 mm or more past the
    edge), and so do blocks tipped from a face they rest on (a quarter turn puts them on
    another): a larger turn tilts the gripper further for nothing."""
    R = np.asarray(R_world_block, dtype=float)
    out = []
    for k in range(3):
        a = R[:, k]
        if abs(a[2]) > np.sin(np.deg2rad(15.0)) or _extent(block, k) > max_width:
            continue
        a = np.array([a[0], a[1], 0.0]) / np.linalg.norm(a[:2])
        up = np.sign(_angle_about(a, R[:, 2], _UP)) or 1.0
        for sign in (1.0, -1.0):
            theta = sign * np.pi / 2
            if sign == up:
                for deg in np.arange(90.0, _TURN_MAX_DEG + 1e-9, 5.0):
                    theta = sign * np.deg2rad(deg)
                    if block.face_of(_rot(a, theta) @ R, 12.0) is not None:
                        break  # put down on a face it rests on (upright, or as a turn would)
                    if _roll_margin(block, R, a, theta) >= _TIP_ROLL:
                        break
            z1 = (_rot(a, theta) @ R)[:, 2]
            if z1[2] > R[2, 2] + 0.1:
                out.append((float(z1[2]), Turn(k, float(theta), _extent(block, k), "unstable")))
    return [t for _, t in sorted(out, key=lambda x: -x[0])]


def askew_width(width: float, theta: float, pad: float = 0.022) -> float:
    """How far apart (m) pads ``pad`` wide hold the faces of a block ``width`` (m) wide
    when turned by ``theta`` (rad) against them: (width + pad sin(theta)) / cos(theta) (the
    inverse of :func:`askew_angle`)."""
    return (width + pad * np.sin(theta)) / np.cos(theta)


def askew_angle(reported: float, width: float, pad: float = 0.022) -> float:
    """The angle (rad, >= 0) between the pads and the faces of a block ``width`` (m) wide
    that they hold ``reported`` (m) apart.  Pads narrower than the faces touch them with
    their edges, ``pad`` apart: reported = (width + pad sin(theta)) / cos(theta), solved by
    fixed-point iteration (0 if reported <= width)."""
    theta = 0.0
    for _ in range(4):
        theta = float(np.arcsin(np.clip((reported * np.cos(theta) - width) / pad, 0.0, 1.0)))
    return theta


def reorientation_plan(
    block: BlockClass, R_world_block: np.ndarray, max_width: float = 0.075, max_turns: int = 3
) -> list[Turn] | None:
    """The best of :func:`reorientation_plans` ([] if upright), None if there is none."""
    plans = reorientation_plans(block, R_world_block, max_width, max_turns)
    return plans[0] if plans else None


class Skills:
    """Pick, place, turn and relocate blocks with :class:`Motion`.

    Args:
        motion: the motion primitives; workcell: table (heights); settings: :class:`SkillSettings`.
        open_width: the gripper's largest opening (m).
    """

    def __init__(
        self,
        motion: Motion,
        workcell: Workcell,
        settings: SkillSettings,
        open_width,
        tcp_floor: float = 0.017,
    ):
        self.motion = motion
        self.workcell = workcell
        self.s = settings
        self.open_width = float(open_width)
        self.table_z = float(workcell.table.top_z)
        #: lowest tcp height above the table the IK allows (its tcp probe keeps the collision
        #: distance from the table), plus 2 mm
        self.tcp_min_z = self.table_z + float(tcp_floor)

    # -- helpers ---------------------------------------------------------------------------
    def _opening(self, width: float) -> float:
        return min(self.open_width, width + self.s.open_margin)

    def _lifted(self, T: pin.SE3, dz: float) -> pin.SE3:
        return pin.SE3(T.rotation, T.translation + np.array([0.0, 0.0, dz]))

    def _grasp_plans(self, obs: BlockObservation) -> list:
        """Vertical grasps of the block, best first: the planner's choice, then the other
        horizontal axes that fit the gripper (near the box the housing may only fit one way);
        on a block whose top is shaped along y (chamfer, fillets), closing along x first (its
        x faces are full height where the pads touch)."""
        block = BLOCK_CLASSES[obs.class_name]
        T_b = obs.T_world_block
        best = plan_vertical_grasp(block, T_b, self.table_z, self.s.max_width)
        plans = [best]
        for k in (0, 1):
            try:
                p = plan_vertical_grasp(block, T_b, self.table_z, self.s.max_width, axis=k)
            except ValueError:
                continue
            same = abs(p.T_world_tcp.rotation[:, 0] @ best.T_world_tcp.rotation[:, 0]) > 0.99
            if p.width <= self.s.max_width and not same:
                plans.append(p)
        if block.variant is not None:
            plans.sort(key=lambda p: abs(p.T_world_tcp.rotation[:, 0] @ T_b.rotation[:, 0]) < 0.9)
        return plans

    def _stud_plan(self, obs: BlockObservation) -> list:
        """The vertical grasp of a lying block across its stud axis, if that axis is
        horizontal, fits the gripper and the block has two studs or more: one pad on the stud
        tops, the other in the open bottom, enough to move the block (castle 147: an
        X2-Y2-Z2 on a side, 6 cm from the box, whose grasp across x puts the housing's long
        side 5 mm from it; across the studs, the housing lies along the box).  On one stud
        (castle 143's X1-Y1-Z2) the block swung 5 cm in the grasp, off the table's edge."""
        block = BLOCK_CLASSES[obs.class_name]
        if len(block.studs) < 2:
            return []
        try:
            p = plan_vertical_grasp(block, obs.T_world_block, self.table_z, axis=2)
        except ValueError:
            return []
        return [p] if p.width <= self.s.max_width else []

    def _shifted(self, obs: BlockObservation, T: pin.SE3) -> list[pin.SE3]:
        """A vertical grasp ``T`` moved along the pads (tcp y) by 16 and 32 mm each way, as far
        as the 22 mm pads stay 5 mm inside the block's ends there; none on a block whose top
        is shaped (chamfer, fillets: its faces are not full height along its length)."""
        block = BLOCK_CLASSES[obs.class_name]
        if block.variant is not None:
            return []
        pts = block.box_points(obs.T_world_block, 2)
        e = (pts - T.translation) @ T.rotation[:, 1]
        room = min(-e.min(), e.max()) - 0.011 - 0.005
        return [
            pin.SE3(T.rotation, T.translation + d * T.rotation[:, 1])
            for d in (0.016, -0.016, 0.032, -0.032)
            if abs(d) <= room
        ]

    def _first_reachable(self, tries: list) -> tuple[list[pin.SE3], GraspPlan]:
        """The reachable poses of the first plan that has any, and that plan: ``tries`` is a
        list of ((pose, plan) options, clearance), each try's plans in their order.  The
        gripper opens for that plan's width, and the transfer chooses among its poses."""
        for opts, clearance in tries:
            for plan in dict.fromkeys(p for _, p in opts):
                cands = self._within_reach([T for T, p in opts if p is plan], clearance)
                if cands:
                    return cands, plan
        raise Unreachable("no reachable grasp pose outside the keep-outs and clear of the box")

    def _within_reach(self, candidates: list[pin.SE3], clearance: float) -> list[pin.SE3]:
        """The candidate tcp poses with a closed-form solution outside the keep-outs whose arm
        stays ``clearance`` (m) off the table and the box (the QP keeps 0.01 m: a goal closer
        than that cannot be reached), in the given order; maybe none."""
        return [
            T for T in candidates if self.motion.goal_configuration(T, None, clearance) is not None
        ]

    def _reachable(self, candidates: list[pin.SE3], clearance: float = 0.012) -> list[pin.SE3]:
        """:meth:`_within_reach`, raising :class:`Unreachable` if none is."""
        ok = self._within_reach(candidates, clearance)
        if not ok:
            raise Unreachable("no reachable grasp pose outside the keep-outs and clear of the box")
        return ok

    @staticmethod
    def _closing_axis(obs: BlockObservation, T_tcp: pin.SE3) -> int:
        """The block axis (0, 1, 2: x, y, studs) nearest the tcp's closing axis."""
        return int(np.argmax(np.abs(obs.T_world_block.rotation.T @ T_tcp.rotation[:, 0])))

    def _nominal_width(self, obs: BlockObservation, T_tcp: pin.SE3) -> float:
        """The block's extent (m) along the block axis nearest the closing axis."""
        return _extent(BLOCK_CLASSES[obs.class_name], self._closing_axis(obs, T_tcp))

    def _close(self, width: float, nominal: float | None = None, askew: bool = False) -> float:
        """Close on a block expected ``width`` wide (or ``nominal``: its box extent, when the
        planned slice came out wider, e.g. from a slightly tilted pose estimate).  With
        ``askew`` (an upright block, squared next by the caller), a width up to that of pads
        ``square_max_deg`` askew on its faces passes too (castle 110: an X1-Y1-Z2 in the far
        corner whose yaw the camera read about 14 deg off, held 36.5-37.6 mm apart four
        times, failed)."""
        reported = self._grip(min(width, nominal or width))
        if askew and width < reported <= askew_width(width, np.deg2rad(self.s.square_max_deg)):
            return reported
        self._check_width(reported, width, nominal)
        return reported

    def _grip(self, width: float, across_studs: bool = False) -> float:
        """Close ``squeeze`` inside ``width`` (m); the width reported.  Raises :class:`Missed`
        (the gripper opened and backed up by the caller) if the pads met nothing: they
        reached the command, or, ``across_studs`` (one pad on the stud caps, the other on
        the open bottom, which it may enter by the whole squeeze and still hold the block:
        towers 122, 138, 149, turns of an X1-Y3-Z2-FILLET about its studs), closed to 8 mm."""
        command = max(width - self.s.squeeze, 0.0)
        reported = self.motion.gripper(command)
        if reported < (0.008 if across_studs else command + _HELD_MIN):
            raise Missed(
                f"the gripper closed on nothing: {reported * 1e3:.1f} mm, expected "
                f"{width * 1e3:.1f} mm"
            )
        return reported

    def _check_width(self, reported: float, width: float, nominal: float | None = None) -> None:
        ok = abs(reported - width) <= self.s.grasp_width_tol
        if nominal is not None:
            ok = ok or abs(reported - nominal) <= self.s.grasp_width_tol
        if not ok:
            raise SkillError(
                f"grasp check: gripper reports {reported * 1e3:.1f} mm, expected "
                f"{width * 1e3:.1f} mm"
            )

    def _square_up(self, T: pin.SE3, width: float, reported: float) -> tuple[pin.SE3, float]:
        """An upright block held askew: the pads (22 mm wide, narrower than the block's
        faces) press its faces with their edges, and friction (1.2) keeps the couple from
        squaring it.  The width they report tells the angle: two faces ``width`` apart,
        turned by theta against the pads, hold them (width + 22 mm sin(theta)) / cos(theta)
        apart.  Open, turn the tcp by +theta about its z (then -theta), close again; the
        first grasp within ``square_tol`` of ``width`` is kept, else the narrowest.
        Returns the tcp pose and the reported width."""
        theta = askew_angle(reported, width)
        best = (reported, T)
        for sign in (1.0, -1.0):
            self.motion.gripper(self._opening(width))
            T_try = T * pin.SE3(pin.utils.rotate("z", sign * theta), np.zeros(3))
            self.motion.line(T_try)
            w = self.motion.gripper(max(width - self.s.squeeze, 0.0))
            if w < best[0]:
                best = (w, T_try)
            if w - width <= self.s.square_tol:
                return T_try, w
        w, T_best = best
        if T_best is not T_try:
            self.motion.gripper(self._opening(width))
            self.motion.line(T_best)
            w = self.motion.gripper(max(width - self.s.squeeze, 0.0))
        return T_best, w

    def _release_and_retreat(self, width: float, up: float) -> None:
        self.motion.gripper(min(self.open_width, width + self.s.release_margin))
        self.motion.line(self._lifted(self.motion.tcp_pose(), up))

    def check_empty(self) -> None:
        """Close the gripper and open it again where it is: raise :class:`StillHeld` when the
        pads stop more than ``empty_width`` apart.  Towers 147: a collision piece of a tipped
        block, pressed deep into a finger, stayed clamped between the pad and the finger bar
        (contact normals opposed) when the gripper opened, and rode home on the open finger,
        where the camera's self-filter hides it; closing, the pads stopped at 25 mm."""
        before = self.motion.arm.gripper_width()
        reported = self.motion.gripper(0.0)
        self.motion.gripper(before)
        if reported > self.s.empty_width:
            raise StillHeld(
                f"the gripper closes at {reported * 1e3:.1f} mm with nothing to hold: a block "
                "still hangs on a finger"
            )

    # -- skills ----------------------------------------------------------------------------
    def pick(self, obs: BlockObservation, strict: bool = True) -> Held:
        """Vertical grasp of an observed block: a transfer that lands vertically on the grasp
        pose with the gripper opening on the way, close, check the width the gripper reports
        (``strict=False``: only that it holds something, for a lying block being moved; then,
        if no other grasp is reachable, across its studs too: :meth:`_stud_plan`).
        Raises :class:`SkillError` on a failed grasp (the gripper is opened and lifted first).
        The block is lifted by the next move (:meth:`place` leaves vertically)."""
        plans = self._grasp_plans(obs)
        flip = pin.SE3(pin.utils.rotate("z", np.pi), np.zeros(3))

        def both(plans):
            return [(T, p) for p in plans for T in (p.T_world_tcp, p.T_world_tcp * flip)]

        options = both(plans)
        shifted = [(T, p) for T0, p in options for T in self._shifted(obs, T0)]
        # In this order: the usual 12 mm from the table and the box; off the middle along the
        # block (castle 131: the housing of a grasp across an upright X1-Y4-Z2 by the box
        # comes 11 mm from it; 32 mm along, it clears); closer to the box, still outside the
        # QP's 10 mm (per_class 117: an upright X1-Y1-Z2 in the inner zone, 60 mm from the
        # box, whose best grasp keeps the housing 10.4-11.3 mm from it as the yaw read varies
        # by 2 deg between frames; too short to shift the grasp).
        tries = [(options, 0.012), (shifted, 0.012), (options, _TIGHT_CLEARANCE)]
        studs = [] if strict else both(self._stud_plan(obs))
        if studs:
            tries.append((studs, 0.012))
        cands, plan = self._first_reachable(tries)
        try:
            T = self._descend(obs, cands, self._opening(plan.width))
        except ProtectiveStop as exc:
            raise DescentStopped(str(exc)) from exc
        try:
            nominal = self._nominal_width(obs, T)
            if strict:
                reported = self._close(plan.width, nominal, askew=obs.face == "upright")
            else:  # holding it at all is enough (a lying block picked to be moved elsewhere)
                reported = self._grip(plan.width, self._closing_axis(obs, T) == 2)
                if not reported <= plan.width + self.s.grasp_width_tol:
                    raise SkillError(f"grasp check: gripper reports {reported * 1e3:.1f} mm")
            if strict and obs.face == "upright" and reported - plan.width > self.s.square_tol:
                T, reported = self._square_up(T, plan.width, reported)
                self._check_width(reported, plan.width, nominal)
        except SkillError:
            self._release_and_retreat(plan.width, self.s.approach_height)
            raise
        T_tcp_block = T.inverse() * obs.T_world_block
        p = T_tcp_block.translation.copy()
        p[0] = 0.0  # the fingers centre the block along the closing axis
        R = T_tcp_block.rotation
        if obs.face == "upright":
            # The grasp is square (_square_up): the block's axes are along the tcp's.  With
            # R = Rx(pi) Rz(phi) (block z down the tcp z), phi snaps to a multiple of 90 deg,
            # so the placement's yaw no longer carries the camera's yaw error.
            flip = pin.utils.rotate("x", np.pi)
            M = flip.T @ R
            phi = np.arctan2(M[1, 0], M[0, 0])
            R = flip @ pin.utils.rotate("z", float(np.round(phi / (np.pi / 2)) * (np.pi / 2)))
        on_blocks = obs.face == "upright" and self._above_table(obs.T_world_block)
        source = Obstacle.of_block(obs.class_name, obs.T_world_block)
        return Held(obs.class_name, pin.SE3(R, p), reported, on_blocks, source)

    def _descend(self, obs: BlockObservation, cands: list[pin.SE3], width: float) -> pin.SE3:
        """The transfer onto one of the grasp poses ``cands`` with the gripper opened to
        ``width``; for a block not upright, or upright on other blocks, onto the pose
        :meth:`_descent` straight above it and then down a vertical line at
        ``descent_speed``.  A lying block's pose is read less well than an upright one's,
        and a pad meeting it at the transfer's speed bats it away before any lag or finger
        push shows (towers 125: an X1-Y2-Z1 stood on its end, read leaning the wrong way,
        touched by a pad for one control tick, 0.2 mm deep, at about 0.6 m/s, left the table
        at 1 m/s).  On a castle or a tower the pads pass 6 mm from the block's sides on the
        way down past its top, and the transfer's curve, low over the placed blocks, may
        still be turning the wrist there (castles 127 and 139: the re-pick of an X1-Y4-Z2
        lying across two columns was stopped in its transfer, by a 1.5 mm lag and by a
        finger pushed open to 61 mm; not reproduced); the line comes down at the grasp's
        orientation.  Returns the grasp pose moved to."""
        d = self._descent(obs, cands[0])
        if d <= 0.0:
            return self.motion.transfer(cands, gripper_width=width)
        above = [self._lifted(T, d) for T in cands]
        T_pre = self.motion.transfer(above, gripper_width=width)  # one of ``above`` itself
        T = cands[next(i for i, A in enumerate(above) if A is T_pre)]
        self.motion.line(T, speed=self.s.descent_speed)
        return T

    def _descent(self, obs: BlockObservation, T: pin.SE3) -> float:
        """The length (m) of the slow vertical line that ends a grasp's descent onto ``T``:
        ``slow_descent`` for a lying block; for an upright one standing on other blocks, at
        least enough to start with the pads' lower edges (12 mm below the tcp) 10 mm above
        the block's body; 0 (no line) for an upright block on the table."""
        d = self.s.slow_descent
        if d <= 0.0 or obs.face != "upright":
            return d
        if not self._above_table(obs.T_world_block):
            return 0.0
        body_top = obs.T_world_block.translation[2] + BLOCK_CLASSES[obs.class_name].size[2]
        return max(d, body_top + 0.010 - (T.translation[2] - 0.012))

    def _above_table(self, T_world_block: pin.SE3) -> bool:
        """Whether an upright block's bottom (its frame's origin) is above the table top:
        it stands on other blocks."""
        return bool(T_world_block.translation[2] > self.workcell.table.top_z + 0.005)

    def place(self, held: Held, T_world_block: pin.SE3, symmetric: bool = True) -> pin.SE3:
        """Put the held block at ``T_world_block`` (its bottom ``place_clearance`` above the
        support), release and retreat.  The transfer rises on a vertical line off the blocks
        it was picked from, and lands on one onto the blocks it is put on
        (``traj.path.landing``; see :func:`~qpcastle.traj.paths.transfer_path`).
        ``symmetric``: any yaw of the class's symmetry will do (the one nearest the wrist is
        used).  Returns the block pose commanded."""
        block = BLOCK_CLASSES[held.class_name]
        yaws = block.symmetry_yaw if symmetric else (0.0,)
        cands = []
        for yaw in yaws:
            T_b = T_world_block * pin.SE3(pin.utils.rotate("z", yaw), np.zeros(3))
            T_b = self._lifted(T_b, self.s.place_clearance)
            cands.append(T_b * held.T_tcp_block.inverse())
        carried = Carried.gripper(held.width).holding(held.class_name, held.T_tcp_block)
        # Straight up off the studs it stood on, straight down onto the studs it will stand on;
        # clear of the blocks known but itself where it was (its own box there had held every
        # place's transfer at the default lift).
        straight = self.motion.traj.path.landing
        src = held.source
        T = self.motion.transfer(
            self._reachable(cands),
            carried=carried,
            rise=straight if held.on_blocks else 0.0,
            land=straight if self._above_table(T_world_block) else 0.0,
            skip=None if src is None else src.matches,
        )
        now = self.motion.arm.gripper_width()
        if abs(now - held.width) > self.s.grasp_width_tol:
            self._release_and_retreat(held.width, self.s.retreat_height)
            raise SkillError(f"block lost on the way (gripper reports {now * 1e3:.1f} mm)")
        self._release_and_retreat(held.width, self.s.retreat_height)
        return T * held.T_tcp_block

    def relocated_pose(self, obs: BlockObservation, xy: np.ndarray, dyaw: float = 0.0):
        """The block pose after :meth:`relocate` to ``xy`` turned by ``dyaw`` about world z."""
        T = obs.T_world_block
        c = np.r_[self.centre_xy(obs), 0.0]
        Rz = pin.utils.rotate("z", float(dyaw))
        p = Rz @ (T.translation - c) + np.r_[np.asarray(xy, dtype=float), 0.0]
        return pin.SE3(Rz @ T.rotation, p)

    def relocate(self, obs: BlockObservation, xy: np.ndarray, dyaw: float = 0.0) -> pin.SE3:
        """Vertical grasp, carry to ``xy`` (world, m) keeping the posture (turned by ``dyaw``
        about the vertical), put down.  Returns the commanded block pose."""
        held = self.pick(obs, strict=False)
        return self.place(held, self.relocated_pose(obs, xy, dyaw), symmetric=False)

    @staticmethod
    def centre_xy(obs: BlockObservation) -> np.ndarray:
        """World xy of the centre of the block's box, studs included (where it is relocated
        to)."""
        block = BLOCK_CLASSES[obs.class_name]
        c = obs.T_world_block.act(np.array([0.0, 0.0, 0.5 * block.height]))
        return c[:2]

    def _fingertips(self, T_tcp: pin.SE3, width: float) -> np.ndarray:
        """World points of the pads' lower corners (pad faces at +-width/2, 4 mm thick,
        22 mm wide, reaching 12 mm past the tcp along its z)."""
        pts = [
            (sx * (0.5 * width + t), sy * 0.011, sz)
            for sx in (-1, 1)
            for sy in (-1, 1)
            for t in (0.0, 0.004)
            for sz in (-0.012, 0.012)
        ]
        return np.array([T_tcp.act(np.array(p)) for p in pts])

    def turn_poses(self, obs: BlockObservation, turn: Turn) -> list[tuple]:
        """The reachable tilted grasps of a turn: (T_pre, T_grasp, theta, closing axis) for
        each way the gripper can hold the block.  Raises :class:`SkillError` if none."""
        T_b = obs.T_world_block
        a, centre = _turn_axis(obs, turn)
        options = []
        mine = Obstacle.of_block(obs.class_name, T_b)

        for sign in (1.0, -1.0):  # the closing axis may point either way along a
            x = sign * a
            theta = sign * turn.angle  # the same world rotation about x
            z = _rot(x, -0.5 * theta) @ -_UP
            T = pin.SE3(np.column_stack([x, np.cross(z, x), z]), centre.copy())
            tips = self._fingertips(T, turn.width)[:, 2].min()
            lack = max(
                self.table_z + self.s.finger_clearance - tips,
                self.tcp_min_z - T.translation[2],
            )
            if lack > 0:
                T = self._lifted(T, lack)
            T_pre = pin.SE3(T.rotation, T.translation - self.s.reorient_approach * T.rotation[:, 2])
            q_pre = self.motion.goal_configuration(T_pre, None, 0.03)
            if q_pre is None or self.motion.goal_configuration(T, None, 0.03) is None:
                continue
            # The approach, and the lift while turning: followable from the pre-grasp (a
            # failure there would drop the block half turned).
            T_up = self._turned_up(T, x, theta, obs)
            if not self.motion.lines_followable(q_pre, [T, T_up]):
                continue
            # The tilted wrist keeps off the blocks it knows of, from the pre-grasp to the
            # turned lift (castles 133 and 148: wrist 1 over a long block stood on its end).
            q = self.motion.goal_configuration(T, q_pre)
            q_up = None if q is None else self.motion.goal_configuration(T_up, q)
            qs = (q_pre, q, q_up)
            if not all(v is not None and self.motion.links_clear(v, mine.matches) for v in qs):
                continue
            # The tilted gripper's approach passes no other block it knows of (the housing
            # had hit a finished tower beside a long block turned about z), nor do the turn,
            # the put-down and the back-off (castle 125: the housing, turning an X1-Y1-Z2
            # 0.13 m from an X1-Y4-Z2 stood on its end, knocked that one off the table).
            if not self._turn_clear(obs, turn, T_pre, T, T_up, mine):
                continue
            options.append((T_pre, T, theta, x))
        if not options:
            raise SkillError("no reachable tilted grasp for the turn")
        return options

    @staticmethod
    def turn_landing(obs: BlockObservation, turn: Turn) -> np.ndarray:
        """Where a turn puts the block down (N, 2 world xy, m): its surface points turned by
        ``turn.angle`` about the horizontal closing axis through the grasp point
        (:func:`_turn_axis`), as :meth:`turn` holds and lowers it (the pads keep the grasp
        point's xy)."""
        return _turned(obs, turn)[1][:, :2]

    def turned_pose(self, obs: BlockObservation, turn: Turn) -> pin.SE3:
        """The block pose a turn leaves (a prediction): ``obs``'s pose turned by
        ``turn.angle`` about the closing axis through the grasp point, as
        :meth:`turn_landing`, and lowered onto the table (its lowest surface point at the
        table top)."""
        T, pts = _turned(obs, turn)
        drop = float(pts[:, 2].min()) - self.table_z
        return pin.SE3(T.rotation, T.translation - np.array([0.0, 0.0, drop]))

    def push_plan(self, obs: BlockObservation) -> Push:
        """The tip-over push of a block lying on a side with its stud axis horizontal (a long
        flat block on its long side, which no grasp can turn: across its length it is too
        wide, and a turn across its studs stands it on its end, from where it falls anywhere).
        Frames as in the module docstring; the front pad (24 mm tall), its lower edge 4 mm
        below the block's top edge on the stud side, pushes that edge slowly (``push_speed``)
        along ``d`` = the block's -z made horizontal.  Raises :class:`SkillError` if the
        block does not lie so or the push is out of reach."""
        block = BLOCK_CLASSES[obs.class_name]
        T_b = obs.T_world_block
        zb = T_b.rotation[:, 2]
        if abs(zb[2]) > np.sin(np.deg2rad(30.0)):
            raise SkillError("a push tips only a block whose stud axis is horizontal")
        d = -np.array([zb[0], zb[1], 0.0]) / np.linalg.norm(zb[:2])
        pts = _surface(block, 0.003) @ T_b.rotation.T + T_b.translation
        top = float(pts[:, 2].max())
        band = pts[pts[:, 2] >= top - 0.004]
        corner = band[int(np.argmin(band @ d))]  # the top edge on the stud side
        low = pts[pts[:, 2] <= self.table_z + 0.004]
        front = float((low @ d).max()) if len(low) else float((pts @ d).max())
        e = np.cross(_UP, d)
        lateral = float(pts.mean(axis=0) @ e)
        # In the vertical plane of d, about the front lower edge (the pivot): the corner at
        # (-L, H) swings forward and up by psi to (H sin(psi) - L cos(psi), L sin(psi) +
        # H cos(psi)).  The pad follows that arc in two chords, to half the tipping angle
        # psi_c (the centre of mass over the pivot) and to psi_c + 15 deg: each chord rises
        # faster than the corner, so the pad's friction lifts the corner instead of holding it
        # down (a level push slides the block).
        L, H = front - float(corner @ d), float(corner[2]) - self.table_z
        com = T_b.act(block.com)
        psi_c = float(np.arctan2(front - com @ d, com[2] - self.table_z))
        # Quasi-static: a push F at height H tips the block once F H > m g l (l: centre of mass
        # to the pivot along d) and slides it once F > mu m g (mu = 1 block on table): a tall
        # or deep block slides.
        if (front - float(com @ d)) / H > self.s.push_max_lever:
            raise SkillError("the block would slide, not tip, under a push")

        def swung(psi: float) -> tuple[float, float]:
            return (
                H * np.sin(psi) - L * np.cos(psi),
                L * np.sin(psi) + H * np.cos(psi),
            )

        x, z = d, -_UP
        R = np.column_stack([x, np.cross(z, x), z])

        def at(s_face: float, z_c: float) -> pin.SE3:
            """The tcp with the front pad's face (4 mm ahead of the tcp, gripper closed) at
            ``s_face`` along d and the pad's lower edge 4 mm below ``z_c``."""
            tcp_z = max(z_c - 0.004 + 0.012, self.tcp_min_z)
            p = (s_face - 0.004) * d + lateral * e
            return pin.SE3(R, p + np.array([0.0, 0.0, tcp_z]))

        T_start = at(front - L - self.s.push_gap, float(corner[2]))
        ways = []
        for psi in (0.5 * psi_c, psi_c + np.deg2rad(self.s.push_over_deg)):
            dd, zz = swung(psi)
            ways.append(at(front + dd, self.table_z + zz))
        above = self._lifted(T_start, self.s.approach_height)
        for P in (T_start, above, *ways):
            if self.motion.goal_configuration(P, None, 0.012) is None:
                raise SkillError("the tip-over push is out of reach")
        # Predicted pose: a quarter turn about the front lower edge (axis up x d), on the table.
        pivot = np.r_[front * d[:2] + lateral * e[:2], self.table_z]
        Rq = _rot(np.cross(_UP, d), np.pi / 2)
        t = Rq @ (T_b.translation - pivot) + pivot
        T_after = pin.SE3(Rq @ T_b.rotation, t)
        landed = pts @ Rq.T - Rq @ pivot + pivot
        T_after = self._lifted(T_after, self.table_z - float(landed[:, 2].min()))
        if not self.on_free_table(landed[:, :2], 0.005):
            raise SkillError("the push would tip the block off the table or onto the box")
        return Push(T_start, tuple(ways), d, T_after)

    def slide_plan(self, obs: BlockObservation) -> Slide:
        """The slide push of a block by the box away from it (castle 143: an X1-Y1-Z2 on its
        side 67 mm from the box, where the housing of every vertical grasp comes 6 mm from
        the box, and of every tilted one too).  Frames: ``d`` the horizontal direction from
        the nearest point of the box's footprint to the block's centre; the tcp's closing
        axis x = d x z_world, so that the housing's long side lies along the box, and its y
        axis -d: the pads' side edges (11 mm ahead of the tcp) push.  The pads' lower edges
        stay 5 mm above the table (the tcp floor), low on the block's face: with friction 1
        on the table a block pushed below its centre of mass's lever slides rather than tips.
        The pads start ``push_gap`` behind the block where they meet it: at its middle across
        ``d`` or, if the arm would not keep 12 mm from the box there, up to 12 mm aside; the
        block then moves ``slide_distance``.  Raises
        :class:`SkillError` if no start is in reach, or the block would leave the free
        table."""
        block = BLOCK_CLASSES[obs.class_name]
        T_b = obs.T_world_block
        pts = _surface(block, 0.003) @ T_b.rotation.T + T_b.translation
        box = self.workcell.box
        c = self.centre_xy(obs)
        lo = np.array(box.center[:2]) - 0.5 * np.array(box.size[:2])
        hi = np.array(box.center[:2]) + 0.5 * np.array(box.size[:2])
        away = c - np.clip(c, lo, hi)
        if np.linalg.norm(away) < 1e-6:
            raise SkillError("the block lies on the box")
        d = np.r_[away / np.linalg.norm(away), 0.0]
        x, z = np.cross(d, _UP), -_UP
        R = np.column_stack([x, np.cross(z, x), z])
        along, across = pts @ d, pts @ x
        mid = 0.5 * float(across.min() + across.max())
        dist = self.s.slide_distance
        landed = pts[:, :2] + dist * d[:2]
        if not self.on_free_table(landed, 0.01):
            raise SkillError("the slide push would put the block off the free table")
        # Where the closed pads (8 mm across) meet the block: its middle first, then up to 12
        # mm to either side (a block turned about the vertical is farther from the box there).
        for off in (0.0, 0.004, -0.004, 0.008, -0.008, 0.012, -0.012):
            lateral = mid + off
            band = np.abs(across - lateral) <= 0.006
            if not band.any():
                continue
            back = float(along[band].min())
            p = (back - 0.011 - self.s.push_gap) * d + lateral * x
            T_start = pin.SE3(R, p + np.array([0.0, 0.0, self.tcp_min_z]))
            T_end = pin.SE3(R, T_start.translation + (self.s.push_gap + dist) * d)
            ends = (T_start, self._lifted(T_start, self.s.approach_height), T_end)
            if all(self.motion.goal_configuration(P, None, 0.012) is not None for P in ends):
                T_after = pin.SE3(T_b.rotation, T_b.translation + dist * d)
                return Slide(T_start, T_end, d, dist, T_after)
        raise SkillError("the slide push is out of reach")

    def slide(self, obs: BlockObservation, plan: Slide | None = None) -> pin.SE3:
        """Push a block by the box away from it (:meth:`slide_plan`): close the gripper on
        the way, land behind the block, push it slowly (``push_speed``), lift straight up.
        Returns the predicted block pose (its yaw is not known: a corner pushed turns it)."""
        plan = plan or self.slide_plan(obs)
        self.motion.transfer(plan.T_start, gripper_width=0.0)
        try:
            self.motion.line(plan.T_end, speed=self.s.push_speed, contact=True)
        finally:
            up = self._lifted(self.motion.tcp_pose(), self.s.approach_height)
            self.motion.line(up, contact=True)
        return plan.T_after

    def on_free_table(self, xy: np.ndarray, margin: float) -> bool:
        """Whether points (N, 2) lie on the table ``margin`` (m) inside its edges and that far
        from the electronics box."""
        table, box = self.workcell.table, self.workcell.box
        lo, hi = np.array(table.min_xy) + margin, np.array(table.max_xy) - margin
        if not (np.all(xy >= lo) and np.all(xy <= hi)):
            return False
        c, h = np.array(box.center[:2]), 0.5 * np.array(box.size[:2]) + margin
        return not np.any(np.all(np.abs(xy - c) <= h, axis=1))

    def push_over(self, obs: BlockObservation, push: Push | None = None) -> pin.SE3:
        """Tip a lying block onto its bottom by pushing its stud side (see :meth:`push_plan`):
        close the gripper on the way, land behind the block, push, lift straight up.
        Returns the predicted block pose."""
        push = push or self.push_plan(obs)
        self.motion.transfer(push.T_start, gripper_width=0.0)
        try:
            for T in push.ways:
                self.motion.line(T, speed=self.s.push_speed, contact=True)
        finally:  # from the block it pressed (it starts lagging by the push's few mm)
            up = self._lifted(self.motion.tcp_pose(), self.s.approach_height)
            self.motion.line(up, contact=True)
        return push.T_after

    def _turn_clear(self, obs, turn: Turn, T_pre, T, T_up, mine: Obstacle) -> bool:
        """Whether a turn from the grasp ``T`` passes the known blocks but ``mine`` (the one
        turned) 5 mm above their tops: the approach from ``T_pre`` with the gripper open, the
        turning lift to ``T_up`` and the put-down holding the block, the back-off open; each
        leg whole, its ends included (the put-down is vertical)."""
        T_tcp_block = T.inverse() * obs.T_world_block
        open_ = Carried.gripper(self._opening(turn.width))
        held = Carried.gripper(turn.width).holding(obs.class_name, T_tcp_block)
        T_down, back = self._put_down(T_up, T_tcp_block, obs, turn.width)
        legs = ((T_pre, T, open_), (T, T_up, held), (T_up, T_down, held), (T_down, back, open_))
        return all(
            self.motion.path_clear(LinePath(a, b), c, 0.005, mine.matches, ends=True)
            for a, b, c in legs
        )

    def _put_down(self, T_up: pin.SE3, T_tcp_block: pin.SE3, obs, width: float):
        """The tcp poses that put a turned block down from ``T_up``: lowered until the block
        (or a fingertip, pads ``width`` apart) is just above the table; backed off 50 mm along
        the tool axis and 0.10 m up after the release."""
        block = BLOCK_CLASSES[obs.class_name]
        pts_block = _surface(block, 0.004)
        T_block_up = T_up * T_tcp_block
        low_block = (pts_block @ T_block_up.rotation.T + T_block_up.translation)[:, 2].min()
        low_tips = self._fingertips(T_up, width)[:, 2].min()
        dz = min(
            low_block - (self.table_z + self.s.drop_clearance),
            low_tips - (self.table_z + self.s.finger_clearance),
        )
        dz = min(dz, T_up.translation[2] - self.tcp_min_z)
        T_down = self._lifted(T_up, -max(dz, 0.0))
        back = pin.SE3(
            T_down.rotation,
            T_down.translation - 0.05 * T_down.rotation[:, 2] + np.array([0, 0, 0.10]),
        )
        return T_down, back

    def _turned_up(self, T: pin.SE3, x: np.ndarray, theta: float, obs: BlockObservation):
        """The grasp pose ``T`` turned by ``theta`` about the closing axis ``x`` and lifted by
        ``reorient_lift`` or more: the line turns and lifts together (fraction s of each), so
        the lift L keeps the turning block 10 mm off the table all the way,
        L >= max_s (table + 0.01 - lowest(s theta)) / s (a long block grasped at its middle
        sweeps its end down by half its length)."""
        block = BLOCK_CLASSES[obs.class_name]
        pts = _surface(block, 0.006) @ obs.T_world_block.rotation.T
        pts += obs.T_world_block.translation - T.translation  # about the grasp point
        need = self.s.reorient_lift
        for s_ in np.linspace(0.1, 1.0, 10):
            low = float((pts @ _rot(x, s_ * theta).T)[:, 2].min()) + T.translation[2]
            need = max(need, (self.table_z + 0.01 - low) / s_)
        return pin.SE3(_rot(x, theta) @ T.rotation, T.translation + np.array([0.0, 0.0, need]))

    def turn(self, obs: BlockObservation, turn: Turn, options: list | None = None) -> pin.SE3:
        """One re-orientation turn of an observed block (see the module docstring): tilted
        approach along the tool axis, close across the turn axis, lift while turning by
        ``turn.angle`` about the closing axis, lower until the block is ``drop_clearance``
        above the table, release, back off.  ``options``: from :meth:`turn_poses`.  Returns
        the predicted block pose."""
        T_b = obs.T_world_block
        if options is None:
            options = self.turn_poses(obs, turn)
        T_pre = self.motion.transfer(
            [o[0] for o in options], gripper_width=self._opening(turn.width)
        )
        _, T, theta, x = next(o for o in options if o[0] is T_pre)
        self.motion.line(T)
        T_up = self._turned_up(T, x, theta, obs)
        # Checked again from where the arm is now (the plan's check started from the IK's
        # pre-grasp configuration): a lift that fails midway drops the block half turned.
        if not self.motion.lines_followable(self.motion.joint_positions(), [T_up]):
            self.motion.line(T_pre)
            raise SkillError("the turn's lift is not followable from the grasp")
        # Holding it is enough for a turn (pads on studs or an open bottom report less).
        try:
            reported = self._grip(turn.width, turn.axis == 2)
            if not reported <= turn.width + 2 * self.s.grasp_width_tol:
                raise SkillError(f"grasp check: gripper reports {reported * 1e3:.1f} mm for a turn")
        except SkillError:
            self.motion.gripper(self._opening(turn.width))
            self.motion.line(T_pre)
            raise
        T_tcp_block = T.inverse() * T_b
        self.motion.line(T_up)
        # Lower until the turned block (or a fingertip) is just above the table.
        T_down, back = self._put_down(T_up, T_tcp_block, obs, reported)
        try:
            self.motion.line(T_down)
        finally:  # put it down (or drop it from where the arm stopped)
            self.motion.gripper(self._opening(turn.width))
        # Backed off slowly from a block left on its end (or to settle by itself): at full
        # speed the fingers leaving a long block stood on its end tipped it over (towers 128,
        # off the table's edge).  A block on a face it rests on stays as it is put.
        slow = turn.face.startswith("end") or turn.face == "unstable"
        self.motion.line(back, speed=self.s.backoff_speed if slow else 1.0)
        return T_down * T_tcp_block
