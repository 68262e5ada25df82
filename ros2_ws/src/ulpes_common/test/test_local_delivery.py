"""In-process delivery of the one-process graph (topics.enable_local_delivery), on stand-in nodes:
which topics go through the queue, the order of delivery, the wake, the budget, the counts the
start-up gates read, and a reader that raises."""
import pytest

from ulpes_common import topics


class _DdsPublisher:
    def __init__(self, topic):
        self.topic_name, self.sent, self.matched = topic, [], 0

    def publish(self, data):
        self.sent.append(data)

    def get_subscription_count(self):
        return self.matched


class _Node:
    """What create_table_publisher / create_graph_subscription use of an rclpy Node."""

    def __init__(self, name):
        self.name, self.publishers, self.subscriptions = name, {}, {}

    def get_name(self):
        return self.name

    def get_namespace(self):
        return "/"

    def create_publisher(self, msg_type, topic, qos, event_callbacks=None):
        return self.publishers.setdefault(topic, _DdsPublisher(topic))

    def create_subscription(self, msg_type, topic, callback, qos, event_callbacks=None,
                            raw=False):
        self.subscriptions[topic] = callback
        return ("dds", topic)


@pytest.fixture
def local():
    """Local delivery for a process hosting the three controllers' nodes; wakes counted."""
    wakes = []
    topics._local = None
    topics.enable_local_delivery(["outer_loop", "inner_loop", "plant"], lambda: wakes.append(1))
    yield wakes
    topics._local = None


def test_only_raw_topics_of_hosted_publishers_are_delivered_in_process():
    topics._local = None
    try:
        topics.enable_local_delivery(["plant", "recorder"])
        delivered = topics.local_delivery_topics()
        assert topics.EXO_JOINT_STATES in delivered and topics.CLOCK in delivered
        assert topics.TORQUE_COMMAND not in delivered      # the inner loop runs elsewhere
        assert topics.DIAGNOSTICS not in delivered         # not raw: typed readers, DDS
        plant = _Node("plant")
        reader = topics.create_graph_subscription(plant, None, topics.TORQUE_COMMAND,
                                                  print, raw=True)
        assert reader == ("dds", topics.TORQUE_COMMAND)
    finally:
        topics._local = None
    assert topics.local_delivery_topics() == frozenset()


def test_payloads_reach_in_process_readers_in_order_and_still_go_out_over_dds(local):
    outer, inner, plant = _Node("outer_loop"), _Node("inner_loop"), _Node("plant")
    got = []
    # Readers before the publisher (the host creates the plant last).
    r_inner = topics.create_graph_subscription(inner, None, topics.PATIENT_JOINT_STATES,
                                               lambda d: got.append(("inner", d)), raw=True)
    topics.create_graph_subscription(outer, None, topics.PATIENT_JOINT_STATES,
                                     lambda d: got.append(("outer", d)), raw=True)
    assert isinstance(r_inner, topics.LocalSubscription)
    assert topics.local_reader_nodes(topics.PATIENT_JOINT_STATES) == ["inner_loop", "outer_loop"]
    assert not inner.subscriptions and not outer.subscriptions  # no DDS reader in the process
    assert r_inner.get_publisher_count() == 0
    pub = topics.create_table_publisher(plant, None, topics.PATIENT_JOINT_STATES)
    assert r_inner.get_publisher_count() == 1
    assert pub.get_subscription_count() == 2  # what the start-up gates count
    pub.publish(b"a")
    pub.publish(b"b")
    assert local == [1], "woken once, when the queue stopped being empty"
    assert got == []  # nothing runs inside publish: the executor drains
    assert topics.drain_local() == 4
    assert got == [("inner", b"a"), ("outer", b"a"), ("inner", b"b"), ("outer", b"b")]
    assert plant.publishers[topics.PATIENT_JOINT_STATES].sent == [b"a", b"b"]
    with pytest.raises(TypeError, match="raw topic"):
        pub.publish("not bytes")


def test_what_a_reader_publishes_is_delivered_in_the_same_drain_without_a_wake(local):
    inner, plant = _Node("inner_loop"), _Node("plant")
    order = []
    command = topics.create_table_publisher(inner, None, topics.TORQUE_COMMAND)

    def on_state(data):
        order.append(("state", data))
        command.publish(b"cmd-" + data)

    topics.create_graph_subscription(inner, None, topics.EXO_JOINT_STATES, on_state, raw=True)
    topics.create_graph_subscription(plant, None, topics.TORQUE_COMMAND,
                                     lambda d: order.append(("command", d)), raw=True)
    state = topics.create_table_publisher(plant, None, topics.EXO_JOINT_STATES)
    state.publish(b"0")
    assert topics.drain_local() == 2
    assert order == [("state", b"0"), ("command", b"cmd-0")]
    assert local == [1]


def test_a_drain_stops_at_its_budget_and_wakes_again(local):
    inner, plant = _Node("inner_loop"), _Node("plant")
    seen = []
    state = topics.create_table_publisher(plant, None, topics.EXO_JOINT_STATES)

    def on_state(data):  # an endless chain, as lock-step is: every answer starts the next step
        seen.append(data)
        state.publish(data + b"+")

    topics.create_graph_subscription(inner, None, topics.EXO_JOINT_STATES, on_state, raw=True)
    state.publish(b"s")
    local.clear()
    assert topics.drain_local(budget_s=0.0) == 1
    assert local == [1], "left work queued: the executor is woken for the rest"
    assert topics.drain_local(budget_s=0.0) == 1
    assert seen == [b"s", b"s+"]


def test_a_reader_that_raises_propagates_and_leaves_the_rest_queued(local):
    inner, outer, plant = _Node("inner_loop"), _Node("outer_loop"), _Node("plant")
    got = []

    def broken(data):
        raise ValueError("broken law")

    topics.create_graph_subscription(inner, None, topics.PATIENT_JOINT_STATES, broken, raw=True)
    topics.create_graph_subscription(outer, None, topics.PATIENT_JOINT_STATES, got.append,
                                     raw=True)
    pub = topics.create_table_publisher(plant, None, topics.PATIENT_JOINT_STATES)
    pub.publish(b"x")
    with pytest.raises(ValueError, match="broken law"):
        topics.drain_local()
    pub.publish(b"y")  # not draining any more: the queue takes new payloads and wakes
    assert topics.drain_local(budget_s=0.0) == 1 and got == [b"x"]


def test_a_reader_for_outside_publishers_is_a_dds_subscription(local):
    recorder = _Node("recorder")
    sub = topics.create_graph_subscription(recorder, None, topics.EXO_JOINT_STATES, print,
                                           raw=True, local=False)
    assert sub == ("dds", topics.EXO_JOINT_STATES)
    assert topics.EXO_JOINT_STATES in recorder.subscriptions


def test_a_wake_set_after_something_was_queued_is_called_at_once():
    topics._local = None
    try:
        topics.enable_local_delivery(["plant", "inner_loop"])
        inner, plant = _Node("inner_loop"), _Node("plant")
        topics.create_graph_subscription(inner, None, topics.EXO_JOINT_STATES, print, raw=True)
        topics.create_table_publisher(plant, None, topics.EXO_JOINT_STATES).publish(b"early")
        wakes = []
        topics.set_local_wake(lambda: wakes.append(1))
        assert wakes == [1]
    finally:
        topics._local = None


class _Handle:
    """The native half of an rclpy Publisher (``Publisher.handle``)."""

    def __init__(self):
        self.raw = []

    def publish_raw(self, data):
        self.raw.append(data)


def test_raw_topic_publishers_send_bytes_to_the_native_handle_without_local_delivery():
    """The per-node graph: no taps, no queue, but the bytes skip rclpy's Python wrapper."""
    topics._local = None
    plant = _Node("plant")
    pub = topics.create_table_publisher(plant, None, topics.EXO_JOINT_STATES)
    assert isinstance(pub, topics.RawPublisher)
    dds = plant.publishers[topics.EXO_JOINT_STATES]
    assert pub.get_subscription_count() == 0 and pub.topic_name == topics.EXO_JOINT_STATES
    pub.publish(b"s")
    assert dds.sent == [b"s"]  # a stand-in without a handle: its own publish
    with pytest.raises(TypeError, match="raw topic"):
        pub.publish(bytearray(b"s"))

    dds.handle = _Handle()
    fast = topics.RawPublisher(dds)
    fast.publish(b"t")
    assert dds.handle.raw == [b"t"] and dds.sent == [b"s"]
    # A topic the graph publishes as message objects keeps rclpy's own publisher.
    assert topics.create_table_publisher(plant, None, topics.DIAGNOSTICS) is \
        plant.publishers[topics.DIAGNOSTICS]


def test_contained_topics_are_the_per_step_topics_no_reader_outside_the_process_needs():
    every = {topics.CLOCK, topics.EXO_JOINT_STATES, topics.PATIENT_JOINT_STATES,
             topics.INTERACTION, topics.ASSIST_REFERENCE, topics.TORQUE_COMMAND,
             topics.INNER_STATE}
    graph = ["outer_loop", "inner_loop", "plant"]
    assert topics.contained_topics(graph + ["recorder"]) == every
    assert topics.contained_topics(graph, recorder_elsewhere=False) == every
    # A recorder that may run in another process reads every topic: none is contained.
    assert topics.contained_topics(graph) == frozenset()
    # The controllers on another host: the plant's state and interaction have readers there,
    # /clock only the hosted recorder.
    assert topics.contained_topics(["plant", "recorder"]) == {topics.CLOCK}
    # The plant elsewhere: what it reads (command, reference) leaves the process.
    assert topics.contained_topics(["outer_loop", "inner_loop", "recorder"]) == \
        {topics.INNER_STATE}
    # Not per step: markers, /tf, the cycle report, the path.
    assert topics.TF not in topics.contained_topics(graph + ["recorder"])


def test_a_contained_topic_goes_to_dds_only_while_an_outside_reader_is_matched():
    topics._local = None
    try:
        topics.enable_local_delivery(["outer_loop", "inner_loop", "plant", "recorder"])
        plant, outer = _Node("plant"), _Node("outer_loop")
        got = []
        topics.create_graph_subscription(outer, None, topics.INTERACTION, got.append, raw=True)
        pub = topics.create_table_publisher(plant, None, topics.INTERACTION)
        dds = plant.publishers[topics.INTERACTION]
        pub.publish(b"0")
        dds.matched = 1                       # a reader outside the process matched
        pub.publish(b"1")
        pub.publish(b"2")
        dds.matched = 0                       # and left
        pub.publish(b"3")
        assert dds.sent == [b"1", b"2"]
        topics.drain_local()
        assert got == [b"0", b"1", b"2", b"3"]  # the hosted reader gets every step
        assert pub.get_subscription_count() == 1  # what the start-up gates count: unchanged
        # The same publisher with the recorder possibly elsewhere writes every payload.
        topics._local = None
        topics.enable_local_delivery(["outer_loop", "inner_loop", "plant"])
        plant = _Node("plant")
        pub = topics.create_table_publisher(plant, None, topics.INTERACTION)
        pub.publish(b"0")
        assert plant.publishers[topics.INTERACTION].sent == [b"0"]
    finally:
        topics._local = None


def test_the_match_count_comes_from_the_native_handle_when_there_is_one():
    class Handle(_Handle):
        def __init__(self):
            super().__init__()
            self.matched = 0

        def get_subscription_count(self):
            return self.matched

    dds = _DdsPublisher(topics.CLOCK)
    dds.handle = Handle()
    dds.matched = 5  # the wrapper's count is not the one read
    pub = topics.RawPublisher(dds, contained=True)
    pub.publish(b"a")
    dds.handle.matched = 1
    pub.publish(b"b")
    assert dds.handle.raw == [b"b"]
