"""The graph's topic table and what is derived from it (no ROS graph needed)."""
from ulpes_common import topics

GRAPH = ("plant", "outer_loop", "inner_loop")


def test_the_table_names_each_topic_once_with_a_known_publisher_and_rate():
    names = [t.name for t in topics.PUBLISHED]
    assert len(names) == len(set(names))
    for t in topics.PUBLISHED:
        assert t.publisher in ("plant", "outer_loop", "inner_loop", "recorder"), t
        assert t.rate in (topics.PER_STEP, topics.PER_CYCLE, topics.PERIODIC, topics.VISUAL,
                          topics.ONCE), t
        assert t.type.count("/") == 2 and t.depth >= 1, t
    for node, inputs in topics.SUBSCRIBED.items():
        assert all(i in topics.TOPICS for i in inputs), node


def test_graph_topics_are_the_table_without_the_recorders_own_plus_rosout():
    assert topics.ROSOUT in topics.GRAPH_TOPICS
    assert topics.RECORDER_READY not in topics.GRAPH_TOPICS
    assert set(topics.GRAPH_TOPICS) - {topics.ROSOUT} == {
        t.name for t in topics.PUBLISHED if t.publisher != "recorder"}
    assert set(topics.VISUALIZATION_TOPICS) <= set(topics.GRAPH_TOPICS)


def test_the_ready_gate_follows_the_running_nodes_the_display_and_the_recording_set():
    every = topics.recorder_ready_topics(GRAPH + ("recorder",))
    assert topics.TF in every and topics.ROBOT_DESCRIPTION in every
    assert topics.RECORDER_READY not in every
    no_display = topics.recorder_ready_topics(GRAPH, visualization=False)
    assert topics.TF not in no_display and topics.TF_STATIC not in no_display
    assert topics.PATH_MARKERS in no_display  # the outer loop always publishes the path
    plant_only = topics.recorder_ready_topics(("plant",))
    assert topics.TORQUE_COMMAND not in plant_only and topics.CLOCK in plant_only
    assert topics.recorder_ready_topics(GRAPH, recorded=[topics.CLOCK, "/x"]) == [topics.CLOCK]


def test_start_up_gates_wait_for_the_inputs_of_other_running_nodes():
    assert topics.startup_topics("plant", GRAPH, record=True) == [
        topics.TORQUE_COMMAND, topics.ASSIST_REFERENCE, topics.RECORDER_READY]
    assert topics.startup_topics("plant", GRAPH, record=False) == [
        topics.TORQUE_COMMAND, topics.ASSIST_REFERENCE]
    assert topics.startup_topics("plant", ("plant", "inner_loop"), record=False) == [
        topics.TORQUE_COMMAND]
    # the controllers never wait for the plant (it waits for them)
    assert topics.startup_topics("inner_loop", GRAPH, record=True) == [topics.ASSIST_REFERENCE]
    assert topics.startup_topics("outer_loop", GRAPH, record=True) == []
