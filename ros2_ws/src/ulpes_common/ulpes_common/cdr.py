"""Minimal CDR (XCDR1, little-endian) writers for building ROS 2 messages as wire bytes (no rclpy).

rclpy's message conversion costs ~10 µs per nested message (a MarkerArray of a few markers and a
100-point line: ~130 µs); ``publisher.publish(bytes)`` of the same payload built here costs a few
µs and gives the exact bytes (rclpy's serializer leaves uninitialised padding: docs/environment.md,
"Recording gotchas"), so recordings stay byte-exact.
Alignment is relative to the payload start (after the 4-byte encapsulation header), as in Fast
DDS's CDR: each primitive aligned to its size, 8 at most.

Two writers: :class:`CdrWriter` appends field by field (any message, a few µs); :class:`CdrLayout`
compiles the layout of a message whose size is fixed once its strings and sequence lengths are,
into one ``struct.Struct`` whose ``pack`` then writes a whole message in one call (the per-step
messages, :mod:`ulpes_common.cdr_messages`).
"""
from __future__ import annotations

import struct

_ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_I32x2 = struct.Struct("<iI")


def _string_bytes(s: str) -> bytes:
    """A CDR string (align to 4 first): uint32 length including the NUL, UTF-8 bytes, NUL. A string
    with a NUL inside is cut there, as rclpy's serializer (a C string) sends it."""
    data = s.encode().split(b"\x00", 1)[0]
    return _U32.pack(len(data) + 1) + data + b"\x00"


class CdrWriter:
    __slots__ = ("_buf",)

    def __init__(self):
        self._buf = bytearray(_ENCAPSULATION_LE)

    def _align(self, n: int) -> None:
        pad = -(len(self._buf) - 4) % n
        if pad:
            self._buf += b"\x00" * pad

    def u8(self, v: int) -> None:
        self._buf.append(v & 0xFF)

    def boolean(self, v: bool) -> None:
        self._buf.append(1 if v else 0)

    def u32(self, v: int) -> None:
        self._align(4)
        self._buf += _U32.pack(v)

    def i32(self, v: int) -> None:
        self._align(4)
        self._buf += struct.pack("<i", v)

    def time(self, sec: int, nanosec: int) -> None:
        """builtin_interfaces/Time or Duration: int32 sec, uint32 nanosec."""
        self._align(4)
        self._buf += _I32x2.pack(sec, nanosec)

    def f32s(self, *values: float) -> None:
        self._align(4)
        self._buf += struct.pack(f"<{len(values)}f", *values)

    def f64s(self, *values: float) -> None:
        self._align(8)
        self._buf += struct.pack(f"<{len(values)}d", *values)

    def f64_records(self, flat: list[float]) -> None:
        """A packed run of float64 (e.g. the fields of a sequence of Points), aligned once."""
        self._align(8)
        self._buf += struct.pack(f"<{len(flat)}d", *flat)

    def string(self, s: str) -> None:
        self._align(4)
        self._buf += _string_bytes(s)

    def octets(self, data: bytes) -> None:
        """uint8[] / byte[] sequence."""
        self.u32(len(data))
        self._buf += data

    def bytes(self) -> bytes:
        return bytes(self._buf)


class CdrLayout:
    """The layout of a CDR payload of fixed size, compiled into one ``struct.Struct``.

    Fields are declared in message order: :meth:`values` for the numbers given at each encode,
    :meth:`u32_constant` / :meth:`string_constant` for what is fixed with the layout (strings,
    sequence lengths). Alignment padding is computed here, once. Consecutive constants (and the
    padding after them) become one ``s`` field of :attr:`constants` (the first is the
    encapsulation header), so an encode is ``struct.pack(*interleaved constants and values)``.
    """

    __slots__ = ("_format", "_offset", "_pending", "constants")

    def __init__(self):
        self._format = ["<"]
        self._offset = 0  # from the payload start (after the encapsulation header)
        self._pending = bytearray(_ENCAPSULATION_LE)
        self.constants: list[bytes] = []  # the constant runs, in order

    def _pad(self, alignment: int) -> int:
        pad = -self._offset % alignment
        self._offset += pad
        return pad

    def values(self, code: str, count: int = 1) -> None:
        """``count`` values of struct code ``code`` ('d', 'i', 'I', '?', ...) given per encode,
        aligned to their size (8 at most; none for an empty run, as Fast CDR writes an empty
        sequence). Also ends the current constant run, even when ``count`` is 0: with a constant
        between every two sequences, a sequence of the wrong length makes ``pack`` fail (bytes
        where a number is due or the reverse) instead of shifting values between fields."""
        size = struct.calcsize("<" + code)
        pad = self._pad(min(size, 8)) if count else 0
        if self._pending:
            self._pending += b"\x00" * pad
            self._end_constant()
        elif pad:
            self._format.append(f"{pad}x")
        if count:
            self._format.append(f"{count}{code}")
            self._offset += size * count

    def _end_constant(self) -> None:
        self._format.append(f"{len(self._pending)}s")
        self.constants.append(bytes(self._pending))
        self._pending.clear()

    def _constant(self, alignment: int, data: bytes) -> None:
        self._pending += b"\x00" * self._pad(alignment)
        self._pending += data
        self._offset += len(data)

    def u32_constant(self, v: int) -> None:
        """A uint32 fixed with the layout (a sequence length)."""
        self._constant(4, _U32.pack(v))

    def string_constant(self, s: str) -> None:
        """A string fixed with the layout (see :func:`_string_bytes`)."""
        self._constant(4, _string_bytes(s))

    def compile(self) -> struct.Struct:
        """The Struct of the whole message (a trailing constant run ends it)."""
        if self._pending:
            self._end_constant()
        return struct.Struct("".join(self._format))
