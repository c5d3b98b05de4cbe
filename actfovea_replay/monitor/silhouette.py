"""The robot's silhouette in a camera: capsules along the kinematic chain, from the URDF's
primitive geometry and fitted to its meshes (pure).

The overlay evidence must not mistake the robot's own motion for a novel region, so it needs to
know which pixels the robot covers. The kinematic chain itself says where the arm's body is,
whatever the URDF's geometry says: every joint joins its parent link's origin to its child's,
and the arm's material lies along those segments (:func:`chain_capsules`, one capsule per
joint, of a radius proportional to the arm's reach). A URDF's placeholder geometry (a 2 cm box
per link) or missing meshes (``package://`` files not on this machine) leave the chain's
capsules standing; real primitives add to them. Each link's visual (else collision) primitives
become capsules in the link frame (cylinder: its axis and radius; box: its longest axis and the
half-diagonal of the other two; sphere: a point and its radius). Meshes that could be loaded
add the capsules fitted to their vertices; the files are read and fitted outside the monitor
(``ingest/meshes.py``), which hands in capsules only. A link that neither has primitives nor
lies on a joint segment gets a sphere of :data:`DEFAULT_LINK_RADIUS_M` at its origin.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from xml.etree import ElementTree

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.model.robot_geometry import Capsule, CapsuleSource

__all__ = [
    "DEFAULT_LINK_RADIUS_M",
    "MIN_SEGMENT_M",
    "BadGeometryError",
    "Capsule",
    "CapsuleSource",
    "CapsuleTable",
    "JointSegment",
    "capsule_endpoints_world",
    "capsule_table",
    "chain_capsules",
    "chain_reach_m",
    "primitive_capsules",
    "robot_capsules",
    "table_endpoints_world",
    "urdf_numbers",
    "urdf_origin",
]

F64 = NDArray[np.float64]

#: Radius given to a link whose geometry is unknown (m): a typical arm link.
DEFAULT_LINK_RADIUS_M = 0.05


class BadGeometryError(ValueError):
    """A geometry attribute that is not a list of finite numbers of the right length."""


def urdf_numbers(text: str, count: int) -> list[float]:
    """``count`` finite numbers from a URDF attribute, else :class:`BadGeometryError`."""
    try:
        values = [float(v) for v in text.split()]
    except ValueError as err:
        raise BadGeometryError(text) from err
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise BadGeometryError(text)
    return values


def urdf_origin(element: ElementTree.Element | None) -> F64:
    """The 4 x 4 transform of a URDF ``<origin xyz rpy>`` (identity when absent), else
    :class:`BadGeometryError`."""
    transform = np.eye(4)
    if element is None:
        return transform
    xyz = urdf_numbers(element.get("xyz", "0 0 0"), 3)
    roll, pitch, yaw = urdf_numbers(element.get("rpy", "0 0 0"), 3)
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    transform[:3, :3] = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    transform[:3, 3] = xyz
    return transform


def _primitive(geometry: ElementTree.Element) -> tuple[F64, F64, float] | None:
    """(a, b, radius) in the geometry's own frame, or None for meshes."""
    cylinder = geometry.find("cylinder")
    if cylinder is None:
        cylinder = geometry.find("capsule")
    if cylinder is not None:
        (radius,) = urdf_numbers(cylinder.get("radius", "0"), 1)
        half = urdf_numbers(cylinder.get("length", "0"), 1)[0] / 2
        return np.array([0.0, 0.0, -half]), np.array([0.0, 0.0, half]), radius
    box = geometry.find("box")
    if box is not None:
        size = np.array(urdf_numbers(box.get("size", "0 0 0"), 3))
        axis = int(np.argmax(size))
        others = [size[i] for i in range(3) if i != axis]
        a = np.zeros(3)
        b = np.zeros(3)
        a[axis], b[axis] = -size[axis] / 2, size[axis] / 2
        return a, b, float(math.hypot(*others) / 2)
    sphere = geometry.find("sphere")
    if sphere is not None:
        return np.zeros(3), np.zeros(3), urdf_numbers(sphere.get("radius", "0"), 1)[0]
    return None


@dataclass(frozen=True, slots=True, kw_only=True)
class JointSegment:
    """A joint as the silhouette sees it: the child link's origin in the parent link's frame."""

    parent: str
    child: str
    offset_m: F64


#: Segments shorter than this (m) join coincident frames (a fixed flange, a mimic knuckle at the
#: same point) and add nothing to the spheres at their ends.
MIN_SEGMENT_M = 1e-4


def chain_reach_m(segments: Iterable[JointSegment], chain: tuple[str, ...]) -> float:
    """The length of the kinematic chain ``chain`` (root to tcp, in order): the sum of its
    joints' offsets (m), the arm's reach when stretched out."""
    on_chain = set(itertools.pairwise(chain))
    return float(
        sum(
            np.linalg.norm(segment.offset_m)
            for segment in segments
            if (segment.parent, segment.child) in on_chain
        )
    )


def chain_capsules(
    segments: Iterable[JointSegment],
    links: tuple[str, ...],
    chain: tuple[str, ...],
    radius_m: float,
) -> tuple[Capsule, ...]:
    """One capsule per joint between two links of ``links``, in the parent link's frame from its
    origin to the child's origin: the arm's body along its chain.

    A joint on ``chain`` (root to tcp) gets ``radius_m``; a joint off it (a finger, a knuckle)
    at most half its own length, as fingers are thin beside the arm that carries them.
    """
    known = set(links)
    on_chain = set(itertools.pairwise(chain))
    capsules: list[Capsule] = []
    for segment in segments:
        length = float(np.linalg.norm(segment.offset_m))
        if segment.parent not in known or segment.child not in known or length < MIN_SEGMENT_M:
            continue
        arm = (segment.parent, segment.child) in on_chain
        capsules.append(
            Capsule(
                link=segment.parent,
                a=np.zeros(3),
                b=np.asarray(segment.offset_m, dtype=np.float64),
                radius=radius_m if arm else min(radius_m, length / 2),
                source=CapsuleSource.CHAIN,
            )
        )
    return tuple(capsules)


def primitive_capsules(urdf_xml: str) -> dict[str, list[Capsule]]:
    """Per link name, the capsules of its visual (else collision) primitives, in the link frame
    (unparsable XML, meshes and geometry that is not numbers: none)."""
    try:
        root = ElementTree.fromstring(urdf_xml)
    except ElementTree.ParseError:
        return {}
    by_link: dict[str, list[Capsule]] = {}
    for link in root.iter("link"):
        name = link.get("name", "")
        shapes = link.findall("visual") or link.findall("collision")
        for shape in shapes:
            geometry = shape.find("geometry")
            if geometry is None:
                continue
            try:
                found = _primitive(geometry)
                origin = urdf_origin(shape.find("origin"))
            except BadGeometryError:
                # Geometry that is not numbers says nothing; the chain still stands.
                continue
            if found is None:
                continue
            a, b, radius = found
            by_link.setdefault(name, []).append(
                Capsule(
                    link=name,
                    a=origin[:3, :3] @ a + origin[:3, 3],
                    b=origin[:3, :3] @ b + origin[:3, 3],
                    radius=radius,
                    source=CapsuleSource.PRIMITIVE,
                )
            )
    return by_link


def robot_capsules(
    urdf_xml: str,
    links: tuple[str, ...],
    chain: tuple[Capsule, ...] = (),
    meshes: tuple[Capsule, ...] = (),
) -> tuple[Capsule, ...]:
    """Capsules of every link in ``links``: the URDF document's primitives
    (:func:`primitive_capsules`), the kinematic chain's capsules ``chain``
    (:func:`chain_capsules`) and those fitted to its meshes ``meshes`` (link frame, made
    outside the monitor, ``ingest/meshes.py``), in that order per link; a link that has none
    of them gets a sphere of :data:`DEFAULT_LINK_RADIUS_M` (unparsable XML: spheres)."""
    by_link = primitive_capsules(urdf_xml)
    on_chain: dict[str, list[Capsule]] = {}
    for capsule in chain:
        on_chain.setdefault(capsule.link, []).append(capsule)
    from_meshes: dict[str, list[Capsule]] = {}
    for capsule in meshes:
        from_meshes.setdefault(capsule.link, []).append(capsule)
    capsules: list[Capsule] = []
    for name in links:
        own = by_link.get(name, []) + on_chain.get(name, []) + from_meshes.get(name, [])
        # Every link of a tree lies at one end of a joint segment, or at the origin of its
        # parent (a zero offset): with the chain's capsules no link needs a guessed sphere.
        if not own and not chain:
            own = [
                Capsule(
                    link=name,
                    a=np.zeros(3),
                    b=np.zeros(3),
                    radius=DEFAULT_LINK_RADIUS_M,
                    source=CapsuleSource.DEFAULT,
                )
            ]
        capsules.extend(own)
    return tuple(capsules)


def capsule_endpoints_world(
    capsules: tuple[Capsule, ...], link_poses_world: Mapping[str, F64]
) -> tuple[F64, F64, F64]:
    """World endpoints (M, 3), (M, 3) and radii (M,) of the capsules whose link is posed.

    All capsules go through one stacked ``matmul`` (rotation @ point + translation per
    capsule): numpy applies the same matrix-vector kernel to each item of a stack as to a
    single pair, so the endpoints are those of transforming one capsule at a time.
    """
    posed = [
        (capsule, pose)
        for capsule in capsules
        if (pose := link_poses_world.get(capsule.link)) is not None
    ]
    if not posed:
        empty = np.zeros((0, 3))
        return empty, empty, np.zeros(0)
    # Stacked 4 x 4 poses, sliced per item as a single pose is (same strides).
    poses = np.stack([np.asarray(pose, dtype=np.float64) for _, pose in posed])
    rotations = poses[:, :3, :3]
    translations = poses[:, :3, 3]
    starts = np.stack([capsule.a for capsule, _ in posed])[:, :, None]
    ends = np.stack([capsule.b for capsule, _ in posed])[:, :, None]
    radii = np.asarray([capsule.radius for capsule, _ in posed])
    return (
        np.matmul(rotations, starts)[:, :, 0] + translations,
        np.matmul(rotations, ends)[:, :, 0] + translations,
        radii,
    )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CapsuleTable:
    """The capsules whose link is known, as arrays for :func:`table_endpoints_world`: the index
    of each one's link in a fixed link order, its end points (M, 3, 1) in the link frame and
    its radius (M,); in the capsules' order."""

    link_index: NDArray[np.intp]
    starts: F64
    ends: F64
    radii: F64


def capsule_table(capsules: tuple[Capsule, ...], links: tuple[str, ...]) -> CapsuleTable:
    """:class:`CapsuleTable` of ``capsules`` for link poses given in the order of ``links``."""
    position = {link: index for index, link in enumerate(links)}
    known = [capsule for capsule in capsules if capsule.link in position]
    if not known:
        empty = np.zeros((0, 3, 1))
        return CapsuleTable(
            link_index=np.zeros(0, np.intp), starts=empty, ends=empty, radii=np.zeros(0)
        )
    return CapsuleTable(
        link_index=np.array([position[capsule.link] for capsule in known], dtype=np.intp),
        starts=np.stack([capsule.a for capsule in known])[:, :, None],
        ends=np.stack([capsule.b for capsule in known])[:, :, None],
        radii=np.asarray([capsule.radius for capsule in known]),
    )


def table_endpoints_world(table: CapsuleTable, link_poses_world: F64) -> tuple[F64, F64, F64]:
    """:func:`capsule_endpoints_world` of the table's capsules, ``link_poses_world`` the
    (L, 4, 4) poses of its links in order: the same numbers (the same stacked ``matmul`` on the
    same poses), without building the arrays anew every step."""
    if table.link_index.shape[0] == 0:
        empty = np.zeros((0, 3))
        return empty, empty, np.zeros(0)
    poses = link_poses_world[table.link_index]
    rotations = poses[:, :3, :3]
    translations = poses[:, :3, 3]
    return (
        np.matmul(rotations, table.starts)[:, :, 0] + translations,
        np.matmul(rotations, table.ends)[:, :, 0] + translations,
        table.radii,
    )
