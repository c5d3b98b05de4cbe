"""Datasets as logs: each episode of a LeRobot dataset folder, and each demo of a robomimic /
LIBERO HDF5 file, is one log named ``<dataset>/ep<index>`` (``<file>/demo_N``).

A member path is ``DATASET_DIR/ep3`` or ``FILE.hdf5/demo_3``: it does not exist on disk, its
parent is the dataset. :func:`expand_dataset` lists the members of a dataset (``--episodes``
selects some), :func:`open_dataset_episode` opens one as a
:class:`~actfovea_replay.ingest.readers.base.LogReader`. Nothing is ever written to a dataset.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from actfovea_replay.assets import robot_urdf_path
from actfovea_replay.errors import LogFormatError, UsageError
from actfovea_replay.ingest.datasets.calibration_file import (
    CalibrationFile,
    load_calibration_file,
)
from actfovea_replay.ingest.datasets.episode_data import DatasetError, EpisodeData
from actfovea_replay.ingest.datasets.hdf5 import (
    DEMO_NAME,
    demo_content_hash,
    demo_index,
    demo_names,
    is_hdf5_file,
    load_demo,
)
from actfovea_replay.ingest.datasets.lerobot import (
    INFO_PATH,
    episode_rows,
    is_lerobot_dataset,
    load_episode_data,
    read_info,
)
from actfovea_replay.ingest.datasets.reader import DatasetEpisodeReader
from actfovea_replay.ingest.datasets.roles import (
    DETECTED,
    PRESETS,
    DatasetRoles,
    load_roles_file,
    preset_roles,
    resolve,
)
from actfovea_replay.ingest.sidecars import find_sidecar
from actfovea_replay.model.messages import DEFAULT_MAX_IMAGE_PIXELS
from actfovea_replay.textfiles import TextFileError, read_text

_EPISODE = re.compile(r"^ep(\d{1,9})$")
#: Most episodes one ``--episodes`` range may name.
MAX_EPISODE_RANGE = 1_000_000


@dataclass(frozen=True, slots=True)
class DatasetMember:
    """One episode (``ep3``) of a LeRobot dataset folder or one demo of an HDF5 file."""

    container: Path
    member: str
    kind: str  # "lerobot" or "hdf5"

    @property
    def display_name(self) -> str:
        """``<dataset>/<member>``."""
        return f"{self.container.name}/{self.member}"


def dataset_kind(path: Path) -> str | None:
    """``lerobot`` for a LeRobot dataset folder, ``hdf5`` for an HDF5 file, else None."""
    if is_lerobot_dataset(path):
        return "lerobot"
    if is_hdf5_file(path):
        return "hdf5"
    return None


def looks_like_dataset_folder(path: Path) -> bool:
    """A folder that is a LeRobot dataset, or that misses only its ``meta/info.json``
    (``data/`` and ``meta/`` present): audited as a dataset, so the error names the file."""
    if not path.is_dir():
        return False
    return is_lerobot_dataset(path) or ((path / "data").is_dir() and (path / "meta").is_dir())


def split_member(path: Path) -> DatasetMember | None:
    """The dataset member ``path`` names, or None (a path on disk is never a member)."""
    if path.exists():
        return None
    parent = path.parent
    kind = dataset_kind(parent) if parent != path else None
    if kind == "lerobot" and _EPISODE.match(path.name):
        return DatasetMember(parent, path.name, kind)
    if kind is None and looks_like_dataset_folder(parent) and _EPISODE.match(path.name):
        return DatasetMember(parent, path.name, "lerobot")
    if kind == "hdf5" and DEMO_NAME.match(path.name):
        return DatasetMember(parent, path.name, kind)
    return None


def log_root(path: Path) -> Path:
    """The file or folder on disk a log path stands for (a dataset episode: its dataset)."""
    member = split_member(path)
    return path if member is None else member.container


def parse_episodes(text: str) -> frozenset[int]:
    """``--episodes 3,7-9`` -> {3, 7, 8, 9}; :class:`UsageError` for anything else."""
    chosen: set[int] = set()
    for part in (p.strip() for p in text.split(",")):
        match = re.fullmatch(r"(\d{1,9})(?:-(\d{1,9}))?", part)
        if match is None:
            msg = f"--episodes: {part!r} is not N or N-M (e.g. 3,7-9)"
            raise UsageError(msg)
        start = int(match.group(1))
        stop = int(match.group(2) or start)
        if stop < start or stop - start >= MAX_EPISODE_RANGE:
            msg = f"--episodes: {part!r} is not an increasing range of at most {MAX_EPISODE_RANGE}"
            raise UsageError(msg)
        chosen.update(range(start, stop + 1))
    return frozenset(chosen)


def _error(err: DatasetError, name: str) -> LogFormatError:
    return LogFormatError(" ".join(str(err).split()), file=name)


def expand_dataset(path: Path, episodes: frozenset[int] | None = None) -> list[Path]:
    """The member paths of the dataset ``path`` (every episode, or those in ``episodes``).

    Raises :class:`LogFormatError` (one line naming the dataset) for an unreadable dataset,
    and when ``episodes`` selects none of its episodes.
    """
    if path.is_dir():
        try:
            info = read_info(path)
            indices = sorted(episode_rows(path, info))
        except DatasetError as err:
            raise _error(err, path.name) from err
        members = [f"ep{i}" for i in indices if episodes is None or i in episodes]
    else:
        try:
            names = demo_names(path)
        except DatasetError as err:
            raise _error(err, path.name) from err
        members = [n for n in names if episodes is None or demo_index(n) in episodes]
    if not members:
        chosen = "" if episodes is None else " selected by --episodes"
        msg = f"no episode{chosen} in this dataset"
        raise LogFormatError(msg, file=path.name)
    return [path / member for member in members]


def _roles_for(member: DatasetMember, preset: str | None) -> DatasetRoles:
    if preset is not None:
        return preset_roles(preset)
    sidecar = find_sidecar(member.container, "roles")
    return load_roles_file(sidecar) if sidecar is not None else DETECTED


def _urdf_for(roles: DatasetRoles, member: DatasetMember) -> tuple[str, str] | None:
    if roles.urdf is not None:
        try:
            return read_text(roles.urdf), f"{roles.source}: urdf {roles.urdf.name}"
        except TextFileError as err:
            msg = f"{roles.source}: cannot read URDF {roles.urdf.name}: {err}"
            raise LogFormatError(msg, file=member.display_name) from err
    if roles.robot is not None:
        return read_text(robot_urdf_path(roles.robot)), f"{roles.source}: robot {roles.robot}"
    return None


def _load(member: DatasetMember, *, rotate: bool, max_pixels: int) -> EpisodeData:
    if member.kind == "hdf5":
        return load_demo(member.container, member.member, max_pixels=max_pixels, rotate=rotate)
    info = read_info(member.container)
    index = int(member.member[2:])
    rows = episode_rows(member.container, info)
    if index not in rows:
        msg = f"no episode {index} in the dataset's episode table"
        raise DatasetError(msg)
    return load_episode_data(
        member.container, info, index, rows[index], max_pixels=max_pixels, rotate=rotate
    )


def open_dataset_episode(
    member: DatasetMember,
    *,
    preset: str | None = None,
    max_image_pixels: int = DEFAULT_MAX_IMAGE_PIXELS,
) -> DatasetEpisodeReader:
    """``member`` opened as a log, its roles from ``preset``, else the dataset's roles
    sidecar, else detection. Raises :class:`LogFormatError` (exit 1) for data that cannot be
    read and :class:`~actfovea_replay.errors.ConfigError` (exit 2) for a bad sidecar."""
    roles = _roles_for(member, preset)
    try:
        episode = _load(member, rotate=roles.rotate_180, max_pixels=max_image_pixels)
        resolved = resolve(roles, episode)
    except DatasetError as err:
        raise _error(err, member.display_name) from err
    sidecar = find_sidecar(member.container, "calibration")
    calibration: CalibrationFile | None = (
        load_calibration_file(sidecar).for_member(member.member) if sidecar is not None else None
    )
    urdf = _urdf_for(roles, member)
    reader = DatasetEpisodeReader(
        episode, resolved, calibration=calibration, urdf=urdf, sidecar_base=member.container
    )
    reader.urdf_label = None if urdf is None else urdf[1]
    return reader


def member_content_hash(member: DatasetMember) -> tuple[int, str]:
    """(bytes, ``sha256:``) of what the member's audit reads: for LeRobot, ``meta/info.json``,
    the episode's metadata row, its table rows and the video packets of its time range; for
    HDF5, the demo's datasets. Shared files are not hashed whole once per episode."""
    if member.kind == "hdf5":
        return demo_content_hash(member.container, member.member)
    import pyarrow as pa

    root = member.container
    digest = hashlib.sha256()
    total = 0
    try:
        info_bytes = (root / INFO_PATH).read_bytes()
    except OSError:
        info_bytes = b""  # its audit fails and says why
    digest.update(info_bytes)
    total += len(info_bytes)
    try:
        info = read_info(root)
        index = int(member.member[2:])
        row = episode_rows(root, info).get(index, {})
        episode = load_episode_data(
            root, info, index, row, max_pixels=DEFAULT_MAX_IMAGE_PIXELS, rotate=False
        )
    except DatasetError:
        return total, f"sha256:{digest.hexdigest()}"
    digest.update(json.dumps(row, sort_keys=True, default=str).encode())
    import numpy as np

    digest.update(np.ascontiguousarray(episode.times_s).tobytes())
    for name in sorted(episode.columns):
        values = np.ascontiguousarray(episode.columns[name])
        digest.update(name.encode() + b"\0" + values.tobytes())
        total += values.nbytes
    for name in sorted(episode.cameras):
        frames = episode.cameras[name]
        digest.update(f"{name}\0{frames.where}\0{frames.count}\0".encode())
        path = root / frames.where
        if path.suffix == ".mp4" and path.is_file():
            total += _packets_hash(digest, path, row, name, fps=info.fps, version=info.version)
        elif path.is_file():
            total += path.stat().st_size
            digest.update(str(path.stat().st_size).encode())
    del pa
    return total, f"sha256:{digest.hexdigest()}"


def _packets_hash(
    digest: Any, path: Path, row: dict[str, object], key: str, *, fps: float, version: str
) -> int:
    import av

    start = row.get(f"videos/{key}/from_timestamp", 0.0) if version == "v3.0" else 0.0
    end = row.get(f"videos/{key}/to_timestamp") if version == "v3.0" else None
    start_s = float(start) if isinstance(start, int | float) else 0.0
    end_s = float(end) if isinstance(end, int | float) else None
    half = 0.5 / fps
    total = 0
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            base = stream.time_base
            if base is None:
                return 0
            for packet in container.demux(stream):
                if packet.pts is None or packet.size == 0:
                    continue
                t = float(packet.pts * base)
                if t < start_s - half or (end_s is not None and t >= end_s - half):
                    continue
                data = bytes(packet)
                digest.update(data)
                total += len(data)
    except Exception:  # a damaged video: its audit reports it; the hash covers what was read
        digest.update(b"unreadable")
    return total


__all__ = [
    "PRESETS",
    "DatasetMember",
    "dataset_kind",
    "expand_dataset",
    "log_root",
    "looks_like_dataset_folder",
    "member_content_hash",
    "open_dataset_episode",
    "parse_episodes",
    "split_member",
]
