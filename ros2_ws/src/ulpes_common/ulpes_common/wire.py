"""Readers of the per-step messages' wire bytes (CDR), for raw subscriptions (no rclpy).

A typed rclpy subscription converts every message into a Python message object (fixed arrays
become numpy arrays, each field goes through a property setter): 15–25 µs per message here,
several times what the middleware's delivery itself costs. The graph's nodes subscribe with
``raw=True`` and read the few fields they use straight from the serialized bytes with ``struct``
(~1–2 µs). The wire format is unchanged: any ROS 2 publisher of these types is read, whatever
its ``frame_id`` or joint names (strings and sequences are walked, not assumed).

Format: the 4-byte encapsulation header (``00 01 00 00``: plain CDR, little endian; what Fast DDS
sends on x86 and ARM), then the fields with CDR alignment (a value of size n at a multiple of n
from the end of the encapsulation header). A payload that is not little-endian CDR or is cut
short raises :class:`WireError`.
"""
from __future__ import annotations

import struct
from typing import NamedTuple

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_D2 = struct.Struct("<2d")
_ASSIST = struct.Struct("<13d")       # cycle_duration .. assist_torque[1]
_INTERACTION = struct.Struct("<12d")  # assist_torque[0] .. movement_capability
_ORIGIN = 4  # CDR alignment counts from the end of the encapsulation header


class WireError(ValueError):
    """Bytes that are not a (little-endian CDR) message of the expected type."""


class JointStateView(NamedTuple):
    """sensor_msgs/JointState: stamp (integer ns) and the per-joint arrays as tuples."""
    stamp_ns: int
    position: tuple
    velocity: tuple
    effort: tuple


class PointView(NamedTuple):
    """geometry_msgs/Point."""
    x: float
    y: float
    z: float


class AssistReferenceView(NamedTuple):
    """ulpes_msgs/AssistReference: the fields the plant (physics, visualisation) and the inner
    loop use."""
    stamp_ns: int
    position: tuple
    velocity: tuple
    assist_torque: tuple
    cycle: int
    cycle_duration: float
    endpoint_desired: PointView


class InteractionView(NamedTuple):
    """ulpes_msgs/Interaction: the fields the outer loop uses."""
    stamp_ns: int
    assist_torque: tuple
    muscle_torque: tuple


class TorqueCommandView(NamedTuple):
    """ulpes_msgs/JointTorqueCommand."""
    stamp_ns: int
    effort: tuple


def _align(offset: int, size: int) -> int:
    return offset + (-(offset - _ORIGIN) % size)


def _header(data: bytes) -> tuple[int, int]:
    """std_msgs/Header at the start: (stamp ns, offset after frame_id)."""
    if len(data) < 16 or data[1] != 1:
        raise WireError("not a little-endian CDR payload" if len(data) >= 16 else "too short")
    sec, nanosec = _STAMP.unpack_from(data, 4)
    (n,) = _U32.unpack_from(data, 12)
    return sec * 1_000_000_000 + nanosec, 16 + n


def _doubles(data: bytes, offset: int) -> tuple[tuple, int]:
    """A float64[] sequence at ``offset``: (values, offset after it)."""
    offset = _align(offset, 4)
    (n,) = _U32.unpack_from(data, offset)
    offset = _align(offset + 4, 8) if n else offset + 4
    end = offset + 8 * n
    if end > len(data):
        raise WireError("sequence runs past the end of the message")
    return struct.unpack_from(f"<{n}d", data, offset), end


def clock_ns(data: bytes) -> int:
    """rosgraph_msgs/Clock: the clock value in ns."""
    if len(data) < 12 or data[1] != 1:
        raise WireError("not a little-endian CDR payload" if len(data) >= 12 else "too short")
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


#: The layouts of the JointStates this process has walked: each publisher sends the same
#: frame_id, joint names and sequence lengths every step (the exo's and the patient's differ, and
#: one reader takes both), so each layout is walked once and later payloads of exactly that
#: layout are read with one compiled struct (checked: the same length, the same frame-and-names
#: bytes and the same three counts; anything else takes the walk).
_joint_state_layouts: list = []  # (frame-and-names block, payload length, struct, counts)
_MAX_LAYOUTS = 8


def _joint_state_walk(data: bytes) -> JointStateView:
    stamp, o = _header(data)
    o = _align(o, 4)
    (names,) = _U32.unpack_from(data, o)
    o += 4
    for _ in range(names):  # skip the names (any length)
        o = _align(o, 4)
        (n,) = _U32.unpack_from(data, o)
        o += 4 + n
    names_end = o
    fmt, counts = [f"<4xiI{names_end - 12}x"], []
    sequences = []
    for _ in range(3):
        aligned = _align(o, 4)
        values, end = _doubles(data, o)
        sequences.append(values)
        counts.append(len(values))
        start = end - 8 * len(values)
        fmt.append(f"{aligned - o}xI{start - aligned - 4}x{len(values)}d")
        o = end
    if o <= len(data):  # (payloads between processes may carry padding after the end)
        if len(_joint_state_layouts) >= _MAX_LAYOUTS:
            del _joint_state_layouts[0]
        _joint_state_layouts.append((data[12:names_end], len(data), struct.Struct("".join(fmt)),
                                     tuple(counts)))
    return JointStateView(stamp, *sequences)


def joint_state(data: bytes) -> JointStateView:
    try:
        if len(data) > 1 and data[1] == 1:
            size = len(data)
            for block, length, layout, (n_pos, n_vel, n_eff) in _joint_state_layouts:
                if size == length and data.startswith(block, 12):
                    v = layout.unpack_from(data)
                    i = 3 + n_pos
                    j = i + 1 + n_vel
                    if v[2] == n_pos and v[i] == n_vel and v[j] == n_eff:
                        return JointStateView(v[0] * 1_000_000_000 + v[1], v[3:i], v[i + 1:j],
                                              v[j + 1:])
        return _joint_state_walk(data)
    except struct.error as exc:
        raise WireError(f"sensor_msgs/JointState: {exc}") from None


def assist_reference(data: bytes) -> AssistReferenceView:
    try:
        stamp, o = _header(data)
        o = _align(o, 4)
        (cycle,) = _U32.unpack_from(data, o)
        v = _ASSIST.unpack_from(data, _align(o + 4, 8))  # then the float64s
    except struct.error as exc:
        raise WireError(f"ulpes_msgs/AssistReference: {exc}") from None
    return AssistReferenceView(stamp, v[5:7], v[7:9], v[11:13], cycle, v[0], PointView(*v[2:5]))


def interaction(data: bytes) -> InteractionView:
    try:
        stamp, o = _header(data)
        v = _INTERACTION.unpack_from(data, _align(o, 8))
    except struct.error as exc:
        raise WireError(f"ulpes_msgs/Interaction: {exc}") from None
    return InteractionView(stamp, v[0:2], v[2:4])


def torque_command(data: bytes) -> TorqueCommandView:
    try:
        stamp, o = _header(data)
        effort = _D2.unpack_from(data, _align(o, 8))
    except struct.error as exc:
        raise WireError(f"ulpes_msgs/JointTorqueCommand: {exc}") from None
    return TorqueCommandView(stamp, effort)


def raw_callback(node, topic: str, decode, handler):
    """Subscription callback for ``raw=True``: ``handler(decode(bytes))``; bytes that do not
    decode are dropped with an error in ``node``'s log (at most one a second)."""
    def on_bytes(data: bytes) -> None:
        try:
            msg = decode(data)
        except WireError as exc:
            node.get_logger().error(f"dropped a message on {topic}: {exc}",
                                    throttle_duration_sec=1.0)
            return
        handler(msg)
    return on_bytes
