"""Castle designs on their own: the design file, a tiered random generator, the physical
stability check (the design settled alone in MuJoCo and pushed) and a 3-D drawing.

A wiring room like the command line: it imports ``model``, ``sim`` (the physics of a design
alone) and ``supervisor.planner`` (the geometric rules), and only ``cli``, ``run`` (a design
file named by a run) and ``benchmarks`` import it; the supervisor never does.
"""

from .file import DesignFile, load_design, save_design
from .generate import TIERS, generate_design

__all__ = ["DesignFile", "load_design", "save_design", "TIERS", "generate_design"]
