"""Trajectories: Cartesian and joint paths, and timing laws that turn them into joint
trajectories sampled at the control rate."""

from .joint_path import JointPath
from .limits import KinematicLimits
from .trajectory import JointTrajectory

__all__ = ["JointPath", "JointTrajectory", "KinematicLimits"]
