"""Pick: the vertical grasp of an observed block.

:func:`plan_pick` chooses the grasp (the planner's axis, the others that fit the gripper,
shifted along the pads, closer to the box, across the studs) and its reachable tcp poses;
:func:`execute_pick` comes down onto one, closes, checks the width the gripper reports,
squares an upright block held askew, and hands over the :class:`Held` block (it is lifted by
the next move: a place leaves vertically).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...model.blocks import BLOCK_CLASSES, STUD_HEIGHT
from ...perception.types import BlockObservation
from ...traj.grasps import GraspPlan, plan_vertical_grasp
from ..clearance import Carried, Obstacle, clears
from ..motion import ProtectiveStop
from .base import DescentStopped, Held, Refusal, SkillContext, SkillError, SkillResult
from .geometry import above_table, box_offset, centre_xy, extent, lifted
from .grip import NO_REACH, grip, opening, release_and_retreat, within_reach
from .turn import fingertips

__all__ = [
    "PickPlan",
    "Picked",
    "askew_angle",
    "askew_width",
    "both_ways",
    "closing_axis",
    "descent",
    "other_blocks",
    "pads_blocker",
    "execute_pick",
    "grasp_plans",
    "plan_pick",
    "shifted",
    "square_up",
    "stud_plans",
    "tilted",
]

# the arm's clearance (m) from the table and the box a grasp may keep when none keeps the usual
# 12 mm: the QP IK holds 10 mm (ik.yaml collision_min_distance)
TIGHT_CLEARANCE = 0.0102
_FLIP = pin.SE3(pin.utils.rotate("z", np.pi), np.zeros(3))  # the other way round, same grasp
# the tilts (deg) of a grasp about its closing axis that may keep the housing off the box
_TILTS_DEG = (20.0, -20.0, 30.0, -30.0, 40.0, -40.0)
_PADS_OFF_BOX = 0.012  # m: the open pads of a tilted grasp keep this off the box
_STUD_MARGIN = 0.002  # m: a block on blocks is gripped with the pads this far above the studs


@dataclass(frozen=True)
class PickPlan:
    """A vertical grasp of ``obs``: ``grasp`` the grasp plan (the gripper opens for its
    width), ``poses`` its reachable tcp poses (the transfer chooses among them), ``descent``
    the slow vertical line (m) that ends the way down (0: none); ``strict``: the width the
    gripper reports is checked against the block's (else only that it holds something);
    ``blocker``: the block known that the open pads of the first pose come down onto when
    every reachable grasp's do (:func:`pads_blocker`), these poses included; None if clear."""

    obs: BlockObservation
    strict: bool
    grasp: GraspPlan
    poses: tuple[pin.SE3, ...]
    descent: float
    blocker: Obstacle | None = None

    @property
    def crowded(self) -> bool:
        """Every reachable grasp's open pads come down onto another block known."""
        return self.blocker is not None


@dataclass(frozen=True)
class Picked(SkillResult):
    """A pick's result: ``pose_after`` the block's pose where it was grasped, ``held`` the
    block in the gripper."""

    held: Held | None = None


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


# -- plan ------------------------------------------------------------------------------------
def grasp_plans(ctx: SkillContext, obs: BlockObservation) -> list[GraspPlan]:
    """Vertical grasps of the block, best first: the planner's choice, then the other
    horizontal axes that fit the gripper (near the box the housing may only fit one way);
    none for a block with no axis near horizontal (leaning with its axes tilted both ways);
    on a block whose top is shaped along y (chamfer, fillets), closing along x first (its
    x faces are full height where the pads touch).  An upright block standing on blocks is
    gripped with the pads' lower edges ``_STUD_MARGIN`` above the studs beside its bottom
    (the blocks below it show studs in the cells next to it, as high as ``STUD_HEIGHT``;
    a pad coming down among them stops on one), where it is tall enough."""
    block = BLOCK_CLASSES[obs.class_name]
    T_b = obs.T_world_block
    # on blocks: the studs of the cells beside it stand up to STUD_HEIGHT above its bottom
    clear = STUD_HEIGHT + _STUD_MARGIN if obs.face == "upright" and above_table(ctx, T_b) else 0.0
    try:
        best = plan_vertical_grasp(block, T_b, ctx.table_z, ctx.s.max_width, clear_below=clear)
    except ValueError:  # no axis within 20 deg of horizontal (leaning, tilted both ways)
        return []
    plans = [best]
    for k in (0, 1):
        try:
            p = plan_vertical_grasp(
                block, T_b, ctx.table_z, ctx.s.max_width, axis=k, clear_below=clear
            )
        except ValueError:
            continue
        same = abs(p.T_world_tcp.rotation[:, 0] @ best.T_world_tcp.rotation[:, 0]) > 0.99
        if p.width <= ctx.s.max_width and not same:
            plans.append(p)
    if block.variant is not None:
        plans.sort(key=lambda p: abs(p.T_world_tcp.rotation[:, 0] @ T_b.rotation[:, 0]) < 0.9)
    return plans


def stud_plans(ctx: SkillContext, obs: BlockObservation) -> list[GraspPlan]:
    """The vertical grasp of a lying block across its stud axis, if that axis is horizontal,
    fits the gripper and the block has two studs or more: one pad on the stud tops, the other
    in the open bottom, enough to move the block.  By the box it may be the only grasp: across
    the block's x the housing's long side may come within millimetres of the box, across its
    studs the housing lies along it.  On one stud a block swings in the grasp (by 5 cm, off
    the table's edge), so a block with fewer studs has none."""
    block = BLOCK_CLASSES[obs.class_name]
    if len(block.studs) < 2:
        return []
    try:
        p = plan_vertical_grasp(block, obs.T_world_block, ctx.table_z, axis=2)
    except ValueError:
        return []
    return [p] if p.width <= ctx.s.max_width else []


def both_ways(plans: list[GraspPlan]) -> list[tuple[pin.SE3, GraspPlan]]:
    """(tcp pose, plan) for each plan's pose and that pose turned half about the tool axis."""
    return [(T, p) for p in plans for T in (p.T_world_tcp, p.T_world_tcp * _FLIP)]


def shifted(obs: BlockObservation, T: pin.SE3) -> list[pin.SE3]:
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


def tilted(ctx: SkillContext, obs: BlockObservation, T: pin.SE3, width: float) -> list[pin.SE3]:
    """A vertical grasp ``T`` (pads opened for a block ``width`` wide) tilted about its
    closing axis (tcp x) by each of ``_TILTS_DEG``, about the tcp, smallest first, leaning
    the housing away from the box (the tool axis, pointing down, turns toward it); lifted
    where a pad's lower corner would come below ``finger_clearance`` above the table; kept
    where the open pads' corners stay ``_PADS_OFF_BOX`` off the box's footprint.  The pads
    keep their faces on the block's (the tilt turns them in their own plane): by the box,
    the only grasps of an upright block whose every vertical grasp brings the housing too
    near the box."""
    away = box_offset(ctx, centre_xy(obs))
    if np.linalg.norm(away) < 1e-6:
        return []
    d = away / np.linalg.norm(away)
    open_ = opening(ctx, width)
    out = []
    for deg in _TILTS_DEG:
        Tt = T * pin.SE3(pin.utils.rotate("x", np.deg2rad(deg)), np.zeros(3))
        if Tt.rotation[:2, 2] @ d >= 0.0:
            continue  # the housing leans toward the box
        lack = ctx.table_z + ctx.s.finger_clearance - fingertips(Tt, 0.0)[:, 2].min()
        if lack > 0:
            Tt = lifted(Tt, lack)
        gaps = np.linalg.norm(box_offset(ctx, fingertips(Tt, open_)[:, :2]), axis=1)
        if gaps.min() >= _PADS_OFF_BOX:
            out.append(Tt)
    return out


def vertical(T: pin.SE3) -> bool:
    """Whether the tcp pose ``T`` points its tool axis straight down (within 0.1 deg)."""
    return bool(T.rotation[2, 2] < -0.999998)


def _first_reachable(
    ctx: SkillContext, tries: list, blocker=None
) -> tuple[list[pin.SE3], GraspPlan, Obstacle | None] | None:
    """The reachable poses of the first plan that has any, that plan, and the block the
    first of them is crowded by (None: clear): ``tries`` is a list of ((pose, plan)
    options, clearance), each try's plans in their order (None if no plan has any).  With
    ``blocker`` (the block a pose of a plan is crowded by, or None), every try is first asked
    for the poses that are clear, then for the others (crowded).  The gripper opens for that
    plan's width, and the transfer chooses among its poses."""
    passes = (True,) if blocker is None else (True, False)
    judged: dict[int, Obstacle | None] = {}  # blocker(T, p) by id(T): asked once per pose

    def blocked_by(T: pin.SE3, p: GraspPlan) -> Obstacle | None:
        if id(T) not in judged:
            judged[id(T)] = None if blocker is None else blocker(T, p)
        return judged[id(T)]

    for want in passes:
        for opts, clearance in tries:
            for plan in dict.fromkeys(p for _, p in opts):
                poses = [T for T, p in opts if p is plan and (blocked_by(T, p) is None) == want]
                cands = within_reach(ctx, poses, clearance)
                if cands:
                    return cands, plan, None if want else blocked_by(cands[0], plan)
    return None


def other_blocks(ctx: SkillContext, obs: BlockObservation) -> list[Obstacle]:
    """The blocks known (seen or placed, :attr:`Motion.obstacles`) but ``obs`` itself
    (:meth:`Obstacle.near`)."""
    known = ctx.motion.obstacles() if ctx.motion.obstacles is not None else []
    mine = Obstacle.of_block(obs.class_name, obs.T_world_block)
    return [ob for ob in known if not mine.near(ob)]


def pads_blocker(
    ctx: SkillContext,
    obs: BlockObservation,
    T: pin.SE3,
    width: float,
    others: list[Obstacle] | None = None,
) -> Obstacle | None:
    """The block known (seen or placed, :attr:`Motion.obstacles`) that the open pads come down
    onto on the way to the vertical grasp ``T`` of ``obs`` (pads opened for ``width``), or
    None.  The way down is the vertical line from ``approach_height`` above ``T``, sampled
    10 mm apart; a pad point over another block's footprint grown by 5 mm lower than its top
    meets it.  ``obs`` itself is not counted (``others``: :func:`other_blocks`, if known
    already).  Two blocks lying 6 mm apart meet it: pads opened ``open_margin`` wider than a
    block reach 16 mm past its faces."""
    if others is None:
        others = other_blocks(ctx, obs)
    if not others:
        return None
    h = ctx.s.approach_height
    n = max(int(np.ceil(h / 0.01)), 1) + 1
    line = np.repeat(T.homogeneous[None], n, axis=0)
    line[:, 2, 3] += np.linspace(h, 0.0, n)
    pads = Carried.gripper(opening(ctx, width))
    return next((ob for ob in others if not clears(line, pads, [ob], 0.0, 0.005)), None)


def descent(ctx: SkillContext, obs: BlockObservation, T: pin.SE3) -> float:
    """The length (m) of the slow vertical line that ends a grasp's descent onto ``T``:
    ``slow_descent`` for a lying block; for an upright one standing on other blocks, at
    least enough to start with the pads' lower edges (12 mm below the tcp) 10 mm above
    the block's body; 0 (no line) for an upright block on the table.

    A lying block's pose is read less well than an upright one's, and a pad that meets a
    block at transfer speed bats it away before any lag or finger push shows (one control
    tick of contact, 0.2 mm deep at about 0.6 m/s, sends a block stood on its end off the
    table at 1 m/s): a lying block's grasp ends on a slow vertical line.  On a castle or a
    tower the pads pass 6 mm from the block's sides on the way down past its top, while the
    transfer's curve, low over the placed blocks, may still be turning the wrist (a 1.5 mm
    lag, or a finger pushed open, stops it there): its line comes down at the grasp's
    orientation."""
    d = ctx.s.slow_descent
    if d <= 0.0 or obs.face != "upright":
        return d
    if not above_table(ctx, obs.T_world_block):
        return 0.0
    body_top = obs.T_world_block.translation[2] + BLOCK_CLASSES[obs.class_name].size[2]
    return max(d, body_top + 0.010 - (T.translation[2] - 0.012))


def plan_pick(
    ctx: SkillContext,
    obs: BlockObservation,
    strict: bool = True,
    across: np.ndarray | None = None,
    axes: tuple[int, ...] = (),
) -> PickPlan | Refusal:
    """The vertical grasp of an observed block and its reachable poses, tried in this order:
    the usual 12 mm of the arm from the table and the box; grasps moved off the middle along
    the block (by the box, the housing of a grasp across a long block's middle may come
    11 mm from it, and clear it 32 mm along); closer to the box, still outside the QP's
    10 mm (a short block by the box has no room to shift its grasp, whose housing may keep
    10.4-11.3 mm from the box as the yaw read varies by 2 deg between frames); with
    ``strict=False`` (a block to be moved, held at all), across its studs too
    (:func:`stud_plans`) and, for an upright block, tilted about the closing axis
    (:func:`tilted`: it is put down at the same tilt, upright).  ``across``: the closing
    axis (world) of a grasp of this block whose descent was stopped: grasps closing across
    it come first (the estimate erred along it, and along a face the pads still hold).
    ``axes``: the block axes (0: x, 1: y) the block is to be held by where it is put down
    (:meth:`~qpcastle.supervisor.planner.Target.grip_axes`; the place holds the block as it
    was picked): only grasps closing along one of them are planned, crowded or not (a
    crowded block is pushed apart first), the others only where none of those is reachable.
    Through all of these the grasps whose open pads keep off every other block known
    (:func:`pads_blocker`) come first; only when none of them is reachable are the others
    tried, and the plan is ``crowded``.  A :class:`Refusal` if none is reachable."""
    plans = grasp_plans(ctx, obs)
    if axes:
        along = [p for p in plans if closing_axis(obs, p.T_world_tcp) in axes]
        if along and len(along) < len(plans):
            found = _plan_from(ctx, obs, strict, across, along)
            if not isinstance(found, Refusal):
                return found
    return _plan_from(ctx, obs, strict, across, plans)


def _plan_from(
    ctx: SkillContext,
    obs: BlockObservation,
    strict: bool,
    across: np.ndarray | None,
    plans: list[GraspPlan],
) -> PickPlan | Refusal:
    """:func:`plan_pick` from the vertical grasps ``plans``."""
    if across is not None:
        plans = sorted(plans, key=lambda p: abs(p.T_world_tcp.rotation[:, 0] @ across) > 0.5)
    options = both_ways(plans)
    moved = [(T, p) for T0, p in options for T in shifted(obs, T0)]
    tries = [(options, 0.012), (moved, 0.012), (options, TIGHT_CLEARANCE)]
    studs = [] if strict else both_ways(stud_plans(ctx, obs))
    if studs:
        tries.append((studs, 0.012))
    if not strict and obs.face == "upright":
        tilts = [(T, p) for T0, p in options for T in tilted(ctx, obs, T0, p.width)]
        tries.append((tilts, 0.012))
    others = other_blocks(ctx, obs)
    found = _first_reachable(ctx, tries, lambda T, p: pads_blocker(ctx, obs, T, p.width, others))
    if found is None:
        return Refusal("pick", NO_REACH)
    poses, grasp, blocker = found
    return PickPlan(obs, strict, grasp, tuple(poses), descent(ctx, obs, poses[0]), blocker)


# -- execute ---------------------------------------------------------------------------------
def closing_axis(obs: BlockObservation, T_tcp: pin.SE3) -> int:
    """The block axis (0, 1, 2: x, y, studs) nearest the tcp's closing axis."""
    return int(np.argmax(np.abs(obs.T_world_block.rotation.T @ T_tcp.rotation[:, 0])))


def _check_width(ctx: SkillContext, reported: float, width: float, nominal: float | None = None):
    ok = abs(reported - width) <= ctx.s.grasp_width_tol
    if nominal is not None:
        ok = ok or abs(reported - nominal) <= ctx.s.grasp_width_tol
    if not ok:
        raise SkillError(
            f"grasp check: gripper reports {reported * 1e3:.1f} mm, expected {width * 1e3:.1f} mm"
        )


def _close(ctx: SkillContext, width: float, nominal: float | None = None, askew: bool = False):
    """Close on a block expected ``width`` wide (or ``nominal``: its box extent, when the
    planned slice came out wider, e.g. from a slightly tilted pose estimate); the width
    reported.  With ``askew`` (an upright block, squared next by the caller), a width up to
    that of pads ``square_max_deg`` askew on its faces passes too (a small block's yaw read
    14 deg off puts its pads 36.5-37.6 mm apart on its 31 mm: squared, not failed)."""
    reported = grip(ctx, min(width, nominal or width))
    if askew and width < reported <= askew_width(width, np.deg2rad(ctx.s.square_max_deg)):
        return reported
    _check_width(ctx, reported, width, nominal)
    return reported


def square_up(
    ctx: SkillContext, T: pin.SE3, width: float, reported: float
) -> tuple[pin.SE3, float]:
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
        ctx.motion.gripper(opening(ctx, width))
        T_try = T * pin.SE3(pin.utils.rotate("z", sign * theta), np.zeros(3))
        ctx.motion.line(T_try)
        w = ctx.motion.gripper(max(width - ctx.s.squeeze, 0.0))
        if w < best[0]:
            best = (w, T_try)
        if w - width <= ctx.s.square_tol:
            return T_try, w
    w, T_best = best
    if T_best is not T_try:
        ctx.motion.gripper(opening(ctx, width))
        ctx.motion.line(T_best)
        w = ctx.motion.gripper(max(width - ctx.s.squeeze, 0.0))
    return T_best, w


def _descend(ctx: SkillContext, plan: PickPlan) -> pin.SE3:
    """The transfer onto one of the plan's poses with the gripper opened for its width; with
    a :func:`descent`, the transfer ends on a vertical line that long at the grasp's
    orientation taken at most at ``descent_speed`` (m/s), in the same move: the arm does not
    stop above the block.  A protective stop on that line is a :class:`DescentStopped` with
    the grasp's closing axis.  Returns the grasp pose moved to."""
    width = opening(ctx, plan.grasp.width)
    cands = list(plan.poses)
    if plan.descent <= 0.0:
        return ctx.motion.transfer(cands, gripper_width=width)
    try:
        return ctx.motion.transfer(
            cands, gripper_width=width, land=plan.descent, land_speed=ctx.s.descent_speed
        )
    except ProtectiveStop as exc:
        T = exc.target
        if T is None or not _on_line(ctx.motion.tcp_pose(), T, plan.descent):
            raise
        raise DescentStopped(str(exc), T.rotation[:, 0]) from exc


def _on_line(T_tcp: pin.SE3, T: pin.SE3, length: float, tol: float = 0.003) -> bool:
    """Whether the tcp is on the vertical line ``length`` (m) long above the grasp ``T``
    (within ``tol`` m across it and along it)."""
    d = T_tcp.translation - T.translation
    return bool(np.hypot(d[0], d[1]) <= tol and -tol <= d[2] <= length + tol)


def _hold(ctx: SkillContext, plan: PickPlan, T: pin.SE3) -> tuple[pin.SE3, float]:
    """Close at the grasp ``T`` and check the width reported (not ``strict``: only that it
    holds something; an upright block held askew is squared); the grasp pose and width."""
    obs, width = plan.obs, plan.grasp.width
    nominal = extent(BLOCK_CLASSES[obs.class_name], closing_axis(obs, T))
    if plan.strict:
        reported = _close(ctx, width, nominal, askew=obs.face == "upright")
    else:  # holding it at all is enough (a lying block picked to be moved elsewhere)
        reported = grip(ctx, width, closing_axis(obs, T) == 2)
        if not reported <= width + ctx.s.grasp_width_tol:
            raise SkillError(f"grasp check: gripper reports {reported * 1e3:.1f} mm")
    if plan.strict and obs.face == "upright" and reported - width > ctx.s.square_tol:
        T, reported = square_up(ctx, T, width, reported)
        _check_width(ctx, reported, width, nominal)
    return T, reported


def _held(ctx: SkillContext, obs: BlockObservation, T: pin.SE3, reported: float) -> Held:
    """The block held at the grasp ``T``, the gripper reporting ``reported`` (m)."""
    T_tcp_block = T.inverse() * obs.T_world_block
    p = T_tcp_block.translation.copy()
    p[0] = 0.0  # the fingers centre the block along the closing axis
    R = T_tcp_block.rotation
    if obs.face == "upright" and vertical(T):
        # The grasp is square (square_up): the block's axes are along the tcp's.  With
        # R = Rx(pi) Rz(phi) (block z down the tcp z), phi snaps to a multiple of 90 deg,
        # so the placement's yaw no longer carries the camera's yaw error.
        down = pin.utils.rotate("x", np.pi)
        M = down.T @ R
        phi = np.arctan2(M[1, 0], M[0, 0])
        R = down @ pin.utils.rotate("z", float(np.round(phi / (np.pi / 2)) * (np.pi / 2)))
    on_blocks = obs.face == "upright" and above_table(ctx, obs.T_world_block)
    source = Obstacle.of_block(obs.class_name, obs.T_world_block)
    return Held(obs.class_name, pin.SE3(R, p), reported, on_blocks, source)


def execute_pick(ctx: SkillContext, plan: PickPlan) -> Picked:
    """Come down onto the grasp (the gripper opening on the way), close, check the width the
    gripper reports.  Raises :class:`DescentStopped` if the way down was stopped, a
    :class:`SkillError` on a failed grasp (the gripper opened and lifted first)."""
    t0 = ctx.motion.arm.time()
    try:
        T = _descend(ctx, plan)
    except DescentStopped:
        raise
    except ProtectiveStop as exc:
        raise DescentStopped(str(exc)) from exc
    try:
        T, reported = _hold(ctx, plan, T)
    except SkillError:
        release_and_retreat(ctx, plan.grasp.width, ctx.s.approach_height)
        raise
    held = _held(ctx, plan.obs, T, reported)
    return Picked("ok", plan.obs.T_world_block, "", ctx.motion.arm.time() - t0, held)
