"""A repeated camera calibration is converted once and restamped (ingest/repeats.py)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from actfovea_replay.ingest.convert import ClockSource, convert_camera_info
from actfovea_replay.ingest.readers.base import MessageEncoding
from actfovea_replay.ingest.repeats import RepeatedCalibration
from actfovea_replay.model.messages import CameraInfoMessage

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
ROS1 = get_typestore(Stores.ROS1_NOETIC)
TYPE = "sensor_msgs/msg/CameraInfo"

#: (wire format, little endian): ROS 2 CDR either way, ROS 1 (always little endian).
WIRES = [(MessageEncoding.CDR, True), (MessageEncoding.CDR, False), (MessageEncoding.ROS1, True)]


def _payload(
    encoding: MessageEncoding,
    little_endian: bool,
    stamp: tuple[int, int],
    *,
    seq: int = 0,
    frame_id: str = "agentview_optical",
    width: int = 128,
    focal: float = 110.5,
) -> bytes:
    k = np.array([focal, 0.0, width / 2, 0.0, focal, 48.0, 0.0, 0.0, 1.0])
    d = np.array([0.01, -0.002, 0.0, 0.0, 0.0])
    rectify = np.eye(3).reshape(-1)
    projection = np.zeros(12)
    store = ROS2 if encoding is MessageEncoding.CDR else ROS1
    types: Any = store.types
    seconds, nanoseconds = stamp
    time = types["builtin_interfaces/msg/Time"](sec=seconds, nanosec=nanoseconds)
    roi = types["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    if encoding is MessageEncoding.CDR:
        header = types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)
        message = types[TYPE](
            header=header, height=96, width=width, distortion_model="plumb_bob", d=d, k=k,
            r=rectify, p=projection, binning_x=0, binning_y=0, roi=roi,
        )  # fmt: skip
        return bytes(ROS2.serialize_cdr(message, TYPE, little_endian=little_endian))
    header = types["std_msgs/msg/Header"](seq=seq, stamp=time, frame_id=frame_id)
    message = types[TYPE](
        header=header, height=96, width=width, distortion_model="plumb_bob", D=d, K=k,
        R=rectify, P=projection, binning_x=0, binning_y=0, roi=roi,
    )  # fmt: skip
    return bytes(ROS1.serialize_ros1(message, TYPE))


def _fresh(encoding: MessageEncoding, data: bytes, clock: ClockSource) -> CameraInfoMessage:
    if encoding is MessageEncoding.CDR:
        decoded = ROS2.deserialize_cdr(data, TYPE)
    else:
        decoded = ROS1.deserialize_ros1(data, TYPE)
    return convert_camera_info(decoded, clock)


def _assert_same(a: CameraInfoMessage, b: CameraInfoMessage) -> None:
    assert (a.stamps, a.frame_id, a.width, a.height, a.distortion_model) == (
        b.stamps,
        b.frame_id,
        b.width,
        b.height,
        b.distortion_model,
    )
    np.testing.assert_array_equal(a.k, b.k)
    np.testing.assert_array_equal(a.distortion, b.distortion)


_stamps = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))


@pytest.mark.parametrize(("encoding", "little_endian"), WIRES)
@given(stamps=st.lists(_stamps, min_size=2, max_size=6), seqs=st.lists(st.integers(0, 2**32 - 1)))
def test_a_repeated_calibration_is_the_fresh_conversion_restamped(
    encoding: MessageEncoding,
    little_endian: bool,
    stamps: list[tuple[int, int]],
    seqs: list[int],
) -> None:
    repeats = RepeatedCalibration(encoding)
    for index, stamp in enumerate(stamps):
        seq = seqs[index] if index < len(seqs) else index
        data = _payload(encoding, little_endian, stamp, seq=seq)
        clock = ClockSource(log_ns=1_000 + index, publish_ns=None if index % 2 else 7 + index)
        fresh = _fresh(encoding, data, clock)
        repeated = repeats.repeat(data, clock.log_ns, clock.publish_ns)
        if index == 0:
            assert repeated is None  # nothing to repeat yet
            repeats.remember(data, fresh)
            continue
        assert repeated is not None
        _assert_same(repeated, fresh)


@pytest.mark.parametrize(("encoding", "little_endian"), WIRES)
@pytest.mark.parametrize(
    "change", [{"frame_id": "wrist_optical"}, {"width": 256}, {"focal": 111.0}]
)
def test_a_changed_calibration_is_decoded_afresh(
    encoding: MessageEncoding, little_endian: bool, change: dict[str, Any]
) -> None:
    repeats = RepeatedCalibration(encoding)
    first = _payload(encoding, little_endian, (10, 5))
    repeats.remember(first, _fresh(encoding, first, ClockSource(log_ns=1, publish_ns=None)))
    changed = _payload(encoding, little_endian, (10, 6), **change)
    assert repeats.repeat(changed, 2, None) is None


def test_payloads_it_does_not_understand_are_decoded_afresh() -> None:
    data = _payload(MessageEncoding.CDR, True, (3, 4))
    message = _fresh(MessageEncoding.CDR, data, ClockSource(log_ns=1, publish_ns=None))
    repeats = RepeatedCalibration(MessageEncoding.CDR)
    repeats.remember(data, message)
    # Another representation (PL_CDR_LE) with the same bytes after it: not plain CDR.
    assert repeats.repeat(b"\x00\x03" + data[2:], 2, None) is None
    assert repeats.repeat(data[:8], 2, None) is None  # truncated
    # A big-endian payload after a little-endian one differs from byte 0 on.
    big = _payload(MessageEncoding.CDR, False, (3, 4))
    assert repeats.repeat(big, 2, None) is None
    # A payload it cannot read is not remembered: the next one is decoded afresh.
    repeats.remember(b"\x00\x03" + data[2:], message)
    assert repeats.repeat(data, 3, None) is None


def test_it_understands_the_ros_camera_info_of_the_ros_wire_formats_only() -> None:
    assert RepeatedCalibration.understands(MessageEncoding.CDR, TYPE)
    assert RepeatedCalibration.understands(MessageEncoding.ROS1, TYPE)
    assert not RepeatedCalibration.understands(MessageEncoding.JSON, TYPE)
    assert not RepeatedCalibration.understands(MessageEncoding.PROTOBUF, TYPE)
    assert not RepeatedCalibration.understands(MessageEncoding.CDR, "foxglove.CameraCalibration")
