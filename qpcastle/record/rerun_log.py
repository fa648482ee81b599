"""A run as a Rerun recording (``.rrd``), on a timeline of simulated seconds.

Entities (world frame, m; z up):

- ``world/sim/<body>``: every body of the MuJoCo world (the arm's links, the fingers, the
  blocks, the table and the box) with its visual geometry, logged once, and its pose at
  ``fps`` per simulated second (:meth:`RunRecording.attach`: a tick callback of the executor);
  ``arm/q/<joint>`` the joint positions (rad) at the same rate.
- ``world/camera``: the robot's camera, its pose and pinhole; ``world/camera/image`` each
  frame's colour image (JPEG) and ``world/camera/image/detections`` the detector's boxes with
  their class and score; ``world/camera_depth`` the depth (half resolution, its own pinhole).
- ``world/cloud``: the world points after the workcell and self filters; ``world/segments``:
  the point sets read as blocks (one colour each).
- ``world/belief/blocks``: every block the supervisor believes in, a box coloured by class;
  ``world/design/targets``: the targets, as boxes of the same colours.
- ``world/plan/tcp``: each planned tcp path; ``arm/tcp_lag_mm`` and ``arm/torque_ratio``: how
  each move was tracked.
- ``log/events``: the supervisor's states (the event log); ``kpi/<name>``: the run's KPIs
  (s) at its end.

The file is written to a temporary name beside ``path`` and renamed on :meth:`close` (never
half-written).
"""

from __future__ import annotations

import colorsys
import os
import uuid
from pathlib import Path

import mujoco
import numpy as np

from ..model.blocks import BLOCK_CLASSES

__all__ = ["RecordingUnavailable", "RunRecording", "class_colour"]

_CLASSES = list(BLOCK_CLASSES)
# at most this many points of a cloud are recorded (a random subset, the same seed each time)
_MAX_POINTS = 20000
# body poses and joint positions are sent this many samples at a time
_TICKS_PER_SEND = 250


class RecordingUnavailable(RuntimeError):
    """rerun-sdk is not installed."""


def class_colour(name: str) -> tuple[int, int, int]:
    """An RGB colour per block class (hues spaced around the circle; grey for others)."""
    if name not in _CLASSES:
        return (160, 160, 160)
    h = _CLASSES.index(name) / len(_CLASSES)
    r, g, b = colorsys.hsv_to_rgb(h, 0.75, 0.95)
    return (int(255 * r), int(255 * g), int(255 * b))


def _xyzw(wxyz) -> list[float]:
    w, x, y, z = (float(v) for v in wxyz)
    return [x, y, z, w]


def _quat_of(R: np.ndarray) -> list[float]:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return _xyzw(q)


class RunRecording:
    """Writes a run's recording to ``path`` (see the module's docstring).

    Args:
        path: the ``.rrd`` file to write.
        world: the simulated world (its bodies and geometry).
        fps: body poses and joint positions recorded per simulated second.

    Raises:
        RecordingUnavailable: rerun-sdk is not installed.
    """

    def __init__(self, path: str | Path, world, fps: float = 25.0, application: str = "qpcastle"):
        try:
            import rerun as rr
        except ImportError:
            raise RecordingUnavailable(
                "--record needs rerun-sdk: pip install rerun-sdk (or the project's [record] extra)"
            ) from None
        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self.world = world
        self.period = 1.0 / float(fps)
        self._next_t = -1.0
        self._ticks: list[tuple] = []
        self.rec = rr.RecordingStream(application, recording_id=str(uuid.uuid4()))
        self.rec.save(self._tmp)
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._rng = np.random.default_rng(0)
        self._bodies = self._log_geometry()

    # -- plumbing ----------------------------------------------------------------------------
    def _log(self, t: float | None, entity: str, *archetypes, static: bool = False) -> None:
        if t is not None:
            self.rec.set_time("sim", duration=float(t))
        self.rec.log(entity, *archetypes, static=static)

    def close(self) -> Path:
        """Finish the file and move it to ``path``."""
        self._send_ticks()
        self.rec.flush()
        self.rec.disconnect()
        os.replace(self._tmp, self.path)
        return self.path

    # -- the world ---------------------------------------------------------------------------
    def _log_geometry(self) -> list[tuple[int, str]]:
        """Every body's visual geoms (groups 0-2: the arm's links and fingers, the blocks'
        meshes, the table and the box), static in the body's frame; the moving bodies."""
        rr, m = self.rr, self.world.model
        moving = []
        for b in range(m.nbody):
            name = m.body(b).name or f"body{b}"
            entity = f"world/sim/{name}"
            geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and m.geom_group[g] <= 2]
            for g in geoms:
                shape = self._shape(g)
                if shape is None:
                    continue
                ge = f"{entity}/geom{g}"
                pose = rr.Transform3D(
                    translation=m.geom_pos[g].tolist(), quaternion=_xyzw(m.geom_quat[g])
                )
                self._log(None, ge, pose, shape, static=True)
            if b > 0 and self._moves(b):
                moving.append((b, entity))
            elif b > 0:  # welded to the world: its pose once
                self._log_body(None, b, entity, static=True)
        return moving

    def _moves(self, b: int) -> bool:
        """Whether body ``b`` or one of its ancestors has a joint (or is a mocap body)."""
        m = self.world.model
        while b > 0:
            if m.body_jntnum[b] > 0 or m.body_mocapid[b] >= 0:
                return True
            b = int(m.body_parentid[b])
        return False

    def _shape(self, g: int):
        rr, m = self.rr, self.world.model
        mat = int(m.geom_matid[g])
        rgba = m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[g]
        colour = [int(255 * c) for c in rgba]
        t, size = int(m.geom_type[g]), m.geom_size[g]
        T = mujoco.mjtGeom
        if t == T.mjGEOM_BOX:
            return rr.Boxes3D(half_sizes=[size.tolist()], colors=[colour], fill_mode="solid")
        if t == T.mjGEOM_CYLINDER:
            return rr.Cylinders3D(
                lengths=[2 * size[1]], radii=[size[0]], colors=[colour], fill_mode="solid"
            )
        if t == T.mjGEOM_CAPSULE:
            return rr.Capsules3D(
                lengths=[2 * size[1]],
                radii=[size[0]],
                translations=[[0.0, 0.0, -size[1]]],
                colors=[colour],
            )
        if t == T.mjGEOM_SPHERE:
            return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[colour], fill_mode="solid")
        if t == T.mjGEOM_MESH:
            mid = int(m.geom_dataid[g])
            v0, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
            f0, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
            return rr.Mesh3D(
                vertex_positions=m.mesh_vert[v0 : v0 + nv],
                triangle_indices=m.mesh_face[f0 : f0 + nf],
                albedo_factor=colour,
            )
        return None  # a plane (the floor)

    def _log_body(self, t, b: int, entity: str, static: bool = False) -> None:
        d = self.world.data
        pose = self.rr.Transform3D(translation=d.xpos[b].tolist(), quaternion=_xyzw(d.xquat[b]))
        self._log(t, entity, pose, static=static)

    def attach(self, executor) -> None:
        """Record the bodies' poses and the joint positions as the executor ticks."""
        executor.tick_callbacks.append(self._on_tick)

    def _on_tick(self) -> None:
        """Every ``1 / fps`` s of simulated time: the moving bodies' poses and the joint
        positions, kept and sent as columns ``_TICKS_PER_SEND`` samples at a time (one
        call per entity, not one per sample: a castle is some 2,000 samples of 20 bodies)."""
        t = self.world.time
        if t + 1e-9 < self._next_t:
            return
        self._next_t = t + self.period
        d = self.world.data
        ids = [b for b, _ in self._bodies]
        self._ticks.append((t, d.xpos[ids].copy(), d.xquat[ids].copy(), self.world.arm_qpos()))
        if len(self._ticks) >= _TICKS_PER_SEND:
            self._send_ticks()

    def _send_ticks(self) -> None:
        if not self._ticks:
            return
        rr = self.rr
        times = [tk[0] for tk in self._ticks]
        index = [rr.TimeColumn("sim", duration=times)]
        pos = np.stack([tk[1] for tk in self._ticks])  # (T, B, 3)
        quat = np.stack([tk[2] for tk in self._ticks])[..., [1, 2, 3, 0]]  # wxyz -> xyzw
        for k, (_, entity) in enumerate(self._bodies):
            cols = rr.Transform3D.columns(translation=pos[:, k], quaternion=quat[:, k])
            self.rec.send_columns(entity, index, cols)
        q = np.stack([tk[3] for tk in self._ticks])
        for j in range(q.shape[1]):
            entity = f"arm/q/joint{j + 1}"
            self.rec.send_columns(entity, index, rr.Scalars.columns(scalars=q[:, j]))
        self._ticks = []

    # -- the camera and the perception (sinks of qpcastle.record.taps.Tap) ------------------
    def on_frame(self, t: float, frame) -> None:
        import cv2

        rr = self.rr
        K = frame.intrinsics
        R, p = frame.T_world_camera.rotation, frame.T_world_camera.translation
        pose = rr.Transform3D(translation=p.tolist(), mat3x3=R)
        self._log(t, "world/camera", pose)
        self._log(
            None,
            "world/camera",
            rr.Pinhole(
                image_from_camera=K.K,
                resolution=[K.width, K.height],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.2,
            ),
        )
        ok, jpg = cv2.imencode(
            ".jpg", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85]
        )
        if ok:
            img = rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg")
            self._log(None, "world/camera/image", img)
        half = cv2.resize(
            np.nan_to_num(frame.depth, nan=0.0, posinf=0.0), (K.width // 2, K.height // 2),
            interpolation=cv2.INTER_NEAREST,
        )  # fmt: skip
        Kh = K.K * np.array([[0.5], [0.5], [1.0]])
        self._log(None, "world/camera_depth", pose)
        pin_h = rr.Pinhole(
            image_from_camera=Kh,
            resolution=[K.width // 2, K.height // 2],
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=0.2,
        )
        self._log(None, "world/camera_depth", pin_h)
        depth_mm = np.clip(1e3 * half, 0, 65535).astype(np.uint16)
        self._log(None, "world/camera_depth/depth", rr.DepthImage(depth_mm, meter=1000.0))

    def on_detections(self, t: float, rgb, detections) -> None:
        rr = self.rr
        boxes = [np.asarray(d.bbox_xyxy, dtype=float) for d in detections]
        labels = [f"{d.class_name} {d.score:.2f}" for d in detections]
        colours = [class_colour(d.class_name) for d in detections]
        arr = np.array(boxes).reshape(-1, 4)
        self._log(
            t,
            "world/camera/image/detections",
            rr.Boxes2D(array=arr, array_format=rr.Box2DFormat.XYXY, labels=labels, colors=colours),
        )

    def _subsample(self, points: np.ndarray, *per_point: np.ndarray):
        """``points`` (and arrays of a value per point), at most ``_MAX_POINTS`` of them."""
        if len(points) <= _MAX_POINTS:
            return (points, *per_point)
        keep = self._rng.choice(len(points), _MAX_POINTS, replace=False)
        return (points[keep], *(a[keep] for a in per_point))

    def on_points(self, t: float, frame, points) -> None:
        (p,) = self._subsample(np.asarray(points, dtype=float).reshape(-1, 3))
        self._log(t, "world/cloud", self.rr.Points3D(p, radii=0.0015, colors=[200, 200, 200]))

    def on_segments(self, t: float, frame, segments) -> None:
        pts = [np.asarray(s, dtype=float).reshape(-1, 3) for s in segments]
        if not pts:
            self._log(t, "world/segments", self.rr.Clear(recursive=False))
            return
        ids = np.concatenate([np.full(len(s), k) for k, s in enumerate(pts)])
        allp, ids = self._subsample(np.concatenate(pts), ids)
        self._log(t, "world/segments", self.rr.Points3D(allp, radii=0.002, class_ids=ids))

    # -- the arm's plans and moves -----------------------------------------------------------
    def on_plan(self, t: float, traj) -> None:
        if traj.T_world_tcp is None:
            return
        strip = np.asarray(traj.T_world_tcp)[::10, :3, 3]
        self._log(t, "world/plan/tcp", self.rr.LineStrips3D([strip], radii=0.002))

    def on_moved(self, t: float, outcome) -> None:
        self._log(t, "arm/tcp_lag_mm", self.rr.Scalars([float(outcome.max_tcp_err_mm)]))
        self._log(None, "arm/torque_ratio", self.rr.Scalars([float(outcome.max_torque_ratio)]))

    # -- the supervisor ----------------------------------------------------------------------
    def on_event(self, t: float, ev: dict, progress: bool = True) -> None:
        text = " ".join(str(ev.get(k, "")) for k in ("state", "block", "detail")).strip()
        level = "WARN" if ev.get("state") in ("RETRY", "RECOVER", "FAILED") else "INFO"
        self._log(t, "log/events", self.rr.TextLog(text, level=level))

    def on_beliefs(self, t: float, blocks, targets=()) -> None:
        """``blocks`` and ``targets``: (class name, ``T_world_block``) pairs (bottom centre)."""
        for entity, items in (("world/belief/blocks", blocks), ("world/design/targets", targets)):
            items = list(items)
            if not items and entity == "world/design/targets":
                continue
            self._log(t, entity, self._boxes(items, entity.endswith("targets")))

    def _boxes(self, items, wire: bool):
        centres, halves, quats, colours, labels = [], [], [], [], []
        for name, T in items:
            b = BLOCK_CLASSES.get(name)
            if b is None:
                continue
            h = np.array([0.5 * b.size[0], 0.5 * b.size[1], 0.5 * b.height])
            centres.append((T.translation + T.rotation @ np.array([0.0, 0.0, h[2]])).tolist())
            halves.append(h.tolist())
            quats.append(_quat_of(T.rotation))
            colours.append(class_colour(name))
            labels.append(name)
        return self.rr.Boxes3D(
            centers=centres,
            half_sizes=halves,
            quaternions=quats,
            colors=colours,
            labels=labels,
            fill_mode="majorwireframe" if wire else "solid",
        )

    def kpis(self, t: float, kpis: dict) -> None:
        """The run's KPIs (numbers only) as scalars at ``t``."""
        for k, v in kpis.items():
            if isinstance(v, int | float) and not isinstance(v, bool):
                self._log(t, f"kpi/{k}", self.rr.Scalars([float(v)]))
