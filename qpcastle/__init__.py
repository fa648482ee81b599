"""qpcastle: motion and perception for a ceiling-mounted UR5 building block castles in MuJoCo."""

import os

# Headless rendering (Mesa EGL) unless the user chose a backend: MuJoCo reads this at import.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
