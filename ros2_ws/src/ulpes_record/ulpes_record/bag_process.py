"""The recorder's writing side in a process of its own (no rclpy): what :class:`BagSink` does in a
thread, done where it does not share the graph's interpreter lock.

Why: MCAP record building is Python (the ``mcap`` writer, ~5–7 µs a message) and a writer thread
in the graph's process takes the interpreter lock from the executor thousands of times a second:
in the one-process graph that contention cost more than the writing itself. Here the graph's
process only appends ``(key, cdr_bytes)`` to a deque (as before) and a shipping thread sends the
queue every ``period`` as one pickled batch through a pipe; the child (``python -m
ulpes_record.bag_process``) owns the :class:`~ulpes_record.bag_writer.BagWriter` and a
:class:`~ulpes_record.bag_sink.BagSink` and uses the other core.

:class:`ProcessBagSink` has BagSink's interface (``register``, ``put``, ``put_clock``, ``close``,
``real_time_factor``, ``max_backlog``, ``clock_span``) and the BagWriter calls the recorder makes
before its first message (``add_metadata``, ``add_attachment``, ``set_custom_data``).

Progress and failure: after each batch the child answers with how far it has written the gated
topics (``{"confirmed": ns}``, one line on its stdout, only when it advanced), which the parent's
reply thread makes :attr:`~ulpes_record.bag_sink.SinkQueue.confirmed_ns`: what the recorder
confirms to the lock-step plant is written, not merely queued in this process. A write that
fails (``ENOSPC``, ``EFBIG``: a full disk, a file-size limit) ends the child with
``{"failure": "disk full after N steps (<file>)"}``; so does the child's own end before the
parent closed it (``failure``: it stopped). The recorder then stops the run, naming the cause.

Failure behaviour: the child ignores SIGINT/SIGTERM (a Ctrl-C reaches the whole process group; the
recorder decides when the bag closes) and closes the bag when its input ends, so a recorder that
dies (even by SIGKILL) still leaves a complete bag of everything it shipped. A SIGKILL of the
whole group leaves what the MCAP's completed chunks hold, as with the thread.
"""
from __future__ import annotations

import io
import json
import pickle
import resource
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .bag_sink import BagSink, SinkQueue, write_failure
from .bag_writer import BagExistsError, BagWriter

_LENGTH = struct.Struct("<Q")
# Operations other than messages (key >= 0): (op, args).
_METADATA, _ATTACHMENT, _CUSTOM, _CLOSE = -2, -3, -4, -5  # -1: SinkQueue's registration


class ProcessBagSink(SinkQueue):
    """Parent side: queue in this process, BagWriter in a child process."""

    def __init__(self, folder: str | Path, *, chunk_size: int, compression: str,
                 period: float = 0.01):
        super().__init__()
        self._period = period
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._ship_loop, name="bag_ship", daemon=True)
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "ulpes_record.bag_process", str(folder), str(chunk_size),
             compression], stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
        reply = json.loads(self._proc.stdout.readline() or b'{"error": "OSError", '
                           b'"message": "the bag writer process did not start"}')
        if "error" in reply:
            self._proc.wait()
            cls = BagExistsError if reply["error"] == "BagExistsError" else OSError
            raise cls(reply["message"])
        self.folder = Path(reply["folder"])
        self._closing = False
        self._result: dict = {}  # the child's last word: {"counts": ...} or {"error": ...}
        self._replies = threading.Thread(target=self._read_replies, name="bag_replies",
                                         daemon=True)
        self._replies.start()

    def _read_replies(self) -> None:
        """The child's answers: progress as it goes, a failure, the final counts (or error)."""
        # Buffered from here on (the handshake's readline of the raw pipe took no byte more);
        # a raw pipe's readline reads one byte per system call.
        for line in io.BufferedReader(self._proc.stdout):
            try:
                reply = json.loads(line)
            except ValueError:
                continue
            if "confirmed" in reply:
                self.confirmed_ns = reply["confirmed"]
            elif "failure" in reply:
                self.failure = reply["failure"]
            else:
                self._result = reply
        if not self._closing and self.failure is None:  # it ended before we closed it
            code = self._proc.wait()
            if "error" in self._result:
                self.failure = f"bag writer process failed: {self._result['error']!r}"
            else:
                self.failure = (f"the bag writer process stopped (exit status {code})"
                                if code >= 0 else
                                f"the bag writer process was killed (signal {-code})")

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._queue.append((_METADATA, (name, dict(data))))

    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream",
                       create_time_ns: int = 0) -> None:
        self._queue.append((_ATTACHMENT, (name, data, media_type, create_time_ns)))

    def set_custom_data(self, data: Mapping[str, str]) -> None:
        self._queue.append((_CUSTOM, dict(data)))

    def start(self) -> None:
        self._thread.start()

    def close(self, final_metadata: Mapping[str, Mapping[str, Any]] | None = None,
              timeout: float | None = 60.0) -> dict[str, int]:
        """Ship what is queued, close the bag in the child; messages written per topic."""
        self._closing = True
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        self._queue.append((_CLOSE, {name: {k: str(v) for k, v in data.items()}
                                     for name, data in (final_metadata or {}).items()}))
        self._ship()
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            raise RuntimeError("the bag writer process did not finish in time") from None
        self._replies.join(timeout)
        if self.failure is not None:
            raise RuntimeError(self.failure)
        result = self._result
        if self.error is not None or "counts" not in result:
            # the child's own reason first: a broken pipe here only says that it stopped reading
            why = result.get("error") or self.error or f"exit status {self._proc.returncode}"
            raise RuntimeError(f"bag writer process failed: {why!r}")
        return result["counts"]

    # --- shipping thread -----------------------------------------------------------------------
    def _ship(self) -> None:
        queue = self._queue
        n = len(queue)
        if not n:
            return
        if self.error is not None or self.failure is not None:  # nowhere to go: let it go
            queue.clear()
            return
        if n > self.max_backlog:
            self.max_backlog = n
        popleft = queue.popleft
        batch = [popleft() for _ in range(n)]
        data = pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)
        try:
            _write_all(self._proc.stdin, _LENGTH.pack(len(data)) + data)
        except (BrokenPipeError, OSError) as exc:  # the child died: close() reports it
            self.error = exc

    def _ship_loop(self) -> None:
        while not self._stop.wait(self._period):
            self._ship()
        self._ship()


def _write_all(stream, data: bytes) -> None:
    """Write every byte to an unbuffered pipe.

    A raw ``write`` of more than the pipe's buffer returns early when a signal arrives after part
    of it went through (a profiler's attach, SIGCHLD, a Ctrl-C of the group): without the loop the
    rest of the batch is lost and the child's stream is out of step (it failed to unpickle).
    """
    view = memoryview(data)
    while view:
        written = stream.write(view)
        if written is None:  # non-blocking and full: not the case for our pipe, but be exact
            continue
        view = view[written:]


# --- child ------------------------------------------------------------------------------------
def _read_exact(stream, n: int) -> bytes | None:
    chunks = []
    while n:
        chunk = stream.read(n)
        if not chunk:
            return None
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


def _reply(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main(argv: list[str] | None = None) -> int:
    """``python -m ulpes_record.bag_process FOLDER CHUNK_SIZE COMPRESSION``; batches on stdin."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the recorder decides when the bag closes
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    folder, chunk_size, compression = (argv or sys.argv[1:])[:3]
    try:
        bag = BagWriter(folder, chunk_size=int(chunk_size), compression=compression)
    except (BagExistsError, OSError) as exc:
        _reply({"error": type(exc).__name__, "message": str(exc)})
        return 2
    _reply({"folder": str(bag.folder)})
    sink = BagSink(bag)  # its queue and log-time rules; drained here, no thread
    queue = sink._queue
    stdin = sys.stdin.buffer
    final = None
    confirmed = None
    next_refresh = time.monotonic() + sink._metadata_period
    try:
        while final is None:
            head = _read_exact(stdin, _LENGTH.size)
            if head is None:  # the recorder is gone: keep what it sent
                break
            body = _read_exact(stdin, _LENGTH.unpack(head)[0])
            if body is None:
                break
            for key, item in pickle.loads(body):
                if key >= 0 or key == BagSink._REGISTER:
                    queue.append((key, item))
                    continue
                sink._drain()  # everything before it, in order
                if key == _METADATA:
                    bag.add_metadata(*item)
                elif key == _ATTACHMENT:
                    bag.add_attachment(item[0], item[1], item[2], create_time_ns=item[3])
                elif key == _CUSTOM:
                    bag.set_custom_data(item)
                elif key == _CLOSE:
                    final = item
            sink._drain()
            bag.flush()
            if sink.confirmed_ns != confirmed:  # the recorder's answer to the plant's gate
                confirmed = sink.confirmed_ns
                _reply({"confirmed": confirmed})
            if time.monotonic() >= next_refresh:
                bag.refresh_metadata()
                next_refresh = time.monotonic() + sink._metadata_period
        final = dict(final or {})
        usage = resource.getrusage(resource.RUSAGE_SELF)  # what the writing cost, elsewhere
        final.setdefault("ulpes_sim.recording", {})["writer_cpu_s"] = \
            f"{usage.ru_utime + usage.ru_stime:.3f}"
        counts = sink.close(final)
    except OSError as exc:  # no room (or no file): what the completed chunks hold is the bag
        _reply({"failure": write_failure(exc, sink.clock_written, bag.mcap_path)})
        return 1
    except Exception as exc:  # reported to the recorder, which says so in its log
        _reply({"error": f"{type(exc).__name__}: {exc}"})
        return 1
    _reply({"counts": counts})
    return 0


if __name__ == "__main__":
    sys.exit(main())
