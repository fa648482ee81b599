r"""Cartesian paths of the tcp in operational space: lines, Bézier curves and their concatenation.

Every path is a curve of tcp poses ``T_world_tcp(u)`` (world frame, metres, radians), with
``u`` in [0, 1] the *normalised arc length*: position along the curve by its arc length, and the
orientation slerped on the shortest arc between the end rotations R0 and R1 as the same
fraction,

.. math::

    p(u) = c(\ell^{-1}(u L)), \qquad R(u) = R_0 \exp\big(u \log(R_0^T R_1)\big),

with c the geometric curve, ℓ its arc length function, L the total length (m), and
log/exp :func:`pin.log3` / :func:`pin.exp3` on SO(3), so that every pose is a proper rotation.
(A path that does not move, a pure re-orientation, takes u as the fraction of the angle.)

Sampling (:meth:`CartesianPath.sample`) uses the combined metric
:math:`ds^2 = dp^2 + (w\, d\theta)^2` (w = ``angle_weight``, m/rad): position and angle both
advance linearly in u, so a piece of length L and rotation angle θ has the combined length
:math:`S = \sqrt{L^2 + (w\theta)^2}` and ``s = u S``.  Samples are equally spaced in u with
as many intervals as needed for neither ``step_pos`` (m, along the arc) nor ``step_ang`` (rad)
to be exceeded; the first and last poses are exactly the path's ends.

Primitives: :class:`LinePath` (approach, landing, short moves, re-orientation in place),
:class:`BezierPath` (long moves), :class:`CompositePath` (concatenation, poses continuous at
the joints).  The task's paths built from them (polyline, approach, retreat, and the
transfer whose control points keep the wrist centre around the shoulder keep-out) are in
:mod:`qpcastle.traj.task_paths`.  Joint-space moves are
:meth:`qpcastle.traj.JointPath.joint_move`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from math import comb

import numpy as np
import pinocchio as pin

from ..ik.base import as_target

__all__ = [
    "CartesianPath",
    "LinePath",
    "BezierPath",
    "CompositePath",
    "grasp_pose",
    "as_pose",
    "slerp",
    "MAX_SAMPLES",
]

#: Below this a path's length (m) and angle (rad) count as zero.
_ZERO = 1e-9
#: Largest number of samples one path may produce (a guard against absurdly small steps).
MAX_SAMPLES = 1_000_000
#: Segments and Gauss-Legendre nodes of a Bézier curve's arc-length table.
_TABLE_SEGMENTS = 256
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_GL_X = 0.5 * (_GL_X + 1.0)  # nodes and weights on [0, 1]
_GL_W = 0.5 * _GL_W
#: Continuity of poses at the joints of a CompositePath: m and rad.
_JOINT_TOL = 1e-9


# -- poses and rotations --------------------------------------------------------------------
def grasp_pose(x: float, y: float, z: float, yaw: float) -> pin.SE3:
    """A vertical table-top grasp ``T_world_tcp``: tcp at (x, y, z) (m, world), tcp z axis
    pointing down (world -z), closing axis (tcp x) at angle ``yaw`` (rad) from world x.

    R = diag(1, -1, -1) Rz(-yaw), so that R e_x = (cos yaw, sin yaw, 0).
    """
    vals = np.array([x, y, z, yaw], dtype=float)
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"grasp_pose: x, y, z, yaw must be finite, got {vals}")
    R = np.diag([1.0, -1.0, -1.0]) @ pin.rpy.rpyToMatrix(0.0, 0.0, -float(yaw))
    return pin.SE3(R, vals[:3].copy())


def slerp(R0: np.ndarray, R1: np.ndarray, u: float | np.ndarray) -> np.ndarray:
    """Rotations on the shortest arc from R0 to R1: R0 exp(u log(R0^T R1)).

    u: scalar or (M,) fractions in [0, 1].  Returns (3, 3) or (M, 3, 3) proper rotations; at
    u = 0 and u = 1 exactly R0 and R1.
    """
    R0, R1 = np.asarray(R0, dtype=float), np.asarray(R1, dtype=float)
    w = pin.log3(R0.T @ R1)
    us = np.atleast_1d(np.asarray(u, dtype=float))
    out = np.empty((us.size, 3, 3))
    for k, uk in enumerate(us):
        if uk <= 0.0:
            out[k] = R0
        elif uk >= 1.0:
            out[k] = R1
        else:
            out[k] = R0 @ pin.exp3(uk * w)
    return out[0] if np.ndim(u) == 0 else out


def as_pose(T: pin.SE3 | np.ndarray, name: str) -> pin.SE3:
    """Validated pose with its rotation projected onto SO(3) when it is off by more than 1e-12
    (``as_target`` admits 1e-6), so that slerped rotations are orthonormal to round-off."""
    try:
        P = as_target(T)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None
    R = P.rotation
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-12:
        U, _, Vt = np.linalg.svd(R)
        P = pin.SE3(U @ Vt, P.translation)
    return P


def _check_steps(step_pos: float, step_ang: float, angle_weight: float) -> None:
    for name, v in (("step_pos", step_pos), ("step_ang", step_ang), ("angle_weight", angle_weight)):
        if not (isinstance(v, int | float | np.floating | np.integer) and np.isfinite(v) and v > 0):
            raise ValueError(f"{name}: expected a positive finite number, got {v!r}")


def _check_u(u: float) -> float:
    u = float(u)
    if not (np.isfinite(u) and -1e-12 <= u <= 1.0 + 1e-12):
        raise ValueError(f"u: expected a number in [0, 1], got {u}")
    return min(max(u, 0.0), 1.0)


# -- the interface --------------------------------------------------------------------------
class CartesianPath(ABC):
    """A curve of tcp poses ``T_world_tcp(u)``, u in [0, 1] the normalised arc length.

    Attributes (properties):
        length: arc length of the position (m).
        angle: rotation angle travelled (rad): |log(R0^T R1)| for one piece, the sum over the
            pieces for a composite.
        start, end: the end poses (``pin.SE3``).
        kind: what it is ("line", "bezier", ...), passed on to the JointPath.
    """

    kind: str = "cartesian"

    @property
    @abstractmethod
    def length(self) -> float:
        """Arc length of the position (m)."""

    @property
    @abstractmethod
    def angle(self) -> float:
        """Rotation angle travelled along the path (rad)."""

    @property
    @abstractmethod
    def start(self) -> pin.SE3: ...

    @property
    @abstractmethod
    def end(self) -> pin.SE3: ...

    @abstractmethod
    def pose(self, u: float) -> pin.SE3:
        """``T_world_tcp`` at the normalised arc length u in [0, 1]."""

    def position(self, u: float) -> np.ndarray:
        """tcp position (3,) in the world (m) at u."""
        return self.pose(u).translation.copy()

    @abstractmethod
    def tangent(self, u: float) -> np.ndarray:
        """Unit tangent dp/dℓ (3,) of the position at u (world); zeros where the position does
        not move (a pure re-orientation)."""

    @abstractmethod
    def sample(
        self, step_pos: float = 0.005, step_ang: float = 0.05, angle_weight: float = 0.1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Samples spaced by at most ``step_pos`` (m, arc length) and ``step_ang`` (rad).

        Returns:
            s (M,): cumulative combined arc length sqrt(dp^2 + (angle_weight dθ)^2) (m), s[0] = 0,
            strictly increasing; poses (M, 4, 4): ``T_world_tcp`` at the samples, the first and
            last exactly the path's ends; M >= 2.

        Raises:
            ValueError: a step or the weight not positive and finite, or more than
                :data:`MAX_SAMPLES` samples needed.
        """


class _SlerpPiece(CartesianPath):
    """One piece: a position curve by arc length, the orientation slerped along it: by the
    arc length u itself, or (``eased``) by 3u^2 - 2u^3, which starts and ends the turn at zero
    rate (a piece between straight lines at constant orientation joins them without a kink
    in the orientation's rate, where the timing would have to stop the arm)."""

    eased = False

    def _turned(self, u: float | np.ndarray) -> float | np.ndarray:
        return u * u * (3.0 - 2.0 * u) if self.eased else u

    def __init__(self, T0: pin.SE3 | np.ndarray, T1: pin.SE3 | np.ndarray):
        self._T0 = as_pose(T0, f"{self.kind} start pose")
        self._T1 = as_pose(T1, f"{self.kind} end pose")
        self._R0 = self._T0.rotation.copy()
        self._R1 = self._T1.rotation.copy()
        self._w = pin.log3(self._R0.T @ self._R1)
        self._angle = float(np.linalg.norm(self._w))

    # The position by normalised arc length, for an array of u (M,) -> (M, 3).
    @abstractmethod
    def _positions(self, u: np.ndarray) -> np.ndarray: ...

    def _check_nonzero(self) -> None:
        if self.length <= _ZERO and self._angle <= _ZERO:
            raise ValueError(
                f"zero-length {self.kind}: start and end poses are equal "
                f"(|dp| = {self.length:.2e} m, angle = {self._angle:.2e} rad)"
            )

    @property
    def angle(self) -> float:
        return self._angle

    @property
    def start(self) -> pin.SE3:
        return self._T0.copy()

    @property
    def end(self) -> pin.SE3:
        return self._T1.copy()

    def pose(self, u: float) -> pin.SE3:
        u = _check_u(u)
        if u == 0.0:
            return self.start
        if u == 1.0:
            return self.end
        return pin.SE3(
            slerp(self._R0, self._R1, self._turned(u)), self._positions(np.array([u]))[0]
        )

    def sample(
        self, step_pos: float = 0.005, step_ang: float = 0.05, angle_weight: float = 0.1
    ) -> tuple[np.ndarray, np.ndarray]:
        _check_steps(step_pos, step_ang, angle_weight)
        rate = 1.5 if self.eased else 1.0  # the eased turn's peak rate, per mean rate
        n_float = max(1.0, np.ceil(self.length / step_pos), np.ceil(rate * self._angle / step_ang))
        if not n_float + 1 <= MAX_SAMPLES:  # also catches an overflow to inf
            raise ValueError(
                f"{self.kind}: steps ({step_pos} m, {step_ang} rad) need {n_float + 1:.3g} "
                f"samples, more than {MAX_SAMPLES}"
            )
        n = int(n_float)
        u = np.arange(n + 1) / n
        poses = np.zeros((n + 1, 4, 4))
        poses[:, 3, 3] = 1.0
        turned = self._turned(u)
        poses[:, :3, :3] = slerp(self._R0, self._R1, turned)
        poses[:, :3, 3] = self._positions(u)
        poses[0] = self._T0.homogeneous
        poses[-1] = self._T1.homogeneous
        if not self.eased:
            return u * float(np.hypot(self.length, angle_weight * self._angle)), poses
        # the combined arc length sample by sample: the eased turn's rate varies along the
        # piece, and where it is zero (at the ends) s advances with the position alone, as on
        # the lines it joins (a uniform s would kink q(s) there)
        ds = np.hypot(self.length / n, angle_weight * self._angle * np.diff(turned))
        return np.concatenate([[0.0], np.cumsum(ds)]), poses


class LinePath(_SlerpPiece):
    """Straight line from T0 to T1 (``T_world_tcp``): p(u) = p0 + u (p1 - p0), orientation
    slerped on the shortest arc.  Equal positions with different rotations make a re-orientation
    in place.

    Raises:
        ValueError: a bad pose (NaN, not a rotation), or equal poses ("zero-length line").
    """

    kind = "line"

    def __init__(self, T0: pin.SE3 | np.ndarray, T1: pin.SE3 | np.ndarray):
        super().__init__(T0, T1)
        self._p0 = self._T0.translation.copy()
        self._dp = self._T1.translation - self._p0
        self._length = float(np.linalg.norm(self._dp))
        self._check_nonzero()

    @property
    def length(self) -> float:
        return self._length

    def _positions(self, u: np.ndarray) -> np.ndarray:
        return self._p0 + u[:, None] * self._dp

    def tangent(self, u: float) -> np.ndarray:
        _check_u(u)
        if self._length <= _ZERO:
            return np.zeros(3)
        return self._dp / self._length


class BezierPath(_SlerpPiece):
    r"""Bézier curve from T0 to T1 with interior control points, sampled by arc length.

    With control points :math:`P_0 = p_0, P_1 \dots P_K, P_{K+1} = p_1` (degree n = K + 1),

    .. math::

        c(t) = \sum_{i=0}^{n} \binom{n}{i} t^i (1-t)^{n-i} P_i, \qquad t \in [0, 1],

    and the path is reparametrised by arc length: a table of ℓ(t) = ∫|c'| on 256 segments
    (8-point Gauss-Legendre each) is inverted by a safeguarded Newton iteration, so that samples
    equally spaced in u are equally spaced along the curve (to ~1e-12 m), not in t.

    Args:
        T0, T1: end poses ``T_world_tcp``.
        control_points: (K, 3) interior control points (m, world), K >= 0.
        eased: the orientation turns at zero rate at both ends (see :class:`_SlerpPiece`).

    Raises:
        ValueError: bad poses or control points (shape, NaN), or a curve that neither moves nor
            turns ("zero-length bezier").
    """

    kind = "bezier"

    def __init__(
        self,
        T0: pin.SE3 | np.ndarray,
        T1: pin.SE3 | np.ndarray,
        control_points: np.ndarray | Sequence[Sequence[float]] = (),
        eased: bool = False,
    ):
        super().__init__(T0, T1)
        self.eased = bool(eased)
        C = np.asarray(control_points, dtype=float)
        if C.size == 0:
            C = np.zeros((0, 3))
        if C.ndim != 2 or C.shape[1] != 3:
            raise ValueError(f"control_points: expected shape (K, 3), got {C.shape}")
        if not np.all(np.isfinite(C)):
            raise ValueError("control_points: contain NaN or infinite entries")
        self.control_polygon = np.vstack([self._T0.translation, C, self._T1.translation])
        self.control_polygon.setflags(write=False)
        n = self.control_polygon.shape[0] - 1
        self.degree = n
        self._binom = np.array([comb(n, i) for i in range(n + 1)], dtype=float)
        self._dbinom = np.array([comb(n - 1, i) for i in range(n)], dtype=float)
        self._dP = n * np.diff(self.control_polygon, axis=0)  # control points of c'
        # Arc-length table: ell[j] = arc length from t = 0 to t_j.
        self._t = np.linspace(0.0, 1.0, _TABLE_SEGMENTS + 1)
        seg = self._segment_lengths(self._t[:-1], self._t[1:])
        self._ell = np.concatenate([[0.0], np.cumsum(seg)])
        self._length = float(self._ell[-1])
        self._check_nonzero()

    @property
    def length(self) -> float:
        return self._length

    # -- the curve in its own parameter t ----------------------------------------------------
    def curve(self, t: np.ndarray) -> np.ndarray:
        """c(t) (M, 3) at Bézier parameters t (M,) (not the arc length)."""
        t = np.asarray(t, dtype=float)[:, None]
        n = self.degree
        i = np.arange(n + 1)
        B = self._binom * t**i * (1.0 - t) ** (n - i)
        return B @ self.control_polygon

    def curve_derivative(self, t: np.ndarray) -> np.ndarray:
        """c'(t) (M, 3) (m per unit t)."""
        t = np.asarray(t, dtype=float)[:, None]
        m = self.degree - 1
        i = np.arange(m + 1)
        B = self._dbinom * t**i * (1.0 - t) ** (m - i)
        return B @ self._dP

    def _speed(self, t: np.ndarray) -> np.ndarray:
        return np.linalg.norm(self.curve_derivative(np.ravel(t)), axis=1).reshape(np.shape(t))

    def _segment_lengths(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """∫_a^b |c'(t)| dt by 8-point Gauss-Legendre, elementwise."""
        h = b - a
        nodes = a[:, None] + h[:, None] * _GL_X
        return h * (self._speed(nodes) @ _GL_W)

    def parameter(self, u: np.ndarray) -> np.ndarray:
        """Bézier parameters t (M,) at the normalised arc lengths u (M,): ℓ(t) = u L."""
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        if self._length <= _ZERO:
            return u.copy()
        target = u * self._length
        j = np.clip(np.searchsorted(self._ell, target, side="right") - 1, 0, _TABLE_SEGMENTS - 1)
        lo, hi = self._t[j].copy(), self._t[j + 1].copy()
        base = self._ell[j]
        span = self._ell[j + 1] - base
        frac = np.divide(target - base, span, out=np.zeros_like(target), where=span > 0)
        t = lo + np.clip(frac, 0.0, 1.0) * (hi - lo)
        # Safeguarded Newton on f(t) = ell(t_j) + ∫_{t_j}^t |c'| - target (monotone in t),
        # bracketed by [lo, hi]; converged entries are left alone.
        tol = 1e-13 * max(1.0, self._length)
        active = np.ones(t.shape, dtype=bool)
        for _ in range(12):
            f = base + self._segment_lengths(self._t[j], t) - target
            active &= np.abs(f) > tol
            if not active.any():
                break
            lo = np.where(active & (f < 0.0), t, lo)
            hi = np.where(active & (f > 0.0), t, hi)
            v = self._speed(t)
            step = np.divide(f, v, out=np.full_like(f, np.inf), where=v > 1e-12)
            t_new = t - step
            bad = ~((t_new > lo) & (t_new < hi))
            t = np.where(active, np.where(bad, 0.5 * (lo + hi), t_new), t)
        t[u <= 0.0] = 0.0
        t[u >= 1.0] = 1.0
        return t

    def _positions(self, u: np.ndarray) -> np.ndarray:
        return self.curve(self.parameter(u))

    def tangent(self, u: float) -> np.ndarray:
        u = _check_u(u)
        if self._length <= _ZERO:
            return np.zeros(3)
        t = float(self.parameter(np.array([u]))[0])
        d = self.curve_derivative(np.array([t]))[0]
        n = np.linalg.norm(d)
        if n > 1e-12:
            return d / n
        # A stationary point of c(t) (repeated control points).  At an end the curve leaves
        # along the first control point distinct from that end; inside, along a short chord.
        P = self.control_polygon
        if t == 0.0:
            d = next((q - P[0] for q in P[1:] if np.linalg.norm(q - P[0]) > 1e-12), np.zeros(3))
        elif t == 1.0:
            d = next((P[-1] - q for q in P[-2::-1] if np.linalg.norm(P[-1] - q) > 1e-12), d)
        else:
            h = 1e-4
            d = np.diff(self.curve(np.array([max(t - h, 0.0), min(t + h, 1.0)])), axis=0)[0]
        n = np.linalg.norm(d)
        return d / n if n > 1e-15 else np.zeros(3)


class CompositePath(CartesianPath):
    """Concatenation of paths whose poses agree at the joints (within 1e-9 m and 1e-9 rad).

    u in [0, 1] spreads over the pieces in proportion to their combined length
    sqrt(L^2 + (angle_weight θ)^2) (so a re-orientation in place has a share); sampling uses
    each piece's own sampling with the steps given and drops the repeated pose at each joint.
    Nested composites are flattened.

    Args:
        pieces: at least one CartesianPath.
        angle_weight: m/rad, only for the mapping of u onto the pieces.

    Raises:
        ValueError: no pieces, or the end of one piece is not the start of the next.
        TypeError: a piece that is not a CartesianPath.
    """

    def __init__(self, pieces: Sequence[CartesianPath], angle_weight: float = 0.1):
        flat: list[CartesianPath] = []
        for k, p in enumerate(pieces):
            if isinstance(p, CompositePath):
                flat.extend(p.pieces)
            elif isinstance(p, CartesianPath):
                flat.append(p)
            else:
                raise TypeError(f"pieces[{k}]: expected a CartesianPath, got {type(p).__name__}")
        if not flat:
            raise ValueError("composite path: needs at least one piece")
        _check_steps(1.0, 1.0, angle_weight)
        for k in range(len(flat) - 1):
            a, b = flat[k].end, flat[k + 1].start
            dp = float(np.linalg.norm(a.translation - b.translation))
            dr = float(np.linalg.norm(pin.log3(a.rotation.T @ b.rotation)))
            if dp > _JOINT_TOL or dr > _JOINT_TOL:
                raise ValueError(
                    f"composite path: piece {k} ends {dp:.3e} m / {dr:.3e} rad away from the start "
                    f"of piece {k + 1} (tolerance {_JOINT_TOL:g})"
                )
        self.pieces: tuple[CartesianPath, ...] = tuple(flat)
        kinds = {p.kind for p in flat}
        self.kind = flat[0].kind if len(kinds) == 1 else "composite"
        w = np.array([np.hypot(p.length, angle_weight * p.angle) for p in flat])
        self._u_knots = np.concatenate([[0.0], np.cumsum(w) / w.sum()])

    @property
    def length(self) -> float:
        return float(sum(p.length for p in self.pieces))

    @property
    def angle(self) -> float:
        return float(sum(p.angle for p in self.pieces))

    @property
    def start(self) -> pin.SE3:
        return self.pieces[0].start

    @property
    def end(self) -> pin.SE3:
        return self.pieces[-1].end

    def _locate(self, u: float) -> tuple[CartesianPath, float]:
        u = _check_u(u)
        k = int(
            np.clip(np.searchsorted(self._u_knots, u, side="right") - 1, 0, len(self.pieces) - 1)
        )
        a, b = self._u_knots[k], self._u_knots[k + 1]
        return self.pieces[k], min(max((u - a) / (b - a), 0.0), 1.0)

    def pose(self, u: float) -> pin.SE3:
        piece, v = self._locate(u)
        return piece.pose(v)

    def tangent(self, u: float) -> np.ndarray:
        piece, v = self._locate(u)
        return piece.tangent(v)

    def joint_angles(self) -> np.ndarray:
        """(K-1,) angle (rad) between the position tangents at each joint of the K pieces; 0 for
        a smooth joint, nan where a piece does not move (no tangent)."""
        out = np.empty(len(self.pieces) - 1)
        for k in range(len(self.pieces) - 1):
            a, b = self.pieces[k].tangent(1.0), self.pieces[k + 1].tangent(0.0)
            if np.linalg.norm(a) < 0.5 or np.linalg.norm(b) < 0.5:
                out[k] = np.nan
            else:
                out[k] = float(np.arccos(np.clip(a @ b, -1.0, 1.0)))
        return out

    def sample(
        self, step_pos: float = 0.005, step_ang: float = 0.05, angle_weight: float = 0.1
    ) -> tuple[np.ndarray, np.ndarray]:
        _check_steps(step_pos, step_ang, angle_weight)
        s_all, poses_all = [np.zeros(1)], [self.pieces[0].start.homogeneous[None]]
        s0, total = 0.0, 1
        for p in self.pieces:
            s, poses = p.sample(step_pos, step_ang, angle_weight)
            total += s.size - 1
            if total > MAX_SAMPLES:
                raise ValueError(f"composite path: more than {MAX_SAMPLES} samples needed")
            s_all.append(s0 + s[1:])
            poses_all.append(poses[1:])
            s0 += float(s[-1])
        return np.concatenate(s_all), np.concatenate(poses_all)
