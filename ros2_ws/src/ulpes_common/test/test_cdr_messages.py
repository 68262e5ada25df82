"""ulpes_common.cdr_messages writes, byte for byte, what rclpy serialises for the same message.

The reference is rclpy's own serializer, with two quirks it has (seen with rclpy 7.1.6 / Fast CDR
2 here) that the comparison allows for and nothing else:

* alignment padding is skipped, not written: those bytes are whatever the buffer held (often
  zero, sometimes leftovers, e.g. of an earlier message; a typed publisher sends them too).
  Every byte where rclpy's output differs from ours must be zero in ours and be ignored by
  rclpy's deserializer (set to 0xA5, the message reads back the same): padding, not content.
* ``serialize_message`` sizes its buffer with Fast CDR's size calculator, which aligns the
  elements of a float64[] to 8 even when the sequence is empty (the serializer does not), and
  returns the whole buffer: 0–4 uninitialised bytes more per empty float64[], so up to 12 for a
  JointState (:func:`_rclpy_joint_state_size`); a message without sequences comes out exact.
  What a subscriber receives is exact: the integration test compares wire bytes, length
  included.
"""
from __future__ import annotations

import array
import math
import random
import struct
import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ulpes_common import cdr_messages as cm
from ulpes_common import wire
from ulpes_msgs.msg import (
    AssistReference,
    CycleReport,
    InnerLoopState,
    Interaction,
    JointTorqueCommand,
)

N = 300  # random messages per type
NS = 1_000_000_000
INT32_MAX, UINT32_MAX = 2**31 - 1, 2**32 - 1
EDGE_STAMPS = (0, 1, NS - 1, NS, INT32_MAX * NS + NS - 1, -(2**31) * NS, -1)
SPECIAL_FLOATS = (math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324, 1e-310,
                  2.2250738585072014e-308, 1.7976931348623157e308, -1.7976931348623157e308,
                  1e300, -1e-300, 1.0, -1.0,
                  struct.unpack("<d", struct.pack("<Q", 0x7FF8_0000_DEAD_BEEF))[0],  # NaN payload
                  struct.unpack("<d", struct.pack("<Q", 0xFFF0_0000_0000_0001))[0])  # signalling
STRINGS = ("", "a", "ab", "abc", "abcd", "base_link", "ünïcødé", "关节", "🦾 arm", "x" * 257)


def _float(rng: random.Random) -> float:
    pick = rng.random()
    if pick < 0.3:
        return rng.choice(SPECIAL_FLOATS)
    if pick < 0.6:  # any bit pattern: every exponent, NaN payloads, subnormals
        return struct.unpack("<d", rng.getrandbits(64).to_bytes(8, "little"))[0]
    return rng.uniform(-10.0, 10.0)


def _pair(rng):
    return (_float(rng), _float(rng))


def _string(rng: random.Random) -> str:
    if rng.random() < 0.5:
        return rng.choice(STRINGS)
    return "".join(rng.choice("abcXYZ_0é关🦾") for _ in range(rng.randrange(0, 12)))


def _stamp(rng: random.Random) -> int:
    if rng.random() < 0.3:
        return rng.choice(EDGE_STAMPS)
    return rng.randrange(-(2**31) * NS, 2**31 * NS)


def _set_stamp(stamp, ns: int) -> None:
    stamp.sec, stamp.nanosec = divmod(ns, NS)


def _canonical(value):
    """A message as nested tuples with floats as their bits (NaN == NaN, -0.0 != 0.0)."""
    if hasattr(value, "get_fields_and_field_types"):
        return tuple((f, _canonical(getattr(value, f))) for f in value.get_fields_and_field_types())
    if isinstance(value, float):
        return struct.pack("<d", value)
    if isinstance(value, np.ndarray):
        return value.dtype.str, value.tobytes()
    if isinstance(value, array.array):
        return value.typecode, value.tobytes()
    if isinstance(value, list | tuple):
        return tuple(_canonical(v) for v in value)
    return value


def _bits(values) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


def assert_same_message(ours: bytes, msg, reference: bytes, extra: int = 0) -> None:
    """``ours`` is ``reference`` but for rclpy's uninitialised padding; it reads back as ``msg``."""
    kind = type(msg)
    assert ours[:4] == b"\x00\x01\x00\x00"
    assert len(reference) == len(ours) + extra
    differ = [i for i in range(len(ours)) if ours[i] != reference[i]]
    assert all(ours[i] == 0 for i in differ), f"content differs at {differ}"
    assert _canonical(deserialize_message(ours, kind)) == _canonical(msg)
    if differ:  # padding: rclpy's reader skips it
        poked = bytearray(ours)
        for i in differ:
            poked[i] = 0xA5
        assert _canonical(deserialize_message(bytes(poked), kind)) == _canonical(msg)


def _rclpy_joint_state_size(frame_id: str, names, lengths) -> int:
    """len(serialize_message(JointState)): Fast CDR's size calculator, which aligns a float64[]'s
    elements to 8 even when it is empty (the serializer does not)."""
    def align(offset, n):
        return offset + -offset % n
    o = 8  # stamp
    o = align(o, 4) + 4 + len(frame_id.encode()) + 1
    o = align(o, 4) + 4  # number of names
    for name in names:
        o = align(o, 4) + 4 + len(name.encode()) + 1
    for count in lengths:
        o = align(align(o, 4) + 4, 8) + 8 * count
    return 4 + o


# ----- rosgraph_msgs/Clock -----------------------------------------------------------------------
def test_clock_matches_rclpy():
    rng = random.Random(1801)
    for ns in [*EDGE_STAMPS, *(_stamp(rng) for _ in range(N))]:
        msg = Clock()
        _set_stamp(msg.clock, ns)
        ours = cm.encode_clock(ns)
        assert len(ours) == 12
        assert_same_message(ours, msg, serialize_message(msg))


@pytest.mark.parametrize("ns", [(INT32_MAX + 1) * NS, -(2**31 + 1) * NS + NS - 1])
def test_a_stamp_beyond_int32_seconds_raises(ns):
    with pytest.raises(struct.error):
        cm.encode_clock(ns)
    with pytest.raises(struct.error):
        cm.JointTorqueCommandEncoder().encode(ns, (0.0, 0.0))


# ----- sensor_msgs/JointState --------------------------------------------------------------------
def _joint_state(ns, frame_id, names, position, velocity, effort) -> JointState:
    msg = JointState(name=list(names), position=list(position), velocity=list(velocity),
                     effort=list(effort))
    _set_stamp(msg.header.stamp, ns)
    msg.header.frame_id = frame_id
    return msg


def _check_joint_state(ours, ns, frame_id, names, position, velocity, effort):
    msg = _joint_state(ns, frame_id, names, position, velocity, effort)
    lengths = (len(position), len(velocity), len(effort))
    reference = serialize_message(msg)
    assert len(reference) == _rclpy_joint_state_size(frame_id, names, lengths)
    assert_same_message(ours, msg, reference, extra=len(reference) - len(ours))
    view = wire.joint_state(ours)
    assert view.stamp_ns == ns
    assert [_bits(v) for v in view[1:]] == [_bits(position), _bits(velocity), _bits(effort)]


def test_joint_state_encoder_for_the_graphs_joints():
    rng = random.Random(1802)
    names = ("exo_shoulder", "exo_elbow")
    encoder = cm.JointStateEncoder(names)
    for i in range(N):
        ns = EDGE_STAMPS[i] if i < len(EDGE_STAMPS) else _stamp(rng)
        values = _pair(rng), _pair(rng), _pair(rng)
        ours = encoder.encode(ns, *values)
        assert len(ours) == encoder.size
        _check_joint_state(ours, ns, "", names, *values)


def test_joint_state_of_any_names_lengths_and_frame():
    rng = random.Random(1803)

    def sequence(n_names):
        n = rng.choice((0, n_names, n_names, rng.randrange(0, 6), 100))
        return tuple(_float(rng) for _ in range(n))

    for i in range(N):
        names = tuple(_string(rng) for _ in range(rng.choice((0, 1, 2, 3, 5))))
        frame_id = _string(rng)
        ns = _stamp(rng)
        values = sequence(len(names)), sequence(len(names)), sequence(len(names))
        if i % 2:
            ours = cm.encode_joint_state(ns, names, *values, frame_id=frame_id)
        else:
            lengths = tuple(len(v) for v in values)
            ours = cm.JointStateEncoder(names, frame_id, lengths).encode(ns, *values)
        _check_joint_state(ours, ns, frame_id, names, *values)


def test_joint_state_all_empty_and_long():
    _check_joint_state(cm.encode_joint_state(0, (), (), (), ()), 0, "", (), (), (), ())
    names = tuple(f"joint_{i}" for i in range(40))
    values = tuple(tuple(float(i * k) for i in range(40)) for k in (1, -2, 3))
    _check_joint_state(cm.encode_joint_state(5, names, *values, frame_id="x" * 1000), 5,
                       "x" * 1000, names, *values)


def test_joint_state_reader_after_a_layout_is_cached():
    # The reader compiles the layout of the last payload it walked; a payload of the same length
    # and names but other sequence lengths, one with padding after it, or another frame must not
    # be read with it.
    names = ("a", "b")
    layouts = [((1.0, 2.0), (3.0, 4.0), (5.0, 6.0)), ((1.0, 2.0, 3.0), (4.0,), (5.0, 6.0)),
               ((), (1.0, 2.0, 3.0, 4.0), (5.0, 6.0)), ((1.0, 2.0), (3.0, 4.0), (5.0, 6.0))]
    payloads = [cm.encode_joint_state(7 + i, names, *v) for i, v in enumerate(layouts)]
    assert len({len(p) for p in payloads}) == 1
    for _ in range(2):
        for i, (payload, values) in enumerate(zip(payloads, layouts, strict=True)):
            for data in (payload, payload + b"\0\0\0\0"):  # as from another process
                view = wire.joint_state(data)
                assert (view.stamp_ns, *view[1:]) == (7 + i, *values)
    # Two publishers' layouts in turn (the inner loop reads the exo's and the patient's).
    exo = cm.encode_joint_state(3, ("exo_a", "exo_b"), *layouts[0])
    patient = cm.encode_joint_state(4, ("patient_a", "patient_b"), *layouts[1])
    for _ in range(3):
        assert wire.joint_state(exo)[:2] == (3, layouts[0][0])
        assert wire.joint_state(patient)[:2] == (4, layouts[1][0])
    other = cm.encode_joint_state(9, names, *layouts[0], frame_id="f")
    assert wire.joint_state(other).stamp_ns == 9
    assert wire.joint_state(payloads[0]).position == (1.0, 2.0)
    with pytest.raises(wire.WireError):
        wire.joint_state(payloads[0][:-8])
    with pytest.raises(wire.WireError):
        wire.joint_state(b"\0\0" + payloads[0][2:])  # big-endian flag: not ours


@pytest.mark.parametrize("position,velocity,effort", [
    ((1.0,), (2.0, 3.0), (4.0, 5.0)), ((1.0, 2.0, 9.0), (2.0,), (4.0, 5.0)),
    ((1.0, 2.0), (2.0, 3.0), (4.0,)), ((), (2.0, 3.0, 7.0), (4.0, 5.0))])
def test_joint_state_encoder_refuses_other_lengths(position, velocity, effort):
    with pytest.raises(struct.error):
        cm.JointStateEncoder(("a", "b")).encode(0, position, velocity, effort)
    with pytest.raises(struct.error):  # also when the layout has empty sequences
        cm.JointStateEncoder(("a", "b"), lengths=(0, 0, 2)).encode(0, position, velocity, effort)


def test_a_string_with_a_nul_is_cut_there_as_rclpy_sends_it():
    ours = cm.encode_joint_state(0, ("a\x00b",), (1.0,), (), (), frame_id="ab\x00cdefg")
    msg = _joint_state(0, "ab", ("a",), (1.0,), (), ())
    reference = serialize_message(_joint_state(0, "ab\x00cdefg", ("a\x00b",), (1.0,), (), ()))
    assert_same_message(ours, msg, reference[:len(ours)])


# ----- ulpes_msgs --------------------------------------------------------------------------------
def _point(msg, xyz):
    msg.x, msg.y, msg.z = xyz


def test_interaction_matches_rclpy_and_wire():
    rng = random.Random(1804)
    encoders = {f: cm.InteractionEncoder(f) for f in STRINGS}
    for _ in range(N):
        frame_id, ns = rng.choice(STRINGS), _stamp(rng)
        tau_a, tau_p, tremor, tau_m = _pair(rng), _pair(rng), _pair(rng), _pair(rng)
        endpoint = (_float(rng), _float(rng), _float(rng))
        k_m, accepted = _float(rng), rng.random() < 0.5
        ours = encoders[frame_id].encode(ns, tau_a, tau_p, tremor, endpoint, tau_m, k_m, accepted)
        msg = Interaction(assist_torque=tau_a, muscle_torque=tau_p, tremor_torque=tremor,
                          motor_torque=tau_m, movement_capability=k_m, command_accepted=accepted)
        _set_stamp(msg.header.stamp, ns)
        msg.header.frame_id = frame_id
        _point(msg.endpoint, endpoint)
        assert len(ours) == encoders[frame_id].size
        assert_same_message(ours, msg, serialize_message(msg))
        view = wire.interaction(ours)
        assert view.stamp_ns == ns and _bits(view.assist_torque + view.muscle_torque) == _bits(
            tau_a + tau_p)


def test_assist_reference_matches_rclpy_and_wire():
    rng = random.Random(1805)
    encoders = {f: cm.AssistReferenceEncoder(f) for f in STRINGS}
    for _ in range(N):
        frame_id, ns = rng.choice(STRINGS), _stamp(rng)
        cycle = rng.choice((0, 1, UINT32_MAX, rng.randrange(UINT32_MAX)))
        k_d, t_c = _float(rng), _float(rng)
        endpoint = (_float(rng), _float(rng), _float(rng))
        pos, vel, acc, tau = _pair(rng), _pair(rng), _pair(rng), _pair(rng)
        ours = encoders[frame_id].encode(ns, cycle, k_d, t_c, endpoint, pos, vel, acc, tau)
        msg = AssistReference(cycle=cycle, cycle_duration=k_d, cycle_time=t_c, position=pos,
                              velocity=vel, acceleration=acc, assist_torque=tau)
        _set_stamp(msg.header.stamp, ns)
        msg.header.frame_id = frame_id
        _point(msg.endpoint_desired, endpoint)
        assert_same_message(ours, msg, serialize_message(msg))
        view = wire.assist_reference(ours)
        assert (view.stamp_ns, view.cycle) == (ns, cycle)
        assert _bits(view.position + view.velocity + view.assist_torque + (view.cycle_duration,)
                     + tuple(view.endpoint_desired)) == _bits(pos + vel + tau + (k_d,) + endpoint)


def test_joint_torque_command_matches_rclpy_and_wire():
    rng = random.Random(1806)
    encoders = {f: cm.JointTorqueCommandEncoder(f) for f in STRINGS}
    for _ in range(N):
        frame_id, ns, effort = rng.choice(STRINGS), _stamp(rng), _pair(rng)
        ours = encoders[frame_id].encode(ns, effort)
        msg = JointTorqueCommand(effort=effort)
        _set_stamp(msg.header.stamp, ns)
        msg.header.frame_id = frame_id
        assert_same_message(ours, msg, serialize_message(msg))
        view = wire.torque_command(ours)
        assert view.stamp_ns == ns and _bits(view.effort) == _bits(effort)


INNER_PAIRS = ("reference_position", "reference_velocity", "reference_acceleration",
               "tracking_error", "funnel_lower", "funnel_upper")
INNER_PAIRS_AFTER = ("auxiliary", "lumped_estimate", "adaptive_estimate", "torque_unsaturated",
                     "torque_saturated")


def test_inner_loop_state_matches_rclpy():
    rng = random.Random(1807)
    laws = ("uptac", "tde_smc", "blf_smc", "ipd", "", "my_law_é", "x" * 300)
    encoders = {(law, f): cm.InnerLoopStateEncoder(law, f) for law in laws for f in STRINGS[:5]}
    for i in range(N):
        law, frame_id, ns = rng.choice(laws), rng.choice(STRINGS[:5]), _stamp(rng)
        fields = {name: _pair(rng) for name in INNER_PAIRS}
        fields["shifting"] = _float(rng)
        fields.update({name: _pair(rng) for name in INNER_PAIRS_AFTER})
        fields["funnel_violation"] = (rng.random() < 0.5, rng.random() < 0.5)
        if i % 2:
            ours = encoders[law, frame_id].encode(ns, **fields)
        else:
            ours = cm.encode_inner_loop_state(ns, law, *fields.values(), frame_id=frame_id)
        msg = InnerLoopState(law=law, **fields)
        _set_stamp(msg.header.stamp, ns)
        msg.header.frame_id = frame_id
        assert_same_message(ours, msg, serialize_message(msg))


def test_cycle_report_matches_rclpy():
    rng = random.Random(1808)
    for _ in range(N):
        frame_id, definition, ns = _string(rng), _string(rng), _stamp(rng)
        cycle = rng.choice((0, UINT32_MAX, rng.randrange(UINT32_MAX)))
        start, duration, mean, following = (_float(rng) for _ in range(4))
        ours = cm.encode_cycle_report(ns, cycle, start, duration, mean, definition, following,
                                      frame_id=frame_id)
        assert ours == cm.CycleReportEncoder(definition, frame_id).encode(
            ns, cycle, start, duration, mean, following)
        msg = CycleReport(cycle=cycle, start_time=start, duration=duration, mean_assist=mean,
                          mean_assist_definition=definition, next_duration=following)
        _set_stamp(msg.header.stamp, ns)
        msg.header.frame_id = frame_id
        assert_same_message(ours, msg, serialize_message(msg))


def test_fixed_arrays_and_uint32_are_checked():
    with pytest.raises(ValueError):
        cm.JointTorqueCommandEncoder().encode(0, (1.0, 2.0, 3.0))
    with pytest.raises(ValueError):
        cm.InteractionEncoder().encode(0, (1.0, 2.0), (1.0, 2.0), (1.0, 2.0), (1.0, 2.0),
                                       (1.0, 2.0), 1.0, True)  # endpoint needs z
    with pytest.raises(struct.error):
        cm.AssistReferenceEncoder().encode(0, UINT32_MAX + 1, 0.0, 0.0, (0.0, 0.0, 0.0),
                                           (0, 0), (0, 0), (0, 0), (0, 0))


def test_numpy_values_and_booleans_are_accepted():
    """The controllers' numpy scalars and bools give the same bytes as plain floats and bools."""
    plain = cm.InnerLoopStateEncoder("ipd").encode(7, *[(1.5, -2.0)] * 6, 0.25,
                                                   *[(3.0, 4.0)] * 5, (True, False))
    arrays = cm.InnerLoopStateEncoder("ipd").encode(
        7, *[np.array([1.5, -2.0])] * 6, np.float64(0.25), *[np.array([3.0, 4.0])] * 5,
        np.array([True, False]))
    assert plain == arrays


# ----- the bytes a subscriber receives -----------------------------------------------------------
@pytest.mark.integration
def test_wire_bytes_of_rclpy_publishers_are_ours(monkeypatch):
    """In one process (own context, domain 67, localhost): the raw bytes a subscription receives
    from a typed publish are ours (length exact; padding as above), and a publish of our bytes
    reads back, typed, as the message."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    rng = random.Random(1809)
    names = ("exo_shoulder", "exo_elbow")
    cases = []  # (message, our bytes)
    for ns in (0, INT32_MAX * NS + NS - 1, _stamp(rng)):
        values = _pair(rng), _pair(rng), ()
        cases.append((_joint_state(ns, "", names, *values),
                      cm.JointStateEncoder(names, lengths=(2, 2, 0)).encode(ns, *values)))
        msg = Clock()
        _set_stamp(msg.clock, ns)
        cases.append((msg, cm.encode_clock(ns)))
        msg = JointTorqueCommand(effort=_pair(rng))
        _set_stamp(msg.header.stamp, ns)
        msg.header.frame_id = "a"
        cases.append((msg, cm.JointTorqueCommandEncoder("a").encode(ns, tuple(msg.effort))))
        fields = {name: _pair(rng) for name in INNER_PAIRS + INNER_PAIRS_AFTER}
        fields.update(shifting=_float(rng), funnel_violation=(True, False))
        msg = InnerLoopState(law="uptac", **fields)
        _set_stamp(msg.header.stamp, ns)
        cases.append((msg, cm.InnerLoopStateEncoder("uptac").encode(ns, **fields)))

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=67)
    node = rclpy.create_node("cdr_messages_test", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        kinds = {type(m) for m, _ in cases}
        pubs, raw, typed = {}, {k: [] for k in kinds}, {k: [] for k in kinds}
        for kind in kinds:
            topic = f"/cdr_test/{kind.__name__}"
            pubs[kind] = node.create_publisher(kind, topic, 100)
            node.create_subscription(kind, topic, raw[kind].append, 100, raw=True)
            node.create_subscription(kind, topic, typed[kind].append, 100)
        deadline = time.monotonic() + 10
        while any(p.get_subscription_count() < 2 for p in pubs.values()):
            assert time.monotonic() < deadline, "the subscriptions did not match"
            executor.spin_once(timeout_sec=0.05)
        for msg, ours in cases:
            pubs[type(msg)].publish(msg)
            pubs[type(msg)].publish(ours)
        deadline = time.monotonic() + 10
        while sum(map(len, raw.values())) < 2 * len(cases):
            assert time.monotonic() < deadline, "messages did not arrive"
            executor.spin_once(timeout_sec=0.05)
        deadline = time.monotonic() + 2
        while sum(map(len, typed.values())) < 2 * len(cases) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)

    seen = {k: 0 for k in kinds}
    for msg, ours in cases:
        kind = type(msg)
        from_msg, from_ours = raw[kind][seen[kind]:seen[kind] + 2]
        received_a, received_b = typed[kind][seen[kind]:seen[kind] + 2]
        seen[kind] += 2
        assert_same_message(ours, msg, from_msg)  # extra = 0: the wire is exact
        assert from_ours == ours
        assert _canonical(received_a) == _canonical(msg) == _canonical(received_b)


# ----- tf2_msgs/TFMessage ------------------------------------------------------------------------
def test_tf_message_matches_rclpy():
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    rng = random.Random(1811)
    for n in (0, 1, 4, 7):
        frames = [(rng.choice(STRINGS), rng.choice(STRINGS)) for _ in range(n)]
        encoder = cm.TFMessageEncoder(frames)
        for ns in [*EDGE_STAMPS[:3], *(_stamp(rng) for _ in range(20))]:
            values = [(tuple(_float(rng) for _ in range(3)), tuple(_float(rng) for _ in range(4)))
                      for _ in range(n)]
            msg = TFMessage()
            for (parent, child), (t, q) in zip(frames, values, strict=True):
                m = TransformStamped()
                _set_stamp(m.header.stamp, ns)
                m.header.frame_id, m.child_frame_id = parent, child
                tr, rot = m.transform.translation, m.transform.rotation
                tr.x, tr.y, tr.z = t
                rot.x, rot.y, rot.z, rot.w = q
                msg.transforms.append(m)
            ours = encoder.encode(ns, values)
            assert len(ours) == encoder.size
            assert_same_message(ours, msg, serialize_message(msg))
    with pytest.raises(ValueError, match="transforms for"):
        cm.TFMessageEncoder([("a", "b")]).encode(0, [])
