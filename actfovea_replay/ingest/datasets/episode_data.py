"""One dataset episode as arrays: what the LeRobot and HDF5 readers produce (no roles yet).

A dataset keeps an episode as rows: numeric features as (N, D) arrays, camera features as a
stream of frames, and a time per row. :class:`EpisodeData` holds them; the roles
(``roles.py``) then say which feature plays which part, and ``reader.py`` turns the rows into
the role-keyed message stream every log reader produces.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from actfovea_replay.ingest.problems import Problem
from actfovea_replay.ingest.readers.base import DatasetFormat
from actfovea_replay.model.messages import FloatArray, UInt8Array

#: Log time of a dataset episode's row 0: a fixed epoch (2026-01-01T00:00:00Z), so that the
#: same dataset always gives the same stamps (a dataset's ``timestamp`` counts from its start).
DATASET_EPOCH_NS = 1_767_225_600_000_000_000


class DatasetError(ValueError):
    """Raised for a dataset (or one of its episodes) that cannot be read at all."""


@dataclass(frozen=True, slots=True, kw_only=True)
class FeatureInfo:
    """A feature as the dataset declares it: ``dtype`` (``video``, ``image``, ``float32``,
    ...), ``shape`` and the names of its dimensions (empty when not given)."""

    name: str
    dtype: str
    shape: tuple[int, ...]
    names: tuple[str, ...] = ()

    @property
    def is_image(self) -> bool:
        """True for a camera feature (video, or images in the table)."""
        return self.dtype in ("video", "image")

    @property
    def width(self) -> int:
        """Values per row of a numeric feature (the product of its shape)."""
        return int(np.prod(self.shape)) if self.shape else 1


@dataclass(slots=True, kw_only=True)
class CameraFrames:
    """A camera feature of one episode: ``count`` frames (checked before any is decoded) of
    ``width`` x ``height``, read in row order by ``open()``."""

    feature: str
    count: int
    width: int | None
    height: int | None
    open: Callable[[], Iterator[UInt8Array]]
    where: str
    """The file the frames come from, relative to the dataset (for problems)."""


@dataclass(slots=True, kw_only=True)
class EpisodeData:
    """One episode of a dataset, ready for role mapping."""

    container: Path
    member: str
    format: DatasetFormat
    fps: float | None
    times_s: FloatArray
    features: dict[str, FeatureInfo]
    columns: dict[str, FloatArray]
    cameras: dict[str, CameraFrames]
    instruction: str | None = None
    problems: list[Problem] = field(default_factory=list)

    @property
    def display_name(self) -> str:
        """``<dataset>/<member>``, e.g. ``libero_spatial/ep3``."""
        return f"{self.container.name}/{self.member}"

    @property
    def rows(self) -> int:
        """Rows (frames) of the episode's table."""
        return int(self.times_s.shape[0])


def rotate_180(frame: UInt8Array) -> UInt8Array:
    """``frame`` turned by 180 degrees (LIBERO renders upside down; openpi turns it back)."""
    return np.ascontiguousarray(frame[::-1, ::-1])
