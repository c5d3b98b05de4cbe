"""Faster ROS 2 CDR decoding of the message types the monitor reads from MCAP files.

``mcap_ros2`` decodes CDR field by field in Python (a ``struct`` call per float of a joint
state or an action chunk); rosbags generates one deserializer per type that reads a primitive
array with one ``numpy.frombuffer``. On the foreign corpus that is about 2.4 s of the 70 logs'
CPU for ``mcap_ros2``. The converters (:mod:`actfovea_replay.ingest.convert`) already take
rosbags objects (the bag readers produce them) and copy every array they keep as float64, so the
converted messages are the same numbers.

The fast decoder is used only where it cannot change what a log yields:

- for the types in :data:`FAST_TYPES` (what the converters read), on ``cdr`` channels with a
  ``ros2msg`` schema that rosbags parses; anything else goes to ``mcap_ros2`` as before;
- ``mcap_ros2``'s own decoder is built first, so a schema it refuses is refused as before;
- a message rosbags cannot decode (damaged, truncated, trailing bytes, another encapsulation)
  is decoded by ``mcap_ros2``, which yields what it yielded or raises what it raised.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, Final

from mcap.decoder import DecoderFactory
from mcap.records import Schema

FAST_TYPES: Final = frozenset(
    {
        "sensor_msgs/msg/CompressedImage",
        "sensor_msgs/msg/Image",
        "sensor_msgs/msg/JointState",
        "sensor_msgs/msg/CameraInfo",
        "geometry_msgs/msg/PoseStamped",
        "std_msgs/msg/Float32MultiArray",
        "std_msgs/msg/Float64MultiArray",
        "trajectory_msgs/msg/JointTrajectory",
    }
)
"""ROS 2 types decoded by rosbags: images, joint states, poses, calibration, actions and
chunks (the per-step messages; a log's single String and TFMessage stay with mcap_ros2)."""

Decode = Callable[[bytes], Any]


#: Distinct schemas whose deserializers a process keeps (a corpus of one recorder has a few).
DECODER_CACHE_SIZE: Final = 64


@functools.lru_cache(maxsize=DECODER_CACHE_SIZE)
def rosbags_decoder(schema_name: str, schema_text: str) -> Decode | None:
    """A rosbags CDR deserializer for ``schema_name`` defined by ``schema_text`` (the MCAP
    ``ros2msg`` schema: the type and its dependencies), or None when rosbags cannot parse it.

    Kept per (name, text) for the process: building a typestore and generating its
    deserializer costs about 0.2 s, more than decoding a whole log's messages, and every log of
    one recorder carries the same schemas."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    try:
        typestore = get_typestore(Stores.EMPTY)
        typestore.register(get_types_from_msg(schema_text, schema_name))
        typestore.get_msgdef(schema_name)
    except Exception:  # any schema rosbags cannot read goes to mcap_ros2
        return None
    deserialize = typestore.deserialize_cdr

    def decode(data: bytes) -> Any:
        return deserialize(data, schema_name)

    return decode


def with_fallback(fast: Decode, fallback: Decode) -> Decode:
    """``fast``, or ``fallback`` on a message ``fast`` raises for (so its result or its
    exception is the message's)."""

    def decode(data: bytes) -> Any:
        try:
            return fast(data)
        except Exception:  # the fallback decides what a bad message is
            return fallback(data)

    return decode


class FastRos2DecoderFactory(DecoderFactory):
    """``cdr`` channels: :func:`rosbags_decoder` for :data:`FAST_TYPES`, falling back to the
    decoder of ``base`` (mcap_ros2's factory) per message; ``base`` alone for other types."""

    def __init__(self, base: DecoderFactory) -> None:
        self._base = base

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Decode | None:
        slow = self._base.decoder_for(message_encoding, schema)
        if slow is None or schema is None or message_encoding != "cdr":
            return slow
        if schema.encoding != "ros2msg" or schema.name not in FAST_TYPES:
            return slow
        try:
            text = schema.data.decode("utf-8")
        except UnicodeDecodeError:
            return slow
        fast = rosbags_decoder(schema.name, text)
        return slow if fast is None else with_fallback(fast, slow)
