"""Copying a log into a ROS 2 MCAP with some camera frames replaced.

Shared by ``actfovea inject`` (:mod:`actfovea_replay.commands.inject`) and the benchmark's
nuisances (:mod:`actfovea_replay.disturb.nuisance`): the input's channels with their schemas,
the output MCAP, the executed actions' log times (the step clock), image conversion of a ROS 2
message, and the checks and copies around a rewritten log (metadata, topic map, sidecars).
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.typesys.store import Typestore

from actfovea_replay.atomic import (
    check_output_file,
    replace_into,
    temporary_sibling,
    write_text_atomically,
)
from actfovea_replay.disturb.spec import (
    DisturbanceConfig,
    DriftConfig,
    OfflineDisturbanceError,
    parse_disturbance,
)
from actfovea_replay.disturb.truth import (
    GROUND_TRUTH_RECORD,
    truth_sidecar_path,
)
from actfovea_replay.errors import UnsupportedMessageError, UsageError
from actfovea_replay.ingest.convert import (
    CONVERTERS,
    ClockSource,
    convert_action,
    convert_compressed_image,
    convert_raw_image,
    normalize_type_name,
)
from actfovea_replay.ingest.load import EpisodeSource, LoadOptions
from actfovea_replay.ingest.readers import LogFormat, MessageEncoding
from actfovea_replay.ingest.readers.base import ChannelInfo
from actfovea_replay.ingest.sidecars import POLICY_METADATA_NAME, find_sidecar, sidecar_candidates
from actfovea_replay.ingest.writers import ros1_typestore
from actfovea_replay.model.messages import ImageMessage
from actfovea_replay.model.roles import Role

NS_PER_S = 1_000_000_000


OUTPUT_SUFFIX = ".mcap"


#: MCAP chunking of the output (same as the project's MCAP writer).
OUTPUT_CHUNK_SIZE = 256 * 1024


OUTPUT_COMPRESSION = "zstd"


DRIFT_OFFLINE_MESSAGE = (
    "drift cannot be injected into a recorded log: it changes the executed actions and the joint "
    "states that follow from them, so it must be recorded closed-loop with "
    "`actfovea simulate --disturb drift`"
)


IMAGE_TYPES = frozenset(CONVERTERS[Role.CAMERA_IMAGE])


RAW_IMAGE_TYPES = frozenset({"sensor_msgs/msg/Image", "foxglove.RawImage"})


@dataclass(frozen=True, slots=True)
class _Schema:
    name: str
    encoding: str
    data: bytes
    message_encoding: str
    metadata: Mapping[str, str]


class Channel:
    """How one input topic's payloads become output payloads (and, for images, objects)."""

    def __init__(
        self,
        info: ChannelInfo,
        schema: _Schema,
        *,
        ros2: Typestore,
        ros1: Typestore | None,
        migrate_cache: dict[str, object],
    ) -> None:
        self.info = info
        self.schema = schema
        self.type_name = normalize_type_name(info.type_name)
        self._ros2 = ros2
        self._ros1 = ros1
        self._cache = migrate_cache

    @property
    def decodable(self) -> bool:
        """True when payloads can be turned into ROS 2 objects (CDR or ROS 1 channels)."""
        if self.info.encoding is MessageEncoding.ROS1:
            return self._ros1 is not None and self.type_name in self._ros1.fielddefs
        return self.info.encoding is MessageEncoding.CDR and self.type_name in self._ros2.fielddefs

    def decode(self, data: bytes) -> Any:
        """The payload as a ROS 2 Humble rosbags object."""
        if self.info.encoding is MessageEncoding.ROS1:
            from rosbags.convert.converter import migrate_message

            assert self._ros1 is not None
            old = self._ros1.deserialize_ros1(data, self.type_name)
            return migrate_message(
                self._ros1, self._ros2, self.type_name, self.type_name, self._cache, old
            )
        return self._ros2.deserialize_cdr(data, self.type_name)

    def encode(self, message: Any) -> bytes:
        """A ROS 2 object as a CDR payload."""
        return bytes(self._ros2.serialize_cdr(message, self.type_name))

    def output(self, data: bytes) -> bytes:
        """The unchanged payload as written to the output."""
        if self.info.encoding is MessageEncoding.ROS1:
            return self.encode(self.decode(data))
        return data


def _input_schemas(path: Path) -> dict[str, _Schema]:
    """Per topic, the schema and channel of an MCAP input (file or rosbag2-mcap directory)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    result: dict[str, _Schema] = {}
    for file in files:
        try:
            with file.open("rb") as stream:
                if stream.read(5) != b"\x89MCAP":
                    continue
                stream.seek(0)
                summary = make_reader(stream).get_summary()
        except (McapError, struct.error, EOFError, ValueError, OSError):
            continue
        if summary is None:
            continue
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            result.setdefault(
                channel.topic,
                _Schema(
                    name=schema.name if schema is not None else "",
                    encoding=schema.encoding if schema is not None else "",
                    data=bytes(schema.data) if schema is not None else b"",
                    message_encoding=channel.message_encoding,
                    metadata=dict(channel.metadata),
                ),
            )
    return result


def _schema_for(info: ChannelInfo, known: Mapping[str, _Schema], ros2: Typestore) -> _Schema:
    if info.encoding is not MessageEncoding.ROS1 and info.topic in known:
        return known[info.topic]
    type_name = normalize_type_name(info.type_name)
    if type_name not in ros2.fielddefs or info.encoding not in (
        MessageEncoding.CDR,
        MessageEncoding.ROS1,
    ):
        msg = (
            f"cannot copy a {info.encoding.value} channel of type {info.type_name!r} without its "
            "schema (only ROS 2 Humble types can be re-described)"
        )
        raise UnsupportedMessageError(msg, topic=info.topic)
    text, _ = ros2.generate_msgdef(type_name, ros_version=2)
    return _Schema(
        name=type_name, encoding="ros2msg", data=text.encode(), message_encoding="cdr", metadata={}
    )


class McapOutput:
    """A raw MCAP writer: schemas and payloads as given; atomic rename on :meth:`close`."""

    def __init__(self, path: Path) -> None:
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter

        self.path = path
        self._temporary = temporary_sibling(path, directory=False)
        self._stream = self._temporary.open("wb")
        self._writer = McapWriter(
            self._stream,
            chunk_size=OUTPUT_CHUNK_SIZE,
            compression=CompressionType[OUTPUT_COMPRESSION.upper()],
        )
        self._writer.start(profile="ros2", library="actfovea-replay inject")
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}

    def add_channel(self, topic: str, schema: _Schema) -> None:
        key = (schema.name, schema.encoding, schema.data)
        if key not in self._schemas:
            self._schemas[key] = (
                self._writer.register_schema(
                    name=schema.name, encoding=schema.encoding, data=schema.data
                )
                if schema.name
                else 0
            )
        self._channels[topic] = self._writer.register_channel(
            topic=topic,
            message_encoding=schema.message_encoding,
            schema_id=self._schemas[key],
            metadata=dict(schema.metadata),
        )
        self._sequence[topic] = 0

    def write(self, topic: str, data: bytes, *, log_ns: int, publish_ns: int) -> None:
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=log_ns,
            publish_time=publish_ns,
            data=data,
            sequence=self._sequence[topic],
        )
        self._sequence[topic] += 1

    def set_metadata(self, name: str, values: Mapping[str, str]) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in values.items()})

    def close(self) -> None:
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._stream.close()
        replace_into(self._temporary, self.path)

    def abort(self) -> None:
        self._stream.close()
        self._temporary.unlink(missing_ok=True)


def action_times(source: EpisodeSource) -> list[int]:
    """Log times of the executed actions that the episode counts as steps, in order."""
    topic = source.roles.topic_of(Role.ACTION)
    assert topic is not None  # EpisodeSource refuses logs without one
    decoder = source.reader.decoder(topic)
    times: list[int] = []
    for raw in source.reader.messages([topic]):
        try:
            convert_action(decoder(raw.data), ClockSource(raw.log_ns, raw.publish_ns))
        except Exception:  # an undecodable or unusable action is no step, as in the episode
            continue
        times.append(raw.log_ns)
    return times


def set_stamp(store: Typestore, message: Any, stamp_ns: int | None) -> Any:
    if stamp_ns is None:
        return message
    time_type = store.types["builtin_interfaces/msg/Time"]
    header = dataclasses.replace(
        message.header, stamp=time_type(sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S)
    )
    return dataclasses.replace(message, header=header)


def to_image(channel: Channel, message: Any, log_ns: int) -> ImageMessage:
    clock = ClockSource(log_ns=log_ns, publish_ns=None)
    if channel.type_name in RAW_IMAGE_TYPES:
        return convert_raw_image(message, clock)
    return convert_compressed_image(message, clock)


def check_request(
    input_path: Path,
    output_path: Path,
    spec: str | DisturbanceConfig | None,
    options: LoadOptions | None = None,
) -> DisturbanceConfig | None:
    config = parse_disturbance(spec) if isinstance(spec, str) else spec
    if isinstance(config, DriftConfig):
        raise OfflineDisturbanceError(DRIFT_OFFLINE_MESSAGE)
    if output_path.suffix != OUTPUT_SUFFIX:
        msg = f"the output must be an MCAP file ending in {OUTPUT_SUFFIX}, got {output_path.name}"
        raise UsageError(msg)
    check_output_file(input_path, output_path, inputs=(options or LoadOptions()).input_files())
    # run.bag -> run.mcap would share run.truth.json / run.topics.yaml with the input: refuse.
    input_sidecars = {truth_sidecar_path(input_path).resolve()}
    input_sidecars.update(p.resolve() for p in sidecar_candidates(input_path, "topics"))
    output_sidecars = {truth_sidecar_path(output_path).resolve()}
    output_sidecars.update(p.resolve() for p in sidecar_candidates(output_path, "topics"))
    if input_sidecars & output_sidecars:
        msg = (
            f"the output would overwrite the input's sidecar files (same stem as "
            f"{input_path.name}); choose another output name"
        )
        raise UsageError(msg, file=output_path.name)
    return config


def open_channels(source: EpisodeSource, input_path: Path, ros2: Any) -> dict[str, Channel]:
    """Every input channel, ready to copy into a ROS 2 MCAP (ROS 1 messages are migrated)."""
    ros1 = ros1_typestore() if source.reader.format is LogFormat.ROS1 else None
    known = _input_schemas(input_path)
    cache: dict[str, object] = {}
    return {
        topic: Channel(
            info, _schema_for(info, known, ros2), ros2=ros2, ros1=ros1, migrate_cache=cache
        )
        for topic, info in source.channels.items()
    }


def copy_metadata(source: EpisodeSource, output: McapOutput) -> None:
    records = source.reader.metadata()
    for name, values in sorted(records.items()):
        if name != GROUND_TRUTH_RECORD:
            output.set_metadata(name, values)
    if POLICY_METADATA_NAME not in records and source.policy.source != "none":
        output.set_metadata(POLICY_METADATA_NAME, source.policy.to_record())


def copy_topic_map(input_path: Path, output_path: Path, options: LoadOptions) -> None:
    if options.topics_file is not None:
        return
    sidecar = find_sidecar(input_path, "topics")
    if sidecar is not None:
        target = sidecar_candidates(output_path, "topics")[0]
        write_text_atomically(target, sidecar.read_text(encoding="utf-8"))
