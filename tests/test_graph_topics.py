"""The graph's topic table (``ulpes_common.topics.PUBLISHED``) against the live graph, and a
recorder started last and slowed that still records every topic of the table from step 0."""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO

pytestmark = pytest.mark.integration
RUN_SIM = str(REPO / "scripts" / "run_sim.py")
#: Every node publishes these itself (rcl); they are not the graph's table.
RCL_TOPICS = {"/rosout", "/parameter_events"}
_HOG = "while True:\n    pass\n"


def _wait(cond, timeout: float, what: str, proc=None) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if proc is not None and proc.poll() is not None:
            out = proc.stdout.read() if proc.stdout else ""
            raise AssertionError(f"{what}: the process ended with {proc.returncode}\n{out}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _log_says(path: Path, text: str):
    return lambda: path.is_file() and text in path.read_text()


def test_the_table_is_what_the_nodes_publish(processes, ros_env, tmp_path):
    """Each node's publishers on the ROS graph, with their types and QoS, are the table's."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from ulpes_common import topics

    out = tmp_path / "run"
    run = processes.start([sys.executable, RUN_SIM, "--duration", "60", "--quiet", "--no-plots",
                           "--out", str(out), "--domain", ros_env["ROS_DOMAIN_ID"]], ros_env)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("table_probe", context=ctx)
    nodes = ("plant", "outer_loop", "inner_loop", "recorder")
    try:
        # run_sim's default graph: every node in one process, the recorder with the plant
        expected = {n: {t.name: t for t in topics.published_topics([n], with_plant=True)}
                    for n in nodes}

        def published(n):
            try:
                found = node.get_publisher_names_and_types_by_node(n, "/")
            except Exception:  # the node is not discovered yet
                return {}
            return {name: types for name, types in found if name not in RCL_TOPICS}

        # Running: the plant stepped (its last publishers exist), the recorder is ready.
        _wait(lambda: all(set(published(n)) >= set(expected[n]) for n in nodes), 90,
              "every node's publishers on the graph", run)
        for n in nodes:
            got = published(n)
            assert set(got) == set(expected[n]), f"{n}: graph {sorted(got)} vs table " \
                                                 f"{sorted(expected[n])}"
            for name, spec in expected[n].items():
                assert got[name] == [spec.type], (n, name, got[name])
                (info,) = [i for i in node.get_publishers_info_by_topic(name)
                           if i.node_name == n]
                qos = info.qos_profile
                assert qos.reliability == ReliabilityPolicy.RELIABLE, name
                assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL, name
                # (the history depth is the writer's own: discovery does not carry it)
        # The recorder's gate is the table's topics of the other nodes (visualisation on).
        # (its log line follows the ready publisher it logs about: wait for the line, too)
        n_ready = len(topics.recorder_ready_topics(nodes))
        line = f"ready: every publisher of {n_ready} topics matched"
        _wait(_log_says(out / "logs" / "graph.log", line), 30, f"the recorder's '{line}'", run)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        os.killpg(run.pid, signal.SIGINT)
        run.wait(60)


def _stamps(bag, topic: str) -> np.ndarray:
    """A topic's message stamps in ms: its header stamp (/clock: the clock; /tf, markers: the
    first element's), else its log time (header-less: the latest /clock when it arrived)."""
    from ulpes_record.bag_reader import Bag

    cols = Bag(bag).columns([topic]).get(topic) or {}
    stamped = [k for k in cols if k in ("header.stamp", "clock") or k.endswith("[0].header.stamp")]
    values = cols[stamped[0]] if stamped else cols.get("log_time", [])
    return np.round(np.asarray(values) * 1e3).astype(int)


def test_a_recorder_started_last_and_slowed_records_every_topic_from_step_0(
        processes, ros_env, tmp_path):
    """Per-node graph started by hand, the recorder last, niced, beside a busy loop: the plant
    waits for its ready topic, and every topic of the table is complete from its first message."""
    from ulpes_bringup import run
    from ulpes_bringup.nodes import node_command
    from ulpes_bringup.scenario import effective_scenario
    from ulpes_common import topics
    from ulpes_record.bag_reader import Bag

    duration, out = 2.0, tmp_path / "run"
    (out / "logs").mkdir(parents=True)
    scenario = effective_scenario("case1", scenarios_dir=REPO / "scenarios",
                                  sets=[f"plant.duration={duration}"])
    args = argparse.Namespace(no_record=False, live=None)
    run.apply_run_settings(scenario.values, args, out, scenario.name)
    params = scenario.write(out / "params.yaml")
    env = dict(ros_env, PYTHONUNBUFFERED="1")

    def start(name, prefix=()):
        log = open(out / "logs" / f"{name}.log", "w")
        return processes.start([*prefix, *node_command(name, params)], env, stdout=log)

    controllers = [start("outer_loop"), start("inner_loop")]
    plant = start("plant")
    _wait(_log_says(out / "logs" / "plant.log", "waiting for publishers"), 90,
          "the plant to come up", plant)
    # The plant is up and holds step 0: only now the recorder, slowed, beside a busy loop.
    hog = processes.start([sys.executable, "-c", _HOG], env)
    recorder = start("recorder", prefix=("nice", "-n", "19"))
    try:
        assert plant.wait(180) == 0, (out / "logs" / "plant.log").read_text()
    finally:
        hog.kill()
    for p in controllers + [recorder]:
        p.send_signal(signal.SIGINT)
    for p in controllers + [recorder]:
        p.wait(60)
    assert recorder.returncode == 0, (out / "logs" / "recorder.log").read_text()

    bag = out / "bag"
    steps = int(round(duration * 1000))
    every = 20  # visualization.rate 50 Hz at 1 kHz
    gated = topics.recorder_ready_topics(("plant", "outer_loop", "inner_loop"))
    assert topics.TF in gated and topics.ROBOT_DESCRIPTION in gated
    for name in gated:
        spec, got = topics.TOPICS[name], _stamps(bag, name)
        if spec.rate == topics.PER_CYCLE:  # no cycle ends within 2 s: listed, with 0
            assert len(got) == 0 and name in Bag(bag).topics, name
            continue
        assert len(got), f"{name}: nothing recorded"
        if spec.rate == topics.PER_STEP:
            # gap-free from step 0; the plant's last state (step N) may be the last answered
            assert list(got[:steps]) == list(range(steps)), f"{name}: {got[:5]} ... {got[-3:]}"
        elif spec.rate == topics.VISUAL:
            assert list(got) == list(range(every, steps, every)), f"{name}: {list(got)}"
        elif name in (topics.ROBOT_DESCRIPTION, topics.TF_STATIC):
            assert len(got) == 1, name
        elif name == topics.DIAGNOSTICS:
            # the controllers' status from step 0 on, every node's once a simulated second: no
            # second is missing, and the first full second has all three (plant, outer, inner)
            assert sorted(set(got)) == list(range(0, steps + 1, 1000)), got
            assert list(got).count(0) == 2 and list(got).count(1000) == 3, got
        elif name == topics.PATH_MARKERS:
            assert got[0] == 0, got
