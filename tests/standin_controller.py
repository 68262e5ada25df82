"""A stand-in controller for plant tests: PD to a fixed pose, answering each state by its stamp.

    python standin_controller.py OUT.json [--fault nan@10,stale@20,silent@30] [--kp 50 --kd 5]
                                          [--qos graph|tutorial]

Writes every exoskeleton and patient joint state it received to OUT.json when it stops (SIGINT,
or when no state arrives for 3 s after the first). ``nan@K`` answers step K with NaN torques,
``inf@K`` with an infinite one, ``huge@K`` with 1e12 N*m, ``stale@K`` sends an answer stamped
one step back before the right one, ``silent@K`` does not answer step K (the plant must time
out). ``--qos tutorial`` creates the publisher and subscriptions exactly as the rclpy tutorials
do (``create_publisher(T, topic, 10)``: reliable, volatile, depth 10); ``graph`` (default) uses
the graph's QoS.
"""
import argparse
import json
import signal
import time

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ulpes_common import topics
from ulpes_msgs.msg import JointTorqueCommand


class StandIn(Node):
    def __init__(self, faults, kp, kd, target, qos_kind="graph"):
        super().__init__("standin_controller")
        if qos_kind == "tutorial":  # exactly the tutorial: a plain depth, rclpy's defaults
            self.create_subscription(JointState, topics.EXO_JOINT_STATES, self.on_exo, 10)
            self.create_subscription(JointState, topics.PATIENT_JOINT_STATES, self.on_patient, 10)
            self.pub = self.create_publisher(JointTorqueCommand, topics.TORQUE_COMMAND, 10)
        else:
            qos = topics.graph_qos()
            self.create_subscription(JointState, topics.EXO_JOINT_STATES, self.on_exo,
                                     topics.subscription_qos(topic=topics.EXO_JOINT_STATES))
            self.create_subscription(JointState, topics.PATIENT_JOINT_STATES, self.on_patient,
                                     topics.subscription_qos(topic=topics.PATIENT_JOINT_STATES))
            self.pub = self.create_publisher(JointTorqueCommand, topics.TORQUE_COMMAND, qos)
        self.faults, self.kp, self.kd, self.target = faults, kp, kd, target
        self.exo, self.patient = [], []
        self.last_rx = None
        # graph QoS: no answer before our writer matched the plant's (volatile) command reader,
        # as the graph's controllers do (an answer sent earlier would be lost, and lock-step
        # would wait for it until command.timeout). The states wait meanwhile: the readers are
        # transient-local. A tutorial client cannot know; it relies on discovery being quick.
        self.gate = qos_kind != "tutorial"
        self.waiting = []

    def on_patient(self, m):
        self.patient.append([topics.stamp_to_ns(m.header.stamp), *m.position, *m.velocity,
                             *m.effort])

    def matched(self) -> bool:
        return not self.gate or self.pub.get_subscription_count() > 0

    def on_exo(self, m):
        if not self.matched():
            self.waiting.append(m)
            return
        while self.waiting:
            self.answer(self.waiting.pop(0))
        self.answer(m)

    def flush(self):
        """Answer the states that arrived before our writer matched (called from the loop)."""
        if self.waiting and self.matched():
            while self.waiting:
                self.answer(self.waiting.pop(0))

    def answer(self, m):
        self.last_rx = time.monotonic()
        ns = topics.stamp_to_ns(m.header.stamp)
        k = len(self.exo)
        self.exo.append([ns, *m.position, *m.velocity, *m.effort])
        fault = self.faults.get(k)
        if fault == "silent":
            return
        cmd = JointTorqueCommand()
        if fault == "stale":
            topics.ns_to_stamp(max(0, ns - 1_000_000), cmd.header.stamp)
            cmd.effort = [1.0, 1.0]
            self.pub.publish(cmd)
        cmd.header.stamp = m.header.stamp
        if fault == "nan":
            cmd.effort = [float("nan"), 0.0]
        elif fault == "inf":
            cmd.effort = [0.0, float("-inf")]
        elif fault == "huge":
            cmd.effort = [1e12, 0.0]
        else:
            cmd.effort = [self.kp * (self.target[i] - m.position[i]) - self.kd * m.velocity[i]
                          for i in range(2)]
        self.pub.publish(cmd)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--fault", default="")
    ap.add_argument("--kp", type=float, default=50.0)
    ap.add_argument("--kd", type=float, default=5.0)
    ap.add_argument("--target", type=float, nargs=2, default=[0.3, 1.2])
    ap.add_argument("--qos", choices=("graph", "tutorial"), default="graph")
    a = ap.parse_args()
    faults = {int(f.split("@")[1]): f.split("@")[0] for f in a.fault.split(",") if f}
    rclpy.init()
    node = StandIn(faults, a.kp, a.kd, a.target, a.qos)
    stop = {"v": False}
    signal.signal(signal.SIGINT, lambda *_: stop.__setitem__("v", True))
    signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__("v", True))
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    while not stop["v"]:
        ex.spin_once(timeout_sec=0.05 if not node.waiting else 0.005)
        node.flush()
        if node.last_rx is not None and time.monotonic() - node.last_rx > 3.0:
            break
    with open(a.out, "w") as f:
        json.dump({"exo": node.exo, "patient": node.patient}, f)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
