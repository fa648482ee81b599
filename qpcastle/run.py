"""``python -m qpcastle run``: one task from a configuration file, end to end.

This module is the wiring the architecture allows only the command line and the benchmarks:
it builds the simulated cell (:mod:`qpcastle.sim`) behind the supervisor's interfaces, runs the
:class:`~qpcastle.supervisor.machine.Supervisor`, then scores the result against ground truth
(:mod:`qpcastle.eval`) and writes the report, the event log, a video and a final snapshot.

Order of work: the configuration and everything it names are validated, and the castle design
is checked against geometry and reach, before the scene is generated or the arm moves.
"""

from __future__ import annotations

import functools
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .model.config_io import ConfigError, resolve_path
from .supervisor.config import RunConfig, config_hash, load_run_config
from .supervisor.report import BlockOutcome, RunReport

__all__ = ["RunOptions", "load_weights", "run_task", "main_run"]


@dataclass
class RunOptions:
    """Command-line options of a run (None: the configuration's value)."""

    config: str
    seed: int | None = None
    ik: str | None = None
    report: str | None = None
    out: str | None = None
    video: bool = True
    viewer: bool = False
    quiet: bool = False
    perception_s: float | None = None  # fixed perception charge (s): repeatable runs
    planning_s: float | None = None  # fixed planning charge per arm command (s)
    faults: tuple[str, ...] = ()  # faults injected (qpcastle.model.faults), with their defaults
    design: str | None = None  # a design file for the castle task (task.design_file)
    record: str | None = None  # a Rerun recording (.rrd) of the run (qpcastle.record)


def _out_dir(opts: RunOptions, cfg: RunConfig | None) -> Path:
    if opts.out is not None:
        return Path(opts.out)
    stem = Path(opts.config).stem
    seed = cfg.seed if cfg is not None else opts.seed
    return Path("runs") / f"{stem}-seed{seed}"


def _load(opts: RunOptions) -> RunConfig:
    cfg = load_run_config(opts.config)
    update = {}
    if opts.seed is not None:
        if opts.seed < 0:
            raise ConfigError(opts.config, "--seed", "a non-negative integer")
        update["seed"] = int(opts.seed)
    if opts.ik is not None:
        update["ik"] = cfg.ik.model_copy(update={"solver": opts.ik})
    if opts.perception_s is not None:
        if not 0.0 < opts.perception_s <= 10.0:
            raise ConfigError(opts.config, "--perception-s", "seconds in (0, 10]")
        sup = cfg.supervisor.model_copy(update={"perception_charge_s": float(opts.perception_s)})
        update["supervisor"] = sup
    if opts.planning_s is not None:
        if not 0.0 <= opts.planning_s <= 10.0:
            raise ConfigError(opts.config, "--planning-s", "seconds in [0, 10]")
        sup = update.get("supervisor", cfg.supervisor)
        charge = {
            "planning_charge_s": float(opts.planning_s),
            "charge_planning": opts.planning_s > 0,
        }
        update["supervisor"] = sup.model_copy(update=charge)
    if opts.faults:
        from .model.faults import FAULT_NAMES, FaultSpec

        bad = [f for f in opts.faults if f not in FAULT_NAMES]
        if bad:
            raise ConfigError(opts.config, "--fault", f"one of {', '.join(FAULT_NAMES)}")
        update["faults"] = list(cfg.faults) + [FaultSpec(name=f) for f in opts.faults]
    if opts.design is not None:
        if cfg.task.kind != "castle":
            raise ConfigError(opts.config, "--design", "a castle task (task.kind: castle)")
        if not resolve_path(opts.design).is_file():
            raise ConfigError(
                opts.config, "--design", f"an existing design file (got '{opts.design}')"
            )
        update["task"] = cfg.task.model_copy(update={"design": None, "design_file": opts.design})
    cfg = cfg.model_copy(update=update) if update else cfg
    if cfg.task.design_file is not None:
        from .design.file import load_design

        d = load_design(resolve_path(cfg.task.design_file))
        cfg = cfg.model_copy(update={"task": cfg.task.model_copy(update={"design": d.design})})
    return cfg


def _design_field(cfg: RunConfig, opts: RunOptions) -> tuple[str, str]:
    """The file and field a castle design's errors name."""
    if cfg.task.design_file is not None:
        return cfg.task.design_file, "design"
    return opts.config, "task.design"


def _scene(cfg: RunConfig, robot, sim_settings, source: str):
    from .sim.scenes import SceneSettings, SpawnRules, generate_scene, load_scene_yaml

    sc = cfg.scene
    if sc.file is not None:
        return load_scene_yaml(resolve_path(sc.file), robot.workcell)
    kind = cfg.task.kind
    if kind == "castle":
        classes = [d.class_name for d in cfg.task.design]
        if sc.distractors:
            rng = np.random.default_rng(cfg.seed + 7919)
            from .model.blocks import BLOCK_CLASSES

            classes += list(rng.choice(list(BLOCK_CLASSES), sc.distractors))
        spawn = SpawnRules()
        if sc.clear_final_stand:
            spawn = SpawnRules(final_stand_kinds=("single", "per_class", "towers", "castle"))
        settings = SceneSettings(
            kind="castle", classes=tuple(classes), postures=sc.postures, spawn=spawn
        )
    else:
        settings = SceneSettings(
            kind=kind, n_blocks=sc.n_blocks, classes=sc.classes, postures=sc.postures
        )
    try:
        return generate_scene(settings, cfg.seed, robot, sim_settings=sim_settings)
    except ValueError as exc:
        raise ConfigError(source, "scene", f"a scene that can be generated ({exc})") from None


def run_task(opts: RunOptions) -> tuple[RunReport, int]:
    """Run one task; returns the report (already written) and the exit code (0 success,
    1 failed or interrupted, 2 invalid input)."""
    wall0 = time.perf_counter()
    cfg: RunConfig | None = None
    try:
        cfg = _load(opts)
    except ConfigError as exc:
        out = _out_dir(opts, None)
        rep = RunReport(
            "invalid", "?", opts.seed or 0, opts.config, "", opts.ik or "", message=str(exc)
        )
        rep.write(Path(opts.report) if opts.report else out / "report.json")
        return rep, 2
    out = _out_dir(opts, cfg)
    report_path = Path(opts.report) if opts.report else out / "report.json"
    rep = RunReport(
        "invalid", cfg.task.kind, cfg.seed, opts.config, config_hash(cfg), cfg.ik.solver
    )
    try:
        return _run(cfg, opts, out, report_path, rep, wall0)
    except ConfigError as exc:
        rep.status, rep.message = "invalid", str(exc)
        rep.write(report_path)
        return rep, 2


@dataclass
class CellModels:
    """The models of the cell, loaded from its stage settings files: the workcell, the robot
    (Pinocchio) and its kinematic limits, the physics, trajectory and IK settings, and the
    IK ``solver`` the motion planner runs; :meth:`motion` puts them behind an arm."""

    workcell: object
    sim_settings: object
    traj_settings: object
    ik_settings: object
    robot: object
    limits: object
    solver: object

    @classmethod
    def load(
        cls,
        workcell: str,
        robot: str,
        sim: str,
        traj: str,
        ik: str,
        solver: str,
    ) -> CellModels:
        """From the files (errors name the file and the field: ConfigError)."""
        from .ik import load_ik_settings, make_solver
        from .model import RobotModel, load_workcell
        from .model.robot import load_robot_settings
        from .sim.settings import load_sim_settings
        from .traj import KinematicLimits
        from .traj.settings import load_traj_settings

        cell = load_workcell(workcell)
        robot_settings = load_robot_settings(robot)
        ik_settings = load_ik_settings(ik)
        model = RobotModel(urdf=robot_settings.urdf, workcell=cell)
        return cls(
            cell,
            load_sim_settings(sim),
            load_traj_settings(traj),
            ik_settings,
            model,
            KinematicLimits.from_robot(model, robot_settings),
            make_solver(solver, model, ik_settings),
        )

    def motion(self, arm):
        """The motion planner and executor behind ``arm`` (None: planning only)."""
        from .supervisor.motion import Motion

        return Motion(
            self.robot, arm, self.solver, self.limits, self.traj_settings, self.ik_settings.keepout
        )


def _run(cfg, opts, out: Path, report_path: Path, rep: RunReport, wall0: float):
    from .perception.service import VisionService
    from .sim import World
    from .sim.scenes import scene_world
    from .supervisor.machine import Supervisor
    from .supervisor.motion import MotionError
    from .supervisor.planner import task_targets, validate_design
    from .supervisor.report import EventLog
    from .supervisor.skills import SkillError

    src = opts.config
    models = CellModels.load(
        cfg.workcell, cfg.robot, cfg.sim, cfg.traj, cfg.ik.config, cfg.ik.solver
    )
    workcell, robot, sim_settings = models.workcell, models.robot, models.sim_settings
    motion_for = models.motion

    targets = None
    if cfg.task.kind == "castle":
        source, field = _design_field(cfg, opts)
        targets = validate_design(
            cfg.task.design,
            workcell,
            motion_for(None).reachable,
            source,
            field,
        )
    detector = classifier = None
    if cfg.perception.detector:
        from .perception.classifier import DEFAULT_CLASSIFIER_WEIGHTS, BlockClassifier
        from .perception.detector import DEFAULT_WEIGHTS, Detector

        p = cfg.perception
        stages = [("weights", p.weights, DEFAULT_WEIGHTS, Detector)]
        if p.classifier:
            stages.append(
                ("classifier_weights", p.classifier_weights, DEFAULT_CLASSIFIER_WEIGHTS,
                 BlockClassifier)
            )  # fmt: skip
        loaded = []
        for field, given, default, cls in stages:
            try:
                loaded.append(load_weights(resolve_path(given) if given else default, cls))
            except (OSError, ValueError) as exc:
                raise ConfigError(
                    src, f"perception.{field}", f"a readable weights file ({exc})"
                ) from None
        detector = loaded[0]
        classifier = loaded[1] if len(loaded) > 1 else None
    scene = _scene(cfg, robot, sim_settings, src)

    # -- the simulated cell ------------------------------------------------------------------
    from .eval import ContactMonitor, score_run, with_responses
    from .sim.camera import DepthNoise
    from .sim.robot_io import SimArm, SimCamera, VideoRecorder

    world = scene_world(scene, robot, sim_settings)
    arm = SimArm(world)
    noise = DepthNoise() if cfg.perception.depth_noise else DepthNoise(enabled=False)
    camera = SimCamera(world, noise=noise, seed=cfg.seed)
    wrist = None
    if sim_settings.wrist_camera.enabled and cfg.supervisor.second_look_margin > 0:
        wrist = SimCamera(world, noise=noise, seed=cfg.seed + 1, wrist=True)
    monitor = ContactMonitor(world)
    monitor.attach(arm.executor)
    # What crosses the cell's interfaces, for the recording and the video's overlay: the
    # supervisor is given tapped interfaces and knows nothing of them.
    from .record import Tap, TappedArm, TappedCamera

    tap = Tap(arm.time)
    recording = _open_recording(opts, world, tap, arm.executor)
    recorder = None
    if opts.video:
        from .record import VideoOverlay

        overlay = VideoOverlay()
        tap.sinks.append(overlay)
        recorder = VideoRecorder(world, overlay=overlay)
        recorder.attach(arm.executor)
    if targets is not None:
        score_targets = [(t.class_name, t.T_world_block) for t in targets]
    else:
        names = [b.class_name for b in scene.blocks]
        score_targets = [
            (t.class_name, t.T_world_block) for t in task_targets(cfg.task, names, workcell)
        ]
    faults = None
    if cfg.faults:
        from .sim.faults import FaultInjector

        faults = FaultInjector(
            world, arm.executor, camera, cfg.faults, cfg.seed, score_targets, robot
        ).attach()
    viewer = _open_viewer(world, arm, opts.viewer)
    vision = VisionService(robot, workcell, detector, cfg.perception.settings, classifier)
    _warm_up(vision, camera)
    if tap.sinks:
        _tap_vision(vision, tap)
    log = EventLog(out / "events.jsonl", arm.time, quiet=opts.quiet)
    cell_arm, cell_camera = (
        (TappedArm(arm, tap), TappedCamera(camera, tap)) if tap.sinks else (arm, camera)
    )
    motion = motion_for(cell_arm)
    # Every move in the event log (not on the progress lines): which one lagged, or stopped.
    motion.on_move = lambda kind, detail: log("MOVE", kind, detail, progress=False)
    sup = Supervisor(
        cfg.task,
        cfg.supervisor,
        workcell,
        cell_arm,
        cell_camera,
        motion,
        vision,
        targets,
        log,
        World.Q_HOME,
        world.gripper.open_width,
        wrist,
    )
    if tap.sinks:
        log.sinks.append(_event_sink(tap, sup))
    status, message = "failed", ""
    try:
        result = sup.run()
        status = "success" if result.success else "failed"
        rep.blocks = result.blocks
        rep.kpis = {
            **result.clock,
            "motion_s": result.motion_s,
            "total_sim_s": result.total_sim_s,
            "wall_s": time.perf_counter() - wall0,
            "supervisor_wall_s": result.wall_s,
        }
    except (MotionError, SkillError, KeyboardInterrupt) as exc:
        # Ctrl-C, or a move or skill the supervisor did not handle (the run failed): the
        # report keeps the outcomes so far and says why.
        if isinstance(exc, KeyboardInterrupt):
            status, message = "interrupted", "interrupted by the user (Ctrl-C)"
        else:
            status, message = "failed", f"stopped: {type(exc).__name__}: {exc}"[:400]
        rep.blocks = sup.outcomes or [BlockOutcome(-1, "", "")]
        rep.kpis = {
            **sup.clock_kpis,
            "motion_s": sup.motion.motion_s,
            "total_sim_s": arm.time(),
            "wall_s": time.perf_counter() - wall0,
        }
    finally:
        if status != "interrupted":
            sup.go_home()
        log.close()
    rep.kpis["max_tcp_err_mm"] = sup.motion.max_tcp_err_mm
    rep.kpis["protective_stops"] = sup.motion.stops
    rep.kpis["max_torque_ratio"] = sup.motion.max_torque_ratio
    # -- scoring (ground truth; the supervisor is done) --------------------------------------
    if faults is not None:
        faults.detach()
        rep.faults = with_responses(faults.report(), log.events)
    rep.score = score_run(world, arm.executor, score_targets, monitor)
    if status == "success" and rep.score["placed_ok"] < rep.score["required"]:
        message = "the supervisor's camera accepted every placement; ground truth did not"
    rep.status, rep.message = status, message
    files = {"events": str(out / "events.jsonl")}
    if recording is not None:
        recording.kpis(arm.time(), rep.kpis)
        files["recording"] = str(recording.close())
    if recorder is not None:
        snap = recorder.snapshot(out / "final.png")
        files["snapshot"] = str(snap)
        mp4 = recorder.write_mp4(out / "video.mp4")
        if mp4 is not None:
            files["video"] = str(mp4)
            rep.video = {
                "width": recorder.width,
                "height": recorder.height,
                "fps": recorder.fps,
                "frames": recorder.n_frames,
                "seconds": world.time - recorder.t0,
            }
        recorder.close()
    if viewer is not None:
        viewer.close()
    camera.close()
    if wrist is not None:
        wrist.close()
    rep.files = files
    rep.kpis["wall_s"] = time.perf_counter() - wall0
    rep.write(report_path)
    rep.files["report"] = str(report_path)
    return rep, 0 if status == "success" else 1


def _open_recording(opts: RunOptions, world, tap, executor):
    """The run's Rerun recording (``--record``), fed by ``tap`` and the executor's ticks;
    None without ``--record``.  Raises ConfigError if rerun-sdk is not installed."""
    if not opts.record:
        return None
    from .record import RecordingUnavailable, RunRecording

    try:
        recording = RunRecording(opts.record, world)
    except RecordingUnavailable as exc:
        raise ConfigError(opts.config, "--record", str(exc)) from None
    tap.sinks.append(recording)
    recording.attach(executor)
    return recording


def _tap_vision(vision, tap) -> None:
    """The vision service's detector and its points and segments, told to ``tap``."""
    from .record import TappedDetector

    if vision.detector is not None:
        vision.detector = TappedDetector(vision.detector, tap)
    vision.listeners.append(tap)


def _event_sink(tap, sup):
    """An event-log sink that tells ``tap`` each event, and, with each progress line (a
    state, not a move), the supervisor's belief (the blocks it tracks) and its targets."""

    def sink(ev: dict, progress: bool) -> None:
        tap.emit("event", ev=ev, progress=progress)
        if not progress:
            return
        blocks = [(o.class_name, o.T_world_block) for o in sup.world.observations]
        book = sup.c.book
        targets = [] if book is None else [(t.class_name, t.T_world_block) for t in book.targets]
        tap.emit("beliefs", blocks=blocks, targets=targets)

    return sink


def load_weights(path, cls):
    """The network ``cls.load(path)`` (the detector or its classifier), loaded once per
    process (and again when the file changes): a sweep's worker runs many tasks, and
    inference leaves the network as it was."""
    p = Path(path).resolve()
    return _load_weights(str(p), p.stat().st_mtime_ns, cls)


@functools.lru_cache(maxsize=8)
def _load_weights(path: str, mtime_ns: int, cls):
    return cls.load(path)


def _warm_up(vision, camera) -> None:
    """Build the templates and their lookup tables and run the detector once before the clock
    starts (what a robot does at boot, not per frame)."""
    from .perception.identification import prepare

    prepare(vision.settings.registration.coarse_voxel)
    if vision.detector is not None:
        cam = camera.camera
        rgb = np.zeros((cam.height, cam.width, 3), dtype=np.uint8)
        vision.detector.detect(rgb)
        if vision.classifier is not None:
            depth = np.ones((cam.height, cam.width), dtype=np.float32)
            vision.classifier.probabilities(rgb, depth, [(0.0, 0.0, 32.0, 32.0)], 500.0, 500.0)


def _open_viewer(world, arm, wanted: bool):
    if not wanted:
        return None
    import os

    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        print("--viewer: no display here; running without the viewer", file=sys.stderr)
        return None
    import mujoco.viewer

    v = mujoco.viewer.launch_passive(world.model, world.data)
    arm.executor.tick_callbacks.append(v.sync)
    return v


def main_run(opts: RunOptions) -> int:
    """Run and print a summary; returns the exit code."""
    rep, code = run_task(opts)
    if rep.status == "invalid":
        print(f"error: {rep.message}", file=sys.stderr)
        return code
    sc = rep.score or {}
    k = rep.kpis
    print(
        f"{rep.task} seed {rep.seed} ({rep.ik}): {rep.status}; placed_ok "
        f"{sc.get('placed_ok')}/{sc.get('required')}, max err {_f(sc.get('max_pos_err_mm'))} mm "
        f"/ {_f(sc.get('max_yaw_err_deg'))} deg, collisions {sc.get('collisions')}; "
        f"sim {k.get('total_sim_s', 0):.1f} s (perception {k.get('perception_s', 0):.1f} s, "
        f"planning {k.get('planning_s', 0):.1f} s, motion {k.get('motion_s', 0):.1f} s), "
        f"wall {k.get('wall_s', 0):.1f} s"
    )
    for name, path in rep.files.items():
        print(f"  {name}: {path}")
    return code


def _f(x) -> str:
    return "-" if x is None else f"{x:.2f}"
