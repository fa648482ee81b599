"""Turn: re-orient a lying block by one tilted grasp, turn and put-down.

The task's recipe ("approach tilted 45°, grip, rotate 90°, put down, repeat until upright"),
generalised: the gripper closes along a horizontal block axis a; the block is turned by
theta about a, the tcp tilting from -theta/2 to +theta/2 about its closing axis (45° each
side for a quarter turn), so that another block axis comes vertical and the block lands on a
stable resting face.  :func:`reorientation_plan` searches the shortest sequence of such turns
to the upright posture over the class's resting faces (the turn axis must fit the gripper);
one turn is executed per call and the block is perceived again after it.  A block on a slope
with no such sequence is tipped instead (:func:`tipping_turns`), and settles by itself.

:func:`plan_turn` finds the reachable tilted grasps of one :class:`Turn` whose approach, lift,
put-down and back-off keep off the known blocks, and predicts where the block lands
(:func:`turn_landing`, :func:`turned_pose`); :func:`execute_turn` runs one of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...model.blocks import BLOCK_CLASSES, BlockClass
from ...perception.types import BlockObservation
from ...traj.paths import LinePath
from ..clearance import Carried, Obstacle
from .base import Refusal, SkillContext, SkillError, SkillResult, finished
from .geometry import UP, frame, lifted, rot, surface, surface_at
from .grip import grip, opening
from .reorient import Turn, reorientation_plan, reorientation_plans, tipping_turns

__all__ = [
    "Turn",
    "TurnPlan",
    "execute_turn",
    "fingertips",
    "plan_turn",
    "put_down",
    "reorientation_plan",
    "reorientation_plans",
    "tipping_turns",
    "turn_axis",
    "turn_landing",
    "turn_plan",
    "turned_pose",
    "turned_up",
]


@dataclass(frozen=True)
class TurnPlan:
    """One turn of ``obs``: ``options`` its reachable tilted grasps, (T_pre, T_grasp, theta,
    closing axis) for each way the gripper can hold the block (the transfer chooses among
    them); ``T_after`` the block pose it is predicted to leave (:func:`turned_pose`),
    ``landing`` where it puts the block down (:func:`turn_landing`, N x 2 world xy, m)."""

    obs: BlockObservation
    turn: Turn
    options: tuple[tuple, ...]
    T_after: pin.SE3
    landing: np.ndarray


# -- where the block is held and where it lands ----------------------------------------------
def _stud_row_y(block: BlockClass, turn: Turn) -> float:
    """Where along the block's y the pads hold it for a turn: its centre; for a turn about
    the stud axis of a shaped block (a pad on its top), the stud row nearest the centre of
    mass, so that the pad presses a flat stud cap and not the slope (at the centre of an
    X1-Y3-Z2-FILLET it slides off the fillet and the block stays lying)."""
    if turn.axis != 2 or block.variant is None or not len(block.studs):
        return 0.0
    ys = block.studs[:, 1]
    return float(ys[np.argmin(np.abs(ys - block.com[1]))])


def turn_axis(obs: BlockObservation, turn: Turn) -> tuple[np.ndarray, np.ndarray]:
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
    top = float(surface_at(block, T_b, 0.004)[:, 2].max())
    centre[2] = max(centre[2], top - 0.013)
    return a / np.linalg.norm(a), centre


def _turned(obs: BlockObservation, turn: Turn) -> tuple[pin.SE3, np.ndarray]:
    """``obs``'s block pose turned by ``turn.angle`` about the turn's closing axis through
    the grasp point (:func:`turn_axis`), before it is lowered, and the block's surface
    points there (N, 3, world, m)."""
    T_b = obs.T_world_block
    a, c = turn_axis(obs, turn)
    R = rot(a, turn.angle)
    T = pin.SE3(R @ T_b.rotation, R @ (T_b.translation - c) + c)
    return T, surface_at(BLOCK_CLASSES[obs.class_name], T, 0.004)


def turn_landing(obs: BlockObservation, turn: Turn) -> np.ndarray:
    """Where a turn puts the block down (N, 2 world xy, m): its surface points turned by
    ``turn.angle`` about the horizontal closing axis through the grasp point
    (:func:`turn_axis`), as :func:`execute_turn` holds and lowers it (the pads keep the grasp
    point's xy)."""
    return _turned(obs, turn)[1][:, :2]


def turned_pose(ctx: SkillContext, obs: BlockObservation, turn: Turn) -> pin.SE3:
    """The block pose a turn leaves (a prediction): ``obs``'s pose turned by ``turn.angle``
    about the closing axis through the grasp point, as :func:`turn_landing`, and lowered onto
    the table (its lowest surface point at the table top)."""
    T, pts = _turned(obs, turn)
    drop = float(pts[:, 2].min()) - ctx.table_z
    return pin.SE3(T.rotation, T.translation - np.array([0.0, 0.0, drop]))


# -- the poses of a turn ---------------------------------------------------------------------
def fingertips(T_tcp: pin.SE3, width: float) -> np.ndarray:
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


def turned_up(ctx: SkillContext, T: pin.SE3, x: np.ndarray, theta: float, obs: BlockObservation):
    """The grasp pose ``T`` turned by ``theta`` about the closing axis ``x`` and lifted by
    ``reorient_lift`` or more: the line turns and lifts together (fraction s of each), so
    the lift L keeps the turning block 10 mm off the table all the way,
    L >= max_s (table + 0.01 - lowest(s theta)) / s (a long block grasped at its middle
    sweeps its end down by half its length)."""
    block = BLOCK_CLASSES[obs.class_name]
    pts = surface(block, 0.006) @ obs.T_world_block.rotation.T
    pts += obs.T_world_block.translation - T.translation  # about the grasp point
    need = ctx.s.reorient_lift
    for s_ in np.linspace(0.1, 1.0, 10):
        low = float((pts @ rot(x, s_ * theta).T)[:, 2].min()) + T.translation[2]
        need = max(need, (ctx.table_z + 0.01 - low) / s_)
    return pin.SE3(rot(x, theta) @ T.rotation, T.translation + np.array([0.0, 0.0, need]))


def put_down(ctx: SkillContext, T_up: pin.SE3, T_tcp_block: pin.SE3, obs, width: float):
    """The tcp poses that put a turned block down from ``T_up``: lowered until the block
    (or a fingertip, pads ``width`` apart) is just above the table; backed off 50 mm along
    the tool axis and 0.10 m up after the release."""
    T_block_up = T_up * T_tcp_block
    low_block = surface_at(BLOCK_CLASSES[obs.class_name], T_block_up, 0.004)[:, 2].min()
    low_tips = fingertips(T_up, width)[:, 2].min()
    dz = min(
        low_block - (ctx.table_z + ctx.s.drop_clearance),
        low_tips - (ctx.table_z + ctx.s.finger_clearance),
    )
    dz = min(dz, T_up.translation[2] - ctx.tcp_min_z)
    T_down = lifted(T_up, -max(dz, 0.0))
    back = pin.SE3(
        T_down.rotation,
        T_down.translation - 0.05 * T_down.rotation[:, 2] + np.array([0, 0, 0.10]),
    )
    return T_down, back


def _turn_clear(ctx: SkillContext, obs, turn: Turn, T_pre, T, T_up, mine: Obstacle) -> bool:
    """Whether a turn from the grasp ``T`` passes the known blocks but ``mine`` (the one
    turned) 5 mm above their tops: the approach from ``T_pre`` with the gripper open, the
    turning lift to ``T_up`` and the put-down holding the block, the back-off open; each
    leg whole, its ends included (the put-down is vertical)."""
    T_tcp_block = T.inverse() * obs.T_world_block
    open_ = Carried.gripper(opening(ctx, turn.width))
    held = Carried.gripper(turn.width).holding(obs.class_name, T_tcp_block)
    T_down, back = put_down(ctx, T_up, T_tcp_block, obs, turn.width)
    legs = ((T_pre, T, open_), (T, T_up, held), (T_up, T_down, held), (T_down, back, open_))
    return all(
        ctx.motion.path_clear(LinePath(a, b), c, 0.005, mine.matches, ends=True) for a, b, c in legs
    )


def _grasp_option(ctx: SkillContext, obs, turn: Turn, x: np.ndarray, theta: float, centre, mine):
    """The tilted grasp of the turn closing along ``x`` (turning by ``theta`` about it):
    (T_pre, T, theta, x), or None if it is out of reach or passes too near a known block."""
    z = rot(x, -0.5 * theta) @ -UP
    T = pin.SE3(frame(x, z), centre.copy())
    tips = fingertips(T, turn.width)[:, 2].min()
    lack = max(ctx.table_z + ctx.s.finger_clearance - tips, ctx.tcp_min_z - T.translation[2])
    if lack > 0:
        T = lifted(T, lack)
    T_pre = pin.SE3(T.rotation, T.translation - ctx.s.reorient_approach * T.rotation[:, 2])
    q_pre = ctx.motion.goal_configuration(T_pre, None, 0.03)
    if q_pre is None or ctx.motion.goal_configuration(T, None, 0.03) is None:
        return None
    # The approach, and the lift while turning: followable from the pre-grasp (a failure
    # there would drop the block half turned).
    T_up = turned_up(ctx, T, x, theta, obs)
    if not ctx.motion.lines_followable(q_pre, [T, T_up]):
        return None
    # The tilted wrist keeps off the blocks it knows of, from the pre-grasp to the turned
    # lift (tilted, wrist 1 can come down onto the top of a long block stood on its end
    # beyond the one turned).
    q = ctx.motion.goal_configuration(T, q_pre)
    q_up = None if q is None else ctx.motion.goal_configuration(T_up, q)
    qs = (q_pre, q, q_up)
    if not all(v is not None and ctx.motion.links_clear(v, mine.matches) for v in qs):
        return None
    # The tilted gripper's approach passes no other block it knows of (the housing reaches
    # past a block turned about z, over its neighbours), nor do the turn, the put-down and
    # the back-off (the housing of a turn passes over a tall block 0.13 m away).
    if not _turn_clear(ctx, obs, turn, T_pre, T, T_up, mine):
        return None
    return (T_pre, T, theta, x)


def plan_turn(ctx: SkillContext, obs: BlockObservation, turn: Turn) -> TurnPlan | Refusal:
    """The reachable tilted grasps of one turn of ``obs``, the closing axis either way
    along the turn axis, and where it puts the block.  A :class:`Refusal` if none."""
    a, centre = turn_axis(obs, turn)
    mine = Obstacle.of_block(obs.class_name, obs.T_world_block)
    options = []
    for sign in (1.0, -1.0):  # the closing axis may point either way along a
        # theta: the same world rotation about x
        option = _grasp_option(ctx, obs, turn, sign * a, sign * turn.angle, centre, mine)
        if option is not None:
            options.append(option)
    if not options:
        return Refusal("turn", "no reachable tilted grasp for the turn")
    return turn_plan(ctx, obs, turn, options)


def turn_plan(ctx: SkillContext, obs: BlockObservation, turn: Turn, options) -> TurnPlan:
    """The :class:`TurnPlan` of ``turn`` with the tilted grasps ``options`` (of
    :func:`plan_turn`), and where it puts the block."""
    return TurnPlan(obs, turn, tuple(options), turned_pose(ctx, obs, turn), turn_landing(obs, turn))


# -- execute ---------------------------------------------------------------------------------
def _take(ctx: SkillContext, turn: Turn, T_pre: pin.SE3) -> float:
    """Close on the block for the turn; the width reported.  Holding it is enough (pads on
    studs or an open bottom report less); on a failure the gripper opens and backs off to
    ``T_pre`` before the :class:`SkillError` is raised."""
    try:
        reported = grip(ctx, turn.width, turn.axis == 2)
        if not reported <= turn.width + 2 * ctx.s.grasp_width_tol:
            raise SkillError(f"grasp check: gripper reports {reported * 1e3:.1f} mm for a turn")
    except SkillError:
        ctx.motion.gripper(opening(ctx, turn.width))
        ctx.motion.line(T_pre)
        raise
    return reported


def execute_turn(ctx: SkillContext, plan: TurnPlan) -> SkillResult:
    """The turn (see the module docstring): tilted approach along the tool axis, close
    across the turn axis, lift while turning by ``turn.angle`` about the closing axis, lower
    until the block is ``drop_clearance`` above the table, release, back off.
    ``pose_after``: the block pose predicted from the grasp made."""
    t0 = ctx.motion.arm.time()
    obs, turn, options = plan.obs, plan.turn, plan.options
    T_pre = ctx.motion.transfer([o[0] for o in options], gripper_width=opening(ctx, turn.width))
    _, T, theta, x = next(o for o in options if o[0] is T_pre)
    ctx.motion.line(T)
    T_up = turned_up(ctx, T, x, theta, obs)
    # Checked again from where the arm is now (the plan's check started from the IK's
    # pre-grasp configuration): a lift that fails midway drops the block half turned.
    if not ctx.motion.lines_followable(ctx.motion.start_q(), [T_up]):
        ctx.motion.line(T_pre)
        raise SkillError("the turn's lift is not followable from the grasp")
    reported = _take(ctx, turn, T_pre)
    T_tcp_block = T.inverse() * obs.T_world_block
    ctx.motion.line(T_up)
    # Lower until the turned block (or a fingertip) is just above the table.
    T_down, back = put_down(ctx, T_up, T_tcp_block, obs, reported)
    try:
        ctx.motion.line(T_down)
    finally:  # put it down (or drop it from where the arm stopped)
        ctx.motion.gripper(opening(ctx, turn.width))
    # Backed off slowly from a block left on its end (or to settle by itself): at full
    # speed the fingers leaving a long block stood on its end tip it over.  A block on a
    # face it rests on stays as it is put.
    slow = turn.face.startswith("end") or turn.face == "unstable"
    T_block = T_down * T_tcp_block  # seen on the way back, once the arm is out of view
    speed = ctx.s.backoff_speed if slow else 1.0
    ctx.motion.line(back, speed=speed, look_at=(obs.class_name, T_block))
    return finished(ctx, t0, T_block)
