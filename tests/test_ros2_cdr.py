"""The rosbags CDR decoder of ingest.readers.ros2_cdr: the same converted messages as mcap_ros2,
on every message of a sample log and on damaged copies of them (where it falls back)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from actfovea_replay.ingest.convert import ClockSource, converter_for
from actfovea_replay.ingest.load import EpisodeSource
from actfovea_replay.ingest.readers.mcap_reader import McapFileReader
from actfovea_replay.ingest.readers.ros2_cdr import (
    FAST_TYPES,
    FastRos2DecoderFactory,
    with_fallback,
)

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs" / "scripted_reach.mcap"
CLOCK = ClockSource(log_ns=1, publish_ns=2)


def _converted(converter: Any, decode: Any, data: bytes) -> Any:
    """The converted message, or the exception's type and text (what the reader reports)."""
    try:
        return converter(decode(data), CLOCK)
    except Exception as err:  # compared, not handled
        return (type(err).__name__, str(err))


def _same(a: Any, b: Any) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if not dataclasses.is_dataclass(a):
        return bool(a == b)
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray):
            if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
                return False
        elif not _same(x, y):
            return False
    return True


def _channels() -> list[tuple[Any, Any, Any, list[bytes]]]:
    """(converter, fast decoder, mcap_ros2 decoder, messages) per fast-decoded topic."""
    found = []
    with EpisodeSource(SAMPLE) as source:
        reader = source.reader
        assert isinstance(reader, McapFileReader)
        for topic, (key, _, _) in sorted(source._converters.items()):
            channel = reader._by_topic[topic]
            schema = reader._scan.schemas[channel.schema_id]
            if schema.name not in FAST_TYPES:
                continue
            slow = Ros2DecoderFactory().decoder_for(channel.message_encoding, schema)
            fast = FastRos2DecoderFactory(Ros2DecoderFactory()).decoder_for(
                channel.message_encoding, schema
            )
            assert slow is not None and fast is not None
            messages = [raw.data for raw in reader.messages([topic])]
            found.append((converter_for(key.role, schema.name), fast, slow, messages))
    return found


CHANNELS = _channels()


def test_sample_log_has_fast_channels() -> None:
    assert len(CHANNELS) >= 4


@pytest.mark.parametrize("index", range(len(CHANNELS)))
def test_every_message_converts_the_same(index: int) -> None:
    converter, fast, slow, messages = CHANNELS[index]
    for data in messages:
        assert _same(_converted(converter, fast, data), _converted(converter, slow, data))


@settings(max_examples=200, deadline=None)
@given(
    channel=st.integers(min_value=0, max_value=max(0, len(CHANNELS) - 1)),
    message=st.integers(min_value=0),
    cut=st.integers(min_value=0),
    flips=st.lists(st.tuples(st.integers(min_value=0), st.integers(0, 255)), max_size=3),
    tail=st.binary(max_size=9),
)
def test_damaged_messages_convert_the_same(
    channel: int, message: int, cut: int, flips: list[tuple[int, int]], tail: bytes
) -> None:
    """A truncated, altered or padded message: rosbags refuses it and mcap_ros2 decides (the
    same message or the same error), or both read the same fields."""
    converter, fast, slow, messages = CHANNELS[channel]
    data = bytearray(messages[message % len(messages)])
    data = data[: max(4, len(data) - cut % len(data))]
    for position, value in flips:
        data[position % len(data)] = value
    damaged = bytes(data) + tail
    assert _same(_converted(converter, fast, damaged), _converted(converter, slow, damaged))


def test_fallback_decides_what_fast_refuses() -> None:
    def refuse(data: bytes) -> Any:
        raise ValueError(data)

    assert with_fallback(refuse, len)(b"abc") == 3
    assert with_fallback(len, refuse)(b"ab") == 2


def test_a_schema_s_deserializer_is_built_once_per_process() -> None:
    # Building a typestore and generating its deserializer costs more than decoding a whole
    # log; every log of one recorder carries the same schemas.
    from actfovea_replay.ingest.readers.ros2_cdr import rosbags_decoder

    text = "float64 x\nfloat64 y\n"
    first = rosbags_decoder("test_msgs/msg/Point2", text)
    assert first is not None
    assert rosbags_decoder("test_msgs/msg/Point2", text) is first
