"""The recorder's writer process (ulpes_record.bag_process): every shipped byte arrives, in
order, also while signals interrupt the pipe writes; the child's own error is what close()
reports; what it confirms is written; a full disk stops it with a named failure."""
from __future__ import annotations

import os
import resource
import signal
import threading
import time

import pytest

from record_synth import Messages, stamp
from ulpes_record.bag_process import ProcessBagSink, _write_all
from ulpes_record.bag_reader import Bag, repair
from ulpes_record.bag_writer import message_definition

CLOCK = "rosgraph_msgs/msg/Clock"
STRING = "std_msgs/msg/String"


@pytest.fixture(scope="module")
def msgs():
    return Messages(CLOCK, STRING)


def _interrupt_often():
    """SIGALRM every 0.2 ms on this (the main) thread, with a Python handler: a blocked write
    returns after part of its bytes as soon as one arrives."""
    hits = []
    old = signal.signal(signal.SIGALRM, lambda *_: hits.append(1))
    signal.setitimer(signal.ITIMER_REAL, 2e-4, 2e-4)

    def stop():
        signal.setitimer(signal.ITIMER_REAL, 0, 0)
        signal.signal(signal.SIGALRM, old)
        return len(hits)
    return stop


def test_write_all_survives_partial_writes_under_signals():
    # A reader slower than the writer keeps the 64 KiB pipe full, so writes block and the timer's
    # signals cut them short; every byte must still arrive once, in order.
    payload = bytes(range(256)) * (16 * 1024)  # 4 MiB
    read_fd, write_fd = os.pipe()
    received = bytearray()

    def read_slowly():
        with os.fdopen(read_fd, "rb", buffering=0) as r:
            while chunk := r.read(4096):
                received.extend(chunk)

    reader = threading.Thread(target=read_slowly)
    reader.start()
    stop = _interrupt_often()
    try:
        with os.fdopen(write_fd, "wb", buffering=0) as w:
            for _ in range(4):
                _write_all(w, payload)
    finally:
        signals = stop()
    reader.join(30)
    assert signals > 0
    assert len(received) == 4 * len(payload)
    assert bytes(received) == payload * 4


def test_process_sink_writes_every_message_while_signals_interrupt(tmp_path, msgs):
    sink = ProcessBagSink(tmp_path / "bag", chunk_size=65536, compression="zstd", period=0.005)
    k_clock = sink.register("/clock", CLOCK, message_definition(CLOCK))
    k_str = sink.register("/str", STRING, message_definition(STRING))
    # Shipped from this thread (the shipping thread is not started: one writer at a time), where
    # the signals arrive, in batches of 2 000 messages of 1 KiB that fill the pipe.
    stop = _interrupt_often()
    try:
        n = 0
        for _batch in range(20):
            for _ in range(2000):
                sink.put_clock((k_clock, msgs.cdr(CLOCK, clock=stamp(n * 1e-3))))
                sink.put((k_str, msgs.cdr(STRING, data=f"{n:08d}" + "x" * 1024)))
                n += 1
            sink._ship()
    finally:
        stop()
    counts = sink.close()
    assert sink.error is None
    assert counts == {"/clock": n, "/str": n}
    texts = [data for topic, _t, _ns, data in Bag(tmp_path / "bag").raw_messages()
             if topic == "/str"]
    assert [msgs.decode(d, STRING).data[:8] for d in texts] == [f"{i:08d}" for i in range(n)]


def test_close_reports_the_childs_own_error(tmp_path, msgs):
    sink = ProcessBagSink(tmp_path / "bag", chunk_size=65536, compression="zstd")
    key = sink.register("/str", STRING, message_definition(STRING))
    sink.put((key, msgs.cdr(STRING, data="a")))
    sink._ship()
    # A batch that is not a pickle: the child stops reading and says why.
    _write_all(sink._proc.stdin, (8).to_bytes(8, "little") + b"\xac" * 8)
    sink.put((key, msgs.cdr(STRING, data="b" * 200_000)))  # a broken pipe here, most likely
    sink._ship()
    with pytest.raises(RuntimeError, match="UnpicklingError"):
        sink.close()


def _until(cond, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_the_child_confirms_the_gated_topics_as_far_as_it_wrote_them(tmp_path, msgs):
    sink = ProcessBagSink(tmp_path / "bag", chunk_size=65536, compression="zstd")
    k_clock = sink.register("/clock", CLOCK, message_definition(CLOCK), gated=True)
    k_str = sink.register("/str", STRING, message_definition(STRING))  # not gated
    for n in range(100):
        sink.put_clock((k_clock, msgs.cdr(CLOCK, clock=stamp(n * 1e-3))))
    sink.put((k_str, msgs.cdr(STRING, data="x")))
    assert sink.confirmed_ns is None  # nothing shipped: nothing confirmed
    sink._ship()
    _until(lambda: sink.confirmed_ns == 99_000_000)
    assert sink.close() == {"/clock": 100, "/str": 1}
    assert sink.failure is None


def test_a_full_disk_stops_the_child_with_a_named_failure(tmp_path, msgs):
    limit = 256 * 1024
    sink = ProcessBagSink(tmp_path / "bag", chunk_size=4096, compression="none")
    resource.prlimit(sink._proc.pid, resource.RLIMIT_FSIZE, (limit, limit))  # the child's only
    key = sink.register("/clock", CLOCK, message_definition(CLOCK), gated=True)
    n = 0
    while sink.failure is None and n < 200_000:
        for _ in range(500):
            sink.put_clock((key, msgs.cdr(CLOCK, clock=stamp(n * 1e-3))))
            n += 1
        sink._ship()
        time.sleep(0.005)
    _until(lambda: sink.failure is not None)
    written = int(sink.failure.split("disk full after ")[1].split(" steps")[0])
    mcap = tmp_path / "bag" / "bag_0.mcap"
    assert sink.failure == f"disk full after {written} steps ({mcap})", sink.failure
    assert 0 < written < n
    assert sink.confirmed_ns is not None and sink.confirmed_ns < written * 1_000_000
    with pytest.raises(RuntimeError, match="disk full after"):
        sink.close()
    assert sink._proc.poll() is not None  # nothing left running
    assert mcap.stat().st_size <= limit
    bag = Bag(tmp_path / "bag")  # what the completed chunks hold, in order
    times = [t for _topic, _type, t, _data in bag.raw_messages()]
    assert bag.truncated and 0 < len(times) <= written
    assert times == [i * 1_000_000 for i in range(len(times))]
    fixed = Bag(repair(tmp_path / "bag", tmp_path / "fixed"))
    assert not fixed.truncated and fixed.message_count == len(times)
