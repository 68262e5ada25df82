"""visualization_msgs/msg/MarkerArray as CDR wire bytes, built without rclpy (see ``cdr``).

Used by the plant's markers and the outer loop's path: ``publisher.publish(encode_marker_array(
[...], stamp_ns))`` on a MarkerArray publisher. Only what a display needs is settable; the rest
is zero/empty (action ADD, lifetime 0 = until replaced, no texture or mesh).
"""
from __future__ import annotations

from collections.abc import Sequence

from .cdr import CdrWriter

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


def encode_marker_array(markers: Sequence[MarkerSpec], stamp_ns: int) -> bytes:
    """CDR bytes of a visualization_msgs/msg/MarkerArray (action ADD, lifetime 0 = forever,
    every header stamped ``stamp_ns``)."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    w = CdrWriter()
    w.u32(len(markers))
    for m in markers:
        w.time(sec, nsec)
        w.string(m.frame_id)
        w.string(m.ns)
        w.i32(m.id)
        w.i32(m.type)
        w.i32(ADD)
        w.f64s(*m.position, *m.orientation, *m.scale)
        w.f32s(*m.color)
        w.time(0, 0)               # lifetime
        w.boolean(False)           # frame_locked
        w.u32(len(m.points))
        if m.points:
            w.f64_records([c for p in m.points for c in p])
        w.u32(len(m.colors))
        if m.colors:
            w.f32s(*[c for rgba in m.colors for c in rgba])
        w.string("")               # texture_resource
        w.time(0, 0)               # texture: sensor_msgs/CompressedImage (header, format, data)
        w.string("")
        w.string("")
        w.octets(b"")
        w.u32(0)                   # uv_coordinates
        w.string(m.text)
        w.string("")               # mesh_resource
        w.string("")               # mesh_file: filename, data
        w.octets(b"")
        w.boolean(False)           # mesh_use_embedded_materials
    return w.bytes()
