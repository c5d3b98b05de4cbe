"""ROS 1 ``.bag`` files and rosbag2 directories, via rosbags.

A rosbag2 directory with ``mcap`` storage is read through :class:`McapFileReader` over its files,
which keeps the publish-time clock that rosbags' storage plugin drops. sqlite3 storage and ROS 1
bags go through rosbags' ``AnyReader``, with a typestore for bags without embedded definitions.
"""

from __future__ import annotations

import dataclasses
import os
import re
import sqlite3
import struct
from collections.abc import Collection, Iterator
from pathlib import Path

import yaml
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from actfovea_replay.errors import LogFormatError
from actfovea_replay.ingest.problems import Problem, ProblemKind
from actfovea_replay.ingest.readers.base import (
    ChannelInfo,
    Decoder,
    LogFormat,
    LogReader,
    MessageEncoding,
    RawMessage,
)
from actfovea_replay.ingest.readers.mcap_reader import McapFileReader
from actfovea_replay.ingest.sidecars import read_metadata_sidecar
from actfovea_replay.textfiles import TextFileError, parse_yaml, read_text

# What a damaged bag raises from rosbags or the storage underneath it.
ROSBAGS_ERRORS = (
    AnyReaderError,
    Ros1ReaderError,
    Ros2ReaderError,
    SerdeError,
    sqlite3.DatabaseError,
    OSError,
    struct.error,
    # rosbags checks a damaged index or record with assert, or fails on it while unpacking.
    AssertionError,
    ValueError,
    IndexError,
    KeyError,
    EOFError,
    OverflowError,
)


#: PyYAML's safe loader, in C (libyaml) when PyYAML has it: the same documents, parsed several
#: times faster (a bag's metadata.yaml lists every topic).
_SAFE_LOADER: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


_ONE_STRING_TUPLE = re.compile(r"\('([^']*)',\)")


def error_reason(err: BaseException, path: Path) -> str:
    """The library's message for ``err``, with the folders above ``path`` cut from any path it
    names (reports hold no absolute paths) and a one-string tuple shown as its string."""
    # rosbags formats some causes as tuples: "index looks damaged: ('Header could not ...',)".
    text = _ONE_STRING_TUPLE.sub(r"\1", str(err))
    for folder in {path.absolute().parent, path.resolve().parent}:
        text = text.replace(f"{folder}{os.sep}", "")
    # A failed assert inside the library says nothing: name the kind of damage at least.
    return text or f"damaged data ({type(err).__name__})"


def read_rosbag2_metadata(directory: Path) -> dict[str, object]:
    """The ``rosbag2_bagfile_information`` map of a bag directory's metadata.yaml."""
    path = directory / "metadata.yaml"
    try:
        document = parse_yaml(read_text(path), _SAFE_LOADER)
    except TextFileError as err:
        msg = f"cannot read rosbag2 metadata.yaml: {error_reason(err, directory)}"
        raise LogFormatError(msg, file=directory.name) from err
    info = document.get("rosbag2_bagfile_information") if isinstance(document, dict) else None
    if not isinstance(info, dict):
        msg = "metadata.yaml has no rosbag2_bagfile_information"
        raise LogFormatError(msg, file=directory.name)
    return info


def _custom_data(info: dict[str, object]) -> dict[str, dict[str, str]]:
    """rosbag2 custom_data values holding JSON string maps (how our writer stores metadata)."""
    import json

    custom = info.get("custom_data") or {}
    result: dict[str, dict[str, str]] = {}
    if isinstance(custom, dict):
        for name, value in custom.items():
            try:
                parsed = json.loads(value) if isinstance(value, str) else None
            except json.JSONDecodeError:
                parsed = None
            if isinstance(parsed, dict):
                result[str(name)] = {str(k): str(v) for k, v in parsed.items()}
    return result


class RosbagsReader(LogReader):
    """A ROS 1 bag or a rosbag2 sqlite3 directory, read with rosbags' AnyReader."""

    def __init__(
        self, path: Path, *, log_format: LogFormat, info: dict[str, object] | None = None
    ) -> None:
        """``info``: the bag's rosbag2 metadata when the caller read it already."""
        super().__init__(path)
        self.format = log_format
        self.has_publish_time = False
        store = Stores.ROS1_NOETIC if log_format is LogFormat.ROS1 else Stores.ROS2_HUMBLE
        self._reader = AnyReader([path], default_typestore=get_typestore(store))
        try:
            self._reader.open()
        except ROSBAGS_ERRORS as err:
            msg = f"not a readable {log_format.value}: {error_reason(err, path)}"
            if log_format is LogFormat.ROS1 and "index" in msg.lower():
                # A ROS 1 bag is indexed at its end: a recorder killed mid-write leaves none.
                msg += " (a bag cut off before its index was written: `rosbag reindex` a copy)"
            raise LogFormatError(msg, file=path.name) from err
        self._connections: dict[str, list[Connection]] = {}
        for connection in self._reader.connections:
            self._connections.setdefault(connection.topic, []).append(connection)
        self._metadata = (
            _custom_data(read_rosbag2_metadata(path) if info is None else info)
            if log_format is not LogFormat.ROS1
            else read_metadata_sidecar(path)  # ROS 1 bags hold no metadata records
        )

    def channels(self) -> dict[str, ChannelInfo]:
        encoding = MessageEncoding.ROS1 if self.format is LogFormat.ROS1 else MessageEncoding.CDR
        return {
            topic: ChannelInfo(
                topic=topic,
                type_name=connections[0].msgtype,
                encoding=encoding,
                message_count=sum(c.msgcount for c in connections),
            )
            for topic, connections in sorted(self._connections.items())
        }

    def metadata(self) -> dict[str, dict[str, str]]:
        return self._metadata

    def decoder(self, topic: str) -> Decoder:
        msgtype = self._connections[topic][0].msgtype
        reader = self._reader
        return lambda data: reader.deserialize(data, msgtype)

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        connections = [c for topic in sorted(topics) for c in self._connections.get(topic, [])]
        if not connections:
            return
        last_ns = None
        try:
            for connection, timestamp, data in self._reader.messages(connections=connections):
                last_ns = timestamp
                yield RawMessage(
                    topic=connection.topic, log_ns=timestamp, publish_ns=None, data=bytes(data)
                )
        except ROSBAGS_ERRORS as err:
            self.problems.append(
                Problem(
                    kind=ProblemKind.TRUNCATED,
                    file=self.display_name,
                    log_ns=last_ns,
                    detail=f"reading stopped: {error_reason(err, self.path)}",
                    lost_messages=1,
                    lost_is_lower_bound=True,
                )
            )

    def close(self) -> None:
        self._reader.close()


class Rosbag2McapReader(LogReader):
    """A rosbag2 directory with mcap storage: its files read in order as one log."""

    format = LogFormat.ROS2_MCAP
    has_publish_time = True

    def __init__(self, path: Path, info: dict[str, object]) -> None:
        super().__init__(path)
        relative = info.get("relative_file_paths") or []
        if not isinstance(relative, list) or not relative:
            msg = "rosbag2 metadata.yaml lists no storage files"
            raise LogFormatError(msg, file=path.name)
        self._parts: list[McapFileReader] = []
        for name in relative:
            part = path / str(name)
            if not part.is_file():
                msg = f"storage file {name} listed in metadata.yaml is missing"
                raise LogFormatError(msg, file=path.name)
            self._parts.append(McapFileReader(part, display_name=f"{path.name}/{name}"))
        self._metadata = _custom_data(info)

    def channels(self) -> dict[str, ChannelInfo]:
        merged: dict[str, ChannelInfo] = {}
        for part in self._parts:
            for topic, channel in part.channels().items():
                earlier = merged[topic].message_count if topic in merged else 0
                merged[topic] = dataclasses.replace(
                    channel, message_count=earlier + channel.message_count
                )
        return dict(sorted(merged.items()))

    def metadata(self) -> dict[str, dict[str, str]]:
        merged = dict(self._metadata)
        for part in self._parts:
            merged.update(part.metadata())
        return merged

    def decoder(self, topic: str) -> Decoder:
        for part in self._parts:
            if topic in part.channels():
                return part.decoder(topic)
        raise KeyError(topic)

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        for part in self._parts:
            yield from part.messages(topics)
            self.problems.extend(part.problems)
            part.problems.clear()


def open_rosbag1(path: Path) -> LogReader:
    """Reader factory for ROS 1 ``.bag`` files."""
    return RosbagsReader(path, log_format=LogFormat.ROS1)


def open_rosbag2(path: Path) -> LogReader:
    """Reader factory for rosbag2 directories (sqlite3 or mcap storage)."""
    info = read_rosbag2_metadata(path)
    storage = str(info.get("storage_identifier", "sqlite3"))
    if storage == "mcap":
        return Rosbag2McapReader(path, info)
    if storage == "sqlite3":
        return RosbagsReader(path, log_format=LogFormat.ROS2_SQLITE3, info=info)
    msg = f"rosbag2 storage {storage!r} is not supported (expected sqlite3 or mcap)"
    raise LogFormatError(msg, file=path.name)
