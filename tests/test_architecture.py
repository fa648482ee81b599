"""The import arrows between the packages, read from the source with ``ast`` (every import
statement anywhere in a module, relative ones resolved), and the camera frames that reach the
supervisor: a :class:`qpcastle.cell.Frame` without ground truth."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import qpcastle

ROOT = Path(qpcastle.__file__).resolve().parent


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Absolute names of everything ``path`` imports: ``import a.b`` gives ``a.b``;
    ``from m import x`` gives ``m`` and ``m.x`` (``x`` may be a submodule)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                if node.level - 1 >= len(base):
                    raise AssertionError(f"{path}: relative import beyond the top package")
                base = base[: len(base) - (node.level - 1)]
                if node.module:
                    base += node.module.split(".")
                mod = ".".join(base)
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names if a.name != "*")
    return out


MODULES = {_module_name(p): _imports(p) for p in sorted(ROOT.rglob("*.py"))}


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _ours(name: str) -> bool:
    return _within(name, "qpcastle")


def _violations(package: str, bad) -> list[str]:
    return sorted(
        f"{mod} imports {imp}"
        for mod, imps in MODULES.items()
        if _within(mod, package)
        for imp in imps
        if _ours(imp) and bad(imp)
    )


def test_import_resolution_sees_the_packages():
    assert {"qpcastle.cell", "qpcastle.cell.frame", "qpcastle.sim.robot_io"} <= MODULES.keys()
    # relative imports come out absolute
    assert "qpcastle.cell" in MODULES["qpcastle.sim.robot_io"]
    assert "qpcastle.traj.trajectory" in MODULES["qpcastle.cell.protocols"]
    assert "qpcastle.model.dh" in MODULES["qpcastle.model"]


def test_cell_imports_only_the_trajectory():
    allowed = ("qpcastle.cell", "qpcastle.traj.trajectory")
    assert _violations("qpcastle.cell", lambda i: not any(_within(i, a) for a in allowed)) == []


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [
        ("qpcastle.supervisor", ("qpcastle.sim", "qpcastle.eval", "qpcastle.record")),
        ("qpcastle.sim", ("qpcastle.supervisor", "qpcastle.eval", "qpcastle.record")),
        ("qpcastle.record", ("qpcastle.supervisor", "qpcastle.eval")),
        ("qpcastle.perception", ("qpcastle.supervisor", "qpcastle.record")),
    ],
)
def test_forbidden_arrows(package, forbidden):
    assert _violations(package, lambda i: any(_within(i, f) for f in forbidden)) == []


def test_model_imports_nothing_else_of_ours():
    assert _violations("qpcastle.model", lambda i: not _within(i, "qpcastle.model")) == []


def test_sim_camera_frames_carry_no_ground_truth(robot):
    from qpcastle.cell import CameraInterface, Frame
    from qpcastle.sim import World
    from qpcastle.sim.robot_io import SimCamera

    world = World(robot)
    cam: CameraInterface = SimCamera(world, width=64, height=48, seed=1)
    try:
        frame = cam.capture()
    finally:
        cam.close()
    assert type(frame) is Frame
    assert not hasattr(frame, "segmentation")
    assert frame.rgb.shape == (48, 64, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (48, 64) and frame.depth.dtype == np.float32
    assert (frame.intrinsics.width, frame.intrinsics.height) == (64, 48)
    assert frame.time == world.time
    assert np.isfinite(frame.depth).any()


def test_the_architecture_page_draws_the_state_machine_the_supervisor_runs():
    """docs/architecture.md holds the graph `python -m qpcastle graph` draws from the table
    the supervisor runs (regenerate the page's block when the table changes)."""
    from pathlib import Path

    from qpcastle.supervisor.states import mermaid

    page = (Path(__file__).parents[1] / "docs" / "architecture.md").read_text()
    assert "```mermaid\n" + mermaid() + "```" in page
