"""The MuJoCo world behind the cell interfaces (:mod:`qpcastle.cell`): :class:`SimArm` (joint
states, gripper width, trajectory execution, the simulated clock) and :class:`SimCamera` (RGB-D
frames of the workcell camera).  :class:`VideoRecorder` renders an
overview camera at a fixed rate of simulated time while the arm moves, and writes an MP4.

Nothing here hands out ground truth: the supervisor gets encoder values and camera frames
(:class:`qpcastle.cell.Frame`, without the simulator's segmentation) only.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from ..cell import Frame, MotionOutcome
from ..traj.trajectory import JointTrajectory
from .camera import DepthNoise, RenderQuality, RGBDCamera
from .executor import Executor
from .world import World

__all__ = ["SimArm", "SimCamera", "VideoRecorder", "write_bytes_atomic"]


class SimArm:
    """:class:`~qpcastle.cell.ArmInterface` of a :class:`World`.

    Args:
        world: the simulation; executor: its executor (default a new one).
        gripper_timeout: simulated time (s) a gripper move may take at most.
    """

    def __init__(self, world: World, executor: Executor | None = None, gripper_timeout=1.0):
        self.world = world
        self.executor = executor if executor is not None else Executor(world)
        self.gripper_timeout = float(gripper_timeout)

    def joint_positions(self) -> np.ndarray:
        return self.executor.joint_positions()

    def gripper_width(self) -> float:
        return self.executor.gripper_width()

    def execute(
        self, traj: JointTrajectory, gripper_width: float | None = None, contact: bool = False
    ) -> MotionOutcome:
        res = self.executor.execute(traj, gripper_width=gripper_width, contact=contact)
        return MotionOutcome(
            res.duration_s, res.max_tcp_err_mm, res.max_torque_ratio, stopped=res.stopped
        )

    def move_gripper(self, width: float) -> float:
        return self.executor.move_gripper(width, timeout=self.gripper_timeout)

    def wait(self, seconds: float) -> None:
        if seconds > 0:
            self.executor.settle(seconds)

    def time(self) -> float:
        return self.world.time


class SimCamera:
    """:class:`~qpcastle.cell.CameraInterface` of one of the world's RGB-D cameras (depth noise
    on by default): the fixed one, or with ``wrist`` the one on the gripper
    (:class:`~qpcastle.sim.settings.WristCameraSettings`).  :meth:`capture` returns a
    :class:`~qpcastle.cell.Frame`: colour, depth, intrinsics, pose and time, without the
    segmentation of the simulator's :class:`~qpcastle.sim.camera.CameraFrame` (ground truth,
    for evaluation only)."""

    def __init__(
        self,
        world: World,
        noise: DepthNoise | None = None,
        seed: int | None = 0,
        width: int | None = None,
        height: int | None = None,
        wrist: bool = False,
    ):
        cam = world.settings.wrist_camera if wrist else world.settings.camera
        if wrist and not cam.enabled:
            raise ValueError("SimCamera: the world has no wrist camera (wrist_camera.enabled)")
        if wrist:  # a short-range sensor: its own depth range, the same noise model
            base = noise if noise is not None else DepthNoise()
            noise = base.model_copy(update={"min_range": cam.min_range, "max_range": cam.max_range})
        self.world = world
        self.camera = RGBDCamera(
            world.model,
            cam.name,
            width if width is not None else cam.width,
            height if height is not None else cam.height,
            noise=noise,
            seed=seed,
        )
        #: What happens to every frame on its way out (a fault injector's dead frames).
        self.filters: list[Callable[[Frame], Frame]] = []

    def capture(self) -> Frame:
        self.world.forward()
        f = self.camera.capture(self.world.data)
        frame = Frame(
            rgb=f.rgb,
            depth=f.depth,
            intrinsics=f.intrinsics,
            T_world_camera=f.T_world_camera,
            time=f.timestamp,
        )
        for fn in self.filters:
            frame = fn(frame)
        return frame

    def close(self) -> None:
        self.camera.close()


class VideoRecorder:
    """Frames of a free overview camera every 1 / ``fps`` s of simulated time, then an MP4.

    Attach with :meth:`attach` (a tick callback of the executor).  The overview looks at the
    table from the side of the final stand, framed on the table and the build.
    ``overlay(image, t)``, if given, draws on each frame (a caption, an inset) before it is
    kept.  Frames are encoded as they come (mp4v, to a temporary file), not held in memory:
    an eight-block castle is some 900 frames of 2.8 MB at 1280 x 720.
    """

    def __init__(
        self,
        world: World,
        width: int = 1280,
        height: int = 720,
        fps: float = 10.0,
        overlay: Callable[[np.ndarray, float], np.ndarray] | None = None,
    ):
        self.world = world
        self.overlay = overlay
        self.fps = float(fps)
        self.width, self.height = int(width), int(height)
        m = world.model
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), self.width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), self.height)
        m.vis.quality.shadowsize = min(int(m.vis.quality.shadowsize), 1024)
        self._renderer = mujoco.Renderer(m, self.height, self.width)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        # the whole table from the side of the final stand: the build in front, broadside,
        # the blocks on the table behind it, the box at the back
        cam.lookat[:] = (0.60, 0.48, 0.88)
        cam.distance = 1.35
        cam.azimuth = 270.0
        cam.elevation = -40.0
        self.view = cam
        #: frames written so far
        self.n_frames = 0
        self._writer = None
        self._tmp: str | None = None
        self._next_t = self.t0 = world.time  # the simulated time its first frame shows (s)
        self._quality = RenderQuality()

    def attach(self, executor: Executor) -> None:
        executor.tick_callbacks.append(self._on_tick)

    def _on_tick(self) -> None:
        if self.world.time + 1e-9 >= self._next_t:
            img = self.render()
            if self.overlay is not None:
                img = self.overlay(img, self.world.time)
            self._write(img)
            self._next_t += 1.0 / self.fps

    def _write(self, img: np.ndarray) -> None:
        import cv2

        if self._writer is None:
            fd, self._tmp = tempfile.mkstemp(suffix=".mp4", prefix="qpcastle-video-")
            os.close(fd)
            fourcc = cv2.VideoWriter_fourcc(*"mp4v")
            self._writer = cv2.VideoWriter(self._tmp, fourcc, self.fps, (self.width, self.height))
        self._writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        self.n_frames += 1

    def render(self) -> np.ndarray:
        """The overview image (H, W, 3) uint8 of the current state."""
        self._renderer.update_scene(self.world.data, self.view)
        return self._renderer.render().copy()

    def snapshot(self, path: str | Path) -> Path:
        """Write the current overview as a PNG (atomically)."""
        import cv2

        path = Path(path)
        img = cv2.cvtColor(self.render(), cv2.COLOR_RGB2BGR)
        ok, buf = cv2.imencode(".png", img)
        if not ok:
            raise RuntimeError("PNG encoding failed")
        write_bytes_atomic(path, buf.tobytes())
        return path

    def write_mp4(self, path: str | Path) -> Path | None:
        """Finish the video and move it to ``path`` (atomically: copied beside it, then
        renamed); None without frames."""
        if self._writer is None or self._tmp is None:
            return None
        self._writer.release()
        self._writer = None
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(suffix=".mp4", dir=path.parent)
        os.close(fd)
        shutil.move(self._tmp, tmp)
        self._tmp = None
        os.replace(tmp, path)
        return path

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._tmp is not None and os.path.exists(self._tmp):
            os.unlink(self._tmp)
        self._tmp = None
        self._renderer.close()


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and a rename (never half-written)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=path.suffix, dir=path.parent)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)
