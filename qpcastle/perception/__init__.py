"""Perception: depth to world points, templates from the block geometry, kiss-icp registration,
and the VisionService (frame -> [BlockObservation]).  Imports only :mod:`qpcastle.model`."""

from .footprint import SegmentFeatures, segment_features
from .identification import identify
from .pointcloud import ARM_CHAIN, SelfFilter, cluster, depth_to_points, remove_workcell
from .registration import RegistrationResult, RegistrationSettings, register, wrap_yaw
from .service import Detector, VisionService, VisionSettings
from .templates import Template, all_templates, distinct_templates, get_template
from .types import BlockObservation
from .visibility import SceneView, self_visible

__all__ = [
    "ARM_CHAIN",
    "BlockObservation",
    "Detector",
    "RegistrationResult",
    "RegistrationSettings",
    "SceneView",
    "SegmentFeatures",
    "SelfFilter",
    "Template",
    "VisionService",
    "VisionSettings",
    "all_templates",
    "cluster",
    "depth_to_points",
    "distinct_templates",
    "get_template",
    "identify",
    "register",
    "remove_workcell",
    "segment_features",
    "self_visible",
    "wrap_yaw",
]
