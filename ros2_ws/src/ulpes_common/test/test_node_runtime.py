"""node_runtime's raw /clock reader: a node on sim time loses rclpy's typed /clock reader, and a
/clock published in the graph still sets its clock (own context, reserved domain, localhost)."""
import time

import pytest

from ulpes_common import cdr_messages, node_runtime, topics, wire


def test_clock_ns_reads_the_clock_and_refuses_other_bytes():
    assert wire.clock_ns(cdr_messages.encode_clock(12_345_000_000_789)) == 12_345_000_000_789
    with pytest.raises(wire.WireError):
        wire.clock_ns(b"\x00\x01\x00\x00\x01")


def test_a_node_on_sim_time_reads_clock_raw_and_its_clock_follows(ulpes_domain, monkeypatch):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ulpes_domain.id)
    sim = rclpy.create_node("on_sim_time", context=ctx,
                            parameter_overrides=[Parameter("use_sim_time", value=True)])
    wall = rclpy.create_node("on_wall_time", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(sim)
    executor.add_node(wall)
    try:
        typed = sim._time_source._clock_sub
        assert typed is not None and typed.topic_name == topics.CLOCK
        assert node_runtime.read_clock_raw(sim) is True
        assert node_runtime.read_clock_raw(wall) is False  # not on sim time: left alone
        assert sim._time_source._clock_sub is None
        readers = [s for s in sim.subscriptions if s.topic_name == topics.CLOCK]
        assert len(readers) == 1 and readers[0] is not typed and readers[0].raw
        pub = wall.create_publisher(Clock, topics.CLOCK, 10)
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "the raw /clock reader did not match"
            executor.spin_once(timeout_sec=0.05)
        pub.publish(cdr_messages.encode_clock(7_000_000_123))
        deadline = time.monotonic() + 10
        while sim.get_clock().now().nanoseconds != 7_000_000_123:
            assert time.monotonic() < deadline, "the sim clock did not follow /clock"
            executor.spin_once(timeout_sec=0.05)
        assert wall.get_clock().now().nanoseconds > 1_000_000_000_000_000_000  # wall time
    finally:
        executor.shutdown()
        sim.destroy_node()
        wall.destroy_node()
        rclpy.shutdown(context=ctx)


def test_shared_sim_time_sets_every_clock_and_drives_their_timers(ulpes_domain, monkeypatch):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ulpes_domain.id)
    nodes = [rclpy.create_node(f"sim_{i}", context=ctx,
                               parameter_overrides=[Parameter("use_sim_time", value=True)])
             for i in range(3)]
    executor = SingleThreadedExecutor(context=ctx)
    fired = []
    try:
        for node in nodes:
            executor.add_node(node)
        set_sim_time = node_runtime.detach_time_sources(nodes)
        assert all(n._time_source._clock_sub is None for n in nodes)
        set_sim_time(1_000_000_000)
        nodes[1].create_timer(0.5, lambda: fired.append(nodes[1].get_clock().now().nanoseconds))
        for ns in (1_000_000_000, 1_250_000_000, 1_499_000_000):
            set_sim_time(ns)
            executor.spin_once(timeout_sec=0.01)
            assert [n.get_clock().now().nanoseconds for n in nodes] == [ns] * 3
        assert fired == []  # half a sim second has not passed
        set_sim_time(1_500_000_000)
        deadline = time.monotonic() + 10
        while not fired:
            assert time.monotonic() < deadline, "a sim-time timer did not fire"
            executor.spin_once(timeout_sec=0.05)
        assert fired == [1_500_000_000]
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_attach_sim_clock_gives_a_lock_step_node_its_steps_and_others_a_raw_reader(ulpes_domain,
                                                                                   monkeypatch):
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    class StepNode(Node):
        SIM_CLOCK_FROM_STEPS = True
        set_sim_time = None

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ulpes_domain.id)
    on_sim = [Parameter("use_sim_time", value=True)]
    steps = StepNode("steps", context=ctx, parameter_overrides=on_sim)
    other = rclpy.create_node("other", context=ctx, parameter_overrides=on_sim)
    wall = StepNode("wall", context=ctx)
    try:
        assert node_runtime.attach_sim_clock(steps) == "steps"
        assert node_runtime.attach_sim_clock(other) == "clock"
        assert node_runtime.attach_sim_clock(wall) is None and wall.set_sim_time is None
        # no /clock reader of any kind for the lock-step node; one raw reader for the other
        assert steps._time_source._clock_sub is None
        assert not [s for s in steps.subscriptions if s.topic_name == topics.CLOCK]
        assert [s.raw for s in other.subscriptions if s.topic_name == topics.CLOCK] == [True]
        steps.set_sim_time(3_000_000_001)
        assert steps.get_clock().now().nanoseconds == 3_000_000_001
    finally:
        for node in (steps, other, wall):
            node.destroy_node()
        rclpy.shutdown(context=ctx)
