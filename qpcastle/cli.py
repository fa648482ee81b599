"""Command line: ``python -m qpcastle <command>``.

Commands:
  ik     solve one tcp pose with a chosen solver and print the configuration
  traj   time a move between two grasp poses (ruckig or the report's law); .npz and PNG
  scene  generate a seeded scene (settled in MuJoCo) and save the camera's RGB and depth
  demo   the motion-core demo: grasp poses across the table, solved by every IK solver
  run    one task (A1-A4) from a YAML configuration: perceive, plan, build, verify, score
  design generate a random design of a tier, check a design file, draw one

Exit codes: 0 success, 1 a failed task (no IK solution), 2 invalid input.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .model.faults import FAULT_NAMES

__all__ = ["main"]


def _grasp_pose(x: float, y: float, z: float, yaw_deg: float):
    """A vertical table-top grasp: tcp z pointing down (world -z), closing axis at ``yaw_deg``."""
    from .traj.paths import grasp_pose

    return grasp_pose(x, y, z, np.deg2rad(yaw_deg))


def _solvers(robot, names: list[str]):
    from .ik import make_solver

    return [make_solver(n, robot) for n in names]


def _cmd_ik(args) -> int:
    from .model import RobotModel, load_workcell

    robot = RobotModel(workcell=load_workcell(args.workcell))
    T = _grasp_pose(args.x, args.y, args.z, args.yaw)
    (solver,) = _solvers(robot, [args.solver])
    res = solver.solve(T, np.zeros(6) if args.q0 is None else np.array(args.q0))
    print(
        f"{solver.name}: success={res.success} iterations={res.iterations} "
        f"pos_err={res.pos_err * 1e3:.4f} mm rot_err={np.rad2deg(res.rot_err):.4f} deg"
    )
    print("q [rad] =", np.array2string(res.q, precision=6, separator=", "))
    return 0 if res.success else 1


def _cmd_demo(args) -> int:
    from rich.console import Console
    from rich.table import Table

    from .model import RobotModel, load_workcell

    robot = RobotModel(workcell=load_workcell(args.workcell))
    solvers = _solvers(robot, ["analytic", "dls", "dls_restarts", "qp"])
    z = robot.workcell.table.top_z + 0.03
    spots = [(0.15, 0.30), (0.85, 0.30), (0.20, 0.70), (0.80, 0.70), (0.9655, 0.774), (0.5, 0.62)]
    q_home = np.array([0.0, -1.2, 1.6, -1.0, -1.5708, 0.0])  # over the table, tool down
    table = Table(
        title="qpcastle motion core: vertical grasps across the table (tcp 30 mm above the top)"
    )
    for col in (
        "x, y [m]",
        "solver",
        "ok",
        "iter",
        "pos err [mm]",
        "rot err [deg]",
        "wrist-centre r [m]",
    ):
        table.add_column(col)
    failures = 0
    for x, y in spots:
        T = _grasp_pose(x, y, z, 90.0)
        for s in solvers:
            res = s.solve(T, q_home)
            failures += not res.success
            table.add_row(
                f"{x:.3f}, {y:.3f}",
                s.name,
                "yes" if res.success else "no",
                str(res.iterations),
                f"{res.pos_err * 1e3:.2e}",
                f"{np.rad2deg(res.rot_err):.2e}",
                f"{robot.shoulder_distance(res.q):.3f}",
            )
    Console().print(table)
    return 0 if failures == 0 else 1


def _cmd_traj(args) -> int:
    from .ik import make_solver
    from .model import RobotModel, load_robot_settings, load_workcell
    from .traj import KinematicLimits, LinePath, to_joint_path, transfer_path
    from .traj.plot import plot_trajectory
    from .traj.settings import load_traj_settings
    from .traj.timing import constant_speed, ruckig_path

    robot = RobotModel(workcell=load_workcell(args.workcell))
    settings = load_traj_settings(args.traj_config)
    limits = KinematicLimits.from_robot(robot, load_robot_settings(args.robot_config))
    T0 = _grasp_pose(*args.start)
    T1 = _grasp_pose(*args.goal)
    path = (
        LinePath(T0, T1) if args.line else transfer_path(robot, T0, T1, settings.path.bezier_lift)
    )
    start = make_solver("analytic", robot).solve(T0, np.array([0.0, -1.2, 1.6, -1.0, -1.5708, 0.0]))
    if not start.success:
        raise ValueError(f"start pose {args.start}: no IK solution")
    jp = to_joint_path(path, make_solver("qp", robot), start.q, settings.path)
    rate = settings.ruckig.control_rate_hz
    if args.law == "ruckig":
        traj = ruckig_path(jp, limits, rate_hz=rate)
    else:
        traj = constant_speed(jp, settings.constant_speed.v_transfer, rate_hz=rate)
    print(
        f"{args.law}: {traj.duration:.3f} s, {len(traj.t)} samples at {rate:.0f} Hz, "
        f"path {jp.kind} {path.length:.3f} m"
    )
    if args.out:
        print(f"wrote {traj.save_npz(args.out)}")
    if args.plot:
        print(f"wrote {plot_trajectory(traj, args.plot, limits)}")
    return 0


def _cmd_scene(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .model import RobotModel, load_workcell
    from .sim import RGBDCamera, SceneSettings, generate_scene, save_scene_yaml, scene_world

    robot = RobotModel(workcell=load_workcell(args.workcell))
    postures = (
        ("upright",)
        if args.kind in ("single", "per_class")
        else ("upright", "side", "upside_down", "end")
    )
    settings = SceneSettings(kind=args.kind, n_blocks=args.n, postures=postures)
    scene = generate_scene(settings, args.seed, robot)
    world = scene_world(scene, robot)
    with RGBDCamera(world.model, width=args.width, height=args.height) as cam:
        frame = cam.capture(world.data)
    for i, b in enumerate(scene.blocks):
        x, y, z = b.position
        print(f"block {i}: {b.class_name:22s} {b.posture:12s} at ({x:.3f}, {y:.3f}, {z:.3f}) m")
    fig, axes = plt.subplots(1, 2, figsize=(16, 4.8))
    axes[0].imshow(frame.rgb)
    axes[0].set_title(f"{args.kind} scene, seed {args.seed}: camera RGB")
    im = axes[1].imshow(frame.depth, cmap="viridis")
    axes[1].set_title("metric depth (m), noise on; white: no return")
    fig.colorbar(im, ax=axes[1], fraction=0.03)
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(args.png, dpi=80)
    print(f"wrote {args.png}")
    if args.yaml:
        save_scene_yaml(scene, args.yaml)
        print(f"wrote {args.yaml}")
    return 0


def _cmd_run(args) -> int:
    from .run import RunOptions, main_run

    opts = RunOptions(
        config=args.config,
        seed=args.seed,
        ik=args.ik,
        report=args.report,
        out=args.out,
        video=not args.no_video,
        viewer=args.viewer,
        record=args.record,
        quiet=args.quiet,
        perception_s=args.perception_s,
        planning_s=args.planning_s,
        faults=tuple(args.fault or ()),
        design=args.design,
    )
    return main_run(opts)


def _cmd_graph(args) -> int:
    """Write the supervisor's per-target state machine, from the table it runs."""
    from .supervisor.states import mermaid

    text = mermaid()
    if args.out is None:
        print(text, end="")
        return 0
    from pathlib import Path

    from .supervisor.report import write_text_atomic

    path = Path(args.out)
    if path.suffix == ".md":
        text = "```mermaid\n" + text + "```\n"
    write_text_atomic(path, text)
    print(f"wrote {path}")
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="qpcastle",
        description="qpcastle: a ceiling-mounted UR5 that builds block castles in MuJoCo.",
    )
    p.add_argument("--workcell", default="config/workcell.yaml", help="workcell YAML")
    sub = p.add_subparsers(dest="command", required=True)
    ik = sub.add_parser("ik", help="solve one vertical grasp pose (tcp in world, metres, degrees)")
    ik.add_argument("x", type=float)
    ik.add_argument("y", type=float)
    ik.add_argument("z", type=float)
    ik.add_argument("--yaw", type=float, default=0.0, help="closing-axis yaw about world z (deg)")
    ik.add_argument(
        "--solver", default="analytic", choices=["analytic", "dls", "dls_restarts", "qp"]
    )
    ik.add_argument("--q0", type=float, nargs=6, help="initial configuration (rad)")
    ik.set_defaults(func=_cmd_ik)
    tr = sub.add_parser("traj", help="time a move between two vertical grasp poses")
    tr.add_argument(
        "--from",
        dest="start",
        type=float,
        nargs=4,
        required=True,
        metavar=("X", "Y", "Z", "YAW_DEG"),
    )
    tr.add_argument(
        "--to", dest="goal", type=float, nargs=4, required=True, metavar=("X", "Y", "Z", "YAW_DEG")
    )
    tr.add_argument("--law", choices=["ruckig", "constant_speed"], default="ruckig")
    tr.add_argument("--line", action="store_true", help="a straight line, not a Bézier transfer")
    tr.add_argument("--out", help="write the trajectory (.npz)")
    tr.add_argument("--plot", help="write a PNG of q, qd, qdd and jerk")
    tr.add_argument("--traj-config", default="config/traj.yaml")
    tr.add_argument("--robot-config", default="config/robot.yaml")
    tr.set_defaults(func=_cmd_traj)
    sc = sub.add_parser("scene", help="generate a seeded scene and save the camera's view")
    sc.add_argument("--kind", choices=["single", "per_class", "towers"], default="towers")
    sc.add_argument("--n", type=int, default=None, help="number of blocks")
    sc.add_argument("--seed", type=int, default=0)
    sc.add_argument("--width", type=int, default=1280)
    sc.add_argument("--height", type=int, default=720)
    sc.add_argument("--png", default="out/scene.png")
    sc.add_argument("--yaml", help="also write the settled scene as YAML")
    sc.set_defaults(func=_cmd_scene)
    demo = sub.add_parser("demo", help="solve grasp poses across the table with every solver")
    demo.set_defaults(func=_cmd_demo)
    run = sub.add_parser("run", help="run a task from a YAML configuration (the castle demo)")
    run.add_argument("--config", default="config/castle.yaml")
    run.add_argument("--seed", type=int, help="scene seed (default: the configuration's)")
    run.add_argument("--ik", choices=["qp", "dls"], help="IK solver (default: the config's)")
    run.add_argument("--report", help="report path (default: OUT/report.json)")
    run.add_argument("--out", help="output folder (default: runs/<config>-seed<seed>)")
    run.add_argument("--no-video", action="store_true", help="no MP4 video or PNG snapshot")
    run.add_argument("--viewer", action="store_true", help="open the MuJoCo viewer (a display)")
    run.add_argument(
        "--record",
        metavar="PATH.rrd",
        help="write a Rerun recording of the run (open it with: rerun PATH.rrd)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.add_argument(
        "--design",
        help="build this design file (python -m qpcastle design generate) instead of the "
        "configuration's (castle task)",
    )
    run.add_argument(
        "--perception-s",
        type=float,
        help="charge this many simulated seconds per camera frame instead of the measured "
        "compute time (repeatable runs)",
    )
    run.add_argument(
        "--planning-s",
        type=float,
        help="charge this many simulated seconds per arm command instead of the measured "
        "planning compute (0: none; with --perception-s, repeatable runs)",
    )
    run.add_argument(
        "--fault",
        action="append",
        choices=FAULT_NAMES,
        help="inject this fault into the simulation, with its defaults (repeatable; "
        "the configuration's faults: section sets them in full)",
    )
    run.set_defaults(func=_cmd_run)
    design = sub.add_parser("design", help="generate, check or draw a castle design file")
    dsub = design.add_subparsers(dest="design_cmd", required=True)
    gen = dsub.add_parser("generate", help="a random valid design of a tier (checked)")
    gen.add_argument("--tier", required=True, choices=["T1", "T2", "T3", "T4"])
    gen.add_argument("--seed", type=int, required=True)
    gen.add_argument("--out", required=True, help="the design file to write (YAML)")
    gen.add_argument("--no-check", action="store_true", help="skip the checks")
    chk = dsub.add_parser("check", help="validate a design file; says which block fails why")
    chk.add_argument("file")
    chk.add_argument("--no-physics", action="store_true", help="rules and reach only")
    drw = dsub.add_parser("draw", help="render a design alone in 3-D to a PNG")
    drw.add_argument("file")
    drw.add_argument("--png", required=True)
    design.set_defaults(func=_cmd_design)
    graph = sub.add_parser(
        "graph", help="write the supervisor's state machine (Mermaid) from the table it runs"
    )
    graph.add_argument("--out", help="file to write (.md: a fenced block; default: stdout)")
    graph.set_defaults(func=_cmd_graph)
    return p


def _cmd_design(args) -> int:
    from .design import generate_design, load_design, save_design

    if args.design_cmd == "generate":
        if args.no_check:
            design = generate_design(args.tier, args.seed)
        else:
            from .design.check import generate_valid_design

            design, _, refused = generate_valid_design(args.tier, args.seed)
            if refused:
                print(f"{refused} candidate design(s) of this seed refused by the checks")
        save_design(args.out, design)
        print(f"wrote {args.out}: {args.tier}, {len(design.design)} blocks")
        return 0
    design = load_design(args.file)
    if args.design_cmd == "check":
        from .design.check import check_design

        result = check_design(design, args.file, physics=not args.no_physics)
        moved = (
            f", largest motion when pushed {max(m.mm for m in result.stability.motions):.2f} mm"
            if result.stability is not None
            else ""
        )
        print(f"{args.file}: valid, {len(result.targets)} blocks{moved}")
        return 0
    from .design.draw import draw_design

    draw_design(design, args.png)
    print(f"wrote {args.png}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from .model.config_io import ConfigError

    args = _parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"qpcastle: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
