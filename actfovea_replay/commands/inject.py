"""``actfovea inject``: a frame-level disturbance applied to a recorded log, offline.

:func:`inject_log` reads any log the project reads (MCAP, rosbag2, ROS 1), applies overlay, delay
or freeze to the camera image topics with the same core the sim loop uses
(:class:`~actfovea_replay.disturb.ObservationDisturber`), and writes a ROS 2 MCAP in which every
other message is unchanged, plus the ground truth (metadata record ``actfovea.ground_truth`` and
the sidecar ``<out>.truth.json``).

Frames and steps: step t is the t-th executed action (docs/log-format.md). A camera frame belongs
to the step of the first action logged at or after it, so a disturbance with onset step s changes
the frames logged from just after action s-1 on. Every image topic of the log is disturbed (also a
view's ignored duplicate), each as its own stream whose frames are counted from 0.

What is kept, per input:

* CDR channels (ROS 2 MCAP, rosbag2): payloads are copied byte for byte, with the input's schema
  when the file has an MCAP summary (else the ROS 2 Humble definition of the type); JSON and
  protobuf MCAP channels are copied the same way (they cannot be disturbed).
* ROS 1 bags: each message is migrated field by field to its ROS 2 Humble type (rosbags' migration,
  which drops ``Header.seq`` and maps ``K`` -> ``k`` etc.) and serialized as CDR; values are kept.
  ROS 1 has no publish time, so the output's publish time equals the log time.
* Metadata records are copied; a policy record found only as a sidecar or ``--policy-config`` is
  embedded as ``actfovea.policy``; a ``<stem>.topics.yaml`` beside the input is copied beside the
  output.

Changed frames: a delayed frame is the source frame's payload verbatim (with the stamp the config
asks for); a frozen repeat is the trigger frame's payload, varied by
:func:`~actfovea_replay.disturb.vary_payload` when ``reencode=true``; an overlaid frame is encoded
in its input format (JPEG quality :data:`~actfovea_replay.disturb.JPEG_QUALITY`). Unchanged frames
keep their exact bytes. The input is only read. Nothing is printed except a tqdm progress bar on
an interactive terminal.
"""

from __future__ import annotations

import dataclasses
import struct
from bisect import bisect_left
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from actfovea_replay.atomic import (
    check_output_file,
    replace_into,
    temporary_sibling,
    write_text_atomically,
)
from actfovea_replay.disturb.online import FramePlan, ObservationDisturber, ground_truth_for
from actfovea_replay.disturb.patterns import OverlayPainter
from actfovea_replay.disturb.payload import encode_rgb, estimate_jpeg_quality, vary_payload
from actfovea_replay.disturb.spec import (
    DelayConfig,
    DisturbanceConfig,
    DriftConfig,
    FreezeConfig,
    OfflineDisturbanceError,
    OverlayConfig,
    parse_disturbance,
)
from actfovea_replay.disturb.truth import (
    GROUND_TRUTH_RECORD,
    GroundTruth,
    truth_sidecar_path,
    write_truth_sidecar,
)
from actfovea_replay.errors import InputError, UnsupportedMessageError, UsageError
from actfovea_replay.ingest.convert import (
    CONVERTERS,
    ClockSource,
    DropMessage,
    UnsupportedType,
    convert_action,
    convert_compressed_image,
    convert_raw_image,
    header_fields,
    normalize_type_name,
)
from actfovea_replay.ingest.load import EpisodeSource, LoadOptions
from actfovea_replay.ingest.readers import LogFormat, LogReader, MessageEncoding
from actfovea_replay.ingest.readers.base import ChannelInfo
from actfovea_replay.ingest.sidecars import POLICY_METADATA_NAME, find_sidecar, sidecar_candidates
from actfovea_replay.ingest.topics import view_name
from actfovea_replay.ingest.writers import ros1_typestore
from actfovea_replay.model.messages import ImageEncoding, ImageMessage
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

_IMAGE_TYPES = frozenset(CONVERTERS[Role.CAMERA_IMAGE])
_RAW_IMAGE_TYPES = frozenset({"sensor_msgs/msg/Image", "foxglove.RawImage"})


@dataclass(frozen=True, slots=True)
class _Schema:
    name: str
    encoding: str
    data: bytes
    message_encoding: str
    metadata: Mapping[str, str]


class _Channel:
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


class _McapOutput:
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


def _action_times(source: EpisodeSource) -> list[int]:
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


def _set_stamp(store: Typestore, message: Any, stamp_ns: int | None) -> Any:
    if stamp_ns is None:
        return message
    time_type = store.types["builtin_interfaces/msg/Time"]
    header = dataclasses.replace(
        message.header, stamp=time_type(sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S)
    )
    return dataclasses.replace(message, header=header)


def _to_image(channel: _Channel, message: Any, log_ns: int) -> ImageMessage:
    clock = ClockSource(log_ns=log_ns, publish_ns=None)
    if channel.type_name in _RAW_IMAGE_TYPES:
        return convert_raw_image(message, clock)
    return convert_compressed_image(message, clock)


@dataclass(slots=True)
class _Frame:
    """A frame kept as a possible source of later frames (delay history, freeze trigger)."""

    data: bytes  # the output payload
    message: Any  # the ROS 2 object
    header_ns: int | None


class _ImageStream:
    """One image topic being disturbed."""

    def __init__(self, channel: _Channel, config: DisturbanceConfig | None, depth: int) -> None:
        self.channel = channel
        self.config = config
        self.kept: deque[tuple[int, _Frame]] = deque(maxlen=depth)
        self.trigger: tuple[int, _Frame] | None = None
        self.painter = OverlayPainter(config) if isinstance(config, OverlayConfig) else None

    def source(self, index: int) -> _Frame | None:
        """The kept frame ``index`` (None if it could not be read)."""
        if self.trigger is not None and self.trigger[0] == index:
            return self.trigger[1]
        return next((frame for i, frame in self.kept if i == index), None)


def _disturbed_payload(
    stream: _ImageStream, plan: FramePlan, current: _Frame, store: Typestore, log_ns: int
) -> bytes | None:
    """The output payload of a changed frame, or None when it cannot be changed (kept as is)."""
    channel = stream.channel
    if plan.overlay:
        assert stream.painter is not None
        try:
            image = _to_image(channel, current.message, log_ns)
            rgb = image.rgb()
        except (DropMessage, UnsupportedType, ValueError):
            return None
        quality = (
            estimate_jpeg_quality(image.data) if image.encoding is ImageEncoding.JPEG else None
        )
        data = encode_rgb(stream.painter.apply(rgb), image.encoding, jpeg_quality=quality)
        fields: dict[str, Any] = {"data": np.frombuffer(data, dtype=np.uint8).copy()}
        if channel.type_name in _RAW_IMAGE_TYPES:
            fields["step"] = int(rgb.shape[1]) * image.encoding.channels
        return channel.encode(dataclasses.replace(current.message, **fields))
    source = stream.source(plan.source_index)
    if source is None:
        return None
    if plan.header_ns == source.header_ns and plan.repeat == 0:
        return source.data  # delay with honest stamps: the old frame verbatim
    message = source.message
    if plan.repeat and isinstance(stream.config, FreezeConfig) and stream.config.reencode:
        try:
            trigger_image: ImageMessage | None = _to_image(channel, message, log_ns)
        except (DropMessage, UnsupportedType, ValueError):
            trigger_image = None
        if trigger_image is not None:
            varied = vary_payload(trigger_image.data, trigger_image.encoding, plan.repeat)
            message = dataclasses.replace(message, data=np.frombuffer(varied, np.uint8).copy())
    if plan.header_ns == source.header_ns and message is source.message:
        return source.data
    return channel.encode(_set_stamp(store, message, plan.header_ns))


def _check_request(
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


def open_channels(source: EpisodeSource, input_path: Path, ros2: Any) -> dict[str, _Channel]:
    """Every input channel, ready to copy into a ROS 2 MCAP (ROS 1 messages are migrated)."""
    ros1 = ros1_typestore() if source.reader.format is LogFormat.ROS1 else None
    known = _input_schemas(input_path)
    cache: dict[str, object] = {}
    return {
        topic: _Channel(
            info, _schema_for(info, known, ros2), ros2=ros2, ros1=ros1, migrate_cache=cache
        )
        for topic, info in source.channels.items()
    }


def inject_log(
    input_path: Path,
    output_path: Path,
    spec: str | DisturbanceConfig | None,
    *,
    options: LoadOptions | None = None,
) -> GroundTruth:
    """Write ``output_path`` (ROS 2 MCAP): ``input_path`` with ``spec`` applied to its frames.

    ``spec`` is a ``--disturb`` text, a parsed config, or ``None``/``"none"`` for a faithful copy.
    Also writes the sidecar ``<out stem>.truth.json``; returns the ground truth. Raises
    :class:`OfflineDisturbanceError` (exit 2) for drift, :class:`UsageError` for a bad output
    path, the readers' errors for unusable input.
    """
    config = _check_request(input_path, output_path, spec, options)
    observer = ObservationDisturber(config)
    ros2 = get_typestore(Stores.ROS2_HUMBLE)
    with EpisodeSource(input_path, options) as source:
        reader = source.reader
        channels = open_channels(source, input_path, ros2)
        streams = _image_streams(channels, config)
        steps = _action_times(source)
        output = _McapOutput(output_path)
        try:
            for topic, channel in channels.items():
                output.add_channel(topic, channel.schema)
            injection = _Injection(
                channels=channels,
                streams=streams,
                observer=observer,
                steps=steps,
                output=output,
                store=ros2,
            )
            injection.copy_messages(reader)
            _copy_metadata(source, output)
            truth = ground_truth_for(
                config,
                frames=observer.ground_truth().frames,
                frame_log_ns=observer.ground_truth().frame_log_ns,
                views={topic: view_name(topic) for topic in streams},
            )
            output.set_metadata(GROUND_TRUTH_RECORD, truth.to_record())
        except BaseException:
            output.abort()
            raise
        output.close()
        _copy_topic_map(input_path, output_path, source.options)
    write_truth_sidecar(output_path, truth)
    return truth


def _image_streams(
    channels: Mapping[str, _Channel], config: DisturbanceConfig | None
) -> dict[str, _ImageStream]:
    """The image topics to disturb; refuses image topics it cannot rewrite."""
    depth = config.frames + 1 if isinstance(config, DelayConfig) else 1
    streams: dict[str, _ImageStream] = {}
    for topic, channel in channels.items():
        if channel.type_name not in _IMAGE_TYPES and channel.info.type_name not in _IMAGE_TYPES:
            continue
        if config is None:
            continue
        if not channel.decodable:
            msg = (
                f"cannot rewrite {channel.info.encoding.value} image messages of type "
                f"{channel.info.type_name!r} (only ROS 1 and ROS 2 CDR images)"
            )
            raise UnsupportedMessageError(msg, topic=topic)
        streams[topic] = _ImageStream(channel, config, depth)
    return streams


@dataclass(slots=True, kw_only=True)
class _Injection:
    """The state of one injection pass."""

    channels: Mapping[str, _Channel]
    streams: Mapping[str, _ImageStream]
    observer: ObservationDisturber
    steps: list[int]  # log times of the executed actions
    output: _McapOutput
    store: Typestore

    def copy_messages(self, reader: LogReader) -> None:
        """Every message of the input, in log-time order, to the output."""
        from tqdm import tqdm

        total = sum(channel.info.message_count for channel in self.channels.values())
        messages = tqdm(
            reader.messages(list(self.channels)),
            total=total,
            disable=None,
            unit="msg",
            desc="inject",
            leave=False,
        )
        for raw in messages:
            stream = self.streams.get(raw.topic)
            if stream is None:
                data = self.channels[raw.topic].output(raw.data)
            else:
                data = self.image_message(stream, raw.data, raw.log_ns)
            publish_ns = raw.log_ns if raw.publish_ns is None else raw.publish_ns
            self.output.write(raw.topic, data, log_ns=raw.log_ns, publish_ns=publish_ns)

    def image_message(self, stream: _ImageStream, data: bytes, log_ns: int) -> bytes:
        """The output payload of one frame of a disturbed stream."""
        channel = stream.channel
        step = bisect_left(self.steps, log_ns)  # the first action logged at or after the frame
        try:
            message = channel.decode(data)
        except Exception as err:  # a damaged CDR frame is copied as is, and counted as a frame
            if channel.info.encoding is MessageEncoding.ROS1:
                msg = f"cannot convert a ROS 1 image message: {err}"
                raise InputError(msg, topic=channel.info.topic, stamp_ns=log_ns) from err
            self.observer.plan(step, channel.info.topic, None)
            return data
        header_ns, _ = header_fields(message)
        current = _Frame(data=channel.output(data), message=message, header_ns=header_ns)
        plan = self.observer.plan(step, channel.info.topic, header_ns)
        stream.kept.append((plan.index, current))
        config = stream.config
        if isinstance(config, FreezeConfig) and stream.trigger is None and step >= config.onset:
            stream.trigger = (plan.index, current)
        if not plan.changed:
            return current.data
        payload = _disturbed_payload(stream, plan, current, self.store, log_ns)
        if payload is None:
            return current.data
        self.observer.commit(plan, log_ns=log_ns)
        return payload


def _copy_metadata(source: EpisodeSource, output: _McapOutput) -> None:
    records = source.reader.metadata()
    for name, values in sorted(records.items()):
        if name != GROUND_TRUTH_RECORD:
            output.set_metadata(name, values)
    if POLICY_METADATA_NAME not in records and source.policy.source != "none":
        output.set_metadata(POLICY_METADATA_NAME, source.policy.to_record())


def _copy_topic_map(input_path: Path, output_path: Path, options: LoadOptions) -> None:
    if options.topics_file is not None:
        return
    sidecar = find_sidecar(input_path, "topics")
    if sidecar is not None:
        target = sidecar_candidates(output_path, "topics")[0]
        write_text_atomically(target, sidecar.read_text(encoding="utf-8"))


__all__ = ["DRIFT_OFFLINE_MESSAGE", "OUTPUT_SUFFIX", "inject_log"]
