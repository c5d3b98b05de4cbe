"""The tiny interface every log reader implements, and the registry that picks one by file type."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from types import TracebackType
from typing import Self

from actfovea_replay.ingest.problems import Problem
from actfovea_replay.model.roles import RoleKey


class LogFormat(StrEnum):
    """The container formats we read and write."""

    MCAP = "mcap"  # a single .mcap file (ROS 2 profile or JSON/protobuf channels)
    ROS2_SQLITE3 = "ros2-bag-sqlite3"  # a rosbag2 directory with .db3 storage
    ROS2_MCAP = "ros2-bag-mcap"  # a rosbag2 directory with .mcap storage
    ROS1 = "ros1-bag"  # a ROS 1 .bag file


class DatasetFormat(StrEnum):
    """The dataset formats we read (one log per episode) and ``convert`` writes."""

    LEROBOT_V3 = "lerobot-v3.0"  # one episode of a LeRobot v3.0 dataset folder
    LEROBOT_V21 = "lerobot-v2.1"  # one episode of a LeRobot v2.1 dataset folder
    HDF5 = "robomimic-hdf5"  # one demo of a robomimic / LIBERO HDF5 file


class MessageEncoding(StrEnum):
    """Serialization of a channel's payloads."""

    CDR = "cdr"
    ROS1 = "ros1"
    JSON = "json"
    PROTOBUF = "protobuf"
    OTHER = "other"


@dataclass(frozen=True, slots=True, kw_only=True)
class ChannelInfo:
    """One topic of a log: its type name, payload encoding and message count."""

    topic: str
    type_name: str
    encoding: MessageEncoding
    message_count: int


@dataclass(frozen=True, slots=True)
class RawMessage:
    """One message as stored: recorder clocks and the undecoded payload."""

    topic: str
    log_ns: int
    publish_ns: int | None
    data: bytes


Decoder = Callable[[bytes], object]


class LogReader(ABC):
    """A log opened for reading. Streams messages in log-time order; never loads the whole log.

    Problems met while reading (a truncated file, a corrupt chunk) are appended to
    :attr:`problems` rather than raised, so a damaged log still yields what it can.
    """

    format: LogFormat | DatasetFormat
    has_publish_time: bool

    def __init__(self, path: Path) -> None:
        self.path = path
        self.display_name = path.name
        self.problems: list[Problem] = []
        # Damage found while taking the inventory (e.g. the file is cut before its channels).
        self.scan_problems: list[Problem] = []
        # Where sidecars are looked for: the log itself, or a dataset episode's dataset.
        self.sidecar_base: Path = path
        # Roles the reader knows (a dataset's features); None: assign roles from the topics.
        self.role_hints: dict[str, RoleKey] | None = None
        # What a reader assumed about its input (a dataset's roles), for `info`.
        self.assumptions: tuple[str, ...] = ()
        # Where the reader's robot_description came from, when not a logged topic.
        self.urdf_label: str | None = None
        # Where role_hints came from (a preset, a sidecar, detection), for `info`.
        self.roles_source: str | None = None
        # Where the reader's policy record came from, when not the log's own record.
        self.policy_label: str | None = None

    @abstractmethod
    def channels(self) -> dict[str, ChannelInfo]:
        """Every topic in the log, by name."""

    @abstractmethod
    def metadata(self) -> dict[str, dict[str, str]]:
        """Named string maps stored in the log (MCAP metadata records, rosbag2 custom data)."""

    @abstractmethod
    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        """Messages of ``topics`` in log-time order (ties keep file order)."""

    @abstractmethod
    def decoder(self, topic: str) -> Decoder:
        """A function decoding this topic's payloads into message objects.

        Raises :class:`UnsupportedEncoding` when no decoder knows the topic's encoding.
        """

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release file handles."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


class UnsupportedEncoding(ValueError):  # noqa: N818
    """Raised by :meth:`LogReader.decoder` for channels no decoder factory accepts."""


ReaderFactory = Callable[[Path], LogReader]
