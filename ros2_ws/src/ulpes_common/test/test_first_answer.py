"""The controllers' first-answer gate (ulpes_common.first_answer) on a stand-in node: it waits
for the plant's own reader, for at most PATIENCE, or PLANT_PATIENCE once the plant is seen."""
from types import SimpleNamespace

from ulpes_common import first_answer, topics


class Writer:
    def __init__(self, matched):
        self.matched = matched

    def get_subscription_count(self):
        return self.matched


class Node:
    """What the gate asks of an rclpy node: graph counts and the readers' node names."""

    def __init__(self, readers, publishers=None):
        self.readers = readers  # topic -> [node name]
        self.publishers = publishers or {}

    def get_publishers_info_by_topic(self, topic):
        return [SimpleNamespace(node_name=n) for n in self.publishers.get(topic, ())]

    def count_subscribers(self, topic):
        return len(self.readers.get(topic, ()))

    def get_subscriptions_info_by_topic(self, topic):
        return [SimpleNamespace(node_name=n) for n in self.readers.get(topic, ())]


def test_waits_for_the_plants_reader_then_for_the_match(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(first_answer.time, "monotonic", lambda: now[0])
    writer = Writer(1)
    node = Node({topics.ASSIST_REFERENCE: ["inner_loop"]})
    gate = first_answer.FirstAnswerGate(node, {topics.ASSIST_REFERENCE: writer,
                                               topics.CYCLE_REPORT: Writer(0)})
    assert gate.missing() == [f"the plant's reader of {topics.ASSIST_REFERENCE} not discovered yet"]
    node.readers[topics.ASSIST_REFERENCE].append("plant")  # discovered, not matched yet
    assert gate.missing() == [f"a reader of {topics.ASSIST_REFERENCE} not matched yet"]
    writer.matched = 2
    assert gate.missing() == []


def test_a_stand_in_plant_without_that_reader_waits_patience_only(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(first_answer.time, "monotonic", lambda: now[0])
    node = Node({})
    gate = first_answer.FirstAnswerGate(node, {topics.TORQUE_COMMAND: Writer(0)})
    assert gate.missing()
    now[0] += first_answer.PATIENCE + 0.01
    assert gate.missing() == []


def test_topics_the_plant_does_not_read_are_not_waited_for():
    gate = first_answer.FirstAnswerGate(Node({}), {topics.INNER_STATE: Writer(0)})
    assert gate.missing() == []


def test_a_plant_reading_in_this_process_is_not_waited_for(monkeypatch):
    """One-process graph: the plant's reader is in-process (topics.LocalSubscription), which the
    ROS graph never shows; the gate must not spend its PATIENCE on it."""
    now = [0.0]
    monkeypatch.setattr(first_answer.time, "monotonic", lambda: now[0])
    monkeypatch.setattr(topics, "_local", None)
    topics.enable_local_delivery(["inner_loop", "plant"])
    plant = SimpleNamespace(get_name=lambda: "plant")
    topics.create_graph_subscription(plant, None, topics.TORQUE_COMMAND, print, raw=True)
    gate = first_answer.FirstAnswerGate(Node({}), {topics.TORQUE_COMMAND: Writer(1)})
    assert gate.missing() == []


def test_once_the_plant_is_seen_its_readers_are_waited_for_longer(monkeypatch):
    # The plant publishes its state (the controller answers it), its reader's announcement lags:
    # a discovery server on loaded cores. PATIENCE alone let the first command go to no reader.
    now = [0.0]
    monkeypatch.setattr(first_answer.time, "monotonic", lambda: now[0])
    node = Node({}, {topics.PATIENT_JOINT_STATES: ["plant"]})
    writer = Writer(0)
    gate = first_answer.FirstAnswerGate(node, {topics.TORQUE_COMMAND: writer})
    assert gate.missing()
    now[0] += first_answer.PATIENCE + 0.01
    assert gate.missing() == [f"the plant's reader of {topics.TORQUE_COMMAND} not discovered yet"]
    node.readers[topics.TORQUE_COMMAND] = ["plant"]
    writer.matched = 1
    assert gate.missing() == []


def test_a_plant_seen_but_never_reading_is_waited_for_plant_patience_only(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(first_answer.time, "monotonic", lambda: now[0])
    node = Node({}, {topics.PATIENT_JOINT_STATES: ["plant"]})
    gate = first_answer.FirstAnswerGate(node, {topics.TORQUE_COMMAND: Writer(0)})
    assert gate.missing()
    now[0] += first_answer.PLANT_PATIENCE + 0.01
    assert gate.missing() == []
