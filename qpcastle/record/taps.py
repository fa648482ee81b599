"""Taps on the cell's interfaces: what crosses them, fanned out to the sinks that record a run.

The supervisor talks to the cell through :mod:`qpcastle.cell` and to the perception through
:class:`~qpcastle.perception.service.VisionService`; a recording must see the same things
without the supervisor knowing of it.  :class:`Tap` wraps the camera (:class:`TappedCamera`:
every frame), the arm (:class:`TappedArm`: every trajectory before it runs and how it ran),
the detector (:class:`TappedDetector`: every box) and listens to the vision service (the
filtered cloud and its segments) and the event log (the supervisor's states); each sink
(:class:`~qpcastle.record.rerun_log.RunRecording`, :class:`~qpcastle.record.overlay.VideoOverlay`)
implements the ``on_*`` methods it wants, each called with the robot clock's time (s) first.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["Tap", "TappedArm", "TappedCamera", "TappedDetector"]


class Tap:
    """Fans out ``kind`` (``frame``, ``plan``, ``moved``, ``detections``, ``points``,
    ``segments``, ``event``, ``beliefs``) to every sink's ``on_<kind>(t, **data)``.

    Args:
        clock: the robot's clock (s).
    """

    def __init__(self, clock: Callable[[], float]):
        self.clock = clock
        self.sinks: list[object] = []

    def emit(self, kind: str, **data) -> None:
        t = float(self.clock())
        for sink in self.sinks:
            fn = getattr(sink, f"on_{kind}", None)
            if fn is not None:
                fn(t, **data)

    # the vision service's listener protocol (VisionService.listeners)
    def on_points(self, frame, points) -> None:
        self.emit("points", frame=frame, points=points)

    def on_segments(self, frame, segments) -> None:
        self.emit("segments", frame=frame, segments=segments)


class TappedCamera:
    """A :class:`~qpcastle.cell.CameraInterface` whose every frame is emitted (``frame``)."""

    def __init__(self, camera, tap: Tap):
        self._camera = camera
        self._tap = tap

    def capture(self):
        frame = self._camera.capture()
        self._tap.emit("frame", frame=frame)
        return frame

    def close(self) -> None:
        close = getattr(self._camera, "close", None)
        if close is not None:
            close()


class TappedArm:
    """An :class:`~qpcastle.cell.ArmInterface` whose trajectories are emitted before they run
    (``plan``) and with their outcome after (``moved``); the rest of the interface is the
    arm's own."""

    def __init__(self, arm, tap: Tap):
        self._arm = arm
        self._tap = tap

    def execute(self, traj, gripper_width=None, contact: bool = False):
        self._tap.emit("plan", traj=traj)
        out = self._arm.execute(traj, gripper_width, contact=contact)
        self._tap.emit("moved", outcome=out)
        return out

    def __getattr__(self, name):  # joint_positions, gripper_width, move_gripper, wait, time
        return getattr(self._arm, name)


class TappedDetector:
    """A detector whose every result is emitted (``detections``: the rgb image and boxes)."""

    def __init__(self, detector, tap: Tap):
        self._detector = detector
        self._tap = tap

    def detect(self, rgb):
        dets = self._detector.detect(rgb)
        self._tap.emit("detections", rgb=rgb, detections=dets)
        return dets

    def __getattr__(self, name):  # anything else (its settings, its device) as it is
        return getattr(self._detector, name)
