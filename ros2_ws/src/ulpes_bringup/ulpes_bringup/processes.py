"""Node processes of a run: start each in its own process group with its log, stop them all."""
from __future__ import annotations

import collections
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

_PRCTL = []  # libc's prctl, loaded in the parent: the child only calls it (no dlopen after fork)


def die_with_parent() -> None:
    """In the child (``preexec_fn``): get SIGTERM when the parent dies, even by SIGKILL (no
    orphan processes). Safe in a parent with threads (rclpy's): after the fork it makes one
    foreign call, loaded before the fork by :func:`prepare_die_with_parent`."""
    PR_SET_PDEATHSIG = 1
    (_PRCTL or [_load_prctl()])[0](PR_SET_PDEATHSIG, signal.SIGTERM)


def _load_prctl():
    import ctypes
    return ctypes.CDLL("libc.so.6", use_errno=True).prctl


def prepare_die_with_parent() -> None:
    """Load prctl in the parent (call before a ``Popen(preexec_fn=die_with_parent)``)."""
    if not _PRCTL:
        _PRCTL.append(_load_prctl())


def group_cpu_s(pgids) -> dict[int, float]:
    """CPU time (user + system, s) used so far by the processes of each process group in
    ``pgids``: a node's process and its children (the recorder's bag writer process), from one
    scan of /proc. A group with no process in /proc is left out."""
    wanted = set(pgids)
    ticks: dict[int, int] = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue  # gone meanwhile
        pgid = int(fields[2])
        if pgid in wanted:
            ticks[pgid] = ticks.get(pgid, 0) + int(fields[11]) + int(fields[12])
    hz = os.sysconf("SC_CLK_TCK")
    return {pgid: t / hz for pgid, t in ticks.items()}


class NodeProcess:
    """One node's process: its own process group, output to a log file (``log_dir/<log_name or
    name>.log``) and a tail buffer, SIGTERM when its parent dies."""

    def __init__(self, name: str, argv: list[str], env: dict, log_dir: Path,
                 cwd: str | Path | None = None, log_name: str | None = None):
        self.name = name
        self.tail: collections.deque[str] = collections.deque(maxlen=25)
        self.log_path = Path(log_dir) / f"{log_name or name}.log"
        self._log = open(self.log_path, "w")
        prepare_die_with_parent()
        self.proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     text=True, bufsize=1, start_new_session=True,
                                     preexec_fn=die_with_parent, cwd=cwd)
        self.lines_seen = threading.Event()
        self.watchers: list = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()
            self.tail.append(line.rstrip())
            for w in list(self.watchers):
                w(line)
        self._log.close()

    def poll(self):
        return self.proc.poll()

    def memory_kib(self, field: str = "VmRSS") -> int:
        """Resident memory of the node's process (VmRSS now, VmHWM its peak), KiB."""
        try:
            for line in open(f"/proc/{self.proc.pid}/status"):
                if line.startswith(field + ":"):
                    return int(line.split()[1])
        except OSError:
            pass
        return 0

    def signal(self, sig) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def wait(self, timeout: float) -> bool:
        try:
            self.proc.wait(timeout=max(0.0, timeout))
            return True
        except subprocess.TimeoutExpired:
            return False

    def finish_reading(self) -> None:
        self._reader.join(timeout=2.0)


def stop_all(nodes: dict) -> None:
    """Stop in reverse start order: plant (or the one-process graph, ``graph``) first, recorder
    last (it must see everything)."""
    if "plant" in nodes:
        p = nodes["plant"]
        p.signal(signal.SIGINT)
        p.wait(5.0)
    if "graph" in nodes:  # it halts the plant, lets the controllers answer, closes a hosted bag
        p = nodes["graph"]
        p.signal(signal.SIGINT)
        p.wait(20.0)
    if any(nodes[name].poll() is None for name in ("inner_loop", "outer_loop") if name in nodes):
        time.sleep(0.3)  # the controllers' processes answer the plant's final state
    for name in ("inner_loop", "outer_loop"):
        if name in nodes:
            nodes[name].signal(signal.SIGINT)
    for name in ("inner_loop", "outer_loop"):
        if name in nodes:
            nodes[name].wait(5.0)
    if "recorder" in nodes:
        nodes["recorder"].signal(signal.SIGINT)
        nodes["recorder"].wait(15.0)
    for node in nodes.values():  # the rest (the live view): asked first, too
        if node.poll() is None:
            node.signal(signal.SIGINT)
            node.wait(3.0)
    for node in nodes.values():  # no orphans, ever
        if node.poll() is None:
            node.signal(signal.SIGKILL)
            node.wait(2.0)
        node.finish_reading()


def exit_process(code: int | None):
    """End this process with ``code`` as a normal exit would (other threads joined, the atexit
    handlers run, the standard streams flushed) but without the interpreter's finalisation:
    tearing down numpy's, rclpy's, pybullet's and matplotlib's modules takes 0.1-0.3 s that a
    finished run_sim or graph waits for and does not need."""
    import atexit
    import sys

    for thread in threading.enumerate():
        if thread is not threading.current_thread() and not thread.daemon:
            thread.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(0 if code is None else int(code))
