"""The supervisor's motion planner as the tests build it: the configured qp IK, the robot's
kinematic limits and the default trajectory settings, behind a given arm."""

from __future__ import annotations

from qpcastle.ik import load_ik_settings, make_solver
from qpcastle.supervisor.motion import Motion
from qpcastle.traj import KinematicLimits
from qpcastle.traj.settings import load_traj_settings


def qp_motion(robot, arm) -> Motion:
    """:class:`Motion` of ``robot`` behind ``arm`` (an ArmInterface), qp IK."""
    ik = load_ik_settings()
    return Motion(
        robot,
        arm,
        make_solver("qp", robot, ik),
        KinematicLimits.from_robot(robot),
        load_traj_settings(),
        ik.keepout,
    )
