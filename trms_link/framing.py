"""The frame wire format: COBS stuffing, the CRC-32 trailer, the frame size limits.

A frame is ``type u8 | seq u16 | payload | crc u32`` (little-endian, CRC-32 of everything before
it, as ``zlib.crc32``), at most :data:`MAX_FRAME` bytes; on the wire it is COBS-encoded and
followed by one ``0x00`` delimiter. This module knows bytes only; the message table is
:mod:`trms_link.messages`, and :mod:`trms_link.codec` turns records into frames and back.

The underscore names (the frame layout, the CRC residue, and ``_wire``/``_unstuff``: the C or
pure-Python stuffing chosen at import) are the codec's per-frame building blocks; it binds
them as its own globals.
"""

from __future__ import annotations

import struct
import zlib

try:  # COBS in C when the cobs package built its extension; pure Python otherwise
    from cobs.cobs import DecodeError as _cobs_c_error
    from cobs.cobs import _cobs_ext as _cobs_c
except ImportError:  # pragma: no cover - depends on how cobs was installed
    _cobs_c = None
    _cobs_c_error = ValueError

__all__ = [
    "MAX_FRAME",
    "MAX_ENCODED",
    "ACCELERATED",
    "cobs_encode",
    "cobs_decode",
    "encode_frame",
]

MAX_FRAME = 60
"""Largest decoded frame (type, seq, payload and CRC) in bytes."""
MAX_ENCODED = MAX_FRAME + 1
"""Largest COBS-encoded frame without its delimiter; a wire frame is at most 62 bytes."""

_HEADER_LEN = 3
_CRC_LEN = 4
_MIN_FRAME = _HEADER_LEN + _CRC_LEN

_CRC = struct.Struct("<I")
_crc32 = zlib.crc32
_CRC_RESIDUE = 0x2144DF1C  # crc32(frame) of any frame that ends in its own correct CRC


# --- COBS ----------------------------------------------------------------------------------


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (Cheshire & Baker 1999): the result contains no zero byte.

    Parameters
    ----------
    data : bytes
        Any bytes (a frame is at most :data:`MAX_FRAME`; longer input is encoded correctly).

    Returns
    -------
    bytes
        ``len(data) + 1`` bytes for inputs shorter than 254 bytes; no trailing delimiter.
    """
    out = bytearray()
    pieces = data.split(b"\0")
    last = len(pieces) - 1
    for i, piece in enumerate(pieces):
        while len(piece) >= 254:
            out.append(0xFF)
            out += piece[:254]
            piece = piece[254:]
            if not piece and i == last:
                return bytes(out)
        out.append(len(piece) + 1)
        out += piece
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Decode one COBS block sequence (without its delimiter), of any length.

    Returns
    -------
    bytes or None
        The decoded bytes, or ``None`` if ``data`` is empty, contains a zero byte, or a code
        byte points past its end. Never raises. (:func:`trms_link.codec.decode_frame` uses the
        C extension, or a copy of this loop specialised to frames.)
    """
    n = len(data)
    if n == 0 or 0 in data:
        return None
    out = bytearray()
    i = 0
    while i < n:
        code = data[i]
        j = i + code
        if j > n:
            return None
        out += data[i + 1:j]
        if code != 0xFF and j < n:
            out.append(0)
        i = j
    return bytes(out)


# --- frames --------------------------------------------------------------------------------

ACCELERATED = _cobs_c is not None
"""True when frames are stuffed and unstuffed by the ``cobs`` package's C extension (the
pure-Python fallback gives the same bytes, about 3 µs slower per frame)."""


def _wire_py(body: bytes) -> bytes:
    """COBS(body + CRC) + delimiter in pure Python, for bodies shorter than 250 bytes."""
    out = bytearray()
    code = out.append
    for piece in (body + _CRC.pack(_crc32(body))).split(b"\0"):
        code(len(piece) + 1)
        out += piece
    code(0)
    return bytes(out)


def _wire_c(body: bytes) -> bytes:
    """COBS(body + CRC) + delimiter through the ``cobs`` package's C extension."""
    return _cobs_c.encode(body + _CRC.pack(_crc32(body))) + b"\0"


def _unstuff_py(encoded: bytes) -> bytes:
    """COBS-decode a frame (at most :data:`MAX_ENCODED` bytes, no zero byte) in pure Python.

    Every code byte becomes the zero it stands for, then the first is dropped. A 0xFF code
    (no implied zero) would jump 255 bytes, past the end of any frame, so it is refused with
    every other chain that does not end exactly at the end. Raises :class:`ValueError`.
    """
    if 0 in encoded:
        raise ValueError("zero byte in a COBS frame")
    frame = bytearray(encoded)
    n = len(frame)
    i = 0
    while i < n:
        code = frame[i]
        frame[i] = 0
        i += code
    if i != n:
        raise ValueError("COBS code points past the end of the frame")
    del frame[0]
    return frame


if _cobs_c is not None:
    _wire = _wire_c
    _unstuff = _cobs_c.decode
    _COBS_ERRORS: tuple[type[Exception], ...] = (_cobs_c_error, ValueError)
else:  # pragma: no cover - the cobs package was installed without its C extension
    _wire = _wire_py
    _unstuff = _unstuff_py
    _COBS_ERRORS = (ValueError,)


def encode_frame(type_id: int, seq: int, payload: bytes) -> bytes:
    """Wire bytes of a frame with a raw payload: COBS(type, seq, payload, CRC) + ``0x00``.

    For tests and tools that need frames the message table does not describe (unknown types,
    short or extended payloads); messages go through :func:`trms_link.codec.encode`.

    Parameters
    ----------
    type_id : int
        The type byte (u8).
    seq : int
        The frame's sequence number (u16).
    payload : bytes
        The payload, as it goes between the header and the CRC.

    Returns
    -------
    bytes
        The COBS-encoded frame and its delimiter.
    """
    body = bytes((type_id,)) + seq.to_bytes(2, "little") + payload
    return cobs_encode(body + _CRC.pack(_crc32(body))) + b"\0"
