"""The neutral robot-cell interface: what the supervisor may know of a cell, and what a cell
(the MuJoCo simulator, or drivers for a real UR5 and camera) must provide.

:class:`ArmInterface` and :class:`CameraInterface` are the protocols; :class:`MotionOutcome`
is what executing a trajectory reports; :class:`Frame` is one RGB-D capture (no ground truth)
with its :class:`CameraIntrinsics`.  This package imports numpy, pinocchio and
:mod:`qpcastle.traj.trajectory` only, so the supervisor never depends on the simulator.
"""

from .frame import CameraIntrinsics, Frame
from .outcome import MotionOutcome
from .protocols import ArmInterface, CameraInterface

__all__ = ["ArmInterface", "CameraInterface", "CameraIntrinsics", "Frame", "MotionOutcome"]
