"""The robot's body as capsules, and what its URDF's meshes gave (pure data).

A :class:`Capsule` is the one shape the silhouette draws (``monitor/silhouette.py``). The
capsules fitted to a URDF's meshes are made outside the monitor (``ingest/meshes.py`` reads the
files) and reach it through the calibration as a :class:`MeshGeometry`, which also says, per
``<mesh filename=...>`` string of the URDF, whether it was used and why not.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


class CapsuleSource(StrEnum):
    """Where a silhouette capsule comes from."""

    CHAIN = "chain"  # a joint's segment, parent link origin to child link origin
    PRIMITIVE = "primitive"  # a URDF box, cylinder, capsule or sphere
    MESH = "mesh"  # fitted to a URDF mesh's vertices
    DEFAULT = "default"  # a link nothing else says anything about


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Capsule:
    """A segment ``a``-``b`` (link frame, m) swept by a sphere of ``radius`` (m)."""

    link: str
    a: F64
    b: F64
    radius: float
    source: CapsuleSource = CapsuleSource.PRIMITIVE


@dataclass(frozen=True, slots=True, kw_only=True)
class SkippedMesh:
    """A ``<mesh>`` the silhouette does without: its URDF ``filename`` string (never the
    resolved path, so reports do not depend on where files sit), whether its file was found,
    and why it was skipped."""

    link: str
    filename: str
    reason: str
    found: bool = False


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class MeshGeometry:
    """The capsules fitted to a URDF's meshes and the account of every mesh it names.

    ``referenced`` counts the ``<mesh>`` elements of the geometry the silhouette reads (each
    link's visuals, else its collisions); ``loaded`` names those whose capsule is in
    ``capsules``, ``skipped`` the others. ``search`` says where ``package://`` was resolved
    (``--package-path``, ``ROS_PACKAGE_PATH``, ``AMENT_PREFIX_PATH`` or ``none``).
    """

    capsules: tuple[Capsule, ...] = ()
    referenced: int = 0
    loaded: tuple[str, ...] = ()
    skipped: tuple[SkippedMesh, ...] = ()
    search: str = "none"

    def to_dict(self) -> dict[str, object]:
        """JSON form (report ``robot.geometry.meshes``, ``info --json``)."""
        return {
            "referenced": self.referenced,
            "loaded": len(self.loaded),
            "search": self.search,
            "skipped": [
                {
                    "link": skip.link,
                    "filename": skip.filename,
                    "found": skip.found,
                    "reason": skip.reason,
                }
                for skip in self.skipped
            ],
        }

    def summary(self) -> str:
        """One line: ``meshes 1 of 2 loaded (skipped: name: reason; ...)``."""
        text = f"meshes {len(self.loaded)} of {self.referenced} loaded"
        if self.skipped:
            text += " (skipped: " + "; ".join(f"{s.filename}: {s.reason}" for s in self.skipped)
            text += ")"
        return text


def capsule_counts(capsules: tuple[Capsule, ...]) -> dict[str, int]:
    """How many of ``capsules`` come from each :class:`CapsuleSource` (every source named)."""
    return {
        source.value: sum(capsule.source is source for capsule in capsules)
        for source in CapsuleSource
    }


def geometry_dict(capsules: tuple[Capsule, ...], meshes: MeshGeometry) -> dict[str, object]:
    """The report's ``robot.geometry``: the silhouette's capsules per source and the account
    of the URDF's meshes."""
    return {"capsules": capsule_counts(capsules), "meshes": meshes.to_dict()}


def geometry_summary(capsules: tuple[Capsule, ...], meshes: MeshGeometry) -> str:
    """One line for ``info``: ``chain 9, primitive 22, mesh 0, default 0 capsules; meshes ...``."""
    counts = ", ".join(f"{source} {count}" for source, count in capsule_counts(capsules).items())
    return f"{counts} capsules; {meshes.summary()}"
