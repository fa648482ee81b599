"""Execution: stream a :class:`~qpcastle.traj.JointTrajectory` to the arm's servos at the control
rate, step the physics, and report how well the arm tracked it.  No rendering here.

At every control tick t_k = k / control_rate_hz the executor samples the trajectory (cubic
Hermite in q from the samples' q and qd; linear in qd and qdd, so a trajectory at another rate
is resampled) and sends each joint servo

    ctrl = q_ref + (kv qd_ref + tau_ff) / kp    (the servo then applies
    tau = kp (q_ref - q) + kv (qd_ref - qd) + tau_ff, see ArmServoSettings),

with tau_ff from the controller's nominal model (arm + gripper, no payload, gravity handled by
gravity compensation): M(q_ref) qdd_ref + c(q_ref, qd_ref), by ``mj_inverse`` on a separate
model.  It holds each tick for ``steps_per_control`` physics steps.

Tracking errors compare the encoders' q at t_k with q_ref(t_k): joint error (rad, the largest
over joints) and tcp position error |p_tcp(q) - p_tcp(q_ref)| (mm, by the Pinocchio model's
forward kinematics, the same as the MuJoCo tcp site).

Protective stop (:class:`~qpcastle.sim.settings.ProtectiveStopSettings`), checked at every tick
before the command is sent.  It halts the motion where the arm is when one of
:attr:`Executor.stop_checks` says so, or when
- the tcp error passes ``tcp_err_mm`` (``contact_tcp_err_mm`` in a contact move: a push) (the
  arm is held back by something it ran into), or
- the pads are more than ``finger_push_mm`` wider than both their narrowest so far in the
  motion and the gripper's setpoint, or narrower than both their widest and the setpoint (a
  finger landed on something).  Opening, the pads follow the setpoint from below, and only
  widen; closing, they lag it by up to kv speed / kp = 3 mm, but only narrow.
The servos then go back to where the encoders read the joints ``back_s`` before and hold
there (relieving what the arm presses on), the gripper's setpoint stops,
and :attr:`ExecutionResult.stopped` says why.  The tcp error is bounded first by
sum_i |e_i| * 1.1 m (no joint axis of the UR5 is farther from the tcp), so the forward
kinematics runs only when the bound passes the limit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from ..model import dh
from ..traj.trajectory import JointTrajectory
from .world import World, build_world_spec

__all__ = ["ExecutionResult", "Executor", "sample_trajectory"]

#: An upper bound (m) of the distance of any UR5 joint axis from the tcp: a joint error e (rad)
#: moves the tcp at most |e| times this.
_LEVER_BOUND = 1.1


@dataclass(frozen=True)
class ExecutionResult:
    """Outcome of :meth:`Executor.execute`.

    duration_s: simulated time stepped (motion and settling, s); steps: physics steps.
    max_tracking_err_rad / rms_tracking_err_rad: joint error during the motion (rad; max over
        joints and ticks / RMS over joints and ticks).
    max_tcp_err_mm: largest tcp position error during the motion (mm).
    final_tracking_err_rad / final_tcp_err_mm: the same at the end (after settling).
    max_torque_ratio: largest |joint torque| / torque limit (1.0: a servo saturated).
    wall_s: wall-clock time of the execution (s), feed-forward computation included.
    stopped: why the protective stop halted the motion ("" if it ran to its end).
    """

    duration_s: float
    steps: int
    max_tracking_err_rad: float
    rms_tracking_err_rad: float
    max_tcp_err_mm: float
    final_tracking_err_rad: float
    final_tcp_err_mm: float
    max_torque_ratio: float
    wall_s: float
    stopped: str = ""

    @property
    def real_time_factor(self) -> float:
        """Simulated time per wall-clock time."""
        return self.duration_s / self.wall_s if self.wall_s > 0 else float("inf")


def sample_trajectory(
    traj: JointTrajectory, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q, qd, qdd (each (N, 6)) at times t (N,) (s from the trajectory's start; clamped to it).

    q is the cubic Hermite interpolant of the samples' (q, qd) (exact at the samples and C1);
    qd and qdd are interpolated linearly.
    """
    ts = np.asarray(traj.t, dtype=float) - traj.t[0]
    tq = np.clip(np.asarray(t, dtype=float), 0.0, ts[-1])
    if ts.size == 1:
        n = tq.size
        return (np.repeat(traj.q, n, 0), np.repeat(traj.qd, n, 0), np.repeat(traj.qdd, n, 0))
    i = np.clip(np.searchsorted(ts, tq, side="right") - 1, 0, ts.size - 2)
    h = (ts[i + 1] - ts[i])[:, None]
    s = (tq - ts[i])[:, None] / h
    s2, s3 = s * s, s * s * s
    q = (
        (2 * s3 - 3 * s2 + 1) * traj.q[i]
        + (s3 - 2 * s2 + s) * h * traj.qd[i]
        + (-2 * s3 + 3 * s2) * traj.q[i + 1]
        + (s3 - s2) * h * traj.qd[i + 1]
    )
    qd = (1 - s) * traj.qd[i] + s * traj.qd[i + 1]
    qdd = (1 - s) * traj.qdd[i] + s * traj.qdd[i + 1]
    return q, qd, qdd


class Executor:
    """Streams joint trajectories to a :class:`World` and moves its gripper.

    Args:
        world: the simulation (its data is advanced in place).
        start_tol: largest allowed |q_ref(0) - q| (rad) when a trajectory starts.
    """

    def __init__(self, world: World, start_tol: float = 0.02):
        self.world = world
        self.settings = world.settings
        self.start_tol = start_tol
        self.dt_control = 1.0 / self.settings.control_rate_hz
        self.steps_per_control = self.settings.steps_per_control
        arm = self.settings.arm
        self._kp = np.array(arm.kp, dtype=float)
        self._kv = np.array(arm.kv, dtype=float)
        self._gripper_target = world.gripper.setpoint(world.data)
        # The controller's nominal model: arm + gripper only, gravity compensated separately.
        nominal = build_world_spec(world.robot, self.settings).compile()
        nominal.opt.gravity[:] = 0.0
        nominal.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self._nominal = nominal
        self._nominal_data = mujoco.MjData(nominal)
        #: Called after every control tick (e.g. a video recorder); keep them cheap.
        self.tick_callbacks: list[Callable[[], None]] = []
        #: More protective-stop conditions (a safety system's, or a fault injector's): called
        #: at every tick of a motion with (tick, ticks of the motion), each returns why the arm
        #: stops there ("" to go on).
        self.stop_checks: list[Callable[[int, int], str]] = []
        robot = world.robot
        self._T_world_dhbase = robot.T_world_dhbase.homogeneous
        self._p_tool0_tcp = robot.T_tool0_tcp.translation.copy()

    # -- helpers ---------------------------------------------------------------------------
    def tcp_positions(self, q: np.ndarray) -> np.ndarray:
        """World tcp positions (N, 3) (m) of configurations q (N, 6), batched DH kinematics."""
        T = dh.fk_base_tool0(np.asarray(q, dtype=float))
        p = T[:, :3, :3] @ self._p_tool0_tcp + T[:, :3, 3]
        W = self._T_world_dhbase
        return p @ W[:3, :3].T + W[:3, 3]

    def feedforward(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """tau_ff (N, 6) (N·m) of the nominal model along reference samples (N, 6) each."""
        m, d = self._nominal, self._nominal_data
        fingers = self.world.gripper.qpos_adr
        d.qpos[:] = m.qpos0
        d.qpos[fingers] = self.world.data.qpos[fingers]
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        tau = np.empty_like(q)
        for k in range(q.shape[0]):
            d.qpos[:6] = q[k]
            d.qvel[:6] = qd[k]
            d.qacc[:6] = qdd[k]
            mujoco.mj_inverse(m, d)
            tau[k] = d.qfrc_inverse[:6]
        return tau

    def _controls(self, traj: JointTrajectory) -> tuple[np.ndarray, np.ndarray]:
        """Reference q at the control ticks and the servo controls (each (K, 6))."""
        n = int(np.ceil(traj.duration / self.dt_control - 1e-9)) + 1
        t = np.arange(n) * self.dt_control
        q, qd, qdd = sample_trajectory(traj, t)
        mode = self.settings.arm.feedforward
        if mode == "none":
            return q, q.copy()
        ctrl = q + (self._kv * qd) / self._kp
        if mode == "inverse_dynamics":
            ctrl += self.feedforward(q, qd, qdd) / self._kp
        return q, ctrl

    def _stop_limits(self, contact: bool) -> tuple[float, float]:
        """(finger push, tcp lag) limits (m, 0: off) of a move: a ``contact`` move's fingers
        push on purpose (not checked), and its tcp has the contact limit."""
        stop = self.settings.protective_stop
        finger = 0.0 if contact else 1e-3 * stop.finger_push_mm
        return finger, 1e-3 * (stop.contact_tcp_err_mm if contact else stop.tcp_err_mm)

    def _stop_reason(
        self,
        q_ref: np.ndarray,
        q: np.ndarray,
        width: float,
        widths: tuple[float, float],
        limits: tuple[float, float],
    ) -> str:
        """Why the protective stop halts the motion at reference ``q_ref`` and encoders ``q``
        (rad), the pads ``width`` apart, their narrowest and widest so far in it ``widths``
        (m), under ``limits`` (:meth:`_stop_limits`); "" to go on.  Opening, the pads follow
        their setpoint from below and only widen; closing (or holding), they follow it from
        above and only narrow.  Wider than both setpoint and narrowest, a finger is pushed
        open; narrower than both setpoint and widest, pushed in."""
        finger, tcp = limits
        if finger > 0:
            setpoint = self.world.gripper.setpoint(self.world.data)
            if width - max(widths[0], setpoint) > finger:
                return f"a finger pushed open: the pads at {width * 1e3:.1f} mm"
            if min(widths[1], setpoint) - width > finger:
                return f"a finger pushed in: the pads at {width * 1e3:.1f} mm"
        if tcp > 0 and float(np.abs(q_ref - q).sum()) * _LEVER_BOUND > tcp:
            p = self.tcp_positions(np.stack([q_ref, q]))
            err = float(np.linalg.norm(p[1] - p[0]))
            if err > tcp:
                return f"the tcp held back {err * 1e3:.1f} mm from its path"
        return ""

    def _back_off(self, q0: np.ndarray, q1: np.ndarray, seconds: float) -> int:
        """Servo the arm from ``q0`` to ``q1`` (rad) along a smoothstep in ``seconds``, with no
        feed-forward; returns the control ticks taken."""
        k = max(1, int(round(seconds / self.dt_control)))
        for i in range(1, k + 1):
            s = i / k
            self.world.hold_arm(q0 + (3 * s * s - 2 * s**3) * (q1 - q0))
            self._tick()
        return k

    def _tick(self) -> bool:
        """One control tick: ramp the gripper, step the physics, run the tick callbacks.
        Returns whether the gripper setpoint has arrived at its target."""
        w = self.world
        arrived = w.gripper.ramp(w.data, self._gripper_target, self.dt_control)
        mujoco.mj_step(w.model, w.data, nstep=self.steps_per_control)
        for callback in self.tick_callbacks:
            callback()
        return arrived

    # -- public ----------------------------------------------------------------------------
    def execute(
        self,
        traj: JointTrajectory,
        gripper_width: float | None = None,
        settle_s: float = 0.0,
        contact: bool = False,
    ) -> ExecutionResult:
        """Stream ``traj`` to the servos, then settle for ``settle_s`` (s) holding its last q
        (or, after a protective stop, the q ``back_s`` before it: :attr:`ExecutionResult.stopped`).

        Args:
            gripper_width: if given, the gripper moves toward this width (m) during the motion.
            contact: a move that pushes something with the fingers on purpose (a tip-over
                push): the protective stop does not check the fingers, and allows the tcp
                ``contact_tcp_err_mm``.

        Raises:
            ValueError: the trajectory starts farther than ``start_tol`` from the arm's q.
        """
        w = self.world
        d = w.data
        q_now = w.arm_qpos()
        gap = float(np.max(np.abs(traj.q[0] - q_now)))
        if gap > self.start_tol:
            raise ValueError(f"trajectory starts {gap:.4f} rad from the arm (> {self.start_tol})")
        if gripper_width is not None:
            self._gripper_target = float(gripper_width)
        wall0 = time.perf_counter()
        q_ref, ctrl = self._controls(traj)
        n = q_ref.shape[0]
        q_meas = np.empty_like(q_ref)
        tau = np.empty_like(q_ref)
        act = w.arm_actuator_ids
        dof = w.arm_dof_adr
        t0 = d.time
        limits = self._stop_limits(contact)
        width = w.gripper.width(d)  # read once a tick, after it
        widths = (width, width)  # narrowest, widest so far
        stopped = ""
        ticks = n
        for k in range(n):
            q_meas[k] = d.qpos[:6]
            stopped = self._stop_reason(q_ref[k], q_meas[k], width, widths, limits)
            for check in self.stop_checks:
                stopped = stopped or check(k, n)
            if stopped:
                tau[k] = d.qfrc_actuator[dof]
                ticks, n = k, k + 1
                q_ref, q_meas, tau = q_ref[:n], q_meas[:n], tau[:n]
                break
            d.ctrl[act] = ctrl[k]
            self._tick()
            tau[k] = d.qfrc_actuator[dof]
            width = w.gripper.width(d)
            widths = (min(widths[0], width), max(widths[1], width))
        if stopped:  # back along the path to where the encoders were back_s ago, gently
            self._gripper_target = w.gripper.setpoint(d)
            stop = self.settings.protective_stop
            back = int(round(stop.back_s / self.dt_control))
            q_hold = q_meas[max(0, n - 1 - back)].copy()
            ticks += self._back_off(q_meas[-1], q_hold, stop.release_s)
        else:
            q_hold = q_ref[-1]
        w.hold_arm(q_hold)
        steps = ticks * self.steps_per_control
        wall = time.perf_counter() - wall0
        steps_settle, wall_settle = self._settle(settle_s)
        err = q_ref - q_meas
        tcp_err = np.linalg.norm(self.tcp_positions(q_meas) - self.tcp_positions(q_ref), axis=1)
        q_end = w.arm_qpos()
        final_tcp = np.linalg.norm(
            self.tcp_positions(q_end[None]) - self.tcp_positions(q_hold[None]), axis=1
        )
        return ExecutionResult(
            duration_s=float(d.time - t0),
            steps=steps + steps_settle,
            max_tracking_err_rad=float(np.max(np.abs(err))),
            rms_tracking_err_rad=float(np.sqrt(np.mean(err * err))),
            max_tcp_err_mm=1e3 * float(np.max(tcp_err)),
            final_tracking_err_rad=float(np.max(np.abs(q_hold - q_end))),
            final_tcp_err_mm=1e3 * float(final_tcp[0]),
            max_torque_ratio=float(np.max(np.abs(tau) / w.torque_limit)),
            wall_s=wall + wall_settle,
            stopped=stopped,
        )

    def _settle(self, seconds: float) -> tuple[int, float]:
        if seconds <= 0:
            return 0, 0.0
        w = self.world
        ticks = int(round(seconds / self.dt_control))
        wall0 = time.perf_counter()
        target = float(np.clip(self._gripper_target, 0.0, w.gripper.open_width))
        if w.gripper.setpoint(w.data) == target and not self.tick_callbacks:  # step in one call
            mujoco.mj_step(w.model, w.data, nstep=ticks * self.steps_per_control)
        else:
            for _ in range(ticks):
                self._tick()
        return ticks * self.steps_per_control, time.perf_counter() - wall0

    def settle(self, seconds: float) -> float:
        """Hold the current commands for ``seconds`` of simulated time; returns the wall time."""
        return self._settle(seconds)[1]

    def move_gripper(self, width: float, timeout: float = 1.0) -> float:
        """Drive the gripper toward ``width`` (m) at its finger speed, holding the arm, until the
        reported width has stopped changing (it changed less than ``width_tol`` over
        ``settle_window_s``) with the setpoint arrived or, closing on an object, far enough
        inside it for the full grip force; or until ``timeout`` (s, simulated) has passed.
        The setpoint keeps moving toward ``width`` afterwards.

        Returns:
            The width the gripper reports (m): the object's width when closing on one.
        """
        w = self.world
        g = w.gripper
        s = self.settings.gripper
        self._gripper_target = float(width)
        window = max(1, int(round(s.settle_window_s / self.dt_control)))
        saturation = s.max_force / s.kp  # setpoint this far inside: the pads squeeze at full force
        history: list[float] = []
        for _ in range(max(1, int(round(timeout / self.dt_control)))):
            arrived = self._tick()
            width_now = g.width(w.data)
            history.append(width_now)
            if len(history) <= window or abs(width_now - history[-1 - window]) >= s.width_tol:
                continue
            if arrived or g.setpoint(w.data) < width_now - saturation:
                break
        return g.width(w.data)

    def joint_positions(self) -> np.ndarray:
        """Arm joint positions (6,) (rad) as the encoders report them."""
        return self.world.arm_qpos()

    def gripper_width(self) -> float:
        """Opening between the pads (m) as the gripper reports it."""
        return self.world.gripper.width(self.world.data)

    @property
    def gripper_target(self) -> float:
        """The width (m) the gripper is commanded toward."""
        return self._gripper_target
