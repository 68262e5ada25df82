"""How a node's process ended, as data: exit codes with fixed meanings and an outcome record.

run_sim (or any supervisor) learns a node's outcome from its exit code and, when the environment
variable ``ULPES_OUTCOME_DIR`` names a folder, from ``<folder>/<node>.outcome.json`` that the
node writes as it stops (``{"node", "code", "status", "message"}``), never from log text. No
rclpy here.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

EXIT_OK = 0
EXIT_FAILED = 1           #: an error that has no code of its own (start-up timeout, crash, ...)
EXIT_BAD_PARAMETER = 2    #: a parameter was refused at start (name, value, allowed range logged)
EXIT_DIVERGED = 3         #: the plant's closed loop diverged (state restored, run stopped)
EXIT_DEADLINE = 4         #: a deadline miss with ``command.on_timeout: stop``
#: run_sim only: the graph ran, but its bag lacks steps of the plant's per-step topics (a
#: recorder killed): summary status ``incomplete: <topic>: <what is missing>``
EXIT_INCOMPLETE = 5

#: exit code -> short reason
REASONS = {EXIT_OK: "ok", EXIT_FAILED: "failed", EXIT_BAD_PARAMETER: "parameter error",
           EXIT_DIVERGED: "diverged", EXIT_DEADLINE: "deadline miss",
           EXIT_INCOMPLETE: "incomplete recording"}

OUTCOME_DIR_ENV = "ULPES_OUTCOME_DIR"


def describe_exit(code: int | None) -> str:
    """``parameter error (exit status 2)``, ``killed by signal SIGKILL``, ..."""
    if code is None:
        return "still running"
    if code < 0:
        import signal
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = str(-code)
        return f"killed by signal {name}"
    if code == EXIT_OK:
        return "exit status 0"
    return f"{REASONS.get(code, 'failed')} (exit status {code})"


def report(node: str, code: int, message: str) -> None:
    """Record this process's outcome for a supervisor (no-op unless ULPES_OUTCOME_DIR is set).

    The first report of a process wins: the root cause, not what followed from it."""
    folder = os.environ.get(OUTCOME_DIR_ENV)
    if not folder:
        return
    path = Path(folder) / f"{node}.outcome.json"
    if path.exists():
        return
    try:
        path.write_text(json.dumps({"node": node, "code": int(code),
                                    "status": REASONS.get(code, "failed"), "message": message}))
    except OSError:
        pass


def read_outcome(folder: Path, node: str) -> dict | None:
    """The outcome ``node`` reported into ``folder``, or None."""
    try:
        return json.loads((Path(folder) / f"{node}.outcome.json").read_text())
    except (OSError, ValueError):
        return None
