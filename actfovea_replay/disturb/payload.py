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


# The IJG (libjpeg) standard luminance quantization table, natural order, quality 50.
_IJG_LUMINANCE = np.array(
    [16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69,
     56, 14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81,
     104, 113, 92, 49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99],
    dtype=np.float64,
)  # fmt: skip
# Zig-zag index -> natural (row-major) index of an 8x8 block.
_ZIGZAG = np.array(
    [0, 1, 8, 16, 9, 2, 3, 10, 17, 24, 32, 25, 18, 11, 4, 5, 12, 19, 26, 33, 40, 48, 41, 34, 27,
     20, 13, 6, 7, 14, 21, 28, 35, 42, 49, 56, 57, 50, 43, 36, 29, 22, 15, 23, 30, 37, 44, 51, 58,
     59, 52, 45, 38, 31, 39, 46, 53, 60, 61, 54, 47, 55, 62, 63],
)  # fmt: skip


def estimate_jpeg_quality(data: bytes) -> int | None:
    """The IJG quality (1..100) a JPEG's luminance table was scaled for, or None if unknown.

    Re-encoding a changed frame at its input's quality keeps its size and quantization tables in
    line with the untouched frames, so neither betrays which frames were changed.
    """
    position = 2
    while position + 4 <= len(data) and data[position] == 0xFF:
        marker = data[position + 1]
        length = int.from_bytes(data[position + 2 : position + 4], "big")
        if marker == 0xDB and length >= 67:  # DQT
            precision_id = data[position + 4]
            if precision_id >> 4 == 0 and precision_id & 0x0F == 0:  # 8-bit, table 0 (luma)
                zigzag = np.frombuffer(data[position + 5 : position + 69], dtype=np.uint8)
                table = np.empty(64)
                table[_ZIGZAG] = zigzag.astype(np.float64)
                # IJG: table = clip((base * scale + 50) // 100, 1, 255); invert for the scale.
                scale = float(np.median(table * 100.0 / _IJG_LUMINANCE))
                quality = 5000.0 / scale if scale > 100.0 else (200.0 - scale) / 2.0
                return int(np.clip(round(quality), 1, 100))
        if marker in (0xDA, 0xD9):  # start of scan / end of image: no table before it
            return None
        position += 2 + length
    return None


def encode_rgb(
    rgb: UInt8Array, encoding: ImageEncoding, *, jpeg_quality: int | None = None
) -> bytes:
    """``rgb`` (H, W, 3) as a payload of ``encoding`` (raw rows without padding, or JPEG/PNG).

    JPEG uses ``jpeg_quality`` when given (e.g. the input frame's), else :data:`JPEG_QUALITY`.
    """
    import cv2

    if encoding is ImageEncoding.RGB8:
        return np.ascontiguousarray(rgb).tobytes()
    if encoding is ImageEncoding.BGR8:
        return np.ascontiguousarray(rgb[:, :, ::-1]).tobytes()
    if encoding is ImageEncoding.MONO8:
        return np.ascontiguousarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)).tobytes()
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if encoding is ImageEncoding.JPEG:
        quality = JPEG_QUALITY if jpeg_quality is None else jpeg_quality
        ok, buffer = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    else:
        ok, buffer = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        msg = f"OpenCV could not encode a {encoding.value} frame"
        raise ValueError(msg)
    return bytes(buffer.tobytes())
