"""Host-wide reservation of a ROS_DOMAIN_ID for one run of the graph.

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` a domain ID needs to be unique per host only, but
random IDs collide (12 concurrent runs drawing from 70-101: two shared one, one hung, both recorded
wrong metrics). A run therefore reserves its ID the way ROS 2's own ``domain_coordinator`` package
(``ros-domain-coordinator``, pinned in the lock) does: it binds TCP port ``PORT_BASE + id`` and
keeps the socket open while it uses the ID. A bound port is a host-wide lock that needs no file or
server, and the kernel frees it when the process ends in any way (even SIGKILL): no stale locks.
Using the same port convention, our runs and ROS tests that use ``domain_coordinator`` keep out
of each other's domains. (``domain_coordinator.domain_id()`` itself is not called: it only hands
out 1-100 with no way to wait, and it swallows an ``OSError`` raised inside its ``with`` body.)

The range comes from ``--domain-range LO-HI`` or the environment variable ``ULPES_DOMAIN_RANGE``
(default 70-101: tests/ use 20-69 without reservation, and IDs above 101 are unsafe for Fast DDS
ports). A test can make it deliberately small.
"""
from __future__ import annotations

import os
import random
import socket
import time

try:  # the ROS 2 convention; the constant is repeated so the module imports without the wheel
    from domain_coordinator.impl import PORT_BASE
except ImportError:  # pragma: no cover
    PORT_BASE = 32768

RANGE_ENV = "ULPES_DOMAIN_RANGE"
DEFAULT_RANGE = (70, 101)
MAX_SAFE_ID = 101  # 0-101 are safe on every OS (233 fails: "port number is too high")


class NoFreeDomain(RuntimeError):
    """Every ID of the range is reserved by another run on this host."""


def parse_range(text: str | None = None) -> range:
    """'70-101' (or '97', or None for $ULPES_DOMAIN_RANGE, else 70-101) -> range(70, 102)."""
    text = text if text is not None else os.environ.get(RANGE_ENV, "")
    text = text.strip()
    if not text:
        lo, hi = DEFAULT_RANGE
    else:
        try:
            parts = [int(p) for p in text.split("-")]
            lo, hi = (parts[0], parts[0]) if len(parts) == 1 else parts
        except ValueError:
            raise ValueError(f"domain range {text!r}: expected LO-HI, e.g. 70-101") from None
    if not 0 <= lo <= hi <= MAX_SAFE_ID:
        raise ValueError(f"domain range {text!r}: need 0 <= LO <= HI <= {MAX_SAFE_ID}")
    return range(lo, hi + 1)


class DomainReservation:
    """A reserved ROS_DOMAIN_ID; the reservation lasts until :meth:`release` or process exit."""

    def __init__(self, domain: int, sock: socket.socket | None):
        self.domain, self._sock = domain, sock

    @property
    def held(self) -> bool:
        return self._sock is not None

    def release(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def try_reserve(domain: int) -> DomainReservation | None:
    """Reserve ``domain`` if no other process on this host holds it."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)  # not inherited by child processes
    try:
        s.bind(("", PORT_BASE + domain))
    except OSError:
        s.close()
        return None
    return DomainReservation(domain, s)


def free_domains(domains: range | None = None) -> list[int]:
    """The IDs of the range nobody holds right now (a snapshot: it can change at once)."""
    out = []
    for d in domains if domains is not None else parse_range():
        r = try_reserve(d)
        if r is not None:
            r.release()
            out.append(d)
    return out


def reserve_domain(domains: range | None = None, wait: float = 0.0, on_wait=None,
                   poll: float = 0.25) -> DomainReservation:
    """Reserve a free ID of ``domains`` (tried from a random start so concurrent callers rarely
    race for the same one); wait up to ``wait`` seconds for one to free up (``on_wait(msg)`` is
    called once when waiting starts), else raise :class:`NoFreeDomain`."""
    domains = domains if domains is not None else parse_range()
    deadline = time.monotonic() + wait
    told = False
    while True:
        start = random.randrange(len(domains))
        for i in range(len(domains)):
            r = try_reserve(domains[(start + i) % len(domains)])
            if r is not None:
                return r
        if time.monotonic() >= deadline:
            raise NoFreeDomain(
                f"no free ROS_DOMAIN_ID in {domains.start}-{domains.stop - 1}: every one is held "
                f"by another run on this host (widen it with --domain-range or ${RANGE_ENV}, or "
                "wait for a run to finish)")
        if on_wait is not None and not told:
            on_wait(f"all ROS domains {domains.start}-{domains.stop - 1} are in use on this host; "
                    f"waiting up to {wait:g} s for one to free up")
            told = True
        time.sleep(poll)


def domain_for_run(explicit: int | None, range_text: str | None, wait: float,
                   say=print) -> DomainReservation:
    """run_sim's domain: an explicit ``--domain N`` (reserved too if free, else used anyway with a
    warning: the caller asked for it), or a reserved free one of the range."""
    if explicit is not None:
        r = try_reserve(explicit)
        if r is None:
            say(f"run_sim: warning: ROS_DOMAIN_ID {explicit} is reserved by another run on this "
                "host; using it as asked")
            return DomainReservation(explicit, None)
        return r
    return reserve_domain(parse_range(range_text), wait=wait,
                          on_wait=lambda m: say(f"run_sim: {m}"))
