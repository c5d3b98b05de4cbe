"""Image payload helpers: encode changed frames in their input format; vary bytes, not pixels.

Frozen-observation replay with ``reencode=true`` must make each repeated frame's bytes differ
while its pixels stay identical, so that a byte hash does not reveal the replay but a pixel
comparison does. Re-compressing a JPEG would change pixels (lossy), so instead a metadata segment
carrying the repeat number is inserted, which every decoder skips:

* JPEG: a COM (0xFFFE) segment right after SOI (after the APP0/JFIF segment when present);
* PNG: a ``tEXt`` chunk right after IHDR (with its CRC);
* raw ``rgb8``/``bgr8``/``mono8``: there is no slot for it; bytes stay identical to the trigger.

Frames whose pixels change (the overlay) are encoded in the input's format: JPEG at
:data:`JPEG_QUALITY`, PNG at OpenCV's default compression :data:`PNG_COMPRESSION`; raw frames keep
their encoding with unpadded rows (``mono8`` frames are blended in RGB and stored as luma).
"""

from __future__ import annotations

import zlib

import numpy as np
import numpy.typing as npt

from actfovea_replay.model.messages import ImageEncoding

UInt8Array = npt.NDArray[np.uint8]

#: JPEG quality for re-encoded (overlaid) frames: high, to keep compression artefacts small.
JPEG_QUALITY = 95
#: PNG compression level for re-encoded frames (OpenCV's default; PNG is lossless at any level).
PNG_COMPRESSION = 3
#: The tag text inserted into repeated frames.
REPEAT_TAG = b"actfovea-replay freeze repeat "

_JPEG_SOI = b"\xff\xd8"
_JPEG_APP0 = b"\xff\xe0"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IHDR_END = len(_PNG_SIGNATURE) + 4 + 4 + 13 + 4


def vary_payload(data: bytes, encoding: ImageEncoding, repeat: int) -> bytes:
    """``data`` with a metadata segment naming ``repeat`` (>= 1): new bytes, same pixels.

    Raw encodings (and payloads that are not well-formed JPEG/PNG) are returned unchanged.
    """
    tag = REPEAT_TAG + str(repeat).encode()
    if encoding is ImageEncoding.JPEG and data.startswith(_JPEG_SOI):
        at = len(_JPEG_SOI)
        if data[at : at + 2] == _JPEG_APP0 and len(data) >= at + 4:
            at += 2 + int.from_bytes(data[at + 2 : at + 4], "big")
        segment = b"\xff\xfe" + (len(tag) + 2).to_bytes(2, "big") + tag
        return data[:at] + segment + data[at:]
    if encoding is ImageEncoding.PNG and data.startswith(_PNG_SIGNATURE):
        if data[12:16] != b"IHDR" or len(data) < _PNG_IHDR_END:
            return data
        body = b"tEXt" + b"Comment\x00" + tag
        chunk = (
            (len(body) - 4).to_bytes(4, "big")
            + body
            + (zlib.crc32(body) & 0xFFFFFFFF).to_bytes(4, "big")
        )
        return data[:_PNG_IHDR_END] + chunk + data[_PNG_IHDR_END:]
    return data


def encode_rgb(rgb: UInt8Array, encoding: ImageEncoding) -> bytes:
    """``rgb`` (H, W, 3) as a payload of ``encoding`` (raw rows without padding, or JPEG/PNG)."""
    import cv2

    if encoding is ImageEncoding.RGB8:
        return np.ascontiguousarray(rgb).tobytes()
    if encoding is ImageEncoding.BGR8:
        return np.ascontiguousarray(rgb[:, :, ::-1]).tobytes()
    if encoding is ImageEncoding.MONO8:
        return np.ascontiguousarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)).tobytes()
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if encoding is ImageEncoding.JPEG:
        ok, buffer = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    else:
        ok, buffer = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        msg = f"OpenCV could not encode a {encoding.value} frame"
        raise ValueError(msg)
    return bytes(buffer.tobytes())
