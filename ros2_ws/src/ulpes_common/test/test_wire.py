"""The raw readers of ulpes_common.wire agree with rclpy's own serialization, field by field."""
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from ulpes_common import wire
from ulpes_msgs.msg import AssistReference, Interaction, JointTorqueCommand

FRAMES = ("", "a", "abc", "base_link", "x" * 13)


def _stamp(msg, sec, nanosec, frame):
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = frame


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("names", [(), ("exo_shoulder", "exo_elbow"), ("a", "bb", "ccc")])
def test_joint_state(frame, names):
    m = JointState(name=list(names))
    _stamp(m, 12, 345_000_000, frame)
    m.position = [0.1 * (i + 1) for i in range(len(names))]
    m.velocity = [-0.2 * (i + 1) for i in range(len(names))]
    m.effort = [3.0 + i for i in range(len(names))] if names else []
    v = wire.joint_state(serialize_message(m))
    assert v.stamp_ns == 12_345_000_000
    assert v.position == tuple(m.position) and v.velocity == tuple(m.velocity)
    assert v.effort == tuple(m.effort)


def test_joint_states_of_publishers_with_other_names_in_turn_are_each_read_right():
    """The reader caches the names block it walked last: alternating publishers (other frame,
    other names, names of a prefix's length) must each be read from their own bytes."""
    msgs = []
    for frame, names in (("", ("a", "b")), ("base", ("a", "b")), ("", ("ab",)),
                         ("", ("a", "bc", "d")), ("", ())):
        m = JointState(name=list(names))
        _stamp(m, 1, 2, frame)
        m.position = [float(len(msgs) + i) for i in range(len(names))]
        m.velocity = [-1.0] * len(names)
        msgs.append(m)
    for m in msgs * 3:
        v = wire.joint_state(serialize_message(m))
        assert v.position == tuple(m.position) and v.velocity == tuple(m.velocity)


@pytest.mark.parametrize("frame", FRAMES)
def test_assist_reference(frame):
    m = AssistReference()
    _stamp(m, 3, 7, frame)
    m.cycle, m.cycle_duration, m.cycle_time = 5, 6.0, 1.25
    m.endpoint_desired.x, m.endpoint_desired.y = 0.4, -0.1
    m.position, m.velocity = [0.5, 1.5], [-0.25, 0.125]
    m.acceleration, m.assist_torque = [9.0, 8.0], [1e-3, -2e-3]
    v = wire.assist_reference(serialize_message(m))
    assert v == (3_000_000_007, (0.5, 1.5), (-0.25, 0.125), (1e-3, -2e-3), 5, 6.0,
                 (0.4, -0.1, 0.0))
    assert (v.endpoint_desired.x, v.endpoint_desired.y) == (0.4, -0.1)


@pytest.mark.parametrize("frame", FRAMES)
def test_interaction_and_command(frame):
    m = Interaction()
    _stamp(m, 1, 2, frame)
    m.assist_torque, m.muscle_torque = [1.0, 2.0], [3.0, 4.0]
    m.tremor_torque, m.motor_torque = [5.0, 6.0], [7.0, 8.0]
    m.movement_capability, m.command_accepted = 0.5, True
    assert wire.interaction(serialize_message(m)) == (1_000_000_002, (1.0, 2.0), (3.0, 4.0))
    c = JointTorqueCommand()
    _stamp(c, 4, 5, frame)
    c.effort = [-1.5, 2.5]
    assert wire.torque_command(serialize_message(c)) == (4_000_000_005, (-1.5, 2.5))


def test_bad_bytes_raise_wire_error():
    good = serialize_message(JointTorqueCommand())
    big_endian = good[:1] + b"\x00" + good[2:]  # encapsulation CDR_BE
    for bad in (b"", good[:10], good[:-12], big_endian):
        with pytest.raises(wire.WireError):
            wire.torque_command(bad)
