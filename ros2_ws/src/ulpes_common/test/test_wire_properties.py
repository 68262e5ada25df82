"""Property-based tests of the hand-written wire readers (``ulpes_common.wire``): valid payloads of
every reader round-trip (ours and rclpy's serialization), and truncated, random, oversized and
wrong-header payloads raise ``WireError`` with their reason, never anything else; a node's
callback drops and counts them and hands nothing on."""
from __future__ import annotations

import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from ulpes_common import cdr_messages as cm
from ulpes_common import wire
from ulpes_msgs.msg import AssistReference, Interaction, JointTorqueCommand

PROPERTIES = settings(max_examples=60, deadline=None, database=None,  # nothing left in the tree
                      suppress_health_check=[HealthCheck.too_slow])

stamps = st.integers(min_value=0, max_value=(2**31 - 1) * 10**9 + 999_999_999)
floats = st.floats(allow_nan=False, width=64)
pairs = st.tuples(floats, floats)
frames = st.text(alphabet=st.characters(codec="ascii", exclude_characters="\0"), max_size=12)
names = st.lists(st.text(alphabet="abc_", max_size=6), max_size=3)


@st.composite
def joint_states(draw):
    """(payload, expected view): a JointState as our encoder writes it (any names, frame and
    sequence lengths 0 or the number of names)."""
    joint_names = draw(names)
    n = len(joint_names)
    sequences = [tuple(draw(st.lists(floats, min_size=k, max_size=k)))
                 for k in (draw(st.sampled_from([0, n])) for _ in range(3))]
    stamp = draw(stamps)
    payload = cm.encode_joint_state(stamp, joint_names, *sequences, frame_id=draw(frames))
    return payload, wire.JointStateView(stamp, *sequences)


@st.composite
def assist_references(draw):
    stamp, cycle = draw(stamps), draw(st.integers(min_value=0, max_value=2**32 - 1))
    duration, cycle_time = draw(floats), draw(floats)
    endpoint = (draw(floats), draw(floats), draw(floats))
    pos, vel, acc, tau = (draw(pairs) for _ in range(4))
    payload = cm.AssistReferenceEncoder(draw(frames)).encode(
        stamp, cycle, duration, cycle_time, endpoint, pos, vel, acc, tau)
    return payload, wire.AssistReferenceView(stamp, pos, vel, tau, cycle, duration,
                                             wire.PointView(*endpoint))


@st.composite
def interactions(draw):
    stamp = draw(stamps)
    tau_a, tau_p, tremor, tau_m = (draw(pairs) for _ in range(4))
    payload = cm.InteractionEncoder(draw(frames)).encode(
        stamp, tau_a, tau_p, tremor, (draw(floats), draw(floats), 0.0), tau_m, draw(floats),
        draw(st.booleans()))
    return payload, wire.InteractionView(stamp, tau_a, tau_p)


@st.composite
def torque_commands(draw):
    stamp, effort = draw(stamps), draw(pairs)
    payload = cm.JointTorqueCommandEncoder(draw(frames)).encode(stamp, effort)
    return payload, wire.TorqueCommandView(stamp, effort)


@st.composite
def clocks(draw):
    stamp = draw(stamps)
    return cm.encode_clock(stamp), stamp


#: reader, valid (payload, expected) strategy
READERS = {
    "joint_state": (wire.joint_state, joint_states()),
    "assist_reference": (wire.assist_reference, assist_references()),
    "interaction": (wire.interaction, interactions()),
    "torque_command": (wire.torque_command, torque_commands()),
    "clock_ns": (wire.clock_ns, clocks()),
}
any_reader = st.sampled_from(sorted(READERS))


def _valid(name):
    return READERS[name][1]


@given(st.data())
@PROPERTIES
def test_valid_payloads_round_trip_with_any_padding_within_the_tail(data):
    name = data.draw(any_reader)
    read = READERS[name][0]
    payload, expected = data.draw(_valid(name))
    assert read(payload) == expected
    pad = data.draw(st.integers(min_value=0, max_value=8))  # DDS pads to 4, rclpy adds more
    assert read(payload + b"\0" * pad) == expected
    assert read(payload) == expected  # again: the joint-state reader's cached layout


@given(st.data())
@PROPERTIES
def test_rclpy_serialized_messages_read_as_their_fields(data):
    """What a typed Python publisher sends (rclpy's serialization, its extra bytes included)."""
    frame = data.draw(frames)
    joint_names = data.draw(names)
    m = JointState(name=joint_names)
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = 7, 9
    for field in ("position", "velocity", "effort"):
        setattr(m, field, data.draw(st.lists(floats, min_size=len(joint_names),
                                             max_size=len(joint_names)))
                if data.draw(st.booleans()) else [])
    v = wire.joint_state(serialize_message(m))
    assert (v.stamp_ns, v.position, v.velocity, v.effort) == (
        7_000_000_009, tuple(m.position), tuple(m.velocity), tuple(m.effort))
    c = JointTorqueCommand()
    c.header.frame_id = frame
    c.effort = list(data.draw(pairs))
    assert wire.torque_command(serialize_message(c)).effort == tuple(c.effort)
    r = AssistReference()
    r.header.frame_id = frame
    r.cycle, r.position = 3, list(data.draw(pairs))
    assert wire.assist_reference(serialize_message(r))[1:5:3] == (tuple(r.position), 3)
    i = Interaction()
    i.header.frame_id = frame
    i.muscle_torque = list(data.draw(pairs))
    assert wire.interaction(serialize_message(i)).muscle_torque == tuple(i.muscle_torque)


def _reason(read, payload) -> str | None:
    """The WireError reason of ``payload``, None if it decoded; any other exception fails."""
    try:
        read(payload)
    except wire.WireError as exc:
        assert exc.reason in wire.REASONS, exc.reason
        return exc.reason
    return None


@given(st.data())
@PROPERTIES
def test_every_truncation_of_a_valid_payload_is_refused_as_short_or_wrong_length(data):
    name = data.draw(any_reader)
    read = READERS[name][0]
    payload, _ = data.draw(_valid(name))
    cut = data.draw(st.integers(min_value=0, max_value=len(payload) - 1))
    assert _reason(read, payload[:cut]) in (wire.TOO_SHORT, wire.WRONG_LENGTH)


@given(st.data())
@PROPERTIES
def test_an_oversized_tail_is_refused(data):
    name = data.draw(any_reader)
    read = READERS[name][0]
    payload, _ = data.draw(_valid(name))
    tail = data.draw(st.binary(min_size=21, max_size=300))  # past any padding (at most 8 + 12)
    assert _reason(read, payload + tail) == wire.OVERSIZED


@given(st.data())
@PROPERTIES
def test_a_wrong_encapsulation_header_is_refused(data):
    name = data.draw(any_reader)
    read = READERS[name][0]
    payload, _ = data.draw(_valid(name))
    header = data.draw(st.binary(min_size=2, max_size=2).filter(lambda b: b != b"\x00\x01"))
    assert _reason(read, header + payload[2:]) == wire.BAD_HEADER


@given(st.data())
@PROPERTIES
def test_random_bytes_give_a_view_or_a_wire_error_and_nothing_else(data):
    name = data.draw(any_reader)
    read = READERS[name][0]
    payload, _ = data.draw(_valid(name))
    same_length = data.draw(st.binary(min_size=len(payload), max_size=len(payload)))
    _reason(read, same_length)
    body = b"\x00\x01\x00\x00" + same_length[4:]  # a valid header before random bytes
    _reason(read, body)
    _reason(read, data.draw(st.binary(max_size=400)))


@given(st.data())
@PROPERTIES
def test_garbage_between_valid_payloads_never_changes_what_they_read_as(data):
    """The joint-state reader caches layouts: garbage (and other layouts) in between must not
    make a later valid payload read wrong, or a valid one be refused."""
    valid = data.draw(st.lists(joint_states(), min_size=1, max_size=4))
    garbage = data.draw(st.lists(st.binary(max_size=200), max_size=6))
    for payload, expected in valid:
        for junk in garbage:
            _reason(wire.joint_state, junk)
            _reason(wire.joint_state, payload[:len(payload) // 2] + junk)
        assert wire.joint_state(payload) == expected


@given(st.data())
@PROPERTIES
def test_arm_state_reads_two_joint_states_and_refuses_other_counts(data):
    payload, expected = data.draw(joint_states())
    counts = (len(expected.position), len(expected.velocity), len(expected.effort))
    got = _reason(wire.arm_state, payload)
    assert got is None if counts == (2, 2, 2) else got == wire.WRONG_LENGTH
    if got is None:
        assert wire.arm_state(payload) == expected
    arm = cm.encode_joint_state(5, ("s", "e"), *(data.draw(pairs) for _ in range(3)))
    for _ in range(2):  # walked, then from the cache
        assert wire.arm_state(arm).stamp_ns == 5
    assert _reason(wire.arm_state, arm[:-3]) in (wire.TOO_SHORT, wire.WRONG_LENGTH)
    assert _reason(wire.arm_state, b"\x00\x00" + arm[2:]) == wire.BAD_HEADER


class _Logger:
    def __init__(self):
        self.lines = []

    def error(self, text, **_kw):
        self.lines.append(text)


class _Node:
    def __init__(self):
        self.logger = _Logger()

    def get_logger(self):
        return self.logger


@given(st.lists(st.binary(max_size=120), max_size=20), st.data())
@PROPERTIES
def test_a_raw_callback_counts_what_does_not_decode_and_hands_on_only_views(junk, data):
    node, drops, got = _Node(), wire.DropCounts(), []
    on_bytes = wire.raw_callback(node, "/t", wire.torque_command, got.append, drops)
    payload, expected = data.draw(torque_commands())
    refused = 0
    for item in [*junk, payload]:
        on_bytes(item)  # never raises
        refused += _reason(wire.torque_command, item) is not None
    assert got[-1] == expected
    assert all(isinstance(v, wire.TorqueCommandView) for v in got)
    assert drops.total == refused == len(junk) + 1 - len(got)
    assert sum(drops.by_reason.values()) == drops.total
    assert sum(drops.by_topic.values()) == drops.total
    values = drops.diagnostic_values()
    assert values["undecodable"] == drops.total
    assert set(values) == {"undecodable", *(f"undecodable.{r}" for r in wire.REASONS)}
    assert bool(node.logger.lines) == (refused > 0)


def test_the_reasons_are_named_for_typical_faults():
    """One example of each, with what a reader of the log sees."""
    cmd = cm.JointTorqueCommandEncoder().encode(2_000_000, (1.0, -1.0))
    cases = {wire.TOO_SHORT: cmd[:10], wire.BAD_HEADER: b"\x00\x00" + cmd[2:],
             wire.WRONG_LENGTH: cmd[:12] + struct.pack("<I", 1000) + cmd[16:],
             wire.OVERSIZED: cmd + bytes(64)}
    for reason, payload in cases.items():
        with pytest.raises(wire.WireError) as err:
            wire.torque_command(payload)
        assert err.value.reason == reason, (reason, str(err.value))
    assert math.isclose(wire.torque_command(cmd).effort[0], 1.0)
    clock = cm.encode_clock(5)
    assert [_reason(wire.clock_ns, p) for p in (clock[:11], b"\x01\x01" + clock[2:],
                                                clock + bytes(9))] == [
        wire.TOO_SHORT, wire.BAD_HEADER, wire.OVERSIZED]
    drops = wire.DropCounts()
    drops.add("/a", wire.TOO_SHORT)
    drops.add("/a", wire.TOO_SHORT)
    drops.add("/b", wire.OVERSIZED)
    assert drops.summary() == "3 (/a: too_short 2; /b: oversized 1)"

