"""URDF parsing, validation and preprocessing shared by every kinematics backend.

Two pure functions:

* :func:`load_urdf` turns a URDF document into a :class:`RobotDescription` (names, tree,
  joint origins/axes/limits, mimic relations), or raises :class:`UrdfError` with a message that
  names what is wrong.
* :func:`strip_geometry` rewrites a URDF for kinematics-only consumers: no ``<visual>`` or
  ``<collision>`` (so meshes, ``package://`` or not, are never resolved), a small ``<inertial>``
  on every link lacking one (MuJoCo rejects massless moving bodies) and no ``<mimic>`` tags.

Units are the URDF's: metres, radians, kilograms. Poses are (4, 4) homogeneous float64
matrices.

Mimic joints: a URDF ``<mimic joint="m" multiplier="k" offset="c"/>`` joint follows
``q = k * q_m + c``. It is not a degree of freedom of the description (it is absent from
:attr:`RobotDescription.joint_names`); :func:`strip_geometry` removes the tag so that MuJoCo
does not turn it into a joint-equality constraint, and the backends set the joint's position
from its master themselves (see :attr:`RobotDescription.mimic_joints`).
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Final, Literal
from xml.etree import ElementTree

import numpy as np

from actfovea_replay.errors import InputError

if TYPE_CHECKING:
    import yourdfpy
    from numpy.typing import NDArray

__all__ = [
    "DEFAULT_INERTIA",
    "DEFAULT_MASS",
    "SUPPORTED_JOINT_TYPES",
    "JointSpec",
    "JointType",
    "Mimic",
    "RobotDescription",
    "UrdfError",
    "load_urdf",
    "strip_geometry",
]

JointType = Literal["revolute", "continuous", "prismatic", "fixed"]
SUPPORTED_JOINT_TYPES: Final[tuple[JointType, ...]] = (
    "revolute",
    "continuous",
    "prismatic",
    "fixed",
)
_MOVING_TYPES: Final = frozenset({"revolute", "continuous", "prismatic"})

DEFAULT_MASS: Final = 1e-3
"""Mass [kg] of the ``<inertial>`` that :func:`strip_geometry` adds to links without one."""
DEFAULT_INERTIA: Final = 1e-6
"""Diagonal inertia [kg m^2] of that ``<inertial>`` (off-diagonal terms are zero)."""

_MAX_LISTED = 8  # names quoted in one error message


class UrdfError(InputError):
    """Raised when a URDF cannot be used: malformed XML, broken tree, bad joint or limit."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Mimic:
    """A URDF mimic relation: ``q_self = multiplier * q[joint] + offset``.

    ``offset`` is in the mimic joint's unit (rad or m); ``multiplier`` converts the master's
    unit into it.
    """

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class JointSpec:
    """One URDF joint as parsed.

    Attributes:
        name: joint name.
        type: ``revolute``, ``continuous``, ``prismatic`` or ``fixed``.
        parent, child: link names.
        origin: (4, 4) float64, pose of the joint frame in the parent link frame (at q = 0).
        axis: (3,) float64 unit vector in the joint frame (``(1, 0, 0)`` if omitted, as in URDF).
        lower, upper: position limits [rad or m]; ``-inf``/``inf`` for continuous joints and
            ``0``/``0`` for fixed joints.
        mimic: the mimic relation, or ``None`` for independent joints.
    """

    name: str
    type: JointType
    parent: str
    child: str
    origin: NDArray[np.float64]
    axis: NDArray[np.float64]
    lower: float
    upper: float
    mimic: Mimic | None

    @property
    def is_moving(self) -> bool:
        """True for revolute, continuous and prismatic joints (mimic joints included)."""
        return self.type in _MOVING_TYPES


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class RobotDescription:
    """Everything the kinematics backends need to know about one URDF.

    Attributes:
        name: the ``<robot name>``.
        source: where the URDF came from (a path or a label), used in error messages.
        joint_names: actuated joints, i.e. revolute, continuous and prismatic joints that are
            not mimic joints, in URDF document order. This is the column order of ``q``.
        joint_types: the type of each of ``joint_names``.
        joint_limits: (n_joints, 2) float64 ``[lower, upper]`` per actuated joint [rad or m];
            ``[-inf, inf]`` for continuous joints. Read-only.
        links: every link name, in URDF document order.
        fixed_links: links attached to their parent by a fixed joint (the root link is not).
        root_link: the one link that is no joint's child. Poses are expressed in its frame.
        ee_link_candidates: end-effector guesses, best first: a link named ``tcp``, then links
            whose name contains ``tcp`` (any case), then the remaining leaf links (links that
            are no joint's parent), deepest first.
        joints: every joint (fixed and mimic included), in URDF document order.
        mimic_joints: mimic joint name -> its :class:`Mimic` relation (read-only mapping).
        link_parent_joint: link name -> the name of the joint whose child it is (root absent).
        xml: the URDF document exactly as given.
    """

    name: str
    source: str
    joint_names: tuple[str, ...]
    joint_types: tuple[JointType, ...]
    joint_limits: NDArray[np.float64]
    links: tuple[str, ...]
    fixed_links: tuple[str, ...]
    root_link: str
    ee_link_candidates: tuple[str, ...]
    joints: tuple[JointSpec, ...]
    mimic_joints: Mapping[str, Mimic]
    link_parent_joint: Mapping[str, str]
    xml: str

    @property
    def n_joints(self) -> int:
        """Number of actuated joints (length of ``q``)."""
        return len(self.joint_names)

    @property
    def lower_limits(self) -> NDArray[np.float64]:
        """(n_joints,) lower position limits [rad or m]."""
        return self.joint_limits[:, 0]

    @property
    def upper_limits(self) -> NDArray[np.float64]:
        """(n_joints,) upper position limits [rad or m]."""
        return self.joint_limits[:, 1]

    @property
    def ee_link(self) -> str:
        """The best end-effector guess (first of ``ee_link_candidates``)."""
        return self.ee_link_candidates[0]

    def joint(self, name: str) -> JointSpec:
        """The joint called ``name``; raises :class:`UrdfError` if there is none."""
        for spec in self.joints:
            if spec.name == name:
                return spec
        msg = (
            f"URDF robot '{self.name}' has no joint '{name}'; "
            f"joints: {_short_list([j.name for j in self.joints])}"
        )
        raise UrdfError(msg, file=self.source)

    def check_link(self, link: str) -> str:
        """Return ``link`` if it is a link of this robot, else raise :class:`UrdfError`."""
        if link not in self.link_parent_joint and link != self.root_link:
            msg = (
                f"URDF robot '{self.name}' has no link '{link}'; "
                f"links: {_short_list(list(self.links))}"
            )
            raise UrdfError(msg, file=self.source)
        return link

    def resolve_joint_names(self, joint_names: Sequence[str] | None) -> tuple[str, ...]:
        """Validate a caller-chosen subset/order of actuated joints (``None`` = all of them).

        Raises :class:`UrdfError` for unknown, duplicated, fixed or mimic joints.
        """
        if joint_names is None:
            return self.joint_names
        if isinstance(joint_names, str):
            msg = f"joint_names must be a sequence of names, not the string {joint_names!r}"
            raise TypeError(msg)
        names = tuple(joint_names)
        if len(set(names)) != len(names):
            dupes = sorted({n for n in names if names.count(n) > 1})
            msg = f"joint names given more than once: {_short_list(dupes)}"
            raise UrdfError(msg, file=self.source)
        bad = [n for n in names if n not in self.joint_names]
        if bad:
            why = []
            for n in bad:
                if n in self.mimic_joints:
                    why.append(
                        f"'{n}' is a mimic joint (it follows '{self.mimic_joints[n].joint}')"
                    )
                elif any(j.name == n for j in self.joints):
                    why.append(f"'{n}' is a fixed joint")
                else:
                    why.append(f"'{n}' is not a joint of the URDF")
            msg = (
                f"cannot drive {'; '.join(why)}; actuated joints of '{self.name}': "
                f"{_short_list(list(self.joint_names))}"
            )
            raise UrdfError(msg, file=self.source)
        return names


def _short_list(names: list[str]) -> str:
    shown = ", ".join(names[:_MAX_LISTED])
    more = len(names) - _MAX_LISTED
    return f"{shown}, ... ({more} more)" if more > 0 else shown


def _parse_xml(xml: str, source: str) -> ElementTree.Element:
    if not isinstance(xml, str):
        msg = f"URDF must be given as text (str), not {type(xml).__name__}"
        raise UrdfError(msg, file=source)
    if not xml.strip():
        raise UrdfError("URDF is empty", file=source)
    try:
        root = ElementTree.fromstring(xml)
    except ElementTree.ParseError as err:
        raise UrdfError(f"URDF is not well-formed XML: {err}", file=source) from err
    if root.tag != "robot":
        msg = f"URDF root element is <{root.tag}>, expected <robot>"
        raise UrdfError(msg, file=source)
    _check_depth(root, source)
    return root


#: Deepest element nesting accepted (a real URDF nests robot > link > visual > geometry > mesh;
#: xacro output stays far below this). Deeper documents would exhaust the recursion of the
#: serializer and of yourdfpy's parser.
MAX_URDF_DEPTH = 64


def _check_depth(root: ElementTree.Element, source: str) -> None:
    stack = [(root, 1)]
    while stack:
        element, depth = stack.pop()
        if depth > MAX_URDF_DEPTH:
            msg = f"URDF nests elements deeper than {MAX_URDF_DEPTH} levels"
            raise UrdfError(msg, file=source)
        stack.extend((child, depth + 1) for child in element)


def _inertial_element() -> ElementTree.Element:
    inertial = ElementTree.Element("inertial")
    ElementTree.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    ElementTree.SubElement(inertial, "mass", value=repr(DEFAULT_MASS))
    d = repr(DEFAULT_INERTIA)
    ElementTree.SubElement(inertial, "inertia", ixx=d, ixy="0", ixz="0", iyy=d, iyz="0", izz=d)
    return inertial


def _strip_tree(root: ElementTree.Element, *, replace_inertials: bool, drop_mimic: bool) -> None:
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
        existing = link.findall("inertial")
        if replace_inertials:
            for element in existing:
                link.remove(element)
            existing = []
        if not existing:
            link.insert(0, _inertial_element())
    if drop_mimic:
        for joint in root.findall("joint"):
            for element in joint.findall("mimic"):
                joint.remove(element)


def strip_geometry(xml: str, *, source: str = "<urdf>", replace_inertials: bool = False) -> str:
    """Return ``xml`` rewritten for kinematics-only use.

    * every ``<visual>`` and ``<collision>`` of every link is removed (meshes are never read);
    * every link is kept, including links attached by fixed joints and links without geometry;
    * a link without ``<inertial>`` gets one of mass :data:`DEFAULT_MASS` [kg] and diagonal
      inertia :data:`DEFAULT_INERTIA` [kg m^2] at its origin (with ``replace_inertials=True``
      every link gets that one instead of its own, for URDFs whose inertias MuJoCo rejects);
    * ``<mimic>`` tags are dropped: each mimic joint becomes an ordinary joint that the
      backends drive from its master (``q = multiplier * q_master + offset``), instead of a
      MuJoCo joint-equality constraint that pure kinematics would ignore anyway.

    Everything else (joints, ``<material>``, ``<transmission>``, ``<gazebo>``, ``<mujoco>``)
    is kept as is. The document is only parsed, not validated: see :func:`load_urdf`.

    Raises:
        UrdfError: ``xml`` is not well-formed XML with a ``<robot>`` root.
    """
    root = _parse_xml(xml, source)
    _strip_tree(root, replace_inertials=replace_inertials, drop_mimic=True)
    return ElementTree.tostring(root, encoding="unicode")


def _check_links(root: ElementTree.Element, source: str) -> list[str]:
    if not root.get("name"):
        raise UrdfError("the <robot> element has no 'name' attribute", file=source)
    links: list[str] = []
    seen: set[str] = set()
    for i, link in enumerate(root.findall("link")):
        name = link.get("name")
        if not name:
            raise UrdfError(f"<link> number {i + 1} has no 'name' attribute", file=source)
        if name in seen:
            raise UrdfError(f"link '{name}' is defined more than once", file=source)
        seen.add(name)
        links.append(name)
    if not links:
        raise UrdfError("URDF defines no <link>", file=source)
    return links


def _joint_ends(joint: ElementTree.Element, name: str, links: set[str], source: str) -> list[str]:
    ends: list[str] = []
    for end in ("parent", "child"):
        element = joint.find(end)
        link = element.get("link") if element is not None else None
        if not link:
            raise UrdfError(f"joint '{name}' has no <{end} link=...>", file=source)
        if link not in links:
            msg = f"joint '{name}' names {end} link '{link}', which is not defined"
            raise UrdfError(msg, file=source)
        ends.append(link)
    if ends[0] == ends[1]:
        raise UrdfError(f"joint '{name}' connects link '{ends[0]}' to itself", file=source)
    return ends


def _check_joints(
    root: ElementTree.Element, links: set[str], source: str
) -> tuple[dict[str, str], dict[str, list[str]]]:
    """Return (child link -> joint name, parent link -> child links)."""
    joint_names: set[str] = set()
    parent_of: dict[str, str] = {}
    children: dict[str, list[str]] = {}
    for i, joint in enumerate(root.findall("joint")):
        name = joint.get("name")
        if not name:
            raise UrdfError(f"<joint> number {i + 1} has no 'name' attribute", file=source)
        if name in joint_names:
            raise UrdfError(f"joint '{name}' is defined more than once", file=source)
        joint_names.add(name)
        jtype = joint.get("type")
        if jtype not in SUPPORTED_JOINT_TYPES:
            msg = (
                f"joint '{name}' has type '{jtype}'; supported types are "
                f"{', '.join(SUPPORTED_JOINT_TYPES)}"
            )
            raise UrdfError(msg, file=source)
        parent, child = _joint_ends(joint, name, links, source)
        if child in parent_of:
            msg = (
                f"link '{child}' is the child of two joints ('{parent_of[child]}' and "
                f"'{name}'); a URDF must be a tree"
            )
            raise UrdfError(msg, file=source)
        parent_of[child] = name
        children.setdefault(parent, []).append(child)
    return parent_of, children


def _check_structure(root: ElementTree.Element, source: str) -> None:
    """Tree-level checks with messages clearer than yourdfpy's parser exceptions."""
    links = _check_links(root, source)
    parent_of, children = _check_joints(root, set(links), source)
    roots = [link for link in links if link not in parent_of]
    if len(roots) != 1:
        if not roots:
            msg = "every link is some joint's child (the joints form a loop); no root link"
        else:
            msg = (
                f"URDF has {len(roots)} root links ({_short_list(roots)}); the links must form "
                "one tree connected by joints"
            )
        raise UrdfError(msg, file=source)
    reached = {roots[0]}
    stack = [roots[0]]
    while stack:
        for child in children.get(stack.pop(), []):
            if child not in reached:
                reached.add(child)
                stack.append(child)
    unreached = [link for link in links if link not in reached]
    if unreached:
        msg = (
            f"links {_short_list(unreached)} are not connected to root link '{roots[0]}' "
            "(their joints form a loop)"
        )
        raise UrdfError(msg, file=source)


#: The module that imports yourdfpy (and with it trimesh, scipy and networkx: about 1.4 s of
#: CPU) on first use, not on import: a process that parses no URDF (the parent of an audit's
#: worker pool, which only writes what the workers return) does not pay for it. The pool's
#: fork server imports it once for all its workers (commands.engines.POOL_PRELOAD).
YOURDFPY_MODULE: Final = "yourdfpy"


def _parse_with_yourdfpy(stripped: str, source: str) -> yourdfpy.URDF:
    import yourdfpy

    try:
        model = yourdfpy.URDF.load(
            io.BytesIO(stripped.encode("utf-8")),
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
        )
    except Exception as err:  # yourdfpy raises bare KeyError/ValueError/TypeError on bad input
        msg = f"URDF could not be parsed: {type(err).__name__}: {err}"
        raise UrdfError(msg, file=source) from err
    if not model.validate():
        problems = "; ".join(str(e) for e in model.errors)
        raise UrdfError(f"URDF is invalid: {problems}", file=source)
    return model


def _as_float(value: Any, what: str, source: str) -> float:
    try:
        result = float(value)
    except (TypeError, ValueError) as err:
        raise UrdfError(f"{what} is not a number: {value!r}", file=source) from err
    if math.isnan(result):
        raise UrdfError(f"{what} is NaN", file=source)
    return result


def _readonly(array: NDArray[np.float64]) -> NDArray[np.float64]:
    array.setflags(write=False)
    return array


def _joint_spec(joint: Any, source: str) -> JointSpec:
    """Convert one yourdfpy ``Joint`` (untyped) into a :class:`JointSpec`."""
    name = str(joint.name)
    jtype: JointType = joint.type  # validated against SUPPORTED_JOINT_TYPES already
    origin = np.eye(4) if joint.origin is None else np.array(joint.origin, dtype=np.float64)
    if origin.shape != (4, 4) or not np.all(np.isfinite(origin)):
        raise UrdfError(f"joint '{name}' has a non-finite or malformed <origin>", file=source)
    raw_axis = [1.0, 0.0, 0.0] if joint.axis is None else joint.axis
    axis = np.array(raw_axis, dtype=np.float64)
    if axis.shape != (3,) or not np.all(np.isfinite(axis)):
        raise UrdfError(f"joint '{name}' has a malformed <axis>", file=source)
    if jtype in _MOVING_TYPES:
        norm = float(np.linalg.norm(axis))
        if norm < 1e-12:
            raise UrdfError(f"joint '{name}' has a zero <axis>", file=source)
        axis = axis / norm

    lower, upper = 0.0, 0.0
    if jtype == "continuous":
        lower, upper = -math.inf, math.inf
    elif jtype in ("revolute", "prismatic"):
        limit = joint.limit  # presence of lower/upper checked by yourdfpy's validate()
        lower = _as_float(limit.lower, f"joint '{name}' lower limit", source)
        upper = _as_float(limit.upper, f"joint '{name}' upper limit", source)
        if lower > upper:
            msg = f"joint '{name}' has lower limit {lower} above upper limit {upper}"
            raise UrdfError(msg, file=source)

    mimic: Mimic | None = None
    if joint.mimic is not None:
        master = joint.mimic.joint
        if not master:
            raise UrdfError(f"joint '{name}' has a <mimic> without 'joint'", file=source)
        multiplier, offset = joint.mimic.multiplier, joint.mimic.offset
        mimic = Mimic(
            joint=str(master),
            multiplier=1.0
            if multiplier is None
            else _as_float(multiplier, f"joint '{name}' mimic multiplier", source),
            offset=0.0
            if offset is None
            else _as_float(offset, f"joint '{name}' mimic offset", source),
        )
    return JointSpec(
        name=name,
        type=jtype,
        parent=str(joint.parent),
        child=str(joint.child),
        origin=_readonly(origin),
        axis=_readonly(axis),
        lower=lower,
        upper=upper,
        mimic=mimic,
    )


def _ee_candidates(links: tuple[str, ...], joints: tuple[JointSpec, ...]) -> tuple[str, ...]:
    parent_joint = {j.child: j for j in joints}
    parents = {j.parent for j in joints}

    def depth(link: str) -> int:
        n = 0
        while link in parent_joint:
            link = parent_joint[link].parent
            n += 1
        return n

    exact = [link for link in links if link.lower() == "tcp"]
    tcp_like = [link for link in links if "tcp" in link.lower() and link not in exact]
    leaves = [link for link in links if link not in parents]
    leaves.sort(key=depth, reverse=True)  # stable: ties keep document order
    ordered: list[str] = []
    for link in (*exact, *tcp_like, *leaves):
        if link not in ordered:
            ordered.append(link)
    return tuple(ordered)


def load_urdf(xml: str, *, source: str) -> RobotDescription:
    """Parse and validate a URDF document.

    Args:
        xml: the URDF text. Visual and collision geometry is ignored (never loaded, never
            validated), so meshes that cannot be resolved, ``package://`` or not, are fine.
        source: a path or label naming where ``xml`` came from, used in error messages.

    Returns:
        The robot's :class:`RobotDescription`.

    Raises:
        UrdfError: the XML is malformed, the links do not form one tree, a joint has an
            unsupported type (``floating``/``planar``), a missing or inverted limit, a zero
            axis, or a ``<mimic>`` that names no independent moving joint.
    """
    root = _parse_xml(xml, source)
    _check_structure(root, source)
    _strip_tree(root, replace_inertials=False, drop_mimic=False)
    model = _parse_with_yourdfpy(ElementTree.tostring(root, encoding="unicode"), source)

    robot = model.robot
    links = tuple(str(link.name) for link in robot.links)
    joints = tuple(_joint_spec(joint, source) for joint in robot.joints)
    by_name = {j.name: j for j in joints}
    mimics: dict[str, Mimic] = {}
    for spec in joints:
        if spec.mimic is None:
            continue
        master = by_name.get(spec.mimic.joint)
        if not spec.is_moving:
            msg = f"fixed joint '{spec.name}' has a <mimic>; only moving joints can mimic"
            raise UrdfError(msg, file=source)
        if master is None or not master.is_moving or master.mimic is not None:
            what = (
                "is not defined"
                if master is None
                else "is fixed"
                if not master.is_moving
                else "is itself a mimic joint"
            )
            msg = f"joint '{spec.name}' mimics joint '{spec.mimic.joint}', which {what}"
            raise UrdfError(msg, file=source)
        mimics[spec.name] = spec.mimic

    actuated = [j for j in joints if j.is_moving and j.mimic is None]
    limits = np.array([[j.lower, j.upper] for j in actuated], dtype=np.float64).reshape(-1, 2)
    child_to_joint = {j.child: j.name for j in joints}
    root_link = next(link for link in links if link not in child_to_joint)
    return RobotDescription(
        name=str(robot.name),
        source=source,
        joint_names=tuple(j.name for j in actuated),
        joint_types=tuple(j.type for j in actuated),
        joint_limits=_readonly(limits),
        links=links,
        fixed_links=tuple(j.child for j in joints if j.type == "fixed"),
        root_link=root_link,
        ee_link_candidates=_ee_candidates(links, joints),
        joints=joints,
        mimic_joints=MappingProxyType(mimics),
        link_parent_joint=MappingProxyType(child_to_joint),
        xml=xml,
    )
