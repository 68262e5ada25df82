#!/usr/bin/env python3
"""An outside publisher of payloads that do not parse, on every topic the graph's nodes read.

    python malformed_publisher.py COUNTS.json --marker TOPIC [--every 10] [--seed 0]

Once its writers have matched every reader of the graph on those topics, it offers ``--marker``
(a std_msgs/Empty publisher the plant's start-up can wait for). Then, on every ``--every``-th
state of the exoskeleton it sees (stamp t_k, the step the plant waits on), it publishes on each
topic, stamped t_k where a stamp is read: the message cut short (by 4 bytes or more: Fast DDS
pads a payload to a multiple of 4 bytes, with zeros, so a message cut by 1-3 bytes arrives whole
but for its last bytes, and decodes; and never to nothing: an empty payload stalls the writer's
reliable stream, nothing after it is delivered), random bytes of its length, the
same after a valid encapsulation header, the message with a long random tail, and the message
with a big-endian encapsulation header; none of them decodes (checked with
``ulpes_common.wire``; a kind no payload of the topic can be is skipped: any 8 bytes after a
Clock's header are a clock; and Fast DDS refuses to send a payload longer than a bounded type's
largest, a Clock's 12 bytes: counted as ``refused``).
Sent (and refused) counts per topic and kind go to COUNTS.json after each burst. Stops at
SIGINT/SIGTERM.
"""
from __future__ import annotations

import argparse
import json
import random
import signal
from pathlib import Path

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty

from ulpes_common import cdr_messages as cm
from ulpes_common import topics, wire
from ulpes_msgs.msg import AssistReference, Interaction, JointTorqueCommand

_Z2 = (0.0, 0.0)
#: topic -> (type, a valid payload stamped t (ns), its reader)
TARGETS = {
    topics.TORQUE_COMMAND: (JointTorqueCommand, lambda t: cm.JointTorqueCommandEncoder().encode(
        t, _Z2), wire.torque_command),
    topics.ASSIST_REFERENCE: (AssistReference, lambda t: cm.AssistReferenceEncoder().encode(
        t, 0, 1.0, 0.0, (0.0, 0.0, 0.0), _Z2, _Z2, _Z2, _Z2), wire.assist_reference),
    topics.EXO_JOINT_STATES: (JointState, lambda t: cm.JointStateEncoder(
        topics.EXO_JOINT_NAMES).encode(t, _Z2, _Z2, _Z2), wire.arm_state),
    topics.PATIENT_JOINT_STATES: (JointState, lambda t: cm.JointStateEncoder(
        topics.PATIENT_JOINT_NAMES).encode(t, _Z2, _Z2, _Z2), wire.arm_state),
    topics.INTERACTION: (Interaction, lambda t: cm.InteractionEncoder().encode(
        t, _Z2, _Z2, _Z2, (0.0, 0.0, 0.0), _Z2, 0.0, True), wire.interaction),
    topics.CLOCK: (Clock, cm.encode_clock, wire.clock_ns),
}
KINDS = ("truncated", "random", "random_body", "oversized", "wrong_header")


def malformed(kind: str, valid: bytes, rng: random.Random) -> bytes:
    if kind == "truncated":  # never empty, and short by 4 or more bytes (below)
        return valid[:rng.randrange(1, len(valid) - 3)]
    if kind == "random":
        return rng.randbytes(len(valid))
    if kind == "random_body":
        return b"\x00\x01\x00\x00" + rng.randbytes(len(valid) - 4)
    if kind == "oversized":
        return valid + rng.randbytes(rng.randrange(64, 512))
    return b"\x00\x00" + valid[2:]  # CDR big-endian: the right bytes, the wrong header


class Injector(Node):
    def __init__(self, out: Path, marker: str, every: int, seed: int):
        super().__init__("malformed_publisher")
        self.out, self.marker_topic, self.every = out, marker, every
        self.rng = random.Random(seed)
        self.writers = {t: topics.create_graph_publisher(self, typ, t)
                        for t, (typ, _, _) in TARGETS.items()}
        #: readers of each topic in the graph: the table's nodes that read it, and the recorder
        self.expected = {t: 1 + sum(t in inputs for inputs in topics.SUBSCRIBED.values())
                         for t in TARGETS}
        self.sent = {t: dict.fromkeys(KINDS, 0) for t in TARGETS}
        self.refused = {t: dict.fromkeys(KINDS, 0) for t in TARGETS}
        self.marker = None
        self.last = -1
        topics.create_graph_subscription(self, JointState, topics.EXO_JOINT_STATES, self.on_exo,
                                         topics.subscription_qos(), raw=True)
        self.create_timer(0.05, self.check_matched)

    def check_matched(self) -> None:
        if self.marker is not None:
            return
        if any(w.get_subscription_count() < self.expected[t] for t, w in self.writers.items()):
            return
        if topics.unmatched_readers(self, self.writers):
            return
        self.marker = self.create_publisher(Empty, self.marker_topic, topics.graph_qos(1))
        self.marker.publish(Empty())
        self.get_logger().info(f"matched every reader: offering {self.marker_topic}")

    def on_exo(self, data: bytes) -> None:
        try:
            stamp = wire.arm_state(data).stamp_ns
        except wire.WireError:  # ours (this node reads the topic it corrupts)
            return
        if self.marker is None or stamp <= self.last or (stamp // 1_000_000) % self.every:
            return
        self.last = stamp
        for topic, (_, encode, read) in TARGETS.items():
            valid = encode(stamp)
            for kind in KINDS:
                for _ in range(20):
                    payload = malformed(kind, valid, self.rng)
                    try:
                        read(payload)
                        continue
                    except wire.WireError:
                        pass
                    try:  # as it arrives: Fast DDS pads a payload to a multiple of 4
                        read(payload + bytes(-len(payload) % 4))
                    except wire.WireError:
                        break  # it does not decode: what we want to send
                else:
                    continue  # every try decoded: the topic has no such payload
                try:
                    self.writers[topic].publish(payload)
                except RCLError:  # "cannot publish data": past the type's largest size
                    self.refused[topic][kind] += 1
                    continue
                self.sent[topic][kind] += 1
        self.out.write_text(json.dumps({"sent": self.sent, "refused": self.refused}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--marker", required=True)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    rclpy.init()
    node = Injector(a.out, a.marker, a.every, a.seed)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
