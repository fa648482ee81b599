"""VisionService: one RGB-D frame (and the joint state) in, the blocks on the table out.

Pipeline: depth -> world points (:func:`depth_to_points`) -> table, box and out-of-table points
removed (:func:`remove_workcell`) -> arm and gripper removed (:class:`SelfFilter`, when the
joint state is given) -> segments (those cut by the image border set aside, unread) -> split
by colour (:func:`colour_parts`) -> :func:`identify` per segment (and :func:`split_heap` where
one block explains it poorly).  Segments come from Euclidean clustering (geometric-only mode,
no detector) or from the detector's boxes; with the detector's second stage (the classifier,
:mod:`qpcastle.perception.classifier`), each box's class distribution is the registration's
prior for its segment.
"""

from __future__ import annotations

from typing import Literal, Protocol

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from ..model.blocks import BLOCK_CLASSES
from ..model.config_io import StrictModel
from ..model.robot import RobotModel
from ..model.workcell import Workcell
from .colour_split import ColourSplitSettings, chromaticity, colour_parts
from .frame_check import FrameCheckSettings
from .heaps import on_support, split_heap, stands_on_something, supports
from .identification import identify
from .leaning import identify_free
from .pointcloud import SelfFilter, cluster, depth_to_points, remove_workcell
from .registration import RegistrationSettings, template_tree
from .templates import distinct_templates, solid_template
from .types import BlockObservation
from .visibility import SceneView

__all__ = ["ClassLike", "Detector", "VisionService", "VisionSettings", "similar_classes"]


def _touches_border(px: np.ndarray, height: int, width: int, margin: int) -> bool:
    """Whether any pixel (N, 2: row, col) lies within ``margin`` px of the image's border."""
    return bool(
        len(px)
        and (
            px[:, 0].min() < margin
            or px[:, 1].min() < margin
            or px[:, 0].max() >= height - margin
            or px[:, 1].max() >= width - margin
        )
    )


def _in_box(px: np.ndarray, box) -> np.ndarray:
    """Which pixels (N, 2: row, col) lie in the box (u0, v0, u1, v1)."""
    u0, v0, u1, v1 = box
    return (px[:, 1] >= u0) & (px[:, 1] <= u1) & (px[:, 0] >= v0) & (px[:, 0] <= v1)


class VisionSettings(StrictModel):
    """Settings of :class:`VisionService` (lengths in m)."""

    min_height: float = Field(0.006, ge=0, description="points this far above the table top")
    max_height: float = Field(0.30, gt=0, description="and below this height")
    box_margin: float = Field(0.01, ge=0, description="electronics box inflation")
    cluster_eps: float = Field(
        0.006, gt=0, description="clustering voxel size (at least 3 pixel footprints)"
    )
    min_points: int = Field(40, ge=1, description="smallest segment")
    min_confidence: float = Field(
        0.2, ge=0, le=1, description="results of a weaker registration score are dropped"
    )
    min_detector_score: float = Field(0.25, ge=0, le=1)
    border_px: int = Field(
        2, ge=0, description="a segment this near the image border is cut by it: not read"
    )
    box_grow: float = Field(
        0.15, ge=0, le=1, description="detector boxes grown by this fraction on each side"
    )
    detector_class_hint: Literal["none", "same_size"] = Field(
        "none", description="restrict the templates to the detected class's size, or not"
    )
    registration: RegistrationSettings = RegistrationSettings()
    frame_check: FrameCheckSettings = FrameCheckSettings()
    colour_split: ColourSplitSettings = ColourSplitSettings()
    heap_below_fitness: float = Field(
        0.85,
        ge=0,
        le=1,
        description="a segment fitted worse than this as one block is tried as a heap "
        "(perception/heaps.py) and as one block in any orientation (perception/leaning.py; "
        "0: never)",
    )
    free_below_coverage: float = Field(
        0.75,
        ge=0,
        le=1,
        description="a fit covering less than this of the visible template is also tried in "
        "any orientation",
    )
    touching_cuts: tuple[float, ...] = Field(
        (0.35, 0.65),
        description="a weakly read segment is tried as two touching blocks cut at these "
        "quantiles of its longest axis (empty: never)",
    )
    free_margin: float = Field(
        0.05, ge=0, description="by how much a fit in any orientation must score better"
    )


class DetectionLike(Protocol):
    """One detection: ``bbox_xyxy`` (u0, v0, u1, v1) full-image pixels, class name, score."""

    bbox_xyxy: np.ndarray
    class_name: str
    score: float


class Detector(Protocol):
    """What the service needs of a detector (:class:`qpcastle.perception.detector.Detector`)."""

    def detect(self, rgb: np.ndarray) -> list[DetectionLike]: ...


class ClassLike(Protocol):
    """What the service needs of the detector's second stage
    (:class:`qpcastle.perception.classifier.BlockClassifier`): (N, C) class distributions, in
    the order of :data:`~qpcastle.model.blocks.BLOCK_CLASSES`, of N boxes of an RGB-D frame."""

    def probabilities(self, rgb, depth, boxes, fx: float, fy: float) -> np.ndarray: ...


def _surface_distance(points: np.ndarray, r) -> np.ndarray:
    """(N,) distance (m) of each point to block reading ``r``'s surface (every surface of its
    class's solid at its pose)."""
    local = (points - r.T_world_block.translation) @ r.T_world_block.rotation
    d, _ = template_tree(solid_template(r.class_name)).query(local)
    return d


def similar_classes(name: str) -> tuple[str, ...]:
    """The detected class and those of the same box size (a detector may confuse them)."""
    ref = BLOCK_CLASSES[name]
    return tuple(n for n, b in BLOCK_CLASSES.items() if np.allclose(b.size, ref.size, atol=1e-4))


class VisionService:
    """Blocks on the table from a camera frame: the plain-Python form of the seed's service
    (one request returns every block).

    Args:
        robot: the robot model (self-filter); workcell: table and box (default the robot's).
        detector: optional (:class:`Detector`); None: geometric-only mode (depth clustering).
        settings: :class:`VisionSettings`.
        classifier: the detector's second stage (:class:`ClassLike`), whose class
            distribution of each box is the registration's prior; None: a uniform prior.

    ``listeners``: objects told what a request saw, for recordings: ``on_points(frame,
    points)`` the world points after the workcell and self filters, ``on_segments(frame,
    segments)`` the point sets (world, m) read as blocks.
    """

    def __init__(
        self,
        robot: RobotModel,
        workcell: Workcell | None = None,
        detector: Detector | None = None,
        settings: VisionSettings | None = None,
        classifier: ClassLike | None = None,
    ):
        self.robot = robot
        self.workcell = workcell if workcell is not None else robot.workcell
        self.detector = detector
        self.classifier = classifier
        self.settings = settings if settings is not None else VisionSettings()
        self.self_filter = SelfFilter(robot)
        self.listeners: list = []

    def points(self, frame, q_arm=None, gripper_width=None) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) that may belong to blocks, and their pixels (N, 2) (row, col)."""
        s = self.settings
        pts, px = depth_to_points(
            frame.depth, frame.intrinsics, frame.T_world_camera, return_pixels=True
        )
        keep = remove_workcell(pts, self.workcell, s.box_margin, s.min_height, s.max_height)
        pts, px = pts[keep], px[keep]
        if q_arm is not None and len(pts):
            keep = self.self_filter.keep_mask(pts, q_arm, gripper_width)
            pts, px = pts[keep], px[keep]
        for listener in self.listeners:
            listener.on_points(frame, pts)
        return pts, px

    def class_priors(self, frame, boxes) -> list[dict[str, float] | None]:
        """The classifier's class distribution (class name: probability) of each box
        (x0, y0, x1, y1 image px) of ``frame`` (its rgb and depth); None for each without a
        classifier."""
        if self.classifier is None or not len(boxes):
            return [None] * len(boxes)
        k = frame.intrinsics
        probs = self.classifier.probabilities(frame.rgb, frame.depth, boxes, k.fx, k.fy)
        return [dict(zip(BLOCK_CLASSES, map(float, p), strict=True)) for p in probs]

    def _box_margin(self, bbox) -> tuple[float, float]:
        """Pixels added on each side of a detector box (u, v): ``box_grow`` of its size,
        at least 3 px."""
        g = self.settings.box_grow
        return max(3.0, g * (bbox[2] - bbox[0])), max(3.0, g * (bbox[3] - bbox[1]))

    def _cluster_eps(self, frame, pts: np.ndarray, cam: np.ndarray) -> float:
        # neighbouring pixels lie about range / f apart, more on surfaces seen at a slant
        rng = float(np.median(np.linalg.norm(pts - cam, axis=1)))
        f = min(float(frame.intrinsics.fx), float(frame.intrinsics.fy))
        return max(self.settings.cluster_eps, 3.0 * rng / f)

    def observe(self, frame, q_arm=None, gripper_width=None) -> list[BlockObservation]:
        """Every block seen in ``frame`` (anything with depth, intrinsics, T_world_camera and,
        with a detector, rgb).  ``q_arm`` (rad) and ``gripper_width`` (m): the joint state at
        the capture, to remove the arm; None when the arm is out of view."""
        return self.observe_all(frame, q_arm, gripper_width)[0]

    def observe_all(
        self, frame, q_arm=None, gripper_width=None
    ) -> tuple[list[BlockObservation], list[np.ndarray]]:
        """:meth:`observe`, and the centroids (world, m) of the segments no block was accepted
        for (too few points or too poor a fit for any class: a far block seen from one side)."""
        return self.observe_scene(frame, q_arm, gripper_width)[:2]

    def observe_scene(
        self, frame, q_arm=None, gripper_width=None
    ) -> tuple[list[BlockObservation], list[np.ndarray], np.ndarray]:
        """:meth:`observe_all`, and the world points (N, 3) of :meth:`points`: all that
        stands on the table, seen or not as a block (a block outside every detector box, or
        rejected, still takes room)."""
        s = self.settings
        pts, px = self.points(frame, q_arm, gripper_width)
        if len(pts) < s.min_points:
            return [], [], pts
        table_z = self.workcell.table.top_z
        cam = np.asarray(frame.T_world_camera.translation, dtype=float)
        # (point indices, candidate templates, detector box, detector score, class prior)
        segments: list[tuple[np.ndarray, list | None, tuple | None, float, dict | None]] = []
        unboxed: set[int] = set()  # the segments of points outside every detector box
        eps = self._cluster_eps(frame, pts, cam)
        if self.detector is None:
            for idx in cluster(pts, eps, s.min_points, planar=True):
                segments.append((idx, None, None, 1.0, None))
        else:
            # strongest boxes first; a point belongs to one segment only (two boxes on one
            # block must not give it twice)
            claimed = np.zeros(len(pts), dtype=bool)
            dets = [
                d
                for d in sorted(self.detector.detect(frame.rgb), key=lambda d: -d.score)
                if d.score >= s.min_detector_score and d.class_name in BLOCK_CLASSES
            ]
            priors = self.class_priors(frame, [d.bbox_xyxy for d in dets])
            for det, prior in zip(dets, priors, strict=True):
                bbox, name, score = det.bbox_xyxy, det.class_name, det.score
                # Boxes are often a few pixels short of a tall block's top: grow them.
                mu, mv = self._box_margin(bbox)
                grown = (bbox[0] - mu, bbox[1] - mv, bbox[2] + mu, bbox[3] + mv)
                inside = np.flatnonzero(_in_box(px, grown) & ~claimed)
                in_box = _in_box(px, bbox)
                parts = cluster(pts[inside], eps, s.min_points, planar=True)
                if not parts:
                    continue
                # The detector's box gives the segment, its second stage (the classifier) the
                # class prior; the registration against every plausible template (pruned by
                # extent) weighs that prior with the geometric fit.
                cands = (
                    None
                    if s.detector_class_hint == "none"
                    else distinct_templates(similar_classes(name))
                )
                claimed[inside[parts[0]]] = True
                segments.append(
                    (inside[parts[0]], cands, tuple(map(float, bbox)), float(score), prior)
                )
                # Another cluster in the box, apart in depth, is another block (a small one
                # hidden but for its top behind a long one shares its box): a segment of its
                # own, any class, kept only if its registration scores well.
                for part in parts[1:]:
                    if in_box[inside[part]].sum() >= 2 * s.min_points:
                        claimed[inside[part]] = True
                        segments.append((inside[part], None, None, float(score), None))
            # a block the detector missed: what no box claimed, clustered, is a segment too,
            # kept only if one block explains it as well as a fit that needs no fallback
            rest = np.flatnonzero(~claimed)
            for part in cluster(pts[rest], eps, s.min_points, planar=True):
                if len(part) >= 2 * s.min_points:
                    unboxed.add(len(segments))
                    segments.append((rest[part], None, None, 1.0, None))
        # a segment cut by the image border is a lower bound on its block: what the border
        # hides could make it any longer class, so it is not read (seen, as an unread segment)
        h, w = np.shape(frame.depth)
        kept = [not _touches_border(px[idx], h, w, s.border_px) for idx, *_ in segments]
        pairs = list(zip(segments, kept, strict=True))
        cut_off = [pts[seg[0]].mean(axis=0) for seg, keep in pairs if not keep]
        unboxed = {sum(kept[:k]) for k in unboxed if kept[k]}
        segments = [seg for seg, keep in pairs if keep]
        for listener in self.listeners:
            listener.on_segments(frame, [pts[seg[0]] for seg in segments])
        # touching blocks of different colours are different blocks (perception/colour_split.py)
        rgb = getattr(frame, "rgb", None)
        split: set[int] = set()  # the segments that are parts of a segment split by colour
        if rgb is not None and s.colour_split.enabled:
            by_colour, unboxed_parts = [], set()
            for j, (idx, cands, bbox, score, prior) in enumerate(segments):
                parts = colour_parts(rgb, px[idx], pts[idx], s.min_points, s.colour_split)
                for part in parts:
                    if len(parts) > 1:
                        split.add(len(by_colour))
                    if j in unboxed:
                        unboxed_parts.add(len(by_colour))
                    one = len(parts) == 1
                    by_colour.append(
                        (idx[part], cands if one else None, bbox, score, prior if one else None)
                    )
            segments, unboxed = by_colour, unboxed_parts
        # which segment each pixel's point belongs to: template points behind another
        # segment (or behind the arm, the box: label -1) are occluded, not missing
        labels = np.full(np.shape(frame.depth), -1, dtype=np.int32)
        for k, (idx, *_) in enumerate(segments):
            labels[px[idx, 0], px[idx, 1]] = k
        view = SceneView.from_frame(frame, labels, table_z + s.min_height)
        read = [
            self._read(pts[idx], px[idx], cands, k, view, cam, k in split, k in unboxed, prior)
            for k, (idx, cands, _, _, prior) in enumerate(segments)
        ]
        if rgb is not None and s.colour_split.enabled:
            segments, read = self._join_fragments(segments, read, pts, px, rgb, view, cam, eps)
        for k in range(len(segments)):
            if s.touching_cuts and self._weak(read[k][0]):
                parts = self._split_touching(segments[k][0], read[k][0], pts, px, view, cam)
                if parts is not None:
                    (a, found_a, b, found_b), (_, _, bbox, score, _) = parts, segments[k]
                    segments[k], read[k] = (a, None, bbox, score, None), (found_a, None)
                    segments.append((b, None, bbox, score, None))
                    read.append((found_b, None))
        out, rejected = [], cut_off
        on_block: list[tuple[int, np.ndarray]] = []  # (index in out, centroid) read on a block
        for (idx, _, bbox, det_score, _), (found, raised) in zip(segments, read, strict=True):
            # the geometric evidence decides whether the block is there; the detector's score
            # only scales the reported confidence (its box has already passed its threshold)
            if not found or any(x.score < s.min_confidence for x in found):
                rejected.append(pts[idx].mean(axis=0))
                continue
            if raised is not None:
                on_block.append((len(out), pts[idx].mean(axis=0)))
            for x in found:
                out.append(
                    BlockObservation(
                        class_name=x.class_name,
                        face=x.face,
                        T_world_block=x.T_world_block,
                        confidence=float(np.clip(x.score * det_score, 0.0, 1.0)),
                        fitness=x.fitness,
                        coverage=x.coverage,
                        rmse_mm=x.rmse_mm,
                        n_points=x.n_points,
                        bbox_px=bbox,
                        runner_up=x.runner_up,
                        class_margin=x.class_margin,
                    )
                )
        # a block read resting above the table must rest on something
        # (held by a block read below it, or by something seen under it)
        unsupported = {
            i
            for i, _ in on_block
            if not any(supports(o, out[i], table_z) for j, o in enumerate(out) if j != i)
            and not stands_on_something(out[i], pts, table_z, s.min_height, s.min_points // 2)
        }
        rejected += [c for i, c in on_block if i in unsupported]
        out = [o for i, o in enumerate(out) if i not in unsupported]
        return out, rejected, pts

    def _weak(self, found: list) -> bool:
        """Whether a reading does not explain its segment as a plain fit must (or is none)."""
        s = self.settings
        return len(found) != 1 or (
            found[0].fitness < s.heap_below_fitness or found[0].coverage < s.free_below_coverage
        )

    def _read(self, seg, seg_px, cands, k, view, cam, split: bool, unboxed: bool, prior=None):
        """The blocks (a list, bottom-up) segment ``k`` (world points ``seg``, their pixels
        ``seg_px``) shows, and the reading resting on another block if that is the one
        (else None): one block on the table (:func:`identify`), on a block's top for a
        colour part above the table (:func:`on_support`), a heap (:func:`split_heap`, not
        for a colour part: the colour split has told a heap of two colours apart already and
        a part's hidden remnant is no heap), one block in any orientation
        (:func:`identify_free`, accepted only when it explains the segment as a plain fit
        must: free in 6 DoF it fits fragments too).  ``unboxed``: outside every detector
        box, kept only if explained that well.  ``prior``: the class distribution of the
        segment's detector box (:meth:`class_priors`), for :func:`identify`."""
        s = self.settings
        table_z = self.workcell.table.top_z
        r = identify(seg, table_z, cands, cam, s.registration, view=view, label=k, prior=prior)
        raised = None
        if r is None or r.fitness < s.heap_below_fitness:
            raised = on_support(seg, table_z, r, s.registration, cam, view, k)
            r = raised if raised is not None else r
        found = [r] if r is not None else []
        if not split and (r is None or r.fitness < s.heap_below_fitness):
            heap = split_heap(
                seg, seg_px, table_z, r, s.registration, cam, view, k,
                s.min_confidence, s.min_points,
            )  # fmt: skip
            found = heap if heap is not None else found
        if len(found) <= 1 and self._weak(found):
            free = identify_free(seg, table_z, cam, s.registration, view, k)
            if free is not None and not self._weak([free]):
                if free.score > sum(x.score for x in found) + s.free_margin:
                    found = [free]
        if unboxed and self._weak(found):
            found = []
        return found, raised if len(found) == 1 and found[0] is raised else None

    def _split_touching(self, idx, found, pts, px, view, cam):
        """Two touching blocks of one colour in one segment (``idx`` into ``pts`` and
        ``px``, read weakly as ``found``): the segment cut across its longest horizontal axis
        (principal axis of its xy) at ``touching_cuts`` quantiles, each side read (the other
        occluding it), then every point given to the side whose block's surface lies nearer
        and both read again.  Returns (indices, reading) of both sides when both read well
        and together explain more of the points (score times points) than ``found`` by
        ``free_margin``; else None."""
        s = self.settings
        n = len(idx)
        if n < 4 * s.min_points:
            return None
        xy = pts[idx, :2] - pts[idx, :2].mean(axis=0)
        u = np.linalg.svd(xy, full_matrices=False)[2][0]
        t = xy @ u
        other = int(view.labels.max()) + 1
        best, best_value = None, sum(x.score for x in found) * n + s.free_margin * n

        def read_side(side, rest, label):
            v = view.relabelled(px[idx[side]], label).relabelled(
                px[idx[rest]], other + (label == other)
            )
            got, _ = self._read(pts[idx[side]], px[idx[side]], None, label, v, cam, True, False)
            return got

        for q in s.touching_cuts:
            side = t < np.quantile(t, q)
            if min(side.sum(), (~side).sum()) < s.min_points:
                continue
            fa, fb = read_side(side, ~side, other), read_side(~side, side, other + 1)
            if self._weak(fa) or self._weak(fb):
                continue
            # every point to the nearer block surface, both sides read again
            da = _surface_distance(pts[idx], fa[0])
            db = _surface_distance(pts[idx], fb[0])
            side = da <= db
            if min(side.sum(), (~side).sum()) < s.min_points:
                continue
            fa, fb = read_side(side, ~side, other), read_side(~side, side, other + 1)
            if self._weak(fa) or self._weak(fb):
                continue
            value = fa[0].score * side.sum() + fb[0].score * (~side).sum()
            if value > best_value:
                best, best_value = (idx[side], fa, idx[~side], fb), value
        return best

    def _join_fragments(self, segments, read, pts, px, rgb, view, cam, eps):
        """Segments of one colour that touch (within 2 ``eps``), one of them read weakly, are
        read as one: the union replaces them when its reading is not weak and explains more
        of their points (score times points) by ``free_margin`` (one block split between two
        detector boxes; two blocks of one colour each read well stay two)."""
        s = self.settings
        segments, read = list(segments), list(read)
        colour = [chromaticity(rgb[px[idx, 0], px[idx, 1]])[0].mean(axis=0) for idx, *_ in segments]

        def value(found, n):
            return sum(x.score for x in found) / max(len(found), 1) * n

        alive = [True] * len(segments)
        for k in range(len(segments)):
            for m in range(len(segments)):
                if m == k or not (alive[k] and alive[m]):
                    continue
                if not (self._weak(read[k][0]) or self._weak(read[m][0])):
                    continue
                if np.linalg.norm(colour[k] - colour[m]) >= s.colour_split.same_colour:
                    continue
                a, b = segments[k][0], segments[m][0]
                gap, _ = cKDTree(pts[a]).query(pts[b], distance_upper_bound=2.0 * eps)
                if not np.isfinite(gap).any():
                    continue
                union = np.concatenate([a, b])
                v = view.relabelled(px[b], k)
                found = self._read(pts[union], px[union], None, k, v, cam, True, False)
                apart = value(read[k][0], len(a)) + value(read[m][0], len(b))
                if self._weak(found[0]):
                    continue  # one block does not explain the two well either
                if value(found[0], len(union)) > apart + s.free_margin * len(union):
                    _, _, bbox, score, _ = segments[k]
                    segments[k], read[k], view = (union, None, bbox, score, None), found, v
                    colour[k] = chromaticity(rgb[px[union, 0], px[union, 1]])[0].mean(axis=0)
                    alive[m] = False
        keep = [i for i in range(len(segments)) if alive[i]]
        return [segments[i] for i in keep], [read[i] for i in keep]
