"""The graph split across two hosts (README, Across hosts), for real on one machine: two network
namespaces joined by a veth pair (the ``ulpes_hosts`` fixture), the plant and the recorder in
one (``run_sim --nodes plant,recorder``), the controllers in the other (``run_sim --join``).

Lock-step over the link gives the same per-step messages as one host; a link cut longer than the
plant's ``command.timeout`` ends both hosts' runs naming the missing node and the link, the plant
in its safe state and the bag readable, nothing left running; a shorter cut is a counted stall."""
import os
import subprocess
import sys
import time

import pytest

from conftest import REPO
from test_run_sim import PER_STEP
from ulpes_testing import assert_metrics_close, assert_same_steps
from ulpes_testing.netns import UDP_ONLY

pytestmark = pytest.mark.integration

DURATION = 2.0
SEED = 3
DISCOVERY = ("subnet", "peers", "server")


def _discovery(method: str, hosts, side: str) -> str:
    """--discovery of host ``side`` ("a": the plant's, "b": the controllers')."""
    other = hosts["b" if side == "a" else "a"]
    if method == "peers":
        return f"peers={other.address}"
    if method == "server":  # the server on the plant's host (run_sim starts it there)
        return f"server={hosts['a'].address}:11811"
    return method


def start_split(ulpes_run, hosts, domain, method: str, duration=DURATION, seed=SEED, sets=()):
    """The plant's host (namespace a) and the controllers' (b), started at once; (main, join)."""
    env = dict(os.environ, **UDP_ONLY)
    common = dict(scenario="case1", law="uptac", duration=duration, seed=seed, sets=sets,
                  env=env, timeout=120)
    # With a discovery server no --domain: both hosts take $ROS_DOMAIN_ID (here the test's
    # reserved one), else 0; the others need it on the command line.
    if method == "server":
        env["ROS_DOMAIN_ID"], given = str(domain.id), []
    else:
        given = ["--domain", str(domain.id)]
    main = ulpes_run.start(**common, prefix=hosts["a"].command([]), args=[
        "--nodes", "plant,recorder", *given, "--discovery", _discovery(method, hosts, "a")])
    join = ulpes_run.start(**common, prefix=hosts["b"].command([]), args=[
        "--join", "--nodes", "outer_loop,inner_loop", *given,
        "--discovery", _discovery(method, hosts, "b")])
    return main, join


def run_with_a_cut(ulpes_run, hosts, domain, duration, timeout, outage=None):
    """A split run whose link is cut at 1 s of sim time, for ``outage`` wall seconds (None: for
    good); (the plant host's Run, the joined host's Run)."""
    main, join = start_split(ulpes_run, hosts, domain, "subnet", duration=duration,
                             sets=[f"plant.command.timeout={timeout}"])
    with main, join:
        main.wait_for_sim_time(1.0, timeout=90)
        hosts.link_down()
        if outage is not None:
            time.sleep(outage)  # the fault under test: the cable out that long (not a wait)
            hosts.link_up()
        return main.result(), join.result()


@pytest.fixture(scope="module")
def one_host(ulpes_run):
    run = ulpes_run(scenario="case1", law="uptac", duration=DURATION, seed=SEED, timeout=120)
    assert run.ok, run.output
    return run


def plant_statuses(run) -> list[float]:
    """The stamps of the plant's /diagnostics statuses in a run's bag."""
    cols = run.columns("/diagnostics")
    return [float(t) for t, name in zip(cols["header.stamp"], cols["status[0].name"],
                                        strict=True) if str(name).endswith(": plant")]


@pytest.mark.parametrize("method", DISCOVERY)
def test_lockstep_across_the_link_equals_one_host(ulpes_run, ulpes_hosts, ulpes_domain,
                                                  one_host, method):
    main, join = start_split(ulpes_run, ulpes_hosts, ulpes_domain, method)
    with main, join:
        split, joined = main.result(), join.result()
    assert split.ok, split.output
    assert joined.ok, joined.output
    assert_same_steps(one_host, split, PER_STEP, min_messages=2000)
    # Message counts too: nothing lost. Except the controllers' own /diagnostics statuses: the
    # plant's host cannot know how many remote publishers /diagnostics has (its recorder's
    # ready gate counts the nodes it runs), and with a discovery server their writer was seen
    # matched too late in 1 of ~3 runs; the plant's statuses are checked instead.
    assert_metrics_close(split, one_host, rtol=0.0,
                         keys=[k for k in one_host.metrics
                               if k not in ("message_counts", "first_stamps")])
    for key in ("message_counts", "first_stamps"):
        assert {t: v for t, v in split.metrics[key].items() if t != "/diagnostics"} == \
            {t: v for t, v in one_host.metrics[key].items() if t != "/diagnostics"}, key
    assert plant_statuses(split) == plant_statuses(one_host)
    assert split.metrics["deadline_misses"] == 0 and split.summary["stalls"] >= 0
    # which node ran where: the plant's host and the controllers' host, by address
    placement = split.summary["hosts"]
    a, b = ulpes_hosts["a"].address, ulpes_hosts["b"].address
    assert a in placement["plant"] and a in placement["recorder"], placement
    assert b in placement["inner_loop"] and b in placement["outer_loop"], placement
    assert joined.summary["hosts"]["plant"] == placement["plant"]
    assert split.summary["discovery"] == _discovery(method, ulpes_hosts, "a")
    assert split.domain == joined.domain == ulpes_domain.id
    assert not any(ulpes_hosts.pids().values()), ulpes_hosts.pids()


def test_a_link_cut_longer_than_the_timeout_ends_both_hosts_named(ulpes_run, ulpes_hosts,
                                                                  ulpes_domain):
    split, joined = run_with_a_cut(ulpes_run, ulpes_hosts, ulpes_domain, duration=20.0,
                                   timeout=1.0)
    assert split.exit_code == 1 and joined.exit_code == 1
    b = ulpes_hosts["b"].address
    status = split.status
    assert status.startswith("failed: inner_loop: no command from it (deadline miss"), status
    assert f"({b})" in status and "the link to it is down" in status, status
    assert "safe command applied" in status
    assert joined.status.startswith("failed: plant: host ") and "silent" in joined.status
    # the plant's safe state: the missed step got zero torque, not accepted, and was the last
    inter = split.columns("/ulpes/plant/interaction")
    assert not inter["command_accepted"][-1] and inter["command_accepted"][:-1].all()
    assert inter["motor_torque[0]"][-1] == 0.0 and inter["motor_torque[1]"][-1] == 0.0
    exo = split.columns("/ulpes/exo/joint_states")
    assert exo["header.stamp"][-1] == pytest.approx(inter["header.stamp"][-1] + 1e-3)
    m = split.metrics
    assert m["complete_recording"] and m["deadline_misses"] == 1, m
    assert 1.0 <= m["duration"] < 20.0
    assert not any(ulpes_hosts.pids().values()), ulpes_hosts.pids()


def test_a_link_cut_shorter_than_the_timeout_is_a_counted_stall(ulpes_run, ulpes_hosts,
                                                                ulpes_domain):
    split, joined = run_with_a_cut(ulpes_run, ulpes_hosts, ulpes_domain, duration=3.0,
                                   timeout=5.0, outage=1.0)
    assert split.ok, split.output
    assert joined.ok, joined.output
    s = split.summary
    assert s["stalls"] >= 1 and 0.9 <= s["longest_command_wait_s"] < 5.0, s
    assert split.metrics["deadline_misses"] == 0
    assert split.metrics["complete_recording"] and split.metrics["duration"] == pytest.approx(3.0)
    assert not any(ulpes_hosts.pids().values()), ulpes_hosts.pids()


def test_real_time_mode_across_the_link_reports_stale_commands(ulpes_run, ulpes_hosts,
                                                               ulpes_domain):
    main, join = start_split(ulpes_run, ulpes_hosts, ulpes_domain, "subnet",
                             sets=["plant.mode=realtime"])
    with main, join:
        split, joined = main.result(), join.result()
    assert split.ok, split.output
    assert joined.ok, joined.output
    rt = split.metrics["realtime"]
    steps = split.metrics["steps"]
    assert steps >= 1990
    assert 0 <= rt["stale_command_steps"] <= steps and 0 <= rt["no_command_steps"] < steps, rt
    assert rt["command_age_max"] >= rt["command_age_mean"] >= 0, rt


@pytest.mark.parametrize("args", [["--nodes", "plant,recorder", "--discovery", "subnet"],
                                  ["--join", "--discovery", "peers=10.0.0.1"]])
def test_a_split_run_without_an_explicit_domain_is_refused(tmp_path, args):
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, str(REPO / "scripts" / "run_sim.py"), "--out",
                           str(out), *args], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert "needs the same --domain N on every host" in done.stderr, done.stderr
    assert "nothing was started" in done.stderr and not out.exists()


def test_nodes_started_by_hand_from_the_run_folder_join_a_split_run(ulpes_run, ulpes_domain,
                                                                     processes, one_host,
                                                                     tmp_path):
    """The plant's host with --nodes plant,recorder; the controllers by start_node.py with the
    run folder's params.yaml (here on the same host, localhost discovery): the same steps."""
    import signal

    main = ulpes_run.start(scenario="case1", law="uptac", duration=DURATION, seed=SEED,
                           timeout=120, args=["--nodes", "plant,recorder",
                                              "--domain", str(ulpes_domain.id)])
    params = main.folder / "params.yaml"
    with main:
        main.wait_for_log("plant", "waiting for publishers", timeout=90)  # params.yaml written
        nodes = [processes.start([sys.executable, str(REPO / "scripts" / "start_node.py"), name,
                                  "--params-file", str(params), "--domain", str(ulpes_domain.id),
                                  "--discovery", "localhost"], env=dict(os.environ),
                                 stdout=open(tmp_path / f"{name}.log", "w"))
                 for name in ("outer_loop", "inner_loop")]
        split = main.result()
    assert split.ok, split.output
    assert_same_steps(one_host, split, PER_STEP, min_messages=2000)
    hosts = split.summary["hosts"]
    assert set(hosts) == {"plant", "recorder"}, hosts  # nodes started by hand are not announced
    for node in nodes:  # they run until told to stop, as any ROS node
        assert node.poll() is None
        node.send_signal(signal.SIGINT)
        assert node.wait(timeout=30) == 0
