"""The MuJoCo model of the UR5 and its workcell, built from the URDF with ``mujoco.MjSpec``.

Frames (all world: the table-corner frame of :mod:`qpcastle.model.workcell`, z up, metres):
- body ``base_link`` sits at the ceiling mount ``workcell.T_world_base`` (upside down); every
  other link body is placed by the URDF joints, so body ``<link>`` is Pinocchio's frame ``<link>``.
- site ``tcp`` coincides with the URDF link ``tcp`` (tool centre point; z approach, x closing).
- site ``wrist_centre`` is the origin of ``wrist_3_link`` (intersection of the wrist-2 and wrist-3
  axes), the point of :meth:`qpcastle.model.RobotModel.wrist_centre`.
- geom ``table``: the table slab (top at ``table.top_z``); geom ``box``: the electronics box;
  geom ``floor``: a plane at z = 0.  All three hang on the world body.

Joints keep the URDF names and ranges (``JOINT_NAMES``), and qpos is in the same order as
Pinocchio's q.  The URDF carries ``<compiler fusestatic="false"/>`` so the fixed frames ``tool0``,
``tcp`` and ``base`` stay bodies.  Arm collision geoms are named ``<link>_collision``
(:func:`arm_geom_names`).

:func:`build_arm_spec` returns the spec, not a compiled model, so that later stages (gripper,
blocks, camera) can add to it before compiling.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from .robot import ARM_LINKS, JOINT_NAMES, RobotModel

__all__ = [
    "quat_wxyz",
    "ARM_LINKS",
    "OBSTACLE_GEOMS",
    "TCP_PROBE_GEOM",
    "build_arm_spec",
    "build_arm_model",
    "arm_geom_names",
    "arm_geom_ids",
    "collision_geom_name",
]

#: Static obstacles the arm must keep clear of.
OBSTACLE_GEOMS = ("table", "box")
#: Optional sphere at the tcp, an IK clearance probe (see :func:`build_arm_spec`).
TCP_PROBE_GEOM = "tcp_probe"

_TABLE_RGBA = (0.55, 0.42, 0.30, 1.0)
_BOX_RGBA = (0.25, 0.25, 0.28, 1.0)
_FLOOR_RGBA = (0.80, 0.80, 0.80, 1.0)
_PROBE_GROUP = 4  # hidden by default in the viewer; never shown with the visual groups 0-2


def collision_geom_name(link: str) -> str:
    """Name of the collision geom of an arm link (``<link>_collision``)."""
    return f"{link}_collision"


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """MuJoCo's (w, x, y, z) unit quaternion of a rotation matrix R (3, 3)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=float).ravel())
    return quat


def build_arm_spec(robot: RobotModel, tcp_probe_radius: float | None = None) -> mujoco.MjSpec:
    """MuJoCo spec of the arm at its ceiling mount, with the table, the box and a floor.

    Args:
        robot: the Pinocchio model; gives the URDF path and the workcell (mount, table, box).
        tcp_probe_radius: if given (m, > 0), a sphere ``tcp_probe`` of this radius at the tcp
            (group 4), so that collision avoidance can keep the tool centre point itself off
            the table and the box (the URDF's gripper envelope ends 0.06 m short of the tcp).
            The probe would collide with a grasped block, so a simulation world must build
            without it (the default).

    Returns:
        The spec (uncompiled).  ``spec.compile()`` or :func:`build_arm_model` gives the model.

    Raises:
        ValueError: a joint of the URDF is not in ``JOINT_NAMES`` order, or a bad probe radius.
    """
    r = tcp_probe_radius
    if r is not None and not (np.isfinite(r) and r > 0):
        raise ValueError(f"tcp_probe_radius: expected a positive length (m), got {r}")
    spec = mujoco.MjSpec.from_file(str(robot.urdf_path))
    spec.modelname = "qpcastle_arm"
    names = tuple(j.name for j in spec.joints)
    if names != JOINT_NAMES:
        raise ValueError(f"{robot.urdf_path}: MuJoCo joints {names}, expected {JOINT_NAMES}")

    # The URDF root link is a child of the world; placing it places the whole arm.
    T_world_base = robot.workcell.T_world_base
    base = spec.body("base_link")
    base.pos = T_world_base.translation.copy()
    base.quat = quat_wxyz(T_world_base.rotation)

    for geom in spec.geoms:
        link = geom.parent.name
        if link not in ARM_LINKS:
            raise ValueError(f"{robot.urdf_path}: unexpected collision geom on link '{link}'")
        geom.name = collision_geom_name(link)

    spec.body("tcp").add_site(name="tcp", size=[0.005, 0.0, 0.0], rgba=[1.0, 0.2, 0.2, 1.0])
    spec.body("wrist_3_link").add_site(
        name="wrist_centre", size=[0.005, 0.0, 0.0], rgba=[0.2, 0.2, 1.0, 1.0]
    )
    if tcp_probe_radius is not None:
        spec.body("tcp").add_geom(
            name=TCP_PROBE_GEOM,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[tcp_probe_radius, 0.0, 0.0],
            group=_PROBE_GROUP,
            mass=0.0,
            rgba=[1.0, 0.2, 0.2, 0.3],
        )

    cell = robot.workcell
    world = spec.worldbody
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=cell.table.center,
        size=0.5 * cell.table.size,
        rgba=_TABLE_RGBA,
    )
    world.add_geom(
        name="box",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=np.array(cell.box.center, dtype=float),
        size=0.5 * np.array(cell.box.size, dtype=float),
        rgba=_BOX_RGBA,
    )
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        pos=[0.5, 0.4, 0.0],
        size=[3.0, 3.0, 0.1],
        rgba=_FLOOR_RGBA,
    )
    return spec


def build_arm_model(robot: RobotModel, tcp_probe_radius: float | None = None) -> mujoco.MjModel:
    """Compiled :func:`build_arm_spec`."""
    return build_arm_spec(robot, tcp_probe_radius).compile()


def arm_geom_names(model: mujoco.MjModel, links: Sequence[str] | None = None) -> tuple[str, ...]:
    """Names of the arm's collision geoms on ``links`` (default: all of :data:`ARM_LINKS`),
    in the order of ``links``, plus the tcp probe when ``links`` is None and the model has one.

    Raises:
        ValueError: a link that is not an arm link of the model.
    """
    chosen = ARM_LINKS if links is None else tuple(links)
    names = []
    for link in chosen:
        if link not in ARM_LINKS:
            raise ValueError(f"'{link}' is not an arm link; expected one of {ARM_LINKS}")
        name = collision_geom_name(link)
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) < 0:
            raise ValueError(f"model has no geom '{name}'")
        names.append(name)
    if links is None and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, TCP_PROBE_GEOM) >= 0:
        names.append(TCP_PROBE_GEOM)
    return tuple(names)


def arm_geom_ids(model: mujoco.MjModel, links: Sequence[str] | None = None) -> np.ndarray:
    """Geom ids of :func:`arm_geom_names` (same order)."""
    names = arm_geom_names(model, links)
    geom = mujoco.mjtObj.mjOBJ_GEOM
    return np.array([mujoco.mj_name2id(model, geom, n) for n in names], dtype=int)
