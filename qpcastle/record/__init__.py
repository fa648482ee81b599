"""Recording a run: a Rerun recording of everything the cell and the perception saw
(:mod:`.rerun_log`), the video's caption and camera inset (:mod:`.overlay`), and the taps on the
cell's interfaces that feed both (:mod:`.taps`).  Wired by :mod:`qpcastle.run`; the supervisor
does not know of it."""

from .overlay import VideoOverlay
from .rerun_log import RecordingUnavailable, RunRecording, class_colour
from .taps import Tap, TappedArm, TappedCamera, TappedDetector

__all__ = [
    "RecordingUnavailable",
    "RunRecording",
    "Tap",
    "TappedArm",
    "TappedCamera",
    "TappedDetector",
    "VideoOverlay",
    "class_colour",
]
