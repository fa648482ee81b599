"""The fixed set of Cartesian paths of the IK tracking benchmark.

Each path is a list of tcp poses in the world sampled at the control rate (a Cartesian speed of
``speed`` m/s and ``omega`` rad/s, whichever is slower), built from straight segments with slerp
orientation (``R(s) = R0 exp(s log(R0^T R1))``).  Five families, fixed seed:

- ``transfer``: vertical grasp poses across the table, far from the shoulder axis;
- ``tilt``: approach and landing with the tool tilting to 45 degrees (the re-orientation move);
- ``shoulder``: lines through the 0.15 m shoulder zone (the wrist centre would enter it);
- ``wrist``: in and out of the neighbourhood of sin q5 = 0 (some inside the keep-out);
- ``elbow``: in and out of the neighbourhood of sin q3 = 0 (some inside the keep-out).

The first two families and the 'near but outside' members of the last two are feasible under
the keep-outs; the rest cross a zone, so an IK that respects the zones must leave the path.
Every path starts at a configuration 0.2 m or more from the shoulder axis, 0.3 or more in
|sin q5| and |sin q3|, and, given ``clearance`` (the arm's distance from the table and the box,
m), at least ``min_clearance`` clear: a start in contact is no tracking problem at all.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from qpcastle.traj.paths import grasp_pose
from qpcastle.traj.task_paths import polyline_path

__all__ = ["TrackingPath", "make_paths", "Q_HOME"]

#: A home configuration over the table, tool pointing down (rad).
Q_HOME = np.array([0.0, -1.2, 1.6, -1.0, -1.5708, 0.0])


@dataclass(frozen=True)
class TrackingPath:
    name: str
    family: str
    poses: list  # list[pin.SE3], T_world_tcp at the control rate
    q_start: np.ndarray  # (6,) a configuration at poses[0], outside every keep-out


def _grasp(p: np.ndarray, yaw: float, tilt: float = 0.0) -> pin.SE3:
    """A table-top grasp at ``p`` (tcp z down, closing axis at ``yaw``), tilted by ``tilt``
    about the closing axis (rad)."""
    return grasp_pose(*p, yaw) * pin.SE3(pin.rpy.rpyToMatrix(tilt, 0.0, 0.0), np.zeros(3))


def _control_rate_poses(waypoints: list, dt: float, speed: float, omega: float) -> list:
    """The polyline through ``waypoints`` sampled at the control rate: ``speed`` m/s and
    ``omega`` rad/s, whichever is slower, over each segment."""
    _, poses = polyline_path(waypoints).sample(speed * dt, omega * dt)
    return [pin.SE3(T) for T in poses]


def make_paths(
    robot,
    analytic,
    n_per_family: int = 10,
    seed: int = 7,
    dt: float = 0.002,
    speed: float = 0.25,
    omega: float = 1.0,
    clearance: Callable[[np.ndarray], float] | None = None,
    min_clearance: float = 0.0,
) -> list[TrackingPath]:
    """The benchmark's paths: ``n_per_family`` of each family (5 families), each starting
    ``min_clearance`` (m) or more clear of the table and the box by ``clearance`` (if given)."""
    rng = np.random.default_rng(seed)
    top = robot.workcell.table.top_z
    axis = np.array(robot.shoulder_axis[0][:2])
    paths: list[TrackingPath] = []

    def start_q(T: pin.SE3, q_ref: np.ndarray = Q_HOME) -> np.ndarray | None:
        Q, valid = analytic.solve_all(T.homogeneous)
        best, best_d = None, np.inf
        for q, ok in zip(Q[0], valid[0], strict=True):
            if not ok:
                continue
            m = robot.singularity_measures(q)
            if robot.shoulder_distance(q) < 0.2 or abs(m.wrist) < 0.3 or abs(m.elbow) < 0.3:
                continue
            if not clear(q):
                continue
            d = np.linalg.norm(np.angle(np.exp(1j * (q - q_ref))))
            if d < best_d:
                best, best_d = q, d
        return best

    def clear(q: np.ndarray) -> bool:
        return clearance is None or clearance(q) >= min_clearance

    def table_point(r_min: float) -> np.ndarray:
        while True:
            p = rng.uniform([0.08, 0.25], [0.92, 0.74])
            if np.linalg.norm(p - axis) >= r_min:
                return p

    def add(name, family, waypoints, q0=None):
        q0 = start_q(waypoints[0]) if q0 is None else q0
        if q0 is None:
            return False
        paths.append(
            TrackingPath(name, family, _control_rate_poses(waypoints, dt, speed, omega), q0)
        )
        return True

    # transfer: two far points, the segment staying 0.3 m from the axis
    k = 0
    while k < n_per_family:
        a, b = table_point(0.33), table_point(0.33)
        t = np.clip(np.dot(axis - a, b - a) / max(np.dot(b - a, b - a), 1e-12), 0, 1)
        if np.linalg.norm(a + t * (b - a) - axis) < 0.30 or np.linalg.norm(b - a) < 0.2:
            continue
        z = top + rng.uniform(0.03, 0.25, size=2)
        ya, yb = rng.uniform(-np.pi / 2, np.pi / 2, size=2)
        wp = [
            _grasp(np.r_[a, z[0]], ya),
            _grasp(np.r_[b, z[1]], yb),
        ]
        k += add(f"transfer_{k}", "transfer", wp)
    # tilt: descend while tilting to 45 degrees, then back up
    k = 0
    while k < n_per_family:
        a = table_point(0.35)
        yaw = rng.uniform(-np.pi / 2, np.pi / 2)
        z0, z1 = top + 0.20, top + 0.05
        wp = [
            _grasp(np.r_[a, z0], yaw),
            _grasp(np.r_[a, z1], yaw, np.deg2rad(45.0)),
            _grasp(np.r_[a, z0], yaw),
        ]
        k += add(f"tilt_{k}", "tilt", wp)
    # shoulder: lines passing within 0.0-0.12 m of the axis
    k = 0
    while k < n_per_family:
        ang = rng.uniform(0, 2 * np.pi)
        u = np.array([np.cos(ang), np.sin(ang)])
        off = rng.uniform(-0.12, 0.12) * np.array([-u[1], u[0]])
        a, b = axis + off - 0.35 * u, axis + off + 0.35 * u
        if not (
            0.05 < a[1] < 0.78 and 0.05 < b[1] < 0.78 and 0.02 < a[0] < 0.98 and 0.02 < b[0] < 0.98
        ):
            continue
        if min(a[1], b[1]) < 0.2:  # keep clear of the electronics box
            continue
        z = top + rng.uniform(0.05, 0.2)
        yaw = rng.uniform(-np.pi / 2, np.pi / 2)
        wp = [_grasp(np.r_[a, z], yaw), _grasp(np.r_[b, z], yaw)]
        k += add(f"shoulder_{k}", "shoulder", wp)
    # wrist / elbow: through a configuration with |sin q| small, in and out again
    for family, joint in (("wrist", 4), ("elbow", 2)):
        k = 0
        closest = np.linspace(0.02, 0.3, n_per_family)
        while k < n_per_family:
            q_mid = Q_HOME + rng.uniform(-0.5, 0.5, size=6)
            q_mid[joint] = closest[k] * (1 if family == "wrist" else rng.choice([-1, 1]))
            if family == "wrist":
                q_mid[joint] *= np.sign(Q_HOME[joint])
            q_a, q_b = q_mid.copy(), q_mid.copy()
            q_a[joint] += 0.6 * np.sign(q_mid[joint])
            q_b[joint] += 0.6 * np.sign(q_mid[joint])
            q_a[0] -= 0.3
            q_b[0] += 0.3
            ok = True
            for q in (q_a, q_mid, q_b):
                T = robot.fk(q)
                if T.translation[2] < top + 0.08 or robot.wrist_centre(q)[2] < top + 0.15:
                    ok = False
                if T.translation[1] < 0.25 and T.translation[2] < 1.1:
                    ok = False
                if (
                    robot.shoulder_distance(q) < 0.25
                    or abs(np.sin(q[2 if joint == 4 else 4])) < 0.3
                ):
                    ok = False
            if not ok or not clear(q_a):
                continue
            wp = [robot.fk(q_a), robot.fk(q_mid), robot.fk(q_b)]
            paths.append(
                TrackingPath(
                    f"{family}_{k}", family, _control_rate_poses(wp, dt, speed, omega), q_a
                )
            )
            k += 1
    return paths
