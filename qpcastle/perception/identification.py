"""Class, face and pose of one observed segment: every plausible template registered
(:mod:`.registration`) from its footprint's hypotheses (:mod:`.footprint`), ranked by score and
the image's class prior."""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from ..model.blocks import BLOCK_CLASSES
from .footprint import SHORTFALL_WEIGHT, hypotheses, plausible, segment_features
from .nearest_field import nearest_field
from .pointcloud import voxel_downsample
from .profile import profile_agreement
from .registration import (
    RegistrationResult,
    RegistrationSettings,
    _refine_planar,
    _score,
    register,
)
from .templates import Template, coarse, distinct_templates, solid_template
from .visibility import SceneView

__all__ = ["identify", "prepare"]


def _prior_term(prior: dict[str, float] | None, class_name: str, s: RegistrationSettings) -> float:
    """prior_weight ln(max(p, prior_min)) of a class under ``prior`` (0 without one)."""
    if prior is None:
        return 0.0
    return s.prior_weight * float(np.log(max(prior.get(class_name, 0.0), s.prior_min)))


def prepare(coarse_voxel: float | None = None) -> None:
    """Build, once per process, what the search reads for every template: the templates
    (every class and face, and every solid), their coarse samples and their nearest-point
    lookup tables (about 3 s and 60 MB on this machine: a robot does it at boot, not within a
    frame's time)."""
    voxel = RegistrationSettings().coarse_voxel if coarse_voxel is None else coarse_voxel
    for t in distinct_templates() + [solid_template(n) for n in BLOCK_CLASSES]:
        coarse(t, voxel)
        nearest_field(t)


def identify(
    segment: np.ndarray,
    table_z: float,
    candidates: list[Template] | None = None,
    camera_position: np.ndarray | None = None,
    settings: RegistrationSettings | None = None,
    view: SceneView | None = None,
    label: int = -1,
    prior: dict[str, float] | None = None,
) -> RegistrationResult | None:
    """Class, face and pose of a world segment (N, 3) resting on the table at ``table_z``.

    Candidates (default every class and face, less the faces that look like another,
    :func:`distinct_templates`) are pruned by robust footprint extent and height; each
    plausible one gets 1-4 yaw hypotheses (the best-fitting yaw of the footprint and its
    footprint symmetries, less the template's own symmetries), refined in the plane and
    scored, the ``screen_keep`` best after ``screen_iterations`` steps (stage 1: the
    segment and the template's coverage sampled at ``coarse_voxel``, the fitness from the
    template's nearest-point lookup table, :mod:`.nearest_field`; the refinement keeps the
    KD-tree's exact correspondences: the table's approximate ones shift the screened poses,
    and a noisy fillet block ended 0.35 mm farther off); the ``max_candidates`` best
    of those screened within ``register_margin`` of the best are registered with kiss-icp
    and scored in full (stage 2) and the best score wins.
    A best fit below ``partial_below_fitness`` is searched again as a possible partial view
    of a lying block (the camera sees a lying block's low end at a grazing angle; upright and
    upside down, its walls are vertical): the lying templates only, pruned with the lighter
    ``shortfall_weight``, the hypotheses also at the footprint's ends (:func:`hypotheses`,
    ``partial_shift``); that result wins only if it scores ``partial_margin`` better.  A long
    block's end explains a short block's segment about as well as the short block does:
    over every template and by any margin, the search lets a long block explain a short one
    beside other blocks by a small margin (about 0.05 in score, where a true partial view
    wins by about 0.2), and reads weakly fitted tilted blocks as upright ones of another
    class; hence the lying templates only, and the margin.
    None when no candidate is plausible.  camera_position, view and label: as in
    :func:`register`.

    prior: a class distribution (the detector's second stage,
    :class:`~qpcastle.perception.classifier.BlockClassifier`), None: uniform.  Fits are ranked
    by score + ``prior_weight`` ln(max(p, ``prior_min``)) (a log-linear pool of the geometric
    evidence and the image's): a class the image rules out (p = 0.001) needs a score 0.35
    better than one it is sure of, while two classes the image cannot tell apart are ranked by
    geometry alone.  Classes below ``prior_prune`` are not tried when another is plausible.
    A registered fit's value also gains ``profile_weight`` (agreement - 1) from its top's
    profile (:func:`~qpcastle.perception.profile.profile_agreement`: do the segment's heights
    confirm the template's upward faces), the feature that tells look-alikes apart weighed on
    its own.  The returned score stays the geometric one.

    The result names the best other class (``runner_up``) and by how much the winner's
    ranking value (score plus prior and profile terms) beats that class's best
    (``class_margin``; a class not registered counts with its screened value): a small
    margin to a look-alike is a reading a second look may settle.
    """
    if camera_position is None and view is not None:
        camera_position = view.camera_position
    s = settings if settings is not None else RegistrationSettings()
    seg = np.asarray(segment, dtype=np.float64).reshape(-1, 3)
    if len(seg) < 10:
        return None
    n_points = len(seg)
    seg = voxel_downsample(seg, s.score_voxel)
    feat = segment_features(seg, table_z, camera_position, s)
    pool = candidates if candidates is not None else distinct_templates()
    # stage 1: every hypothesis of every plausible template, planar refinement only (cheap):
    # a few steps for all, then the rest of the steps for the ``screen_keep`` best
    seg_coarse = voxel_downsample(seg, s.coarse_voxel)
    coarse_tree = cKDTree(seg_coarse)
    gate = 3.0 * s.inlier_distance
    inlier = max(s.inlier_distance, s.coarse_voxel)

    # the partial-view search re-screens the hypotheses the first search screened, and may
    # re-register its poses: each (template, pose, steps) is screened once, each pose
    # registered once
    screened: dict = {}
    registered: dict = {}
    # the best ranking value (score + prior and profile terms) of each class: registered,
    # else screened (no profile term)
    registered_value: dict[str, float] = {}
    screened_value: dict[str, float] = {}

    seg_xy_tree = cKDTree(seg[:, :2]) if s.profile_weight > 0 else None
    profile_value: dict = {}

    def profile_term(t: Template, r: RegistrationResult) -> float:
        """profile_weight (agreement - 1) of a registered fit (0 without a verdict)."""
        if seg_xy_tree is None:
            return 0.0
        key = (t, r.x, r.y, r.yaw)
        if key not in profile_value:
            T = r.T_world_block * t.T_template_block.inverse()
            a = profile_agreement(
                seg_xy_tree, seg[:, 2], coarse(t, s.coarse_voxel), T, camera_position,
                s.depth_sigma_0, s.depth_sigma_2, view, label,
            )  # fmt: skip
            profile_value[key] = 0.0 if a is None else s.profile_weight * (a - 1.0)
        return profile_value[key]

    def bonus_of(class_name: str) -> float:
        return _prior_term(prior, class_name, s)

    def bonus(t: Template) -> float:
        return bonus_of(t.class_name)

    def screen(t: Template, pose, iterations: int):
        key = (t, pose, iterations)
        if key not in screened:
            refined = _refine_planar(seg_coarse, t, pose, table_z, iterations, gate)
            fit, cov, _ = _score(
                seg_coarse,
                coarse_tree,
                t,
                refined,
                table_z,
                camera_position,
                inlier,
                view,
                label,
                coarse(t, s.coarse_voxel),
                nearest_field(t),
            )
            screened[key] = (fit * cov, t, refined)
        return screened[key]

    def search(short: float, partial_shift: float | None, among) -> RegistrationResult | None:
        fitting = [
            t
            for t in among
            if plausible(t, feat, s.extent_tolerance, s.overhang_tolerance, short) is not None
        ]
        if prior is not None and s.prior_prune > 0:
            likely = [t for t in fitting if prior.get(t.class_name, 0.0) >= s.prior_prune]
            fitting = likely or fitting
        ranked = [
            screen(t, hyp, min(s.screen_iterations, s.refine_iterations))
            for t in fitting
            for hyp in hypotheses(t, feat, partial_shift)
        ]
        ranked.sort(key=lambda e: -(e[0] + bonus(e[1])))
        rest = max(s.refine_iterations - s.screen_iterations, 0)
        kept = [screen(t, pose, rest) for _, t, pose in ranked[: s.screen_keep]]
        kept.sort(key=lambda e: -(e[0] + bonus(e[1])))
        for value, t, _ in ranked + kept:
            name = t.class_name
            screened_value[name] = max(screened_value.get(name, -np.inf), value + bonus(t))
        # stage 2: kiss-icp from the best few, those within register_margin of the best
        best = None
        top = kept[0][0] + bonus(kept[0][1]) if kept else 0.0
        near = [e for e in kept if e[0] + bonus(e[1]) >= top - s.register_margin]
        for _, t, pose in near[: s.max_candidates]:
            if (t, pose) not in registered:
                registered[t, pose] = register(
                    seg,
                    t,
                    [pose],
                    table_z,
                    camera_position,
                    s,
                    n_points=n_points,
                    view=view,
                    label=label,
                )
            r = registered[t, pose]
            value = r.score + bonus(t) + profile_term(t, r)
            name = t.class_name
            registered_value[name] = max(registered_value.get(name, -np.inf), value)
            if best is None or value > best[0]:
                best = (value, r)
        return None if best is None else best[1]

    best = search(SHORTFALL_WEIGHT, None, pool)
    lying = [t for t in pool if t.lying]
    if best is not None and best.fitness < s.partial_below_fitness and lying:
        # a weak fit: maybe a partial view of a longer lying block (see footprint.hypotheses)
        again = search(s.shortfall_weight, s.partial_shift, lying)
        if again is not None:
            gain = again.score - best.score
            gain += bonus_of(again.class_name) - bonus_of(best.class_name)
            if gain > s.partial_margin:
                best = again
    if best is None:
        return None
    value = screened_value | registered_value
    others = {c: v for c, v in value.items() if c != best.class_name}
    if not others:
        return best
    runner_up = max(others, key=others.get)
    margin = value.get(best.class_name, best.score) - others[runner_up]
    return dataclasses.replace(best, runner_up=runner_up, class_margin=max(float(margin), 0.0))
