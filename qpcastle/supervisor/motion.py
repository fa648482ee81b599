"""Motion primitives of the supervisor: Cartesian lines, Bézier transfers and joint moves of the
tcp, converted to joint paths by the configured IK solver, timed by ruckig and executed through
the :class:`~qpcastle.cell.ArmInterface`.

Every move starts from where the last one left the arm: its commanded end configuration, which
the servos hold, while the encoders read within ``_HOLD_TOL`` of it, else the measured joint
positions (its forward kinematics is the path's first pose).  A plan so made does not wait for
the move before it to finish (:class:`~qpcastle.supervisor.clock.RobotClock` charges it
pipelined).  Every move is planned completely before anything moves (a refused move raises
:class:`MotionError` with the arm at rest where it was), and adds its duration to
:attr:`Motion.motion_s`.  A move the controller's protective stop halted (the arm or a finger
ran into something) raises :class:`ProtectiveStop`, the arm at rest where it backed off to.
Poses are ``T_world_tcp`` (tcp z the approach axis, x the closing axis), lengths in m, angles
in rad.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
import pinocchio as pin

from ..cell import ArmInterface, MotionOutcome
from ..ik import IKSolver
from ..ik.analytic import AnalyticIK, select_closest
from ..ik.settings import KeepoutSettings
from ..model.mjcf import OBSTACLE_GEOMS, arm_geom_names, build_arm_model
from ..model.robot import RobotModel
from ..traj import KinematicLimits, LinePath, to_joint_path
from ..traj.convert import PathInfeasible
from ..traj.settings import TrajSettings
from ..traj.task_paths import transfer_path
from ..traj.timing import SpeedZone, ruckig_joint_move, ruckig_path
from .clearance import Carried, Obstacle, clears
from .sight import MovingFrame, Sight, block_box_points

__all__ = ["Motion", "MotionError", "ProtectiveStop"]

#: The least distance (m) of the arm's links from the table and the box along the fallback
#: transfer's joint move (its ends are at the safe height; the branches between may dip).
_SWEEP_CLEARANCE = 0.02
#: How far (rad, any joint) the encoders may read from the last commanded end configuration
#: for a move to start from that configuration (a settled move reads within 1e-4 rad of it;
#: a grasp or a push that moved the arm reads farther, and the move starts where it reads).
_HOLD_TOL = 1e-3
# how much higher than the higher of its ends a waypoint of a fallback joint move goes (m)
_VIA_RISES = (0.10, 0.20)


#: the links whose cylinders :meth:`Motion.links_clear` keeps off the known blocks
_KNOWN_CLEAR_LINKS = ("forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")


def _best_plan(plans: list[tuple]) -> tuple:
    """The transfer plan to run: the fastest of those ending at least 1 rad (joint positions)
    from the joint limits, else the one ending farthest from them."""
    good = [p for p in plans if p[0] >= 1.0]
    return min(good, key=lambda p: p[1]) if good else max(plans, key=lambda p: p[0])


class MotionError(RuntimeError):
    """A move that cannot be planned (no IK solution outside the keep-outs, a path the IK
    cannot follow); raised before the arm moves."""


class ProtectiveStop(MotionError):
    """The controller halted a move partway (:attr:`MotionOutcome.stopped`): the arm was held
    back, or a finger pushed, by something it ran into.  The arm backed off a little along
    its path and holds there.  ``target``: the pose the move was going to (set by
    :meth:`Motion.transfer`, which chooses it among candidates), else None."""

    target: pin.SE3 | None = None


class Motion:
    """Plans and runs tcp moves.

    Args:
        robot: kinematics; arm: the robot interface; solver: the IK that converts Cartesian
        paths (``qp`` or ``dls``); limits: joint velocity / acceleration / jerk limits;
        traj: path sampling and timing settings; keepout: the singular zones kept out of
        (goal configurations keep ``goal_margin`` more from the wrist and elbow zones and
        ``shoulder_margin`` more from the shoulder zone: a block spawned just outside the
        unreachable radius has its wrist centre right above it, 0.155 m from the axis).
    """

    def __init__(
        self,
        robot: RobotModel,
        arm: ArmInterface,
        solver: IKSolver,
        limits: KinematicLimits,
        traj: TrajSettings,
        keepout: KeepoutSettings,
        goal_margin: float = 0.02,
        safe_height: float = 0.30,
        shoulder_margin: float = 0.003,
    ):
        self.robot = robot
        self.arm = arm
        self.solver = solver
        self.limits = limits
        self.traj = traj
        self.keepout = keepout
        self.goal_margin = goal_margin
        self.shoulder_margin = shoulder_margin
        self.safe_z = float(robot.workcell.table.top_z) + float(safe_height)
        self.analytic = AnalyticIK(robot)
        # Collision geometry of the arm and the workcell, for clearance checks of goals.
        self._mj = build_arm_model(robot)
        self._mj_data = mujoco.MjData(self._mj)
        geom = mujoco.mjtObj.mjOBJ_GEOM
        self._arm_geoms = [mujoco.mj_name2id(self._mj, geom, n) for n in arm_geom_names(self._mj)]
        self._obstacles = [mujoco.mj_name2id(self._mj, geom, n) for n in OBSTACLE_GEOMS]
        # The wrist's and forearm's cylinders, for clearance from the known blocks (the
        # gripper and its housing are checked as points: clearance.Carried).
        self._link_cylinders = [
            g
            for g in self._arm_geoms
            if self._mj.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
            and self._mj.body(int(self._mj.geom_bodyid[g])).name in _KNOWN_CLEAR_LINKS
        ]
        # The table top and the box as footprints with tops, for the fallback joint move.
        t, b = robot.workcell.table, robot.workcell.box
        lo, hi = np.asarray(t.min_xy, dtype=float), np.asarray(t.max_xy, dtype=float)
        c, size = np.asarray(b.center, dtype=float), np.asarray(b.size, dtype=float)
        self._cell = (
            Obstacle(0.5 * (lo + hi), np.eye(2), 0.5 * (hi - lo), float(t.top_z)),
            Obstacle(c[:2], np.eye(2), 0.5 * size[:2], float(c[2] + 0.5 * size[2])),
        )
        self.motion_s = 0.0
        self.moves = 0
        #: largest tcp tracking error (mm) and |torque| / torque limit over the executed moves
        self.max_tcp_err_mm = 0.0
        self.max_torque_ratio = 0.0
        #: moves the protective stop halted
        self.stops = 0
        #: Called with (move kind, note) for every executed move (e.g. an event log): its
        #: duration, largest tcp lag (mm) and |torque| / limit, and a protective stop's cause.
        self.on_move = None
        #: The blocks the supervisor knows of (:class:`Obstacle`), for transfers that try lower
        #: lifts (``traj.path.low_lifts``); None: every transfer uses ``bezier_lift``.
        self.obstacles: Callable[[], list[Obstacle]] | None = None
        self._q_held: np.ndarray | None = None  # the last move's commanded end, if it ended
        #: The camera as a moving arm uses it (:mod:`.sight`); None: no frame during a move.
        self.sight: Sight | None = None
        #: The frame the last move took of the block it was given to look at, if it took one.
        self.seen: MovingFrame | None = None

    # -- queries -----------------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        """The measured joint positions (rad)."""
        return self.arm.joint_positions()

    def start_q(self) -> np.ndarray:
        """Where the next move starts (rad): the last move's commanded end configuration while
        the encoders read within ``_HOLD_TOL`` of it (the servos hold it), else the measured
        joint positions."""
        q = self.arm.joint_positions()
        held = self._q_held
        if held is not None and float(np.max(np.abs(held - q))) <= _HOLD_TOL:
            return held.copy()
        return q

    def tcp_pose(self) -> pin.SE3:
        """The tcp pose the next move starts from (:meth:`start_q`)."""
        return self.robot.fk(self.start_q())

    def _goal_ok(self, q: np.ndarray) -> bool:
        k, m = self.keepout, self.goal_margin
        return (
            self.robot.shoulder_distance(q) >= k.r_shoulder + self.shoulder_margin
            and abs(np.sin(q[2])) >= k.eps_elbow + m
            and abs(np.sin(q[4])) >= k.eps_wrist + m
        )

    def goal_configuration(
        self, T: pin.SE3, q_ref: np.ndarray | None = None, clearance: float | None = None
    ) -> np.ndarray | None:
        """The closed-form solution of ``T`` nearest to ``q_ref`` (default: the arm's q) whose
        wrist, elbow and shoulder stay out of the keep-outs with margin (and, if given, whose
        arm keeps ``clearance`` (m) from the table and the box); None if none."""
        ref = self.arm.joint_positions() if q_ref is None else np.asarray(q_ref, dtype=float)
        Q, valid = self.analytic.solve_all(T)
        valid = valid.copy()
        for i in range(Q.shape[1]):
            if valid[0, i] and not self._goal_ok(Q[0, i]):
                valid[0, i] = False
            elif valid[0, i] and clearance is not None and self.clearance(Q[0, i]) < clearance:
                valid[0, i] = False
        q, ok = select_closest(Q, valid, ref, self.robot.limits.lower, self.robot.limits.upper)
        return q[0] if ok[0] else None

    def clearance(self, q: np.ndarray, cap: float = 0.2) -> float:
        """Smallest distance (m, at most ``cap``) of the arm's collision geoms (links and the
        gripper housing) from the table and the box at configuration q."""
        d = self._mj_data
        d.qpos[:] = q
        mujoco.mj_kinematics(self._mj, d)
        fromto = np.zeros(6)
        best = cap
        for g in self._arm_geoms:
            for o in self._obstacles:
                best = min(best, mujoco.mj_geomDistance(self._mj, d, g, o, cap, fromto))
        return float(best)

    def links_clear(
        self, q: np.ndarray, skip: Callable[[Obstacle], bool] | None = None, gap: float = 0.002
    ) -> bool:
        """Whether at configuration ``q`` the forearm's and the wrist's cylinders (each taken
        as the capsule of its axis and radius) keep ``gap`` (m) from the boxes of the known
        blocks but those ``skip`` accepts: no axis point within radius + ``gap`` over a
        footprint is lower than radius + ``gap`` above its top.  A turn tilts the wrist, so
        turning a block beyond a tall one (a long block stood on its end, some 0.2 m from
        the base axis) can bring wrist 1 down onto the tall block's top (by up to 37 mm).
        The gap is 2 mm, not 5: a wrist may pass 0-5 mm over a block without touching it,
        and 5 mm refuses turns that are needed.  True when the supervisor gives none."""
        known = self._known(skip)
        if not known:
            return True
        m, d = self._mj, self._mj_data
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        world = np.eye(4)[None]  # the axis points are in the world frame already
        for g in self._link_cylinders:
            r, half = m.geom_size[g, 0], m.geom_size[g, 1]
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
            pts = d.geom_xpos[g] + np.linspace(-half, half, 5)[:, None] * axis
            if not clears(world, Carried(pts), known, r + gap, r + gap):
                return False
        return True

    def reachable(self, T: pin.SE3) -> bool:
        """Whether ``T`` has a closed-form solution outside the keep-outs (within the joint
        limits; the arm is not consulted)."""
        return self.goal_configuration(T, np.zeros(6)) is not None

    # -- moves -------------------------------------------------------------------------------
    def _run(
        self, traj, gripper_width, kind: str, note: str = "", contact: bool = False, look_at=None
    ):
        self._q_held = None
        self.seen = None
        out = self._execute(traj, gripper_width, contact, look_at)
        if not out.stopped:
            self._q_held = np.array(traj.q[-1], dtype=float)
        self.motion_s += out.duration_s
        self.moves += 1
        self.max_tcp_err_mm = max(self.max_tcp_err_mm, out.max_tcp_err_mm)
        self.max_torque_ratio = max(self.max_torque_ratio, out.max_torque_ratio)
        if self.on_move is not None:
            stop = f", protective stop: {out.stopped}" if out.stopped else ""
            self.on_move(
                kind,
                f"{out.duration_s:.2f} s, lag {out.max_tcp_err_mm:.1f} mm, torque "
                f"{out.max_torque_ratio:.2f}{note}{stop}",
            )
        if out.stopped:
            self.stops += 1
            raise ProtectiveStop(f"protective stop in a {kind} move: {out.stopped}")
        return out

    def _execute(self, traj, gripper_width, contact: bool, look_at) -> MotionOutcome:
        """``traj`` executed; with ``look_at`` (class name, block pose) and a :attr:`sight`,
        in two parts with a frame of that block between them, taken at the first sample from
        which the arm is out of the camera's view of it (:attr:`seen`; see :mod:`.sight`)."""
        k = None
        if look_at is not None and self.sight is not None:
            w = self._opening(gripper_width)
            k = self.sight.first_clear(traj.q, w, block_box_points(*look_at))
        if k is None:
            return self.arm.execute(traj, gripper_width, contact=contact)
        head, tail = traj.split(k)
        a = self.arm.execute(head, gripper_width, contact=contact)
        if a.stopped:
            return a
        frame = self.sight.snap()
        q, w = self.arm.joint_positions(), self.arm.gripper_width()
        self.seen = MovingFrame(frame, q, w, look_at[0], look_at[1], tail.duration)
        b = self.arm.execute(tail, gripper_width, contact=contact)
        return MotionOutcome(
            a.duration_s + b.duration_s,
            max(a.max_tcp_err_mm, b.max_tcp_err_mm),
            max(a.max_torque_ratio, b.max_torque_ratio),
            b.stopped,
        )

    def _convert(self, path, speed: float = 1.0, end_zone: tuple[float, float] | None = None):
        """``path`` to joints from the arm's configuration and timed (limits x ``speed``; the
        last ``end_zone[0]`` m at most ``end_zone[1]`` m/s: :meth:`SpeedZone.last`; a
        transfer's landing line is vertical at the target's orientation, so along it s is
        the tcp's height above the target)."""
        q0 = self.start_q()
        try:
            jp = to_joint_path(path, self.solver, q0, self.traj.path)
        except PathInfeasible as exc:
            qs = np.array2string(q0, precision=3, separator=", ")
            raise MotionError(f"path not followable from q = {qs}: {exc}") from None
        limits = self.limits if speed == 1.0 else self.limits.scaled(speed, speed**2, speed**3)
        rate = self.traj.ruckig.control_rate_hz
        zones = () if end_zone is None else (SpeedZone.last(jp, *end_zone),)
        return ruckig_path(jp, limits, rate, self.traj.ruckig, zones)

    def lines_followable(self, q0: np.ndarray, poses: list[pin.SE3]) -> bool:
        """Whether the IK can follow straight lines from the tcp pose of ``q0`` (rad) through
        ``poses`` in turn (a dry run of :meth:`line`'s conversion; nothing moves): a skill
        checks a whole sequence before it starts, not midway with a block in the gripper."""
        q = np.asarray(q0, dtype=float)
        T0 = self.robot.fk(q)
        for T in poses:
            try:
                jp = to_joint_path(LinePath(T0, T), self.solver, q, self.traj.path)
            except (PathInfeasible, ValueError):
                return False
            q, T0 = jp.q[-1], T
        return True

    def line(
        self,
        T: pin.SE3,
        gripper_width: float | None = None,
        speed: float = 1.0,
        contact: bool = False,
        look_at: tuple[str, pin.SE3] | None = None,
    ):
        """Straight line (slerp orientation) from the current tcp pose to ``T``; ``speed``
        scales the joint velocity limits (acceleration by its square, jerk by its cube: the
        same motion, slower in time), e.g. for a push; ``contact``: the fingers push
        something on purpose (see :meth:`ArmInterface.execute`); ``look_at`` (class name,
        block pose): a block the camera is to see on the way, once the arm is out of its
        view (:attr:`seen`; a move away from a block just let go of)."""
        T0 = self.tcp_pose()
        if (
            np.linalg.norm(T0.translation - T.translation) < 1e-4
            and np.linalg.norm(pin.log3(T0.rotation.T @ T.rotation)) < 1e-3
        ):
            return None
        traj = self._convert(LinePath(T0, T), speed)
        return self._run(traj, gripper_width, "line", contact=contact, look_at=look_at)

    def _limit_margin(self, q: np.ndarray) -> float:
        lim = self.robot.limits
        return float(np.min(np.minimum(q - lim.lower, lim.upper - q)))

    def path_clear(
        self,
        path,
        carried: Carried,
        gap: float | None = None,
        skip: Callable[[Obstacle], bool] | None = None,
        ends: bool = False,
    ) -> bool:
        """Whether ``path`` keeps ``carried`` ``gap`` (m; default ``obstacle_clearance``)
        above the known obstacles but those ``skip`` accepts (:meth:`_clears`; ``ends``: its
        samples near the ends too); True when the supervisor gives none."""
        if self.obstacles is None:
            return True
        gap = self.traj.path.obstacle_clearance if gap is None else gap
        return self._clears(path, carried, self._known(skip), gap, ends)

    def _known(self, skip: Callable[[Obstacle], bool] | None = None) -> list[Obstacle]:
        """The obstacles the supervisor gives (none if it gives none), but those ``skip``
        accepts."""
        known = self.obstacles() if self.obstacles is not None else []
        return [ob for ob in known if skip is None or not skip(ob)]

    def _clears(
        self, path, carried: Carried, obstacles: list[Obstacle], gap: float, ends: bool = False
    ) -> bool:
        """:func:`~qpcastle.supervisor.clearance.clears` at samples of ``path`` 10 mm apart,
        footprints grown by 5 mm; unless ``ends``, the samples within 3 mm (horizontally) of
        either end are left out: there a transfer's tcp rises or lands vertically, as on any
        lift.  A turn's legs are checked whole: its put-down is a vertical line, every sample
        of it near an end, yet the tilted housing comes down with it and can land in the box
        of a block beside the turned one (5 mm into it was enough to push that block off the
        table)."""
        _, poses = path.sample(0.01, 0.1, self.traj.path.angle_weight)
        if not ends:
            tcp = poses[:, :2, 3]
            off = np.minimum(
                np.linalg.norm(tcp - tcp[0], axis=1), np.linalg.norm(tcp - tcp[-1], axis=1)
            )
            poses = poses[off > 0.003]
        return clears(poses, carried, obstacles, gap, 0.005)

    def transfer(
        self,
        targets: pin.SE3 | list[pin.SE3],
        gripper_width: float | None = None,
        lift: float | None = None,
        carried: Carried | None = None,
        rise: float = 0.0,
        land: float = 0.0,
        skip: Callable[[Obstacle], bool] | None = None,
        land_speed: float | None = None,
    ) -> pin.SE3:
        """A long move to ``targets`` (one pose, or equivalent poses to choose from, e.g. the
        two grasps of a symmetric gripper): the Bézier transfer that keeps the wrist centre out
        of the shoulder zone and lands vertically; ``rise`` and ``land`` (m): on vertical
        lines that long at the start and the end (:func:`~qpcastle.traj.task_paths.transfer_path`:
        a block stood on studs comes off them, and goes onto them, straight; they cost about
        0.5 s).  Its lift is the lowest of
        ``traj.path.low_lifts``, ``bezier_lift`` and 1.4 and 1.8 times that whose curve keeps
        ``carried`` (default: the gripper opened to ``gripper_width``, or as it is) clear of
        the known obstacles but those ``skip`` accepts (:meth:`_clears`; the block being
        carried, where it was seen before it was picked), else ``bezier_lift`` (``lift`` if
        given: that one, unchecked).  With a vertical line at an end, ``bezier_lift`` is timed
        too when it clears and the faster kept: a low curve bends sharply onto the line, which
        it meets at speed (0.6 m with the 25 mm landing: 1.33 s at 0.08 m, 0.98 s at 0.25 m;
        without the line 0.82 and 0.95 s).  Among the candidates whose curve the IK can
        follow, the one ending farthest from the joint limits (wrist 3 winds up over many
        moves) wins.  If no curve can be followed: straight up to the safe height, a joint
        move there, straight down (:meth:`_high_joint_transfer`).  ``land_speed`` (m/s): the
        landing line is taken at most this fast, within the one move (a
        :class:`~qpcastle.traj.timing.SpeedZone`: the arm keeps its speed down to the line
        instead of stopping above it).  Returns the pose moved to; a protective stop on the
        way carries it as ``target``.

        Raises:
            MotionError: no candidate can be reached either way (nothing has moved).
        """
        cands = [targets] if isinstance(targets, pin.SE3) else list(targets)
        T0 = self.tcp_pose()
        h = self.traj.path.bezier_lift if lift is None else lift
        checked: tuple[float, ...] = ()  # lifts whose curve must clear the obstacles
        obstacles: list[Obstacle] = []  # with no lift checked, neither is consulted
        gap = 0.0
        if lift is None and self.obstacles is not None:
            checked = (*sorted(self.traj.path.low_lifts), h, 1.4 * h, 1.8 * h)
            obstacles = self._known(skip)
            carried = carried or self._open_gripper(gripper_width)
            gap = self.traj.path.obstacle_clearance
        zone = (land, land_speed) if land > 0.0 and land_speed is not None else None
        plans, notes = self._transfer_plans(
            cands, T0, h, checked, rise, land, carried, obstacles, gap, zone
        )
        if plans:
            _, _, T, traj, k = _best_plan(plans)
            try:
                self._run(traj, gripper_width, "transfer", f" (lift {k:.2f} m)")
            except ProtectiveStop as exc:
                exc.target = T
                raise
            return T
        return self._fallback_transfer(cands, gripper_width, notes, carried)

    def _transfer_plans(
        self, cands, T0, h, checked, rise, land, carried, obstacles, gap, zone=None
    ):
        """The curves' plans (joint-limit margin in rad, duration in s, target, trajectory,
        lift in m), one per candidate in turn until one ends 1 rad from the limits, and the
        refusals of the candidates with none."""
        plans, notes = [], []
        lines = rise > 0.0 or land > 0.0
        for T in cands:
            found, err = self._transfer_curves(
                T0, T, h, checked, lines, rise, land, carried, obstacles, gap, zone
            )
            if not found:
                notes.append(err)
                continue
            traj, k = min(found, key=lambda f: f[0].duration)
            plans.append((self._limit_margin(traj.q[-1]), traj.duration, T, traj, k))
            if plans[-1][0] >= 1.0:
                break
        return plans, notes

    def _transfer_curves(
        self, T0, T, h, checked, lines, rise, land, carried, obstacles, gap, zone=None
    ):
        """The transfer curves from ``T0`` to ``T`` (world tcp poses) the IK can follow, as
        (joint trajectory, lift in m): the lowest ``checked`` lift whose curve clears the
        obstacles (and ``h`` too, with lines), else ``h`` unchecked; and the last refusal.
        ``zone``: (length m, speed m/s) of the path's end taken at most that fast."""
        found, err, h_tried = [], "", False
        # the lowest that clears and can be followed (and h, with lines); none clears: h,
        # as without obstacles
        for k, check in [*((k, True) for k in checked), (h, False)]:
            if found and k != h:
                continue  # with lines, h is still timed; no other lift
            if not check and (h_tried or found):
                break  # the unchecked h only when no lift that clears could be followed
            try:
                path = transfer_path(
                    self.robot, T0, T, k, self.keepout.r_shoulder, rise=rise, land=land
                )
                if check and not self._clears(path, carried, obstacles, gap):
                    continue
                h_tried = h_tried or k == h
                found.append((self._convert(path, end_zone=zone), k))
                if not lines or k >= h:
                    break
            except (MotionError, ValueError) as exc:
                err = str(exc)
        return found, err

    def _fallback_transfer(self, cands, gripper_width, notes, carried) -> pin.SE3:
        """The first candidate (world tcp pose) :meth:`_high_joint_transfer` reaches, moved
        to; raises :class:`MotionError` if none."""
        last: Exception | None = None
        for T in cands:
            try:
                note = f" (curve refused: {notes[-1]})"
                self._high_joint_transfer(T, gripper_width, note, carried)
                return T
            except ProtectiveStop:
                raise  # the arm moved and was stopped: not a candidate to pass over
            except MotionError as exc:
                last = exc
        raise MotionError(f"no transfer to the target: {last}")

    def _high_joint_transfer(
        self, T: pin.SE3, gripper_width, note: str, carried: Carried | None = None
    ):
        """Fallback transfer: straight up to the safe height, a joint move there to above
        ``T`` (in the IK branch nearest the arm's that reaches ``T``), straight down.  The
        joint move is refused unless, at its samples, ``carried`` (default: the gripper as it
        is) keeps ``obstacle_clearance`` above the table, the box and the known obstacles (a
        joint move dips between its ends, by as much as 0.1 m below the safe height: it is
        checked against what is there, as a bound on the dip refuses moves over empty
        table), and unless the arm's links keep ``_SWEEP_CLEARANCE`` from the table and the
        box all along (a joint move between two IK branches can sweep wrist 1 through the
        table while the tcp stays high).  A joint move refused so goes through a waypoint
        higher up if two moves through it keep clear (:meth:`_high_legs`)."""
        T0 = self.tcp_pose()
        up = pin.SE3(T0.rotation, np.r_[T0.translation[:2], max(T0.translation[2], self.safe_z)])
        above = pin.SE3(T.rotation, np.r_[T.translation[:2], max(T.translation[2], self.safe_z)])
        # Above ``T`` in the branch that reaches ``T`` itself: from the branch the arm is in,
        # a far place can lie beyond the elbow's keep-out.
        q_up = self.goal_configuration(up)
        q_goal = None if q_up is None else self.goal_configuration(T, q_up)
        q_above = None if q_goal is None else self.goal_configuration(above, q_goal)
        if q_up is None or q_above is None:
            raise MotionError(f"no IK solution outside the keep-outs at the safe height{note}")
        carried = carried or self._open_gripper(gripper_width)
        legs = self._high_legs(q_up, q_above, up, above, carried, note)
        self.line(up, gripper_width)
        for q in legs:
            self.joint_move(q, gripper_width, note)
        return self.line(T, gripper_width)

    def _high_legs(self, q_up, q_above, up: pin.SE3, above: pin.SE3, carried, note: str):
        """The joint moves (their end configurations) from ``q_up`` to ``q_above``: one
        straight joint move if it keeps clear (:meth:`_check_joint_move`), else two through
        a waypoint above the middle of the two tcp positions (:meth:`_via_xy`), ``_VIA_RISES``
        higher than the higher of them, the tcp turned half way (a joint move between far
        configurations dips most at its middle; two shorter ones dip less), in the IK branch
        nearest ``q_up``, else nearest ``q_above`` (the branch may change on the way).
        Raises the straight move's :class:`MotionError` if no waypoint helps."""
        try:
            self._check_joint_move(q_up, q_above, carried, note)
            return [q_above]
        except MotionError as exc:
            refusal = exc
        R = pin.exp3(0.5 * pin.log3(up.rotation.T @ above.rotation))
        z = max(up.translation[2], above.translation[2])
        xy = self._via_xy(up.translation[:2], above.translation[:2])
        for rise in _VIA_RISES:
            via = pin.SE3(up.rotation @ R, np.r_[xy, z + rise])
            for ref in (q_up, q_above):
                q_via = self.goal_configuration(via, ref, clearance=_SWEEP_CLEARANCE)
                if q_via is None:
                    continue
                try:
                    self._check_joint_move(q_up, q_via, carried, note)
                    self._check_joint_move(q_via, q_above, carried, note)
                except MotionError:
                    continue
                return [q_via, q_above]
        raise refusal

    def _via_xy(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """World xy (m) of a fallback joint move's waypoint between the tcp positions ``a``
        and ``b``: their middle, moved out from the shoulder axis to twice the shoulder
        keep-out radius if it lies nearer (the wrist cannot pass near the axis; a move
        across the table goes round it, on the side of the middle)."""
        o = self.robot.shoulder_axis[0][:2]
        mid = 0.5 * (a + b)
        d = mid - o
        if np.linalg.norm(d) < 1e-6:
            d = np.array([-(b - a)[1], (b - a)[0]])
        r = max(float(np.linalg.norm(d)), 2.0 * self.keepout.r_shoulder)
        return o + r * d / np.linalg.norm(d)

    def _check_joint_move(self, qa: np.ndarray, qb: np.ndarray, carried, note: str) -> None:
        """Refuses (:class:`MotionError`) the joint move ``qa`` -> ``qb`` unless, at its
        samples, ``carried`` keeps ``obstacle_clearance`` above the table, the box and the
        known obstacles and the arm's links keep ``_SWEEP_CLEARANCE`` from the table and the
        box (see :meth:`_high_joint_transfer`)."""
        if np.max(np.abs(qb - qa)) <= 1e-6:
            return
        traj = ruckig_joint_move(qa, qb, self.limits, self.traj.ruckig.control_rate_hz)
        poses = np.array([self.robot.fk(q).homogeneous for q in traj.q[::10]])
        gap = self.traj.path.obstacle_clearance
        if not clears(poses, carried, [*self._cell, *self._known()], gap, 0.005):
            z = poses[:, 2, 3].min()
            raise MotionError(
                f"joint move at the safe height dips to z = {z:.3f} m, too near the table, "
                f"the box or a known block{note}"
            )
        low = min(self.clearance(q) for q in traj.q[::10])
        if low < _SWEEP_CLEARANCE:
            raise MotionError(
                f"joint move at the safe height brings the arm {1e3 * low:.0f} mm from the "
                f"table or the box{note}"
            )

    def _opening(self, gripper_width: float | None) -> float:
        """How wide (m) the gripper is during a move that opens it to ``gripper_width`` on
        the way (None: as it is), at its widest: that, or as it is if wider."""
        return max(gripper_width or 0.0, self.arm.gripper_width())

    def _open_gripper(self, gripper_width: float | None) -> Carried:
        """The empty gripper as a transfer carries it (:meth:`_opening`)."""
        return Carried.gripper(self._opening(gripper_width))

    def home(self, q_home: np.ndarray, gripper_width: float | None = None):
        """Straight up to the safe height if below it, then a joint move to ``q_home`` (this
        also unwinds the wrist)."""
        T0 = self.tcp_pose()
        if T0.translation[2] < self.safe_z:
            self.line(pin.SE3(T0.rotation, np.r_[T0.translation[:2], self.safe_z]), gripper_width)
        return self.joint_move(np.asarray(q_home, dtype=float), gripper_width, " (home)")

    def joint_to(self, T: pin.SE3, gripper_width: float | None = None, note: str = ""):
        """Jerk-limited joint move to the closed-form solution of ``T`` nearest to the arm."""
        q1 = self.goal_configuration(T)
        if q1 is None:
            raise MotionError("no IK solution outside the keep-outs")
        return self.joint_move(q1, gripper_width, note)

    def joint_move(self, q1: np.ndarray, gripper_width: float | None = None, note: str = ""):
        """Jerk-limited joint move to ``q1`` (rad)."""
        q0 = self.start_q()
        if np.max(np.abs(q1 - q0)) < 1e-6:
            return None
        traj = ruckig_joint_move(q0, q1, self.limits, self.traj.ruckig.control_rate_hz)
        return self._run(traj, gripper_width, "joint", note)

    def gripper(self, width: float) -> float:
        """Move the gripper to ``width`` (m); its time counts as motion (an arm that charges
        compute before each command, :class:`~qpcastle.supervisor.clock.ClockedArm`, tells
        the gripper's own time as ``gripper_s``)."""
        self.seen = None
        t0 = self.arm.time()
        w = self.arm.move_gripper(width)
        self.motion_s += getattr(self.arm, "gripper_s", self.arm.time() - t0)
        return w
