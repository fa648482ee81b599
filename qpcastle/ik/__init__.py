"""Inverse kinematics: three solvers behind one interface (:class:`IKSolver`).

- ``analytic``: closed form, all 8 branches, batched in numpy.
- ``dls``: the seed report's scaled-step / damped-least-squares differential IK
  (``dls_restarts``: damped least squares with restarts on stall, for global solving).
- ``qp``: a mink QP IK with keep-out barriers (shoulder, wrist, elbow) and collision limits.

:func:`make_solver` builds one by name, so configs and benchmarks can swap them.
"""

from __future__ import annotations

from .base import IKResult, IKSolver, as_configuration, as_target, pose_error
from .settings import DLSSettings, IKSettings, KeepoutSettings, QPSettings, load_ik_settings

__all__ = [
    "IKResult",
    "IKSolver",
    "as_configuration",
    "as_target",
    "pose_error",
    "DLSSettings",
    "IKSettings",
    "KeepoutSettings",
    "QPSettings",
    "load_ik_settings",
    "SOLVER_NAMES",
    "make_solver",
]

SOLVER_NAMES = ("analytic", "dls", "dls_restarts", "qp")


def make_solver(name: str, robot, settings: IKSettings | None = None) -> IKSolver:
    """Build the solver called ``name`` (one of :data:`SOLVER_NAMES`) for ``robot``."""
    s = settings if settings is not None else load_ik_settings()
    if name == "analytic":
        from .analytic import AnalyticIK

        return AnalyticIK(robot)
    if name == "dls":
        from .dls import DLSIK

        return DLSIK(robot, s.dls)
    if name == "dls_restarts":
        from .dls import DLSRestartsIK

        return DLSRestartsIK(robot, s.dls)
    if name == "qp":
        from .qp import QPIK

        return QPIK(robot, s.qp, s.keepout)
    raise ValueError(f"unknown IK solver '{name}': expected one of {', '.join(SOLVER_NAMES)}")
