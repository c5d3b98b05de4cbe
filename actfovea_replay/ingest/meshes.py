"""The URDF's meshes as silhouette capsules: resolve, read (bounded), fit (an adapter).

The monitor draws the robot's silhouette from capsules (``monitor/silhouette.py``, pure). A
``<mesh filename=...>`` is a file somewhere on this machine, or not: this module resolves the
filename (``package://``, ``file://``, absolute, or relative to the URDF's own folder), reads it
with trimesh within fixed bounds, applies the mesh's ``scale`` and the visual's ``<origin>``,
and reduces the vertices (m, link frame) to one capsule (:func:`fit_capsule`). A mesh that is
not found, too large, unreadable, empty, not finite or absurdly scaled is skipped and named with
its reason in :class:`~actfovea_replay.model.robot_geometry.MeshGeometry`; nothing raises, the
URDF text is never modified and nothing is downloaded.

``package://<pkg>/<rest>`` follows ROS: a package is the folder named after it under a search
root. For each ``--package-path`` root ``DIR``: ``DIR/<pkg>/<rest>``, ``DIR/share/<pkg>/<rest>``
(an install prefix, as ``AMENT_PREFIX_PATH`` entries are), then ``DIR/<rest>`` (``DIR`` is the
package folder itself, or a flat copy of its files). Without ``--package-path`` the CLI falls
back to the environment's ``ROS_PACKAGE_PATH`` (ROS 1: roots holding package folders, or package
folders) and then ``AMENT_PREFIX_PATH`` (ROS 2: prefixes holding ``share/<pkg>``); packages are
looked up one level down, not crawled.
"""

from __future__ import annotations

import io
import math
import os
import re
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse
from xml.etree import ElementTree

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.model.robot_geometry import (
    Capsule,
    CapsuleSource,
    MeshGeometry,
    SkippedMesh,
)
from actfovea_replay.monitor.silhouette import BadGeometryError, urdf_numbers, urdf_origin

F64 = NDArray[np.float64]

#: Most vertices a mesh may have (after loading, before fitting): 500,000, about ten times the
#: densest visual mesh of the ROS description packages of Franka, UR and Kinova arms; 12 MB of
#: float64 per copy.
MAX_MESH_VERTICES = 500_000
#: Largest mesh file read (bytes), checked before reading: derived, 128 bytes per vertex of
#: :data:`MAX_MESH_VERTICES`, what a vertex takes in the most verbose supported format (an ASCII
#: OBJ or COLLADA vertex line plus its share of the faces, about two per vertex), rounded up.
MAX_MESH_FILE_BYTES = 128 * MAX_MESH_VERTICES
#: Most ``<mesh>`` elements of one URDF that are read; the rest are skipped: 256, four times the
#: links of a two-armed mobile manipulator with visuals for every link.
MAX_URDF_MESHES = 256
#: Largest extent (m) of a mesh in its link frame after ``scale``: 10 m, more than twice the
#: reach of the largest industrial arms (about 4 m), so only a wrong scale exceeds it.
MAX_MESH_EXTENT_M = 10.0
#: The radius of a fitted capsule is this percentile of the vertices' distances to its axis, so
#: that a stray vertex does not inflate it (a statistical convention, 99 %).
RADIUS_PERCENTILE = 99.0

#: File suffixes trimesh reads without a downloader: STL, OBJ, PLY; COLLADA (DAE) needs the
#: ``pycollada`` package (skipped with its reason when that is not installed).
MESH_FORMATS = {".stl": "stl", ".obj": "obj", ".ply": "ply", ".dae": "dae"}

#: Binary STL: an 80-byte header, a 4-byte triangle count, then 50 bytes per triangle.
_STL_HEADER_BYTES = 84
_STL_TRIANGLE_BYTES = 50


class SearchLayout(StrEnum):
    """How a search root holds ROS packages."""

    PACKAGE_PATH = "--package-path"  # DIR/<pkg>, DIR/share/<pkg>, or DIR is the package
    ROS_PACKAGE_PATH = "ROS_PACKAGE_PATH"  # DIR/<pkg>, or DIR named <pkg>
    AMENT_PREFIX_PATH = "AMENT_PREFIX_PATH"  # DIR/share/<pkg>


@dataclass(frozen=True, slots=True, kw_only=True)
class SearchRoot:
    """One folder ``package://`` URIs are looked up in."""

    path: Path
    layout: SearchLayout


@dataclass(frozen=True, slots=True, kw_only=True)
class MeshSearch:
    """Where meshes are looked for: ``package://`` roots (first match wins) and the URDF's own
    folder for ``file://`` and relative filenames (``None``: the URDF came from a topic)."""

    roots: tuple[SearchRoot, ...] = ()
    urdf_dir: Path | None = None

    @property
    def label(self) -> str:
        """Where ``package://`` was resolved, for reports (never a path)."""
        layouts = list(dict.fromkeys(root.layout.value for root in self.roots))
        return " + ".join(layouts) if layouts else "none"


def search_roots(
    package_paths: Sequence[Path], environ: Mapping[str, str] | None = None
) -> tuple[SearchRoot, ...]:
    """The ``package://`` roots: the ``--package-path`` folders in order; without any, those of
    ``ROS_PACKAGE_PATH`` then ``AMENT_PREFIX_PATH`` from ``environ`` (the ROS convention; a
    flag given on the command line overrides the environment, as it does in ROS tools)."""
    if package_paths:
        return tuple(SearchRoot(path=p, layout=SearchLayout.PACKAGE_PATH) for p in package_paths)
    if environ is None:
        return ()
    roots: list[SearchRoot] = []
    for variable, layout in (
        ("ROS_PACKAGE_PATH", SearchLayout.ROS_PACKAGE_PATH),
        ("AMENT_PREFIX_PATH", SearchLayout.AMENT_PREFIX_PATH),
    ):
        for entry in environ.get(variable, "").split(os.pathsep):
            if entry:
                roots.append(SearchRoot(path=Path(entry), layout=layout))
    return tuple(roots)


class _SkipError(Exception):
    """A mesh that cannot be used; the message is the reason reported, ``found`` whether its
    file exists."""

    def __init__(self, reason: str, *, found: bool = False) -> None:
        super().__init__(reason)
        self.found = found


def _package_candidates(package: str, rest: Path, root: SearchRoot) -> list[Path]:
    if root.layout is SearchLayout.AMENT_PREFIX_PATH:
        return [root.path / "share" / package / rest]
    candidates = [root.path / package / rest]
    if root.layout is SearchLayout.PACKAGE_PATH:
        candidates += [root.path / "share" / package / rest, root.path / rest]
    elif root.path.name == package:
        candidates.append(root.path / rest)
    return candidates


def resolve_mesh(filename: str, search: MeshSearch) -> Path:
    """The file a URDF ``<mesh filename=...>`` names, else :class:`_SkipError` with why."""
    parsed = urlparse(filename)
    scheme = parsed.scheme.lower()
    if scheme == "package":
        package = parsed.netloc
        rest = Path(unquote(parsed.path).lstrip("/"))
        if not package or not rest.parts:
            raise _SkipError("package:// URI without a package and a file")
        if ".." in rest.parts:
            # A package's file stays inside the package: no walking out of the search root.
            raise _SkipError("package:// path leaves its package ('..')")
        if not search.roots:
            raise _SkipError(
                "package:// not resolved: no --package-path, ROS_PACKAGE_PATH or AMENT_PREFIX_PATH"
            )
        for root in search.roots:
            for candidate in _package_candidates(package, rest, root):
                if candidate.is_file():
                    return candidate
        raise _SkipError(f"package '{package}' file not found on the search path")
    if scheme == "file":
        # file:///abs/path is absolute; file://rel/path (seen in exported URDFs) is relative.
        path = Path(unquote(parsed.netloc + parsed.path))
    elif scheme == "":
        path = Path(filename)
    else:
        raise _SkipError(f"{scheme}:// is not read (meshes are never downloaded)")
    if not path.is_absolute():
        if search.urdf_dir is None:
            raise _SkipError("relative path, and the URDF does not come from a file")
        path = search.urdf_dir / path
    if not path.is_file():
        raise _SkipError("file not found")
    return path


def _scale(text: str | None) -> F64:
    """The ``scale`` attribute: three factors (one is taken for all three axes)."""
    if text is None:
        return np.ones(3)
    count = len(text.split())
    try:
        values = urdf_numbers(text, count if count in (1, 3) else 3)
    except BadGeometryError as err:
        raise _SkipError(f"scale '{text}' is not one or three finite numbers") from err
    factors = np.asarray(values * 3 if count == 1 else values, dtype=np.float64)
    if np.any(factors == 0.0):
        raise _SkipError(f"scale '{text}' has a zero factor")
    return factors


def _read_bounded(path: Path, file_type: str) -> bytes:
    try:
        size = path.stat().st_size
    except OSError as err:
        raise _SkipError(f"cannot read: {err.strerror or type(err).__name__}") from err
    if size > MAX_MESH_FILE_BYTES:
        raise _SkipError(f"file of {size} bytes exceeds the cap of {MAX_MESH_FILE_BYTES}")
    try:
        with path.open("rb") as handle:
            data = handle.read(MAX_MESH_FILE_BYTES + 1)
    except OSError as err:
        raise _SkipError(f"cannot read: {err.strerror or type(err).__name__}") from err
    if len(data) > MAX_MESH_FILE_BYTES:  # grew since stat
        raise _SkipError(f"file exceeds the cap of {MAX_MESH_FILE_BYTES} bytes")
    if file_type == "stl" and len(data) >= _STL_HEADER_BYTES and not data.startswith(b"solid"):
        # Binary STL states its size up front: refuse before trimesh allocates for it.
        (triangles,) = struct.unpack_from("<I", data, 80)
        if 3 * triangles > MAX_MESH_VERTICES:
            raise _SkipError(
                f"{triangles} triangles exceed the cap of {MAX_MESH_VERTICES} vertices"
            )
        if _STL_HEADER_BYTES + _STL_TRIANGLE_BYTES * triangles > len(data):
            raise _SkipError("binary STL shorter than its triangle count says")
    return data


_UNITS = re.compile(r"^\s*([0-9.eE+-]+)\s*\*\s*meters\s*$")


def _load_vertices(data: bytes, file_type: str) -> F64:
    """The vertices (N, 3) of a mesh file's bytes, in metres (COLLADA's ``<unit>`` applied)."""
    try:
        import trimesh

        # From bytes, without a resolver: trimesh opens no other file (textures, materials).
        # force="mesh": a scene's geometries concatenated, each with its node transform.
        loaded: Any = trimesh.load(
            io.BytesIO(data), file_type=file_type, force="mesh", process=False
        )
        vertices = np.array(loaded.vertices, dtype=np.float64)
        units = str(loaded.metadata.get("units", "meters"))
    except Exception as err:  # trimesh and its readers raise anything on malformed input
        reason = " ".join(str(err).split())[:120] or type(err).__name__
        raise _SkipError(f"cannot read mesh: {reason}") from err
    if vertices.ndim != 2 or vertices.shape[1] != 3 or vertices.shape[0] == 0:
        raise _SkipError("mesh has no vertices")
    if vertices.shape[0] > MAX_MESH_VERTICES:
        raise _SkipError(f"{vertices.shape[0]} vertices exceed the cap of {MAX_MESH_VERTICES}")
    match = _UNITS.match(units)
    if match is not None:
        try:
            metres = float(match.group(1))
        except ValueError:
            metres = math.nan
        if not math.isfinite(metres) or metres <= 0.0:
            raise _SkipError(f"COLLADA unit '{units}' is not a positive length")
        vertices *= metres
    return vertices


def fit_capsule(vertices: F64) -> tuple[F64, F64, float]:
    """The capsule (a, b, radius) that covers a point cloud (N, 3) snugly.

    The axis is the principal direction of the vertices (largest eigenvalue of their
    covariance), through their mean; the radius is :data:`RADIUS_PERCENTILE` of their distances
    to it. Each end point is pulled in as far as the vertices within the radius allow: a vertex
    at ``t`` along the axis and ``d`` from it is covered by an end at ``t - sqrt(r^2 - d^2)``, so
    a cylinder's ends stay at its caps and a ball's collapse to its centre (a sphere).
    """
    points = np.asarray(vertices, dtype=np.float64)
    centre = points.mean(axis=0)
    offsets = points - centre
    covariance = offsets.T @ offsets / max(points.shape[0], 1)
    _, vectors = np.linalg.eigh(covariance)
    axis = vectors[:, -1]
    # A fixed sign, so the same mesh gives the same end points on every machine.
    axis = axis if axis[int(np.argmax(np.abs(axis)))] >= 0.0 else -axis
    along = offsets @ axis
    across = np.linalg.norm(offsets - np.outer(along, axis), axis=1)
    radius = float(np.percentile(across, RADIUS_PERCENTILE))
    inside = across <= radius
    reach = np.sqrt(np.maximum(radius**2 - across[inside] ** 2, 0.0))
    start = float(np.min(along[inside] + reach)) if np.any(inside) else 0.0
    end = float(np.max(along[inside] - reach)) if np.any(inside) else 0.0
    if start > end:
        # Shorter than it is wide: one sphere about the middle, covering the same vertices.
        middle = (start + end) / 2
        start = end = middle
        point = centre + middle * axis
        radius = float(np.percentile(np.linalg.norm(points - point, axis=1), RADIUS_PERCENTILE))
    return centre + start * axis, centre + end * axis, radius


def _mesh_capsule(
    link: str, shape: ElementTree.Element, mesh: ElementTree.Element, search: MeshSearch
) -> Capsule:
    filename = mesh.get("filename", "")
    if not filename:
        raise _SkipError("no filename")
    path = resolve_mesh(filename, search)
    try:
        return _fitted(link, path, shape, mesh)
    except _SkipError as err:
        raise _SkipError(str(err), found=True) from err


def _fitted(
    link: str, path: Path, shape: ElementTree.Element, mesh: ElementTree.Element
) -> Capsule:
    """The capsule of the mesh file ``path`` scaled by ``mesh``'s ``scale`` and placed by
    ``shape``'s ``<origin>``, in ``link``'s frame."""
    try:
        transform = urdf_origin(shape.find("origin"))
    except BadGeometryError as err:
        raise _SkipError("<origin> is not finite numbers") from err
    scale = _scale(mesh.get("scale"))
    file_type = MESH_FORMATS.get(path.suffix.lower())
    if file_type is None:
        raise _SkipError(f"format '{path.suffix or 'none'}' not read (STL, OBJ, PLY, DAE)")
    vertices = _load_vertices(_read_bounded(path, file_type), file_type)
    if not np.all(np.isfinite(vertices)):
        raise _SkipError("mesh has vertices that are not finite numbers")
    in_link = (vertices * scale) @ transform[:3, :3].T + transform[:3, 3]
    extent = float(np.max(np.ptp(in_link, axis=0)))
    if not math.isfinite(extent) or extent > MAX_MESH_EXTENT_M:
        raise _SkipError(f"scaled extent {extent:.3g} m exceeds {MAX_MESH_EXTENT_M:g} m")
    a, b, radius = fit_capsule(in_link)
    return Capsule(link=link, a=a, b=b, radius=radius, source=CapsuleSource.MESH)


def mesh_geometry(urdf_xml: str, search: MeshSearch) -> MeshGeometry:
    """Capsules fitted to the meshes of each link's visuals (else collisions) of ``urdf_xml``,
    and the account of every one (:class:`MeshGeometry`); unparsable XML gives none."""
    try:
        root = ElementTree.fromstring(urdf_xml)
    except ElementTree.ParseError:
        return MeshGeometry(search=search.label)
    capsules: list[Capsule] = []
    loaded: list[str] = []
    skipped: list[SkippedMesh] = []
    referenced = 0
    for link in root.iter("link"):
        name = link.get("name", "")
        # The same geometry the primitives come from (monitor/silhouette.py).
        for shape in link.findall("visual") or link.findall("collision"):
            geometry = shape.find("geometry")
            mesh = None if geometry is None else geometry.find("mesh")
            if mesh is None:
                continue
            referenced += 1
            filename = mesh.get("filename", "")
            try:
                if referenced > MAX_URDF_MESHES:
                    raise _SkipError(f"beyond the first {MAX_URDF_MESHES} meshes of the URDF")
                capsules.append(_mesh_capsule(name, shape, mesh, search))
                loaded.append(filename)
            except _SkipError as err:
                skipped.append(
                    SkippedMesh(link=name, filename=filename, reason=str(err), found=err.found)
                )
    return MeshGeometry(
        capsules=tuple(capsules),
        referenced=referenced,
        loaded=tuple(loaded),
        skipped=tuple(skipped),
        search=search.label,
    )
