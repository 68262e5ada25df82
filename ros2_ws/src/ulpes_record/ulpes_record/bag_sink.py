"""The recorder's writing side (no rclpy): a queue fed by subscription callbacks, drained into a
:class:`~ulpes_record.bag_writer.BagWriter` by one background thread.

Why a thread: MCAP record building and chunk compression are CPU work; doing them in the
subscription callback would make the recorder's executor lag behind a 1 kHz lock-step graph. The
callback only appends ``(key, cdr_bytes)`` to a ``collections.deque`` (atomic under the GIL).

Log times are sim time and deterministic (they depend on message contents, not on when a
message arrived):

* ``rosgraph_msgs/msg/Clock``: the clock value itself;
* a type whose first field is ``std_msgs/Header``: ``header.stamp``;
* anything else: the latest /clock value written before it;

and never decrease per topic (a smaller value is raised to the topic's previous one).
"""
from __future__ import annotations

import collections
import re
import struct
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

from .bag_writer import BagWriter

CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
HEADER_TYPES = ("std_msgs/Header", "std_msgs/msg/Header")

STAMP_CLOCK, STAMP_HEADER, STAMP_LATEST_CLOCK = "clock", "header", "latest_clock"

_CONSTANT = re.compile(r"^\s*\S+\s+[A-Za-z0-9_]+\s*=")
_LE = struct.Struct("<iI")
_BE = struct.Struct(">iI")


def first_field_type(definition: str) -> str | None:
    """Type of the first field (not constant) of a .msg text, or None."""
    for line in definition.splitlines():
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if stripped.startswith("=" * 10):
            return None  # reached the nested definitions: the message has no fields
        if _CONSTANT.match(stripped):
            continue
        return stripped.split()[0]
    return None


def stamp_rule(type_name: str, definition: str) -> str:
    """How the log time of this type is chosen (see module docstring)."""
    if type_name == CLOCK_TYPE:
        return STAMP_CLOCK
    if first_field_type(definition) in HEADER_TYPES:
        return STAMP_HEADER
    return STAMP_LATEST_CLOCK


def leading_time_ns(cdr: bytes) -> int | None:
    """The builtin_interfaces/Time at the start of a CDR payload, in ns (None if too short).

    After the 4-byte encapsulation header: int32 sec, uint32 nanosec, in the byte order the
    encapsulation id says (odd id = little endian)."""
    if len(cdr) < 12:
        return None
    sec, nanosec = (_LE if cdr[1] & 1 else _BE).unpack_from(cdr, 4)
    return max(0, sec * 1_000_000_000 + nanosec)


class SinkQueue:
    """The part of a sink that callbacks touch: one FIFO of topic registrations and messages (so
    the writer sees them in the order they happened), the registration keys, and the wall/sim
    times of the first and last /clock message (the real-time factor). Call :meth:`register` and
    :meth:`put` from any thread."""

    _REGISTER = -1

    def __init__(self):
        self._queue: collections.deque = collections.deque()
        self.put = self._queue.append  # (key, cdr_bytes): the only work a callback does
        self._next_key = 0
        self._key_lock = threading.Lock()
        self.topic_of: dict[int, str] = {}
        self.max_backlog = 0
        self.error: BaseException | None = None
        # Wall/sim times of the first and last /clock message, for the real-time factor.
        self.clock_span: list[tuple[float, int]] = []

    def register(self, topic: str, type_name: str, definition: str,
                 offered_qos_profiles: Sequence[Mapping] = ()) -> int:
        """Queue a topic registration; returns the key to :meth:`put` its messages with."""
        with self._key_lock:
            key = self._next_key
            self._next_key += 1
        self.topic_of[key] = topic
        self._queue.append((self._REGISTER, (key, topic, type_name, definition,
                                             list(offered_qos_profiles))))
        return key

    def put_clock(self, item: tuple[int, bytes]) -> int | None:
        """:meth:`put` for /clock: also notes the wall time of arrival (real-time factor).
        Returns the clock value in ns (None: a payload too short to hold one)."""
        sim_ns = leading_time_ns(item[1])
        if sim_ns is not None:
            entry = (time.monotonic(), sim_ns)
            if len(self.clock_span) < 2:
                self.clock_span.append(entry)
            else:
                self.clock_span[1] = entry
        self._queue.append(item)
        return sim_ns

    @property
    def backlog(self) -> int:
        return len(self._queue)

    def real_time_factor(self) -> float | None:
        """Sim seconds per wall second between the first and last /clock message."""
        if len(self.clock_span) < 2:
            return None
        (w0, s0), (w1, s1) = self.clock_span[0], self.clock_span[-1]
        return (s1 - s0) / 1e9 / (w1 - w0) if w1 > w0 else None


class BagSink(SinkQueue):
    """A :class:`SinkQueue` drained into a BagWriter by one background thread (everything
    touching the BagWriter runs in the sink's thread)."""

    def __init__(self, bag: BagWriter, *, metadata_period: float = 5.0, idle_sleep: float = 0.005):
        super().__init__()
        self.bag = bag
        self._metadata_period = metadata_period
        self._idle_sleep = idle_sleep
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bag_sink", daemon=True)
        # Writer-thread state.
        self._channels: dict[int, int] = {}
        self._rules: dict[int, str] = {}
        self._last_ns: dict[int, int] = {}
        self._latest_clock_ns = 0
        self._clock_keys: set[int] = set()
        self.written = 0

    def start(self) -> None:
        self._thread.start()

    def close(self, final_metadata: Mapping[str, Mapping[str, Any]] | None = None,
              timeout: float | None = None) -> dict[str, int]:
        """Drain the queue, stop the thread, close the bag. Returns messages written per topic."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        else:
            self._drain()  # never started (or already stopped): write what is queued here
        for name, data in (final_metadata or {}).items():
            self.bag.add_metadata(name, {k: str(v) for k, v in data.items()})
        self.bag.close()
        if self.error is not None:
            raise RuntimeError(f"bag writer thread failed: {self.error!r}") from self.error
        return self.bag.message_counts

    # --- sink thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        next_refresh = time.monotonic() + self._metadata_period
        try:
            while True:
                if not self._queue:
                    if self._stop.is_set():
                        break
                    time.sleep(self._idle_sleep)
                self._drain()
                self.bag.flush()
                now = time.monotonic()
                if now >= next_refresh:
                    self.bag.refresh_metadata()
                    next_refresh = now + self._metadata_period
        except BaseException as exc:  # keep the node alive; close() reports it
            self.error = exc

    def _drain(self) -> None:
        queue = self._queue
        backlog = len(queue)
        if backlog > self.max_backlog:
            self.max_backlog = backlog
        popleft = queue.popleft
        channels, rules, last, write = self._channels, self._rules, self._last_ns, self.bag.write
        while queue:
            key, data = popleft()
            if key == self._REGISTER:
                self._add_topic(*data)
                continue
            rule = rules[key]
            if rule == STAMP_LATEST_CLOCK:
                t = self._latest_clock_ns
            else:
                t = leading_time_ns(data)
                if t is None:
                    t = self._latest_clock_ns
                if rule == STAMP_CLOCK:
                    self._latest_clock_ns = t
            previous = last.get(key, 0)
            if t < previous:
                t = previous
            last[key] = t
            write(channels[key], t, data)
            self.written += 1

    def _add_topic(self, key, topic, type_name, definition, qos) -> None:
        self._channels[key] = self.bag.add_topic(topic, type_name, qos, definition)
        self._rules[key] = stamp_rule(type_name, definition)
        self.bag.refresh_metadata()
