"""visualization_msgs/msg/MarkerArray as CDR wire bytes, built without rclpy (see ``cdr``).

Used by the plant's markers and the outer loop's path: ``publisher.publish(encode_marker_array(
[...], stamp_ns))`` on a MarkerArray publisher. Only what a display needs is settable; the rest
is zero/empty (action ADD, lifetime 0 = until replaced, no texture or mesh).
"""
from __future__ import annotations

import functools
import struct
from collections.abc import Sequence

from .cdr import _U32, CdrWriter, _string_bytes

WORLD_FRAME = "world"
_IDENTITY = (0.0, 0.0, 0.0, 1.0)

#: visualization_msgs/Marker type and action constants used here.
SPHERE, CYLINDER, LINE_STRIP, LINE_LIST, TEXT_VIEW_FACING = 2, 3, 4, 5, 9
ADD = 0


class MarkerSpec:
    """The fields of a visualization_msgs/Marker that we set (the rest: zero / empty)."""

    __slots__ = ("ns", "id", "type", "frame_id", "position", "orientation", "scale", "color",
                 "points", "colors", "text")

    def __init__(self, ns: str, id: int, type: int, scale, color=(1.0, 1.0, 1.0, 1.0),
                 frame_id: str = WORLD_FRAME):
        self.ns, self.id, self.type, self.frame_id = ns, id, type, frame_id
        self.position = (0.0, 0.0, 0.0)
        self.orientation = _IDENTITY
        self.scale, self.color = tuple(scale), tuple(color)
        self.points: list = []   # (x, y, z)
        self.colors: list = []   # (r, g, b, a) per point, or empty
        self.text = ""




def _aligned_run(*fields) -> bytes:
    """The bytes of fields that need at most 4-byte alignment, written from a 4-aligned offset
    (then the same wherever such an offset is)."""
    w = CdrWriter()
    for name, *args in fields:
        getattr(w, name)(*args)
    return w.bytes()[4:]


#: Constant runs of every marker: texture_resource "", texture (header stamp 0 and frame "",
#: format "", data []), uv_coordinates [] ...
_TEXTURE_TO_UV = _aligned_run(("string", ""), ("time", 0, 0), ("string", ""), ("string", ""),
                              ("octets", b""), ("u32", 0))
#: ... after the text: mesh_resource "", mesh_file (filename "", data []), mesh_use_embedded_
#: materials false ...
_MESH_TO_END = _aligned_run(("string", ""), ("string", ""), ("octets", b""), ("boolean", False))
#: ... and after the colour: lifetime 0, frame_locked false.
_LIFETIME_LOCKED = _aligned_run(("time", 0, 0), ("boolean", False))
_ZEROS = bytes(8)
_HEAD = struct.Struct("<iI")
_IDS = struct.Struct("<3i")
_POSE_SCALE = struct.Struct("<10d")
_COLOR = struct.Struct("<4f")


@functools.lru_cache(maxsize=256)
def _string(s: str) -> bytes:
    return _string_bytes(s)


def encode_marker_array(markers: Sequence[MarkerSpec], stamp_ns: int) -> bytes:
    """CDR bytes of a visualization_msgs/msg/MarkerArray (action ADD, lifetime 0 = forever,
    every header stamped ``stamp_ns``). One pass over a bytearray with the constant runs
    precomputed (the plant sends one every visual frame: a field-by-field writer cost ~6× more);
    the bytes are what :class:`~ulpes_common.cdr.CdrWriter` writes field by field."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    head = _HEAD.pack(sec, nsec)
    buf = bytearray(b"\x00\x01\x00\x00")
    buf += _U32.pack(len(markers))
    for m in markers:
        pad = -len(buf) % 4  # alignment counts from the payload start (4 bytes in): same mod 4
        if pad:
            buf += _ZEROS[:pad]
        buf += head
        buf += _string(m.frame_id)
        pad = -len(buf) % 4
        if pad:
            buf += _ZEROS[:pad]
        buf += _string(m.ns)
        pad = -len(buf) % 4
        if pad:
            buf += _ZEROS[:pad]
        buf += _IDS.pack(m.id, m.type, ADD)
        pad = -(len(buf) - 4) % 8
        if pad:
            buf += _ZEROS[:pad]
        buf += _POSE_SCALE.pack(*m.position, *m.orientation, *m.scale)
        buf += _COLOR.pack(*m.color)
        buf += _LIFETIME_LOCKED
        pad = -len(buf) % 4
        if pad:
            buf += _ZEROS[:pad]
        points = m.points
        buf += _U32.pack(len(points))
        if points:
            pad = -(len(buf) - 4) % 8
            if pad:
                buf += _ZEROS[:pad]
            buf += struct.pack(f"<{3 * len(points)}d", *[c for p in points for c in p])
        # after float64s or a uint32 the offset is 4-aligned
        colors = m.colors
        buf += _U32.pack(len(colors))
        if colors:
            buf += struct.pack(f"<{4 * len(colors)}f", *[c for rgba in colors for c in rgba])
        buf += _TEXTURE_TO_UV
        buf += _string(m.text) if len(m.text) < 64 else _string_bytes(m.text)
        pad = -len(buf) % 4
        if pad:
            buf += _ZEROS[:pad]
        buf += _MESH_TO_END
    return bytes(buf)
