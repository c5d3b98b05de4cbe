"""Configuration of the tabletop simulator: :class:`SimConfig` and every documented constant.

Frames and units: the *world* frame has +z up with the floor at z = 0 and the table top at
:data:`~actfovea_replay.sim.robots.TABLE_TOP_Z_M`; the table's centre is above the world origin
and the robot stands at its -x edge facing +x (see :mod:`actfovea_replay.sim.robots`). Lengths
are metres, angles radians, masses kilograms, times nanoseconds unless a name says otherwise.

Randomization (per episode, from one ``numpy.random.Generator`` seeded by ``(seed, episode)``):
every range below is the closed interval the value is drawn uniformly from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Final, Literal

from actfovea_replay.errors import UsageError

__all__ = [
    "COLOR_PALETTE",
    "TASKS",
    "SimConfig",
    "TaskName",
    "TaskSpec",
]

TaskName = Literal["reach", "pick", "pick_place"]

# ----------------------------------------------------------------------------- tasks


@dataclass(frozen=True, slots=True, kw_only=True)
class TaskSpec:
    """A task: its instruction template, success predicate (documented) and step limit."""

    name: str
    max_steps: int
    instruction: str
    """Template with ``{object}`` (e.g. "red cube") and ``{target}`` (e.g. "green plate")."""
    predicate: str
    """Human-readable success predicate (what :class:`TabletopEnv` evaluates every step)."""


REACH_TOLERANCE_M: Final = 0.03
"""reach: success when the tcp is within this distance of the task object's centre [m]."""
PICK_LIFT_M: Final = 0.05
"""pick: success when the task object's centre is this far above its resting height [m]..."""
PICK_MIN_FINGER_CONTACTS: Final = 2
"""... and it touches this many distinct finger bodies (both fingers: it is held, not tossed)."""
PLACE_REST_TOLERANCE_M: Final = 0.012
"""pick_place: the object's centre is within this of its resting height on the plate [m]..."""
PLACE_INSIDE_MARGIN_M: Final = 0.005
"""... its centre lies inside the plate's disc shrunk by this margin [m] ..."""
PLACE_MAX_SPEED_M_S: Final = 0.05
"""... it moves slower than this [m/s] and no finger touches it (released)."""

TASKS: Final = MappingProxyType(
    {
        "reach": TaskSpec(
            name="reach",
            max_steps=150,
            instruction="reach the {object}",
            predicate=f"|p_tcp - p_object| < {REACH_TOLERANCE_M} m",
        ),
        "pick": TaskSpec(
            name="pick",
            max_steps=220,
            instruction="pick up the {object}",
            predicate=(
                f"object centre > {PICK_LIFT_M} m above its rest height and touched by both fingers"
            ),
        ),
        "pick_place": TaskSpec(
            name="pick_place",
            max_steps=300,
            instruction="pick the {object} and place it on the {target}",
            predicate=(
                f"object centre inside the target plate (margin {PLACE_INSIDE_MARGIN_M} m), "
                f"resting on it (height within {PLACE_REST_TOLERANCE_M} m), speed < "
                f"{PLACE_MAX_SPEED_M_S} m/s, no finger contact"
            ),
        ),
    }
)
"""Registry: task name -> :class:`TaskSpec` (step limits are LIBERO-like: 150/220/300)."""

# ----------------------------------------------------------------------------- palette

COLOR_PALETTE: Final = MappingProxyType(
    {
        "red": (0.85, 0.10, 0.10),
        "green": (0.10, 0.65, 0.20),
        "blue": (0.10, 0.25, 0.90),
        "yellow": (0.95, 0.85, 0.10),
        "purple": (0.55, 0.20, 0.75),
        "cyan": (0.10, 0.80, 0.85),
    }
)
"""Named, clearly distinct RGB colours (0..1) of objects and plates; each scene uses each
colour at most once, so "the red cube" is unambiguous."""

# ----------------------------------------------------------------------------- scene layout

N_OBJECTS: Final = 3
"""Graspable objects per scene: the task object plus two distractors."""
N_PLATES: Final = 2
"""Flat plates per scene: the target region plus one distractor plate."""
OBJECT_SHAPES: Final = ("cube", "cylinder")
"""Shapes a graspable object is drawn from (uniformly)."""
CUBE_HALF_SIZE_RANGE_M: Final = (0.020, 0.024)
"""Half edge of a cube [m] (4.0-4.8 cm cubes; the grippers open 8 cm)."""
CYLINDER_RADIUS_RANGE_M: Final = (0.018, 0.022)
"""Cylinder radius [m]."""
CYLINDER_HALF_HEIGHT_RANGE_M: Final = (0.022, 0.030)
"""Cylinder half height [m] (stands upright)."""
OBJECT_DENSITY_RANGE_KG_M3: Final = (400.0, 800.0)
"""Object density [kg/m^3] (wood-like: a 4.4 cm cube weighs 34-68 g)."""
OBJECT_FRICTION_RANGE: Final = (0.8, 1.2)
"""Object sliding friction coefficient (the fingers' is :data:`FINGER_FRICTION`)."""
OBJECT_TORSIONAL_FRICTION_M: Final = 0.005
"""Object torsional friction [m] (resists spinning about the contact normal)."""
OBJECT_ROLLING_FRICTION_M: Final = 0.0001
"""Object rolling friction [m]. It only acts with :data:`OBJECT_CONTACT_DIMENSIONS` 6."""
OBJECT_CONTACT_DIMENSIONS: Final = 6
"""MuJoCo ``condim`` of the objects: 6 = sliding, torsional and rolling friction. With 4 (no
rolling friction) a cylinder set down slightly tilted rolls round on its rim for ever, like a
spun coin that never settles, so a placed object never came to rest and the place never
succeeded."""
PLATE_RADIUS_M: Final = 0.065
"""Plate (target region) radius [m]."""
PLATE_HALF_THICKNESS_M: Final = 0.004
"""Plate half thickness [m]."""
WORKSPACE_X_RANGE_M: Final = (-0.17, 0.07)
"""World x of object and plate centres [m] (0.43-0.67 m in front of the robot base, inside
the Panda's comfortable top-down reach)."""
WORKSPACE_Y_RANGE_M: Final = (-0.21, 0.21)
"""World y of object and plate centres [m]."""
OBJECT_YAW_RANGE_RAD: Final = (-math.pi / 4, math.pi / 4)
"""Object yaw about world +z [rad] (a cube is symmetric under 90 deg)."""
MIN_OBJECT_SEPARATION_M: Final = 0.09
"""Minimum centre distance between two objects [m]."""
MIN_PLATE_SEPARATION_M: Final = 0.10
"""Minimum centre distance between a plate and any other object or plate [m]."""

# ----------------------------------------------------------------------------- cameras, lights

AGENTVIEW_POS_WORLD_M: Final = (0.70, 0.0, 1.70)
"""Nominal agentview camera position [m]: in front of the table, facing the robot."""
AGENTVIEW_LOOKAT_WORLD_M: Final = (-0.30, 0.0, 0.98)
"""Point the nominal agentview camera looks at [m]."""
AGENTVIEW_FOVY_DEG: Final = 45.0
"""Agentview vertical field of view [deg]."""
AGENTVIEW_POS_JITTER_M: Final = 0.03
"""Agentview position jitter: +- this per world axis [m]."""
AGENTVIEW_ANGLE_JITTER_RAD: Final = math.radians(3.0)
"""Agentview orientation jitter: +- this about each camera axis [rad]."""
WRIST_FOVY_DEG: Final = 75.0
"""Wrist camera vertical field of view [deg]."""
WRIST_POS_JITTER_M: Final = 0.005
"""Wrist camera mount offset jitter: +- this per hand axis [m]."""
WRIST_ANGLE_JITTER_RAD: Final = math.radians(2.0)
"""Wrist camera mount orientation jitter: +- this about each camera axis [rad]."""
LIGHT_DIFFUSE_RANGE: Final = (0.45, 0.85)
"""Diffuse intensity of the key light (grey level 0..1)."""
LIGHT_POS_JITTER_M: Final = 0.4
"""Key light position jitter: +- this in world x and y [m]."""
AMBIENT_RANGE: Final = (0.15, 0.35)
"""Ambient light level (grey 0..1)."""
TABLE_RGB_RANGE: Final = ((0.42, 0.32, 0.24), (0.72, 0.64, 0.56))
"""Table checker colour: uniform on the segment between these RGB corners (dark wood to light
beige); the second checker colour is :data:`TEXTURE_CONTRAST` darker."""
FLOOR_RGB_RANGE: Final = ((0.18, 0.18, 0.20), (0.42, 0.40, 0.38))
"""Floor checker colour (grey), drawn likewise."""
WALL_RGB_RANGE: Final = ((0.55, 0.58, 0.62), (0.85, 0.85, 0.82))
"""Background wall / sky gradient colour (light grey), drawn likewise."""
TEXTURE_CONTRAST: Final = 0.15
"""Relative darkness of the second colour of every procedural texture."""
TEXTURE_CHECKER_RANGE: Final = (4, 12)
"""Checker repetitions across the table texture (integer, inclusive)."""

# ----------------------------------------------------------------------------- physics & control

PHYSICS_TIMESTEP_S: Final = 0.002
"""Physics substep [s] (500 Hz)."""
SETTLE_TIME_S: Final = 0.3
"""Physics time simulated at reset, holding the home pose, so objects come to rest [s]."""
FINGER_FRICTION: Final = (1.5, 0.01, 0.001)
"""Finger pad friction (sliding, torsional [m], rolling [m])."""
IK_DAMPING: Final = 0.05
"""Damped-least-squares damping lambda (in metres / radians of task error)."""
IK_ITERATIONS: Final = 12
"""Maximum DLS iterations per control step."""
IK_TOLERANCE: Final = 1e-5
"""Stop iterating when the pose error norm drops below this [m, rad]."""
IK_MAX_JOINT_STEP_RAD: Final = 0.3
"""Largest joint change of one DLS iteration [rad]."""
JOINT_SPEED_FRACTION: Final = 1.0
"""Joint targets move at most this fraction of the URDF velocity limit times the control
period per control step (keeps out-of-reach or singular targets from whipping the arm)."""
MAX_TARGET_LEAD_M: Final = 0.06
"""The tcp position target stays within this of the measured tcp [m] (no windup on contact)."""
MAX_TARGET_LEAD_RAD: Final = 1.0
"""The tcp orientation target stays within this angle of the measured one [rad]."""
WORKSPACE_MIN_WORLD_M: Final = (-0.45, -0.45, 0.812)
"""Lower corner of the world box the tcp target is clipped to [m] (z: 12 mm above the table;
the fingertips reach 9-10 mm below the tcp)."""
WORKSPACE_MAX_WORLD_M: Final = (0.30, 0.45, 1.45)
"""Upper corner of that box [m]."""


@dataclass(frozen=True, slots=True, kw_only=True)
class SimConfig:
    """Everything that defines a simulated episode; same config -> bit-identical episodes.

    Attributes:
        robot: ``"panda"`` or ``"ur5e"`` (see :data:`~actfovea_replay.sim.robots.ROBOTS`).
        task: ``"reach"``, ``"pick"`` or ``"pick_place"`` (see :data:`TASKS`).
        seed: randomization seed; episode k of an env uses ``SeedSequence([seed, k])``.
        image_size: square image side [px] of both cameras (128 default, 256 on request).
        control_hz: policy control rate [Hz] (LIBERO: 20).
        physics_timestep_s: physics substep [s]; ``1 / (control_hz * timestep)`` substeps per
            control step (must be an integer).
        position_scale_m: tcp translation per unit action per step [m] (LIBERO OSC: 0.05).
        rotation_scale_rad: tcp rotation per unit action per step [rad] (LIBERO OSC: 0.5).
        max_steps: step limit; ``None`` uses the task's (:attr:`TaskSpec.max_steps`).
        shadows, reflections: render shadows / reflections (off: ~10x faster on CPU).
        msaa_samples: multisample anti-aliasing samples of the offscreen buffer (0 = off;
            MuJoCo's default is 4, which costs ~2.3x render time on llvmpipe).
        randomize: ``False`` fixes object poses and sizes, camera poses and lights at their
            nominal values (colours, shapes, masses and textures still follow the seed).
        render: render camera images (``False``: observations carry no images; for fast tests).
    """

    robot: str = "panda"
    task: TaskName = "pick_place"
    seed: int = 0
    image_size: int = 128
    control_hz: float = 20.0
    physics_timestep_s: float = PHYSICS_TIMESTEP_S
    position_scale_m: float = 0.05
    rotation_scale_rad: float = 0.5
    max_steps: int | None = None
    shadows: bool = False
    reflections: bool = False
    msaa_samples: int = 0
    randomize: bool = True
    render: bool = True

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            msg = f"unknown task '{self.task}'; choose one of {', '.join(TASKS)}"
            raise UsageError(msg)
        if self.image_size < 16 or self.image_size > 1024:
            msg = f"image_size must be in 16..1024 px, got {self.image_size}"
            raise UsageError(msg)
        ratio = 1.0 / (self.control_hz * self.physics_timestep_s)
        if self.control_hz <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            msg = (
                f"1 / (control_hz * physics_timestep_s) must be a positive integer, got "
                f"{ratio} (control_hz={self.control_hz}, timestep={self.physics_timestep_s})"
            )
            raise UsageError(msg)

    @property
    def substeps(self) -> int:
        """Physics substeps per control step."""
        return round(1.0 / (self.control_hz * self.physics_timestep_s))

    @property
    def control_period_ns(self) -> int:
        """Control period [ns]."""
        return self.substeps * round(self.physics_timestep_s * 1e9)

    @property
    def step_limit(self) -> int:
        """The episode's step limit."""
        return TASKS[self.task].max_steps if self.max_steps is None else self.max_steps
