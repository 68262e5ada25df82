"""Integration: the recorder node as a subprocess on its own ROS domain (60-69, localhost only),
fed by publishers in this process; SIGINT gives a complete bag, SIGKILL a readable one."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosbags.rosbag2 import Reader as RosbagsReader  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from ulpes_record.bag_reader import Bag  # noqa: E402

pytestmark = pytest.mark.integration

DOMAINS = {"sigint": 64, "sigkill": 65, "params": 66, "sigterm": 63}
INTERACTION_TOPIC = "/ulpes/plant/interaction"
READY = "/ulpes/recorder/ready"


def _env(domain: int) -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env.pop("ROS_STATIC_PEERS", None)
    return env


class Recorder:
    """The recorder process; always stopped (SIGKILL of its process group) at teardown."""

    def __init__(self, tmp: Path, domain: int, **params):
        from ulpes_record.recorder_node import RENAMED_PARAMS
        params = {RENAMED_PARAMS.get(k, k): v for k, v in params.items()}  # short keyword names
        self.params_file = tmp / "recorder_params.yaml"
        self.params_file.write_text(yaml.safe_dump({"recorder": {"ros__parameters": params}}))
        self.log = open(tmp / "recorder.log", "w+")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ulpes_record.recorder_node", "--ros-args",
             "--params-file", str(self.params_file)],
            env=_env(domain), stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)

    def output(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout)

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        self.log.close()


@pytest.fixture
def start_recorder(tmp_path):
    started: list[Recorder] = []

    def start(domain: int, **params) -> Recorder:
        rec = Recorder(tmp_path, domain, **params)
        started.append(rec)
        return rec

    yield start
    for rec in started:
        rec.stop()


@pytest.fixture
def ros_node(request):
    """A publisher node in this process, in its own context and domain."""
    nodes = []

    def make(domain: int):
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = rclpy.create_node("itest_publisher", context=ctx)
        nodes.append((ctx, node))
        return node

    yield make
    for ctx, node in nodes:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def _wait_for(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def _graph_qos() -> QoSProfile:
    return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _clock(k: int):
    from rosgraph_msgs.msg import Clock
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    return msg


def _interaction(k: int, stamp_ns: int):
    from ulpes_msgs.msg import Interaction
    msg = Interaction()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = f"step{k}"
    msg.assist_torque = [0.25 * k, -1.0 / (k + 1)]
    msg.motor_torque = [k * 1e-3, 3.0]
    msg.endpoint.x, msg.endpoint.y = 0.3 + 1e-4 * k, -0.05
    msg.movement_capability = 0.5 + k / 1000
    msg.command_accepted = k % 3 != 0
    return msg


def _rosbags_store(reader) -> object:
    store = get_typestore(Stores.EMPTY)
    for conn in reader.connections:
        store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    return store


def test_sigint_gives_a_complete_byte_exact_bag(tmp_path, start_recorder, ros_node):
    from std_msgs.msg import String

    from ulpes_msgs.msg import CycleReport, Interaction

    domain = DOMAINS["sigint"]
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("inner_loop:\n  ros__parameters:\n    law: ipd\n")
    bag_dir = tmp_path / "bag"
    rec = start_recorder(
        domain, use_sim_time=True, output_dir=str(bag_dir), discovery_period=0.2,
        chunk_size=16384, scenario_name="itest", scenario_file=str(scenario),
        run_info=json.dumps({"law": "ipd", "seed": 7}),
        topics=["/clock:rosgraph_msgs/msg/Clock", f"{INTERACTION_TOPIC}:ulpes_msgs/msg/Interaction",
                "/ulpes/outer/cycle:ulpes_msgs/msg/CycleReport",
                "/itest/listed_best_effort:std_msgs/msg/String"],
        **{"ready.wait_for_topics": ["/clock", INTERACTION_TOPIC, "/itest/listed_best_effort"]})
    _wait_for(lambda: (bag_dir / "metadata.yaml").exists() or rec.proc.poll() is not None,
              20, "the recorder to create its bag")
    assert rec.proc.poll() is None, rec.output()

    node = ros_node(domain)
    # The recorder is not ready while the topics it waits for have no publisher.
    _wait_for(lambda: node.count_subscribers(INTERACTION_TOPIC) > 0, 15,
              "discovery of the recorder")
    time.sleep(0.3)
    assert node.count_publishers(READY) == 0
    pub_clock = node.create_publisher(type(_clock(0)), "/clock", _graph_qos())
    pub_inter = node.create_publisher(Interaction, INTERACTION_TOPIC, _graph_qos())
    pub_cycle = node.create_publisher(CycleReport, "/ulpes/outer/cycle", _graph_qos())
    # Offers less than the recorder asks for at start: it must re-subscribe best effort.
    pub_be = node.create_publisher(String, "/itest/listed_best_effort", QoSProfile(
        depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    # Ready = it matched every publisher of those topics (the best-effort one only after it
    # re-subscribed with the QoS offered): what the graph waits for before its first step.
    _wait_for(lambda: node.count_publishers(READY) > 0, 15, "the recorder's ready topic")
    for pub in (pub_clock, pub_inter, pub_cycle, pub_be):
        _wait_for(lambda pub=pub: pub.get_subscription_count() > 0, 15,
                  f"recorder on {pub.topic_name}")
    # On sim time, its clock follows the /clock it records: no second (typed) /clock reader.
    assert node.count_subscribers("/clock") == 1, node.get_subscriptions_info_by_topic("/clock")

    published: dict[str, list] = {"/clock": [], INTERACTION_TOPIC: [], "/ulpes/outer/cycle": [],
                                  "/itest/late": [], "/itest/listed_best_effort": []}
    for k in range(300):
        c = _clock(k)
        pub_clock.publish(c)
        published["/clock"].append(c)
        m = _interaction(k, k * 1_000_000)
        pub_inter.publish(m)
        published[INTERACTION_TOPIC].append(m)
        if k == 150:  # a stamp that goes back in time: its log time must not
            back = _interaction(10_000, 0)
            pub_inter.publish(back)
            published[INTERACTION_TOPIC].append(back)
        if k % 100 == 99:
            cr = CycleReport(cycle=k // 100, start_time=k / 1000 - 0.099, duration=5.5,
                             mean_assist_definition="assistance_share")
            cr.header.stamp = c.clock
            pub_cycle.publish(cr)
            published["/ulpes/outer/cycle"].append(cr)
        if k % 50 == 0:
            time.sleep(0.005)  # let a burst drain, like a lock-step graph would
    # The recorder holds every reliable sample of the burst before the best-effort ones go out:
    # a best-effort sample that finds the shared-memory queue still full of the burst (a loaded
    # machine: the recorder's receive thread behind) is gone for good, by its QoS.
    from rclpy.duration import Duration
    for pub in (pub_clock, pub_inter, pub_cycle):
        assert pub.wait_for_all_acked(Duration(seconds=30)), f"{pub.topic_name} not acked"
    for i in range(20):
        s = String(data=f"best effort {i}")
        pub_be.publish(s)
        published["/itest/listed_best_effort"].append(s)
        time.sleep(0.005)
    # A topic that appears after the recorder started (not in `topics`): found by discovery.
    pub_late = node.create_publisher(String, "/itest/late", 10)
    _wait_for(lambda: pub_late.get_subscription_count() > 0, 15, "recorder on /itest/late")
    for i in range(50):
        s = String(data=f"late {i}")
        pub_late.publish(s)
        published["/itest/late"].append(s)
    time.sleep(0.5)
    rec.proc.send_signal(signal.SIGINT)
    assert rec.wait(20) == 0, rec.output()
    out = rec.output()
    assert f"{INTERACTION_TOPIC}: 301" in out and "/itest/late: 50" in out, out
    assert "ready: every publisher of 3 topics matched" in out

    # --- rosbags, an independent reader, on the folder as written -------------------------
    recorded: dict[str, list] = {}
    with RosbagsReader(bag_dir) as reader:
        store = _rosbags_store(reader)
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        for conn, t, raw in reader.messages():
            recorded.setdefault(conn.topic, []).append((t, bytes(raw), conn.msgtype))
    for topic, msgs in published.items():
        assert len(recorded.get(topic, [])) == len(msgs), topic
        for (_t, raw, msgtype), msg in zip(recorded[topic], msgs, strict=True):
            # The wire bytes: exactly the CDR rosbags' serializer makes of the decoded message
            # (zeros in alignment gaps, unlike rclpy's serialize_message), then only the zeros
            # DDS pads a payload with to a multiple of 4: deterministic, reproducible bytes.
            cdr = bytes(store.serialize_cdr(store.deserialize_cdr(raw, msgtype), msgtype))
            assert raw[:len(cdr)] == cdr
            assert raw[len(cdr):] == bytes(len(raw) - len(cdr)) and len(raw) % 4 == 0
            assert deserialize_message(raw, type(msg)) == msg  # every field, as published
    for (_t, raw, msgtype), msg in zip(recorded[INTERACTION_TOPIC], published[INTERACTION_TOPIC],
                                       strict=True):
        d = store.deserialize_cdr(raw, msgtype)
        assert (d.header.stamp.sec, d.header.stamp.nanosec, d.header.frame_id) == (
            msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id)
        assert list(d.assist_torque) == list(msg.assist_torque)
        assert list(d.motor_torque) == list(msg.motor_torque)
        assert (d.endpoint.x, d.movement_capability, d.command_accepted) == (
            msg.endpoint.x, msg.movement_capability, msg.command_accepted)
    assert [store.deserialize_cdr(r, ty).data for _t, r, ty in recorded["/itest/late"]] == [
        f"late {i}" for i in range(50)]

    # --- log times: sim time, deterministic, monotonic per topic --------------------------
    for topic, msgs in recorded.items():
        times = [t for t, _r, _ty in msgs]
        assert times == sorted(times), topic
    assert [t for t, _r, _ty in recorded["/clock"]] == [k * 1_000_000 for k in range(300)]
    inter_times = [t for t, _r, _ty in recorded[INTERACTION_TOPIC]]
    assert inter_times == [k * 1_000_000 for k in range(151)] + [150_000_000] + [
        k * 1_000_000 for k in range(151, 300)]
    assert {t for t, _r, _ty in recorded["/itest/late"]} == {299_000_000}  # latest /clock

    # --- QoS, run information, metadata.yaml ----------------------------------------------
    assert qos[INTERACTION_TOPIC][0].reliability.name == "RELIABLE"
    assert qos[INTERACTION_TOPIC][0].durability.name == "TRANSIENT_LOCAL"
    assert qos["/itest/listed_best_effort"][0].reliability.name == "BEST_EFFORT"
    bag = Bag(bag_dir)
    assert not bag.truncated
    assert bag.run_info["law"] == "ipd" and bag.run_info["seed"] == 7
    assert bag.scenario_name == "itest"
    assert bag.scenario_yaml == scenario.read_text()
    assert float(bag.recording_info["real_time_factor"]) > 0
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    assert counts[INTERACTION_TOPIC] == 301 and counts["/clock"] == 300
    assert meta["custom_data"]["law"] == "ipd"


def test_sigkill_leaves_all_but_the_last_chunk(tmp_path, start_recorder, ros_node):
    from ulpes_msgs.msg import Interaction

    domain = DOMAINS["sigkill"]
    chunk_size = 4096
    bag_dir = tmp_path / "killed"
    rec = start_recorder(domain, use_sim_time=True, output_dir=str(bag_dir),
                         discovery_period=0.0, chunk_size=chunk_size,
                         topics=[f"{INTERACTION_TOPIC}:ulpes_msgs/msg/Interaction"])
    _wait_for(lambda: (bag_dir / "metadata.yaml").exists() or rec.proc.poll() is not None,
              20, "the recorder to create its bag")
    node = ros_node(domain)
    pub = node.create_publisher(Interaction, INTERACTION_TOPIC, _graph_qos())
    _wait_for(lambda: pub.get_subscription_count() > 0, 15, "the recorder's subscription")
    sent, sent_msgs = [], []

    def on_disk() -> int:
        try:
            return sum(1 for _ in Bag(bag_dir).raw_messages([INTERACTION_TOPIC]))
        except Exception:  # the file may end inside a record being written: read it again
            return -1

    def lost_bytes() -> int:
        n = on_disk()
        return 1 << 62 if n < 0 else sum(31 + len(w) - 8 for w in sent[n:])

    for k in range(1500):
        m = _interaction(k, k * 1_000_000)
        pub.publish(m)
        sent.append(serialize_message(m))
        sent_msgs.append(m)
        if k % 100 == 99:
            # Keep the recorder within the QoS's keep-last 1000: a burst that outruns a reader
            # by more than the depth loses the oldest samples by contract (seen under load 6),
            # and that is not what this test is about.
            _wait_for(lambda: on_disk() >= len(sent) - 500, 60,
                      "the recorder to keep within 500 messages")
    # Kill once the recorder has written every complete chunk of what we sent (each chunk is
    # flushed to the OS when it closes): what is on disk then is all but the open chunk.
    bound = chunk_size + 31 + max(len(w) for w in sent)
    _wait_for(lambda: lost_bytes() <= bound, 30, "the recorder to write all but one chunk")
    os.killpg(rec.proc.pid, signal.SIGKILL)
    rec.proc.wait(10)

    # The folder is still a bag: metadata.yaml was written at start, the MCAP has no footer.
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == ["killed_0.mcap"]
    bag = Bag(bag_dir)
    assert bag.truncated
    got = [data for _topic, _type, _t, data in bag.raw_messages([INTERACTION_TOPIC])]
    assert 0 < len(got) <= len(sent)  # equal only if the last message closed a chunk
    # What survived is exactly the first messages ...
    for data, msg in zip(got, sent_msgs, strict=False):  # got: a prefix of sent_msgs
        assert deserialize_message(data, Interaction) == msg
    # ... and what was lost fits in one chunk (message record = 31 bytes + payload, and the
    # payload is at least rclpy's serialization minus its 8 bytes of padding).
    lost = sum(31 + len(w) - 8 for w in sent[len(got):])
    assert lost <= bound
    assert bag.columns([INTERACTION_TOPIC])[INTERACTION_TOPIC]["header.stamp"][-1] == \
        (len(got) - 1) / 1000


def test_sigterm_also_closes_the_bag(tmp_path, start_recorder, ros_node):
    from std_msgs.msg import String

    domain = DOMAINS["sigterm"]
    bag_dir = tmp_path / "termed"
    rec = start_recorder(domain, output_dir=str(bag_dir), discovery_period=0.0,
                         topics=["/itest/words:std_msgs/msg/String"],
                         **{"ready.wait_for_topics": ["/itest/words"]})
    node = ros_node(domain)
    pub = node.create_publisher(String, "/itest/words", 10)
    _wait_for(lambda: node.count_publishers(READY) > 0, 20, "the recorder's ready topic")
    for i in range(20):
        pub.publish(String(data=f"w{i}"))
    time.sleep(0.3)
    rec.proc.send_signal(signal.SIGTERM)
    assert rec.wait(20) == 0, rec.output()
    bag = Bag(bag_dir)
    assert not bag.truncated
    assert [m.data for _t, _lt, m in bag.messages(["/itest/words"])] == [f"w{i}" for i in range(20)]


def test_bad_parameters_exit_2_naming_the_parameter(tmp_path, start_recorder):
    rec = start_recorder(DOMAINS["params"], output_dir=str(tmp_path / "b1"), compression="gzip")
    assert rec.wait(20) == 2
    assert "bag.compression" in rec.output() and "gzip" in rec.output()
    assert not (tmp_path / "b1").exists()
    existing = tmp_path / "b2"
    existing.mkdir()
    (existing / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    rec = start_recorder(DOMAINS["params"], output_dir=str(existing))
    assert rec.wait(20) == 2
    assert "bag.output_dir" in rec.output() and "already contains a bag" in rec.output()
