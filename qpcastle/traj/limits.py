"""Joint kinematic limits for time parameterisation: velocity, acceleration and jerk per joint."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.robot import RobotModel, RobotSettings

__all__ = ["KinematicLimits"]


@dataclass(frozen=True)
class KinematicLimits:
    """Per-joint limits, each of shape (6,): velocity (rad/s), acceleration (rad/s^2),
    jerk (rad/s^3), and the position range [lower, upper] (rad).

    Raises:
        ValueError: a limit that is not finite and strictly positive, or a wrong shape.
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        for name in ("velocity", "acceleration", "jerk", "lower", "upper"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (6,):
                raise ValueError(f"{name} limit: expected shape (6,), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} limit: must be finite, got {arr}")
            if name in ("velocity", "acceleration", "jerk") and np.any(arr <= 0.0):
                raise ValueError(f"{name} limit: must be strictly positive, got {arr}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if np.any(self.lower >= self.upper):
            raise ValueError("position limits: lower must be below upper for every joint")

    @classmethod
    def from_robot(
        cls,
        robot: RobotModel,
        settings: RobotSettings | None = None,
        acceleration: float | np.ndarray | None = None,
        jerk: float | np.ndarray | None = None,
    ) -> KinematicLimits:
        """Velocity and position limits from the URDF; acceleration and jerk from the robot
        settings (``config/robot.yaml``) unless given."""
        s = settings if settings is not None else RobotSettings()
        acc = np.broadcast_to(s.acceleration_limit if acceleration is None else acceleration, (6,))
        jrk = np.broadcast_to(s.jerk_limit if jerk is None else jerk, (6,))
        return cls(
            velocity=robot.limits.velocity.copy(),
            acceleration=np.array(acc, dtype=float),
            jerk=np.array(jrk, dtype=float),
            lower=robot.limits.lower.copy(),
            upper=robot.limits.upper.copy(),
        )

    def scaled(self, velocity: float = 1.0, acceleration: float = 1.0, jerk: float = 1.0):
        """A copy with each limit multiplied by a factor (e.g. a safety margin)."""
        return KinematicLimits(
            self.velocity * velocity,
            self.acceleration * acceleration,
            self.jerk * jerk,
            self.lower,
            self.upper,
        )
