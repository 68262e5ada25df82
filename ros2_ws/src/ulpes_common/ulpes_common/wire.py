"""Readers of the per-step messages' wire bytes (CDR), for raw subscriptions (no rclpy).

A typed rclpy subscription converts every message into a Python message object (fixed arrays
become numpy arrays, each field goes through a property setter): 15–25 µs per message here,
several times what the middleware's delivery itself costs. The graph's nodes subscribe with
``raw=True`` and read the few fields they use straight from the serialized bytes with ``struct``
(~1–2 µs). The wire format is unchanged: any ROS 2 publisher of these types is read, whatever
its ``frame_id`` or joint names (strings and sequences are walked, not assumed).

Format: the 4-byte encapsulation header (``00 01 00 00``: plain CDR, little endian; what Fast DDS
sends on x86 and ARM), then the fields with CDR alignment (a value of size n at a multiple of n
from the end of the encapsulation header). A payload that is not a message of the type raises
:class:`WireError` with one of :data:`REASONS`; a node drops it, counts it
(:class:`DropCounts`) and never answers a step with it (:func:`raw_callback`). Nothing else
escapes a reader: any bytes give a view or a WireError.
"""
from __future__ import annotations

import struct
from typing import NamedTuple

_U32 = struct.Struct("<I")
# Encapsulation (its two bytes 00 01 read little-endian: 0x0100), stamp, frame_id length: one
# unpack for what every stamped message starts with.
_HEAD = struct.Struct("<HxxiII")
_CLOCK = struct.Struct("<HxxiI")
_CDR_LE = 0x0100
_D2 = struct.Struct("<2d")
_ASSIST = struct.Struct("<13d")       # cycle_duration .. assist_torque[1]
_INTERACTION = struct.Struct("<12d")  # assist_torque[0] .. movement_capability
_ORIGIN = 4  # CDR alignment counts from the end of the encapsulation header

#: Why a payload is not a message of the type (``WireError.reason``, the nodes' drop counts).
TOO_SHORT = "too_short"        # it ends before the type's fixed fields do
BAD_HEADER = "bad_header"      # its encapsulation is not plain little-endian CDR (00 01)
WRONG_LENGTH = "wrong_length"  # a string or sequence runs past its end, or an arm state
#                                without two values per joint field
OVERSIZED = "oversized"        # more bytes after the message than padding explains
REASONS = (TOO_SHORT, BAD_HEADER, WRONG_LENGTH, OVERSIZED)

#: Bytes a payload may carry after its message's end: DDS pads a payload to a multiple of 4,
#: and rclpy's serialize_message (what a typed Python publisher sends) adds 4 per empty float64[]
#: on top (Fast CDR's size estimate; measured for every JointState layout with up to 3 names).
_TAIL = 8
_TAIL_PER_EMPTY_SEQUENCE = 4
# The fixed part after the header of each fixed-size type, and the most bytes it may take.
_ASSIST_SIZE, _ASSIST_MAX = 104, 104 + _TAIL  # cycle_duration .. assist_torque (13 float64)
_INTERACTION_SIZE, _INTERACTION_MAX = 97, 97 + _TAIL  # 12 float64, command_accepted (bool)
_COMMAND_SIZE, _COMMAND_MAX = 16, 16 + _TAIL  # effort (2 float64)
_CLOCK_MAX = 12 + _TAIL


class WireError(ValueError):
    """Bytes that are not a (little-endian CDR) message of the expected type; ``reason`` is one
    of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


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


def _refuse(data: bytes) -> WireError:
    """The WireError of a payload that failed the quick check of its start: not plain
    little-endian CDR, or too short to hold its fixed start."""
    if len(data) >= 2 and (data[0] != 0 or data[1] != 1):
        return WireError(BAD_HEADER, f"encapsulation {data[:2].hex()} is not plain "
                                     "little-endian CDR (0001)")
    return WireError(TOO_SHORT, f"too short ({len(data)} bytes)")


def _header(data: bytes) -> tuple[int, int]:
    """std_msgs/Header at the start: (stamp ns, offset after frame_id)."""
    if len(data) < 16:
        raise _refuse(data)
    encapsulation, sec, nanosec, n = _HEAD.unpack_from(data)
    if encapsulation != _CDR_LE:
        raise _refuse(data)
    return sec * 1_000_000_000 + nanosec, 16 + n


def _fixed_part(data: bytes, type_name: str, start: int, size: int) -> WireError:
    """Why the ``size`` bytes of fixed fields at ``start`` (after the frame_id) are not the
    payload's last but padding: bytes after them, a frame_id past the end, or too few bytes."""
    left = len(data) - start
    if left > size:
        return WireError(OVERSIZED, f"{type_name}: {left - size} bytes after the message")
    (n,) = _U32.unpack_from(data, 12)
    if 16 + n > len(data):
        return WireError(WRONG_LENGTH, f"{type_name}: frame_id of {n} bytes runs past the end "
                                       f"({len(data)} bytes)")
    return WireError(TOO_SHORT, f"{type_name}: too short ({len(data)} bytes)")


def _doubles(data: bytes, offset: int) -> tuple[tuple, int]:
    """A float64[] sequence at ``offset``: (values, offset after it)."""
    offset = _align(offset, 4)
    (n,) = _U32.unpack_from(data, offset)
    offset = _align(offset + 4, 8) if n else offset + 4
    end = offset + 8 * n
    if end > len(data):
        raise WireError(WRONG_LENGTH, f"a sequence of {n} values runs past the end "
                                      f"({len(data)} bytes)")
    return struct.unpack_from(f"<{n}d", data, offset), end


def clock_ns(data: bytes) -> int:
    """rosgraph_msgs/Clock: the clock value in ns."""
    if 12 <= len(data) <= _CLOCK_MAX:
        encapsulation, sec, nanosec = _CLOCK.unpack_from(data)
        if encapsulation == _CDR_LE:
            return sec * 1_000_000_000 + nanosec
    elif len(data) > _CLOCK_MAX and data[:2] == b"\x00\x01":
        raise WireError(OVERSIZED, f"rosgraph_msgs/Clock: {len(data) - 12} bytes after the "
                                   "message")
    raise _refuse(data)


#: The layouts of the JointStates this process has walked: each publisher sends the same
#: frame_id, joint names and sequence lengths every step (the exo's and the patient's differ, and
#: one reader takes both), so each layout is walked once and later payloads of exactly that
#: layout are read with one compiled struct (checked: the same length, the same frame-and-names
#: bytes and the same three counts; anything else takes the walk). Only payloads that decoded
#: are cached.
_joint_state_layouts: list = []  # (frame-and-names block, payload length, struct, counts)
_MAX_LAYOUTS = 8


def _joint_state_walk(data: bytes) -> JointStateView:
    stamp, o = _header(data)
    if o > len(data):
        raise WireError(WRONG_LENGTH, f"frame_id of {o - 16} bytes runs past the end "
                                      f"({len(data)} bytes)")
    o = _align(o, 4)
    (names,) = _U32.unpack_from(data, o)
    o += 4
    for _ in range(names):  # skip the names (any length)
        o = _align(o, 4)
        (n,) = _U32.unpack_from(data, o)
        o += 4 + n
        if o > len(data):
            raise WireError(WRONG_LENGTH, f"a name of {n} bytes runs past the end "
                                          f"({len(data)} bytes)")
    names_end = o
    fmt, counts = [f"<HxxiI{names_end - 12}x"], []
    sequences = []
    for _ in range(3):
        aligned = _align(o, 4)
        values, end = _doubles(data, o)
        sequences.append(values)
        counts.append(len(values))
        start = end - 8 * len(values)
        fmt.append(f"{aligned - o}xI{start - aligned - 4}x{len(values)}d")
        o = end
    # (payloads between processes, and rclpy's, may carry padding after the end)
    tail = len(data) - o
    if tail > _TAIL + _TAIL_PER_EMPTY_SEQUENCE * counts.count(0):
        raise WireError(OVERSIZED, f"{tail} bytes after the message")
    if len(_joint_state_layouts) >= _MAX_LAYOUTS:
        del _joint_state_layouts[0]
    _joint_state_layouts.append((data[12:names_end], len(data), struct.Struct("".join(fmt)),
                                 tuple(counts)))
    return JointStateView(stamp, *sequences)


def joint_state(data: bytes) -> JointStateView:
    try:
        size = len(data)
        for block, length, layout, (n_pos, n_vel, n_eff) in _joint_state_layouts:
            if size == length and data.startswith(block, 12):
                v = layout.unpack_from(data)
                i = 4 + n_pos
                j = i + 1 + n_vel
                if v[0] == _CDR_LE and v[3] == n_pos and v[i] == n_vel and v[j] == n_eff:
                    return JointStateView(v[1] * 1_000_000_000 + v[2], v[4:i], v[i + 1:j],
                                          v[j + 1:])
        return _joint_state_walk(data)
    except struct.error:  # it ends inside a field
        raise WireError(TOO_SHORT, f"sensor_msgs/JointState: too short ({len(data)} bytes)") \
            from None
    except WireError as exc:
        raise WireError(exc.reason, f"sensor_msgs/JointState: {exc}") from None


#: The counts (positions, velocities, efforts) of an arm's state: two joints.
_ARM = (2, 2, 2)


def arm_state(data: bytes) -> JointStateView:
    """:func:`joint_state` of one of the graph's arms: two positions, velocities and efforts
    (what the controllers index), else ``WRONG_LENGTH``. The per-step path: a payload of a
    cached two-joint layout is read at fixed indices."""
    size = len(data)
    for block, length, layout, counts in _joint_state_layouts:
        if size == length and counts == _ARM and data.startswith(block, 12):
            v = layout.unpack_from(data)
            if v[0] == _CDR_LE and v[3] == 2 and v[6] == 2 and v[9] == 2:
                return JointStateView(v[1] * 1_000_000_000 + v[2], v[4:6], v[7:9], v[10:])
    v = joint_state(data)
    if len(v.position) == len(v.velocity) == len(v.effort) == 2:
        return v
    raise WireError(WRONG_LENGTH, f"sensor_msgs/JointState of {len(v.position)} positions, "
                                  f"{len(v.velocity)} velocities, {len(v.effort)} efforts: an "
                                  "arm state has 2 of each")


def assist_reference(data: bytes) -> AssistReferenceView:
    stamp, o = _header(data)
    o = _align(o, 4)
    a = _align(o + 4, 8)  # cycle (uint32) at o, then the float64s
    if not _ASSIST_SIZE <= len(data) - a <= _ASSIST_MAX:
        raise _fixed_part(data, "ulpes_msgs/AssistReference", a, _ASSIST_SIZE)
    (cycle,) = _U32.unpack_from(data, o)
    v = _ASSIST.unpack_from(data, a)
    return AssistReferenceView(stamp, v[5:7], v[7:9], v[11:13], cycle, v[0], PointView(*v[2:5]))


def interaction(data: bytes) -> InteractionView:
    stamp, o = _header(data)
    a = _align(o, 8)
    if not _INTERACTION_SIZE <= len(data) - a <= _INTERACTION_MAX:
        raise _fixed_part(data, "ulpes_msgs/Interaction", a, _INTERACTION_SIZE)
    v = _INTERACTION.unpack_from(data, a)
    return InteractionView(stamp, v[0:2], v[2:4])


def torque_command(data: bytes) -> TorqueCommandView:
    stamp, o = _header(data)
    a = _align(o, 8)
    if not _COMMAND_SIZE <= len(data) - a <= _COMMAND_MAX:
        raise _fixed_part(data, "ulpes_msgs/JointTorqueCommand", a, _COMMAND_SIZE)
    return TorqueCommandView(stamp, _D2.unpack_from(data, a))


class DropCounts:
    """The payloads a node's raw readers dropped because they do not decode: per reason (every
    one of :data:`REASONS`, zeros included) and per (topic, reason)."""

    __slots__ = ("total", "by_reason", "by_topic")

    def __init__(self):
        self.total = 0
        self.by_reason = dict.fromkeys(REASONS, 0)
        self.by_topic: dict[tuple[str, str], int] = {}

    def add(self, topic: str, reason: str) -> None:
        self.total += 1
        self.by_reason[reason] = self.by_reason.get(reason, 0) + 1
        key = (topic, reason)
        self.by_topic[key] = self.by_topic.get(key, 0) + 1

    def diagnostic_values(self) -> dict[str, int]:
        """``undecodable`` (the total) and ``undecodable.<reason>``: the node's /diagnostics."""
        return {"undecodable": self.total,
                **{f"undecodable.{r}": n for r, n in self.by_reason.items()}}

    def summary(self) -> str:
        """One line: ``3 (/topic: too_short 2, bad_header 1)``."""
        topics: dict[str, list[str]] = {}
        for (topic, reason), n in sorted(self.by_topic.items()):
            topics.setdefault(topic, []).append(f"{reason} {n}")
        return f"{self.total}" + ("" if not topics else " (" + "; ".join(
            f"{t}: {', '.join(r)}" for t, r in topics.items()) + ")")


def raw_callback(node, topic: str, decode, handler, drops: DropCounts | None = None):
    """Subscription callback for ``raw=True``: ``handler(decode(bytes))``. Bytes that do not
    decode are dropped: counted in ``drops`` (per reason) and logged in ``node``'s log (at most
    one line a second), never handed on."""
    def on_bytes(data: bytes) -> None:
        try:
            msg = decode(data)
        except WireError as exc:
            if drops is not None:
                drops.add(topic, exc.reason)
            node.get_logger().error(
                f"dropped a payload on {topic} that does not decode ({exc.reason}: {exc})"
                + (f"; {drops.total} dropped so far" if drops is not None else ""),
                throttle_duration_sec=1.0)
            return
        handler(msg)
    return on_bytes
