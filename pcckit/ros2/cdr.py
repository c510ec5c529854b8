"""Serialized messages refilled in place: a message whose layout never changes (the same frame,
names and array lengths every time) is serialized once by the middleware, and each publish then
writes only its changing numbers (doubles and header stamps) into a copy of those bytes.

rclpy builds a message object field by field and converts it again to publish it; for the
node's outputs that costs 0.1 to 2 ms a message (a MarkerArray of the shape the most), and at
1 kHz it is what delays the next IMU set. A refill is a few microseconds.

The offsets of the numbers are not worked out from the CDR rules: the template is the middleware's
own serialization of the message built with sentinel values (`CdrTemplate`), and each sentinel's
bytes are found in it, once each. Whatever the middleware's encoding, the refilled bytes are the
serialization of the message built with the real values; tests/test_ros2.py deserializes them
back against rclpy's own. rclpy publishes bytes as a serialized message (`Publisher.publish`).
No rclpy import here: the serializer is passed in.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence

import numpy as np

#: two sentinel sets, for the doubles and for the header stamps (sec, nanosec): a field is where the
#: first set's serialization holds the first sentinel and the second's the second (a serializer
#: leaves its padding bytes as they were, so a sentinel's bytes may also turn up, cut, in padding)
_SENTINEL_BITS = (0x7FE5A5A500000000, 0x7FE65A5A00000000)  # finite doubles near 1.6e308
_STAMPS = ((0x6B5A4938, 0x3A2B1C0D), (0x5C4B3A29, 0x2B1A0F0E))


def _sentinel(i: int, k: int = 0) -> float:
    return struct.unpack("<d", struct.pack("<Q", _SENTINEL_BITS[k] + i))[0]


def _both(raws, patterns) -> list[int]:
    """The offsets where each serialization holds its own pattern."""
    first, second = raws
    out, k = [], first.find(patterns[0])
    while k >= 0:
        if second[k:k + len(patterns[1])] == patterns[1]:
            out.append(k)
        k = first.find(patterns[0], k + 1)
    return out


class CdrTemplate:
    """``make(values, stamp)`` builds the message (``values``: the n doubles, each placed
    unchanged in one field; ``stamp``: (sec, nanosec) for every header) and ``serialize`` turns a
    message into bytes (rclpy.serialization.serialize_message); `fill` gives the bytes of
    ``make(values, stamp)`` for any values, without building it."""

    def __init__(self, make: Callable, n: int, serialize: Callable[[object], bytes]):
        raws = [serialize(make([_sentinel(i, k) for i in range(n)], _STAMPS[k])) for k in (0, 1)]
        raw = raws[0]
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1) or len(raws[1]) != len(raw):
            raise ValueError("the serialization is not in a plain CDR encapsulation of one size")
        order = "<" if raw[1] == 1 else ">"  # 0x0001 little-endian CDR, 0x0000 big-endian
        at = []
        for i in range(n):
            k = _both(raws, [struct.pack(order + "d", _sentinel(i, j)) for j in (0, 1)])
            if len(k) != 1:
                raise ValueError(f"value {i} is not placed in exactly one field of the message")
            at.append(k[0])
        stamps = _both(raws, [struct.pack(order + "iI", *_STAMPS[j]) for j in (0, 1)])
        self.n, self.order, self.size = n, order, len(raw)
        self._base = np.frombuffer(raw, np.uint8).copy()
        self._doubles = (np.asarray(at, np.intp)[:, None] + np.arange(8)).ravel()
        self._stamps = (np.asarray(stamps, np.intp)[:, None] + np.arange(8)).ravel()
        self._dtype = np.dtype(order + "f8")
        self._stamp_fmt = struct.Struct(order + "iI")

    @property
    def stamps(self) -> int:
        """How many header stamps the message has."""
        return len(self._stamps) // 8

    def fill(self, values: Sequence[float] | np.ndarray, stamp: tuple[int, int] = (0, 0)) -> bytes:
        """The serialized message with these n values and every header at ``stamp``."""
        v = np.asarray(values, self._dtype).ravel()
        if v.size != self.n:
            raise ValueError(f"{v.size} values for a message of {self.n}")
        buf = self._base.copy()
        buf[self._doubles] = v.view(np.uint8)
        if self._stamps.size:
            buf[self._stamps] = np.tile(np.frombuffer(self._stamp_fmt.pack(*stamp), np.uint8), self.stamps)
        return buf.tobytes()
