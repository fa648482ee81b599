"""Trajectories: Cartesian and joint paths, and timing laws that turn them into joint
trajectories sampled at the control rate.

Data flows one way: a :class:`CartesianPath` (line, Bézier transfer, composite) is sampled by
arc length and converted to a :class:`JointPath` by an IK solver (:func:`to_joint_path`); a
timing law (:mod:`qpcastle.traj.timing`) turns the JointPath into a :class:`JointTrajectory`.
"""

from .convert import PathInfeasible, to_joint_path
from .joint_path import JointPath
from .limits import KinematicLimits
from .paths import BezierPath, CartesianPath, CompositePath, LinePath, grasp_pose, slerp
from .task_paths import approach_path, polyline_path, retreat_path, transfer_path
from .trajectory import JointTrajectory

__all__ = [
    "BezierPath",
    "CartesianPath",
    "CompositePath",
    "JointPath",
    "JointTrajectory",
    "KinematicLimits",
    "LinePath",
    "PathInfeasible",
    "approach_path",
    "grasp_pose",
    "polyline_path",
    "retreat_path",
    "slerp",
    "to_joint_path",
    "transfer_path",
]
