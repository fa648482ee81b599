import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from qpcastle.model import RobotModel  # noqa: E402


@pytest.fixture(scope="session")
def robot() -> RobotModel:
    return RobotModel()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)
