"""A policy stub that really looks: colour segmentation + wrist-camera visual servoing.

:class:`VisionServoPolicy` implements the :class:`~actfovea_replay.model.observation.Policy`
protocol for the tabletop tasks of :mod:`actfovea_replay.sim` ("reach the X", "pick up the X",
"pick the X and place it on the Y"). It stands in for a VLA in closed-loop experiments, so it is
built to be grounded in the images the way a VLA is, and therefore to be hurt by the same
disturbances:

* **Perception.** The instruction names the object and target colours. Each frame, the object and
  the target are segmented by per-colour HSV thresholds (:data:`COLOR_RANGES`) in the **wrist**
  view (the largest connected component of the colour) and in the **agentview**. The wrist view
  drives the search, approach, descent and the final place; the agentview drives the transport
  whenever the held object hides the plate from the wrist view: there the held object (in the
  fingers, so it marks the gripper) and the plate are both segmented, back-projected through the
  nominal agentview camera (:class:`AgentviewCamera`) onto their planes (the plate's surface, the
  transport height the policy holds the object at) and their offset is the move that brings the
  object over the plate (:func:`agentview_offset`). The object's 3-D position
  relative to the gripper comes from the image alone: the blob centroid gives the viewing ray
  through the known, fixed wrist-camera mount (:class:`WristCamera`: the fingers sit at a fixed
  place in that view, so the ray's offset from the pinch point *is* the gripper-to-object
  offset), and the blob's apparent area against the object's known physical size gives the
  range along the ray (monocular size cue). For the graspable objects the expected silhouette
  depends on the viewing angle (:data:`SILHOUETTE_M2`: top face plus sides, the angle from the
  ray and the tcp orientation), and the blob's centroid sits above the object's centre by the
  top face's share of it; both are modelled, so the final centring, seen nearly from above, is
  not biased across the finger width (a constant prior, :data:`APPARENT_AREA_M2`, fits only the
  oblique far views and is kept for the plate).
* **Proprioception** is used only for the gripper state (``gripper_opening_m``: did the fingers
  close on something), for the tcp's orientation (to express camera-frame offsets in the base
  frame the actions live in, and to hold the hand pointing down) and for safety limits (a height
  floor and ceiling, :data:`MIN_TCP_HEIGHT_M` and :data:`MAX_TCP_HEIGHT_M`). It is never used to
  locate the gripper relative to the object.
* **Control.** A phase machine (search -> approach -> descend -> grasp -> lift -> transport ->
  place -> release -> retreat) sets a sub-goal displacement from the latest measurement; the
  chunk is a saturated proportional approach to it with a per-step acceleration limit
  (:func:`plan_motion`), so consecutive actions change smoothly. Grasping closes the gripper and
  pauses still while the fingers close (a legitimate static period), as real policies do.

How the disturbances of the paper hurt it (by construction, nothing special-cased): an overlay
over the object changes its segmented area and centroid (wrong range and position: it misses);
a delayed image reports where the object *was* relative to a gripper that has moved since, so the
servo overshoots and triggers phase changes late; a frozen image makes the policy repeat the same
correction forever (it acts blindly); drift pushes executed motion away from the plan between
queries, which the servo only partly corrects (fully unobserved while the view is too close).

All gains and thresholds are named module constants below; :class:`ServoGains` collects the ones a
caller may want to tune.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from types import MappingProxyType
from typing import Final

import cv2
import numpy as np

from actfovea_replay.errors import UsageError
from actfovea_replay.model.messages import FloatArray, UInt8Array
from actfovea_replay.model.observation import Observation

__all__ = [
    "APPARENT_AREA_M2",
    "COLOR_RANGES",
    "SILHOUETTE_M2",
    "AgentviewCamera",
    "Blob",
    "ColorRange",
    "Phase",
    "ServoGains",
    "TaskGoal",
    "TaskKind",
    "VisionServoPolicy",
    "WristCamera",
    "agentview_offset",
    "find_blob",
    "parse_instruction",
    "plan_motion",
    "segment_color",
]

# ----------------------------------------------------------------------------- action space

ACTION_DIM: Final = 7
"""[dx, dy, dz, drx, dry, drz, gripper] (LIBERO)."""
POSITION_SCALE_M: Final = 0.05
"""tcp translation per unit position action per step [m] (LIBERO OSC)."""
ROTATION_SCALE_RAD: Final = 0.5
"""tcp rotation per unit rotation action per step [rad] (LIBERO OSC)."""
GRIPPER_OPEN: Final = -1.0
"""Gripper action commanding open."""
GRIPPER_CLOSE: Final = 1.0
"""Gripper action commanding closed."""

# ----------------------------------------------------------------------------- colours


@dataclass(frozen=True, slots=True, kw_only=True)
class ColorRange:
    """HSV thresholds of one named colour, in OpenCV's 8-bit HSV (H 0..179, S and V 0..255).

    A pixel belongs to the colour when its hue lies in one of ``hue_ranges`` (inclusive
    ``(low, high)`` pairs; red wraps around 0, hence two) and its saturation and value are at
    least ``s_min`` and ``v_min``.
    """

    name: str
    hue_ranges: tuple[tuple[int, int], ...]
    s_min: int
    v_min: int


COLOR_RANGES: Final[Mapping[str, ColorRange]] = MappingProxyType(
    {
        # Measured on rendered scenes (12 seeds, both views, MuJoCo segmentation as ground truth):
        # object hues sit within +-4 of their palette hue; the brown table checker has hue
        # 10..16 and saturation below ~130 (antialiased object edges aside), which is why red and
        # yellow, the two hues around the table's, need the higher saturation floor.
        "red": ColorRange(name="red", hue_ranges=((0, 6), (172, 179)), s_min=140, v_min=90),
        "yellow": ColorRange(name="yellow", hue_ranges=((20, 34),), s_min=140, v_min=90),
        "green": ColorRange(name="green", hue_ranges=((46, 76),), s_min=90, v_min=90),
        "cyan": ColorRange(name="cyan", hue_ranges=((84, 100),), s_min=90, v_min=90),
        "blue": ColorRange(name="blue", hue_ranges=((105, 128),), s_min=90, v_min=90),
        "purple": ColorRange(name="purple", hue_ranges=((132, 160),), s_min=80, v_min=90),
    }
)
"""Named colours the policy understands (the simulator's palette), with their HSV thresholds."""

MIN_BLOB_AREA_PX: Final = 6
"""Smallest connected component taken as a sighting of an object [px] (128 px images; scaled by
image area for other sizes)."""
OPENING_KERNEL_PX: Final = 2
"""Side of the square morphological opening applied to a colour mask (removes 1-px speckle and
antialiased edges; erosion and dilation use mirrored anchors, so the mask is not shifted)."""

# ----------------------------------------------------------------------------- object priors

APPARENT_AREA_M2: Final[Mapping[str, float]] = MappingProxyType(
    {
        "cube": 0.0027,
        "cylinder": 0.0022,
        "plate": 0.0150,
    }
)
"""Effective area [m^2] of an object's silhouette as the wrist camera sees it (a cube's top face
plus the sides visible at the camera's tilt; a plate's foreshortened disc), by instruction noun.
The range to an object is ``f * sqrt(APPARENT_AREA_M2 / blob area)``. Fitted once on clean
renders (range vs blob area), like the size prior a VLA learns from data."""
FLAT_TARGET_NOUNS: Final = frozenset({"plate"})
"""Nouns of flat, convex place targets, whose range is measured from their convex hull."""
DEFAULT_APPARENT_AREA_M2: Final = 0.0023
"""Apparent area assumed for an object noun not in :data:`APPARENT_AREA_M2`."""
BOUNDARY_LOSS_PX: Final = 0.2
"""Width of the object's rim lost to segmentation, per outline pixel [px]."""
SILHOUETTE_M2: Final[Mapping[str, tuple[float, float]]] = MappingProxyType(
    {
        # cube (4.4 cm nominal): its top face; its sides as seen edge-on, averaged over yaw.
        "cube": (0.044**2, 0.044**2 * 4.0 / math.pi),
        # upright cylinder (r 2 cm, half height 2.6 cm nominal): its top disc; its side.
        "cylinder": (math.pi * 0.020**2, 0.040 * 0.052),
    }
)
"""(top area, side area) [m^2] of an upright graspable object by noun: seen along a ray at angle
``a`` from straight down its silhouette is ``top * cos(a) + side * sin(a)``. The single
:data:`APPARENT_AREA_M2` value fits the oblique far views; close above the object (the final
centring) the side shrinks out of view, and a constant prior then overestimates the range, which
along the camera's tilted ray is a ~1 cm horizontal error across the finger width."""
OBJECT_HALF_HEIGHT_M: Final[Mapping[str, float]] = MappingProxyType(
    {"cube": 0.022, "cylinder": 0.026}
)
"""Typical half height of a graspable object by noun [m]: where the tcp stops above the plate."""
DEFAULT_OBJECT_HALF_HEIGHT_M: Final = 0.024
"""Half height assumed for an unknown noun [m]."""

# ----------------------------------------------------------------------------- phases & limits

HOVER_HEIGHT_M: Final = 0.12
"""Approach sub-goal: the tcp this far above the object's centre [m]."""
GRASP_DEPTH_M: Final = 0.015
"""Descend sub-goal: the tcp this far below the estimated object centre [m]: a deep grasp, so
that a range error of ~1 cm still closes the fingers below the object's top (the height floor
:data:`MIN_TCP_HEIGHT_M` stops it at the table)."""
APPROACH_TOLERANCE_M: Final = 0.008
"""Approach -> descend once the horizontal offset is below this [m] ..."""
APPROACH_HEIGHT_TOLERANCE_M: Final = 0.03
"""... and the height error below this [m]."""
DESCEND_TOLERANCE_M: Final = 0.006
"""Descend -> grasp once the remaining displacement is below this [m]."""
RELIABLE_RANGE_M: Final = 0.14
"""Below this camera range an object fills the view, is cut by its edge and occluded by the
fingers: its blob no longer measures position reliably, and the policy finishes the descent on its
last good estimate minus its own commanded motion since then (dead reckoning on the action
history)."""
INNOVATION_GATE_M: Final = 0.025
"""A fresh close-range measurement is accepted only this close to the dead-reckoned one [m]."""
RELIABLE_PLATE_RANGE_M: Final = 0.16
"""The same for the target plate (larger, and partly hidden by the held object)."""
GRASP_PAUSE_STEPS: Final = 8
"""Steps the gripper is held still while the fingers close (the legitimate static period)."""
HELD_OPENING_M: Final = 0.012
"""After closing, a finger opening above this means something is held [m]; below, a miss."""
MAX_GRASP_ATTEMPTS: Final = 3
"""Grasp attempts before the policy gives up (holds still)."""
LIFT_HEIGHT_M: Final = 0.18
"""Lift: raise the tcp to this height above the table (a safety ceiling for transport) [m]."""
LIFT_MAX_SPEED_M: Final = 0.015
"""Largest tcp translation per step while lifting a grasped object [m] (a gentle lift: friction
grasps slip under hard acceleration)."""
LIFT_TOLERANCE_M: Final = 0.015
"""Lift -> transport once within this of the lift height [m]."""
TRANSPORT_TOLERANCE_M: Final = 0.02
"""Transport -> place once the object is horizontally this close above the target centre [m]."""
PLACE_CLEARANCE_M: Final = 0.006
"""Place: lower until the held object's bottom is this far above the target's surface [m] (its
bottom is estimated from where the fingers closed on it relative to its measured centre)."""
PLACE_TOLERANCE_M: Final = 0.006
"""Place -> release once the remaining displacement is below this [m]."""
RELEASE_PAUSE_STEPS: Final = 6
"""Steps held still with the gripper opening before retreating."""
RETREAT_HEIGHT_M: Final = 0.10
"""Retreat: move up this far after releasing [m]."""
SEARCH_SPEED_M: Final = 0.01
"""Search (object not in the wrist view): back off (image down) this far per step [m] ..."""
SEARCH_HEIGHT_M: Final = 0.40
"""... while rising to this tcp height above the table [m] (the view then spans the table)."""
MIN_TCP_HEIGHT_M: Final = 0.008
"""Safety floor: the tcp target never goes below this height above the table [m]."""
MAX_TCP_HEIGHT_M: Final = 0.45
"""Safety ceiling: the tcp target never goes above this height above the table [m]."""
APPROACH_YAW_TOLERANCE_RAD: Final = math.radians(6.0)
"""... and (cubes) the yaw misalignment below this [rad]."""
LOST_QUERIES_TO_SEARCH: Final = 2
"""Consecutive queries without the object in view before falling back to search."""
AGENTVIEW_PLATE_HEIGHT_M: Final = 0.0
"""Height above the table [m] of the plane the agentview plate blob is back-projected onto."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ServoGains:
    """Gains of the chunk planner (:func:`plan_motion`); defaults are the stub's.

    Attributes:
        proportional: fraction of the remaining displacement commanded per step (1/step).
        max_speed_m: largest tcp translation per step [m] (0.75 of the LIBERO action range).
        max_accel_m: largest change of the per-step translation between steps [m].
        yaw_gain: fraction of the remaining yaw error commanded per step (1/step).
        max_yaw_rad: largest yaw change per step [rad].
        level_gain: fraction of the hand's tilt from pointing down corrected per step (1/step).
    """

    proportional: float = 0.35
    max_speed_m: float = 0.0375
    max_accel_m: float = 0.012
    yaw_gain: float = 0.35
    max_yaw_rad: float = 0.12
    level_gain: float = 0.3

    def __post_init__(self) -> None:
        for name in ("proportional", "yaw_gain", "level_gain"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                msg = f"ServoGains.{name} must be in (0, 1], got {value}"
                raise UsageError(msg)
        for name in ("max_speed_m", "max_accel_m", "max_yaw_rad"):
            value = getattr(self, name)
            if not value > 0.0:
                msg = f"ServoGains.{name} must be > 0, got {value}"
                raise UsageError(msg)
        if self.max_speed_m > POSITION_SCALE_M:
            msg = f"ServoGains.max_speed_m must be <= {POSITION_SCALE_M} m, got {self.max_speed_m}"
            raise UsageError(msg)


# ----------------------------------------------------------------------------- instructions


class TaskKind(StrEnum):
    """What the instruction asks for."""

    REACH = "reach"
    PICK = "pick"
    PICK_PLACE = "pick_place"


@dataclass(frozen=True, slots=True, kw_only=True)
class TaskGoal:
    """A parsed instruction: the object (colour, noun) and, for pick-and-place, the target."""

    kind: TaskKind
    object_color: str
    object_noun: str
    target_color: str | None = None
    target_noun: str | None = None


_COLORS = "|".join(COLOR_RANGES)
_PICK_PLACE_RE: Final = re.compile(
    rf"^(?:pick|grasp|grab)(?: up)? (?:the )?({_COLORS}) (\w+) and (?:place|put) it "
    rf"(?:on|onto|in|into) (?:the )?({_COLORS}) (\w+)$"
)
_PICK_RE: Final = re.compile(rf"^(?:pick|grasp|grab)(?: up)? (?:the )?({_COLORS}) (\w+)$")
_REACH_RE: Final = re.compile(rf"^(?:reach|touch|go to)(?: for)? (?:the )?({_COLORS}) (\w+)$")


def parse_instruction(text: str) -> TaskGoal:
    """Parse ``"pick the <color> <object> and place it on the <color> <target>"``, ``"pick (up)
    the <color> <object>"`` or ``"reach the <color> <object>"`` (case and punctuation ignored).

    Raises :class:`~actfovea_replay.errors.UsageError` for anything else, naming the colours the
    policy knows.
    """
    clean = " ".join(re.sub(r"[^a-z ]", " ", text.lower()).split())
    match = _PICK_PLACE_RE.match(clean)
    if match:
        return TaskGoal(
            kind=TaskKind.PICK_PLACE,
            object_color=match[1],
            object_noun=match[2],
            target_color=match[3],
            target_noun=match[4],
        )
    match = _PICK_RE.match(clean)
    if match:
        return TaskGoal(kind=TaskKind.PICK, object_color=match[1], object_noun=match[2])
    match = _REACH_RE.match(clean)
    if match:
        return TaskGoal(kind=TaskKind.REACH, object_color=match[1], object_noun=match[2])
    msg = (
        f"cannot parse instruction {text!r}: expected 'reach the <color> <object>', 'pick the "
        f"<color> <object>' or 'pick the <color> <object> and place it on the <color> <target>' "
        f"with a colour in {', '.join(COLOR_RANGES)}"
    )
    raise UsageError(msg)


# ----------------------------------------------------------------------------- segmentation


@dataclass(frozen=True, slots=True, kw_only=True)
class Blob:
    """A connected region of one colour in an image.

    ``u``, ``v``: centroid [px] (u right, v down; OpenCV pixel-centre convention); ``area``
    [px]; ``bbox``: (left, top, width, height) [px]; ``touches_border``: the region reaches the
    image edge (so it is cut off and its area underestimates the object); ``contour``: (N, 2)
    float64 pixel points of its outer boundary.
    """

    u: float
    v: float
    area: int
    bbox: tuple[int, int, int, int]
    touches_border: bool
    contour: FloatArray = field(repr=False)


def segment_color(image: UInt8Array, color: str | ColorRange) -> UInt8Array:
    """(H, W) uint8 mask (255 = the colour) of an (H, W, 3) uint8 RGB ``image``.

    Thresholds are those of :data:`COLOR_RANGES` (or the given :class:`ColorRange`), followed by
    a :data:`OPENING_KERNEL_PX` morphological opening.
    """
    spec = COLOR_RANGES[color] if isinstance(color, str) else color
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        msg = f"expected an (H, W, 3) uint8 RGB image, got {image.shape} {image.dtype}"
        raise ValueError(msg)
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    mask: UInt8Array = np.zeros(image.shape[:2], dtype=np.uint8)
    for low, high in spec.hue_ranges:
        part = cv2.inRange(
            hsv,
            np.array([low, spec.s_min, spec.v_min], dtype=np.uint8),
            np.array([high, 255, 255], dtype=np.uint8),
        )
        mask = np.asarray(cv2.bitwise_or(mask, part), dtype=np.uint8)
    kernel = np.ones((OPENING_KERNEL_PX, OPENING_KERNEL_PX), dtype=np.uint8)
    # Opening as erode then dilate with mirrored anchors: an even kernel then shifts nothing.
    eroded = cv2.erode(mask, kernel, anchor=(0, 0))
    last = OPENING_KERNEL_PX - 1
    opened: UInt8Array = np.asarray(cv2.dilate(eroded, kernel, anchor=(last, last)), np.uint8)
    return opened


def find_blob(mask: UInt8Array, *, min_area: int = MIN_BLOB_AREA_PX) -> Blob | None:
    """The largest 8-connected component of ``mask`` with at least ``min_area`` pixels."""
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(
        (mask > 0).astype(np.uint8), connectivity=8
    )
    if count <= 1:
        return None
    areas = stats[1:, cv2.CC_STAT_AREA]
    best = int(np.argmax(areas)) + 1
    area = int(stats[best, cv2.CC_STAT_AREA])
    if area < min_area:
        return None
    left, top = int(stats[best, cv2.CC_STAT_LEFT]), int(stats[best, cv2.CC_STAT_TOP])
    width, height = int(stats[best, cv2.CC_STAT_WIDTH]), int(stats[best, cv2.CC_STAT_HEIGHT])
    rows, cols = mask.shape
    touches = left == 0 or top == 0 or left + width >= cols or top + height >= rows
    component = (labels == best).astype(np.uint8)
    contours, _ = cv2.findContours(component, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    points = max(contours, key=len).reshape(-1, 2).astype(np.float64)
    return Blob(
        u=float(centroids[best, 0]),
        v=float(centroids[best, 1]),
        area=area,
        bbox=(left, top, width, height),
        touches_border=touches,
        contour=points,
    )


# ----------------------------------------------------------------------------- camera model


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class WristCamera:
    """The fixed wrist camera: pinhole intrinsics and its mount on the gripper.

    ``intrinsics``: (3, 3) K [px] (OpenCV convention). ``tcp_from_camera``: (4, 4) pose of the
    camera's optical frame (REP-103: +z forward, +x right, +y down) in the tcp frame [m]. This is
    the nominal mount (a datasheet / one-off calibration value), not a per-episode measurement.
    """

    intrinsics: FloatArray
    tcp_from_camera: FloatArray

    def __post_init__(self) -> None:
        if np.shape(self.intrinsics) != (3, 3) or np.shape(self.tcp_from_camera) != (4, 4):
            msg = (
                f"WristCamera needs a (3, 3) intrinsics and a (4, 4) tcp_from_camera, got "
                f"{np.shape(self.intrinsics)} and {np.shape(self.tcp_from_camera)}"
            )
            raise UsageError(msg)

    @property
    def focal_px(self) -> float:
        """Mean focal length [px]."""
        return 0.5 * float(self.intrinsics[0, 0] + self.intrinsics[1, 1])

    def ray_tcp(self, u: float, v: float) -> FloatArray:
        """(3,) unit viewing ray of pixel (u, v), in the tcp frame."""
        ray_cam = np.linalg.solve(self.intrinsics, np.array([u, v, 1.0]))
        ray = self.tcp_from_camera[:3, :3] @ (ray_cam / np.linalg.norm(ray_cam))
        out: FloatArray = ray
        return out

    def point_tcp(self, u: float, v: float, range_m: float) -> FloatArray:
        """(3,) tcp-frame point on the ray of pixel (u, v) at ``range_m`` from the camera."""
        out: FloatArray = self.tcp_from_camera[:3, 3] + range_m * self.ray_tcp(u, v)
        return out

    def scaled(self, image_size: int, reference_size: int) -> WristCamera:
        """The same camera for square images of ``image_size`` px (K scaled from the reference)."""
        scale = image_size / reference_size
        k = np.array(self.intrinsics, dtype=np.float64)
        k[:2, :2] *= scale
        k[:2, 2] = (k[:2, 2] + 0.5) * scale - 0.5
        return WristCamera(intrinsics=k, tcp_from_camera=np.array(self.tcp_from_camera))

    @classmethod
    def from_sim(cls, robot: str = "panda", image_size: int = 128) -> WristCamera:
        """The nominal wrist camera of the simulator's ``robot`` (no mount jitter).

        Read once from a non-randomized, non-rendering :class:`~actfovea_replay.sim.TabletopEnv`
        (its datasheet mount): episodes jitter the real mount by a few mm and degrees, which the
        policy does not know, as a deployed policy would not.
        """
        from actfovea_replay.sim import SimConfig, TabletopEnv

        env = TabletopEnv(
            SimConfig(robot=robot, image_size=image_size, randomize=False, render=False)
        )
        try:
            tcp_world = env.tcp_pose_world()
            cam_world = env.camera_pose_world("wrist")
            tcp_from_camera = np.linalg.inv(tcp_world) @ cam_world
            return cls(
                intrinsics=np.array(env.camera_intrinsics("wrist")),
                tcp_from_camera=tcp_from_camera,
            )
        finally:
            env.close()


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class AgentviewCamera:
    """The fixed third-person (agentview) camera: pinhole intrinsics and its pose in the base.

    ``intrinsics``: (3, 3) K [px] (OpenCV convention). ``base_from_camera``: (4, 4) pose of the
    camera's optical frame (REP-103) in the robot base frame [m] (z up, z = 0 the table top).
    The nominal mount, read once; episodes jitter the real one by a few cm and degrees.
    """

    intrinsics: FloatArray
    base_from_camera: FloatArray

    def __post_init__(self) -> None:
        if np.shape(self.intrinsics) != (3, 3) or np.shape(self.base_from_camera) != (4, 4):
            msg = (
                f"AgentviewCamera needs a (3, 3) intrinsics and a (4, 4) base_from_camera, got "
                f"{np.shape(self.intrinsics)} and {np.shape(self.base_from_camera)}"
            )
            raise UsageError(msg)

    def ground_point(self, u: float, v: float, height_m: float) -> FloatArray | None:
        """(3,) base-frame point where pixel (u, v)'s ray meets the plane z = ``height_m``, or
        ``None`` when the ray does not descend to it."""
        ray_cam = np.linalg.solve(self.intrinsics, np.array([u, v, 1.0]))
        ray = self.base_from_camera[:3, :3] @ ray_cam
        origin = self.base_from_camera[:3, 3]
        if float(ray[2]) > -1e-9 or float(origin[2]) <= height_m:
            return None
        out: FloatArray = origin + (height_m - float(origin[2])) / float(ray[2]) * ray
        return out

    def scaled(self, image_size: int, reference_size: int) -> AgentviewCamera:
        """The same camera for square images of ``image_size`` px (K scaled from the reference)."""
        scale = image_size / reference_size
        k = np.array(self.intrinsics, dtype=np.float64)
        k[:2, :2] *= scale
        k[:2, 2] = (k[:2, 2] + 0.5) * scale - 0.5
        return AgentviewCamera(intrinsics=k, base_from_camera=np.array(self.base_from_camera))

    @classmethod
    def from_sim(cls, robot: str = "panda", image_size: int = 128) -> AgentviewCamera:
        """The nominal agentview camera of the simulator (no pose jitter), in the base frame.

        Read once from a non-randomized, non-rendering :class:`~actfovea_replay.sim.TabletopEnv`,
        like :meth:`WristCamera.from_sim`; never a per-episode ground truth.
        """
        from actfovea_replay.sim import SimConfig, TabletopEnv

        env = TabletopEnv(
            SimConfig(robot=robot, image_size=image_size, randomize=False, render=False)
        )
        try:
            base_from_camera = np.linalg.inv(env.world_from_base) @ env.camera_pose_world(
                "agentview"
            )
            return cls(
                intrinsics=np.array(env.camera_intrinsics("agentview")),
                base_from_camera=base_from_camera,
            )
        finally:
            env.close()


def agentview_offset(
    image: UInt8Array,
    camera: AgentviewCamera,
    *,
    held_color: str,
    held_height_m: float,
    target_color: str,
    target_height_m: float = AGENTVIEW_PLATE_HEIGHT_M,
) -> FloatArray | None:
    """(3,) base-frame horizontal move [m] (z = 0) that brings the held object over the target,
    measured in the agentview image alone.

    Both are segmented (:func:`segment_color`, :func:`find_blob`); each blob centroid is
    back-projected onto its own horizontal plane (the held object's centre at
    ``held_height_m``, the target's surface at ``target_height_m`` above the table), which
    removes the parallax between an object carried high and a plate on the table. ``None`` when
    either is not seen.
    """
    scale = image.shape[0] * image.shape[1] / (128.0 * 128.0)
    min_area = max(2, round(MIN_BLOB_AREA_PX * scale))
    held = find_blob(segment_color(image, held_color), min_area=min_area)
    target = find_blob(segment_color(image, target_color), min_area=min_area)
    if held is None or target is None:
        return None
    held_point = camera.ground_point(held.u, held.v, held_height_m)
    target_point = camera.ground_point(target.u, target.v, target_height_m)
    if held_point is None or target_point is None:
        return None
    out: FloatArray = np.array([*(target_point - held_point)[:2], 0.0])
    return out


# ----------------------------------------------------------------------------- planning


def plan_motion(
    goal_m: FloatArray,
    horizon: int,
    *,
    gains: ServoGains,
    previous_m: FloatArray | None = None,
) -> FloatArray:
    """(horizon, 3) per-step tcp translations [m] that approach displacement ``goal_m``.

    A saturated proportional law on the *predicted* remaining displacement (the plan assumes
    each step is executed as planned): step k commands ``proportional * remaining``, clipped to
    ``max_speed_m`` in norm, and moves at most ``max_accel_m`` (in norm) away from the previous
    step's translation (``previous_m``, the last executed one; zero when ``None``). The
    translations therefore change smoothly and never overshoot the goal in the plan.
    """
    remaining = np.asarray(goal_m, dtype=np.float64).reshape(3).copy()
    velocity = (
        np.zeros(3) if previous_m is None else np.asarray(previous_m, np.float64).reshape(3).copy()
    )
    out = np.zeros((horizon, 3))
    for k in range(horizon):
        desired = gains.proportional * remaining
        speed = float(np.linalg.norm(desired))
        if speed > gains.max_speed_m:
            desired *= gains.max_speed_m / speed
        change = desired - velocity
        size = float(np.linalg.norm(change))
        if size > gains.max_accel_m:
            change *= gains.max_accel_m / size
        velocity = velocity + change
        out[k] = velocity
        remaining = remaining - velocity
    return out


def _yaw_steps(error_rad: float, horizon: int, gains: ServoGains) -> FloatArray:
    """(horizon,) per-step yaw increments [rad] approaching ``error_rad`` proportionally."""
    remaining = error_rad
    out = np.zeros(horizon)
    for k in range(horizon):
        step = float(np.clip(gains.yaw_gain * remaining, -gains.max_yaw_rad, gains.max_yaw_rad))
        out[k] = step
        remaining -= step
    return out


def _level_rotvec(tcp_rot: FloatArray, gain: float) -> FloatArray:
    """(3,) base-frame rotation vector [rad] turning the tcp's z axis ``gain`` of the way toward
    straight down (keeps the hand level; yaw is left alone)."""
    z_axis = tcp_rot[:, 2]
    down = np.array([0.0, 0.0, -1.0])
    axis = np.cross(z_axis, down)
    sin_angle = float(np.linalg.norm(axis))
    if sin_angle < 1e-9:
        return np.zeros(3)
    angle = math.atan2(sin_angle, float(np.dot(z_axis, down)))
    out: FloatArray = axis / sin_angle * angle * gain
    return out


# ----------------------------------------------------------------------------- the policy


class Phase(StrEnum):
    """Phases of the stub's task script (each sub-goal comes from the latest image)."""

    SEARCH = "search"
    APPROACH = "approach"
    DESCEND = "descend"
    GRASP = "grasp"
    LIFT = "lift"
    TRANSPORT = "transport"
    PLACE = "place"
    RELEASE = "release"
    RETREAT = "retreat"
    DONE = "done"


@dataclass(slots=True, kw_only=True)
class _Sighting:
    """An object measured in the wrist view: tcp-frame position [m], range [m], yaw [rad]."""

    position_tcp: FloatArray
    range_m: float
    yaw_rad: float | None
    blob: Blob


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class _Now:
    """Everything one query decides on: the observation, the task and what the wrist view shows
    (object / target sightings), the tcp orientation and height (safety limits only)."""

    observation: Observation
    goal: TaskGoal
    obj: _Sighting | None
    target: _Sighting | None
    rot: FloatArray
    height: float


_Command = tuple[FloatArray, float, float]
"""(sub-goal displacement of the tcp in the base frame [m], yaw error [rad], gripper command)."""


class VisionServoPolicy:
    """A colour-segmentation, wrist-camera visual-servo policy with the VLA interface.

    Args:
        horizon: H, actions per chunk (10; 50 for a pi0-style chunk).
        replan_steps: how many actions of each chunk the caller normally executes before the
            next query (5; the search's back-off is sized by it). What it actually executed is
            read from the steps between two queries, to continue the motion smoothly.
        camera: the wrist camera model (default: :meth:`WristCamera.from_sim` for the Panda).
        agent_camera: the agentview camera model (default: :meth:`AgentviewCamera.from_sim` for
            the Panda, read when first needed).
        gains: chunk planner gains (:class:`ServoGains`).
        wrist_view, agent_view: observation image keys.

    ``infer`` is deterministic: the same sequence of observations gives the same chunks.
    ``phase`` and ``history`` expose the phase machine for tests and benchmarks.
    """

    def __init__(
        self,
        horizon: int = 10,
        replan_steps: int = 5,
        *,
        camera: WristCamera | None = None,
        agent_camera: AgentviewCamera | None = None,
        gains: ServoGains | None = None,
        wrist_view: str = "wrist",
        agent_view: str = "agentview",
    ) -> None:
        if horizon < 1:
            msg = f"horizon must be >= 1, got {horizon}"
            raise UsageError(msg)
        if not 1 <= replan_steps <= horizon:
            msg = f"replan_steps must be in 1..horizon ({horizon}), got {replan_steps}"
            raise UsageError(msg)
        self._horizon = horizon
        self._replan = replan_steps
        self._camera = camera
        self._agent_camera = agent_camera
        self._gains = gains if gains is not None else ServoGains()
        self._wrist_view = wrist_view
        self._agent_view = agent_view
        self.reset()

    # -- protocol

    @property
    def horizon(self) -> int:
        """H, the number of actions in each predicted chunk."""
        return self._horizon

    @property
    def replan_steps(self) -> int:
        """Actions of each chunk the policy expects to be executed before the next query."""
        return self._replan

    @property
    def phase(self) -> Phase:
        """The current phase."""
        return self._phase

    @property
    def history(self) -> tuple[tuple[int, Phase], ...]:
        """(observation step, phase entered) for every phase change of this episode."""
        return tuple(self._history)

    def reset(self) -> None:
        """Forget the previous episode."""
        self._goal: TaskGoal | None = None
        self._instruction: str | None = None
        self._phase = Phase.SEARCH
        self._history: list[tuple[int, Phase]] = [(0, Phase.SEARCH)]
        self._last_velocity = np.zeros(3)
        self._committed: tuple[FloatArray, FloatArray, FloatArray, int] | None = None
        self._pending: FloatArray | None = None  # dead-reckoned remaining displacement [m]
        self._entered_step = 0
        self._unreached_z = 0.0
        self._held_center_above_tcp = 0.0
        self._attempts = 0
        self._lost = 0
        self._grasp_height_m: float | None = None
        self._step = 0

    def infer(self, observation: Observation) -> FloatArray:
        """The (H, 7) action chunk for ``observation`` (LIBERO actions, all in [-1, 1])."""
        if self._instruction != observation.instruction:
            self._goal = parse_instruction(observation.instruction)
            self._instruction = observation.instruction
        goal = self._goal
        assert goal is not None
        camera = self._camera_for(observation)
        self._account(observation.step, observation.executed_rows)
        self._step = observation.step
        rot = np.asarray(observation.tcp_pose_base, dtype=np.float64)[:3, :3]
        height = float(observation.tcp_pose_base[2, 3])
        wrist = observation.images.get(self._wrist_view)
        obj = self._sight(wrist, camera, goal.object_color, goal.object_noun, rot)
        target = (
            self._sight(wrist, camera, goal.target_color, goal.target_noun or "plate", rot)
            if goal.target_color is not None
            else None
        )
        now = _Now(
            observation=observation, goal=goal, obj=obj, target=target, rot=rot, height=height
        )
        motion, yaw, gripper = self._decide(now)
        return self._chunk(motion, yaw, gripper, rot, height)

    # -- perception

    def _camera_for(self, observation: Observation) -> WristCamera:
        image = observation.images.get(self._wrist_view)
        size = 128 if image is None else int(image.shape[1])
        if self._camera is None:
            self._camera = WristCamera.from_sim("panda", size)
        reference = round(2.0 * float(self._camera.intrinsics[0, 2]) + 1.0)
        if reference != size:
            self._camera = self._camera.scaled(size, reference)
        return self._camera

    def _agent_camera_for(self, image: UInt8Array) -> AgentviewCamera:
        size = int(image.shape[1])
        if self._agent_camera is None:
            self._agent_camera = AgentviewCamera.from_sim("panda", size)
        reference = round(2.0 * float(self._agent_camera.intrinsics[0, 2]) + 1.0)
        if reference != size:
            self._agent_camera = self._agent_camera.scaled(size, reference)
        return self._agent_camera

    def _agentview_transport(self, now: _Now) -> FloatArray | None:
        """The agentview's held-object-to-target move (:func:`agentview_offset`), or ``None``."""
        image = now.observation.images.get(self._agent_view)
        goal = now.goal
        if image is None or goal.target_color is None:
            return None
        held_height = LIFT_HEIGHT_M - self._held_center_above_tcp
        return agentview_offset(
            image,
            self._agent_camera_for(image),
            held_color=goal.object_color,
            held_height_m=held_height,
            target_color=goal.target_color,
        )

    def _sight(
        self,
        image: UInt8Array | None,
        camera: WristCamera,
        color: str | None,
        noun: str,
        rot: FloatArray,
    ) -> _Sighting | None:
        if image is None or color is None:
            return None
        scale = image.shape[0] * image.shape[1] / (128.0 * 128.0)
        min_area = max(2, round(MIN_BLOB_AREA_PX * scale))
        mask = segment_color(image, color)
        blob = find_blob(mask, min_area=min_area)
        if blob is None:
            return None
        area = float(blob.area)
        if noun in FLAT_TARGET_NOUNS:
            # A plate is flat, convex and large, and the held object hides part of it: measure
            # its extent by the convex hull of every piece of its colour, not its visible pixels.
            area = max(area, _hull_area(mask, min_area))
        area_m2, elevation_m = self._silhouette_m2(noun, camera, blob, rot)
        if noun in SILHOUETTE_M2:
            # The colour threshold and the opening drop the antialiased rim: a fifth of a pixel
            # along the outline.
            area += BOUNDARY_LOSS_PX * len(blob.contour)
        range_m = camera.focal_px * math.sqrt(area_m2 / area)
        # The blob's centroid is the silhouette's, above the object's centre (the top face
        # dominates a steep view): take the point on its ray nearer than the centre by the
        # elevation's component along the ray, then move it down to the centre.
        up_tcp = rot[2, :]
        along = max(0.0, -float(np.dot(camera.ray_tcp(blob.u, blob.v), up_tcp)))
        near = range_m - elevation_m * along
        position = camera.point_tcp(blob.u, blob.v, near) - elevation_m * up_tcp
        yaw = _blob_yaw(blob, camera, position) if noun == "cube" else None
        return _Sighting(position_tcp=position, range_m=range_m, yaw_rad=yaw, blob=blob)

    @staticmethod
    def _silhouette_m2(
        noun: str, camera: WristCamera, blob: Blob, rot: FloatArray
    ) -> tuple[float, float]:
        """Expected silhouette area [m^2] of ``noun`` seen along ``blob``'s viewing ray (its
        angle from straight down comes from the ray and the tcp orientation), and the height [m]
        of the silhouette's centroid above the object's centre (the top face at the half height,
        the side at the centre, weighted by their visible areas)."""
        parts = SILHOUETTE_M2.get(noun)
        if parts is None:
            return APPARENT_AREA_M2.get(noun, DEFAULT_APPARENT_AREA_M2), 0.0
        ray = rot @ camera.ray_tcp(blob.u, blob.v)
        cos_a = float(np.clip(-ray[2], 0.0, 1.0))
        sin_a = math.sqrt(max(0.0, 1.0 - cos_a * cos_a))
        top, side = parts[0] * cos_a, parts[1] * sin_a
        half = OBJECT_HALF_HEIGHT_M.get(noun, DEFAULT_OBJECT_HALF_HEIGHT_M)
        return top + side, half * top / max(top + side, 1e-12)

    # -- decisions

    @staticmethod
    def _reliable(sighting: _Sighting, *, plate: bool = False) -> bool:
        """Whether a sighting measures range well: far enough that the object is seen whole."""
        limit = RELIABLE_PLATE_RANGE_M if plate else RELIABLE_RANGE_M
        return sighting.range_m >= limit and not sighting.blob.touches_border

    def _update_pending(self, measured: FloatArray) -> None:
        """Take a new measured sub-goal unless it contradicts the dead-reckoned one.

        A measurement further than :data:`INNOVATION_GATE_M` from the prediction (the previous
        estimate minus the commanded motion since) is an occluded or split blob, not a moved
        object, and is ignored.
        """
        if self._pending is None or float(np.linalg.norm(measured - self._pending)) <= (
            INNOVATION_GATE_M
        ):
            self._pending = measured

    def _search_move(self, rot: FloatArray, height: float) -> FloatArray:
        """Search: rise to the search height and back off (the view looks forward and down)."""
        back = rot @ np.array([-1.0, 0.0, 0.0])
        back[2] = 0.0
        back *= SEARCH_SPEED_M * self._replan / max(float(np.linalg.norm(back)), 1e-9)
        back[2] = float(np.clip(SEARCH_HEIGHT_M - height, -0.1, 0.1))
        out: FloatArray = back
        return out

    def _enter(self, phase: Phase) -> None:
        if phase is not self._phase:
            self._phase = phase
            self._history.append((self._step, phase))
            self._entered_step = self._step
            if phase is Phase.DESCEND:
                self._unreached_z = 0.0
            self._pending = None

    def _decide(self, now: _Now) -> _Command:
        """The sub-goal for this query: each stage either answers or hands on to the next."""
        for stage in (self._to_object, self._grasp_and_lift, self._to_target):
            command = stage(now)
            if command is not None:
                return command
        holding = now.goal.kind is TaskKind.PICK and self._attempts < MAX_GRASP_ATTEMPTS
        return np.zeros(3), 0.0, GRIPPER_CLOSE if holding else GRIPPER_OPEN

    def _to_object(self, now: _Now) -> _Command | None:
        """Search, approach (hover above the object), descend (to the grasp pose)."""
        obj, zero = now.obj, np.zeros(3)
        if self._phase in (Phase.SEARCH, Phase.APPROACH):
            if obj is None:
                self._lost += 1
                if self._phase is Phase.APPROACH and self._lost < LOST_QUERIES_TO_SEARCH:
                    return zero, 0.0, GRIPPER_OPEN
                self._enter(Phase.SEARCH)
                return self._search_move(now.rot, now.height), 0.0, GRIPPER_OPEN
            self._lost = 0
            if self._phase is Phase.SEARCH:
                self._enter(Phase.APPROACH)
        if self._phase is Phase.APPROACH:
            assert obj is not None
            yaw = obj.yaw_rad or 0.0
            move = now.rot @ obj.position_tcp + np.array([0.0, 0.0, HOVER_HEIGHT_M])
            if (
                float(np.linalg.norm(move[:2])) >= APPROACH_TOLERANCE_M
                or abs(float(move[2])) >= APPROACH_HEIGHT_TOLERANCE_M
                or abs(yaw) >= APPROACH_YAW_TOLERANCE_RAD
            ):
                return move, yaw, GRIPPER_OPEN
            self._enter(Phase.DESCEND)
        if self._phase is Phase.DESCEND:
            reliable = obj is not None and self._reliable(obj)
            if obj is not None and reliable:
                grasp = np.array([0.0, 0.0, -GRASP_DEPTH_M])
                self._update_pending(now.rot @ obj.position_tcp + grasp)
            move = self._pending if self._pending is not None else zero
            if float(np.linalg.norm(move)) >= DESCEND_TOLERANCE_M:
                turn = obj.yaw_rad if obj is not None and reliable else None
                return move, turn or 0.0, GRIPPER_OPEN
            if now.goal.kind is TaskKind.REACH:
                self._enter(Phase.DONE)
                return zero, 0.0, GRIPPER_OPEN
            # Where the object's centre sits relative to the closing fingers (vision estimate).
            self._held_center_above_tcp = GRASP_DEPTH_M + float(move[2]) + self._unreached_z
            self._enter(Phase.GRASP)
        return None

    def _grasp_and_lift(self, now: _Now) -> _Command | None:
        """Close and pause still; check the fingers hold something; lift gently."""
        zero = np.zeros(3)
        if self._phase is Phase.GRASP:
            if now.observation.step - self._entered_step < GRASP_PAUSE_STEPS:
                return zero, 0.0, GRIPPER_CLOSE
            if now.observation.gripper_opening_m < HELD_OPENING_M:
                self._attempts += 1
                if self._attempts >= MAX_GRASP_ATTEMPTS:
                    self._enter(Phase.DONE)
                    return zero, 0.0, GRIPPER_OPEN
                self._enter(Phase.APPROACH)
                return np.array([0.0, 0.0, HOVER_HEIGHT_M * 0.5]), 0.0, GRIPPER_OPEN
            self._enter(Phase.LIFT)
        if self._phase is Phase.LIFT:
            rise = LIFT_HEIGHT_M - now.height
            if abs(rise) >= LIFT_TOLERANCE_M:
                return np.array([0.0, 0.0, rise]), 0.0, GRIPPER_CLOSE
            if now.goal.kind is TaskKind.PICK:
                self._enter(Phase.DONE)
                return zero, 0.0, GRIPPER_CLOSE
            self._enter(Phase.TRANSPORT)
        return None

    def _to_target(self, now: _Now) -> _Command | None:
        """Transport above the target, place (lower), release (open and pause), retreat."""
        target, zero = now.target, np.zeros(3)
        if self._phase is Phase.TRANSPORT:
            if target is None:
                # The held object hides the plate from the wrist view: align in the agentview
                # (held object over the plate); once aligned there, back off so the wrist view
                # sees the plate again for the place.
                agent = self._agentview_transport(now)
                if agent is not None and float(np.linalg.norm(agent)) >= TRANSPORT_TOLERANCE_M:
                    agent[2] = LIFT_HEIGHT_M - now.height
                    return agent, 0.0, GRIPPER_CLOSE
                return self._search_move(now.rot, now.height), 0.0, GRIPPER_CLOSE
            offset = now.rot @ target.position_tcp
            move = np.array([offset[0], offset[1], LIFT_HEIGHT_M - now.height])
            if float(np.linalg.norm(move[:2])) >= TRANSPORT_TOLERANCE_M:
                return move, 0.0, GRIPPER_CLOSE
            self._enter(Phase.PLACE)
        if self._phase is Phase.PLACE:
            if target is not None and self._reliable(target, plate=True):
                noun = now.goal.object_noun
                half = OBJECT_HALF_HEIGHT_M.get(noun, DEFAULT_OBJECT_HALF_HEIGHT_M)
                bottom_below_tcp = half - self._held_center_above_tcp
                lift = np.array([0.0, 0.0, bottom_below_tcp + PLACE_CLEARANCE_M])
                self._update_pending(now.rot @ target.position_tcp + lift)
            move = self._pending if self._pending is not None else zero
            if float(np.linalg.norm(move)) >= PLACE_TOLERANCE_M:
                return move, 0.0, GRIPPER_CLOSE
            self._enter(Phase.RELEASE)
        if self._phase is Phase.RELEASE:
            if now.observation.step - self._entered_step < RELEASE_PAUSE_STEPS:
                return zero, 0.0, GRIPPER_OPEN
            self._enter(Phase.RETREAT)
            self._pending = np.array([0.0, 0.0, RETREAT_HEIGHT_M])
        if self._phase is Phase.RETREAT:
            move = self._pending if self._pending is not None else zero
            if float(np.linalg.norm(move)) >= PLACE_TOLERANCE_M:
                return move, 0.0, GRIPPER_OPEN
            self._enter(Phase.DONE)
        return None

    # -- chunk

    def _chunk(
        self, move: FloatArray, yaw: float, gripper: float, rot: FloatArray, height: float
    ) -> FloatArray:
        horizon, gains = self._horizon, self._gains
        still = self._phase in (Phase.GRASP, Phase.RELEASE, Phase.DONE) and not np.any(move)
        if still:
            steps = np.zeros((horizon, 3))
        else:
            if self._phase is Phase.LIFT:
                gains = replace(gains, max_speed_m=min(gains.max_speed_m, LIFT_MAX_SPEED_M))
            steps = plan_motion(move, horizon, gains=gains, previous_m=self._last_velocity)
        # Safety limits (proprioception): keep the planned tcp height inside [floor, ceiling].
        planned = height + np.cumsum(steps[:, 2])
        clipped = np.clip(planned, MIN_TCP_HEIGHT_M, MAX_TCP_HEIGHT_M)
        steps[:, 2] = np.diff(np.concatenate([[height], clipped]))
        chunk = np.zeros((horizon, ACTION_DIM))
        chunk[:, :3] = steps / POSITION_SCALE_M
        # Yaw is measured about the tcp z axis: turn about that axis (base frame rotation vector).
        yaw_steps = _yaw_steps(yaw, horizon, gains) if yaw else np.zeros(horizon)
        level = _level_rotvec(rot, gains.level_gain)
        decay = (1.0 - gains.level_gain) ** np.arange(horizon)
        rotation = level[None, :] * decay[:, None] + yaw_steps[:, None] * rot[:, 2][None, :]
        chunk[:, 3:6] = rotation / ROTATION_SCALE_RAD
        chunk[:, 6] = gripper
        chunk = np.clip(chunk, -1.0, 1.0)
        # What the caller executes of it is known at the next query (the steps in between): the
        # policy accounts for it then (:meth:`_account`), so a caller that executes fewer actions
        # than replan_steps (a short horizon, a safeguard cutting the chunk) is followed.
        self._committed = (chunk, planned, clipped, self._step)
        out: FloatArray = chunk
        return out

    def _account(self, step: int, executed_rows: tuple[float, ...] | None = None) -> None:
        """Book the actions of the last chunk executed before ``step``: the motion continued from
        and the part of a pending displacement already travelled. ``executed_rows`` (the motion
        scale of each row the caller executed, from row 0) when the caller says; otherwise one
        unchanged row per step since the query."""
        if self._committed is None:
            return
        chunk, planned, clipped, query_step = self._committed
        if executed_rows is None:
            executed = min(step - query_step, chunk.shape[0])
            scales = np.ones(max(executed, 0))
        else:
            executed = min(len(executed_rows), chunk.shape[0])
            scales = np.asarray(executed_rows[:executed], dtype=np.float64)
        if executed <= 0:
            if executed_rows is not None and step > query_step:
                # Nothing of it ran (the caller held): the robot is at rest.
                self._committed = None
                self._last_velocity = np.zeros(3)
            return
        self._committed = None
        travelled = chunk[:executed, :3] * scales[:, None]
        self._last_velocity = travelled[-1] * POSITION_SCALE_M
        if self._pending is not None:
            self._pending = self._pending - travelled.sum(axis=0) * POSITION_SCALE_M
            if planned[executed - 1] != clipped[executed - 1]:
                # The safety floor / ceiling stops it: the height part is done, short of the
                # goal by what remains (remembered: it tells where the grasp closed).
                self._unreached_z = float(self._pending[2])
                self._pending[2] = 0.0


def _hull_area(mask: UInt8Array, min_area: int) -> float:
    """Area [px] of the convex hull of all components of ``mask`` with >= ``min_area`` px."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        (mask > 0).astype(np.uint8), connectivity=8
    )
    keep = [i for i in range(1, count) if int(stats[i, cv2.CC_STAT_AREA]) >= min_area]
    if not keep:
        return 0.0
    rows, cols = np.nonzero(np.isin(labels, keep))
    points = np.column_stack([cols, rows]).astype(np.float32)
    return float(cv2.contourArea(cv2.convexHull(points)))


def _blob_yaw(blob: Blob, camera: WristCamera, position_tcp: FloatArray) -> float | None:
    """Yaw [rad] of a cube's outline about the tcp z axis, wrapped to [-pi/4, pi/4).

    The contour is back-projected onto the tcp-frame plane z = const through the object's
    estimated centre (undoing the camera's tilt), and its minimum-area rectangle gives the angle.
    ``None`` when the outline is cut by the image border or too small to tell.
    """
    if blob.touches_border or len(blob.contour) < 8:
        return None
    depth = float(position_tcp[2])
    origin = camera.tcp_from_camera[:3, 3]
    points = []
    for u, v in blob.contour:
        ray = camera.ray_tcp(float(u), float(v))
        if abs(float(ray[2])) < 1e-6:
            return None
        scale = (depth - float(origin[2])) / float(ray[2])
        points.append(origin[:2] + scale * ray[:2])
    rect = cv2.minAreaRect(np.asarray(points, dtype=np.float32))
    angle = math.radians(float(rect[2]))
    return (angle + math.pi / 4) % (math.pi / 2) - math.pi / 4
