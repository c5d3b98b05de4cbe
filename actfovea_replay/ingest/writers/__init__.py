"""Log writers for the formats we read: MCAP (ROS 2 profile), rosbag2 (sqlite3, mcap), ROS 1.

Every writer serializes through one rosbags typestore, so the same model messages give the same
content in every format. Output is written to a temporary path beside the target and renamed into
place on :meth:`LogWriter.close`, so a crash never leaves a half-written log under the real name.
"""

from __future__ import annotations

import json
import shutil
from abc import ABC, abstractmethod
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from actfovea_replay.atomic import replace_into, temporary_sibling
from actfovea_replay.errors import UsageError
from actfovea_replay.ingest.readers.base import LogFormat
from actfovea_replay.ingest.ros_messages import to_ros
from actfovea_replay.model.messages import Message


def _check_target(path: Path, *, directory: bool) -> None:
    """Refuse to replace anything but a previous log of the same kind (never a user folder)."""
    if not path.exists():
        return
    if directory and not (path.is_dir() and (path / "metadata.yaml").is_file()):
        msg = f"refusing to replace {path.name}: it exists and is not a rosbag2 directory"
        raise UsageError(msg, file=path.name)
    if not directory and path.is_dir():
        msg = f"refusing to replace {path.name}: it is a directory"
        raise UsageError(msg, file=path.name)


class LogWriter(ABC):
    """Writes model messages to one log; topics are declared with their ROS type first."""

    format: LogFormat
    #: True for formats stored as a directory (rosbag2).
    writes_directory = False

    def __init__(self, path: Path, store: Typestore) -> None:
        _check_target(path, directory=self.writes_directory)
        self.path = path
        self._store = store
        self._types: dict[str, str] = {}
        self._closed = False

    def add_topic(self, topic: str, type_name: str) -> None:
        """Declare ``topic`` with a ROS type such as ``sensor_msgs/msg/Image``."""
        if topic in self._types:
            return
        self._types[topic] = type_name
        self._add_topic(topic, type_name)

    def write(
        self, topic: str, message: Message, *, log_ns: int, publish_ns: int | None = None
    ) -> None:
        """Append one message; ``publish_ns`` defaults to ``log_ns`` where the format keeps it."""
        ros_message = to_ros(self._store, self._types[topic], message)
        self._write(topic, ros_message, log_ns, log_ns if publish_ns is None else publish_ns)

    def write_ros(
        self, topic: str, ros_message: Any, *, log_ns: int, publish_ns: int | None = None
    ) -> None:
        """Append an already-built ROS object (tests use this to write malformed messages)."""
        self._write(topic, ros_message, log_ns, log_ns if publish_ns is None else publish_ns)

    def set_metadata(self, name: str, values: Mapping[str, str]) -> None:  # noqa: B027
        """Store a named string map (MCAP metadata record; rosbag2 custom_data as JSON)."""

    @property
    def typestore(self) -> Typestore:
        """The typestore the messages are serialized with."""
        return self._store

    @abstractmethod
    def _add_topic(self, topic: str, type_name: str) -> None: ...

    @abstractmethod
    def _write(self, topic: str, ros_message: Any, log_ns: int, publish_ns: int) -> None: ...

    @abstractmethod
    def _finish(self) -> None: ...

    def close(self) -> None:
        """Finish the log and move it into place."""
        if not self._closed:
            self._closed = True
            self._finish()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self._closed = True
            self._abort()

    def _abort(self) -> None:  # noqa: B027
        """Drop the temporary output after an error."""


def ros1_typestore() -> Typestore:
    """ROS 1 Noetic types plus tf2_msgs/TFMessage, which rosbags' Noetic store lacks."""
    from rosbags.typesys import get_types_from_msg

    store = get_typestore(Stores.ROS1_NOETIC)
    if "tf2_msgs/msg/TFMessage" not in store.fielddefs:
        store.register(
            get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
            )
        )
    return store


class McapLogWriter(LogWriter):
    """A single ``.mcap`` file in the ROS 2 profile (ros2msg schemas, CDR payloads)."""

    format = LogFormat.MCAP

    def __init__(
        self, path: Path, *, chunk_size: int = 256 * 1024, compression: str = "zstd"
    ) -> None:
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter

        super().__init__(path, get_typestore(Stores.ROS2_HUMBLE))
        self._temporary = temporary_sibling(path, directory=False)
        self._stream = self._temporary.open("wb")
        self._writer = McapWriter(
            self._stream, chunk_size=chunk_size, compression=CompressionType[compression.upper()]
        )
        self._writer.start(profile="ros2", library="actfovea-replay")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}

    def _add_topic(self, topic: str, type_name: str) -> None:
        if type_name not in self._schemas:
            text, _ = self._store.generate_msgdef(type_name, ros_version=2)
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=text.encode()
            )
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name]
        )
        self._sequence[topic] = 0

    def _write(self, topic: str, ros_message: Any, log_ns: int, publish_ns: int) -> None:
        data = self._store.serialize_cdr(ros_message, self._types[topic])
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=log_ns,
            publish_time=publish_ns,
            data=bytes(data),
            sequence=self._sequence[topic],
        )
        self._sequence[topic] += 1

    def set_metadata(self, name: str, values: Mapping[str, str]) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in values.items()})

    def _finish(self) -> None:
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._stream.close()
        replace_into(self._temporary, self.path)

    def _abort(self) -> None:
        self._stream.close()
        self._temporary.unlink(missing_ok=True)


class Rosbag2LogWriter(LogWriter):
    """A rosbag2 directory (version 9) with sqlite3 or mcap storage."""

    writes_directory = True

    def __init__(self, path: Path, *, storage: str = "sqlite3") -> None:
        super().__init__(path, get_typestore(Stores.ROS2_HUMBLE))
        self.format = LogFormat.ROS2_SQLITE3 if storage == "sqlite3" else LogFormat.ROS2_MCAP
        self._staging = temporary_sibling(path, directory=True)
        self._temporary = self._staging / path.name
        plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
        self._writer = Ros2Writer(self._temporary, version=9, storage_plugin=plugin)
        self._writer.open()
        self._connections: dict[str, Any] = {}

    def _add_topic(self, topic: str, type_name: str) -> None:
        self._connections[topic] = self._writer.add_connection(
            topic, type_name, typestore=self._store
        )

    def _write(self, topic: str, ros_message: Any, log_ns: int, publish_ns: int) -> None:
        del publish_ns  # rosbags' writer stores one time stamp per message
        data = self._store.serialize_cdr(ros_message, self._types[topic])
        self._writer.write(self._connections[topic], log_ns, data)

    def set_metadata(self, name: str, values: Mapping[str, str]) -> None:
        self._writer.set_custom_data(name, json.dumps(dict(values), sort_keys=True))

    def _finish(self) -> None:
        self._writer.close()
        replace_into(self._temporary, self.path)
        shutil.rmtree(self._staging, ignore_errors=True)

    def _abort(self) -> None:
        shutil.rmtree(self._staging, ignore_errors=True)


class Ros1LogWriter(LogWriter):
    """A ROS 1 ``.bag`` (v2.0). ROS 1 bags keep no metadata records: see :meth:`set_metadata`."""

    format = LogFormat.ROS1

    def __init__(self, path: Path) -> None:
        super().__init__(path, ros1_typestore())
        self._temporary = temporary_sibling(path, directory=False)
        self._temporary.unlink()  # rosbags refuses to overwrite
        self._writer = Ros1Writer(self._temporary)
        self._writer.open()
        self._connections: dict[str, Any] = {}
        self._sidecars: dict[str, dict[str, str]] = {}

    def _add_topic(self, topic: str, type_name: str) -> None:
        self._connections[topic] = self._writer.add_connection(
            topic, type_name, typestore=self._store
        )

    def _write(self, topic: str, ros_message: Any, log_ns: int, publish_ns: int) -> None:
        del publish_ns  # ROS 1 bags record one time per message
        data = self._store.serialize_ros1(ros_message, self._types[topic])
        self._writer.write(self._connections[topic], log_ns, data)

    def set_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """Kept beside the bag: ``<stem>.policy.yaml`` for actfovea.policy, every other record
        in ``<stem>.metadata.yaml`` (read back by the ROS 1 reader)."""
        self._sidecars[name] = dict(values)

    def _finish(self) -> None:
        self._writer.close()
        replace_into(self._temporary, self.path)
        from actfovea_replay.ingest.sidecars import write_sidecars

        write_sidecars(self.path, self._sidecars)

    def _abort(self) -> None:
        self._temporary.unlink(missing_ok=True)


def open_writer(path: Path, log_format: LogFormat) -> LogWriter:
    """A writer for ``log_format`` at ``path`` (a file, or a directory for rosbag2)."""
    if log_format is LogFormat.MCAP:
        return McapLogWriter(path)
    if log_format is LogFormat.ROS2_SQLITE3:
        return Rosbag2LogWriter(path, storage="sqlite3")
    if log_format is LogFormat.ROS2_MCAP:
        return Rosbag2LogWriter(path, storage="mcap")
    return Ros1LogWriter(path)
