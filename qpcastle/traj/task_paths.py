"""The task's tcp paths, built from the primitives of :mod:`qpcastle.traj.paths`: a polyline
through waypoints, the vertical approach to and retreat from a grasp pose, and the transfer
between two grasp poses, a Bézier curve whose control points keep the wrist centre out of the
shoulder keep-out (world frame, metres, radians)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..ik.settings import KeepoutSettings
from ..model.robot import RobotModel
from .paths import BezierPath, CompositePath, LinePath, as_pose

__all__ = ["approach_path", "polyline_path", "retreat_path", "transfer_path"]


# -- factories ------------------------------------------------------------------------------
def polyline_path(waypoints: Sequence[pin.SE3 | np.ndarray]) -> CompositePath:
    """Lines through the waypoints ``T_world_tcp`` (at least two).

    Raises:
        ValueError: fewer than two waypoints, a bad pose, or two consecutive equal waypoints
            (a repeated point: "zero-length line", naming the index).
    """
    if len(waypoints) < 2:
        raise ValueError(f"polyline: needs at least two waypoints, got {len(waypoints)}")
    lines = []
    for k in range(len(waypoints) - 1):
        try:
            lines.append(LinePath(waypoints[k], waypoints[k + 1]))
        except ValueError as exc:
            raise ValueError(f"polyline: waypoints {k} -> {k + 1}: {exc}") from None
    return CompositePath(lines)


def _lifted(T: pin.SE3 | np.ndarray, height: float, name: str) -> tuple[pin.SE3, pin.SE3]:
    if not (np.isfinite(height) and height > 0.0):
        raise ValueError(f"{name}: height must be positive (m), got {height}")
    P = as_pose(T, f"{name} grasp pose")
    return P, pin.SE3(P.rotation, P.translation + np.array([0.0, 0.0, float(height)]))


def approach_path(T_grasp: pin.SE3 | np.ndarray, height: float) -> LinePath:
    """Vertical approach (or landing): a line from ``T_grasp`` lifted by ``height`` (m) along
    world z down to ``T_grasp``, at constant orientation."""
    P, above = _lifted(T_grasp, height, "approach")
    return LinePath(above, P)


def retreat_path(T_grasp: pin.SE3 | np.ndarray, height: float) -> LinePath:
    """Vertical retreat: a line from ``T_grasp`` up by ``height`` (m) along world z."""
    P, above = _lifted(T_grasp, height, "retreat")
    return LinePath(P, above)


def _wrist_centre_offset(robot: RobotModel) -> np.ndarray:
    """Wrist centre (origin of the wrist-3 joint frame) in the tcp frame (m)."""
    f = robot.model.frames[robot.tcp_id]
    if f.parentJoint != robot.wrist_centre_joint:
        raise ValueError("transfer_path: the tcp frame must hang on the wrist-3 joint")
    return f.placement.inverse().translation.copy()


def _wrist_radii(poses: np.ndarray, offset: np.ndarray, o: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Distances (m) of the wrist centres of tcp poses (M, 4, 4) from the axis (o, unit a)."""
    wc = poses[:, :3, 3] + poses[:, :3, :3] @ offset
    r = wc - o
    return np.linalg.norm(r - (r @ a)[:, None] * a, axis=1)


def transfer_path(
    robot: RobotModel,
    T0: pin.SE3 | np.ndarray,
    T1: pin.SE3 | np.ndarray,
    lift: float = 0.25,
    r_keepout: float | None = None,
    margin: float = 0.05,
    rise: float = 0.0,
    land: float = 0.0,
    eased: bool = False,
) -> BezierPath | CompositePath:
    r"""A long move from T0 to T1 (``T_world_tcp``) as a Bézier curve that keeps the wrist
    centre out of the shoulder keep-out; with ``rise`` or ``land``, between vertical lines.

    Near its end the cubic (below) lands at p1 with a horizontal offset of about
    D z^2 / (3 lift^2) at height z above it (D: the horizontal distance travelled), while the
    slerp still turns the tcp: with a 0.08 m lift over 0.6 m, 12 mm over the last 20 mm.  A
    held block whose cells take the studs below (19.5 mm tall) must come down straight:
    ``land`` (m) ends the move with a vertical line of that length at T1's orientation, and
    ``rise`` starts it with one at T0's (a block lifted off studs comes straight up).  Both
    lines are tangent-continuous with the curve, whose orientation is then ``eased``: it
    turns at zero rate where it meets them.

    Control points: p0, p0 + lift e_z, [via points], p1 + lift e_z, p1 (e_z world up), so that
    the curve leaves p0 and lands on p1 vertically (tangent-continuous with
    :func:`retreat_path` / :func:`approach_path` lines) and never dips below the lower end.
    The wrist centre of every pose is computed exactly from the tcp pose (fixed tcp offset on
    the wrist-3 joint) and measured from the joint-1 axis.  If the plain cubic (no via points)
    brings it within r_safe = ``r_keepout`` + ``margin`` / 2 of the axis, via points are added on
    an arc of radius R around the axis, on the side where the straight move passes (the
    shorter way round; if it passes through the axis, the side of the table centre), at
    heights interpolated between the lifted ends; R grows from r_keepout + margin by 10 % until
    every sample passes.

    Guarantee (by sampling at 5 mm / 0.05 rad): every wrist centre is at least
    min(r_keepout + margin/2, its distance at either end) from the axis.

    Args:
        robot: gives the shoulder axis, the tcp offset and the table (tie-break side).
        lift: height (m) of the lifted control points above the ends, >= 0.
        r_keepout: keep-out radius (m); default the IK's shoulder keep-out
            (:class:`qpcastle.ik.KeepoutSettings`, 0.15 m; pass the configured value).
        margin: clearance (m) added to r_keepout for the via points, > 0.
        rise, land: lengths (m, >= 0) of the vertical lines at the start and the end.
        eased: the curve's orientation starts and ends turning at zero rate (with ``rise``
            or ``land``, always).

    Raises:
        ValueError: bad poses or arguments, an end whose wrist centre is inside the keep-out,
            or no curve found within R <= 3 (r_keepout + margin).
    """
    P0, P1 = as_pose(T0, "transfer start pose"), as_pose(T1, "transfer end pose")
    for name, v in (("rise", rise), ("land", land)):
        if not (np.isfinite(v) and v >= 0.0):
            raise ValueError(f"transfer_path: {name} must be a non-negative length (m), got {v}")
    if rise > 0.0 or land > 0.0:
        up = [retreat_path(P0, rise)] if rise > 0.0 else []
        down = [approach_path(P1, land)] if land > 0.0 else []
        top0 = up[0].end if up else P0
        top1 = down[0].start if down else P1
        curve = transfer_path(robot, top0, top1, lift, r_keepout, margin, eased=True)
        return CompositePath([*up, curve, *down])
    r_keep = KeepoutSettings().r_shoulder if r_keepout is None else r_keepout
    if not (np.isfinite(lift) and lift >= 0.0):
        raise ValueError(f"transfer_path: lift must be a non-negative length (m), got {lift}")
    for name, v in (("r_keepout", r_keep), ("margin", margin)):
        if not (np.isfinite(v) and v > 0.0):
            raise ValueError(f"transfer_path: {name} must be a positive length (m), got {v}")
    offset = _wrist_centre_offset(robot)
    o, a = robot.shoulder_axis
    ends = np.stack([P0.homogeneous, P1.homogeneous])
    rho_ends = _wrist_radii(ends, offset, o, a)
    for name, rho in zip(("start", "end"), rho_ends, strict=True):
        if rho < r_keep:
            raise ValueError(
                f"transfer_path: {name} pose puts the wrist centre {rho:.3f} m from the shoulder "
                f"axis, inside the {r_keep:.3f} m keep-out"
            )
    r_req = min(r_keep + 0.5 * margin, float(rho_ends.min())) - 1e-9

    ez = np.array([0.0, 0.0, float(lift)])
    A, B = P0.translation + ez, P1.translation + ez

    def ok(path: BezierPath) -> bool:
        _, poses = path.sample(0.005, 0.05, 0.1)
        return bool(_wrist_radii(poses, offset, o, a).min() >= r_req)

    plain = BezierPath(P0, P1, np.stack([A, B]), eased)
    if ok(plain):
        return plain

    # Plane of the radial geometry: orthonormal e1, e2 perpendicular to the axis.
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)

    def planar(x: np.ndarray) -> np.ndarray:
        r = x - o
        return np.array([r @ e1, r @ e2])

    a2, b2 = planar(A), planar(B)
    d = b2 - a2
    t = float(np.clip(-(a2 @ d) / (d @ d), 0.0, 1.0)) if d @ d > 1e-18 else 0.0
    c = a2 + t * d
    if np.linalg.norm(c) > 1e-6:
        side = c / np.linalg.norm(c)
    else:  # the straight move passes through the axis: go round on the table centre's side
        side = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-12)
        if side @ planar(robot.workcell.table.center) < 0.0:
            side = -side
    phi_a, phi_b = np.arctan2(a2[1], a2[0]), np.arctan2(b2[1], b2[0])
    dphi = float(np.angle(np.exp(1j * (phi_b - phi_a))))
    phi_side = np.arctan2(side[1], side[0])
    if np.cos(phi_a + 0.5 * dphi - phi_side) < 0.0:  # the other way round
        dphi -= 2.0 * np.pi * (1.0 if dphi > 0.0 else -1.0)
    n_via = max(2, int(np.ceil(abs(dphi) / (np.pi / 4))))
    fr = np.arange(1, n_via + 1) / (n_via + 1)
    phis = phi_a + fr * dphi
    axial = ((1.0 - fr) * ((A - o) @ a) + fr * ((B - o) @ a))[:, None]
    radial_dir = np.cos(phis)[:, None] * e1 + np.sin(phis)[:, None] * e2

    R = r_keep + margin
    while R <= 3.0 * (r_keep + margin):
        via = o + axial * a + R * radial_dir
        path = BezierPath(P0, P1, np.vstack([A, via, B]), eased)
        if ok(path):
            return path
        R *= 1.1
    raise ValueError(
        f"transfer_path: found no Bézier curve keeping the wrist centre {r_req:.3f} m from the "
        f"shoulder axis (via radius up to {3.0 * (r_keep + margin):.3f} m)"
    )
