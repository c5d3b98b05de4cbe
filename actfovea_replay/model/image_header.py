"""The pixel size a JPEG or PNG stream declares, read from its header without decoding (pure).

A compressed frame of a few kilobytes can declare 20000 x 20000 pixels; decoding it would
allocate gigabytes. Readers check the declared size against a pixel limit first.
"""

from __future__ import annotations

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SOI = b"\xff\xd8"
#: Start-of-frame markers (baseline, progressive, lossless, arithmetic ...): they carry the size.
#: 0xC4 (DHT), 0xC8 (JPG) and 0xCC (DAC) share the range but are not frames.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
#: Markers without a length field.
_JPEG_STANDALONE = frozenset({0x01, *range(0xD0, 0xD8)})
_JPEG_SOS = 0xDA
_JPEG_EOI = 0xD9
_MARKER = 0xFF


def declared_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) declared by a PNG or JPEG stream's header, or ``None`` when ``data`` is
    neither or its header is cut short or names no size."""
    if data.startswith(PNG_SIGNATURE):
        return _png_size(data)
    if data.startswith(JPEG_SOI):
        return _jpeg_size(data)
    return None


def _png_size(data: bytes) -> tuple[int, int] | None:
    # The first chunk must be IHDR: length (4), type (4), width (4), height (4).
    start = len(PNG_SIGNATURE)
    if len(data) < start + 16 or data[start + 4 : start + 8] != b"IHDR":
        return None
    width = int.from_bytes(data[start + 8 : start + 12], "big")
    height = int.from_bytes(data[start + 12 : start + 16], "big")
    return (width, height) if width > 0 and height > 0 else None


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    index = len(JPEG_SOI)
    size = len(data)
    while index < size:
        if data[index] != _MARKER:
            return None  # markers must follow each other until the scan starts
        while index < size and data[index] == _MARKER:
            index += 1  # fill bytes
        if index >= size:
            return None
        marker = data[index]
        index += 1
        if marker in _JPEG_STANDALONE:
            continue
        if marker in (_JPEG_SOS, _JPEG_EOI) or index + 2 > size:
            return None  # a scan (or the end) before any frame header
        length = int.from_bytes(data[index : index + 2], "big")
        if length < 2:
            return None
        if marker in _JPEG_SOF:
            if index + 7 > size:
                return None
            height = int.from_bytes(data[index + 3 : index + 5], "big")
            width = int.from_bytes(data[index + 5 : index + 7], "big")
            return (width, height) if width > 0 and height > 0 else None
        index += length
    return None
