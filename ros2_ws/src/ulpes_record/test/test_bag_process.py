"""The recorder's writer process (ulpes_record.bag_process): every shipped byte arrives, in
order, also while signals interrupt the pipe writes; the child's own error is what close()
reports."""
from __future__ import annotations

import os
import signal
import threading

import pytest

from record_synth import Messages, stamp
from ulpes_record.bag_process import ProcessBagSink, _write_all
from ulpes_record.bag_reader import Bag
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
