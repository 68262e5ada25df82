"""The recorder's log times, clock and real-time factor when an outside publisher sends payloads
that do not parse (no ROS graph): the bag stores them as they came, but a stamp that is not the
run's time moves no topic's time axis, no clock and nothing the recorder confirms to the plant."""
from __future__ import annotations

import struct

import pytest

from record_synth import Messages, stamp
from ulpes_common import wire
from ulpes_record import bag_sink
from ulpes_record.bag_reader import Bag
from ulpes_record.bag_sink import BagSink, SinkQueue
from ulpes_record.bag_writer import BagWriter, message_definition

CLOCK = "rosgraph_msgs/msg/Clock"
INTERACTION = "ulpes_msgs/msg/Interaction"
STRING = "std_msgs/msg/String"
S = 1_000_000_000


@pytest.fixture(scope="module")
def msgs():
    return Messages(CLOCK, INTERACTION, STRING)


def _clock(msgs, t: float) -> bytes:
    return msgs.cdr(CLOCK, clock=stamp(t))


def _wild_clock(sec: int, nanosec: int = 0) -> bytes:
    """A Clock the graph's readers decode (plain little-endian CDR) of any value."""
    return b"\x00\x01\x00\x00" + struct.pack("<iI", sec, nanosec)


def _log_times(folder) -> dict[str, list[int]]:
    got: dict[str, list[int]] = {}
    for topic, _type, t, _data in Bag(folder).raw_messages():
        got.setdefault(topic, []).append(t)
    return got


def test_a_payload_without_a_stamp_of_the_run_moves_no_time_axis(tmp_path, msgs):
    sink = BagSink(BagWriter(tmp_path / "bag", chunk_size=4096))  # drained here, no thread
    keys = {"/clock": sink.register("/clock", CLOCK, message_definition(CLOCK), gated=True),
            "/inter": sink.register("/inter", INTERACTION, message_definition(INTERACTION),
                                    gated=True),
            "/str": sink.register("/str", STRING, message_definition(STRING))}

    def put(topic, data):
        (sink.put_clock if topic == "/clock" else sink.put)((keys[topic], data))

    inter = msgs.cdr(INTERACTION, header={"stamp": stamp(1.0)})
    put("/clock", _clock(msgs, 1.0))
    put("/inter", inter)
    put("/str", msgs.cdr(STRING, data="a"))
    # An outside publisher's bytes: no Header (cut short; a random stamp and frame_id length;
    # a big-endian header before little-endian fields), no Clock (big-endian header, a value
    # 34 years on, a nanosecond count of 2 s).
    put("/inter", inter[:12])
    put("/inter", inter[:4] + struct.pack("<iII", 1 << 30, 5, 0xFFFFFFF0) + inter[16:])
    put("/inter", b"\x00\x00" + inter[2:])
    put("/clock", b"\x00\x00" + _clock(msgs, 1.001)[2:])
    put("/clock", _wild_clock(1 << 30))
    put("/clock", _wild_clock(1, 2 * S))
    put("/str", msgs.cdr(STRING, data="b"))
    # The next step's message with a tail, or cut short, ahead of this step's own (another
    # publisher's writer): its header is the run's, its length not the topic's, and it is no
    # message of the type.
    ahead = msgs.cdr(INTERACTION, header={"stamp": stamp(1.002)})
    put("/inter", ahead + bytes(range(64)))
    put("/inter", ahead[:-8])
    sink._drain()
    assert sink.confirmed_ns == 1 * S  # what the plant's gate is told: the real step only
    put("/clock", _clock(msgs, 1.001))
    put("/inter", msgs.cdr(INTERACTION, header={"stamp": stamp(1.001)}))
    # A well-formed stamp in wall time (a publisher not on sim time): at the latest /clock.
    put("/inter", msgs.cdr(INTERACTION, header={"stamp": stamp(1.7e9)}))
    # A jump of the clock (a recorder that lost 199 s of it): followed from its second value.
    put("/clock", _clock(msgs, 200.0))
    put("/str", msgs.cdr(STRING, data="c"))
    put("/clock", _clock(msgs, 200.001))
    put("/str", msgs.cdr(STRING, data="d"))
    counts = sink.close()
    assert counts == {"/clock": 7, "/inter": 8, "/str": 4}  # every payload, as it came
    assert sink.clock_written == 3
    ms = 1_000_000
    assert _log_times(tmp_path / "bag") == {
        "/clock": [1000 * ms] * 4 + [1001 * ms] * 2 + [200_001 * ms],
        "/inter": [1000 * ms] * 6 + [1001 * ms] * 2,
        "/str": [1000 * ms, 1000 * ms, 1001 * ms, 200_001 * ms]}


def test_the_real_time_factor_and_the_recorders_clock_ignore_wild_clocks(monkeypatch, msgs):
    from ulpes_record.recorder_node import _following_clock

    walls = iter([10.0, 12.0, 14.0, 20.0])  # the arrivals of the values that are the run's
    monkeypatch.setattr(bag_sink.time, "monotonic", lambda: next(walls))
    queue = SinkQueue()
    followed, logged = [], []

    class Node:  # what wire.raw_callback logs through
        def get_logger(self):
            return self

        def error(self, text, **_kw):
            logged.append(text)

    drops = wire.DropCounts()
    put = _following_clock(queue.put_clock, followed.append, Node(), drops)
    for data in (_clock(msgs, 0.0), _wild_clock(1 << 30), _clock(msgs, 1.0),
                 b"\x00\x00" + _clock(msgs, 1.5)[2:], _clock(msgs, 1.5)[:8], _clock(msgs, 2.0)):
        put((0, data))
    assert queue.clock_span == [(10.0, 0), (14.0, 2 * S)]
    assert queue.real_time_factor() == 0.5
    assert followed == [0, 1 * S, 2 * S]  # the recorder's sim time: the run's values only
    assert (drops.total, drops.by_reason[wire.BAD_HEADER], drops.by_reason[wire.TOO_SHORT]) \
        == (2, 1, 1)  # the wild value decodes: not counted as undecodable, not followed
    assert len(logged) == 2 and len(queue._queue) == 6  # all six recorded, as they came
    # A new run on the same /clock: a new span from its second value.
    put((0, _clock(msgs, 0.0)))
    put((0, _clock(msgs, 0.001)))
    assert queue.clock_span == [(20.0, 1_000_000)] and queue.real_time_factor() is None
    assert followed[-1] == 1_000_000
