"""A run split across hosts, without a graph: the discovery choice and its ROS variables, the
refusal without an explicit domain, the nodes each host starts, who is missing when the plant
misses a command."""
import argparse

import pytest

from ulpes_bringup import hosts
from ulpes_bringup.nodes import GRAPH_PROCESS, process_plan


def test_discovery_specs_and_their_environment():
    base = {"ROS_STATIC_PEERS": "old", "ROS_DISCOVERY_SERVER": "old:1", "KEEP": "1"}
    local = hosts.parse_discovery("localhost").environment(base)
    assert local["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and local["KEEP"] == "1"
    assert "ROS_STATIC_PEERS" not in local and "ROS_DISCOVERY_SERVER" not in local
    subnet = hosts.parse_discovery("subnet").environment(base)
    assert subnet["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and "ROS_STATIC_PEERS" not in subnet
    peers = hosts.parse_discovery("peers=10.0.0.2, 10.0.0.3")
    assert peers.peers == ("10.0.0.2", "10.0.0.3") and str(peers) == "peers=10.0.0.2,10.0.0.3"
    assert peers.environment(base)["ROS_STATIC_PEERS"] == "10.0.0.2;10.0.0.3"
    server = hosts.parse_discovery("server=10.0.0.1")
    assert server.server == ("10.0.0.1", hosts.DEFAULT_SERVER_PORT)
    env = hosts.parse_discovery("server=10.0.0.1:11900").environment(base)
    assert env["ROS_DISCOVERY_SERVER"] == "10.0.0.1:11900" and env["ROS_SUPER_CLIENT"] == "TRUE"
    assert "ROS_AUTOMATIC_DISCOVERY_RANGE" not in env and "ROS_STATIC_PEERS" not in env
    assert server.serves_here(["10.0.0.1", "127.0.0.1"]) and not server.serves_here(["10.0.0.2"])
    assert server.server_command()[-4:] == ["-l", "10.0.0.1", "-p", "11811"]


def test_discovery_comes_from_the_environment_variable(monkeypatch):
    monkeypatch.setenv(hosts.DISCOVERY_ENV, "subnet")
    assert hosts.parse_discovery().kind == "subnet"
    monkeypatch.delenv(hosts.DISCOVERY_ENV)
    assert hosts.parse_discovery().kind == "localhost"


@pytest.mark.parametrize("bad", ["wan", "peers=", "server=", "server=10.0.0.1:http",
                                 "subnet=10.0.0.1"])
def test_bad_discovery_specs_are_refused(bad):
    with pytest.raises(hosts.DiscoveryError):
        hosts.parse_discovery(bad)


def test_a_split_run_needs_an_explicit_domain_or_a_server():
    local, server = hosts.Discovery(), hosts.parse_discovery("server=10.0.0.1")
    assert "--domain" in hosts.split_refusal(True, None, local)
    assert "--domain" in hosts.split_refusal(True, None, hosts.parse_discovery("subnet"))
    assert hosts.split_refusal(True, 42, local) is None
    assert hosts.split_refusal(True, None, server) is None
    assert hosts.split_refusal(False, None, local) is None


def test_local_addresses_include_loopback_last():
    found = hosts.local_addresses()
    assert "127.0.0.1" in found and found[-1].startswith("127.")


def test_each_host_starts_only_its_nodes():
    plant_host = process_plan("one-process", "p.yaml", True, nodes=["plant", "recorder"])
    assert [name for name, _ in plant_host] == [GRAPH_PROCESS]
    assert "recorder,plant" in " ".join(plant_host[0][1])
    controllers = process_plan("one-process", "p.yaml", True, nodes=["outer_loop", "inner_loop"])
    assert "outer_loop,inner_loop" in " ".join(controllers[0][1])
    per_node = process_plan("per-node", "p.yaml", True, nodes=["inner_loop", "plant"])
    assert [name for name, _ in per_node] == ["inner_loop", "plant"]
    assert [n for n, _ in process_plan("per-node", "p.yaml", False, nodes=["recorder"])] == []
    with pytest.raises(ValueError):
        process_plan("per-node", "p.yaml", True, nodes=["planet"])


def test_local_nodes_of_the_command_line():
    from ulpes_bringup.run import local_nodes

    def ask(nodes=None, join=False, no_record=False):
        return local_nodes(argparse.Namespace(nodes=nodes, join=join, no_record=no_record))

    assert ask() == (["recorder", "outer_loop", "inner_loop", "plant"], None)
    assert ask(join=True) == (["outer_loop", "inner_loop"], None)
    assert ask("plant,recorder", no_record=True) == (["plant"], None)
    assert "--join starts controllers only" in ask("plant", join=True)[1]
    assert "without the plant" in ask("outer_loop")[1]
    assert "unknown" in ask("plant,planet")[1]


def test_the_missing_node_is_the_nearest_remote_one_and_the_link_is_named():
    joined = {"hostname": "exo-pc", "addresses": ["10.0.0.2", "127.0.0.1"],
              "nodes": ["outer_loop", "inner_loop"], "silent_s": 3.0}
    node, why = hosts.missing_node("deadline miss", ["plant", "recorder"], [joined])
    assert node == "inner_loop" and "exo-pc (10.0.0.2)" in why and "link to it is down" in why
    node, why = hosts.missing_node("deadline miss", ["plant"], [dict(joined, silent_s=0.1)])
    assert node == "inner_loop" and "still heard" in why
    assert hosts.upstream_remote(["plant", "inner_loop"]) == ["outer_loop"]
    node, why = hosts.missing_node("deadline miss", ["plant", "inner_loop"], [joined])
    assert node == "outer_loop"
    assert hosts.missing_node("deadline miss", ["plant", "inner_loop", "outer_loop"], []) == (
        "plant", "deadline miss")
    node, why = hosts.missing_node("deadline miss", ["plant"], [])
    assert node == "inner_loop" and "never announced" in why


def test_the_hosts_record_says_which_node_ran_where(tmp_path):
    import json

    a = {"hostname": "ws", "addresses": ["10.0.0.1", "127.0.0.1"], "role": "plant host",
         "nodes": ["recorder", "plant"]}
    b = {"hostname": "exo-pc", "addresses": ["10.0.0.2"], "role": "joined",
         "nodes": ["outer_loop", "inner_loop"]}
    placement = hosts.write_hosts_record(tmp_path / "hosts.json", [a, b],
                                         hosts.parse_discovery("peers=10.0.0.2"), 42)
    assert placement == {"recorder": "ws (10.0.0.1)", "plant": "ws (10.0.0.1)",
                         "outer_loop": "exo-pc (10.0.0.2)", "inner_loop": "exo-pc (10.0.0.2)"}
    record = json.loads((tmp_path / "hosts.json").read_text())
    assert record["ros_domain_id"] == 42 and record["discovery"] == "peers=10.0.0.2"
    assert record["nodes"]["inner_loop"]["role"] == "joined"


def test_the_announcements_are_not_counted_as_the_runs_messages():
    from ulpes_record.metrics import UNSTEADY_TOPICS

    assert hosts.HOSTS_TOPIC in UNSTEADY_TOPICS  # wall-clock driven: metrics stay comparable


def test_a_split_run_with_a_server_and_no_domain_uses_the_same_one_on_every_host():
    server, subnet = hosts.parse_discovery("server=10.0.0.1"), hosts.parse_discovery("subnet")
    assert hosts.split_domain(None, server, {}) == 0
    assert hosts.split_domain(None, server, {"ROS_DOMAIN_ID": "17"}) == 17
    assert hosts.split_domain(42, server, {"ROS_DOMAIN_ID": "17"}) == 42
    assert hosts.split_domain(None, subnet, {"ROS_DOMAIN_ID": "17"}) is None
