"""A minimal CDR (XCDR1, little-endian) writer for building ROS 2 messages as wire bytes (no rclpy).

rclpy's message conversion costs ~10 µs per nested message (a MarkerArray of a few markers and a
100-point line: ~130 µs); ``publisher.publish(bytes)`` of the same payload built here costs a few
µs and gives the exact bytes (rclpy's serializer leaves uninitialised padding: docs/environment.md,
"Recording gotchas"), so recordings stay byte-exact.
Alignment is relative to the payload start (after the 4-byte encapsulation header), as in Fast
DDS's CDR: each primitive aligned to its size, 8 at most.
"""
from __future__ import annotations

import struct

_ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_I32x2 = struct.Struct("<iI")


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
        data = s.encode()
        self.u32(len(data) + 1)
        self._buf += data
        self._buf.append(0)

    def octets(self, data: bytes) -> None:
        """uint8[] / byte[] sequence."""
        self.u32(len(data))
        self._buf += data

    def bytes(self) -> bytes:
        return bytes(self._buf)
