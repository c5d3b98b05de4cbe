"""Frozen message values of the canonical episode model (pure: no I/O).

Every message keeps the three clocks a robot log can carry (docs/log-format.md, "The three
clocks"): ``log_ns`` (when the recorder wrote it; the only clock every format has),
``publish_ns`` (when the publisher sent it; ``None`` where the format has no such clock, e.g. ROS 1
bags) and ``header_ns`` (the stamp inside the payload; ``None`` for message types without a
header). All are integer nanoseconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from actfovea_replay.model.image_header import declared_size

FloatArray = npt.NDArray[np.float64]
UInt8Array = npt.NDArray[np.uint8]


def frozen_array(values: object, *, dtype: type = np.float64) -> FloatArray:
    """A read-only float copy of ``values``, so frozen messages stay immutable."""
    array: FloatArray = np.array(values, dtype=dtype, copy=True)
    array.setflags(write=False)
    return array


class Clock(StrEnum):
    """The three clocks of a logged message."""

    LOG = "log_time"
    PUBLISH = "publish_time"
    HEADER = "header_stamp"


@dataclass(frozen=True, slots=True, kw_only=True)
class Stamps:
    """The clocks of one message, in integer nanoseconds."""

    log_ns: int
    publish_ns: int | None = None
    header_ns: int | None = None


class ImageEncoding(StrEnum):
    """Image payload encodings the readers accept (sensor_msgs Image / CompressedImage)."""

    RGB8 = "rgb8"
    BGR8 = "bgr8"
    MONO8 = "mono8"
    JPEG = "jpeg"
    PNG = "png"

    @property
    def is_compressed(self) -> bool:
        """True for JPEG/PNG payloads, whose size is known only after decoding."""
        return self in (ImageEncoding.JPEG, ImageEncoding.PNG)

    @property
    def channels(self) -> int:
        """Bytes per pixel of a raw encoding (3 for compressed: they decode to RGB)."""
        return 1 if self is ImageEncoding.MONO8 else 3


class ImageDecodeError(ValueError):
    """Raised by :meth:`ImageMessage.rgb` when a payload cannot be decoded."""


#: Default bound on the pixels of one decoded frame (``ingest.max_image_pixels``): generous for
#: real cameras (8192 x 8192), and it keeps one frame's RGB below 200 MB.
DEFAULT_MAX_IMAGE_PIXELS = 8192 * 8192


def image_size_problem(message: ImageMessage, max_pixels: int) -> str | None:
    """Why ``message`` must not be decoded (its declared size exceeds ``max_pixels``, or a
    compressed stream declares no size), or ``None``. Reads the header only."""
    if message.encoding.is_compressed:
        size = declared_size(message.data)
        if size is None:
            encoding = message.encoding.value
            return (
                f"cannot decode {encoding} image of {len(message.data)} bytes: no {encoding} "
                "header with an image size"
            )
        width, height = size
    else:
        if message.width is None or message.height is None:
            return None  # rgb() refuses it with its own message
        width, height = message.width, message.height
    if width * height > max_pixels:
        return (
            f"the {message.encoding.value} image declares {width}x{height} pixels, more than "
            f"the limit of {max_pixels} (ingest.max_image_pixels)"
        )
    return None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ImageMessage:
    """One camera frame, decoded only when :meth:`rgb` is called.

    ``data`` holds the payload as logged: raw rows of ``step`` bytes for raw encodings, the JPEG/PNG
    stream for compressed ones. ``width``/``height`` are ``None`` for compressed frames whose header
    does not carry them.
    """

    stamps: Stamps
    frame_id: str
    encoding: ImageEncoding
    data: bytes
    width: int | None = None
    height: int | None = None
    step: int | None = None
    max_pixels: int = DEFAULT_MAX_IMAGE_PIXELS
    """:meth:`rgb` refuses a frame declaring more pixels (checked before decoding)."""

    @classmethod
    def from_rgb(
        cls,
        rgb: UInt8Array,
        *,
        stamps: Stamps,
        frame_id: str,
        jpeg_quality: int | None,
    ) -> ImageMessage:
        """``rgb`` (H, W, 3) uint8 as a JPEG frame at ``jpeg_quality``, or raw rgb8 when None."""
        import cv2

        if jpeg_quality is not None:
            bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
            ok, buffer = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
            if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
                msg = "cv2.imencode failed"
                raise ImageDecodeError(msg)
            return cls(
                stamps=stamps, frame_id=frame_id, encoding=ImageEncoding.JPEG, data=buffer.tobytes()
            )
        height, width = int(rgb.shape[0]), int(rgb.shape[1])
        return cls(
            stamps=stamps,
            frame_id=frame_id,
            encoding=ImageEncoding.RGB8,
            data=np.ascontiguousarray(rgb, dtype=np.uint8).tobytes(),
            width=width,
            height=height,
            step=width * 3,
        )

    def rgb(self) -> UInt8Array:
        """The frame as an array of shape (H, W, 3), dtype uint8, RGB channel order."""
        import cv2  # local: keeps the pure model importable without OpenCV loaded

        refused = image_size_problem(self, self.max_pixels)
        if refused is not None:
            raise ImageDecodeError(refused)
        if self.encoding.is_compressed:
            buffer = np.frombuffer(self.data, dtype=np.uint8)
            # OpenCV >= 4.10 decodes straight to RGB (the codec's own order): the same pixels
            # as decoding to BGR and swapping, without the swap.
            direct = getattr(cv2, "IMREAD_COLOR_RGB", None)
            flag = cv2.IMREAD_COLOR if direct is None else direct
            decoded = cv2.imdecode(buffer, flag) if buffer.size else None
            if decoded is None:
                msg = f"cannot decode {self.encoding.value} image of {len(self.data)} bytes"
                raise ImageDecodeError(msg)
            rgb = decoded if direct is not None else cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)
        else:
            if self.width is None or self.height is None or self.step is None:
                msg = "raw image without width/height/step"
                raise ImageDecodeError(msg)
            channels = self.encoding.channels
            if self.step < self.width * channels or len(self.data) < self.height * self.step:
                msg = (
                    f"raw {self.encoding.value} image {self.width}x{self.height} (step "
                    f"{self.step}) needs {self.height * self.step} bytes, has {len(self.data)}"
                )
                raise ImageDecodeError(msg)
            rows = np.frombuffer(self.data, dtype=np.uint8)[: self.height * self.step]
            pixels = rows.reshape(self.height, self.step)[:, : self.width * channels]
            pixels = pixels.reshape(self.height, self.width, channels)
            if self.encoding is ImageEncoding.MONO8:
                rgb = np.repeat(pixels, 3, axis=2)
            elif self.encoding is ImageEncoding.BGR8:
                rgb = pixels[:, :, ::-1]
            else:
                rgb = pixels
        out = np.ascontiguousarray(rgb, dtype=np.uint8)
        out.setflags(write=False)
        return out


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class JointStateMessage:
    """sensor_msgs/JointState: positions (rad or m) and velocities per named joint.

    ``invalid_reason`` is set (and the step using it marked invalid) when positions hold NaN or the
    name and value arrays disagree in length.
    """

    stamps: Stamps
    names: tuple[str, ...]
    positions: FloatArray
    velocities: FloatArray | None = None
    invalid_reason: str | None = None

    @property
    def valid(self) -> bool:
        """False when the message must not be used for kinematics."""
        return self.invalid_reason is None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class PoseMessage:
    """geometry_msgs/PoseStamped: position (3,) in m and orientation (4,) as x, y, z, w."""

    stamps: Stamps
    frame_id: str
    position: FloatArray
    orientation_xyzw: FloatArray


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ActionChunkMessage:
    """A predicted action chunk A_t = [a_{t,0}, ..., a_{t,H-1}] (paper Eq. 1).

    ``actions`` has shape (H, D). ``conditioning_stamp_ns`` is the stamp of the image the policy was
    conditioned on (JointTrajectory header.stamp); ``None`` for chunks without a header
    (Float32MultiArray), which are timed by log time alone. ``time_from_start_ns`` has shape (H,)
    when the message carries per-action offsets.
    """

    stamps: Stamps
    actions: FloatArray
    conditioning_stamp_ns: int | None = None
    time_from_start_ns: tuple[int, ...] | None = None

    @property
    def horizon(self) -> int:
        """H, the number of actions in the chunk."""
        return int(self.actions.shape[0])


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ActionMessage:
    """The action executed at one control step, shape (D,)."""

    stamps: Stamps
    action: FloatArray


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CameraInfoMessage:
    """sensor_msgs/CameraInfo: pinhole intrinsics K (3, 3) in pixels, image size, distortion."""

    stamps: Stamps
    frame_id: str
    width: int
    height: int
    k: FloatArray
    distortion_model: str
    distortion: FloatArray


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class TransformMessage:
    """One rigid transform parent -> child: translation (3,) in m, rotation (4,) as x, y, z, w."""

    stamps: Stamps
    parent_frame: str
    child_frame: str
    translation: FloatArray
    rotation_xyzw: FloatArray


@dataclass(frozen=True, slots=True, kw_only=True)
class TextMessage:
    """std_msgs/String, e.g. the URDF on /robot_description."""

    stamps: Stamps
    text: str


Message = (
    ImageMessage
    | JointStateMessage
    | PoseMessage
    | ActionChunkMessage
    | ActionMessage
    | CameraInfoMessage
    | TextMessage
    | tuple[TransformMessage, ...]
)
