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

and never decrease per topic (a smaller value is raised to the topic's previous one). Only the
run's time counts (:class:`RunClock`): a payload whose stamp cannot be read (an outside
publisher's bytes that are no message: not CDR, too short, a frame_id past the end, a nanosecond
count of a second or more; or, when its length is not its topic's last one, not a message of
the type at all: cut short, a tail of more than padding) and a /clock value that is not the
run's (before the latest, or wildly after it) are logged at their topic's previous log time (0
before its first message): they move no topic's time axis, do not extend it past its last
message, and set no clock. A well-formed header stamp more than :data:`STAMP_HORIZON_NS` ahead
of the clock (a publisher not on sim time) is logged as a message without a stamp is.

Progress: the writing side keeps :attr:`SinkQueue.confirmed_ns`, the sim time through which it has
written every message of the *gated* topics (``register(..., gated=True)``: the plant's per-step
topics, ``ulpes_common.recorder_gate``), the recorder's answer to the lock-step plant. A write
that fails (a full disk, a file-size limit) stops the writing and sets :attr:`SinkQueue.failure`
(:func:`write_failure`: ``disk full after N steps (<file>)``).
"""
from __future__ import annotations

import collections
import errno
import re
import struct
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

from ulpes_common import wire

from .bag_writer import BagWriter

CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
HEADER_TYPES = ("std_msgs/Header", "std_msgs/msg/Header")

STAMP_CLOCK, STAMP_HEADER, STAMP_LATEST_CLOCK = "clock", "header", "latest_clock"

_CONSTANT = re.compile(r"^\s*\S+\s+[A-Za-z0-9_]+\s*=")
_LE = struct.Struct("<iI")
_BE = struct.Struct(">iI")


#: Errors of a write that mean "no room": the disk (or the user's quota) is full, or the file
#: reached the process's size limit (RLIMIT_FSIZE).
DISK_FULL_ERRNOS = frozenset((errno.ENOSPC, errno.EFBIG, errno.EDQUOT))


def write_failure(exc: BaseException, steps: int, path) -> str:
    """The recorder's named error for a failed write: ``disk full after N steps (<file>)`` for
    :data:`DISK_FULL_ERRNOS`, else what failed. ``steps``: the /clock messages written before."""
    if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
        return f"disk full after {steps} steps ({path})"
    return f"writing the bag failed after {steps} steps ({path}): {type(exc).__name__}: {exc}"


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


#: How far ahead of the run's clock (the latest /clock that is one) a stamp or the next /clock
#: may be and still be the run's time. A recorded message leads the /clock written before it by
#: what the recorder's readers take between two reads (a lock-step plant runs at most
#: ``topics.RECORD_WINDOW`` steps ahead of its recorder); random bytes read as a stamp fall
#: anywhere in the 68 years of a 32-bit second count.
STAMP_HORIZON_NS = 60 * 1_000_000_000
_NS = 1_000_000_000
_HEADER_LE = struct.Struct("<iII")  # stamp.sec, stamp.nanosec, the frame_id's length
_HEADER_BE = struct.Struct(">iII")
_U32 = struct.Struct("<I").unpack_from


def header_stamp_ns(cdr: bytes) -> int | None:
    """The stamp of a payload whose type starts with a std_msgs/Header, in ns; None when it does
    not start with one: not plain CDR, too short, a negative second, a nanosecond count of a
    second or more, or a frame_id that runs past the end (what a byte-swapped header also
    shows)."""
    if len(cdr) < 16 or cdr[0] or cdr[1] > 1:
        return None
    sec, nanosec, n = (_HEADER_LE if cdr[1] else _HEADER_BE).unpack_from(cdr, 4)
    if sec < 0 or nanosec >= _NS or 16 + n > len(cdr):
        return None
    return sec * _NS + nanosec


def clock_value_ns(cdr: bytes) -> int | None:
    """A /clock payload's value in ns as the graph's nodes read it (``wire.clock_ns``: plain
    little-endian CDR, 12 bytes and padding), with a second count of 0 or more and a nanosecond
    count below a second; else None. Little-endian only: a Clock has no length that would tell
    a byte-swapped payload (a little-endian body behind a big-endian header) from a real one."""
    try:
        ns = wire.clock_ns(cdr)
    except wire.WireError:
        return None
    return ns if ns >= 0 and _U32(cdr, 8)[0] < _NS else None


class RunClock:
    """The run's sim time as a stream of /clock payloads shows it (one instance per stream):
    :attr:`ns`, the latest /clock value that is the run's (None before the first)."""

    def __init__(self):
        self.ns: int | None = None
        self._jump: int | None = None  # the last value that was not the run's: a jump's start?

    def clock(self, cdr: bytes) -> int | None:
        """The value of a /clock payload if it is the run's clock (and make it the latest),
        else None: a payload that is no Clock, or a value before the latest or more than
        :data:`STAMP_HORIZON_NS` after it. A value that is not the run's but is followed by one
        at most the horizon after it is a jump (a recorder that lost messages, a new run): that
        next value is taken."""
        v = clock_value_ns(cdr)
        if v is None:
            return None
        latest, jump = self.ns, self._jump
        if (latest is None or latest <= v <= latest + STAMP_HORIZON_NS
                or (jump is not None and jump <= v <= jump + STAMP_HORIZON_NS)):
            self.ns, self._jump = v, None
            return v
        self._jump = v
        return None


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
        #: The sim time (ns) through which every message of the gated topics is written (None:
        #: none yet); set by the writing side.
        self.confirmed_ns: int | None = None
        #: Why the writing stopped (:func:`write_failure`), None while it goes on.
        self.failure: str | None = None
        # Wall/sim times of the first and last /clock message, for the real-time factor.
        self.clock_span: list[tuple[float, int]] = []
        self._arrivals = RunClock()  # which /clock payloads count for it

    def register(self, topic: str, type_name: str, definition: str,
                 offered_qos_profiles: Sequence[Mapping] = (), gated: bool = False) -> int:
        """Queue a topic registration; returns the key to :meth:`put` its messages with.
        ``gated``: the topic counts for :attr:`confirmed_ns` (its messages carry the step's
        stamp: /clock or a header)."""
        with self._key_lock:
            key = self._next_key
            self._next_key += 1
        self.topic_of[key] = topic
        self._queue.append((self._REGISTER, (key, topic, type_name, definition,
                                             list(offered_qos_profiles), gated)))
        return key

    def put_clock(self, item: tuple[int, bytes]) -> int | None:
        """:meth:`put` for /clock: also notes the wall time of arrival (real-time factor) of a
        value that is the run's clock (:meth:`RunClock.clock`: no payload that is no Clock, no
        wild value). Returns that value in ns, else None."""
        sim_ns = self._arrivals.clock(item[1])
        if sim_ns is not None:
            entry = (time.monotonic(), sim_ns)
            span = self.clock_span
            if span and sim_ns < span[-1][1]:  # the clock went back (a new run): a new span
                del span[:]
            if len(span) < 2:
                span.append(entry)
            else:
                span[1] = entry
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
        self._clock = RunClock()  # the run's time, from the /clock payloads written
        # Per stamped topic: the length of its last message with a stamp of the run's (a payload
        # of another length is decoded whole before its stamp counts: a run's per-step topic
        # never changes it, so this costs nothing there), and its type.
        self._lengths: dict[int, int] = {}
        self._types: dict[int, tuple[str, str]] = {}
        self._decoders: dict[int, Any] = {}
        self._gated: list[int] = []
        self._topics_added = False
        self.written = 0
        self.clock_written = 0  # /clock messages (steps) written

    def start(self) -> None:
        self._thread.start()

    def close(self, final_metadata: Mapping[str, Mapping[str, Any]] | None = None,
              timeout: float | None = None) -> dict[str, int]:
        """Drain the queue, stop the thread, close the bag. Returns messages written per topic."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        elif self.failure is None:
            self._drain()  # never started (or already stopped): write what is queued here
        if self.failure is not None:  # the file cannot grow: what it holds is what is left
            raise RuntimeError(self.failure) from self.error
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
            self.fail(exc)

    def fail(self, exc: BaseException) -> None:
        """The writing stopped on ``exc``: say why (:attr:`failure`, for a failed write)."""
        self.error = exc
        if isinstance(exc, OSError):
            self.failure = write_failure(exc, self.clock_written, self.bag.mcap_path)

    def _drain(self) -> None:
        queue = self._queue
        backlog = len(queue)
        if backlog > self.max_backlog:
            self.max_backlog = backlog
        popleft = queue.popleft
        channels, rules, last, write = self._channels, self._rules, self._last_ns, self.bag.write
        clock, lengths = self._clock, self._lengths
        while queue:
            key, data = popleft()
            if key == self._REGISTER:
                self._add_topic(*data)
                continue
            rule = rules[key]
            previous = last.get(key, 0)
            if rule == STAMP_LATEST_CLOCK:
                t = clock.ns or 0
            elif rule == STAMP_CLOCK:
                t = clock.clock(data)
                if t is not None:
                    self.clock_written += 1
            else:
                t = header_stamp_ns(data)
                length = lengths.get(key, len(data))
                if t is not None and len(data) != length and not self._decodes(key, data):
                    t = None  # a valid header on bytes that are no message (cut short, a tail)
                if t is not None:
                    lengths[key] = len(data)
                    if clock.ns is not None and t > clock.ns + STAMP_HORIZON_NS:
                        t = clock.ns  # not on sim time: as a message without a stamp
            if t is None or t < previous:  # no stamp of the run's: the topic's last log time
                t = previous
            write(channels[key], t, data)
            last[key] = t
            self.written += 1
        if self._topics_added:  # metadata.yaml lists them (once per drain: it is fsynced)
            self._topics_added = False
            self.bag.refresh_metadata()
        if self._gated:
            self.confirmed_ns = min(last.get(k, -1) for k in self._gated)

    def _decodes(self, key: int, data: bytes) -> bool:
        """Whether ``data`` is a whole message of its topic's type, as the bag reader decodes it
        (``cdr_columns``: no more bytes after it than padding); True where that decoder does not
        cover the type (sequences of messages) or the byte order: its header was read."""
        if key not in self._decoders:  # (rosbags' parser: only once a length changes)
            from .cdr_columns import compile_flat_decoder

            self._decoders[key] = compile_flat_decoder(*self._types[key])
        decoder = self._decoders[key]
        return decoder is None or decoder.decodes(data) or not data[1]

    def _add_topic(self, key, topic, type_name, definition, qos, gated=False) -> None:
        self._channels[key] = self.bag.add_topic(topic, type_name, qos, definition)
        self._rules[key] = stamp_rule(type_name, definition)
        self._types[key] = (type_name, definition)
        if gated:
            self._gated.append(key)
        self._topics_added = True
