"""A ROS domain reserved host-wide for a test (the ``ulpes_domain`` fixture)."""
from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field


@dataclass
class Domain:
    """A reserved ``ROS_DOMAIN_ID``: ``id``, and ``env`` — this process's environment with the
    domain, discovery on this host only, no static peers and unbuffered logs, for the child
    processes a test starts (``subprocess.Popen(argv, env=domain.env)``)."""

    id: int
    env: dict[str, str] = field(repr=False)

    def __int__(self) -> int:
        return self.id

    def __str__(self) -> str:
        return str(self.id)


@contextlib.contextmanager
def reserve(range_text: str | None = None, wait: float = 300.0):
    """Reserve a free domain of ``range_text`` (default ``$ULPES_DOMAIN_RANGE``, else 70-101),
    waiting up to ``wait`` s for one; released on exit."""
    from ulpes_bringup import domains

    with domains.reserve_domain(domains.parse_range(range_text), wait=wait) as reservation:
        env = dict(os.environ, ROS_DOMAIN_ID=str(reservation.domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", RCUTILS_LOGGING_BUFFERED_STREAM="0",
                   PYTHONUNBUFFERED="1")
        env.pop("ROS_STATIC_PEERS", None)
        yield Domain(reservation.domain, env)
