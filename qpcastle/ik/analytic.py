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
then checked by forward kinematics: a branch is ``valid`` only if it reproduces the flange pose
within ``1e-9`` (position norm in m, Frobenius norm of the rotation difference), so ``valid`` is
a guarantee.  Joint values are wrapped to (-pi, pi], which lies inside every UR5 joint range.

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


def wrap_to_pi(q: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi] (any shape)."""
    return np.pi - np.mod(np.pi - np.asarray(q, dtype=float), _TWO_PI)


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
    finite = np.isfinite(M).all(axis=(1, 2))
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise ValueError(f"{name}: pose {i} contains NaN or infinite entries")
    row_err = np.abs(M[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    if (row_err > _ORTHO_TOL).any():
        i = int(np.flatnonzero(row_err > _ORTHO_TOL)[0])
        raise ValueError(f"{name}: pose {i}: last row must be [0, 0, 0, 1], got {M[i, 3]}")
    R = M[:, :3, :3]
    ortho = np.abs(np.matmul(R.transpose(0, 2, 1), R) - np.eye(3)).max(axis=(1, 2))
    if (ortho > _ORTHO_TOL).any():
        i = int(np.flatnonzero(ortho > _ORTHO_TOL)[0])
        raise ValueError(
            f"{name}: pose {i}: rotation is not orthonormal (|R^T R - I| = {ortho[i]:.2e})"
        )
    det = np.einsum("ni,ni->n", np.cross(R[:, :, 0], R[:, :, 1]), R[:, :, 2])
    if (det < 0).any():
        i = int(np.flatnonzero(det < 0)[0])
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
def _fk_base_tool0(Q: np.ndarray) -> np.ndarray:
    """DH forward kinematics ``T_base_tool0`` (..., 4, 4) of Q (..., 6), written out.

    The same chain as :func:`qpcastle.model.dh.fk_base_tool0` with the products expanded
    (joints 2-4 are parallel: only q2, q2 + q3 and q2 + q3 + q4 appear); about ten times faster
    on large batches.
    """
    q1, q2, q3, q4, q5, q6 = np.moveaxis(np.asarray(Q, dtype=float), -1, 0)
    c1, s1 = np.cos(q1), np.sin(q1)
    q23 = q2 + q3
    q234 = q23 + q4
    c234, s234 = np.cos(q234), np.sin(q234)
    c5, s5 = np.cos(q5), np.sin(q5)
    c6, s6 = np.cos(q6), np.sin(q6)
    # x4 = (c234 c1, c234 s1, s234); z1 = y4 = (s1, -c1, 0); z4 = (s234 c1, s234 s1, -c234).
    x5 = (c5 * c234 * c1 + s5 * s1, c5 * c234 * s1 - s5 * c1, c5 * s234)
    y5 = (-s234 * c1, -s234 * s1, c234)
    z5 = (-s5 * c234 * c1 + c5 * s1, -s5 * c234 * s1 - c5 * c1, -s5 * s234)
    u = _A2 * np.cos(q2) + _A3 * np.cos(q23)  # along x1
    v = _A2 * np.sin(q2) + _A3 * np.sin(q23)  # along the base z axis
    T = np.zeros(q1.shape + (4, 4))
    for k in range(3):
        T[..., k, 0] = c6 * x5[k] + s6 * y5[k]
        T[..., k, 1] = c6 * y5[k] - s6 * x5[k]
        T[..., k, 2] = z5[k]
    T[..., 0, 3] = u * c1 + _D4 * s1 + _D5 * s234 * c1 + _D6 * z5[0]
    T[..., 1, 3] = u * s1 - _D4 * c1 + _D5 * s234 * s1 + _D6 * z5[1]
    T[..., 2, 3] = _D1 + v - _D5 * c234 + _D6 * z5[2]
    T[..., 3, 3] = 1.0
    return T


# -- the closed form ---------------------------------------------------------------------------
def solve_all_base_tool0(
    T_base_tool0: np.ndarray, q6_ref: float | np.ndarray = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """All 8 DH IK branches for flange poses ``T_base_tool0`` of shape (N, 4, 4) (not validated).

    q6_ref: q6 (rad) used at the wrist singularity, a scalar or shape (N,).
    Returns (Q, valid): Q of shape (N, 8, 6) (rad, wrapped to (-pi, pi], 0.0 where invalid),
    valid of shape (N, 8) bool.
    """
    T = np.asarray(T_base_tool0, dtype=float)
    N = T.shape[0]
    q6_ref = np.broadcast_to(np.asarray(q6_ref, dtype=float), (N,))
    nx, ny, nz = T[:, 0, 0, None], T[:, 1, 0, None], T[:, 2, 0, None]  # (N, 1)
    ox, oy, oz = T[:, 0, 1, None], T[:, 1, 1, None], T[:, 2, 1, None]
    ax, ay, az = T[:, 0, 2, None], T[:, 1, 2, None], T[:, 2, 2, None]
    wx = T[:, 0, 3, None] - _D6 * ax  # wrist point p05
    wy = T[:, 1, 3, None] - _D6 * ay
    wz = T[:, 2, 3, None] - _D6 * az

    # 1. Shoulder, shape (N, 2) over i_shoulder.
    r = np.hypot(wx, wy)
    ratio = np.where(r > 0.0, _D4 / np.where(r > 0.0, r, 1.0), np.inf)
    ok1 = ratio <= 1.0 + _ACOS_SLACK
    phi = np.arccos(np.minimum(ratio, 1.0))
    q1 = np.arctan2(wy, wx) + 0.5 * np.pi + np.array([1.0, -1.0]) * phi
    c1, s1 = np.cos(q1), np.sin(q1)
    nz1, oz1, az1 = nx * s1 - ny * c1, ox * s1 - oy * c1, ax * s1 - ay * c1
    nx1, ox1, ax1 = nx * c1 + ny * s1, ox * c1 + oy * s1, ax * c1 + ay * s1
    wx1 = wx * c1 + wy * s1
    wy1 = np.broadcast_to(wz - _D1, q1.shape)

    # 2./3. Wrist, shape (N, 2, 2) over (i_shoulder, i_wrist).
    sgn5 = np.array([1.0, -1.0])
    s5abs = np.hypot(nz1, oz1)
    s5 = s5abs[..., None] * sgn5
    c5 = np.broadcast_to(az1[..., None], s5.shape)
    q5 = np.arctan2(s5, c5)
    q6 = np.arctan2(-oz1[..., None] * sgn5, nz1[..., None] * sgn5)
    singular = s5abs < _WRIST_EPS  # (N, 2)
    if singular.any():
        q6_free = _free_q6(q6_ref[:, None], nx1, nz, ox1, oz, wx1, wy1)  # (N, 2)
        q6 = np.where(singular[..., None], q6_free[..., None], q6)
    c6, s6 = np.cos(q6), np.sin(q6)
    e = (..., None)  # broadcast an (N, 2) quantity over i_wrist
    # x4 = c5 x5 - s5 a: its components along x1 and y1 (the base z axis).
    c234 = c5 * (c6 * nx1[e] - s6 * ox1[e]) - s5 * ax1[e]
    s234 = c5 * (c6 * nz[e] - s6 * oz[e]) - s5 * az[e]
    q234 = np.arctan2(s234, c234)
    # Wrist-1 point p04 = p05 + d5 y5 in the plane of the parallel joints.
    X = wx1[e] + _D5 * (s6 * nx1[e] + c6 * ox1[e])
    Y = wy1[e] + _D5 * (s6 * nz[e] + c6 * oz[e])

    # 4. Elbow, shape (N, 2, 2, 2) over (i_shoulder, i_wrist, i_elbow).
    c3 = (X * X + Y * Y - _A2 * _A2 - _A3 * _A3) / (2.0 * _A2 * _A3)
    ok3 = np.abs(c3) <= 1.0 + _ACOS_SLACK
    c3 = np.clip(c3, -1.0, 1.0)
    s3 = np.sqrt(np.maximum(1.0 - c3 * c3, 0.0))[..., None] * np.array([1.0, -1.0])
    c3 = np.broadcast_to(c3[..., None], s3.shape)
    q3 = np.arctan2(s3, c3)
    q2 = np.arctan2(Y, X)[..., None] - np.arctan2(_A3 * s3, _A2 + _A3 * c3)
    q4 = q234[..., None] - q2 - q3

    shape = (N, 2, 2, 2)
    Q = np.empty(shape + (6,))
    Q[..., 0] = q1[:, :, None, None]
    Q[..., 1] = q2
    Q[..., 2] = q3
    Q[..., 3] = q4
    Q[..., 4] = q5[..., None]
    Q[..., 5] = q6[..., None]
    Q = wrap_to_pi(Q.reshape(N, N_BRANCHES, 6))
    valid = np.broadcast_to(ok1[:, :, None, None] & ok3[..., None], shape).reshape(N, N_BRANCHES)

    # FK check of every branch: "valid" guarantees the pose is reproduced.
    dT = _fk_base_tool0(Q) - T[:, None]
    pos2 = np.einsum("nbi,nbi->nb", dT[..., :3, 3], dT[..., :3, 3])
    rot2 = np.einsum("nbij,nbij->nb", dT[..., :3, :3], dT[..., :3, :3])
    valid = valid & (pos2 <= _VERIFY_TOL**2) & (rot2 <= _VERIFY_TOL**2)
    Q[~valid] = 0.0
    return Q, valid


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


def _to_base_tool0(robot: RobotModel, T_world_tcp: np.ndarray) -> np.ndarray:
    """T_base_tool0 = T_world_dhbase^-1 T_world_tcp T_tool0_tcp^-1, shape (N, 4, 4)."""
    left = robot.T_world_dhbase.inverse().homogeneous
    right = robot.T_tool0_tcp.inverse().homogeneous
    return left @ T_world_tcp @ right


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
    C = Q + _TWO_PI * np.round((ref - Q) / _TWO_PI)
    C = np.where(C > upper, C - _TWO_PI, C)
    C = np.where(C < lower, C + _TWO_PI, C)
    inside = ((C >= lower) & (C <= upper)).all(axis=2)
    d = C - ref
    cost = np.where(valid & inside, np.einsum("nbj,nbj->nb", d, d), np.inf)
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
        Q, valid = solve_all_base_tool0(self._left @ M @ self._right, ref[:, 5])
        return select_closest(Q, valid, ref, self._lower, self._upper)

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
        Q, valid = solve_all_base_tool0(self._left @ M @ self._right, q0[5])
        q, ok = select_closest(Q, valid, q0, self._lower, self._upper)
        q_out = q[0] if ok[0] else q0.copy()
        pe, re = pose_error(self.robot.fk(q_out), target)
        return IKResult(q=q_out, success=bool(ok[0]), iterations=0, pos_err=pe, rot_err=re)
