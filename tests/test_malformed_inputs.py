"""Payloads that do not parse, published by an outside process on every topic the graph's nodes
read, before the real answers (issue 32): each node drops and counts them, none consumes a
step, and the run gives the same per-step values as a clean run of the same scenario and seed,
and the same metrics: the bag holds the injected payloads as they came, and its reader drops (and
counts) those that do not decode.

Per-node, so that an outside publisher reaches every node (in the one-process graph the hosted
nodes hear only their host's publishers). The injector (``tests/malformed_publisher.py``) sends
its bursts on every 10th state, stamped for the step the plant is waiting on, and the plant's
start-up waits for it, so it covers the run from step 0.
"""
from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from conftest import REPO
from ulpes_testing import assert_metrics_close, assert_ok

pytestmark = [pytest.mark.integration, pytest.mark.slow]

INJECTOR = REPO / "tests" / "malformed_publisher.py"
MARKER = "/ulpes/test/malformed_publisher_ready"
DURATION, SEED, EVERY = 1.0, 4, 10
NODES = ("plant", "outer_loop", "inner_loop", "recorder")


def _read(run, topic: str, read) -> tuple[dict, int]:
    """{stamp ns: view} of the payloads of ``topic`` in the bag that the graph's reader decodes,
    and how many it refuses (the recorder stores what came, as it came)."""
    from ulpes_common import wire

    views, refused = {}, 0
    for _topic, _type, _t, data in run.reader.raw_messages([topic]):
        try:
            view = read(data)
        except wire.WireError:
            refused += 1
            continue
        stamp = view if isinstance(view, int) else view.stamp_ns
        assert stamp not in views, f"{topic}: two payloads stamped {stamp} decode"
        views[stamp] = view
    return views, refused


def test_malformed_payloads_are_dropped_counted_and_change_nothing(ulpes_run, ulpes_graph,
                                                                  tmp_path):
    from ulpes_common import topics, wire
    from ulpes_record.metrics import PER_STEP_TOPICS, UNDECODABLE_STATUSES, plant_diagnostics

    clean = ulpes_run(duration=DURATION, seed=SEED)
    assert_ok(clean)
    counts_file = tmp_path / "sent.json"
    startup = [*topics.startup_topics("plant", NODES, record=True), MARKER]
    with ulpes_graph(nodes=NODES, duration=DURATION, seed=SEED, composition="per-node",
                     ros_args={"plant": ["-p", f"startup.wait_for_publishers:={startup}"]}) as g:
        g.start_process([sys.executable, str(INJECTOR), str(counts_file), "--marker", MARKER,
                         "--every", str(EVERY), "--seed", str(SEED)])
        g.wait_for_end()
    run = g.run
    assert run.status == "ok", run.status
    sent = json.loads(counts_file.read_text())["sent"]
    steps = int(round(DURATION * 1000))
    assert sum(sent[topics.TORQUE_COMMAND].values()) >= 5 * (steps // EVERY - 2), sent

    # Nothing consumed a step: every step answered in time by the real controllers.
    plant = plant_diagnostics(run.reader)
    assert (plant["steps"], plant["deadline_misses"], plant["rejected_commands"]) == \
        (steps, 0, 0), plant
    # The same per-step values as the clean run, for every topic the nodes read (the bag holds
    # the injected payloads too: the recorder stores what came; the graph's readers refuse them).
    t_end = steps * 1_000_000
    refused_by_graph = {}
    for topic, read in ((topics.EXO_JOINT_STATES, wire.arm_state),
                        (topics.PATIENT_JOINT_STATES, wire.arm_state),
                        (topics.INTERACTION, wire.interaction),
                        (topics.ASSIST_REFERENCE, wire.assist_reference),
                        (topics.TORQUE_COMMAND, wire.torque_command),
                        (topics.CLOCK, wire.clock_ns)):
        want, none = _read(clean, topic, read)
        got, refused = _read(run, topic, read)
        refused_by_graph[topic] = refused
        assert none == 0, f"{topic}: the clean bag holds {none} payloads that do not decode"
        assert refused >= sum(sent[topic].values()) - 5 * 3, (topic, refused, sent[topic])
        want = {s: v for s, v in want.items() if s < t_end}  # the last state's answers are
        got = {s: v for s, v in got.items() if s < t_end}    # not the run's
        assert len(want) == steps, (topic, len(want))
        assert got == want, f"{topic}: {len(set(got) ^ set(want))} stamps differ, or values"
    inner = [r.columns(topics.INNER_STATE) for r in (clean, run)]
    keep = [c["header.stamp"] < DURATION - 1e-9 for c in inner]
    for field in inner[0]:
        if field != "log_time":
            a, b = inner[0][field][keep[0]], inner[1][field][keep[1]]
            assert len(a) == steps and np.array_equal(a, b), f"inner state {field} differs"

    # The injected payloads moved no log time (each real message is logged at its stamp) and no
    # clock of the recorder's (its real-time factor spans the run's first and last /clock).
    for topic, cols in run.columns(list(PER_STEP_TOPICS)).items():
        stamps = cols["clock" if topic == topics.CLOCK else "header.stamp"]
        axis = clean.columns(topic)["log_time"]
        # (not the big-endian Clocks; a garbage payload may read as 0, and only step 0 is)
        real = np.isin(stamps, axis) & (stamps > 0)
        assert real.sum() >= steps - 1, topic  # every step but step 0 (checked below)
        assert np.array_equal(cols["log_time"][real], stamps[real]), topic
        assert np.array_equal(np.unique(cols["log_time"]), axis), topic
    span = json.loads(run.reader.recording_info["clock_span"])
    assert [sim for _wall, sim in span] == [0, steps * 1_000_000], span

    # The run's metrics are the clean run's (the summary has them: the bag reads). Its counts
    # are of what decodes: the bag reader drops what is no CDR message of the type; a
    # big-endian Clock (a little-endian one behind a big-endian header) is one, not a step.
    assert "metrics_error" not in run.summary, run.summary["metrics_error"]
    assert_metrics_close(run, clean, rtol=0.0, keys=[k for k in clean.metrics
                                                     if k not in ("message_counts",
                                                                  "real_time_factor")])
    run.reader.decoded_counts(PER_STEP_TOPICS)
    dropped = run.reader.undecodable
    assert set(dropped) == set(refused_by_graph), dropped
    counts = run.metrics["message_counts"]
    for topic in PER_STEP_TOPICS:
        read_as_cdr = refused_by_graph.get(topic, 0) - dropped.get(topic, 0)
        assert read_as_cdr == 0 or topic == topics.CLOCK, (topic, read_as_cdr)
        assert counts[topic] == clean.metrics["message_counts"][topic] + read_as_cdr, topic

    # Each node counted what it dropped, per reason, on /diagnostics and in the summary.
    reasons = (wire.TOO_SHORT, wire.BAD_HEADER, wire.WRONG_LENGTH, wire.OVERSIZED)
    for node, status in UNDECODABLE_STATUSES.items():
        diag = plant_diagnostics(run.reader, status)
        assert diag is not None, f"no /diagnostics status of {node}"
        for reason in reasons:
            assert diag[f"undecodable.{reason}"] > 0, (node, diag)
        assert diag["undecodable"] == sum(diag[f"undecodable.{r}"] for r in wire.REASONS)
        assert diag["undecodable"] <= sum(sum(sent[t].values())
                                          for t in topics.SUBSCRIBED[node]), node
    summary = run.summary["undecodable_payloads"]
    assert set(summary) == {"plant", "outer_loop", "inner_loop", "recorder"}, summary
    assert {wire.TOO_SHORT, wire.BAD_HEADER} <= set(summary["recorder"]), summary
    assert "dropped a payload on" in run.log("plant")
    assert "Traceback" not in "".join(run.logs.values())
    assert clean.summary["undecodable_payloads"] == {}
