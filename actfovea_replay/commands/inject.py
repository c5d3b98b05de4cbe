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
from bisect import bisect_left
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from actfovea_replay.disturb.online import FramePlan, ObservationDisturber, ground_truth_for
from actfovea_replay.disturb.patterns import OverlayPainter
from actfovea_replay.disturb.payload import encode_rgb, estimate_jpeg_quality, vary_payload
from actfovea_replay.disturb.rewrite import (
    DRIFT_OFFLINE_MESSAGE,
    IMAGE_TYPES,
    OUTPUT_SUFFIX,
    RAW_IMAGE_TYPES,
    Channel,
    McapOutput,
    action_times,
    check_request,
    copy_metadata,
    copy_topic_map,
    open_channels,
    set_stamp,
    to_image,
)
from actfovea_replay.disturb.spec import (
    DelayConfig,
    DisturbanceConfig,
    FreezeConfig,
    OverlayConfig,
)
from actfovea_replay.disturb.truth import (
    GROUND_TRUTH_RECORD,
    GroundTruth,
    write_truth_sidecar,
)
from actfovea_replay.errors import InputError, UnsupportedMessageError
from actfovea_replay.ingest.convert import (
    DropMessage,
    UnsupportedType,
    header_fields,
)
from actfovea_replay.ingest.load import EpisodeSource, LoadOptions
from actfovea_replay.ingest.readers import LogReader, MessageEncoding
from actfovea_replay.ingest.topics import view_name
from actfovea_replay.model.messages import ImageEncoding, ImageMessage


@dataclass(slots=True)
class _Frame:
    """A frame kept as a possible source of later frames (delay history, freeze trigger)."""

    data: bytes  # the output payload
    message: Any  # the ROS 2 object
    header_ns: int | None


class _ImageStream:
    """One image topic being disturbed."""

    def __init__(self, channel: Channel, config: DisturbanceConfig | None, depth: int) -> None:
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
            image = to_image(channel, current.message, log_ns)
            rgb = image.rgb()
        except (DropMessage, UnsupportedType, ValueError):
            return None
        quality = (
            estimate_jpeg_quality(image.data) if image.encoding is ImageEncoding.JPEG else None
        )
        data = encode_rgb(stream.painter.apply(rgb), image.encoding, jpeg_quality=quality)
        fields: dict[str, Any] = {"data": np.frombuffer(data, dtype=np.uint8).copy()}
        if channel.type_name in RAW_IMAGE_TYPES:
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
            trigger_image: ImageMessage | None = to_image(channel, message, log_ns)
        except (DropMessage, UnsupportedType, ValueError):
            trigger_image = None
        if trigger_image is not None:
            varied = vary_payload(trigger_image.data, trigger_image.encoding, plan.repeat)
            message = dataclasses.replace(message, data=np.frombuffer(varied, np.uint8).copy())
    if plan.header_ns == source.header_ns and message is source.message:
        return source.data
    return channel.encode(set_stamp(store, message, plan.header_ns))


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
    config = check_request(input_path, output_path, spec, options)
    observer = ObservationDisturber(config)
    ros2 = get_typestore(Stores.ROS2_HUMBLE)
    with EpisodeSource(input_path, options) as source:
        reader = source.reader
        channels = open_channels(source, input_path, ros2)
        streams = _image_streams(channels, config)
        steps = action_times(source)
        output = McapOutput(output_path)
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
            copy_metadata(source, output)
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
        copy_topic_map(input_path, output_path, source.options)
    write_truth_sidecar(output_path, truth)
    return truth


def _image_streams(
    channels: Mapping[str, Channel], config: DisturbanceConfig | None
) -> dict[str, _ImageStream]:
    """The image topics to disturb; refuses image topics it cannot rewrite."""
    depth = config.frames + 1 if isinstance(config, DelayConfig) else 1
    streams: dict[str, _ImageStream] = {}
    for topic, channel in channels.items():
        if channel.type_name not in IMAGE_TYPES and channel.info.type_name not in IMAGE_TYPES:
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

    channels: Mapping[str, Channel]
    streams: Mapping[str, _ImageStream]
    observer: ObservationDisturber
    steps: list[int]  # log times of the executed actions
    output: McapOutput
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


__all__ = ["DRIFT_OFFLINE_MESSAGE", "OUTPUT_SUFFIX", "inject_log"]
