"""The controllers' gate before their first answer to the plant: every reader matched, the plant's
included.

``topics.unmatched_readers`` compares a writer's matched readers with the readers the node's graph
knows. Discovery is not symmetric: the plant's reader of the assist reference can match the outer
loop's writer (the plant starts) before the outer loop has heard of that reader at all; then the
graph count and the matched count agree without it, the first answer goes out, and the plant's
volatile reader never gets it (the plant waits, and misses its deadline at step 0). Seen with a
Fast DDS discovery server across two hosts, where each side's endpoints reach the other through
the server on its own schedule.

A reader the plant creates after its participant has discovered the controller's writer is the
worst case: the plant's side matches it at once, the controller's side only once the reader's
announcement arrives (the one-process graph creates the recorder first, which discovers the
controllers' writers before the plant's readers exist).

So before its first answer a controller also waits until its graph shows the plant's reader
(node ``plant``) of each topic it publishes that the plant reads (``topics.SUBSCRIBED["plant"]``);
then ``unmatched_readers`` counts that reader too. (The first answer answers a state the plant
published, so the plant exists; its node name may be the last thing heard of it.) The wait is
bounded, so that a stand-in plant of another name, or one that reads none of them, is not kept
waiting for ever: :data:`PATIENCE` wall seconds while no node named ``plant`` is seen publishing
the patient's joint state, :data:`PLANT_PATIENCE` once it is (its readers' announcements are
then on their way). The longer bound was needed: with a discovery server, on two loaded cores
(load average 5–8), the plant's reader took longer than 0.5 s to reach the inner loop, whose
first command then went to no reader and the plant missed its step-0 deadline. No rclpy here:
``node`` is the controller's rclpy node.
"""
from __future__ import annotations

import time

from ulpes_common import topics

#: Wall seconds a controller waits, before its first answer, for the graph to show the plant's
#: readers while no node named ``plant`` is seen (a stand-in plant of another name)...
PATIENCE = 0.5
#: ...and once the plant is seen publishing its state (below the plant's default
#: command.timeout of 2 s, which runs from the same state's publication).
PLANT_PATIENCE = 1.5


class FirstAnswerGate:
    """``missing()``: why the first answer must wait (empty: it may go)."""

    def __init__(self, node, writers: dict):
        self._node, self._writers = node, writers
        self._plant_reads = [t for t in writers if t in topics.SUBSCRIBED["plant"]]
        self._since: float | None = None
        self._plant_seen = False

    def missing(self) -> list[str]:
        node = self._node
        found = [f"a reader of {t} not matched yet"
                 for t in topics.unmatched_readers(node, self._writers)]
        if self._since is None:
            self._since = time.monotonic()
        if not self._plant_reads:
            return found
        if not self._plant_seen:
            self._plant_seen = any(i.node_name == "plant" for i in
                                   node.get_publishers_info_by_topic(topics.PATIENT_JOINT_STATES))
        if time.monotonic() - self._since > (PLANT_PATIENCE if self._plant_seen else PATIENCE):
            return found
        for topic in self._plant_reads:
            if "plant" in topics.local_reader_nodes(topic):
                continue  # the plant reads it in this process (topics.enable_local_delivery)
            if not any(i.node_name == "plant" for i in node.get_subscriptions_info_by_topic(topic)):
                found.append(f"the plant's reader of {topic} not discovered yet")
        return found
