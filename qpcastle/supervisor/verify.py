"""Placement checks with the camera: measure one block near where it should be.

The points of the frame (workcell and arm removed by the :class:`VisionService`) within the
target's footprint rectangle (+8 mm; neighbours stay out) and above its bottom (+4 mm: the
block below and its studs are left out) are registered against the class's templates (every
distinct resting face) resting on the target's bottom plane; for an upright target the upright
template is also registered from the target pose and the better score kept; the crop then
follows the fit once.  The result is compared with the target (position of the block origin in
mm, yaw modulo the class's symmetry in degrees).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..model.blocks import BLOCK_CLASSES
from ..perception.identification import identify
from ..perception.registration import RegistrationSettings, refine_free, register
from ..perception.service import VisionService
from ..perception.templates import distinct_templates, get_template
from ..perception.types import BlockObservation
from ..perception.visibility import SceneView

__all__ = ["Measurement", "measure_block"]

# cos(10 deg): a pose whose template z axis is within 10 deg of the vertical rests on that face
_ON_FACE_COS = float(np.cos(np.deg2rad(10.0)))


@dataclass(frozen=True)
class Measurement:
    """T_world_block and resting face as measured; pos_err_mm, yaw_err_deg against the
    target; fitness of the registration; n_points of the crop; top_err_mm: the top of the
    crop (the 98th height percentile of the highest half of its footprint) above where the
    top of an upright block seated on the target's bottom plane would be (a block resting
    on the studs below instead of on them stands a few mm higher and tilted; the in-plane
    registration does not see that); tilt_deg: the angle between world z and the block's
    z once the fit is freed from the plane (a block seated askew)."""

    T_world_block: pin.SE3
    face: str
    pos_err_mm: float
    yaw_err_deg: float
    fitness: float
    n_points: int
    top_err_mm: float = 0.0
    class_name: str = ""  # the class whose template fitted best (see ``rivals``)
    tilt_deg: float = 0.0  # the fit freed from the plane (:func:`_tilt_deg`): its tilt

    @property
    def rise_mm(self) -> float:
        """How far (mm) the measured tilt lifts one end of the block's longest side above
        the other: the tilt's noise falls with the block's size (seated blocks: up to 4.8 mm,
        an X1-Y1-Z2 read 8.8 deg; an X1-Y3-Z2-FILLET seated 5.5 deg askew: 8.7 mm)."""
        size = BLOCK_CLASSES[self.class_name].size if self.class_name else (0.0, 0.0)
        return 1e3 * max(size[0], size[1]) * float(np.sin(np.deg2rad(self.tilt_deg)))

    def observation(self, class_name: str) -> BlockObservation:
        """The measurement as an observation of the block (confidence and fitness: the
        registration's fitness)."""
        return BlockObservation(
            class_name,
            self.face,
            self.T_world_block,
            self.fitness,
            self.fitness,
            1.0,
            0.0,
            self.n_points,
        )


def measure_block(
    vision: VisionService,
    frame,
    q_arm: np.ndarray,
    gripper_width: float,
    class_name: str,
    T_target: pin.SE3,
    expect_upright: bool = True,
    z_bottom: float | None = None,
    rivals: tuple[str, ...] = (),
    registration: RegistrationSettings | None = None,
    track: bool = False,
) -> Measurement | None:
    """The block of ``class_name`` measured near ``T_target`` on the plane ``z_bottom``
    (default the target's z): registered against every distinct resting face of its class
    (and, when ``expect_upright``, also from the target pose itself with the upright
    template; the better score wins).  Occlusion-aware: the crop is the segment of a
    :class:`SceneView`, so template points hidden by the arm or other blocks do not count as
    missing.  None when too few points or no fit.  The crop is the block's footprint
    rectangle at the guess plus 8 mm (upright), or a circle of half its largest extent plus
    10 mm (any face).  ``rivals``: other classes registered on the same crop (the largest
    class's: along each axis upright, any face): :attr:`Measurement.class_name` says which
    class fits best.
    ``registration``: instead of the vision's registration settings.  ``track``: a block
    that a vertical grasp carried (its face is known, its pose within about a centimetre):
    the template of the face ``T_target`` rests on is also registered from the guess (yaw
    +-3 deg), and the better score kept.  The footprint hypotheses miss a lying block that
    the camera sees end-on, its open bottom turned away: it can show little more than half
    its length (e.g. 43 of 77 mm), so its face's template is pruned and another face fits
    (fitness about 0.7), while from the carried pose the right face fits it at fitness
    near 1, within 1 mm."""
    pts, px = vision.points(frame, q_arm, gripper_width)
    res, seg, top_err = _fit_and_refit(
        vision,
        frame,
        pts,
        px,
        class_name,
        T_target,
        expect_upright,
        z_bottom,
        rivals,
        registration,
        track,
    )
    if res is None:
        return None
    return _measurement(res, seg, top_err, class_name, T_target)


def _fit_and_refit(
    vision,
    frame,
    pts,
    px,
    class_name,
    T_target,
    expect_upright,
    z_bottom,
    rivals,
    registration,
    track,
):
    """The fit around ``T_target``, then once more around the fit unless it lies within 3 mm
    (world xy) of its guess: (result, crop points, top error in mm), or (None, None, 0.0)."""
    T_guess, res, seg, top_err = T_target, None, None, 0.0
    for _ in range(2):  # fit, then crop again around the fit (a block far off the target
        # is cut by a crop centred on the target, which biases the fit toward it)
        out = _fit(
            vision,
            frame,
            pts,
            px,
            class_name,
            T_target,
            T_guess,
            expect_upright,
            z_bottom,
            rivals,
            registration or vision.settings.registration,
            track,
        )
        if out is None:
            break
        res, seg, top_err = out
        if np.linalg.norm(res.T_world_block.translation[:2] - T_guess.translation[:2]) < 0.003:
            break
        T_guess = pin.SE3(T_target.rotation, res.T_world_block.translation.copy())
        if not expect_upright:
            T_guess = res.T_world_block
    return res, seg, top_err


def _measurement(res, seg: np.ndarray, top_err: float, class_name: str, T_target: pin.SE3):
    """The :class:`Measurement` of a registration ``res`` on the crop ``seg`` (world, m):
    errors against ``T_target`` in mm and deg, and the tilt of the fit freed from the plane."""
    T = res.T_world_block
    return Measurement(
        T,
        res.face,
        1e3 * float(np.linalg.norm(T.translation - T_target.translation)),
        float(np.rad2deg(BLOCK_CLASSES[class_name].yaw_error(T.rotation, T_target.rotation))),
        float(res.fitness),
        len(seg),
        top_err,
        res.class_name,
        _tilt_deg(seg, res),  # once, on the final crop
    )


def _fit(
    vision,
    frame,
    pts,
    px,
    class_name,
    T_target,
    T_guess,
    expect_upright,
    z_bottom,
    rivals,
    reg,
    track=False,
):
    """One crop around ``T_guess`` and its registration; (result, crop points, top error
    in mm) or None."""
    block = BLOCK_CLASSES[class_name]
    classes = (class_name, *rivals)
    z_b = float(T_target.translation[2]) if z_bottom is None else float(z_bottom)
    seg, seg_px = _crop(pts, px, classes, T_guess, z_b, expect_upright)
    if len(seg) < vision.settings.min_points:
        return None
    res = _register_crop(frame, seg, seg_px, classes, T_guess, z_b, expect_upright, track, reg)
    if res is None:
        return None
    return res, seg, _top_err_mm(seg, res, z_b + block.height)


def _crop(pts, px, classes, T_guess, z_b, expect_upright):
    """The points (world, m) and their pixels around ``T_guess`` between 4 mm above the
    plane ``z_b`` and 20 mm above the tallest class: within the largest footprint rectangle
    plus 8 mm (upright), else within half the largest extent plus 10 mm of the centre."""
    block = BLOCK_CLASSES[classes[0]]
    if expect_upright:
        # the target's footprint rectangle (the largest of the classes' along each axis),
        # 8 mm wider each side: neighbours stay out
        c = T_guess.translation
        top = max(BLOCK_CLASSES[n].height for n in classes)
        half = 0.5 * np.max([BLOCK_CLASSES[n].size[:2] for n in classes], axis=0) + 0.008
        d = (pts[:, :2] - c[:2]) @ T_guess.rotation[:2, :2]
        inside = (np.abs(d[:, 0]) <= half[0]) & (np.abs(d[:, 1]) <= half[1])
    else:
        c = T_guess.act(np.array([0.0, 0.0, 0.5 * block.height]))
        top = max(max(b.size[0], b.size[1], b.height) for b in map(BLOCK_CLASSES.get, classes))
        inside = np.linalg.norm(pts[:, :2] - c[:2], axis=1) <= 0.5 * top + 0.010
    sel = inside & (pts[:, 2] >= z_b + 0.004) & (pts[:, 2] <= z_b + top + 0.02)
    return pts[sel], px[sel]


def _register_crop(frame, seg, seg_px, classes, T_guess, z_b, expect_upright, track, reg):
    """The best registration (world pose on the plane ``z_b``, m) of the crop ``seg`` against
    the distinct templates of ``classes``, and from the guess too (:func:`_guess_hypothesis`);
    None if none."""
    labels = np.full(np.shape(frame.depth), -1, dtype=np.int32)
    labels[seg_px[:, 0], seg_px[:, 1]] = 0
    view = SceneView.from_frame(frame, labels, z_b + 0.004)
    cam = np.asarray(frame.T_world_camera.translation, dtype=float)
    res = identify(seg, z_b, distinct_templates(classes), cam, reg, view=view, label=0)
    guess = _guess_hypothesis(classes[0], T_guess, expect_upright, track)
    if guess is not None:
        template, (x, y, yaw), spread = guess
        hyps = [(x, y, yaw + np.deg2rad(d)) for d in (0.0, -spread, spread)]
        local = register(seg, template, hyps, z_b, cam, reg, view=view, label=0)
        if res is None or local.score > res.score:
            res = local
    return res


def _guess_hypothesis(class_name, T_guess, expect_upright, track):
    """The template, planar pose (world x, y in m, yaw in rad) and yaw spread (deg) to
    register from the guess too; None for none."""
    # From the guess too: upright (yaw +-2 deg: on small square blocks the footprint
    # hypotheses leave the yaw loosely determined), or tracked on its face (yaw +-3 deg)
    if expect_upright:
        c = T_guess.translation
        yaw_t = float(np.arctan2(T_guess.rotation[1, 0], T_guess.rotation[0, 0]))
        return get_template(class_name, "upright"), (float(c[0]), float(c[1]), yaw_t), 2.0
    if track:
        rest = _resting_guess(class_name, T_guess)
        return None if rest is None else (*rest, 3.0)
    return None


def _top_err_mm(seg: np.ndarray, res, z_top: float) -> float:
    """How far (mm) the top of the crop ``seg`` (the 98th height percentile of the highest
    half of its footprint, world z) lies above ``z_top``."""
    # The top of each half of the footprint (split along x, then y): a block tilted on the
    # studs below stands high on one side.
    local = (seg[:, :2] - res.T_world_block.translation[:2]) @ res.T_world_block.rotation[:2, :2]
    tops = [
        float(np.percentile(seg[half, 2], 98.0))
        for k in (0, 1)
        for half in (local[:, k] >= 0.0, local[:, k] < 0.0)
        if half.sum() >= 20
    ]
    top = max(tops) if tops else float(np.percentile(seg[:, 2], 98.0))
    return 1e3 * (top - z_top)


def _resting_guess(class_name: str, T_world_block: pin.SE3):
    """The distinct template of the resting face ``T_world_block`` rests on (its z axis
    within 10 deg of the world's, up to the class's yaw symmetries: a dropped face is its
    kept twin turned), and the planar pose (x, y, yaw) of that template's frame; None if
    the pose rests on no face."""
    R = T_world_block.rotation
    for template in distinct_templates((class_name,)):
        R_tb = template.T_template_block.rotation
        for yaw in BLOCK_CLASSES[class_name].symmetry_yaw:
            R_wb = R @ pin.rpy.rpyToMatrix(0.0, 0.0, yaw)
            R_wt = R_wb @ R_tb.T
            if R_wt[2, 2] < _ON_FACE_COS:
                continue
            T_wt = pin.SE3(R_wb, T_world_block.translation) * template.T_template_block.inverse()
            x, y = (float(v) for v in T_wt.translation[:2])
            return template, (x, y, float(np.arctan2(R_wt[1, 0], R_wt[0, 0])))
    return None


def _tilt_deg(seg: np.ndarray, res) -> float:
    """The angle (deg) between world z and the template's z once the registered pose is
    freed from the plane (:func:`refine_free`): a block seated askew, which the in-plane
    registration cannot see."""
    template = get_template(res.class_name, res.face)
    T = res.T_world_block * template.T_template_block.inverse()
    T_free = refine_free(seg, template, T)
    return float(np.rad2deg(np.arccos(np.clip(T_free.rotation[2, 2], -1.0, 1.0))))
