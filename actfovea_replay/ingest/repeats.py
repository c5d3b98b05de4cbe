"""Camera calibration that repeats message after message is decoded once.

A camera driver publishes ``sensor_msgs/CameraInfo`` with every frame, and for a fixed
calibration consecutive messages differ only in the header stamp. In the two ROS wire formats
the stamp sits at the same place, bytes 4-12 of the payload: after the 4-byte encapsulation
header in CDR (ROS 2), after the 4-byte sequence number in ROS 1, followed by the frame id and
the calibration itself. So a payload whose bytes from 12 on (and, in CDR, whose encapsulation
header) equal the previous message's converts to the previous message with the new stamp, and
only the stamp needs reading. A calibration that changes is decoded afresh, as is every payload
this module does not understand.
"""

from __future__ import annotations

import dataclasses
import struct
from typing import Final

from actfovea_replay.ingest.readers.base import MessageEncoding
from actfovea_replay.model.messages import CameraInfoMessage, Stamps

#: Where the header stamp (seconds, nanoseconds) sits in a CameraInfo payload.
STAMP_START: Final = 4
STAMP_END: Final = 12

#: The stamp (int32 seconds, uint32 nanoseconds) by CDR representation identifier: plain CDR,
#: big and little endian (OMG DDS-XTypes 7.6.3.1.2). Other representations (parameter lists,
#: XCDR2) are decoded afresh.
_CDR_STAMPS: Final = {b"\x00\x00": struct.Struct(">iI"), b"\x00\x01": struct.Struct("<iI")}
#: ROS 1 time: uint32 seconds, uint32 nanoseconds, little endian.
_ROS1_STAMP: Final = struct.Struct("<II")


def _stamp_format(encoding: MessageEncoding, data: bytes) -> struct.Struct | None:
    if encoding is MessageEncoding.ROS1:
        return _ROS1_STAMP
    if encoding is MessageEncoding.CDR:
        return _CDR_STAMPS.get(data[:2])
    return None


class RepeatedCalibration:
    """The camera-info messages of one topic, each payload converted at most once in a row."""

    def __init__(self, encoding: MessageEncoding) -> None:
        self.encoding = encoding
        self._previous: tuple[bytes, CameraInfoMessage] | None = None

    @staticmethod
    def understands(encoding: MessageEncoding, type_name: str) -> bool:
        """Whether payloads of this encoding and (normalized) type have the stamp at 4-12."""
        return type_name == "sensor_msgs/msg/CameraInfo" and encoding in (
            MessageEncoding.CDR,
            MessageEncoding.ROS1,
        )

    def _key(self, data: bytes) -> bytes:
        # CDR: the encapsulation header decides the byte order of everything after it.
        if self.encoding is MessageEncoding.CDR:
            return data[:STAMP_START] + data[STAMP_END:]
        return data[STAMP_END:]

    def repeat(self, data: bytes, log_ns: int, publish_ns: int | None) -> CameraInfoMessage | None:
        """The previous message restamped when ``data`` repeats its payload; otherwise None."""
        previous = self._previous
        if previous is None or len(data) < STAMP_END:
            return None
        layout = _stamp_format(self.encoding, data)
        if layout is None or previous[0] != self._key(data):
            return None
        seconds, nanoseconds = layout.unpack_from(data, STAMP_START)
        stamps = Stamps(
            log_ns=log_ns,
            publish_ns=publish_ns,
            header_ns=int(seconds) * 1_000_000_000 + int(nanoseconds),
        )
        return dataclasses.replace(previous[1], stamps=stamps)

    def remember(self, data: bytes, message: CameraInfoMessage) -> None:
        """Keep ``message``, converted from ``data``, for the payloads that repeat it."""
        if len(data) >= STAMP_END and _stamp_format(self.encoding, data) is not None:
            self._previous = (self._key(data), message)
        else:
            self._previous = None
