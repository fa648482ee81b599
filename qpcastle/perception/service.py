"""VisionService: one RGB-D frame (and the joint state) in, the blocks on the table out.

Pipeline: depth -> world points (:func:`depth_to_points`) -> table, box and out-of-table points
removed (:func:`remove_workcell`) -> arm and gripper removed (:class:`SelfFilter`, when the
joint state is given) -> segments -> split by colour (:func:`colour_parts`) -> :func:`identify`
per segment (and :func:`split_heap` where one block explains it poorly).  Segments come from
Euclidean clustering (geometric-only mode, no detector) or from the detector's boxes.
"""

from __future__ import annotations

from typing import Literal, Protocol

import numpy as np
from pydantic import Field

from ..model.blocks import BLOCK_CLASSES
from ..model.config_io import StrictModel
from ..model.robot import RobotModel
from ..model.workcell import Workcell
from .colour_split import ColourSplitSettings, colour_parts
from .frame_check import FrameCheckSettings
from .heaps import on_support, split_heap
from .leaning import identify_free
from .pointcloud import SelfFilter, cluster, depth_to_points, remove_workcell
from .registration import RegistrationSettings, identify
from .templates import distinct_templates
from .types import BlockObservation
from .visibility import SceneView

__all__ = ["Detector", "VisionService", "VisionSettings", "similar_classes"]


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
    """

    def __init__(
        self,
        robot: RobotModel,
        workcell: Workcell | None = None,
        detector: Detector | None = None,
        settings: VisionSettings | None = None,
    ):
        self.robot = robot
        self.workcell = workcell if workcell is not None else robot.workcell
        self.detector = detector
        self.settings = settings if settings is not None else VisionSettings()
        self.self_filter = SelfFilter(robot)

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
        return pts, px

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
        # (point indices, candidate templates, detector box, detector score) per segment
        segments: list[tuple[np.ndarray, list | None, tuple | None, float]] = []
        eps = self._cluster_eps(frame, pts, cam)
        if self.detector is None:
            for idx in cluster(pts, eps, s.min_points, planar=True):
                segments.append((idx, None, None, 1.0))
        else:
            # strongest boxes first; a point belongs to one segment only (two boxes on one
            # block must not give it twice)
            claimed = np.zeros(len(pts), dtype=bool)
            for det in sorted(self.detector.detect(frame.rgb), key=lambda d: -d.score):
                bbox, name, score = det.bbox_xyxy, det.class_name, det.score
                if score < s.min_detector_score or name not in BLOCK_CLASSES:
                    continue
                # Boxes are often a few pixels short of a tall block's top: grow them.
                mu, mv = self._box_margin(bbox)
                grown = (bbox[0] - mu, bbox[1] - mv, bbox[2] + mu, bbox[3] + mv)
                inside = np.flatnonzero(_in_box(px, grown) & ~claimed)
                in_box = _in_box(px, bbox)
                parts = cluster(pts[inside], eps, s.min_points, planar=True)
                if not parts:
                    continue
                # The detector's box gives the segment; its class only orders nothing here: the
                # registration against every plausible template (pruned by extent) decides the
                # class, since the shipped detector confuses same-size variants.
                cands = (
                    None
                    if s.detector_class_hint == "none"
                    else distinct_templates(similar_classes(name))
                )
                claimed[inside[parts[0]]] = True
                segments.append((inside[parts[0]], cands, tuple(map(float, bbox)), float(score)))
                # Another cluster in the box, apart in depth, is another block (a small one
                # hidden but for its top behind a long one shares its box): a segment of its
                # own, any class, kept only if its registration scores well.
                for part in parts[1:]:
                    if in_box[inside[part]].sum() >= 2 * s.min_points:
                        claimed[inside[part]] = True
                        segments.append((inside[part], None, None, float(score)))
        # touching blocks of different colours are different blocks (perception/colour_split.py)
        rgb = getattr(frame, "rgb", None)
        split: set[int] = set()  # the segments that are parts of a segment split by colour
        if rgb is not None and s.colour_split.enabled:
            by_colour = []
            for idx, cands, bbox, score in segments:
                parts = colour_parts(rgb, px[idx], pts[idx], s.min_points, s.colour_split)
                for part in parts:
                    if len(parts) > 1:
                        split.add(len(by_colour))
                    by_colour.append((idx[part], cands if len(parts) == 1 else None, bbox, score))
            segments = by_colour
        # which segment each pixel's point belongs to: template points behind another
        # segment (or behind the arm, the box: label -1) are occluded, not missing
        labels = np.full(np.shape(frame.depth), -1, dtype=np.int32)
        for k, (idx, *_) in enumerate(segments):
            labels[px[idx, 0], px[idx, 1]] = k
        view = SceneView.from_frame(frame, labels, table_z + s.min_height)
        out, rejected = [], []
        for k, (idx, cands, bbox, det_score) in enumerate(segments):
            r = identify(pts[idx], table_z, cands, cam, s.registration, view=view, label=k)
            # a block of a heap told from the one below by its colour rests on that one's top
            if r is None or r.fitness < s.heap_below_fitness:
                raised = on_support(
                    pts[idx], table_z, r, s.registration, cam, view, k,
                    min_fitness=s.heap_below_fitness,
                )  # fmt: skip
                r = raised if raised is not None else r
            found = [r] if r is not None else []
            if k not in split and (r is None or r.fitness < s.heap_below_fitness):
                # one block on the table does not explain it: a block lying on another?
                # (not for a part of a segment split by colour: that split has told the blocks
                # of a heap of two colours apart already, and a part's hidden remnant is no
                # heap)
                heap = split_heap(
                    pts[idx], px[idx], table_z, r, s.registration, cam, view, k,
                    s.min_confidence, s.min_points,
                )  # fmt: skip
                found = heap if heap is not None else found
            weak = not found or (
                found[0].fitness < s.heap_below_fitness or found[0].coverage < s.free_below_coverage
            )
            if len(found) <= 1 and weak:
                # nor a heap: one block in any orientation, such as one leaning on another?
                free = identify_free(pts[idx], table_z, cam, s.registration, view, k)
                # free in 6 DoF it fits fragments too: it must explain the segment and the
                # view as well as a fit that needs no fallback does
                good = free is not None and (
                    free.fitness >= s.heap_below_fitness and free.coverage >= s.free_below_coverage
                )
                if good and free.score > sum(x.score for x in found) + s.free_margin:
                    found = [free]
            # the geometric evidence decides whether the block is there; the detector's score
            # only scales the reported confidence (its box has already passed its threshold)
            if not found or any(x.score < s.min_confidence for x in found):
                rejected.append(pts[idx].mean(axis=0))
                continue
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
                    )
                )
        return out, rejected, pts
