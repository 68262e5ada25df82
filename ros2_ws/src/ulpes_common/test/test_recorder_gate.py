"""The recorders' progress message and the plant's gate on it (no ROS graph needed)."""
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header

from ulpes_common import recorder_gate as rg

DT = 1_000_000  # 1 ms


def test_progress_is_a_std_msgs_header_both_ways():
    data = rg.encode_progress("host/12/recorder", 1_234_000_000)
    msg = deserialize_message(data, Header)
    assert (msg.stamp.sec, msg.stamp.nanosec, msg.frame_id) == (1, 234_000_000,
                                                                 "host/12/recorder")
    typed = Header(frame_id="other")
    typed.stamp.sec, typed.stamp.nanosec = 3, 5
    got = rg.decode_progress(serialize_message(typed))
    assert (got.recorder, got.stamp_ns, got.done) == ("other", 3_000_000_005, False)
    nothing = rg.decode_progress(rg.encode_progress("r", None))
    assert nothing.stamp_ns is None and not nothing.done
    done = rg.decode_progress(rg.encode_progress("r", 5, done=True))
    assert done.done and done.recorder == "r"


def test_a_payload_that_is_no_progress_is_dropped_not_raised():
    good = rg.encode_progress("recorder", 7 * DT)
    for bad in (b"", good[:10], good[:16], b"\x00\x00" + good[2:],  # big-endian header
                good[:12] + (10_000).to_bytes(4, "little") + good[16:],  # string past the end
                good[:8] + (2_000_000_000).to_bytes(4, "little") + good[12:]):  # nanosec
        assert rg.decode_progress(bad) is None


def _gate(count):
    return rg.RecorderGate(window=5, dt_ns=DT, recorders=lambda: count[0])


def test_the_plant_runs_at_most_the_window_ahead_of_its_slowest_recorder():
    count = [2]
    gate = _gate(count)
    assert gate.allows(4) and not gate.allows(5)  # neither has written anything
    gate.on_progress(rg.Progress("a", 10 * DT, False))
    assert not gate.allows(5)  # "b" counted but not heard from: as if it wrote nothing
    gate.on_progress(rg.Progress("b", 3 * DT, False))
    assert gate.allows(8) and not gate.allows(9) and gate.limit == 8
    gate.on_progress(rg.Progress("b", 2 * DT, False))  # an older answer changes nothing
    assert gate.refresh() == 8
    gate.on_progress(rg.Progress("b", 20 * DT, False))
    assert gate.refresh() == 15  # "a" is the slowest now
    gate.on_progress(rg.Progress("a", None, True))  # "a" closed its bag
    count[0] = 1
    assert gate.refresh() == 25


def test_a_recorder_that_vanished_unsaid_is_forgotten_and_none_holds_nothing():
    count = [2]
    gate = _gate(count)
    gate.on_progress(rg.Progress("killed", 1 * DT, False))
    gate.on_progress(rg.Progress("alive", 30 * DT, False))
    assert gate.refresh() == 6
    count[0] = 1  # its publisher is gone: the stalest one goes
    assert gate.refresh() == 35 and gate.confirmed() == {"alive": 30}
    count[0] = 0
    assert gate.refresh() == float("inf") and gate.allows(10**9)
