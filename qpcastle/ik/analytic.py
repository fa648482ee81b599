"""Closed-form inverse kinematics of the UR5: all 8 branches, batched over poses in numpy.

The derivation is the classic one (Hawkins, "Analytic Inverse Kinematics for the Universal
Robots UR-5/UR-10 Arms") on the standard DH parameters of :mod:`qpcastle.model.dh`.  Write the
flange pose ``T_base_tool0`` as columns ``n, o, a`` (x, y, z axes of tool0) and ``p``, and
let ``x1 = (c1, s1, 0)``, ``z1 = (s1, -c1, 0)`` be the DH frame-1 axes (``y1`` is the base z axis).

1. Shoulder.  The wrist point ``p05 = p - d6 a`` lies at ``d4`` along ``z1``:
   ``p05 . z1 = d4``, so ``q1 = atan2(p05y, p05x) + pi/2 +- acos(d4 / r)`` with
   ``r = |p05_xy| >= d4`` (``r < d4``: the pose is unreachable; ``r = 0`` cannot be reached).
2. Wrist 2.  ``a . z1 = c5`` and ``(n . z1, o . z1) = s5 (c6, -s6)``, hence
   ``q5 = atan2(+-sqrt((n.z1)^2 + (o.z1)^2), a . z1)`` (better conditioned than the acos of the
   usual position formula near ``q5 = 0``).
3. Wrist 3.  ``q6 = atan2(-(o . z1) / s5, (n . z1) / s5)``.  At the wrist singularity
   (``|s5| < 1e-10``) ``q6`` is free: it is set to ``q6_ref`` (moved, when needed, to the
   nearest value for which the arm can reach the wrist-1 point, see step 4).
4. Planar arm.  With ``x5 = c6 n - s6 o``, ``y5 = s6 n + c6 o``: ``x4 = c5 x5 - s5 a`` gives
   ``q234 = atan2(x4 . y1, x4 . x1)``; the wrist-1 point ``p04 = p05 + d5 y5`` gives
   ``X = p04 . x1 = a2 c2 + a3 c23``, ``Y = p04 . y1 - d1 = a2 s2 + a3 s23``, so
   ``c3 = (X^2 + Y^2 - a2^2 - a3^2) / (2 a2 a3)``, ``q3 = +-acos(c3)``,
   ``q2 = atan2(Y, X) - atan2(a3 s3, a2 + a3 c3)`` and ``q4 = q234 - q2 - q3``.

The acos arguments are clipped to [-1, 1] when they exceed it by at most ``1e-10`` (poses on the
workspace boundary, off by rounding); beyond that the branch is unreachable.  Every branch is
then checked by forward kinematics (in :func:`solve_all_base_tool0`, unless ``verify=False``):
a branch is ``valid`` only if it reproduces the flange pose within ``1e-9`` (position norm in m,
Frobenius norm of the rotation difference), so ``valid`` is a guarantee.  Joint values are
wrapped to (-pi, pi], which lies inside every UR5 joint range.

The closest-solution path (:meth:`AnalyticIK.solve_batch`, ``solve``, ``step``) selects among
the branches whose acos arguments are in range and checks only the selected one, by forward
kinematics and against the joint limits; a pose whose selection fails the check (rare) is solved
again through the verified path.  The result is that of :func:`select_closest` on
:func:`solve_all` (up to exact ties between equally close solutions), and every returned
solution reproduces its pose within ``1e-9``.

The poses are processed in blocks, one contiguous array per matrix entry.  The cosines and
sines of q1 and q6 come from the geometry, not from trigonometric functions:
``(c1, s1) = (-(p05y d4 +- p05x h), p05x d4 -+ p05y h) / r^2`` with ``h = sqrt(r^2 - d4^2)``
(then ``p05 . x1 = -+h``) and ``(c6, s6) = (n . z1, -(o . z1)) / |s5|`` on the ``+`` wrist
branch; the ``-`` wrist branch flips s5, c6 and s6 (``q5 -> -q5``, ``q6 -> q6 + pi``).

Branch ``b`` (0..7) of :func:`solve_all` is ``b = 4 i_shoulder + 2 i_wrist + i_elbow`` with
index 0 for the ``+`` sign and 1 for the ``-`` sign of, in order, the acos of step 1, the square
root of step 2 and the acos of step 4 (see :data:`BRANCH_SIGNS`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..model import dh
from ..model.robot import RobotModel
from .base import IKResult, IKSolver, as_configuration, as_target, pose_error

__all__ = [
    "BRANCH_SIGNS",
    "N_BRANCHES",
    "UR5_LOWER",
    "UR5_UPPER",
    "solve_all",
    "solve_all_base_tool0",
    "select_closest",
    "wrap_to_pi",
    "AnalyticIK",
]

N_BRANCHES = 8
#: (shoulder, wrist, elbow) sign of each branch index, see the module docstring.
BRANCH_SIGNS: tuple[tuple[int, int, int], ...] = tuple(
    (1 - 2 * ((b >> 2) & 1), 1 - 2 * ((b >> 1) & 1), 1 - 2 * (b & 1)) for b in range(N_BRANCHES)
)
#: UR5 joint limits (rad), as in the URDF: +-2 pi, elbow +-pi.
UR5_LOWER = np.array([-2 * np.pi, -2 * np.pi, -np.pi, -2 * np.pi, -2 * np.pi, -2 * np.pi])
UR5_UPPER = -UR5_LOWER

_D1, _D4, _D5, _D6 = dh.D[0], dh.D[3], dh.D[4], dh.D[5]
_A2, _A3 = dh.A[1], dh.A[2]
_TWO_PI = 2.0 * np.pi
_ACOS_SLACK = 1e-10  # |acos argument| - 1 accepted (and clipped) as rounding
_WRIST_EPS = 1e-10  # |sin q5| below: wrist singularity, q6 free
_VERIFY_TOL = 1e-9  # FK check of each branch: position (m) and rotation (Frobenius)
_ORTHO_TOL = 1e-6  # input validation, as qpcastle.ik.base.as_target
_REORTHO_TOL = 1e-12  # rotations further from SO(3) than this are projected before solving
_WRAP_EXACT = 1e9  # |angle| above which wrap_to_pi falls back to the exact (slow) remainder
_CHUNK = 2048  # poses per block of the batched solver (cache locality)
_R2_MIN = (_D4 / (1.0 + _ACOS_SLACK)) ** 2  # |p05_xy|^2 below: shoulder acos out of range
_R2_FLOOR = 0.25 * _D4**2  # keeps 1 / |p05_xy|^2 bounded on unreachable poses
_C3_OFFSET = _A2 * _A2 + _A3 * _A3  # c3 = (X^2 + Y^2 - offset) * scale
_C3_SCALE = 1.0 / (2.0 * _A2 * _A3)


def wrap_to_pi(q: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi] (any shape)."""
    q = np.asarray(q, dtype=float)
    w = q - _TWO_PI * np.rint(q / _TWO_PI)  # [-pi, pi] up to rounding
    w = np.where(w <= -np.pi, w + _TWO_PI, w)
    w = np.where(w > np.pi, w - _TWO_PI, w)
    big = np.abs(q) > _WRAP_EXACT  # where k 2 pi is not exact enough: the (slow) remainder
    if big.any():
        w[big] = np.pi - np.mod(np.pi - q[big], _TWO_PI)
    return w


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


# -- input validation ----------------------------------------------------------------------------
def _as_pose_batch(T: np.ndarray | pin.SE3, name: str = "T_world_tcp") -> np.ndarray:
    """Validate poses and return them as a float array of shape (N, 4, 4).

    Accepts a ``pin.SE3``, a (4, 4) or an (N, 4, 4) array.  Rotations off SO(3) by more than
    ``_REORTHO_TOL`` (but within ``_ORTHO_TOL``) are replaced by the nearest rotation.

    Raises:
        ValueError: wrong shape, NaN/inf entries, last row not [0, 0, 0, 1], a rotation that is
            not orthonormal (|R^T R - I| > 1e-6) or a reflection, naming the first bad pose.
    """
    if isinstance(T, pin.SE3):
        M = T.homogeneous[None]
    else:
        M = np.asarray(T, dtype=float)
        if M.shape == (4, 4):
            M = M[None]
        if M.ndim != 3 or M.shape[1:] != (4, 4):
            raise ValueError(f"{name}: expected shape (4, 4) or (N, 4, 4), got {M.shape}")
    if M.shape[0] == 0:
        return M.copy()
    if not np.isfinite(M).all():
        i = _first(~np.isfinite(M).all(axis=(1, 2)))
        raise ValueError(f"{name}: pose {i} contains NaN or infinite entries")
    # The checks run on the entries (16, N): one contiguous array per matrix entry.
    P = np.ascontiguousarray(M.reshape(-1, 16).T)
    row_err = np.maximum(np.abs(P[12:15]).max(axis=0), np.abs(P[15] - 1.0))
    if (row_err > _ORTHO_TOL).any():
        i = _first(row_err > _ORTHO_TOL)
        raise ValueError(f"{name}: pose {i}: last row must be [0, 0, 0, 1], got {M[i, 3]}")
    col = [(P[j], P[4 + j], P[8 + j]) for j in range(3)]  # the rotation's columns

    def dot(i: int, j: int) -> np.ndarray:
        return col[i][0] * col[j][0] + col[i][1] * col[j][1] + col[i][2] * col[j][2]

    ortho = np.abs(dot(0, 0) - 1.0)  # max |R^T R - I| over the entries
    for i, j in ((1, 1), (2, 2)):
        np.maximum(ortho, np.abs(dot(i, j) - 1.0), out=ortho)
    for i, j in ((0, 1), (0, 2), (1, 2)):
        np.maximum(ortho, np.abs(dot(i, j)), out=ortho)
    if (ortho > _ORTHO_TOL).any():
        i = _first(ortho > _ORTHO_TOL)
        raise ValueError(
            f"{name}: pose {i}: rotation is not orthonormal (|R^T R - I| = {ortho[i]:.2e})"
        )
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = col
    det = (ay * bz - az * by) * cx + (az * bx - ax * bz) * cy + (ax * by - ay * bx) * cz
    if (det < 0).any():
        i = _first(det < 0)
        raise ValueError(f"{name}: pose {i}: rotation is a reflection (det R < 0)")
    out = M.copy()
    out[:, 3] = (0.0, 0.0, 0.0, 1.0)
    fix = np.flatnonzero(ortho > _REORTHO_TOL)
    if fix.size:
        U, _, Vt = np.linalg.svd(out[fix, :3, :3])
        out[fix, :3, :3] = U @ Vt
    return out


def _as_q_batch(q: np.ndarray, n: int, name: str) -> np.ndarray:
    """Validate a (6,) or (n, 6) finite array and return it broadcast to shape (n, 6)."""
    arr = np.asarray(q, dtype=float)
    if arr.shape not in ((6,), (n, 6)):
        raise ValueError(f"{name}: expected shape (6,) or ({n}, 6), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or infinite entries")
    return np.broadcast_to(arr, (n, 6))


# -- forward kinematics used for the check --------------------------------------------------------
def _fk_entries(q1, q2, q3, q4, q5, q6) -> np.ndarray:
    """The upper 3 x 4 block of the DH ``T_base_tool0``, written out: ``F[4 i + j] = T[i, j]``.

    The same chain as :func:`qpcastle.model.dh.fk_base_tool0` with the products expanded
    (joints 2-4 are parallel: only q2, q2 + q3 and q2 + q3 + q4 appear).  The joint arrays
    broadcast together (the trigonometry is evaluated at each one's own shape); F has shape
    ``(12,) + broadcast shape``.
    """
    c1, s1 = np.cos(q1), np.sin(q1)
    q23 = q2 + q3
    q234 = q23 + q4
    c234, s234 = np.cos(q234), np.sin(q234)
    c5, s5 = np.cos(q5), np.sin(q5)
    c6, s6 = np.cos(q6), np.sin(q6)
    F = np.empty((12,) + np.broadcast_shapes(*(np.shape(q) for q in (q1, q2, q3, q4, q5, q6))))
    # x4 = (c234 c1, c234 s1, s234); z1 = y4 = (s1, -c1, 0); z4 = (s234 c1, s234 s1, -c234).
    t, w = c5 * c234, s5 * c234
    x5 = (t * c1 + s5 * s1, t * s1 - s5 * c1, c5 * s234)
    ns234 = -s234
    y5 = (ns234 * c1, ns234 * s1, c234)
    z5 = F[2::4]  # the tool z axis: z5 = -s5 x4 + c5 z1
    np.subtract(c5 * s1, w * c1, out=z5[0])
    np.subtract(-w * s1, c5 * c1, out=z5[1])
    np.multiply(-s5, s234, out=z5[2])
    for k in range(3):
        np.add(c6 * x5[k], s6 * y5[k], out=F[4 * k])
        np.subtract(c6 * y5[k], s6 * x5[k], out=F[4 * k + 1])
    u = _A2 * np.cos(q2) + _A3 * np.cos(q23) + _D5 * s234  # wrist-2 point along x1
    v = _A2 * np.sin(q2) + _A3 * np.sin(q23) - _D5 * c234  # along the base z axis
    np.add(u * c1 + _D4 * s1, _D6 * z5[0], out=F[3])
    np.add(u * s1 - _D4 * c1, _D6 * z5[1], out=F[7])
    np.add(_D1 + v, _D6 * z5[2], out=F[11])
    return F


def _fk_base_tool0(Q: np.ndarray) -> np.ndarray:
    """DH forward kinematics ``T_base_tool0`` (..., 4, 4) of Q (..., 6), see :func:`_fk_entries`."""
    Q = np.asarray(Q, dtype=float)
    F = _fk_entries(*np.moveaxis(Q, -1, 0)).reshape((3, 4) + Q.shape[:-1])
    T = np.zeros(Q.shape[:-1] + (4, 4))
    T[..., :3, :] = np.moveaxis(F, (0, 1), (-2, -1))
    T[..., 3, 3] = 1.0
    return T


def _reproduces(q: tuple[np.ndarray, ...], E: np.ndarray) -> np.ndarray:
    """Whether joint values q = (q1, ..., q6) (broadcastable, last axis n) reproduce the flange
    poses E (12, n) (entries of T_base_tool0, see :func:`_branches`) within ``_VERIFY_TOL``:
    position norm (m) and Frobenius norm of the rotation difference."""
    F = _fk_entries(*q)
    F -= E.reshape((12,) + (1,) * (F.ndim - 2) + E.shape[1:])
    np.square(F, out=F)
    F = F.reshape((3, 4) + F.shape[1:])
    pos2, rot2 = F[:, 3].sum(axis=0), F[:, :3].sum(axis=(0, 1))
    return (pos2 <= _VERIFY_TOL**2) & (rot2 <= _VERIFY_TOL**2)


# -- the closed form ---------------------------------------------------------------------------
def _branches(E: np.ndarray, q6_ref: float | np.ndarray) -> tuple[np.ndarray, ...]:
    """The 8 branches of flange poses E, unverified, in the shapes of their dependencies.

    E: (12, n), the entries of the upper 3 x 4 blocks of ``T_base_tool0``, row-major
    (``E[4 i + j] = T[:, i, j]``, each row contiguous).  q6_ref: q6 at the wrist singularity,
    scalar or (n,).  Returns ``(q1, q2, q3, q4, q5, q6, ok)``: q1 (2, 1, 1, n), q5 and q6
    (2, 2, 1, n), q2, q3, q4 and ok (2, 2, 2, n) over (i_shoulder, i_wrist, i_elbow, pose), in
    rad, finite but not wrapped (within +-3 pi); ok: the acos arguments are in range (the FK
    check is the caller's).
    """
    nx, ox, ax, px, ny, oy, ay, py, nz, oz, az, pz = E
    n = E.shape[1]
    wx = px - _D6 * ax  # wrist point p05
    wy = py - _D6 * ay
    wy1 = (pz - _D1) - _D6 * az  # its height above the shoulder: p05 . y1 - d1

    # 1. Shoulder, shape (2, n) over i_shoulder.  With r^2 = |p05_xy|^2, h = sqrt(r^2 - d4^2),
    # theta = atan2(wy, wx) and phi = acos(d4 / r): x1 = (c1, s1) = (-sin, cos)(theta +- phi),
    # written out without trigonometry; then p05 . z1 = d4 and p05 . x1 = -+h.  Where d4 / r
    # is clipped to 1 (phi = 0, h = 0), min(d4, r) keeps (c1, s1) a unit vector.
    r2 = wx * wx + wy * wy
    ok1 = r2 >= _R2_MIN
    h = np.sqrt(np.maximum(r2 - _D4 * _D4, 0.0))
    inv = 1.0 / np.maximum(r2, _R2_FLOOR)
    g = np.minimum(np.sqrt(r2), _D4) * inv  # cos(phi) / r
    a, b = wy * g, wx * (h * inv)
    c, d = wx * g, wy * (h * inv)
    c1, s1 = np.empty((2, n)), np.empty((2, n))
    np.negative(a + b, out=c1[0])
    np.subtract(b, a, out=c1[1])
    np.subtract(c, d, out=s1[0])
    np.add(c, d, out=s1[1])
    q1 = np.arctan2(s1, c1).reshape(2, 1, 1, n)
    nz1, oz1, az1 = nx * s1 - ny * c1, ox * s1 - oy * c1, ax * s1 - ay * c1
    nx1, ox1, ax1 = nx * c1 + ny * s1, ox * c1 + oy * s1, ax * c1 + ay * s1
    wx1 = np.empty((2, n))
    np.negative(h, out=wx1[0])
    wx1[1] = h

    # 2./3. Wrist, shape (2, 2, n) over (i_shoulder, i_wrist).  The wrist sign flips s5 and
    # (c6, s6), i.e. q5 -> -q5 and q6 -> q6 + pi.
    s5abs = np.sqrt(nz1 * nz1 + oz1 * oz1)
    q5 = np.empty((2, 2, 1, n))
    np.arctan2(s5abs, az1, out=q5[:, 0, 0])
    np.negative(q5[:, 0, 0], out=q5[:, 1, 0])
    s5 = np.empty((2, 2, n))
    s5[:, 0] = s5abs
    np.negative(s5abs, out=s5[:, 1])
    inv5 = 1.0 / np.maximum(s5abs, _WRIST_EPS)
    c6, s6, q6 = np.empty((2, 2, n)), np.empty((2, 2, n)), np.empty((2, 2, 1, n))
    np.multiply(nz1, inv5, out=c6[:, 0])
    np.negative(c6[:, 0], out=c6[:, 1])
    np.multiply(oz1, inv5, out=s6[:, 1])
    np.negative(s6[:, 1], out=s6[:, 0])
    np.arctan2(s6[:, 0], c6[:, 0], out=q6[:, 0, 0])
    np.add(q6[:, 0, 0], np.pi, out=q6[:, 1, 0])
    singular = s5abs < _WRIST_EPS  # (2, n)
    if singular.any():
        i, k = np.nonzero(singular)
        q6s = _free_q6(
            np.broadcast_to(q6_ref, (n,))[k], nx1[i, k], nz[k], ox1[i, k], oz[k], wx1[i, k], wy1[k]
        )[:, None]
        q6[i, :, 0, k] = q6s
        c6[i, :, k] = np.cos(q6s)
        s6[i, :, k] = np.sin(q6s)
    c5 = az1[:, None]
    nx1, ox1, ax1, wx1 = nx1[:, None], ox1[:, None], ax1[:, None], wx1[:, None]
    # x4 = c5 x5 - s5 a with x5 = c6 n - s6 o: its components along x1 and y1 (base z axis).
    c234 = c5 * (c6 * nx1 - s6 * ox1) - s5 * ax1
    s234 = c5 * (c6 * nz - s6 * oz) - s5 * az
    q234 = np.arctan2(s234, c234)
    # Wrist-1 point p04 = p05 + d5 y5 in the plane of the parallel joints, y5 = s6 n + c6 o.
    X = wx1 + _D5 * (s6 * nx1 + c6 * ox1)
    Y = wy1 + _D5 * (s6 * nz + c6 * oz)

    # 4. Elbow, shape (2, 2, 2, n) over (i_shoulder, i_wrist, i_elbow).
    c3 = (X * X + Y * Y - _C3_OFFSET) * _C3_SCALE
    ok3 = np.abs(c3) <= 1.0 + _ACOS_SLACK
    np.minimum(np.maximum(c3, -1.0, out=c3), 1.0, out=c3)
    q3p = np.arccos(c3)
    s3 = np.sqrt((1.0 - c3) * (1.0 + c3))
    beta = np.arctan2(_A3 * s3, _A2 + _A3 * c3)  # q2 = atan2(Y, X) -+ beta for q3 = +-q3p
    gamma = np.arctan2(Y, X)
    q2, q3, q4 = np.empty((2, 2, 2, n)), np.empty((2, 2, 2, n)), np.empty((2, 2, 2, n))
    np.subtract(gamma, beta, out=q2[:, :, 0])
    np.add(gamma, beta, out=q2[:, :, 1])
    q3[:, :, 0] = q3p
    np.negative(q3p, out=q3[:, :, 1])
    t, u = q234 - gamma, beta - q3p  # q4 = q234 - q2 - q3 = t +- u
    np.add(t, u, out=q4[:, :, 0])
    np.subtract(t, u, out=q4[:, :, 1])
    ok = np.empty((2, 2, 2, n), dtype=bool)
    np.logical_and(ok3[:, :, None], ok1, out=ok)
    return q1, q2, q3, q4, q5, q6, ok


def _free_q6(
    q6_ref: np.ndarray,
    nx1: np.ndarray,
    nz: np.ndarray,
    ox1: np.ndarray,
    oz: np.ndarray,
    wx1: np.ndarray,
    wy1: np.ndarray,
) -> np.ndarray:
    """q6 at the wrist singularity: q6_ref, or the nearest q6 that keeps the elbow reachable.

    With s5 = 0, n and o lie in the plane (x1, y1) of the parallel joints and the wrist-1 point
    is ``(X, Y) = W + d5 (cos phi, sin phi)`` with ``W = (p05 . x1, p05 . y1 - d1)`` and
    ``phi = alpha_o - sigma q6`` (alpha_o: the angle of o in the plane, sigma = +-1 its
    orientation relative to n).  The arm reaches it iff |a2| - |a3| <= |(X, Y)| <= |a2| + |a3|,
    an interval of |phi - angle(W)|: phi_ref is clamped into it.  All arrays broadcast together.
    """
    sigma = np.where(nx1 * oz - nz * ox1 >= 0.0, 1.0, -1.0)
    alpha_o = np.arctan2(oz, ox1)
    w = np.hypot(wx1, wy1)
    theta = np.arctan2(wy1, wx1)
    delta = wrap_to_pi(alpha_o - sigma * q6_ref - theta)
    rho_min2, rho_max2 = (_A2 - _A3) ** 2, (_A2 + _A3) ** 2
    base = w * w + _D5 * _D5
    den = 2.0 * _D5 * np.where(w > 0.0, w, 1.0)
    lo = np.arccos(np.clip((rho_max2 - base) / den, -1.0, 1.0))
    hi = np.arccos(np.clip((rho_min2 - base) / den, -1.0, 1.0))
    mag = np.where(lo <= hi, np.clip(np.abs(delta), lo, hi), np.abs(delta))
    delta = np.where(w > 0.0, np.where(delta >= 0.0, mag, -mag), delta)
    return sigma * (alpha_o - theta - delta)


def _entries(T: np.ndarray) -> np.ndarray:
    """The (12, N) entries of the upper 3 x 4 blocks of poses T (N, 4, 4), see _branches."""
    return np.ascontiguousarray(T.reshape(-1, 16)[:, :12].T)


def _poses(E: np.ndarray) -> np.ndarray:
    """Poses (N, 4, 4) from their (12, N) entries (the inverse of _entries)."""
    T = np.zeros((E.shape[1], 4, 4))
    T.reshape(-1, 16)[:, :12] = E.T
    T[:, 3, 3] = 1.0
    return T


def _chunks(n: int):
    return (slice(i, min(i + _CHUNK, n)) for i in range(0, n, _CHUNK))


def solve_all_base_tool0(
    T_base_tool0: np.ndarray, q6_ref: float | np.ndarray = 0.0, verify: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """All 8 DH IK branches for flange poses ``T_base_tool0`` of shape (N, 4, 4) (not validated).

    q6_ref: q6 (rad) used at the wrist singularity, a scalar or shape (N,).
    verify: check every branch by forward kinematics (the default).  With False, ``valid`` only
    says that the acos arguments of the branch are in range: the branch then usually, but not
    always, reproduces the pose (callers check the solutions they keep).
    Returns (Q, valid): Q of shape (N, 8, 6) (rad, wrapped to (-pi, pi], 0.0 where invalid),
    valid of shape (N, 8) bool.
    """
    T = np.asarray(T_base_tool0, dtype=float)
    N = T.shape[0]
    q6_ref = np.broadcast_to(np.asarray(q6_ref, dtype=float), (N,))
    E_all = _entries(T)
    Q = np.empty((N, N_BRANCHES, 6))
    valid = np.empty((N, N_BRANCHES), dtype=bool)
    for s in _chunks(N):
        E = E_all[:, s]
        *q, ok = _branches(E, q6_ref[s])
        q = [wrap_to_pi(qj) for qj in q]
        if verify:  # "valid" guarantees that the pose is reproduced
            ok &= _reproduces(q, E)
        n = E.shape[1]
        block = Q[s].reshape(n, 2, 2, 2, 6)
        for j, qj in enumerate(q):
            block[..., j] = np.moveaxis(qj, -1, 0)
        valid[s] = ok.reshape(N_BRANCHES, n).T
    Q[~valid] = 0.0
    return Q, valid


def _flange_map(robot: RobotModel) -> np.ndarray:
    """K (12, 16) with ``K @ vec(T_world_tcp)`` the entries (see :func:`_branches`) of
    ``T_base_tool0 = T_world_dhbase^-1 T_world_tcp T_tool0_tcp^-1`` (vec: row-major)."""
    left = robot.T_world_dhbase.inverse().homogeneous
    right = robot.T_tool0_tcp.inverse().homogeneous
    return np.kron(left, right.T)[:12]  # vec(left M right) = kron(left, right^T) vec(M)


def _to_base_tool0(robot: RobotModel, T_world_tcp: np.ndarray) -> np.ndarray:
    """T_base_tool0 = T_world_dhbase^-1 T_world_tcp T_tool0_tcp^-1, shape (N, 4, 4)."""
    M = np.asarray(T_world_tcp, dtype=float).reshape(-1, 16)
    return _poses(_flange_map(robot) @ M.T)


def solve_all(
    robot: RobotModel,
    T_world_tcp: np.ndarray | pin.SE3,
    q6_ref: float | np.ndarray = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """All 8 closed-form IK solutions for tcp poses in the world.

    Args:
        robot: the robot model (mount, DH base and tcp frames).
        T_world_tcp: target tcp pose(s), shape (4, 4) or (N, 4, 4), or a ``pin.SE3``.
        q6_ref: q6 (rad) chosen at the wrist singularity (q6 free), scalar or shape (N,).

    Returns:
        (Q, valid): Q of shape (N, 8, 6) in rad, wrapped to (-pi, pi] (inside the joint limits),
        0.0 in invalid rows; valid of shape (N, 8) bool: the branch exists and reproduces the
        pose within 1e-9 (m, and Frobenius norm of the rotation difference).  N = 1 for a single
        pose.

    Raises:
        ValueError: bad poses (shape, NaN, non-orthonormal rotation), bad q6_ref shape.
    """
    M = _as_pose_batch(T_world_tcp)
    q6 = np.asarray(q6_ref, dtype=float)
    if q6.shape not in ((), (M.shape[0],)) or not np.all(np.isfinite(q6)):
        raise ValueError(f"q6_ref: expected a finite scalar or shape ({M.shape[0]},)")
    return solve_all_base_tool0(_to_base_tool0(robot, M), q6)


def _nearest_equivalent(
    q: np.ndarray, ref: np.ndarray | float, lower: np.ndarray | float, upper: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """q moved by a multiple of 2 pi to the value in [lower, upper] nearest to ref.

    The multiple nearest to ref, moved by -2 pi where above upper and by +2 pi where below
    lower.  Returns (C, cost): C the moved angles, cost = (C - ref)^2, inf where C is outside
    the limits.  All arguments broadcast together.

    Shortcut for scalar ref, lower, upper with upper - lower >= 2 pi and ref inside (a UR5
    joint): every nearest multiple then lands in the limits, so the moves that cannot happen
    and the check are skipped; up to rounding (|C - ref| = pi + 1 ulp), C may then be outside
    the limits by an ulp with a finite cost: callers check the angles they keep.
    """
    if isinstance(ref, float) and isinstance(lower, float) and isinstance(upper, float):
        if upper - lower >= _TWO_PI and lower <= ref <= upper:
            d = q - ref
            d -= _TWO_PI * np.rint(d / _TWO_PI)  # |d| <= pi
            if upper - ref < np.pi:
                d = np.where(d > upper - ref, d - _TWO_PI, d)
            if ref - lower < np.pi:
                d = np.where(d < lower - ref, d + _TWO_PI, d)
            return d + ref, d * d
    C = q + _TWO_PI * np.rint((ref - q) / _TWO_PI)
    C = np.where(C > upper, C - _TWO_PI, C)
    C = np.where(C < lower, C + _TWO_PI, C)
    d = C - ref
    return C, np.where((C >= lower) & (C <= upper), d * d, np.inf)


def select_closest(
    Q: np.ndarray,
    valid: np.ndarray,
    q_ref: np.ndarray,
    lower: np.ndarray = UR5_LOWER,
    upper: np.ndarray = UR5_UPPER,
) -> tuple[np.ndarray, np.ndarray]:
    """The valid solution closest to q_ref, for each pose.

    Each joint of each solution is first shifted by a multiple of 2 pi to the equivalent value
    inside [lower, upper] nearest to q_ref; the closest solution (Euclidean norm in joint space)
    is then taken among the valid ones.

    Args:
        Q: (N, 8, 6) solutions (rad), valid: (N, 8) bool, as returned by :func:`solve_all`.
        q_ref: (6,) or (N, 6) reference configuration(s) (rad).
        lower, upper: (6,) joint limits (rad); default the UR5's.

    Returns:
        (q, ok): q of shape (N, 6) (rad, zeros where no valid solution), ok of shape (N,) bool.

    Raises:
        ValueError: inconsistent shapes or non-finite q_ref.
    """
    Q = np.asarray(Q, dtype=float)
    valid = np.asarray(valid, dtype=bool)
    if Q.ndim != 3 or Q.shape[2] != 6:
        raise ValueError(f"Q: expected shape (N, K, 6), got {Q.shape}")
    if valid.shape != Q.shape[:2]:
        raise ValueError(f"valid: expected shape {Q.shape[:2]}, got {valid.shape}")
    N = Q.shape[0]
    ref = _as_q_batch(q_ref, N, "q_ref")[:, None, :]
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    C, cost = _nearest_equivalent(Q, ref, lower, upper)
    cost = np.where(valid, cost.sum(axis=2), np.inf)
    best = np.argmin(cost, axis=1)
    ok = np.isfinite(cost[np.arange(N), best])
    q = C[np.arange(N), best]
    q[~ok] = 0.0
    return q, ok


class AnalyticIK(IKSolver):
    """Closed-form IK: the branch closest to the reference configuration.

    ``solve`` and ``step`` return the valid solution nearest to ``q_init`` / ``q_current``
    (joint-space Euclidean norm, each joint moved by 2 pi where that brings it closer within
    its limits); ``success`` is True iff some branch reproduces the pose (1e-9 m, 1e-9 in the
    rotation).  At the wrist singularity q6 is taken from the reference configuration.
    """

    name = "analytic"

    def __init__(self, robot: RobotModel):
        super().__init__(robot)
        self._lower = robot.limits.lower.copy()
        self._upper = robot.limits.upper.copy()
        self._left = robot.T_world_dhbase.inverse().homogeneous
        self._right = robot.T_tool0_tcp.inverse().homogeneous
        self._K = _flange_map(robot)  # the same T_base_tool0 as solve_all

    def solve_all(self, T_world_tcp: np.ndarray | pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        """All 8 branches, see :func:`solve_all`: (Q (N, 8, 6), valid (N, 8))."""
        return solve_all(self.robot, T_world_tcp)

    def solve_batch(
        self, T_targets: np.ndarray, q_ref: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Closest solution for each of N tcp poses (N, 4, 4) to q_ref ((6,) or (N, 6), rad).

        Returns (q (N, 6) rad, zeros where unreachable; ok (N,) bool).
        Raises ValueError on bad poses or a bad / out-of-limits q_ref.
        """
        M = _as_pose_batch(T_targets, "T_targets")
        N = M.shape[0]
        ref = _as_q_batch(q_ref, N, "q_ref")
        out = (ref < self._lower - 1e-9) | (ref > self._upper + 1e-9)
        if out.any():
            i, j = np.argwhere(out)[0]
            raise ValueError(
                f"q_ref: row {i}, joint {j} = {ref[i, j]:.4f} rad is outside its limits"
            )
        shared = np.asarray(q_ref, dtype=float) if np.ndim(q_ref) == 1 else ref
        return self._closest_flange(self._K @ M.reshape(N, 16).T, shared)

    def _closest_flange(self, E: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest valid branch for flange poses E (12, N) (see :func:`_branches`) to ref, of
        shape (6,) (the same for every pose) or (N, 6) (rad, validated).

        Equivalent to :func:`select_closest` on the verified :func:`solve_all_base_tool0`, but
        only the selected branch of each pose is checked, by forward kinematics and against the
        joint limits: where it fails (rare), the pose is solved again through the verified
        path.
        """
        N = E.shape[1]
        q = np.zeros((N, 6))
        ok = np.zeros(N, dtype=bool)
        lo, hi = self._lower.tolist(), self._upper.tolist()
        shared_ref = ref.ndim == 1
        ref_rows = ref.tolist() if shared_ref else np.ascontiguousarray(ref.T)
        ref = np.broadcast_to(ref, (N, 6))
        retry = []
        for s in _chunks(N):
            Es = E[:, s]
            n = Es.shape[1]
            r = ref_rows if shared_ref else ref_rows[:, s]
            *qb, valid = _branches(Es, r[5])
            near = [_nearest_equivalent(qb[j], r[j], lo[j], hi[j]) for j in range(6)]
            C, cost = zip(*near, strict=True)
            total = ((cost[0] + cost[4]) + cost[5]) + cost[1] + cost[2] + cost[3]
            total = np.where(valid, total, np.inf).reshape(N_BRANCHES, n)
            best = np.argmin(total, axis=0)
            col = np.arange(n)
            found = total.reshape(-1).take(best * n + col) < np.inf
            # q1 depends on the shoulder sign only, q5 and q6 on shoulder and wrist.
            sel = [
                Cj.reshape(-1).take((best >> shift) * n + col)
                for Cj, shift in zip(C, (2, 0, 0, 0, 1, 1), strict=True)
            ]
            good = found & _reproduces(sel, Es)
            for j in range(6):
                good &= (sel[j] >= lo[j]) & (sel[j] <= hi[j])
            for j in range(6):
                q[s, j] = np.where(good, sel[j], 0.0)
            ok[s] = good
            retry.append(s.start + np.flatnonzero(found & ~good))
        idx = np.concatenate(retry) if retry else np.zeros(0, dtype=int)
        if idx.size:
            Qf, vf = solve_all_base_tool0(_poses(E[:, idx]), ref[idx, 5])
            q[idx], ok[idx] = select_closest(Qf, vf, ref[idx], self._lower, self._upper)
        return q, ok

    def solve(self, T_target: pin.SE3 | np.ndarray, q_init: np.ndarray) -> IKResult:
        """Valid solution closest to q_init (6,) for the tcp pose T_target (world)."""
        target = as_target(T_target)
        q0 = as_configuration(q_init, self.robot, "q_init")
        return self._closest(target, q0)

    def step(self, T_target: pin.SE3 | np.ndarray, q_current: np.ndarray, dt: float) -> IKResult:
        """Valid solution closest to q_current (path tracking); dt (s) must be positive."""
        target = as_target(T_target)
        q0 = as_configuration(q_current, self.robot, "q_current")
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt: expected a positive finite period, got {dt}")
        return self._closest(target, q0)

    def _closest(self, target: pin.SE3, q0: np.ndarray) -> IKResult:
        M = _as_pose_batch(target)
        q, ok = self._closest_flange(self._K @ M.reshape(1, 16).T, q0)
        q_out = q[0] if ok[0] else q0.copy()
        pe, re = pose_error(self.robot.fk(q_out), target)
        return IKResult(q=q_out, success=bool(ok[0]), iterations=0, pos_err=pe, rot_err=re)
