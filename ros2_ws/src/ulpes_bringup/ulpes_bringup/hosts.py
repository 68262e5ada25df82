"""The graph split across hosts: discovery beyond localhost, who runs where, and the link.

One run of the graph may span several computers: run_sim on the plant's host starts the nodes
named by ``--nodes`` (the plant, the recorder) and ``run_sim --join --nodes outer_loop,inner_loop``
on another host starts the rest with the same parameters. This module holds what that needs
apart from starting processes:

* :class:`Discovery`: how the hosts find each other, one value (``--discovery`` or
  ``$ULPES_DISCOVERY``): ``localhost`` (the default, one host only), ``subnet`` (multicast on
  the local network: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``), ``peers=A[,B...]`` (unicast to
  the listed hosts: ``ROS_STATIC_PEERS``), or ``server=ADDR[:PORT]`` (a Fast DDS discovery
  server: ``ROS_DISCOVERY_SERVER``; run_sim starts ``fast-discovery-server`` itself on the host
  that has ADDR). :meth:`Discovery.environment` is the node processes' environment for it.
* :func:`split_refusal`: a split run needs an explicit ``--domain`` (the host-wide reservation
  of ``domains.py`` cannot see other hosts) or a discovery server.
* :func:`host_info`: this host's name, IPv4 addresses and nodes, as recorded in the run folder
  (``hosts.json``) and announced to the other hosts.
* :class:`HostLink`: the supervisors' own participant (not a node of the graph): it announces
  this host on :data:`HOSTS_TOPIC` every :data:`HEARTBEAT_PERIOD` wall seconds and hears the
  others, so the plant's host can say which node ran where and whether a host went silent (the
  link is down) when the plant misses a command, and a joined host can stop its nodes when the
  plant's host has finished or fallen silent.
"""
from __future__ import annotations

import json
import os
import socket
import struct
import threading
import time
from dataclasses import dataclass

DISCOVERY_ENV = "ULPES_DISCOVERY"
DISCOVERY_KINDS = ("localhost", "subnet", "peers", "server")
DEFAULT_SERVER_PORT = 11811  # Fast DDS's default discovery server port
#: The supervisors' announcements (std_msgs/String, JSON of :func:`host_info` plus ``state``
#: and ``seq``). Not a topic of the graph's nodes (``ulpes_common.topics.PUBLISHED``): only run_sim
#: publishes it, and only in a split run.
HOSTS_TOPIC = "/ulpes/run/hosts"
#: The environment variables that choose discovery (ROS 2 Jazzy's and Fast DDS's).
DISCOVERY_VARIABLES = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS",
                       "ROS_DISCOVERY_SERVER", "ROS_SUPER_CLIENT")
HOSTS_TYPE = "std_msgs/msg/String"
#: Wall seconds between two announcements of a host.
HEARTBEAT_PERIOD = 0.25


class DiscoveryError(ValueError):
    """A ``--discovery`` value that cannot be used; the message says what is expected."""


@dataclass(frozen=True)
class Discovery:
    """How the hosts of a run find each other (see the module docstring)."""

    kind: str = "localhost"
    peers: tuple[str, ...] = ()
    server: tuple[str, int] | None = None

    def __str__(self) -> str:
        if self.kind == "peers":
            return "peers=" + ",".join(self.peers)
        if self.kind == "server":
            return f"server={self.server[0]}:{self.server[1]}"
        return self.kind

    @property
    def beyond_localhost(self) -> bool:
        return self.kind != "localhost"

    def environment(self, base: dict) -> dict:
        """``base`` with the ROS 2 Jazzy discovery variables for this method (the others
        removed, so an inherited one does not mix in)."""
        env = dict(base)
        for name in DISCOVERY_VARIABLES:
            env.pop(name, None)
        if self.kind == "localhost":
            env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        elif self.kind == "subnet":
            env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
        elif self.kind == "peers":  # unicast to the peers, no multicast; this host as usual
            env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
            env["ROS_STATIC_PEERS"] = ";".join(self.peers)
        else:  # Fast DDS reads them itself: every participant is a client of that server,
            # a super client: a plain one learns only of the writers of topics it already
            # reads, and the recorder (which subscribes to what it sees published) and the
            # start-up gates (which count publishers and readers) would wait forever.
            env["ROS_DISCOVERY_SERVER"] = f"{self.server[0]}:{self.server[1]}"
            env["ROS_SUPER_CLIENT"] = "TRUE"
        return env

    def serves_here(self, addresses=None) -> bool:
        """A discovery server whose address is one of this host's: run_sim starts it."""
        if self.kind != "server":
            return False
        return self.server[0] in (local_addresses() if addresses is None else addresses)

    def server_command(self) -> list[str]:
        """argv of the Fast DDS discovery server (the ``fast-discovery-server`` of the venv)."""
        import shutil
        import sys
        from pathlib import Path

        exe = Path(sys.executable).parent / "fast-discovery-server"
        path = str(exe) if exe.exists() else (shutil.which("fast-discovery-server")
                                              or "fast-discovery-server")
        return [path, "-i", "0", "-l", self.server[0], "-p", str(self.server[1])]


def parse_discovery(text: str | None = None) -> Discovery:
    """``localhost``, ``subnet``, ``peers=10.0.0.2,10.0.0.3`` or ``server=10.0.0.1[:11811]``
    (None: ``$ULPES_DISCOVERY``, else localhost)."""
    text = (os.environ.get(DISCOVERY_ENV, "") if text is None else text).strip()
    if not text:
        return Discovery()
    kind, _, value = text.partition("=")
    kind = kind.strip().lower()
    if kind in ("localhost", "subnet") and not value:
        return Discovery(kind)
    if kind == "peers":
        peers = tuple(p.strip() for p in value.replace(";", ",").split(",") if p.strip())
        if not peers:
            raise DiscoveryError("--discovery peers=ADDR[,ADDR...]: name at least one host")
        return Discovery("peers", peers=peers)
    if kind == "server":
        addr, _, port = value.strip().partition(":")
        if not addr:
            raise DiscoveryError("--discovery server=ADDR[:PORT]: name the server's address")
        try:
            port_n = int(port) if port else DEFAULT_SERVER_PORT
        except ValueError:
            raise DiscoveryError(f"--discovery {text}: port {port!r} is not a number") from None
        return Discovery("server", server=(addr, port_n))
    raise DiscoveryError(f"--discovery {text!r}: expected localhost, subnet, "
                         "peers=ADDR[,ADDR...] or server=ADDR[:PORT]")


def split_refusal(split: bool, explicit_domain: int | None, discovery: Discovery) -> str | None:
    """Why a run may not start as asked (None: it may). A split run (``--nodes`` a subset, or
    ``--join``) needs ``--domain N`` given on every host, or a discovery server: the host-wide
    reservation of a free domain sees only this host, so each host would pick its own."""
    if split and explicit_domain is None and discovery.kind != "server":
        return ("a run split across hosts (--nodes or --join) needs the same --domain N on "
                "every host (a domain reserved here is free on this host only; the other hosts "
                "cannot see it) or --discovery server=ADDR")
    return None


def split_domain(explicit: int | None, discovery: Discovery, environ=None) -> int | None:
    """The domain of a split run: ``--domain N``; with a discovery server and no ``--domain``,
    ``$ROS_DOMAIN_ID`` else 0, which every host computes alike (the ID must be the same on all
    hosts even then: participants a server introduced but on different IDs exchange no data,
    measured); None: reserve one on this host (a run on one host)."""
    if explicit is not None or discovery.kind != "server":
        return explicit
    text = (os.environ if environ is None else environ).get("ROS_DOMAIN_ID", "").strip()
    return int(text) if text.isdigit() else 0


def local_addresses() -> list[str]:
    """This host's IPv4 addresses (network stack of this process), loopback last."""
    import fcntl

    found = []
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _, name in socket.if_nameindex():
            try:
                raw = fcntl.ioctl(s.fileno(), 0x8915,  # SIOCGIFADDR
                                  struct.pack("256s", name.encode()[:15]))
            except OSError:  # no IPv4 address on it
                continue
            found.append(socket.inet_ntoa(raw[20:24]))
    finally:
        s.close()
    return sorted(set(found), key=lambda a: (a.startswith("127."), a))


def host_info(nodes, role: str) -> dict:
    """What a run folder records about this host: name, addresses, role (``plant host`` or
    ``joined``), nodes and run_sim's pid."""
    return {"hostname": socket.gethostname(), "addresses": local_addresses(),
            "role": role, "nodes": list(nodes), "pid": os.getpid()}


def where(node: str, hosts: list[dict]) -> dict | None:
    """The host record that ran ``node`` (None: no host announced it)."""
    return next((h for h in hosts if node in h.get("nodes", ())), None)


def describe_host(host: dict | None) -> str:
    if not host:
        return "a host that never announced itself"
    addrs = [a for a in host.get("addresses", ()) if not a.startswith("127.")]
    return f"host {host.get('hostname', '?')} ({', '.join(addrs) or 'loopback only'})"


class HostLink:
    """run_sim's own participant in a split run (see the module docstring): announces ``info``
    every :data:`HEARTBEAT_PERIOD` and records every other host's last announcement with the
    wall time it arrived. Uses the ROS environment of this process (domain, discovery)."""

    def __init__(self, info: dict, domain: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import String

        self.info = dict(info, state="running", seq=0)
        self._String = String
        self._lock = threading.Lock()
        self.others: dict[str, dict] = {}    # key (hostname:pid) -> last announcement
        self.heard: dict[str, float] = {}    # key -> time.monotonic() of its last announcement
        self._context = Context()
        rclpy.init(context=self._context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self._node = rclpy.create_node(f"ulpes_host_{os.getpid()}", context=self._context,
                                       start_parameter_services=False)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub = self._node.create_publisher(String, HOSTS_TOPIC, qos)
        self._node.create_subscription(String, HOSTS_TOPIC, self._on_announcement, QoSProfile(
            depth=50, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self._node.create_timer(HEARTBEAT_PERIOD, self._announce)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._stop = threading.Event()
        self._announce()
        self._thread = threading.Thread(target=self._spin, name="host-link", daemon=True)
        self._thread.start()

    def _key(self, info: dict) -> str:
        return f"{info.get('hostname')}:{info.get('pid')}:{','.join(info.get('addresses', ()))}"

    def _on_announcement(self, msg) -> None:
        try:
            info = json.loads(msg.data)
        except ValueError:
            return
        if self._key(info) == self._key(self.info):
            return
        with self._lock:
            self.others[self._key(info)] = info
            self.heard[self._key(info)] = time.monotonic()

    def _announce(self) -> None:
        with self._lock:
            self.info["seq"] += 1
            data = json.dumps(self.info)
        self._pub.publish(self._String(data=data))

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down under us at close
                return

    def set_state(self, state: str, **extra) -> None:
        """``running``, ``finished`` (the plant's host, as its run ends, with ``status``: its
        summary's) or ``stopped`` (a joined host, once its nodes have stopped)."""
        with self._lock:
            self.info["state"] = state
            self.info.update(extra)
        self._announce()

    def hosts(self) -> list[dict]:
        """Every other host heard so far (its last announcement), with ``silent_s``: wall
        seconds since it was last heard."""
        now = time.monotonic()
        with self._lock:
            return [dict(info, silent_s=round(now - self.heard[k], 3))
                    for k, info in self.others.items()]

    def host_of(self, node: str) -> dict | None:
        return where(node, self.hosts())

    def close(self, flush: float = 0.0) -> None:
        """Leave the domain, after up to ``flush`` s for the other hosts to acknowledge the last
        announcement."""
        if flush > 0:
            from rclpy.duration import Duration
            try:
                self._pub.wait_for_all_acked(Duration(seconds=flush))
            except Exception:
                pass
        self._stop.set()
        self._thread.join(timeout=2.0)
        try:
            self._node.destroy_node()
        finally:
            self._context.try_shutdown()


#: A host not heard for longer than this (wall s) when the plant missed a command: the link to it
#: is down (heard more recently: the host is up and its node stopped answering).
SILENT_AFTER = 2 * HEARTBEAT_PERIOD


def upstream_remote(local) -> list[str]:
    """The nodes not started here that the plant's inputs come from, nearest first (the torque
    command's publisher, then what it waits for), from the graph's topic table."""
    from ulpes_common import topics

    found, frontier, seen = [], ["plant"], {"plant"}
    while frontier:
        node = frontier.pop(0)
        for topic in topics.SUBSCRIBED.get(node, ()):
            publisher = topics.TOPICS[topic].publisher
            if publisher in seen:
                continue
            seen.add(publisher)
            frontier.append(publisher)
            if publisher not in local:
                found.append(publisher)
    return found


def missing_node(reason: str, local, others: list[dict]) -> tuple[str, str]:
    """(node, reason) of the plant's deadline miss in a split run: the first remote node the
    plant's command depends on, its host, and whether that host went silent (the link)."""
    remote = upstream_remote(local)
    if not remote:
        return "plant", reason
    node = remote[0]
    host = where(node, others)
    if host is None:
        link = "its host never announced itself (started with start_node.py?)"
    elif host["silent_s"] > SILENT_AFTER:
        link = (f"nothing heard from {describe_host(host)} for {host['silent_s']:.1f} s: "
                "the link to it is down")
    else:
        link = f"{describe_host(host)} is still heard: the node itself stopped answering"
    return node, f"no command from it ({reason}); {link}"


def write_hosts_record(path, everyone: list[dict], discovery: Discovery, domain: int) -> dict:
    """``hosts.json`` of the run folder: every host (name, addresses, role, nodes) and, per
    node, where it ran. Returns {node: "hostname (addresses)"}."""
    from pathlib import Path

    placement = {}
    for host in everyone:
        for node in host.get("nodes", ()):
            placement[node] = {"hostname": host.get("hostname"),
                               "addresses": host.get("addresses", []),
                               "role": host.get("role")}
    Path(path).write_text(json.dumps({"discovery": str(discovery), "ros_domain_id": domain,
                                      "hosts": everyone, "nodes": placement}, indent=2))
    return {n: describe_host(p).removeprefix("host ") for n, p in placement.items()}
