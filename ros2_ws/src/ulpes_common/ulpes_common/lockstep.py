"""Lock-step bookkeeping shared by the nodes (no rclpy): inputs keyed by their step stamp.

In lock-step every message of step k carries the stamp t_k of the plant state it belongs to
(integer nanoseconds, exact). A node answers step k only once every input of step k is in, so the
result never depends on arrival order or machine load.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from ulpes_common.paramspec import ParamSpec

#: The controllers' ``mode`` (run_sim gives them the plant's).
CONTROLLER_MODE_PARAM = ParamSpec(
    "mode", "lockstep", "lockstep: answer every state in order (the plant waits for each "
    "answer); realtime: answer only the newest state held, dropping older unanswered ones "
    "(counted: skipped_states), so a controller that fell behind catches up at once; run_sim "
    "sets it to plant.mode", choices=("lockstep", "realtime"))

#: Sim time between the controllers' /diagnostics statuses (on the steps they answer).
STATUS_PERIOD_NS = 1_000_000_000


class StampInbox:
    """Latest messages per input, keyed by integer stamp; old stamps are discarded."""

    def __init__(self, inputs: tuple[str, ...], max_pending: int = 2000):
        self._slots: dict[str, dict[int, Any]] = {name: {} for name in inputs}
        self._max_pending = max_pending

    def put(self, name: str, stamp_ns: int, message: Any) -> None:
        slot = self._slots[name]
        slot[stamp_ns] = message
        if len(slot) > self._max_pending:  # a peer that never answers must not grow memory
            del slot[min(slot)]

    def get(self, name: str, stamp_ns: int) -> Any:
        return self._slots[name].get(stamp_ns)

    def pending(self, name: str) -> list[int]:
        return sorted(self._slots[name])

    def answer_newest(self, name: str, answer: Callable[[int], bool],
                      after: int | None = None) -> tuple[int | None, int]:
        """Real-time mode: ``answer(stamp)`` for the pending stamps of ``name`` later than
        ``after``, newest first, until one answers. Returns (the stamp answered or None, how many
        older ones it left unanswered: the caller drops them)."""
        pending = [s for s in self.pending(name) if after is None or s > after]
        for i in range(len(pending) - 1, -1, -1):
            if answer(pending[i]):
                return pending[i], i
        return None, 0

    def discard_through(self, stamp_ns: int) -> None:
        """Forget every input stamped at or before ``stamp_ns`` (that step is answered)."""
        for slot in self._slots.values():
            for s in [s for s in slot if s <= stamp_ns]:
                del slot[s]


class CachedCount:
    """A graph query (e.g. publisher count) refreshed at most every ``period`` wall seconds.

    Graph queries are cheap but not free; the per-step path asks this instead."""

    def __init__(self, query: Callable[[], int], period: float = 0.5):
        self._query, self._period = query, period
        self._value, self._at = 0, -float("inf")

    def __call__(self) -> int:
        now = time.monotonic()
        if now - self._at > self._period:
            self._value, self._at = self._query(), now
        return self._value

    def refresh(self) -> int:
        self._at = -float("inf")
        return self()


class CommandDelay:
    """A loop delay of ``steps`` plant steps (the plant's ``command.delay_steps``, d ≥ 0).

    ``push(command)`` takes the command answering step k (None = the safe command, also for a
    rejected one) and returns the one to apply over step k: the command that answered step
    k − d, or None (safe command) for the first d steps. d = 0 returns its argument itself, so
    an undelayed plant is unchanged bit for bit."""

    def __init__(self, steps: int):
        steps = int(steps)
        if steps < 0:
            raise ValueError(f"delay steps must be >= 0, got {steps}")
        self.steps = steps
        # A ring of d slots: the slot of step k holds the command of step k − d until it is read.
        self._ring: list[Any] = [None] * steps
        self._i = 0

    def push(self, command: Any) -> Any:
        if not self.steps:
            return command
        i = self._i
        out, self._ring[i] = self._ring[i], command
        self._i = i + 1 if i + 1 < self.steps else 0
        return out
