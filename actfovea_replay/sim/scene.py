"""Build one randomized tabletop scene as a ``mujoco.MjSpec`` around the robot's URDF.

:func:`sample_layout` draws everything random about an episode (a :class:`SceneLayout`) from a
``numpy.random.Generator``; :func:`build_spec` turns a robot URDF plus a layout into a MuJoCo
spec: the robot (compiled from the URDF text itself, fixed links kept as bodies so ``tcp``
exists), position actuators with gravity compensation, a table, graspable objects on free
joints, plates, cameras, lights and procedural textures. Ranges are the constants of
:mod:`actfovea_replay.sim.config`.

Body and geom names the simulator relies on: ``object{i}`` (body ``object{i}``, geom
``object{i}_geom``), ``plate{i}``, cameras ``agentview`` and ``wrist``, ``tcp_marker`` (a small
sphere at the tcp in geom group :data:`MARKER_GROUP`, hidden in RGB renders and collision-free).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final
from xml.etree import ElementTree

import mujoco
import numpy as np
import numpy.typing as npt

from actfovea_replay.sim import config as cfgc
from actfovea_replay.sim.robots import TABLE_TOP_Z_M, RobotSpec

__all__ = [
    "MARKER_GROUP",
    "ROBOT_CONTYPE",
    "ObjectLayout",
    "PlateLayout",
    "SceneLayout",
    "build_spec",
    "look_at_quat",
    "rotvec_to_matrix",
    "sample_layout",
]

FloatArray = npt.NDArray[np.float64]

MARKER_GROUP: Final = 5
"""Geom group of the tcp marker (disabled in RGB renders)."""
ROBOT_CONTYPE: Final = 2
"""Robot geoms: ``contype=2, conaffinity=1`` -> they touch the world (contype 1) but not each
other (the primitive links would otherwise rub at the joints)."""
TABLE_HALF_SIZE_M: Final = (0.62, 0.55, 0.025)
"""Table top half extents (x, y, thickness) [m]."""
TABLE_CENTER_X_M: Final = -0.15
"""World x of the table centre [m] (covers the robot base at x = -0.6 and the workspace)."""
WALL_X_M: Final = -1.6
"""World x of the background wall behind the robot [m]."""
MARKER_RADIUS_M: Final = 0.004
"""Radius of the tcp marker sphere [m]."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ObjectLayout:
    """One graspable object: colour, shape, size [m], pose on the table, density, friction."""

    color: str
    shape: str
    size: tuple[float, ...]  # cube: (half,), cylinder: (radius, half_height)
    xy: tuple[float, float]
    yaw: float
    density: float
    friction: float

    @property
    def half_height(self) -> float:
        """Half of the object's vertical extent [m]."""
        return self.size[0] if self.shape == "cube" else self.size[1]

    @property
    def label(self) -> str:
        """Instruction name, e.g. ``"red cube"``."""
        return f"{self.color} {self.shape}"


@dataclass(frozen=True, slots=True, kw_only=True)
class PlateLayout:
    """One flat plate (target region or distractor): colour and centre on the table [m]."""

    color: str
    xy: tuple[float, float]

    @property
    def label(self) -> str:
        """Instruction name, e.g. ``"green plate"``."""
        return f"{self.color} plate"


@dataclass(frozen=True, slots=True, kw_only=True)
class SceneLayout:
    """Everything random about one episode. ``objects[0]`` is the task object and ``plates[0]``
    the target plate; the rest are distractors."""

    objects: tuple[ObjectLayout, ...]
    plates: tuple[PlateLayout, ...]
    agentview_pos: tuple[float, float, float]
    agentview_quat: tuple[float, float, float, float]  # MuJoCo camera quat (w, x, y, z)
    wrist_pos: tuple[float, float, float]
    wrist_quat: tuple[float, float, float, float]
    light_diffuse: float
    light_xy: tuple[float, float]
    ambient: float
    table_rgb: tuple[tuple[float, float, float], tuple[float, float, float]]
    floor_rgb: tuple[tuple[float, float, float], tuple[float, float, float]]
    wall_rgb: tuple[tuple[float, float, float], tuple[float, float, float]]
    checker_repeat: int


# ----------------------------------------------------------------------------- geometry helpers


def rotvec_to_matrix(rotvec: npt.ArrayLike) -> FloatArray:
    """(3, 3) rotation matrix of an axis-angle vector [rad] (Rodrigues)."""
    v = np.asarray(rotvec, dtype=np.float64)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    out: FloatArray = np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * (kx @ kx)
    return out


def _mat_to_quat(matrix: FloatArray) -> tuple[float, float, float, float]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(matrix, dtype=np.float64).ravel())
    return (float(quat[0]), float(quat[1]), float(quat[2]), float(quat[3]))


def look_at_matrix(pos: npt.ArrayLike, target: npt.ArrayLike) -> FloatArray:
    """World rotation of a MuJoCo camera at ``pos`` looking at ``target`` (-z forward, +y up)."""
    forward = np.asarray(target, dtype=np.float64) - np.asarray(pos, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.column_stack([right, up, -forward])


def look_at_quat(pos: npt.ArrayLike, target: npt.ArrayLike) -> tuple[float, float, float, float]:
    """MuJoCo (w, x, y, z) quaternion of :func:`look_at_matrix`."""
    return _mat_to_quat(look_at_matrix(pos, target))


def _wrist_matrix(tilt: float) -> FloatArray:
    """Wrist camera rotation in the hand frame: the camera sits on the hand's -x side and views
    along hand +z tilted by ``tilt`` toward hand +x (toward the pinch point); image right is
    hand +y (the fingers' closing axis), image up is hand +x."""
    z_cam = np.array([-math.sin(tilt), 0.0, -math.cos(tilt)])  # MuJoCo cameras look along -z
    y_cam = np.array([math.cos(tilt), 0.0, -math.sin(tilt)])
    x_cam = np.cross(y_cam, z_cam)
    return np.column_stack([x_cam, y_cam, z_cam])


# ----------------------------------------------------------------------------- sampling


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def _rgb_between(
    rng: np.random.Generator, corners: tuple[tuple[float, float, float], tuple[float, float, float]]
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A checker colour pair: one draw along the segment between the two RGB corners (so the
    hue stays in the range's family), and a second colour 15 % darker."""
    lo, hi = np.asarray(corners[0]), np.asarray(corners[1])
    value = lo + float(rng.uniform(0.0, 1.0)) * (hi - lo)
    dark = value * (1.0 - cfgc.TEXTURE_CONTRAST)
    return (
        (float(value[0]), float(value[1]), float(value[2])),
        (float(dark[0]), float(dark[1]), float(dark[2])),
    )


def _sample_positions(
    rng: np.random.Generator, n_objects: int, n_plates: int, *, randomize: bool
) -> list[tuple[float, float]]:
    """Centres of objects then plates, honouring the minimum separations (rejection sampling)."""
    if not randomize:  # nominal layout: objects in a row in front, plates behind them
        xs = np.linspace(WORKSPACE_MID[1] - 0.15, WORKSPACE_MID[1] + 0.15, n_objects)
        objects = [(WORKSPACE_MID[0] - 0.06, float(y)) for y in xs]
        ys = np.linspace(-0.12, 0.12, n_plates)
        plates = [(WORKSPACE_MID[0] + 0.08, float(y)) for y in ys]
        return objects + plates
    for _ in range(1000):
        points: list[tuple[float, float]] = []
        ok = True
        for i in range(n_objects + n_plates):
            p = (_uniform(rng, cfgc.WORKSPACE_X_RANGE_M), _uniform(rng, cfgc.WORKSPACE_Y_RANGE_M))
            is_plate = i >= n_objects
            for j, q in enumerate(points):
                needed = (
                    cfgc.MIN_PLATE_SEPARATION_M + (cfgc.PLATE_RADIUS_M if j >= n_objects else 0.0)
                    if is_plate
                    else cfgc.MIN_OBJECT_SEPARATION_M
                    + (cfgc.PLATE_RADIUS_M if j >= n_objects else 0.0)
                )
                if math.dist(p, q) < needed:
                    ok = False
                    break
            if not ok:
                break
            points.append(p)
        if ok:
            return points
    msg = "could not place objects with the required separation"  # pragma: no cover
    raise RuntimeError(msg)


WORKSPACE_MID: Final = (
    0.5 * (cfgc.WORKSPACE_X_RANGE_M[0] + cfgc.WORKSPACE_X_RANGE_M[1]),
    0.5 * (cfgc.WORKSPACE_Y_RANGE_M[0] + cfgc.WORKSPACE_Y_RANGE_M[1]),
)
"""Centre of the object workspace in world x, y [m]."""


def sample_layout(rng: np.random.Generator, robot: RobotSpec, *, randomize: bool) -> SceneLayout:
    """Draw one episode's :class:`SceneLayout` (colours and shapes are always drawn)."""
    colors = list(cfgc.COLOR_PALETTE)
    picked = rng.permutation(len(colors))[: cfgc.N_OBJECTS + cfgc.N_PLATES]
    names = [colors[int(i)] for i in picked]
    positions = _sample_positions(rng, cfgc.N_OBJECTS, cfgc.N_PLATES, randomize=randomize)
    objects: list[ObjectLayout] = []
    for i in range(cfgc.N_OBJECTS):
        shape = cfgc.OBJECT_SHAPES[int(rng.integers(len(cfgc.OBJECT_SHAPES)))]
        size: tuple[float, ...]
        if shape == "cube":
            size = (_uniform(rng, cfgc.CUBE_HALF_SIZE_RANGE_M),)
        else:
            size = (
                _uniform(rng, cfgc.CYLINDER_RADIUS_RANGE_M),
                _uniform(rng, cfgc.CYLINDER_HALF_HEIGHT_RANGE_M),
            )
        if not randomize:
            size = (
                (sum(cfgc.CUBE_HALF_SIZE_RANGE_M) / 2,)
                if shape == "cube"
                else (
                    sum(cfgc.CYLINDER_RADIUS_RANGE_M) / 2,
                    sum(cfgc.CYLINDER_HALF_HEIGHT_RANGE_M) / 2,
                )
            )
        objects.append(
            ObjectLayout(
                color=names[i],
                shape=shape,
                size=size,
                xy=positions[i],
                yaw=_uniform(rng, cfgc.OBJECT_YAW_RANGE_RAD) if randomize else 0.0,
                density=_uniform(rng, cfgc.OBJECT_DENSITY_RANGE_KG_M3),
                friction=_uniform(rng, cfgc.OBJECT_FRICTION_RANGE),
            )
        )
    plates = tuple(
        PlateLayout(color=names[cfgc.N_OBJECTS + i], xy=positions[cfgc.N_OBJECTS + i])
        for i in range(cfgc.N_PLATES)
    )

    def jitter(scale: float) -> FloatArray:
        return rng.uniform(-scale, scale, 3) if randomize else np.zeros(3)

    agent_pos = np.asarray(cfgc.AGENTVIEW_POS_WORLD_M) + jitter(cfgc.AGENTVIEW_POS_JITTER_M)
    agent_rot = look_at_matrix(agent_pos, cfgc.AGENTVIEW_LOOKAT_WORLD_M) @ rotvec_to_matrix(
        jitter(cfgc.AGENTVIEW_ANGLE_JITTER_RAD)
    )
    wrist_pos = np.asarray(robot.wrist_camera_pos_hand) + jitter(cfgc.WRIST_POS_JITTER_M)
    wrist_rot = _wrist_matrix(robot.wrist_camera_tilt_rad) @ rotvec_to_matrix(
        jitter(cfgc.WRIST_ANGLE_JITTER_RAD)
    )
    light_jitter = jitter(cfgc.LIGHT_POS_JITTER_M)
    nominal = not randomize

    def mid(bounds: tuple[float, float]) -> float:
        return 0.5 * (bounds[0] + bounds[1])

    return SceneLayout(
        objects=tuple(objects),
        plates=plates,
        agentview_pos=(float(agent_pos[0]), float(agent_pos[1]), float(agent_pos[2])),
        agentview_quat=_mat_to_quat(agent_rot),
        wrist_pos=(float(wrist_pos[0]), float(wrist_pos[1]), float(wrist_pos[2])),
        wrist_quat=_mat_to_quat(wrist_rot),
        light_diffuse=mid(cfgc.LIGHT_DIFFUSE_RANGE)
        if nominal
        else _uniform(rng, cfgc.LIGHT_DIFFUSE_RANGE),
        light_xy=(float(light_jitter[0]), float(light_jitter[1])),
        ambient=mid(cfgc.AMBIENT_RANGE) if nominal else _uniform(rng, cfgc.AMBIENT_RANGE),
        table_rgb=_rgb_between(rng, cfgc.TABLE_RGB_RANGE),
        floor_rgb=_rgb_between(rng, cfgc.FLOOR_RGB_RANGE),
        wall_rgb=_rgb_between(rng, cfgc.WALL_RGB_RANGE),
        checker_repeat=int(
            rng.integers(cfgc.TEXTURE_CHECKER_RANGE[0], cfgc.TEXTURE_CHECKER_RANGE[1] + 1)
        ),
    )


# ----------------------------------------------------------------------------- spec building


def _urdf_for_mujoco(urdf_xml: str) -> str:
    """The URDF with a ``<mujoco><compiler/></mujoco>`` extension that keeps fixed links as
    bodies (``fusestatic="false"``) and drops visual duplicates (collision geoms are drawn)."""
    root = ElementTree.fromstring(urdf_xml)
    for element in root.findall("mujoco"):
        root.remove(element)
    extension = ElementTree.Element("mujoco")
    ElementTree.SubElement(
        extension,
        "compiler",
        {
            "fusestatic": "false",
            "discardvisual": "true",
            "balanceinertia": "true",
            "boundmass": "1e-4",
            "boundinertia": "1e-8",
            "strippath": "false",
        },
    )
    root.insert(0, extension)
    return ElementTree.tostring(root, encoding="unicode")


def _joint_limits(urdf_xml: str, attribute: str) -> dict[str, float]:
    """URDF ``<limit {attribute}>`` per joint (joints without one are absent)."""
    out: dict[str, float] = {}
    for joint in ElementTree.fromstring(urdf_xml).iter("joint"):
        limit = joint.find("limit")
        if limit is not None and limit.get(attribute) is not None:
            out[str(joint.get("name"))] = float(str(limit.get(attribute)))
    return out


def joint_efforts(urdf_xml: str) -> dict[str, float]:
    """URDF ``<limit effort>`` per joint [N m or N] (joints without one are absent)."""
    return _joint_limits(urdf_xml, "effort")


def joint_velocity_limits(urdf_xml: str) -> dict[str, float]:
    """URDF ``<limit velocity>`` per joint [rad/s or m/s] (joints without one are absent)."""
    return _joint_limits(urdf_xml, "velocity")


def _robot_bodies(spec: Any) -> list[Any]:
    return [b for b in spec.bodies if b.name != "world"]


def _add_textures(spec: Any, layout: SceneLayout) -> None:
    tex = mujoco.mjtTexture
    builtin = mujoco.mjtBuiltin
    spec.add_texture(
        name="sky",
        type=tex.mjTEXTURE_SKYBOX,
        builtin=builtin.mjBUILTIN_GRADIENT,
        rgb1=list(layout.wall_rgb[0]),
        rgb2=list(layout.wall_rgb[1]),
        width=64,
        height=64,
    )
    for name, rgbs, mark in (
        ("table", layout.table_rgb, "none"),
        ("floor", layout.floor_rgb, "edge"),
        ("wall", layout.wall_rgb, "none"),
    ):
        spec.add_texture(
            name=f"{name}_tex",
            type=tex.mjTEXTURE_2D,
            builtin=builtin.mjBUILTIN_CHECKER if name != "wall" else builtin.mjBUILTIN_GRADIENT,
            rgb1=list(rgbs[0]),
            rgb2=list(rgbs[1]),
            mark=mujoco.mjtMark.mjMARK_EDGE if mark == "edge" else mujoco.mjtMark.mjMARK_NONE,
            markrgb=[0.1, 0.1, 0.1],
            width=128,
            height=128,
        )
        material = spec.add_material(name=f"{name}_mat")
        textures = [""] * int(mujoco.mjtTextureRole.mjNTEXROLE)
        textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = f"{name}_tex"
        material.textures = textures
        repeat = {"table": layout.checker_repeat, "floor": 8, "wall": 1}[name]
        material.texrepeat = [repeat, repeat]
        material.texuniform = name != "wall"
        material.specular = 0.1
        material.shininess = 0.1


def _configure_robot(spec: Any, robot: RobotSpec, urdf_xml: str, layout: SceneLayout) -> None:
    bodies = _robot_bodies(spec)
    root = spec.worldbody.first_body()
    root.pos = list(robot.base_xyz_world)
    root.quat = [math.cos(robot.base_yaw_rad / 2), 0.0, 0.0, math.sin(robot.base_yaw_rad / 2)]
    finger_links = set()
    for joint in spec.joints:
        if joint.name in robot.finger_joints:
            finger_links.add(joint.parent.name)
    for body in bodies:
        body.gravcomp = 1.0
        for geom in body.geoms:
            geom.contype = ROBOT_CONTYPE
            geom.conaffinity = 1
            if body.name in finger_links:
                geom.friction = list(cfgc.FINGER_FRICTION)
                geom.condim = 4
                geom.priority = 1  # finger friction wins over the object's
    efforts = joint_efforts(urdf_xml)
    for i, name in enumerate(robot.arm_joints):
        joint = spec.joint(name)
        joint.armature = robot.arm_armature[i]
        act = spec.add_actuator(name=f"act_{name}", target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=robot.arm_kp[i], kv=robot.arm_kv[i])
        act.ctrlrange = list(joint.range)
        act.ctrllimited = True
        effort = efforts.get(name, 0.0)
        if effort > 0:
            act.forcerange = [-effort, effort]
            act.forcelimited = True
    driven, mimic = robot.finger_joints
    for name in (driven, mimic):
        spec.joint(name).armature = 0.01
        spec.joint(name).damping = [1.0, 0.0, 0.0]
    act = spec.add_actuator(name="act_gripper", target=driven)
    act.trntype = mujoco.mjtTrn.mjTRN_JOINT
    act.set_to_position(kp=robot.finger_kp, kv=robot.finger_kv)
    act.ctrlrange = [robot.finger_closed_m, robot.finger_open_m]
    act.ctrllimited = True
    act.forcerange = [-robot.finger_force_n, robot.finger_force_n]
    act.forcelimited = True
    for eq in spec.equalities:  # the URDF <mimic>: make the coupling stiff
        eq.solref = [0.005, 1.0]

    tcp = spec.body(robot.tcp_link)
    tcp.add_geom(
        name="tcp_marker",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[MARKER_RADIUS_M, 0.0, 0.0],
        rgba=[1.0, 0.0, 1.0, 1.0],
        group=MARKER_GROUP,
        contype=0,
        conaffinity=0,
        density=0.0,
        mass=0.0,
    )
    hand = spec.body(robot.hand_link)
    hand.add_camera(
        name="wrist",
        pos=list(layout.wrist_pos),
        quat=list(layout.wrist_quat),
        fovy=cfgc.WRIST_FOVY_DEG,
    )


def _add_world(spec: Any, layout: SceneLayout) -> None:
    world = spec.worldbody
    geom = mujoco.mjtGeom
    world.add_geom(
        name="floor",
        type=geom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.05],
        material="floor_mat",
    )
    world.add_geom(
        name="wall",
        type=geom.mjGEOM_BOX,
        pos=[WALL_X_M, 0.0, 1.25],
        size=[0.02, 3.0, 1.25],
        material="wall_mat",
        contype=0,
        conaffinity=0,
    )
    hx, hy, hz = TABLE_HALF_SIZE_M
    table = world.add_body(name="table", pos=[TABLE_CENTER_X_M, 0.0, TABLE_TOP_Z_M - hz])
    table.add_geom(
        name="table_top",
        type=geom.mjGEOM_BOX,
        size=[hx, hy, hz],
        material="table_mat",
        friction=[1.0, 0.005, 0.0001],
    )
    leg_h = 0.5 * (TABLE_TOP_Z_M - 2 * hz)
    for sx in (-1, 1):
        for sy in (-1, 1):
            table.add_geom(
                type=geom.mjGEOM_BOX,
                pos=[sx * (hx - 0.05), sy * (hy - 0.05), -hz - leg_h],
                size=[0.03, 0.03, leg_h],
                rgba=[0.3, 0.25, 0.2, 1.0],
                contype=0,
                conaffinity=0,
            )
    for i, plate in enumerate(layout.plates):
        body = world.add_body(
            name=f"plate{i}",
            pos=[plate.xy[0], plate.xy[1], TABLE_TOP_Z_M + cfgc.PLATE_HALF_THICKNESS_M],
        )
        body.add_geom(
            name=f"plate{i}_geom",
            type=geom.mjGEOM_CYLINDER,
            size=[cfgc.PLATE_RADIUS_M, cfgc.PLATE_HALF_THICKNESS_M, 0.0],
            rgba=[*cfgc.COLOR_PALETTE[plate.color], 1.0],
            friction=[1.0, 0.005, 0.0001],
        )
    for i, obj in enumerate(layout.objects):
        body = world.add_body(
            name=f"object{i}",
            pos=[obj.xy[0], obj.xy[1], TABLE_TOP_Z_M + obj.half_height],
            quat=[math.cos(obj.yaw / 2), 0.0, 0.0, math.sin(obj.yaw / 2)],
        )
        body.add_freejoint(name=f"object{i}_joint")
        if obj.shape == "cube":
            kind, size = geom.mjGEOM_BOX, [obj.size[0]] * 3
        else:
            kind, size = geom.mjGEOM_CYLINDER, [obj.size[0], obj.size[1], 0.0]
        body.add_geom(
            name=f"object{i}_geom",
            type=kind,
            size=size,
            rgba=[*cfgc.COLOR_PALETTE[obj.color], 1.0],
            density=obj.density,
            friction=[
                obj.friction,
                cfgc.OBJECT_TORSIONAL_FRICTION_M,
                cfgc.OBJECT_ROLLING_FRICTION_M,
            ],
            condim=cfgc.OBJECT_CONTACT_DIMENSIONS,
        )
    world.add_camera(
        name="agentview",
        pos=list(layout.agentview_pos),
        quat=list(layout.agentview_quat),
        fovy=cfgc.AGENTVIEW_FOVY_DEG,
    )
    world.add_light(
        name="key",
        pos=[layout.light_xy[0], layout.light_xy[1], 2.6],
        dir=[0.0, 0.0, -1.0],
        diffuse=[layout.light_diffuse] * 3,
        specular=[0.2, 0.2, 0.2],
        castshadow=True,
    )
    world.add_light(
        name="fill",
        pos=[1.2, 0.8, 2.0],
        dir=[-0.5, -0.3, -0.8],
        diffuse=[0.3, 0.3, 0.3],
        specular=[0.0, 0.0, 0.0],
        castshadow=False,
    )


def build_spec(
    robot: RobotSpec,
    urdf_xml: str,
    layout: SceneLayout,
    *,
    image_size: int,
    timestep_s: float,
    msaa_samples: int = 0,
) -> Any:
    """The ``mujoco.MjSpec`` of the whole scene (compile it with ``spec.compile()``)."""
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(urdf_xml))
    spec.modelname = f"tabletop_{robot.name}"
    # The URDF's visual duplicates were dropped while parsing; keep the scene's visual-only
    # geoms (wall, table legs), materials and textures at compile time.
    spec.compiler.discardvisual = False
    opt = spec.option
    opt.timestep = timestep_s
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 10.0
    vis = spec.visual
    vis.global_.offwidth = max(640, image_size)
    vis.global_.offheight = max(480, image_size)
    vis.headlight.ambient = [layout.ambient] * 3
    vis.headlight.diffuse = [0.25, 0.25, 0.25]
    vis.headlight.specular = [0.0, 0.0, 0.0]
    vis.quality.shadowsize = 2048
    vis.quality.offsamples = msaa_samples
    _add_textures(spec, layout)
    _configure_robot(spec, robot, urdf_xml, layout)
    _add_world(spec, layout)
    return spec
