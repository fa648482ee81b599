"""The 11 block classes: generated geometry against the reference meshes, mass, studs, resting
postures, symmetries, collision pieces, and blocks settling and stacking in MuJoCo."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial import ConvexHull, cKDTree

from qpcastle.model.block_collision import add_block_to_spec, collision_pieces
from qpcastle.model.block_mesh import mass_properties, render_mesh, surface_points
from qpcastle.model.blocks import (
    BLOCK_CLASSES,
    COLLISION_GROUP,
    FACE_NAMES,
    RENDER_GROUP,
    get_block_class,
)

NAMES = list(BLOCK_CLASSES)
MM = 1e-3

# facts.md section 3: x, y, body height, height with studs (mm), number of studs.
FACTS = {
    "X1-Y1-Z2": (31, 31, 37.5, 57, 1),
    "X1-Y2-Z1": (31, 63, 18.5, 38, 2),
    "X1-Y2-Z2": (31, 63, 37.5, 57, 2),
    "X1-Y2-Z2-CHAMFER": (31, 63, 37.5, 57, 1),
    "X1-Y2-Z2-TWINFILLET": (31, 63, 37.5, 57, 1),
    "X1-Y3-Z2": (31, 95, 37.5, 57, 3),
    "X1-Y3-Z2-FILLET": (31, 95, 37.5, 57, 1),
    "X1-Y4-Z1": (31, 127, 18.5, 38, 4),
    "X1-Y4-Z2": (31, 127, 37.5, 57, 4),
    "X2-Y2-Z2": (63, 63, 37.5, 57, 4),
    "X2-Y2-Z2-FILLET": (63, 63, 37.5, 57, 2),
}


def _reference_dir() -> Path | None:
    for d in (
        Path(__file__).parents[2] / "shared/reference/blocks",
        Path("/work/shared/reference/blocks"),
    ):
        if d.is_dir():
            return d
    return None


def _read_stl(path: Path) -> np.ndarray:
    """Triangles (T, 3, 3) of a binary STL file."""
    data = path.read_bytes()
    (n,) = struct.unpack("<I", data[80:84])
    record = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    return np.frombuffer(data[84 : 84 + 50 * n], dtype=record)["v"].astype(float)


def _signed_volume(tris: np.ndarray) -> float:
    return float(np.einsum("ij,ij->i", tris[:, 0], np.cross(tris[:, 1], tris[:, 2])).sum() / 6)


@pytest.mark.parametrize("name", NAMES)
def test_render_mesh_matches_reference_volume_and_bbox(name):
    ref_dir = _reference_dir()
    if ref_dir is None:
        pytest.skip("reference meshes (shared/reference/blocks) not available")
    ref = _read_stl(ref_dir / f"{name}.stl")
    vertices, faces = render_mesh(BLOCK_CLASSES[name])
    ref_volume = _signed_volume(ref)
    volume = _signed_volume(vertices[faces])
    assert volume == pytest.approx(ref_volume, rel=0.02)
    ref_pts = ref.reshape(-1, 3)
    np.testing.assert_allclose(vertices.min(axis=0), ref_pts.min(axis=0), atol=0.3 * MM)
    np.testing.assert_allclose(vertices.max(axis=0), ref_pts.max(axis=0), atol=0.3 * MM)


@pytest.mark.parametrize("name", NAMES)
def test_render_mesh_is_closed_with_outward_normals(name):
    vertices, faces = render_mesh(BLOCK_CLASSES[name])
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    _, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2), "every edge is shared by exactly two faces"
    _, counts = np.unique(directed, axis=0, return_counts=True)
    assert np.all(counts == 1), "neighbouring faces traverse their shared edge in opposite ways"
    assert _signed_volume(vertices[faces]) > 0
    areas = np.linalg.norm(
        np.cross(*(vertices[faces[:, 1:]] - vertices[faces[:, :1]]).transpose(1, 0, 2)), axis=1
    )
    assert areas.min() > 0


def test_sizes_heights_and_stud_counts_follow_the_facts():
    assert set(BLOCK_CLASSES) == set(FACTS)
    for name, (x, y, body, height, n_studs) in FACTS.items():
        block = BLOCK_CLASSES[name]
        np.testing.assert_allclose(block.size, (x * MM, y * MM, body * MM), atol=1e-9)
        assert block.height == pytest.approx(height * MM)
        assert block.studs.shape == (n_studs, 2)
        vertices, _ = render_mesh(block)
        assert vertices[:, 2].max() == pytest.approx(block.height)


def test_stud_positions():
    np.testing.assert_allclose(
        sorted(map(tuple, BLOCK_CLASSES["X1-Y2-Z2"].studs)), [(0, -16 * MM), (0, 16 * MM)]
    )
    np.testing.assert_allclose(
        sorted(map(tuple, BLOCK_CLASSES["X2-Y2-Z2"].studs)),
        [(-16 * MM, -16 * MM), (-16 * MM, 16 * MM), (16 * MM, -16 * MM), (16 * MM, 16 * MM)],
    )
    np.testing.assert_allclose(BLOCK_CLASSES["X1-Y2-Z2-CHAMFER"].studs, [(0, 16 * MM)])
    np.testing.assert_allclose(BLOCK_CLASSES["X1-Y2-Z2-TWINFILLET"].studs, [(0, 0)])
    np.testing.assert_allclose(BLOCK_CLASSES["X1-Y3-Z2-FILLET"].studs, [(0, 32 * MM)])
    np.testing.assert_allclose(
        sorted(map(tuple, BLOCK_CLASSES["X2-Y2-Z2-FILLET"].studs)),
        [(-16 * MM, 16 * MM), (16 * MM, 16 * MM)],
    )


def test_shaped_tops_follow_the_measured_profiles():
    chamfer = BLOCK_CLASSES["X1-Y2-Z2-CHAMFER"].profile
    assert chamfer.z(-31.5 * MM) == pytest.approx(19.0 * MM, abs=0.1 * MM)
    assert chamfer.z(0.5 * MM) == pytest.approx(37.5 * MM)
    twin = BLOCK_CLASSES["X1-Y2-Z2-TWINFILLET"].profile
    assert twin.z(-31.5 * MM) == pytest.approx(twin.z(31.5 * MM))
    assert twin.z(-31.5 * MM) == pytest.approx(19.5 * MM, abs=0.1 * MM)
    fillet = BLOCK_CLASSES["X1-Y3-Z2-FILLET"].profile
    assert fillet.z(-47.5 * MM) == pytest.approx(18.5 * MM, abs=0.1 * MM)
    assert fillet.z(16 * MM) == pytest.approx(37.5 * MM)


def test_masses_are_realistic_abs():
    for block in BLOCK_CLASSES.values():
        assert 5e-3 <= block.mass <= 30e-3, block.name
    assert BLOCK_CLASSES["X1-Y2-Z2"].mass == pytest.approx(15.3e-3, abs=0.2e-3)


def test_mass_properties_of_a_box():
    a, b, c = 0.02, 0.04, 0.06
    corners = np.array([[x, y, z] for x in (0, a) for y in (0, b) for z in (0, c)]) + 0.1
    hull = ConvexHull(corners)
    faces = hull.simplices.copy()
    centre = corners.mean(axis=0)
    for f, eq in zip(faces, hull.equations, strict=True):  # orient outward
        n = np.cross(corners[f[1]] - corners[f[0]], corners[f[2]] - corners[f[0]])
        if n @ eq[:3] < 0:
            f[[1, 2]] = f[[2, 1]]
    volume, com, inertia = mass_properties(corners, faces)
    assert volume == pytest.approx(a * b * c)
    np.testing.assert_allclose(com, centre, atol=1e-12)
    expected = volume / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    np.testing.assert_allclose(inertia, expected, atol=1e-15)


@pytest.mark.parametrize("name", NAMES)
def test_resting_faces_are_proper_rotations_touching_the_table(name):
    block = BLOCK_CLASSES[name]
    faces = block.resting_faces
    assert faces[0].name == "upright"
    assert faces[0].height == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(faces[0].R_face, np.eye(3))
    vertices, _ = render_mesh(block)
    for face in faces:
        R = face.R_face
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R @ face.down, [0, 0, -1], atol=1e-9)
        assert (vertices @ R.T)[:, 2].min() + face.height == pytest.approx(0.0, abs=1e-12)
        assert face.margin >= 2 * MM


def test_resting_faces_follow_the_physics():
    """A plain brick rests on all six sides; a block with a shaped end does not stand on it
    and, with its studs off-centre, does not balance upside down."""
    names = lambda n: {f.name for f in BLOCK_CLASSES[n].resting_faces}  # noqa: E731
    assert set(FACE_NAMES) <= names("X1-Y2-Z2")
    assert set(FACE_NAMES) <= names("X2-Y2-Z2")
    for shaped in ("X1-Y2-Z2-CHAMFER", "X1-Y3-Z2-FILLET", "X2-Y2-Z2-FILLET"):
        assert "end_y-" not in names(shaped) and "upside_down" not in names(shaped)
        assert {"upright", "side_x+", "side_x-", "end_y+"} <= names(shaped)
    assert "upside_down" in names("X1-Y2-Z2-TWINFILLET")  # on its centred stud
    block = BLOCK_CLASSES["X1-Y4-Z2"]
    assert block.resting_face("end_y+").height == pytest.approx(63.5 * MM)
    assert block.resting_face("upside_down").height == pytest.approx(57 * MM)
    with pytest.raises(ValueError, match="end_y-"):
        BLOCK_CLASSES["X1-Y2-Z2-CHAMFER"].resting_face("end_y-")


@pytest.mark.parametrize("name", NAMES)
def test_symmetry_yaw_maps_the_block_onto_itself(name):
    block = BLOCK_CLASSES[name]
    vertices, _ = render_mesh(block)
    tree = cKDTree(vertices)

    def maps_onto_itself(yaw: float) -> bool:
        c, s = math.cos(yaw), math.sin(yaw)
        rotated = vertices @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
        return bool(tree.query(rotated)[0].max() < 1e-7)

    for yaw in block.symmetry_yaw:
        assert maps_onto_itself(yaw)
    expected = {1: (0.0,), 2: (0.0, math.pi), 4: (0.0, math.pi / 2, math.pi, 3 * math.pi / 2)}
    for n, yaws in expected.items():
        if len(block.symmetry_yaw) == n:
            np.testing.assert_allclose(block.symmetry_yaw, yaws)
    for yaw in (math.pi / 2, math.pi):
        if not np.any(np.isclose(block.symmetry_yaw, yaw)):
            assert not maps_onto_itself(yaw)


def test_symmetries_per_class():
    assert len(BLOCK_CLASSES["X1-Y1-Z2"].symmetry_yaw) == 4
    assert len(BLOCK_CLASSES["X2-Y2-Z2"].symmetry_yaw) == 4
    assert len(BLOCK_CLASSES["X1-Y3-Z2"].symmetry_yaw) == 2
    assert len(BLOCK_CLASSES["X1-Y2-Z2-TWINFILLET"].symmetry_yaw) == 2
    for name in ("X1-Y2-Z2-CHAMFER", "X1-Y3-Z2-FILLET", "X2-Y2-Z2-FILLET"):
        assert BLOCK_CLASSES[name].symmetry_yaw == (0.0,)


def test_surface_points_lie_on_the_outer_surface():
    block = BLOCK_CLASSES["X1-Y2-Z2"]
    X, Y, H = block.size
    spacing = 3 * MM
    pts, normals = surface_points(block, spacing, with_normals=True)
    assert pts.shape == normals.shape and pts.shape[1] == 3
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    vertices, _ = render_mesh(block)
    assert np.all(pts >= vertices.min(axis=0) - 1e-9) and np.all(pts <= vertices.max(axis=0) + 1e-9)
    # Nothing from the hidden inside: the hollow under the plate, the bottom rim.
    in_hollow = (
        (np.abs(pts[:, 0]) < X / 2 - 0.5 * MM)
        & (np.abs(pts[:, 1]) < Y / 2 - 0.5 * MM)
        & (pts[:, 2] < H - 0.5 * MM)
    )
    assert not np.any(in_hollow)
    assert not np.any(pts[:, 2] < 1e-9)
    # About one point per spacing: nearest neighbours between 0.3 and 1.5 spacings.
    d, _ = cKDTree(pts).query(pts, k=2)
    assert 0.3 * spacing < np.median(d[:, 1]) < 1.5 * spacing
    # Top, all four sides and the studs are covered.
    assert np.any(pts[:, 2] > block.height - 1e-9)
    for axis, half in ((0, X / 2), (1, Y / 2)):
        assert np.any(np.isclose(pts[:, axis], half)) and np.any(np.isclose(pts[:, axis], -half))
    with_rim = surface_points(block, spacing, include_bottom=True)
    assert np.any(with_rim[:, 2] < 1e-9)
    np.testing.assert_array_equal(surface_points(block, spacing), pts)  # deterministic


def _inside_piece(piece, point: np.ndarray) -> bool:
    local = point - piece.pos  # pieces are axis-aligned (identity quaternions)
    if piece.kind == "box":
        return bool(np.all(np.abs(local) < piece.size))
    hull = ConvexHull(piece.vertices)
    return bool(np.all(hull.equations[:, :3] @ local + hull.equations[:, 3] < 0))


@pytest.mark.parametrize("name", NAMES)
def test_collision_pieces_are_few_hollow_and_within_the_block(name):
    block = BLOCK_CLASSES[name]
    pieces = collision_pieces(block)
    assert len(pieces) <= 20
    vertices, _ = render_mesh(block)
    lo, hi = vertices.min(axis=0) - 1e-9, vertices.max(axis=0) + 1e-9
    for p in pieces:
        assert p.kind in ("box", "mesh")
        np.testing.assert_allclose(p.quat, [1, 0, 0, 0])
        pts = p.pos + (
            p.vertices
            if p.kind == "mesh"
            else np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            * p.size
        )
        assert np.all(pts >= lo) and np.all(pts <= hi)
    # The hollow under every stud-sized cell is free where a lower block's stud goes.
    X, Y, H = block.size
    for cx in (0.0,) if X < 0.05 else (-16 * MM, 16 * MM):
        for cy in np.arange(-(Y / 2) + 15.5 * MM, Y / 2, 32 * MM):
            for z in (1 * MM, 15 * MM):
                point = np.array([cx, cy, z])
                assert not any(_inside_piece(p, point) for p in pieces), (name, point)


def test_unknown_class_raises_naming_it():
    with pytest.raises(ValueError, match="unknown block class 'X9-Y9-Z9'"):
        get_block_class("X9-Y9-Z9")
    assert get_block_class("X1-Y2-Z2") is BLOCK_CLASSES["X1-Y2-Z2"]


# lower class, upper class, stacking pitch (mm), offset of the upper block in x and y (mm)
STACKS = [
    ("X1-Y2-Z2", "X1-Y2-Z2", 37.5, (0.0, 0.0)),
    ("X2-Y2-Z2", "X2-Y2-Z2-FILLET", 37.5, (0.0, 0.0)),
    ("X1-Y2-Z2", "X1-Y2-Z2-CHAMFER", 37.5, (0.0, 0.0)),
    ("X1-Y2-Z1", "X1-Y2-Z1", 18.5, (0.0, 0.0)),
    ("X1-Y2-Z2", "X1-Y2-Z2", 37.5, (1.5, 1.0)),  # off-centre: the stud bevel guides it in
]


@pytest.fixture(scope="module")
def settled():
    """One block of each class dropped upright from 1 cm, and stacked pairs dropped 3 mm onto
    each other, after 1 s of simulation."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
    for k, (name, block) in enumerate(BLOCK_CLASSES.items()):
        body = spec.worldbody.add_body(name=name, pos=[0.15 * k, 0.0, 0.01], euler=[0, 0, 0.3 * k])
        body.add_freejoint()
        add_block_to_spec(spec, body, block, f"{name}/", rgba=(0.8, 0.2, 0.2, 1.0))
    for k, (lower, upper, _, (dx, dy)) in enumerate(STACKS):
        low = spec.worldbody.add_body(name=f"lower{k}", pos=[0.15 * k, 0.3, 0.0])
        low.add_freejoint()
        add_block_to_spec(spec, low, BLOCK_CLASSES[lower], f"lower{k}/")
        z = BLOCK_CLASSES[lower].size[2] + 3 * MM
        pos = [0.15 * k + dx * MM, 0.3 + dy * MM, z]
        up = spec.worldbody.add_body(name=f"upper{k}", pos=pos)
        up.add_freejoint()
        add_block_to_spec(spec, up, BLOCK_CLASSES[upper], f"upper{k}/")
    model = spec.compile()
    data = mujoco.MjData(model)
    while data.time < 1.0:
        mujoco.mj_step(model, data)
    return model, data


def test_geoms_groups_and_inertia_in_mujoco(settled):
    model, _ = settled
    for name, block in BLOCK_CLASSES.items():
        body = model.body(name)
        assert body.mass[0] == pytest.approx(block.mass)
        np.testing.assert_allclose(body.ipos, block.com, atol=1e-9)
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body.id]
        visual = model.geom(f"{name}/visual")
        assert (
            visual.group[0] == RENDER_GROUP
            and visual.contype[0] == 0
            and visual.conaffinity[0] == 0
        )
        collision = [g for g in geoms if g != visual.id]
        assert len(collision) == len(collision_pieces(block))
        assert all(model.geom_group[g] == COLLISION_GROUP for g in collision)


@pytest.mark.parametrize("name", NAMES)
def test_dropped_block_rests_upright(settled, name):
    model, data = settled
    body = model.body(name).id
    tilt = math.degrees(math.acos(min(1.0, data.xmat[body][8])))
    assert tilt < 2.0
    assert data.xpos[body][2] == pytest.approx(0.0, abs=0.5 * MM)


@pytest.mark.parametrize("k", range(len(STACKS)))
def test_stacked_block_rests_one_body_height_up(settled, k):
    model, data = settled
    low, up = model.body(f"lower{k}").id, model.body(f"upper{k}").id
    pitch = STACKS[k][2] * MM
    assert data.xpos[up][2] - data.xpos[low][2] == pytest.approx(pitch, abs=1 * MM)
    # Nested: within the clearance between the lower studs and the upper walls (1.06 mm
    # across x, 1.06-2.26 mm along y), on the lower block's axis when dropped centred.
    dx, dy = np.abs(data.xpos[up][:2] - data.xpos[low][:2])
    limit = (0.2 * MM, 0.2 * MM) if STACKS[k][3] == (0.0, 0.0) else (1.1 * MM, 2.3 * MM)
    assert dx < limit[0] and dy < limit[1]
    assert math.degrees(math.acos(min(1.0, data.xmat[up][8]))) < 1.0
