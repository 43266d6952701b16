"""Sequence-number arithmetic: order and distance of the frames' u16 ``seq`` across wrap-around.

RFC 1982 serial-number arithmetic on 16 bits (``docs/protocol.md`` §4).
"""

from __future__ import annotations

__all__ = ["seq_newer", "seq_diff"]


def seq_newer(a: int, b: int) -> bool:
    """True if u16 sequence number ``a`` is newer than ``b`` (RFC 1982 serial arithmetic).

    Numbers exactly half the space apart (0x8000) are not ordered: neither is newer.
    """
    return a != b and ((a - b) & 0xFFFF) < 0x8000


def seq_diff(a: int, b: int) -> int:
    """Signed distance ``a - b`` of u16 sequence numbers, in ``[-32768, 32767]``."""
    d = (a - b) & 0xFFFF
    return d - 0x10000 if d >= 0x8000 else d
