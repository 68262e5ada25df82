"""Bag reader on the bags of real runs (2 s of case 1, both compositions): every topic and field
of Bag.columns against rosbags' decoding, value for value; the summary-section paths against a
front-to-back scan of the same file without its summary; the per-step topics read as columns
of one layout."""
from __future__ import annotations

import shutil
import struct

import numpy as np
import pytest

from reference_columns import assert_columns_match, read_with_rosbags
from ulpes_record.bag_reader import Bag
from ulpes_record.metrics import PER_STEP_TOPICS, compute_metrics

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module", params=["one-process", "per-node"])
def run_bag(request, ulpes_run):
    run = ulpes_run(duration=2, composition=request.param)
    assert run.status == "ok", run.status
    return run.bag


def test_every_topic_and_field_equals_rosbags(run_bag, monkeypatch):
    per_message = []
    original = Bag._columns_per_message

    def spy(self, topic, *args):
        per_message.append(topic)
        return original(self, topic, *args)

    monkeypatch.setattr(Bag, "_columns_per_message", spy)
    cols = Bag(run_bag).columns(None)
    reference = read_with_rosbags(run_bag)
    assert set(cols) == {t for t, msgs in reference.items() if msgs}
    for topic, messages in reference.items():
        assert_columns_match(topic, cols.get(topic, {}), messages)
    # Every per-step topic has one layout in a run: one structured array each.
    assert not set(per_message) & set(PER_STEP_TOPICS), per_message
    assert all(len(cols[t]["log_time"]) > 1000 for t in PER_STEP_TOPICS)


def test_summary_paths_equal_a_scan_of_the_file_without_its_summary(run_bag, tmp_path):
    bag = Bag(run_bag)
    data = bag.mcap_path.read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    copy = tmp_path / run_bag.name
    copy.mkdir()
    shutil.copy(run_bag / "metadata.yaml", copy / "metadata.yaml")
    (copy / bag.mcap_path.name).write_bytes(data[:summary_start])
    scanned = Bag(copy)
    assert not bag.truncated and scanned.truncated
    assert ({n: (t.type, t.count) for n, t in bag.topics.items()}
            == {n: (t.type, t.count) for n, t in scanned.topics.items()})
    for name in ("message_count", "start_ns", "end_ns", "metadata_records", "attachments",
                 "run_info", "recording_info", "scenario_parameters"):
        assert getattr(bag, name) == getattr(scanned, name), name
    for topic in bag.topics:
        assert bag.time_range_ns(topic) == scanned.time_range_ns(topic), topic
    a, b = bag.columns(list(PER_STEP_TOPICS)), scanned.columns(list(PER_STEP_TOPICS))
    for topic in PER_STEP_TOPICS:
        assert list(a[topic]) == list(b[topic]), topic
        for name, column in a[topic].items():
            other = b[topic][name]
            assert column.dtype == other.dtype, (topic, name)
            if column.dtype.kind == "f":
                assert np.array_equal(column.view(np.uint64), other.view(np.uint64))
            else:
                assert column.tolist() == other.tolist(), (topic, name)
    # The metrics differ only in what says the copy has no summary.
    m, n = compute_metrics(bag), compute_metrics(scanned)
    assert m.pop("complete_recording") and not n.pop("complete_recording")
    assert m == n
