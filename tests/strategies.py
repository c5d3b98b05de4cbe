"""Shared hypothesis strategies for the model and the parsers."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from actfovea_replay.model import (
    ActionChunkMessage,
    ActionMessage,
    ImageEncoding,
    ImageMessage,
    JointStateMessage,
    Role,
    RoleKey,
    Stamps,
)
from actfovea_replay.model.messages import frozen_array

ROLE_KEYS = (
    RoleKey(Role.ACTION),
    RoleKey(Role.ACTION_CHUNK),
    RoleKey(Role.JOINT_STATES),
    RoleKey(Role.CAMERA_IMAGE, "agentview"),
    RoleKey(Role.CAMERA_IMAGE, "wrist"),
)


def _message(key: RoleKey, log_ns: int, serial: int):
    stamps = Stamps(log_ns=log_ns, header_ns=log_ns - 1)
    if key.role is Role.ACTION:
        return ActionMessage(stamps=stamps, action=frozen_array([serial, 0.0]))
    if key.role is Role.ACTION_CHUNK:
        return ActionChunkMessage(stamps=stamps, actions=frozen_array(np.full((3, 2), serial)))
    if key.role is Role.JOINT_STATES:
        return JointStateMessage(stamps=stamps, names=("j",), positions=frozen_array([serial]))
    return ImageMessage(
        stamps=stamps, frame_id=key.view or "", encoding=ImageEncoding.PNG, data=b"x" * (serial + 1)
    )


@st.composite
def message_streams(draw: st.DrawFn) -> list:
    """A log-time-ordered stream of (role key, message) pairs with non-decreasing times."""
    keys = draw(st.lists(st.sampled_from(ROLE_KEYS), min_size=1, max_size=60))
    gaps = draw(st.lists(st.integers(0, 5_000_000), min_size=len(keys), max_size=len(keys)))
    times = np.cumsum(gaps) + 1_000_000_000
    return [
        (key, _message(key, int(t), i)) for i, (key, t) in enumerate(zip(keys, times, strict=True))
    ]


@st.composite
def raw_images(draw: st.DrawFn) -> tuple[np.ndarray, ImageEncoding, int]:
    """An RGB image, a raw encoding and a row padding in bytes."""
    height = draw(st.integers(1, 12))
    width = draw(st.integers(1, 12))
    seed = draw(st.integers(0, 2**32 - 1))
    rgb = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    encoding = draw(st.sampled_from([ImageEncoding.RGB8, ImageEncoding.BGR8, ImageEncoding.MONO8]))
    padding = draw(st.integers(0, 7))
    return rgb, encoding, padding
