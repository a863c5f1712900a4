"""Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999): removes every 0x00 so 0x00 can delimit frames.

Written here rather than taken from the ``cobs`` package: protocol/ is stdlib-only by design, our frames
are under 70 bytes, and the firmware author implements the same 30 lines from docs/protocol.md.
"""

from __future__ import annotations

from protocol._errors import FramingError

__all__ = ["cobs_decode", "cobs_encode"]


def cobs_encode(data: bytes) -> bytes:
    """Return ``data`` COBS-encoded: no 0x00 in the result, at most 1 + len/254 bytes longer."""
    out = bytearray()
    segments = bytes(data).split(b"\x00")
    last = len(segments) - 1
    for index, segment in enumerate(segments):
        # A full 254-byte block (code 0xFF) carries no implied zero, so long runs are cut into blocks.
        while len(segment) >= 254:
            out.append(0xFF)
            out += segment[:254]
            segment = segment[254:]
            if not segment and index == last:
                return bytes(out)
        out.append(len(segment) + 1)
        out += segment
    return bytes(out)


def cobs_decode(encoded: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`, for one frame without its 0x00 delimiter.

    Raises:
        FramingError: a 0x00 inside the frame, or a block code pointing past the end.
    """
    out = bytearray()
    i = 0
    n = len(encoded)
    while i < n:
        code = encoded[i]
        end = i + code
        if code == 0:
            raise FramingError(f"0x00 inside a COBS frame at offset {i}")
        if end > n:
            raise FramingError(f"COBS block at offset {i} claims {code - 1} bytes, only {n - i - 1} left")
        block = encoded[i + 1 : end]
        if 0 in block:
            raise FramingError(f"0x00 inside a COBS frame after offset {i}")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)
