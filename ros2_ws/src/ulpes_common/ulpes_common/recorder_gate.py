"""Lossless lock-step recording: the recorders' progress message and the plant's gate on it (no
rclpy).

A recorder says on ``topics.RECORDER_PROGRESS`` (a ``std_msgs/Header``, as exact CDR bytes) how
far it has *written* the plant's per-step topics (``topics.GATED_TOPICS``): ``stamp`` is the
sim time through which every message of those topics it received is in its bag writer;
``frame_id`` names the recorder (host, process, node), so that several recorders are told
apart. Two stamps are reserved: ``sec`` = -1, nothing written yet; ``sec`` = 2^31 - 1, the bag
is closed (the recorder stops holding the plant).

The lock-step plant publishes the state of step k only while k <= c + W, where c is the step
the slowest recorder of the run confirmed and W = ``topics.RECORD_WINDOW``. Every writer of the
graph keeps the last ``topics.GRAPH_HISTORY_DEPTH`` (> W) messages, so no message a recorder has
not taken yet falls out of a writer's history, however long the recorder is stopped: the plant
waits instead (a starved process, a stalled disk). A reader that is not a recorder (Foxglove, a
user's echo) publishes no progress and never holds the graph, and neither does a recorder hosted
in the plant's process (the one-process graph): it takes the payloads at their publishers and
its writer process gets every one, so there is no history to outrun.
"""
from __future__ import annotations

import struct
from collections.abc import Callable

from ulpes_common.cdr import CdrWriter

NOTHING_SEC = -1
DONE_SEC = 2**31 - 1
_TIME = struct.Struct("<iI")
_U32 = struct.Struct("<I")


def encode_progress(recorder: str, stamp_ns: int | None, done: bool = False) -> bytes:
    """The progress payload of ``recorder``: written through ``stamp_ns`` (None: nothing yet),
    or ``done`` (its bag is closed)."""
    if done:
        sec, nanosec = DONE_SEC, 0
    elif stamp_ns is None or stamp_ns < 0:
        sec, nanosec = NOTHING_SEC, 0
    else:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    w = CdrWriter()
    w.time(sec, nanosec)
    w.string(recorder)
    return w.bytes()


class Progress:
    """A decoded progress payload: ``stamp_ns`` None for nothing written yet."""

    __slots__ = ("recorder", "stamp_ns", "done")

    def __init__(self, recorder: str, stamp_ns: int | None, done: bool):
        self.recorder, self.stamp_ns, self.done = recorder, stamp_ns, done


def decode_progress(data: bytes) -> Progress | None:
    """The progress in ``data``, or None for a payload that is not one (dropped, never raised:
    any process on the domain can publish on the topic)."""
    if len(data) < 17 or data[0] != 0 or data[1] != 1:
        return None
    sec, nanosec = _TIME.unpack_from(data, 4)
    (n,) = _U32.unpack_from(data, 12)
    if n < 1 or 16 + n > len(data) or nanosec >= 1_000_000_000:
        return None
    name = bytes(data[16:16 + n - 1]).decode(errors="replace")
    if sec == DONE_SEC:
        return Progress(name, None, True)
    if sec < 0:
        return Progress(name, None, False)
    return Progress(name, sec * 1_000_000_000 + nanosec, False)


class RecorderGate:
    """The plant's view of its recorders: :attr:`limit` is the last step it may publish now.

    ``recorders()`` counts the recorders there are (the matched publishers of the progress
    topic); each one's confirmation comes through :meth:`on_progress`. A recorder counted but
    not heard from yet holds the plant at step W (as one that wrote nothing); with none, nothing
    is held. A recorder that vanished without its closing message (killed) is forgotten once the
    count says it is gone: the one with the oldest confirmation goes first.

    The per-step cost is one comparison with :attr:`limit` (``step > gate.limit``); only then
    :meth:`refresh` recomputes it."""

    __slots__ = ("window", "_dt_ns", "_recorders", "_confirmed", "limit")

    def __init__(self, window: int, dt_ns: int, recorders: Callable[[], int]):
        self.window, self._dt_ns, self._recorders = int(window), int(dt_ns), recorders
        self._confirmed: dict[str, int] = {}  # recorder -> its last confirmed step (-1: none)
        self.limit = -1  # nothing may be published before the first refresh

    def on_progress(self, progress: Progress) -> None:
        if progress.done:
            self._confirmed.pop(progress.recorder, None)
            return
        step = -1 if progress.stamp_ns is None else progress.stamp_ns // self._dt_ns
        if step > self._confirmed.get(progress.recorder, -2):
            self._confirmed[progress.recorder] = step

    def refresh(self) -> float:
        """Recompute and return :attr:`limit` (inf: no recorder holds the plant)."""
        count = self._recorders()
        confirmed = self._confirmed
        while len(confirmed) > count:  # gone without saying so
            del confirmed[min(confirmed, key=confirmed.get)]
        if count <= 0:
            self.limit = float("inf")
        else:  # one counted but not heard from yet has written nothing
            slowest = min(confirmed.values()) if len(confirmed) == count else -1
            self.limit = slowest + self.window
        return self.limit

    def allows(self, step: int) -> bool:
        """Whether the state of ``step`` may be published now."""
        return step <= self.limit or step <= self.refresh()

    def confirmed(self) -> dict[str, int]:
        """{recorder: its last confirmed step} (a copy)."""
        return dict(self._confirmed)
