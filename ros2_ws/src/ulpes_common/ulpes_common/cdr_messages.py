"""The graph's per-step messages as exact CDR wire bytes, for ``publisher.publish(bytes)``.

``Publisher.publish(msg)`` converts a Python message object to C before serialising it, and a
node refills that object first: 3–16 µs a message here, ~60 µs a step (``scripts/bench_cdr.py``;
~9 % of the one-process graph); ``publish(bytes)`` hands the bytes to the middleware as they are.
Each encoder here compiles its message's layout once (:class:`~ulpes_common.cdr.CdrLayout`:
strings, sequence lengths and padding fixed), so an encode is one ``divmod`` and one
``struct.pack`` (0.2–0.7 µs); the bytes are what Fast DDS sends for the same message (XCDR1 little
endian, encapsulation ``00 01 00 00``), except that padding is zero where rclpy leaves
uninitialised memory. :mod:`ulpes_common.wire` reads them back.

Arguments: stamps in integer nanoseconds (``sec, nanosec = divmod(ns, 10**9)``: a stamp outside
int32 seconds raises ``struct.error``); a fixed array (``float64[2]``, ``bool[2]``) or a Point
as a tuple of exactly that many values (another length raises ``ValueError``); floats are written
bit for bit (NaN payloads, ±Inf, -0.0); booleans as one byte 0/1 (any truthy value is 1).

Hot path: make the encoder once (``JointStateEncoder(names)``, ``InteractionEncoder()``, ...) and
call its ``encode`` per step. An encoder's strings are fixed; a message whose strings or lengths
change per call has a general function (:func:`encode_joint_state`,
:func:`encode_inner_loop_state`, :func:`encode_cycle_report`) that picks a cached encoder.
"""
from __future__ import annotations

import functools
from collections.abc import Sequence

from .cdr import CdrLayout

_NS_PER_S = 1_000_000_000
_CACHED_LAYOUTS = 64  # per general function: strings and lengths seen (a graph uses one or two)


def _header_layout(frame_id: str) -> CdrLayout:
    """std_msgs/msg/Header: builtin_interfaces/Time stamp (int32 sec, uint32 nanosec), then
    string frame_id (fixed with the layout)."""
    layout = CdrLayout()
    layout.values("i")
    layout.values("I")
    layout.string_constant(frame_id)
    return layout


def _compile_clock():
    layout = CdrLayout()
    layout.values("i")
    layout.values("I")
    pack = layout.compile().pack
    return functools.partial(pack, *layout.constants)


_pack_clock = _compile_clock()


def encode_clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/msg/Clock: ``builtin_interfaces/Time clock`` (12 bytes)."""
    sec, nanosec = divmod(stamp_ns, _NS_PER_S)
    return _pack_clock(sec, nanosec)


class JointStateEncoder:
    """sensor_msgs/msg/JointState with fixed joint names, ``frame_id`` and sequence lengths.

    Definition: ``std_msgs/Header header; string[] name; float64[] position; float64[] velocity;
    float64[] effort``. ``lengths`` = (len(position), len(velocity), len(effort)), by default one
    value per name each; a sequence of another length makes :meth:`encode` raise
    ``struct.error``.
    """

    __slots__ = ("names", "frame_id", "lengths", "size", "_pack", "_encapsulation",
                 "_header_names", "_velocity_count", "_effort_count")

    def __init__(self, names: Sequence[str], frame_id: str = "",
                 lengths: tuple[int, int, int] | None = None):
        self.names, self.frame_id = tuple(names), frame_id
        self.lengths = (len(self.names),) * 3 if lengths is None else tuple(lengths)
        layout = _header_layout(frame_id)
        layout.u32_constant(len(self.names))
        for name in self.names:
            layout.string_constant(name)
        for count in self.lengths:
            layout.u32_constant(count)
            layout.values("d", count)
        compiled = layout.compile()
        self.size, self._pack = compiled.size, compiled.pack
        # constants: encapsulation | frame_id, names, len(position) | len(velocity) | len(effort)
        (self._encapsulation, self._header_names, self._velocity_count,
         self._effort_count) = layout.constants

    def encode(self, stamp_ns: int, position: Sequence[float], velocity: Sequence[float],
               effort: Sequence[float]) -> bytes:
        """The message stamped ``stamp_ns`` with these joint values (``self.size`` bytes)."""
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        return self._pack(self._encapsulation, sec, nanosec, self._header_names, *position,
                          self._velocity_count, *velocity, self._effort_count, *effort)


@functools.lru_cache(maxsize=_CACHED_LAYOUTS)
def _joint_state_encoder(names: tuple, frame_id: str, lengths: tuple) -> JointStateEncoder:
    return JointStateEncoder(names, frame_id, lengths)


def encode_joint_state(stamp_ns: int, name: Sequence[str], position: Sequence[float],
                       velocity: Sequence[float], effort: Sequence[float],
                       frame_id: str = "") -> bytes:
    """sensor_msgs/msg/JointState of any names and lengths (including empty): the general form of
    :class:`JointStateEncoder` (one cached encoder per names, frame_id and lengths)."""
    encoder = _joint_state_encoder(tuple(name), frame_id,
                                   (len(position), len(velocity), len(effort)))
    return encoder.encode(stamp_ns, position, velocity, effort)


class InteractionEncoder:
    """ulpes_msgs/msg/Interaction (ros2_ws/src/ulpes_msgs/msg/Interaction.msg): ``std_msgs/Header
    header; float64[2] assist_torque, muscle_torque, tremor_torque; geometry_msgs/Point endpoint;
    float64[2] motor_torque; float64 movement_capability; bool command_accepted``."""

    __slots__ = ("frame_id", "size", "_pack", "_encapsulation", "_frame")

    def __init__(self, frame_id: str = ""):
        layout = _header_layout(frame_id)
        layout.values("d", 12)  # assist_torque .. movement_capability
        layout.values("?")
        compiled = layout.compile()
        self.frame_id, self.size, self._pack = frame_id, compiled.size, compiled.pack
        self._encapsulation, self._frame = layout.constants

    def encode(self, stamp_ns: int, assist_torque, muscle_torque, tremor_torque, endpoint,
               motor_torque, movement_capability: float, command_accepted: bool) -> bytes:
        """Per-joint arguments are pairs, ``endpoint`` is (x, y, z)."""
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        a0, a1 = assist_torque
        m0, m1 = muscle_torque
        t0, t1 = tremor_torque
        x, y, z = endpoint
        q0, q1 = motor_torque
        return self._pack(self._encapsulation, sec, nanosec, self._frame, a0, a1, m0, m1, t0, t1,
                          x, y, z, q0, q1, movement_capability, command_accepted)


class AssistReferenceEncoder:
    """ulpes_msgs/msg/AssistReference (ros2_ws/src/ulpes_msgs/msg/AssistReference.msg):
    ``std_msgs/Header header; uint32 cycle; float64 cycle_duration, cycle_time;
    geometry_msgs/Point endpoint_desired; float64[2] position, velocity, acceleration,
    assist_torque``."""

    __slots__ = ("frame_id", "size", "_pack", "_encapsulation", "_frame")

    def __init__(self, frame_id: str = ""):
        layout = _header_layout(frame_id)
        layout.values("I")      # cycle
        layout.values("d", 13)  # cycle_duration .. assist_torque
        compiled = layout.compile()
        self.frame_id, self.size, self._pack = frame_id, compiled.size, compiled.pack
        self._encapsulation, self._frame = layout.constants

    def encode(self, stamp_ns: int, cycle: int, cycle_duration: float, cycle_time: float,
               endpoint_desired, position, velocity, acceleration, assist_torque) -> bytes:
        """``endpoint_desired`` is (x, y, z), the per-joint arguments pairs; ``cycle`` a uint32."""
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        x, y, z = endpoint_desired
        p0, p1 = position
        v0, v1 = velocity
        a0, a1 = acceleration
        t0, t1 = assist_torque
        return self._pack(self._encapsulation, sec, nanosec, self._frame, cycle, cycle_duration,
                          cycle_time, x, y, z, p0, p1, v0, v1, a0, a1, t0, t1)


class JointTorqueCommandEncoder:
    """ulpes_msgs/msg/JointTorqueCommand (ros2_ws/src/ulpes_msgs/msg/JointTorqueCommand.msg):
    ``std_msgs/Header header; float64[2] effort``."""

    __slots__ = ("frame_id", "size", "_pack", "_encapsulation", "_frame")

    def __init__(self, frame_id: str = ""):
        layout = _header_layout(frame_id)
        layout.values("d", 2)
        compiled = layout.compile()
        self.frame_id, self.size, self._pack = frame_id, compiled.size, compiled.pack
        self._encapsulation, self._frame = layout.constants

    def encode(self, stamp_ns: int, effort) -> bytes:
        """``effort`` is a pair."""
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        e0, e1 = effort
        return self._pack(self._encapsulation, sec, nanosec, self._frame, e0, e1)


class InnerLoopStateEncoder:
    """ulpes_msgs/msg/InnerLoopState (ros2_ws/src/ulpes_msgs/msg/InnerLoopState.msg) with a fixed
    ``law`` name: ``std_msgs/Header header; string law; float64[2] reference_position,
    reference_velocity, reference_acceleration, tracking_error, funnel_lower, funnel_upper;
    float64 shifting; float64[2] auxiliary, lumped_estimate, adaptive_estimate,
    torque_unsaturated, torque_saturated; bool[2] funnel_violation``."""

    __slots__ = ("law", "frame_id", "size", "_pack", "_encapsulation", "_frame_law")

    def __init__(self, law: str, frame_id: str = ""):
        layout = _header_layout(frame_id)
        layout.string_constant(law)
        layout.values("d", 23)  # reference_position .. torque_saturated
        layout.values("?", 2)   # funnel_violation
        compiled = layout.compile()
        self.law, self.frame_id, self.size, self._pack = law, frame_id, compiled.size, compiled.pack
        self._encapsulation, self._frame_law = layout.constants

    def encode(self, stamp_ns: int, reference_position, reference_velocity,
               reference_acceleration, tracking_error, funnel_lower, funnel_upper,
               shifting: float, auxiliary, lumped_estimate, adaptive_estimate,
               torque_unsaturated, torque_saturated, funnel_violation) -> bytes:
        """Every argument but ``shifting`` is a pair (``funnel_violation`` of booleans)."""
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        rp0, rp1 = reference_position
        rv0, rv1 = reference_velocity
        ra0, ra1 = reference_acceleration
        e0, e1 = tracking_error
        fl0, fl1 = funnel_lower
        fu0, fu1 = funnel_upper
        q0, q1 = auxiliary
        f0, f1 = lumped_estimate
        z0, z1 = adaptive_estimate
        tu0, tu1 = torque_unsaturated
        ts0, ts1 = torque_saturated
        v0, v1 = funnel_violation
        return self._pack(self._encapsulation, sec, nanosec, self._frame_law, rp0, rp1, rv0, rv1,
                          ra0, ra1, e0, e1, fl0, fl1, fu0, fu1, shifting, q0, q1, f0, f1, z0, z1,
                          tu0, tu1, ts0, ts1, v0, v1)


@functools.lru_cache(maxsize=_CACHED_LAYOUTS)
def _inner_loop_state_encoder(law: str, frame_id: str) -> InnerLoopStateEncoder:
    return InnerLoopStateEncoder(law, frame_id)


def encode_inner_loop_state(stamp_ns: int, law: str, *fields, frame_id: str = "") -> bytes:
    """ulpes_msgs/msg/InnerLoopState with any ``law``: ``fields`` are those of
    :meth:`InnerLoopStateEncoder.encode` after the stamp (one cached encoder per law)."""
    return _inner_loop_state_encoder(law, frame_id).encode(stamp_ns, *fields)


class CycleReportEncoder:
    """ulpes_msgs/msg/CycleReport (ros2_ws/src/ulpes_msgs/msg/CycleReport.msg) with a fixed
    ``mean_assist_definition``: ``std_msgs/Header header; uint32 cycle; float64 start_time,
    duration, mean_assist; string mean_assist_definition; float64 next_duration``."""

    __slots__ = ("mean_assist_definition", "frame_id", "size", "_pack", "_encapsulation",
                 "_frame", "_definition")

    def __init__(self, mean_assist_definition: str, frame_id: str = ""):
        layout = _header_layout(frame_id)
        layout.values("I")     # cycle
        layout.values("d", 3)  # start_time, duration, mean_assist
        layout.string_constant(mean_assist_definition)
        layout.values("d")     # next_duration
        compiled = layout.compile()
        self.mean_assist_definition, self.frame_id = mean_assist_definition, frame_id
        self.size, self._pack = compiled.size, compiled.pack
        self._encapsulation, self._frame, self._definition = layout.constants

    def encode(self, stamp_ns: int, cycle: int, start_time: float, duration: float,
               mean_assist: float, next_duration: float) -> bytes:
        """The report stamped ``stamp_ns``; ``cycle`` is a uint32."""
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        return self._pack(self._encapsulation, sec, nanosec, self._frame, cycle, start_time,
                          duration, mean_assist, self._definition, next_duration)


@functools.lru_cache(maxsize=_CACHED_LAYOUTS)
def _cycle_report_encoder(definition: str, frame_id: str) -> CycleReportEncoder:
    return CycleReportEncoder(definition, frame_id)


def encode_cycle_report(stamp_ns: int, cycle: int, start_time: float, duration: float,
                        mean_assist: float, mean_assist_definition: str, next_duration: float,
                        frame_id: str = "") -> bytes:
    """ulpes_msgs/msg/CycleReport, fields in message order (one cached encoder per definition)."""
    return _cycle_report_encoder(mean_assist_definition, frame_id).encode(
        stamp_ns, cycle, start_time, duration, mean_assist, next_duration)


class TFMessageEncoder:
    """tf2_msgs/msg/TFMessage with fixed frames: ``geometry_msgs/TransformStamped[] transforms``,
    each ``std_msgs/Header header; string child_frame_id; geometry_msgs/Transform transform``
    (translation x, y, z; rotation x, y, z, w). ``frames`` = ((parent, child), ...), in order;
    every transform is stamped with the one ``stamp_ns`` of :meth:`encode`."""

    __slots__ = ("frames", "size", "_pack", "_constants")

    def __init__(self, frames: Sequence[tuple[str, str]]):
        self.frames = tuple((str(p), str(c)) for p, c in frames)
        layout = CdrLayout()
        layout.u32_constant(len(self.frames))
        for parent, child in self.frames:
            layout.values("i")
            layout.values("I")
            layout.string_constant(parent)
            layout.string_constant(child)
            layout.values("d", 7)
        compiled = layout.compile()
        self.size, self._pack = compiled.size, compiled.pack
        # encapsulation + count | per transform: its two frame strings (+ padding)
        self._constants = layout.constants

    def encode(self, stamp_ns: int, transforms: Sequence[tuple]) -> bytes:
        """``transforms``: per frame, ((x, y, z), (qx, qy, qz, qw)), in the order of ``frames``."""
        if len(transforms) != len(self.frames):
            raise ValueError(f"{len(transforms)} transforms for {len(self.frames)} frames")
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        constants = self._constants
        args = [constants[0]]
        for k, (translation, rotation) in enumerate(transforms, start=1):
            args += (sec, nanosec, constants[k], *translation, *rotation)
        return self._pack(*args)
