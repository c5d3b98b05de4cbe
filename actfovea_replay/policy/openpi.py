"""A client of openpi's websocket policy server (pi0 and friends), without openpi-client.

openpi-client pins numpy < 2, so this module speaks its wire format itself, with ``websockets``
and ``msgpack``:

* the connection: ``ws://HOST:PORT``, no compression, no frame size limit; the **first frame
  from the server is the policy metadata** (a msgpack map);
* every client frame is one observation, every reply a map with ``actions`` (plus timing fields
  the client ignores); a server-side error arrives as a **text** frame holding the traceback,
  then the server closes the connection;
* msgpack with numpy arrays encoded as maps ``{b"__ndarray__": True, b"data": <bytes>,
  b"dtype": <numpy dtype str, e.g. "<f4">, b"shape": <array of ints>}`` and numpy scalars as
  ``{b"__npgeneric__": True, b"data": <item>, b"dtype": <str>}`` (bin-typed keys; strings are
  str). :func:`packb` / :func:`unpackb` produce and read exactly that; ``docs/openpi.md`` shows
  the bytes of a golden frame.

The observation follows openpi's LIBERO example (:func:`libero_element`): ``observation/image``
and ``observation/wrist_image`` as uint8 (H, W, 3) resized with padding to 224 x 224 (bilinear,
aspect ratio kept, zero padding centred, as ``openpi_client.image_tools.resize_with_pad``),
``observation/state`` as 8 float64 values (tcp position, tcp axis-angle, two finger positions)
and ``prompt``. The LIBERO example rotates LIBERO's renders by 180 degrees because LIBERO renders
them upside down; a ROS log's images are upright, so ``openpi.rotate_180`` is off by default.
"""

from __future__ import annotations

from collections.abc import Mapping
from contextlib import ExitStack
from typing import Any

import cv2
import msgpack
import numpy as np
from numpy.typing import NDArray
from PIL import Image

from actfovea_replay.errors import ActFoveaError, ExitCode
from actfovea_replay.model.observation import Observation
from actfovea_replay.settings.safeguard import OpenPiConfig

FloatArray = NDArray[np.float64]


class PolicyServerError(ActFoveaError):
    """The policy server could not be reached, or it answered with an error."""

    exit_code = ExitCode.ERROR


# -- the wire format ---------------------------------------------------------------------------


def _pack_default(value: object) -> object:
    if isinstance(value, np.ndarray | np.generic) and value.dtype.kind in ("V", "O", "c"):
        msg = f"cannot send numpy dtype {value.dtype} to an openpi server"
        raise TypeError(msg)
    if isinstance(value, np.ndarray):
        return {
            b"__ndarray__": True,
            b"data": value.tobytes(),  # C order whatever the layout
            b"dtype": value.dtype.str,
            b"shape": value.shape,
        }
    if isinstance(value, np.generic):
        return {b"__npgeneric__": True, b"data": value.item(), b"dtype": value.dtype.str}
    return value


def _unpack_hook(value: dict[Any, Any]) -> object:
    if b"__ndarray__" in value:
        dtype = np.dtype(value[b"dtype"])
        shape = tuple(int(n) for n in value[b"shape"])
        return np.frombuffer(value[b"data"], dtype=dtype).reshape(shape).copy()
    if b"__npgeneric__" in value:
        return np.dtype(value[b"dtype"]).type(value[b"data"])
    return value


def packb(value: object) -> bytes:
    """msgpack bytes of ``value`` with numpy arrays and scalars as openpi-client encodes them."""
    packed: bytes = msgpack.packb(value, default=_pack_default, use_bin_type=True)
    return packed


def unpackb(data: bytes) -> Any:
    """The inverse of :func:`packb` (arrays come back as writable numpy arrays)."""
    return msgpack.unpackb(data, object_hook=_unpack_hook, raw=False, strict_map_key=False)


# -- the LIBERO example's observation ----------------------------------------------------------


def resize_with_pad(image: NDArray[np.uint8], size: int) -> NDArray[np.uint8]:
    """``image`` scaled (bilinear, aspect kept) to fit ``size`` x ``size`` and centred on black,
    as openpi-client's ``image_tools.resize_with_pad``; unchanged when already that size."""
    height, width = image.shape[:2]
    if (height, width) == (size, size):
        return np.ascontiguousarray(image)
    ratio = max(width / size, height / size)
    new_width, new_height = int(width / ratio), int(height / ratio)
    resized = Image.fromarray(np.ascontiguousarray(image)).resize(
        (new_width, new_height), resample=Image.Resampling.BILINEAR
    )
    canvas = Image.new(resized.mode, (size, size), 0)
    canvas.paste(resized, (max(0, (size - new_width) // 2), max(0, (size - new_height) // 2)))
    return np.asarray(canvas, dtype=np.uint8)


def _axis_angle(rotation: FloatArray) -> FloatArray:
    vector, _ = cv2.Rodrigues(np.asarray(rotation, dtype=np.float64))
    return np.asarray(vector, dtype=np.float64).reshape(3)


def libero_state(observation: Observation) -> FloatArray:
    """observation/state: tcp position (3), tcp axis-angle (3), two finger positions (2)."""
    pose = np.asarray(observation.tcp_pose_base, dtype=np.float64)
    fingers = [
        float(p)
        for n, p in zip(observation.joint_names, observation.joint_positions, strict=False)
        if "finger" in n.lower()
    ]
    if len(fingers) == 1:
        fingers = [fingers[0], -fingers[0]]  # one mimic joint: LIBERO reports both, mirrored
    fingers = [*fingers, 0.0, 0.0][:2]
    return np.concatenate([pose[:3, 3], _axis_angle(pose[:3, :3]), np.asarray(fingers)])


def libero_element(observation: Observation, config: OpenPiConfig) -> dict[str, Any]:
    """The observation map openpi's LIBERO example sends."""
    element: dict[str, Any] = {}
    for key, view in (
        ("observation/image", config.image_view),
        ("observation/wrist_image", config.wrist_view),
    ):
        image = observation.images.get(view)
        if image is None:
            image = np.zeros((config.image_size, config.image_size, 3), np.uint8)
        if config.rotate_180:
            image = np.ascontiguousarray(image[::-1, ::-1])
        element[key] = resize_with_pad(image, config.image_size)
    element["observation/state"] = libero_state(observation)
    element["prompt"] = str(observation.instruction)
    return element


# -- the client --------------------------------------------------------------------------------


def _server_error_line(traceback_text: str) -> str:
    lines = [line.strip() for line in traceback_text.strip().splitlines() if line.strip()]
    return lines[-1] if lines else "(empty error message)"


class OpenPiClient:
    """A :class:`~actfovea_replay.model.observation.Policy` answered by an openpi policy server."""

    def __init__(self, host: str, port: int, config: OpenPiConfig | None = None) -> None:
        from websockets.exceptions import WebSocketException
        from websockets.sync.client import connect

        self.config = config or OpenPiConfig()
        self.uri = f"ws://{host}:{port}"
        # Entered as a context manager (what recent websockets asks of connect()), held open
        # until close().
        self._stack = ExitStack()
        try:
            self._connection = self._stack.enter_context(
                connect(
                    self.uri,
                    compression=None,
                    max_size=None,
                    open_timeout=self.config.open_timeout_s,
                )
            )
            first = self._connection.recv(timeout=self.config.open_timeout_s)
        except (OSError, TimeoutError, WebSocketException) as err:
            self._stack.close()
            msg = f"cannot reach the openpi policy server at {self.uri}: {err}"
            raise PolicyServerError(msg) from err
        if isinstance(first, str):
            msg = f"openpi server at {self.uri} failed: {_server_error_line(first)}"
            raise PolicyServerError(msg)
        metadata = unpackb(first)
        self.metadata: Mapping[str, Any] = metadata if isinstance(metadata, dict) else {}
        self._horizon = 0

    @property
    def horizon(self) -> int:
        """Actions per chunk, as the last reply had them (0 before the first)."""
        return self._horizon

    def reset(self) -> None:
        """openpi servers keep no episode state."""

    def infer(self, observation: Observation) -> FloatArray:
        """Send the LIBERO example's element for ``observation`` and return ``actions``."""
        return self.infer_element(libero_element(observation, self.config))

    def infer_element(self, element: Mapping[str, Any]) -> FloatArray:
        """Send one observation map as is and return the reply's ``actions`` as float64."""
        from websockets.exceptions import WebSocketException

        try:
            self._connection.send(packb(dict(element)))
            reply = self._connection.recv(timeout=self.config.reply_timeout_s)
        except (OSError, TimeoutError, WebSocketException) as err:
            msg = f"openpi policy server at {self.uri}: {err}"
            raise PolicyServerError(msg) from err
        if isinstance(reply, str):
            msg = f"openpi server at {self.uri} failed: {_server_error_line(reply)}"
            raise PolicyServerError(msg)
        answer = unpackb(reply)
        actions = answer.get("actions") if isinstance(answer, dict) else None
        if not isinstance(actions, np.ndarray) or actions.ndim != 2:
            msg = f"openpi server at {self.uri} replied without an (H, D) 'actions' array"
            raise PolicyServerError(msg)
        chunk = np.asarray(actions, dtype=np.float64)
        if not np.isfinite(chunk).all():
            msg = f"openpi server at {self.uri} replied with non-finite actions"
            raise PolicyServerError(msg)
        self._horizon = int(chunk.shape[0])
        return chunk

    def close(self) -> None:
        """Close the connection (idempotent)."""
        self._stack.close()

    def __deepcopy__(self, memo: dict[int, object]) -> OpenPiClient:
        # A remote, stateless policy: every candidate is answered on the same connection.
        return self


def parse_openpi_address(spec: str) -> tuple[str, int]:
    """``openpi://HOST:PORT`` -> (host, port); the port defaults to openpi's 8000."""
    rest = spec.removeprefix("openpi://").rstrip("/")
    host, _, port_text = rest.rpartition(":") if ":" in rest else (rest, "", "8000")
    if not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        msg = f"bad policy address {spec!r}: expected openpi://HOST:PORT"
        raise ValueError(msg)
    return host, int(port_text)
