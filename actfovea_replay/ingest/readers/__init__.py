"""Log readers, picked by file type from one registry."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from actfovea_replay.errors import LogFormatError
from actfovea_replay.ingest.datasets import (
    dataset_kind,
    expand_dataset,
    looks_like_dataset_folder,
    open_dataset_episode,
    split_member,
)
from actfovea_replay.ingest.readers.base import (
    ChannelInfo,
    Decoder,
    LogFormat,
    LogReader,
    MessageEncoding,
    RawMessage,
    ReaderFactory,
    UnsupportedEncoding,
)
from actfovea_replay.ingest.readers.mcap_reader import McapFileReader, is_mcap_file, open_mcap
from actfovea_replay.ingest.readers.rosbag_reader import open_rosbag1, open_rosbag2

ROS1_MAGIC = b"#ROSBAG V2.0"

# File suffix (or "dir" for a rosbag2 directory) -> reader factory.
READERS: dict[str, ReaderFactory] = {
    ".mcap": open_mcap,
    ".bag": open_rosbag1,
    "dir": open_rosbag2,
}


def open_log(
    path: Path,
    *,
    display_name: str | None = None,
    preset: str | None = None,
    max_image_pixels: int | None = None,
) -> LogReader:
    """Open ``path`` with the reader its type calls for; never modifies the file.

    A dataset member (``DATASET_DIR/ep3``, ``FILE.hdf5/demo_3``) opens as a log of that
    episode, its roles from ``preset`` or the dataset's sidecar. Raises
    :class:`LogFormatError` for a missing path or a file that is not a log we read.
    """
    member = split_member(path)
    if member is not None:
        kwargs = {} if max_image_pixels is None else {"max_image_pixels": max_image_pixels}
        dataset = open_dataset_episode(member, preset=preset, **kwargs)
        if display_name is not None:
            dataset.display_name = display_name
        return dataset
    name = display_name or path.name
    if is_dataset(path):
        msg = (
            "a dataset holds one log per episode: name one (DATASET/ep3, FILE.hdf5/demo_3), "
            "or pass the dataset to a command that expands it (audit, info)"
        )
        expand_dataset(path)  # raises the reason when the dataset cannot be read
        raise LogFormatError(msg, file=name)
    if not path.exists():
        msg = "no such file or directory"
        raise LogFormatError(msg, file=name)
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            msg = "directory is not a rosbag2 bag (no metadata.yaml)"
            raise LogFormatError(msg, file=name)
        key = "dir"
    else:
        key = _sniff(path)
    reader = READERS[key](path)
    reader.display_name = name
    return reader


def looks_like_log(path: Path) -> bool:
    """Whether ``path`` is a log this tool reads (by content: MCAP or ROS 1 magic, or a rosbag2
    directory), so a glob over a folder skips the sidecar files beside the logs."""
    if path.is_dir():
        return is_rosbag2_directory(path)
    try:
        with path.open("rb") as stream:
            head = stream.read(16)
    except OSError:
        return False
    return head.startswith(b"\x89MCAP") or head.startswith(ROS1_MAGIC)


def is_dataset(path: Path) -> bool:
    """A LeRobot dataset folder (or a folder that looks like one but lacks its
    ``meta/info.json``) or an HDF5 file: one log per episode."""
    if is_rosbag2_directory(path):
        return False
    return dataset_kind(path) is not None or looks_like_dataset_folder(path)


def is_rosbag2_directory(path: Path) -> bool:
    """Whether ``path`` is a rosbag2 bag: a directory holding its ``metadata.yaml``."""
    return path.is_dir() and (path / "metadata.yaml").is_file()


def expand_log_paths(
    paths: Iterable[Path], *, episodes: frozenset[int] | None = None
) -> list[Path]:
    """The logs named by ``paths``: a folder that is not a rosbag2 bag stands for every log
    below it (recursively, in sorted order, by content as :func:`looks_like_log` decides; a bag
    directory is one log and is not searched further). A dataset (a LeRobot folder, an HDF5
    file) stands for its episodes, or for those in ``episodes``. Other paths are kept as
    given, so a missing or unreadable one is reported by the audit of that log.

    Raises :class:`LogFormatError` for a folder with no log anywhere below it.
    """
    found: list[Path] = []
    for path in paths:
        if is_dataset(path):
            found.extend(_dataset_members(path, episodes))
            continue
        if not path.is_dir() or is_rosbag2_directory(path):
            found.append(path)
            continue
        inside = _logs_below(path, episodes=episodes)
        if not inside:
            msg = (
                "a folder with no log below it (MCAP, ROS 1 .bag, rosbag2 directory, LeRobot "
                "dataset or HDF5 demonstration file)"
            )
            raise LogFormatError(msg, file=str(path))
        found.extend(inside)
    return found


def _logs_below(
    folder: Path, seen: set[Path] | None = None, *, episodes: frozenset[int] | None = None
) -> list[Path]:
    # A folder is searched once even when symlinks lead back to it (no endless recursion).
    seen = set() if seen is None else seen
    real = folder.resolve()
    if real in seen:
        return []
    seen.add(real)
    logs: list[Path] = []
    for entry in sorted(folder.iterdir(), key=lambda item: item.name):
        if entry.is_dir():
            if is_rosbag2_directory(entry):
                logs.append(entry)
            elif is_dataset(entry):
                logs.extend(_dataset_members(entry, episodes))
            elif not entry.name.startswith("."):
                logs.extend(_logs_below(entry, seen, episodes=episodes))
        elif looks_like_log(entry):
            logs.append(entry)
        elif dataset_kind(entry) == "hdf5":
            logs.extend(_dataset_members(entry, episodes))
    return logs


def _dataset_members(path: Path, episodes: frozenset[int] | None) -> list[Path]:
    """The episodes of a dataset; a dataset that cannot be listed stands for itself, so its
    audit fails with the reason and the other logs of the batch go on."""
    try:
        members = expand_dataset(path)
    except LogFormatError:
        return [path]
    # An --episodes selection that names none of them is a mistake of the command line.
    return members if episodes is None else expand_dataset(path, episodes)


def _sniff(path: Path) -> str:
    """The registry key of a file, from its first bytes rather than trusting its suffix."""
    try:
        with path.open("rb") as stream:
            head = stream.read(16)
    except OSError as err:
        msg = f"cannot read: {err.strerror}"
        raise LogFormatError(msg, file=path.name) from err
    if head.startswith(b"\x89MCAP"):
        return ".mcap"
    if head.startswith(ROS1_MAGIC):
        return ".bag"
    if path.suffix == ".db3":
        msg = "a bare .db3 file: open the rosbag2 directory that holds it and its metadata.yaml"
        raise LogFormatError(msg, file=path.name)
    msg = "not a log this tool reads (expected an MCAP file, a ROS 1 .bag or a rosbag2 directory)"
    raise LogFormatError(msg, file=path.name)


__all__ = [
    "READERS",
    "ChannelInfo",
    "Decoder",
    "LogFormat",
    "LogReader",
    "McapFileReader",
    "MessageEncoding",
    "RawMessage",
    "UnsupportedEncoding",
    "expand_log_paths",
    "is_dataset",
    "is_mcap_file",
    "is_rosbag2_directory",
    "looks_like_log",
    "open_log",
]
