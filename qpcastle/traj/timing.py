r"""Timing laws: a geometric :class:`JointPath` (or a joint-space move) in, a
:class:`JointTrajectory` sampled at the control rate out.

Units: rad, s; ``s`` is the path parameter of the JointPath (its own unit, see
:mod:`qpcastle.traj.joint_path`), ``dt = 1 / rate_hz``.  Every law returns samples at
``t_k = k dt``, ``k = 0..K``: at rest at the first end of the path at t = 0, at rest exactly at
its last end at the last sample (``q[-1]`` is the path's last sample, ``qd[-1] = 0``); the
duration is a whole number of control cycles.

Laws
----
:func:`constant_speed`
    The seed report's law, the baseline: over the path's samples
    :math:`t_i = t_{i-1} + \max_j |q_{i,j} - q_{i-1,j}| / v`.  No acceleration or jerk limit.
:func:`ruckig_path`
    Jerk-limited, time-near-optimal timing that keeps the joints on the path: it times the
    path parameter only, :math:`q(t) = q(s(t))`, and verifies every limit on its samples.
:func:`ruckig_joint_move`
    A time-synchronised six-DoF ruckig state-to-state move (rest to rest) for joint-space moves.

Every law checks the position limits itself (:func:`check_position_limits`): ruckig's
community edition ignores them.  ruckig's intermediate waypoints are never used (the community
edition sends them to a remote service).

Cartesian poses: when the path has ``T_world_tcp`` samples, the trajectory's ``T_world_tcp[k]``
is the stored pose of the path sample nearest in ``s`` (nearest in time for
:func:`constant_speed`) to the trajectory sample: no forward kinematics, no interpolation of
rotations, so within half a path step (``config/traj.yaml`` ``path.step_pos``) of the pose the
joints reach.  Joint-space moves have none.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import ruckig

from .joint_path import JointPath
from .limits import KinematicLimits
from .settings import RuckigSettings
from .trajectory import JointTrajectory

__all__ = [
    "SpeedZone",
    "constant_speed",
    "ruckig_path",
    "ruckig_joint_move",
    "check_position_limits",
    "limit_ratios",
]

#: |dq/ds| below this counts as this (no division by zero where a joint does not move).
_D1_FLOOR = 1e-6
#: How far (rad) a position may leave its range before check_position_limits complains.
_POS_TOL = 1e-9
#: The largest ratio (value / limit) the verification accepts: 1 less rounding.
_RATIO_MAX = 1.0 - 1e-9
#: Stretch iterations of the verification before it gives up.
_MAX_STRETCHES = 60
#: A candidate timing longer than this many samples is dropped (a degenerate profile).
_MAX_SAMPLES = 2_000_000


@dataclass(frozen=True)
class SpeedZone:
    """A stretch ``[s0, s1]`` of a path (in its parameter s) taken at a path speed of at
    most ``max_speed`` (units of s per second: m/s along a Cartesian path without rotation),
    e.g. the last centimetres of a descent onto a block, within a move that keeps its speed
    up to there."""

    s0: float
    s1: float
    max_speed: float

    def __post_init__(self):
        if not (math.isfinite(self.s0) and math.isfinite(self.s1) and self.s0 <= self.s1):
            raise ValueError(f"SpeedZone: need finite s0 <= s1, got {self.s0}, {self.s1}")
        if not (math.isfinite(self.max_speed) and self.max_speed > 0.0):
            raise ValueError(f"SpeedZone: max_speed must be finite and > 0, got {self.max_speed}")

    @classmethod
    def last(cls, path: JointPath, length: float, max_speed: float) -> SpeedZone:
        """The zone over the last ``length`` of ``path``'s parameter (all of it if the path
        is shorter): along a line without rotation, its last ``length`` metres."""
        return cls(max(0.0, path.length - length), path.length, max_speed)


def _zone_cap(zones, s: np.ndarray) -> np.ndarray:
    """The path-speed cap at each s: the smallest of the zones that hold it, else inf."""
    cap = np.full(np.shape(s), np.inf)
    for z in zones:
        inside = (s >= z.s0 - 1e-12) & (s <= z.s1 + 1e-12)
        cap[inside] = np.minimum(cap[inside], z.max_speed)
    return cap


# ----------------------------------------------------------------------------------------
# validation and common pieces
def _check_rate(rate_hz: float) -> float:
    rate = float(rate_hz)
    if not (math.isfinite(rate) and rate > 0.0):
        raise ValueError(f"rate_hz: must be finite and > 0, got {rate_hz}")
    return rate


def _check_path(path: JointPath) -> JointPath:
    if not isinstance(path, JointPath):
        raise TypeError(f"path: expected a JointPath, got {type(path).__name__}")
    if np.max(np.abs(np.diff(path.q, axis=0))) <= 1e-12:
        raise ValueError("path: zero-length path (the joints do not move)")
    return path


def _check_limits(limits: KinematicLimits) -> KinematicLimits:
    if not isinstance(limits, KinematicLimits):
        raise TypeError(f"limits: expected KinematicLimits, got {type(limits).__name__}")
    return limits


def _limits_meta(limits: KinematicLimits) -> dict:
    return {
        "velocity": limits.velocity.tolist(),
        "acceleration": limits.acceleration.tolist(),
        "jerk": limits.jerk.tolist(),
        "lower": limits.lower.tolist(),
        "upper": limits.upper.tolist(),
    }


def _nearest(grid: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Index of the entry of the increasing ``grid`` nearest to each x."""
    i = np.clip(np.searchsorted(grid, x), 1, grid.size - 1)
    return i - ((x - grid[i - 1]) < (grid[i] - x))


def _poses_at(path: JointPath, s: np.ndarray) -> np.ndarray | None:
    """The path's stored pose nearest in s to each s (K, 4, 4), or None without poses."""
    if path.T_world_tcp is None:
        return None
    return np.asarray(path.T_world_tcp)[_nearest(path.s, s)]


def limit_ratios(traj: JointTrajectory, limits: KinematicLimits) -> dict[str, float]:
    """Peak |value| / limit over the samples and the joints: velocity, acceleration, and jerk
    as forward differences of ``qdd`` (the largest finite-difference jerk of the samples;
    ``np.gradient`` averages two of them, and linear interpolation of qdd onto a finer grid
    reproduces them, so neither reads more)."""
    rv, ra, rj = _sample_ratios(traj, limits)
    return {
        "velocity": float(rv.max()),
        "acceleration": float(ra.max()),
        "jerk": float(rj.max()) if rj.size else 0.0,
    }


def _sample_ratios(traj: JointTrajectory, limits: KinematicLimits):
    """|value| / limit of the worst joint: velocity and acceleration per sample (K + 1,), the
    forward-difference jerk of qdd per interval (K,)."""
    rv = np.max(np.abs(traj.qd) / limits.velocity, axis=1)
    ra = np.max(np.abs(traj.qdd) / limits.acceleration, axis=1)
    jerk = np.diff(traj.qdd, axis=0) / np.diff(traj.t)[:, None]
    return rv, ra, np.max(np.abs(jerk) / limits.jerk, axis=1)


def check_position_limits(traj: JointTrajectory, limits: KinematicLimits) -> None:
    """Raise ValueError, naming the joint, the time and the value, at the first sample whose
    position leaves ``[limits.lower, limits.upper]`` (by more than 1e-9 rad)."""
    _check_limits(limits)
    below = traj.q < limits.lower - _POS_TOL
    above = traj.q > limits.upper + _POS_TOL
    bad = below | above
    if not bad.any():
        return
    k, j = np.argwhere(bad)[0]
    side, bound = ("below", limits.lower[j]) if below[k, j] else ("above", limits.upper[j])
    raise ValueError(
        f"position limit: joint {j + 1} at t = {traj.t[k]:.4f} s is {traj.q[k, j]:.6f} rad, "
        f"{side} its limit {bound:.6f} rad"
    )


# ----------------------------------------------------------------------------------------
# constant speed (the seed report's law)
def constant_speed(
    path: JointPath, v: float, rate_hz: float = 500.0, limits: KinematicLimits | None = None
) -> JointTrajectory:
    r"""The seed report's law: over the path's samples q_i,

    .. math:: t_0 = 0, \qquad t_i = t_{i-1} + \max_j |q_{i,j} - q_{i-1,j}| / v,

    so the fastest joint moves at ``v`` (rad/s) between every two samples.  The times are then
    stretched by less than one cycle so that the duration is a whole number of cycles, and the
    trajectory is resampled at ``rate_hz``: q by linear interpolation in time, qd and qdd by
    finite differences (``np.gradient``), with qd = 0 at both ends (at rest).  It has no
    acceleration or jerk limit: its velocity jumps at the ends.

    Args:
        path: the joint path (its samples ``path.q`` are what the law times).
        v: speed of the fastest joint (rad/s), e.g. 2.0 transfers, 0.5 approach, 0.3 landing.
        rate_hz: control rate (Hz).
        limits: when given, the position limits are checked (ValueError on violation).

    Raises:
        ValueError: v or rate_hz not finite and > 0, a zero-length path, position limits.
    """
    t_start = time.perf_counter()
    rate = _check_rate(rate_hz)
    path = _check_path(path)
    v = float(v)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"v: must be finite and > 0 (rad/s), got {v}")
    step = np.max(np.abs(np.diff(path.q, axis=0)), axis=1) / v
    t_path = np.concatenate([[0.0], np.cumsum(step)])
    dt = 1.0 / rate
    K = max(1, math.ceil(t_path[-1] / dt - 1e-9))
    t_path *= K * dt / t_path[-1]
    t = np.arange(K + 1) * dt
    q = np.stack([np.interp(t, t_path, path.q[:, j]) for j in range(6)], axis=1)
    q[-1] = path.q[-1]
    qd = np.gradient(q, t, axis=0)
    qd[0] = qd[-1] = 0.0
    qdd = np.gradient(qd, t, axis=0)
    T = None if path.T_world_tcp is None else np.asarray(path.T_world_tcp)[_nearest(t_path, t)]
    meta = {
        "law": "constant_speed",
        "v_rad_s": v,
        "rate_hz": rate,
        "path_kind": path.kind,
        "duration_s": float(t[-1]),
        "compute_s": time.perf_counter() - t_start,
    }
    traj = JointTrajectory(t, q, qd, qdd, T, meta)
    if limits is not None:
        check_position_limits(traj, limits)
    return traj


# ----------------------------------------------------------------------------------------
# timing of a joint path: s(t)
def _topp_profile(path: JointPath, limits: KinematicLimits, n: int, zones=()):
    r"""Time-optimal path parameterisation under the velocity and acceleration limits only
    (TOPP by reachability analysis, as TOPP-RA), rest to rest.  On a grid s_0..s_n with
    x = ṡ² and a constant u = s̈ on each interval (:math:`x_{i+1} = x_i + 2 u_i \Delta s`),
    the constraints at s_i,

    .. math:: |q'_j| \sqrt{x} \le v_j, \qquad -a_j \le q'_j u + q''_j x \le a_j,

    confine u to the intersection of the intervals
    :math:`[-(q''_j/q'_j)\, x - a_j/|q'_j|,\; -(q''_j/q'_j)\, x + a_j/|q'_j|]`: lines in x.
    The backward pass gives the largest controllable x_i: every pair of a lower and an upper
    line, with :math:`0 \le x_i + 2 u \Delta s \le K_{i+1}`, bounds x from above.  The forward
    pass then takes the largest u at each step.  In a :class:`SpeedZone` ṡ is also capped
    by the zone's speed.  Returns (s grid, ṡ on it).
    """
    s = np.linspace(0.0, path.length, n + 1)
    ds = s[1] - s[0]
    d1, d2 = path(s, 1), path(s, 2)
    d1 = np.where(np.abs(d1) < _D1_FLOOR, np.where(d1 < 0.0, -_D1_FLOOR, _D1_FLOOR), d1)
    slope = -d2 / d1
    half = limits.acceleration / np.abs(d1)
    xv = np.minimum(((limits.velocity / np.abs(d1)) ** 2).min(axis=1), _zone_cap(zones, s) ** 2)
    k2 = 1.0 / (2.0 * ds)
    # lower lines (slope, intercept): the joints' (slope, -half) and -x / (2 ds); upper lines:
    # (slope, +half) and (K_{i+1} - x) / (2 ds), the last intercept set in the backward pass
    sl = np.concatenate([slope, np.full((n + 1, 1), -k2)], axis=1)
    lo = np.concatenate([-half, np.zeros((n + 1, 1))], axis=1)
    up = np.concatenate([half, np.zeros((n + 1, 1))], axis=1)
    den = sl[:, :, None] - sl[:, None, :]
    pos = den > 0.0
    inv = np.where(pos, 1.0 / np.where(pos, den, 1.0), 0.0)
    K = np.zeros(n + 1)
    for i in range(n - 1, -1, -1):
        up[i, -1] = K[i + 1] * k2
        bound = np.where(pos[i], (up[i][None, :] - lo[i][:, None]) * inv[i], np.inf).min()
        K[i] = max(0.0, min(xv[i], float(bound)))
    x = np.zeros(n + 1)
    for i in range(n):
        u = min(float((slope[i] * x[i] + half[i]).min()), (K[i + 1] - x[i]) * k2)
        x[i + 1] = min(max(0.0, x[i] + 2.0 * ds * u), K[i + 1])
    x[-1] = 0.0
    return s, np.sqrt(x)


def _smoothed(path: JointPath, sg: np.ndarray, sdg: np.ndarray, w: float, dt: float):
    r"""The profile ṡ(s) on the grid sg, in time, made jerk-limited by a moving average over
    w seconds,

    .. math::
        \dot s_w(t) = \frac1w \int_{t-w}^{t} \dot s(\tau)\, d\tau, \quad
        \ddot s_w(t) = \frac{\dot s(t) - \dot s(t-w)}{w}, \quad
        \dddot s_w(t) = \frac{\ddot s_w(t) - \ddot s_w(t-w)}{w} :

    s̈ stays within the range of the original s̈ and the jerk within that range over w; the
    duration grows by w; ṡ_w >= 0, so the joints stay on the path.  Samples (t, s, ṡ, s̈) at
    the control period, from rest to rest at the end (s rescaled by the last 1e-3 or so that
    the discrete integral misses), or None if degenerate."""
    mid = 0.5 * (sdg[1:] + sdg[:-1])
    if not np.all(mid > 0.0):
        return None
    tg = np.concatenate([[0.0], np.cumsum(np.diff(sg) / mid)])
    if not (math.isfinite(tg[-1]) and tg[-1] / dt < _MAX_SAMPLES):
        return None
    t = np.arange(0.0, tg[-1] + dt, dt)
    k = max(1, int(round(w / dt)))
    sd = np.convolve(np.interp(t, tg, sdg), np.full(k, 1.0 / k))
    sd[0] = sd[-1] = 0.0
    return _from_speed(path.length, sd, dt)


def _from_speed(length: float, sd: np.ndarray, dt: float):
    """Samples (t, s, ṡ, s̈) from the path speed ṡ at t = k dt (at rest at both ends): s its
    trapezoidal integral, scaled (with ṡ) to end at ``length``; s̈ its central differences,
    zero at the ends."""
    s = np.concatenate([[0.0], np.cumsum(0.5 * (sd[1:] + sd[:-1]) * dt)])
    f = length / s[-1]
    s *= f
    sd = sd * f
    sdd = np.gradient(sd, dt)
    sdd[0] = sdd[-1] = 0.0
    return np.arange(s.size) * dt, s, sd, sdd


def _uniform_profile(
    path: JointPath,
    limits: KinematicLimits,
    n: int,
    dt: float,
    quantile: float = 0.0,
    zones=(),
):
    r"""One ruckig profile of s (offline: ``Ruckig(1, dt)``, ``calculate`` into a
    ``Trajectory`` with ``DurationDiscretization.Discrete``, ``at_time``) with constant
    s-limits: of the path's pointwise s-limits :math:`\min_j v_j/|q'_j(s)|`,
    :math:`\min_j a_j/|q'_j(s)|`, :math:`\min_j J_j/|q'_j(s)|` (on a grid of n intervals),
    their ``quantile`` along the path.  Quantile 0 (the smallest) keeps every limit but the
    curvature terms q'' ṡ², 3 q'' ṡ s̈ + q''' ṡ³, left to the verification, and is exact for
    a straight joint path; above 0 the verification's local warps slow the profile where it
    exceeds them.  A :class:`SpeedZone` caps the pointwise velocity limit in it.  Samples
    (t, s, ṡ, s̈)."""
    sg = np.linspace(0.0, path.length, n + 1)
    inv = 1.0 / np.maximum(np.abs(path(sg, 1)), _D1_FLOOR)
    otg, inp, tr = ruckig.Ruckig(1, dt), ruckig.InputParameter(1), ruckig.Trajectory(1)
    inp.current_position, inp.target_position = [0.0], [path.length]

    def at(lim: np.ndarray, cap: np.ndarray | float = np.inf) -> float:
        return float(np.quantile(np.minimum((lim * inv).min(axis=1), cap), quantile))

    inp.max_velocity = [at(limits.velocity, _zone_cap(zones, sg))]
    inp.max_acceleration = [at(limits.acceleration)]
    inp.max_jerk = [at(limits.jerk)]
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    if otg.calculate(inp, tr) != ruckig.Result.Working:
        raise RuntimeError("ruckig_path: ruckig found no profile with constant s-limits")
    K = max(1, int(round(tr.duration / dt)))
    t = np.arange(K + 1) * dt
    S = np.array([tr.at_time(min(tk, tr.duration)) for tk in t])[:, :, 0]
    S[-1] = (path.length, 0.0, 0.0)
    return t, S[:, 0], S[:, 1], S[:, 2]


def _hermite_resample(t, s, v, a, c, dt):
    """s(τ), ṡ, s̈ at τ = k dt / c (k = 0..K, the last one the end) from the quintic Hermite
    interpolant of the samples (t, s, ṡ, s̈); returns (k dt, s, ṡ / c, s̈ / c²): the same
    motion along the path, c times slower."""
    K = max(1, math.ceil(t[-1] * c / dt - 1e-9))
    tau = np.minimum(np.arange(K + 1) * dt / c, t[-1])
    i = np.clip(np.searchsorted(t, tau, side="right") - 1, 0, t.size - 2)
    h = t[i + 1] - t[i]
    x = tau - t[i]
    p0, p1, v0, v1, a0, a1 = s[i], s[i + 1], v[i], v[i + 1], a[i], a[i + 1]
    c3 = (20 * (p1 - p0) - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h**2) / (2 * h**3)
    c4 = (30 * (p0 - p1) + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h**2) / (2 * h**4)
    c5 = (12 * (p1 - p0) - 6 * (v1 + v0) * h - (a0 - a1) * h**2) / (2 * h**5)
    sn = p0 + v0 * x + 0.5 * a0 * x**2 + c3 * x**3 + c4 * x**4 + c5 * x**5
    vn = v0 + a0 * x + 3 * c3 * x**2 + 4 * c4 * x**3 + 5 * c5 * x**4
    an = a0 + 6 * c3 * x + 12 * c4 * x**2 + 20 * c5 * x**3
    sn = np.maximum.accumulate(np.clip(sn, 0.0, s[-1]))
    sn[-1], vn[-1], an[-1] = s[-1], 0.0, 0.0
    return np.arange(K + 1) * dt, sn, np.maximum(vn, 0.0) / c, an / c**2


def _box(x: np.ndarray, k: int) -> np.ndarray:
    """Centred moving average of ``x`` over ``k`` samples (ends held at their values)."""
    if k <= 1:
        return x
    pad = np.concatenate([np.full(k, x[0]), x, np.full(k, x[-1])])
    return np.convolve(pad, np.full(k, 1.0 / k), mode="same")[k:-k]


def _sample_need(
    traj: JointTrajectory,
    limits: KinematicLimits,
    sd: np.ndarray | None = None,
    cap: np.ndarray | None = None,
) -> np.ndarray:
    r"""Per sample, the slow-down :math:`\max(r_v, \sqrt{r_a}, \sqrt[3]{r_j})` that brings it
    within the limits (r: the ratio |value| / limit of the worst joint; the forward-difference
    jerk of an interval counts at both its samples); with the path speed ``sd`` and its
    ``cap`` per sample (:class:`SpeedZone`), r_v counts ṡ / cap too."""
    rv, ra, j = _sample_ratios(traj, limits)
    if sd is not None and cap is not None:
        rv = np.maximum(rv, np.abs(sd) / cap)
    rj = np.zeros_like(rv)
    rj[:-1] = j
    rj[1:] = np.maximum(rj[1:], j)
    return np.maximum(np.maximum(rv, np.sqrt(ra)), np.cbrt(rj))


def _warped(t, v, need: np.ndarray, dt: float, width_s: float):
    r"""Local time warping: the same motion along the path, slowed by c(t) >= 1 only where
    ``need`` (per sample, :func:`_sample_need`) exceeds 1.  c is the need (a hair over it),
    spread by a running maximum over ``width_s`` and smoothed by two moving averages over
    that width (so that ċ, which adds :math:`-\dot s\,\dot c / c^3` to s̈, stays small and
    continuous); the new time is :math:`T(t) = \int_0^t c`, the duration rounded up to whole
    cycles by scaling c.  With :math:`t(T)` its inverse, the new path speed at
    :math:`T_k = k\,dt` is :math:`\dot s_n = \dot s(t) / c(t)`, and s and s̈ follow from it as
    in :func:`_smoothed` (integral rescaled to the path's length, finite differences), so the
    samples stay consistent to the jerk the verification measures.  Velocity falls by c,
    acceleration by about c² and jerk by about c³ where c is flat."""
    k = max(1, int(round(width_s / dt)))
    c = np.maximum(need * (1.0 + 2e-3), 1.0)
    c = np.lib.stride_tricks.sliding_window_view(np.pad(c, k, mode="edge"), 2 * k + 1).max(1)
    c = _box(_box(c, k), k)
    T = np.concatenate([[0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * np.diff(t))])
    K = max(1, math.ceil(T[-1] / dt - 1e-9))
    f = K * dt / T[-1]
    tau = np.interp(np.arange(K + 1) * dt, T * f, t)
    sd = np.interp(tau, t, v) / (np.interp(tau, t, c) * f)
    sd[0] = sd[-1] = 0.0
    return sd


def _joint_samples(path: JointPath, t, s, v, a) -> JointTrajectory:
    """q = q(s), q̇ = q' ṡ, q̈ = q' s̈ + q'' ṡ² at the samples."""
    d1, d2 = path(s, 1), path(s, 2)
    q = path(s)
    q[0], q[-1] = path.q[0], path.q[-1]
    return JointTrajectory(t, q, d1 * v[:, None], d1 * a[:, None] + d2 * (v * v)[:, None])


def _verified(
    path: JointPath,
    limits: KinematicLimits,
    samples,
    dt: float,
    warps: int = 0,
    warp_width_s: float = 0.05,
    zones: Sequence[SpeedZone] = (),
):
    """The joint samples of (t, s, ṡ, s̈) brought within every limit (and the path speed
    within the ``zones``' caps): first up to ``warps`` local time warps (:func:`_warped`:
    slowed only where a limit is exceeded), then, if one still is, stretched in time as a
    whole (t -> c t, resampled by quintic Hermite interpolation) until none is:
    (trajectory, s at its samples, duration over the candidate's, ratios)."""
    t0_end = samples[0][-1]
    t, s, v, a = samples

    def need_of(t, s, v, a):
        traj = _joint_samples(path, t, s, v, a)
        return traj, _sample_need(traj, limits, v, _zone_cap(zones, s))

    for _ in range(warps):
        traj, need = need_of(t, s, v, a)
        if need.max() <= _RATIO_MAX:
            return traj, s, t[-1] / t0_end, limit_ratios(traj, limits)
        t, s, v, a = _from_speed(path.length, _warped(t, v, need, dt, warp_width_s), dt)
    c = 1.0
    tk, sk, vk, ak = t, s, v, a
    for _ in range(_MAX_STRETCHES):
        traj, need = need_of(tk, sk, vk, ak)
        if need.max() <= _RATIO_MAX:
            return traj, sk, tk[-1] / t0_end, limit_ratios(traj, limits)
        c *= max(float(need.max()) / _RATIO_MAX, 1.0 + 1e-4)
        if t[-1] * c / dt > _MAX_SAMPLES:
            break
        tk, sk, vk, ak = _hermite_resample(t, s, v, a, c, dt)
    raise RuntimeError(
        f"ruckig_path: limits not met after stretching time by {c:.3f} "
        f"({limit_ratios(traj, limits)})"
    )


def ruckig_path(
    path: JointPath,
    limits: KinematicLimits,
    rate_hz: float = 500.0,
    settings: RuckigSettings | None = None,
    zones: Sequence[SpeedZone] = (),
) -> JointTrajectory:
    r"""Jerk-limited, time-near-optimal timing of a joint path that keeps the joints on it.

    It times the path parameter only; the joints follow the path exactly:

    .. math::
        q = q(s), \quad \dot q = q' \dot s, \quad \ddot q = q' \ddot s + q'' \dot s^2,
        \quad \dddot q = q' \dddot s + 3 q'' \dot s \ddot s + q''' \dot s^3 .

    Candidates for s(t) (``settings.method``: "best" computes all and keeps the shortest);
    widths are in units of the acceleration ramp time :math:`\tau = \max_j a_j / J_j`:

    * ``topp_smoothed``: the time-optimal parameterisation under the velocity and
      acceleration limits (:func:`_topp_profile`, TOPP-RA's reachability analysis, with the
      acceleration limits scaled by each of ``settings.topp_acceleration_scales``), made
      jerk-limited by a moving average of ṡ(t) over w τ (:func:`_smoothed`) for each w of
      ``settings.smoothing_widths``;
    * ``uniform``: ruckig profiles of s with constant s-limits, the path's pointwise
      v_j/|q'_j|, a_j/|q'_j|, J_j/|q'_j| at each of ``settings.uniform_quantiles`` along it
      (:func:`_uniform_profile`; quantile 0 is the jerk-limited optimum on a straight joint
      path, and best on short moves).

    Each candidate is verified on its samples (per sample: velocity, acceleration and the
    forward-difference jerk of qdd against the limits, :func:`_sample_need`).  Where it
    exceeds a limit it is slowed there, by local time warps (:func:`_warped`, up to
    ``settings.warps``, each reaching ``settings.warp_width`` τ around the excess); if a
    limit is still exceeded, it is stretched as a whole: t -> c t with
    :math:`c = \max(1, r_v, \sqrt{r_a}, \sqrt[3]{r_j})` (velocity scales by 1/c,
    acceleration by 1/c², jerk by 1/c³), until none is.  So every kept trajectory meets
    every limit on its samples.

    ``zones`` (:class:`SpeedZone`): stretches of the path whose path speed is capped (the
    joint limits hold as everywhere), e.g. the end of a descent onto a block within a transfer
    that keeps its speed until there; the profiles respect them and the verification checks
    them.

    ``meta``: the law, the method kept, the duration of every candidate, the limits, the
    ratios, the stretch factor (duration over the candidate's before warps and stretches),
    the zones, the compute time and ``s``, the path parameter at every sample
    (``path(np.array(meta["s"]))`` is ``q``).

    Args:
        path: the geometric joint path.
        limits: the joint limits; position limits are checked on the result.
        rate_hz: control rate (Hz) of the samples.
        settings: method, grid, smoothing widths, warps (``config/traj.yaml`` ``ruckig``);
            defaults if None.
        zones: slower stretches of the path (default none).

    Raises:
        ValueError: rate_hz not > 0, a zero-length path, a position limit violated.
        RuntimeError: no candidate met the limits (ruckig failed, or stretching did not
            converge).
    """
    t_start = time.perf_counter()
    rate = _check_rate(rate_hz)
    path = _check_path(path)
    limits = _check_limits(limits)
    st = settings if settings is not None else RuckigSettings()
    zones = tuple(zones)
    for z in zones:
        if not isinstance(z, SpeedZone):
            raise TypeError(f"zones: expected SpeedZone entries, got {type(z).__name__}")
    dt = 1.0 / rate
    tau = float(np.max(limits.acceleration / limits.jerk))
    n = int(np.clip(st.grid_per_sample * (path.s.size - 1), st.grid_min, st.grid_max))
    found: dict[str, tuple] = {}
    failures: list[str] = []

    def keep(name: str, make) -> None:
        try:
            samples = make()
            if samples is not None:
                found[name] = _verified(
                    path, limits, samples, dt, st.warps, st.warp_width * tau, zones
                )
        except RuntimeError as exc:
            failures.append(f"{name}: {exc}")

    if st.method in ("best", "topp_smoothed"):
        for scale in st.topp_acceleration_scales:
            sg, sdg = _topp_profile(path, limits.scaled(acceleration=scale), n, zones)
            for w in st.smoothing_widths:
                name = f"topp_smoothed(a*{scale:g}, w={w:g} tau)"
                keep(name, lambda w=w, sg=sg, sdg=sdg: _smoothed(path, sg, sdg, w * tau, dt))
    if st.method in ("best", "uniform"):
        for qt in st.uniform_quantiles:
            name = "uniform" if qt == 0.0 else f"uniform(q={qt:g})"
            keep(name, lambda qt=qt: _uniform_profile(path, limits, n, dt, qt, zones))
    if not found:
        raise RuntimeError("ruckig_path: no timing met the limits: " + "; ".join(failures))
    best = min(found, key=lambda k: found[k][0].t[-1])
    traj, sk, c, r = found[best]
    meta = {
        "law": "ruckig_path",
        "method": best,
        "candidates_s": {k: float(v[0].t[-1]) for k, v in found.items()},
        "rate_hz": rate,
        "path_kind": path.kind,
        "duration_s": float(traj.t[-1]),
        "stretch": c,
        "ratios": r,
        "limits": _limits_meta(limits),
        "zones": [(z.s0, z.s1, z.max_speed) for z in zones],
        "compute_s": time.perf_counter() - t_start,
        "s": sk.tolist(),
    }
    traj = JointTrajectory(traj.t, traj.q, traj.qd, traj.qdd, _poses_at(path, sk), meta)
    check_position_limits(traj, limits)
    return traj


# ----------------------------------------------------------------------------------------
# joint-space moves
def ruckig_joint_move(
    q0: np.ndarray, q1: np.ndarray, limits: KinematicLimits, rate_hz: float = 500.0
) -> JointTrajectory:
    r"""Time-synchronised, jerk-limited rest-to-rest joint move q0 -> q1 (six-DoF ruckig).

    ruckig's offline API (``Ruckig(6, dt)``, ``calculate`` into a ``Trajectory``) with
    ``Synchronization.Time`` (every joint's profile is stretched to the slowest joint's
    duration, so all joints start and end together) and ``DurationDiscretization.Discrete``
    (the duration is a whole number of cycles), then sampled with ``at_time`` at ``k dt``.
    Every joint obeys :math:`|\dot q_j| \le v_j`, :math:`|\ddot q_j| \le a_j`,
    :math:`|\dddot q_j| \le J_j`; the joint path is not a straight line in general (Time, not
    Phase synchronisation).

    Raises:
        ValueError: bad shapes, NaN, q0 == q1, rate_hz not > 0, q0, q1 or a sample outside
            the position limits.
        RuntimeError: ruckig finds no trajectory.
    """
    t_start = time.perf_counter()
    rate = _check_rate(rate_hz)
    limits = _check_limits(limits)
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    if q0.shape != (6,) or q1.shape != (6,):
        raise ValueError(f"q0, q1: expected shape (6,), got {q0.shape} and {q1.shape}")
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(q1))):
        raise ValueError("q0, q1: contain NaN or infinite entries")
    if np.max(np.abs(q1 - q0)) <= 1e-12:
        raise ValueError("joint move: zero-length move (q0 == q1)")
    for name, q in (("q0", q0), ("q1", q1)):
        bad = (q < limits.lower - _POS_TOL) | (q > limits.upper + _POS_TOL)
        if bad.any():
            j = int(np.argmax(bad))
            raise ValueError(
                f"{name}: joint {j + 1} = {q[j]:.6f} rad outside its limits "
                f"[{limits.lower[j]:.6f}, {limits.upper[j]:.6f}]"
            )
    dt = 1.0 / rate
    otg = ruckig.Ruckig(6, dt)
    inp = ruckig.InputParameter(6)
    inp.current_position = q0.tolist()
    inp.current_velocity = [0.0] * 6
    inp.current_acceleration = [0.0] * 6
    inp.target_position = q1.tolist()
    inp.target_velocity = [0.0] * 6
    inp.target_acceleration = [0.0] * 6
    # A hair below the limits: ruckig's profiles touch them up to rounding.
    inp.max_velocity = (limits.velocity * (1.0 - 1e-9)).tolist()
    inp.max_acceleration = (limits.acceleration * (1.0 - 1e-9)).tolist()
    inp.max_jerk = (limits.jerk * (1.0 - 1e-9)).tolist()
    inp.synchronization = ruckig.Synchronization.Time
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    traj_r = ruckig.Trajectory(6)
    try:
        res = otg.calculate(inp, traj_r)
    except ruckig.RuckigError as exc:
        raise RuntimeError(f"ruckig_joint_move: ruckig rejected the input: {exc}") from exc
    if res != ruckig.Result.Working:
        raise RuntimeError(f"ruckig_joint_move: ruckig failed ({res})")
    K = max(1, int(round(traj_r.duration / dt)))
    t = np.arange(K + 1) * dt
    q = np.empty((K + 1, 6))
    qd = np.empty((K + 1, 6))
    qdd = np.empty((K + 1, 6))
    for k, tk in enumerate(t):
        p, v, a = traj_r.at_time(min(tk, traj_r.duration))
        q[k], qd[k], qdd[k] = p, v, a
    q[-1], qd[-1], qdd[-1] = q1, 0.0, 0.0
    meta = {
        "law": "ruckig_joint_move",
        "rate_hz": rate,
        "synchronization": "time",
        "duration_s": float(t[-1]),
        "ruckig_duration_s": float(traj_r.duration),
        "limits": _limits_meta(limits),
    }
    traj = JointTrajectory(t, q, qd, qdd, None, meta)
    meta["ratios"] = limit_ratios(traj, limits)
    meta["compute_s"] = time.perf_counter() - t_start
    check_position_limits(traj, limits)
    return traj
