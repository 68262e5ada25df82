"""Several hosts on one machine: Linux network namespaces joined by a veth pair (the
``ulpes_hosts`` fixture).

Each namespace is a separate network stack (its own interfaces, addresses, routes and ports), so
the graph's nodes in two of them talk to each other only over the veth link, as two computers do
over a cable: discovery, the per-step traffic and its repairs all cross it, and
:meth:`Hosts.link_down` cuts it. The harness needs root (``ip netns add``); :func:`unavailable`
says why it cannot run here, for a skip.

    with Hosts.create() as net:          # two namespaces "a" and "b", 10.<x>.<y>.1 and .2
        proc = subprocess.Popen(net["a"].command(["python3", "scripts/run_sim.py", ...]))
        net.link_down(); net.link_up()
    # namespaces (and the veth pair with them) deleted, every process left in them killed

Processes in a namespace see the same files and shared memory as everyone else: Fast DDS's
shared-memory transport could still connect two of them, so :data:`UDP_ONLY` (an environment
for the processes started inside) keeps the traffic on the network, as between two hosts.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass

#: Environment for processes in a namespace: Fast DDS's UDPv4 transport only (no shared memory,
#: which would bypass the link between two "hosts" of one machine).
UDP_ONLY = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
PREFIX = "ulpes-t"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check,
                          timeout=20)


def unavailable() -> str | None:
    """Why network namespaces cannot be made here (None: they can)."""
    if shutil.which("ip") is None:
        return "the `ip` command (iproute2) is not installed"
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add)"
    probe = f"{PREFIX}{os.getpid()}-probe"
    try:
        made = _ip("netns", "add", probe, check=False)
        if made.returncode != 0:
            return f"ip netns add failed: {made.stderr.strip()}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


@dataclass
class Namespace:
    """One "host": namespace ``name``, its end of the link ``interface`` with ``address``."""

    name: str
    interface: str
    address: str

    def command(self, argv: list[str]) -> list[str]:
        """``argv`` run inside this namespace."""
        return ["ip", "netns", "exec", self.name, *argv]

    def pids(self) -> list[int]:
        out = _ip("netns", "pids", self.name, check=False).stdout
        return [int(p) for p in out.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale() -> list[str]:
    """Delete namespaces this harness left behind in processes that no longer exist (named
    ``ulpes-t<pid>-...``); returns their names. Those of live processes are left alone."""
    removed = []
    for line in _ip("netns", "list", check=False).stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        if not name.startswith(PREFIX):
            continue
        digits = name[len(PREFIX):].split("-")[0]
        if digits.isdigit() and not _alive(int(digits)):
            _kill_inside(Namespace(name, "", ""))
            _ip("netns", "del", name, check=False)
            removed.append(name)
    return removed


def _kill_inside(ns: Namespace, grace: float = 5.0) -> None:
    """SIGTERM, then SIGKILL, every process still in ``ns`` (all of them were started in it
    by the test that made it)."""
    pids = ns.pids()
    for pid in pids:
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + grace
    while pids and time.monotonic() < deadline:
        pids = [p for p in pids if _alive(p)]
        time.sleep(0.05)
    for pid in ns.pids():
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


class Hosts:
    """Namespaces ``a``, ``b`` (names of :meth:`create`) joined by one veth pair, addresses
    ``10.<x>.<y>.1``, ``.2``/24, loopback up, and a multicast route (224.0.0.0/4) on the link
    for DDS's multicast discovery."""

    def __init__(self, tag: str):
        self.tag = tag
        self.hosts: dict[str, Namespace] = {}
        self._made: list[str] = []

    @classmethod
    def create(cls, names=("a", "b")) -> Hosts:
        if len(names) != 2:
            raise ValueError("one veth pair joins two namespaces")
        remove_stale()
        tag = f"{PREFIX}{os.getpid()}-{int(time.monotonic() * 1000) % 100000}"
        net = cls(tag)
        x, y = (os.getpid() >> 8) % 200 + 20, os.getpid() % 250 + 1
        try:
            for i, name in enumerate(names):
                ns = f"{tag}-{name}"
                _ip("netns", "add", ns)
                net._made.append(ns)
                net.hosts[name] = Namespace(ns, f"veth{i}", f"10.{x}.{y}.{i + 1}")
            a, b = (net.hosts[n] for n in names)
            # Created inside the first namespace, the peer moved to the second: no interface
            # ever exists in the machine's own namespace (no name clash, no stray traffic).
            _ip("-n", a.name, "link", "add", a.interface, "type", "veth", "peer", "name",
                b.interface, "netns", b.name)
            for ns in (a, b):
                _ip("-n", ns.name, "link", "set", "lo", "up")
                _ip("-n", ns.name, "addr", "add", f"{ns.address}/24", "dev", ns.interface)
                _ip("-n", ns.name, "link", "set", ns.interface, "up", "multicast", "on")
                _ip("-n", ns.name, "route", "add", "224.0.0.0/4", "dev", ns.interface)
        except BaseException:
            net.close()
            raise
        return net

    def __getitem__(self, name: str) -> Namespace:
        return self.hosts[name]

    def _ends(self):
        return list(self.hosts.values())

    def link_down(self) -> None:
        """Cut the cable: both ends of the veth pair down (nothing gets through, no error to
        the senders, as when a cable is pulled)."""
        for ns in self._ends():
            _ip("-n", ns.name, "link", "set", ns.interface, "down")

    def link_up(self) -> None:
        for ns in self._ends():
            _ip("-n", ns.name, "link", "set", ns.interface, "up")
            # the multicast route goes with the link: put it back
            _ip("-n", ns.name, "route", "replace", "224.0.0.0/4", "dev", ns.interface)

    def pids(self) -> dict[str, list[int]]:
        """{namespace: pids of the processes in it}."""
        return {name: ns.pids() for name, ns in self.hosts.items()}

    def close(self) -> None:
        """Kill whatever still runs inside, delete the namespaces (the veth pair goes with
        them). Safe to call twice."""
        for name in list(self._made):
            ns = Namespace(name, "", "")
            _kill_inside(ns)
            _ip("netns", "del", name, check=False)
            self._made.remove(name)

    def __enter__(self) -> Hosts:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
