"""Templates, visibility and identification on synthetic segments (fixed seeds, no renderer):
every surface of a lying block in its template, faces that look the same merged, the
self-occlusion z-buffer, occlusion by other objects, and pruning that survives depth noise
along the camera rays."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import cKDTree

from qpcastle.perception.identification import identify
from qpcastle.perception.templates import distinct_templates, get_template
from qpcastle.perception.visibility import SceneView, self_visible

TABLE_Z = 0.866
CAMERA = np.array([-0.40, 0.475, 1.45])  # the workcell camera (m, world)


def _rz(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _seen(template, x, y, yaw, sigma=0.0, seed=0):
    """World points of ``template`` at (x, y, yaw) that the camera sees, with Gaussian noise
    of ``sigma`` (m) along the camera rays (the stereo error)."""
    R = _rz(yaw)
    p = template.points @ R.T + np.array([x, y, TABLE_Z])
    n = template.normals @ R.T
    p = p[np.einsum("ij,ij->i", n, CAMERA - p) > 0]
    p = p[self_visible(p, CAMERA, template.spacing)]
    ray = (p - CAMERA) / np.linalg.norm(p - CAMERA, axis=1, keepdims=True)
    return p + np.random.default_rng(seed).normal(0.0, sigma, (len(p), 1)) * ray


def test_self_visible_hides_a_plate_behind_another():
    g = np.arange(0.0, 0.04, 0.002)
    xx, yy = np.meshgrid(g, g)
    plate = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], axis=1)
    front, back = plate + [0, 0, 0.05], plate + [0, 0, 0.03]
    beside = plate + [0.10, 0, 0.03]
    camera = np.array([0.02, 0.02, 1.0])  # straight above, 1 m
    vis = self_visible(np.vstack([front, back, beside]), camera, 0.002)
    n = len(plate)
    assert vis[:n].all()  # the top plate
    assert vis[n : 2 * n].mean() < 0.05  # 20 mm under it: hidden
    assert vis[2 * n :].all()  # 60 mm to the side: seen


def test_scene_view_occlusion_needs_another_segment_in_front():
    h, w = 40, 40
    depth = np.full((h, w), 1.0, dtype=np.float32)
    labels = np.full((h, w), -1, dtype=np.int32)
    labels[:, :20] = 0  # the segment itself, at 1.0 m
    labels[:, 20:] = 1  # another block, also at 1.0 m
    view = SceneView(depth, 40.0, 40.0, 20.0, 20.0, pin.SE3.Identity(), labels, floor_z=-0.5)
    pts = np.array([[-0.1, 0.0, 1.05], [0.1, 0.0, 1.05], [0.1, 0.0, 0.95], [0.1, -0.6, 1.05]])
    occ = view.occluded(pts, label=0)
    # behind its own segment: not occluded (it is a miss); behind block 1: occluded; in front
    # of block 1: not; below floor_z (filtered out of every segment): occluded
    assert occ.tolist() == [False, True, False, True]


def test_lying_templates_hold_the_inside_of_the_open_bottom():
    up = get_template("X2-Y2-Z2", "upright")
    down = get_template("X2-Y2-Z2", "upside_down")
    # upside down, the underside of the top plate (body top 37.5 mm minus the 1.2 mm shell)
    # faces up at 57 - 36.3 = 20.7 mm above the table, inside the rim
    ceiling = (np.abs(down.points[:, 2] - 0.0207) < 0.0008) & (down.normals[:, 2] > 0.9)
    assert ceiling.sum() > 50
    # and the camera above sees into it
    seen = _seen(down, 0.5, 0.4, 0.3)
    assert (np.abs(seen[:, 2] - TABLE_Z - 0.0207) < 0.001).sum() > 20
    # upright the inside is hidden: outer surface only, no point under the top plate
    assert not ((up.points[:, 2] < 0.036) & (up.normals[:, 2] < -0.9)).any()


def test_faces_that_look_the_same_are_merged():
    names = {(t.class_name, t.face) for t in distinct_templates()}
    assert ("X1-Y2-Z2", "side_x+") in names and ("X1-Y2-Z2", "side_x-") not in names
    # a chamfered block has no half-turn symmetry: its two sides are mirror images
    assert {("X1-Y2-Z2-CHAMFER", "side_x+"), ("X1-Y2-Z2-CHAMFER", "side_x-")} <= names
    # the merged face is the kept one turned by pi about the vertical
    a, b = get_template("X1-Y2-Z2", "side_x+"), get_template("X1-Y2-Z2", "side_x-")
    d, _ = cKDTree(a.points @ _rz(np.pi).T).query(b.points)
    assert np.median(d) < 0.5 * a.spacing and np.percentile(d, 99) < 1.5 * a.spacing


def test_noisy_partial_view_is_not_pruned_and_gives_class_face_and_pose():
    # a 2x2 block turned 45 degrees to the view, 1.3 m away, 4 mm of noise along the rays:
    # the rectangle fitted to such a segment turns diagonal (wider than the block)
    t = get_template("X2-Y2-Z2-FILLET", "upright")
    x, y, yaw = 0.85, 0.45, np.radians(45.0)
    seg = _seen(t, x, y, yaw, sigma=0.004, seed=3)
    r = identify(seg, TABLE_Z, camera_position=CAMERA)
    assert r is not None
    assert (r.class_name, r.face) == ("X2-Y2-Z2-FILLET", "upright")
    assert np.hypot(r.x - x, r.y - y) * 1000 < 2.0
    assert abs(np.degrees((r.yaw - yaw + np.pi) % (2 * np.pi) - np.pi)) < 2.0


def test_upside_down_block_is_identified():
    t = get_template("X1-Y3-Z2", "upside_down")
    x, y, yaw = 0.6, 0.3, 1.1
    seg = _seen(t, x, y, yaw, sigma=0.003, seed=5)
    r = identify(seg, TABLE_Z, camera_position=CAMERA)
    assert (r.class_name, r.face) == ("X1-Y3-Z2", "upside_down")
    assert np.hypot(r.x - x, r.y - y) * 1000 < 2.0
    assert r.fitness > 0.9


def test_the_depth_noise_beyond_a_metre_widens_a_far_segment_along_the_ray_only():
    """The camera at (-0.40, 0.475, 1.45) m: a segment in the table's far corner (1.45 m away)
    is widened along the ray's azimuth by 2 (sigma(r) - sigma(1 m)) cos(e), about 3 mm, and
    not across it; one within 1 m is not widened."""
    from qpcastle.perception.footprint import _DIRECTIONS, ray_blur
    from qpcastle.perception.registration import RegistrationSettings

    cam = np.array([-0.40, 0.475, 1.45])
    s = RegistrationSettings()
    far = ray_blur(np.array([0.937, 0.453, 0.885]), cam, s)
    d = np.array([0.937, 0.453, 0.885]) - cam
    r = np.linalg.norm(d)
    phi = np.arctan2(d[1], d[0])
    k_along = int(np.argmin(np.abs(np.angle(np.exp(1j * (_DIRECTIONS - phi))))))
    k_across = (k_along + len(_DIRECTIONS) // 2) % len(_DIRECTIONS)
    expected = 2.0 * 0.0015 * (r * r - 1.0) * np.hypot(d[0], d[1]) / r
    assert 1e3 * far[k_along] == pytest.approx(1e3 * expected, abs=0.01)
    assert 2.8 < 1e3 * far[k_along] < 3.3
    assert 1e3 * far[k_across] < 0.1
    near = ray_blur(np.array([0.30, 0.30, 0.885]), cam, s)
    assert np.all(near == 0.0)


def test_nearest_field_answers_as_the_kd_tree_within_its_cell():
    """The screening's lookup table finds a template point at most sqrt(3) cells (1.5 mm
    cells: 2.6 mm) farther than the true nearest one, never one beyond the bound, and
    reports nothing where the KD-tree reports nothing."""
    from qpcastle.perception.nearest_field import nearest_field
    from qpcastle.perception.registration import template_tree

    t = get_template("X2-Y2-Z2-FILLET", "upright")
    rng = np.random.default_rng(7)
    x = t.points[rng.integers(0, len(t.points), 2000)] + rng.normal(0.0, 0.004, (2000, 3))
    d_kd, _ = template_tree(t).query(x, distance_upper_bound=0.012)
    field = nearest_field(t)
    d_f, idx = field.query(x, distance_upper_bound=0.012)
    both = np.isfinite(d_kd) & np.isfinite(d_f)
    assert np.all(d_f[both] >= d_kd[both] - 1e-12)
    assert np.all(d_f[both] - d_kd[both] <= np.sqrt(3) * field.cell + 1e-9)
    assert not np.any(np.isfinite(d_f) & ~np.isfinite(d_kd))  # never past the bound
    assert np.mean(np.isfinite(d_f) == np.isfinite(d_kd)) > 0.99
    ok = np.isfinite(d_f)
    assert np.allclose(np.linalg.norm(x[ok] - t.points[idx[ok]], axis=1), d_f[ok])
    assert np.all(idx[~ok] == len(t.points))
    far = t.points.max(axis=0) + 0.05  # outside the table: nothing
    assert not np.isfinite(field.query(far[None])[0][0])


def test_a_coarse_template_samples_the_same_surface_sparsely():
    from qpcastle.perception.templates import coarse

    t = get_template("X1-Y2-Z2-CHAMFER", "upright")
    c = coarse(t, 0.004)
    assert c.spacing == 0.004 and len(c.points) < len(t.points) / 2.5
    d, _ = cKDTree(c.points).query(t.points)
    assert d.max() < np.sqrt(3) * 0.004  # every template point near a coarse one
    assert coarse(t, 0.001) is t


def test_the_class_margin_is_the_gap_to_the_best_other_class():
    """A chamfered block seen whole is read as itself, its runner-up a block of its size, by
    a clear margin; registered alone, the runner-up's templates score that margin lower (the
    margin is the gap between the two classes' best fits)."""
    from qpcastle.perception.templates import distinct_templates

    t = get_template("X1-Y2-Z2-CHAMFER", "upright")
    seg = _seen(t, 0.35, 0.45, 0.4, sigma=0.0005, seed=3)
    whole = identify(seg, TABLE_Z, camera_position=CAMERA)
    assert whole.class_name == "X1-Y2-Z2-CHAMFER"
    assert whole.runner_up in ("X1-Y2-Z2", "X1-Y2-Z2-TWINFILLET")
    assert whole.class_margin > 0.1
    alone = identify(seg, TABLE_Z, distinct_templates((whole.runner_up,)), CAMERA)
    assert alone.class_name == whole.runner_up and alone.class_margin == np.inf
    assert abs((whole.score - alone.score) - whole.class_margin) < 0.03


@pytest.mark.parametrize(
    "true, other", [("X1-Y2-Z2-CHAMFER", "X1-Y2-Z2"), ("X1-Y2-Z2", "X1-Y2-Z2-CHAMFER")]
)
def test_the_top_profile_tells_a_chamfered_block_from_a_plain_one(true, other):
    """A block's segment (1 mm depth noise) confirms its own template's upward faces at its
    pose (agreement above 0.95) and not its look-alike's at the same pose: the chamfer's
    slope lies up to 18.5 mm below the plain top over a quarter of the footprint."""
    from qpcastle.perception.profile import profile_agreement

    x, y, yaw = 0.35, 0.45, 0.4
    seg = _seen(get_template(true, "upright"), x, y, yaw, sigma=0.001, seed=5)
    tree = cKDTree(seg[:, :2])
    T = pin.SE3(_rz(yaw), np.array([x, y, TABLE_Z]))

    def agreement(name):
        t = get_template(name, "upright")
        return profile_agreement(tree, seg[:, 2], t, T, CAMERA, 0.0008, 0.0015)

    assert agreement(true) > 0.95
    assert agreement(other) < 0.85
