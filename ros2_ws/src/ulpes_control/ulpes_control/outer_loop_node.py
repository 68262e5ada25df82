"""The outer-loop node: a thin ROS 2 adapter around ``OuterLoopController``.

Step k is answered once the patient joint state stamped t_k is in and, when the node answered
step k−1 itself, the plant's ``Interaction`` of step k−1 (its strap and muscle torques feed the
cycle's τ̄_a, Eq. 3.2). It publishes the ``AssistReference`` stamped t_k and, when a cycle ends at
this step, a ``CycleReport``.

Inputs that do not decode (``ulpes_common.wire``) are dropped and counted per reason; the node's
/diagnostics status (``ulpes_control: outer_loop``, every simulated second) carries the counts.
Real-time mode (``mode: realtime``, the plant's): it answers only the newest patient state it
holds (read up to what its readers hold, ``topics.take_held``) and drops the older unanswered
ones (``skipped_states``), so a node that fell behind answers the plant's present, not its past.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from ulpes_common import cdr_messages, topics, wire
from ulpes_common.first_answer import FirstAnswerGate
from ulpes_common.lockstep import (
    CONTROLLER_MODE_PARAM,
    STATUS_PERIOD_NS,
    CachedCount,
    StampInbox,
)
from ulpes_common.markers import LINE_STRIP, MarkerSpec, encode_marker_array
from ulpes_common.node_runtime import EXECUTOR_PARAM, main_for
from ulpes_common.ros_params import declare_parameters, fail, refuse_undeclared
from ulpes_control.controller_status import ControllerStatus
from ulpes_control.outer_loop import OUTER_LOOP_PARAMS, RENAMED_PARAMS, OuterLoopController
from ulpes_control.trajectory import path_polyline
from ulpes_msgs.msg import AssistReference, CycleReport, Interaction

NODE_PARAMS = (
    CONTROLLER_MODE_PARAM,
    EXECUTOR_PARAM,
)


class OuterLoopNode(ControllerStatus, Node):
    STATUS_NAME = "ulpes_control: outer_loop"
    LOG_NAME = "outer loop"
    #: On sim time, the ROS clock is the stamp of the step last answered (set_sim_time), not a
    #: /clock reader (node_runtime.attach_sim_clock).
    SIM_CLOCK_FROM_STEPS = True
    set_sim_time = None

    def __init__(self):
        super().__init__("outer_loop")
        p = declare_parameters(self, NODE_PARAMS + OUTER_LOOP_PARAMS)
        refuse_undeclared(self, RENAMED_PARAMS)
        self.executor_kind = p["executor"]
        try:
            self.controller = OuterLoopController({s.name: p[s.name] for s in OUTER_LOOP_PARAMS})
        except ValueError as exc:
            fail(self, exc)
        self._realtime = p["mode"] == "realtime"
        self._reading_ahead = False
        self.counters = {"answered_steps": 0}
        if self._realtime:
            self.counters["skipped_states"] = 0
        pub, sub = topics.create_table_publisher, topics.create_graph_subscription
        self._inbox = StampInbox(("patient", "interaction"))
        # Raw subscriptions: the fields used are read from the wire bytes (ulpes_common.wire);
        # bytes that do not decode are dropped and counted.
        self.undecodable = wire.DropCounts()
        self._readers = [
            sub(self, msg_type, topic, wire.raw_callback(
                self, topic, decode, lambda m, name=name: self._on_input(name, m),
                self.undecodable), topics.subscription_qos(topic=topic), raw=True)
            for name, msg_type, topic, decode in (
                ("patient", JointState, topics.PATIENT_JOINT_STATES, wire.arm_state),
                ("interaction", Interaction, topics.INTERACTION, wire.interaction))]
        # Writers after readers: whoever sees our reference writer has our readers too.
        self._pub_diag = pub(self, DiagnosticArray, topics.DIAGNOSTICS)
        self._pub_cycle = pub(self, CycleReport, topics.CYCLE_REPORT)
        self._pub_reference = pub(self, AssistReference, topics.ASSIST_REFERENCE)
        self._writers = {topics.ASSIST_REFERENCE: self._pub_reference,
                         topics.CYCLE_REPORT: self._pub_cycle}
        self._first_answer = FirstAnswerGate(self, self._writers)
        # Before the first answer our writers must match every reader (volatile readers get
        # nothing published earlier); retried here since no input arrives meanwhile.
        self._startup_retry = self.create_timer(
            0.01, self._retry_start, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._interaction_publishers = CachedCount(
            lambda: self.count_publishers(topics.INTERACTION))
        self._last_answered = None  # stamp (ns) of the last step answered
        # Per-step messages as exact CDR bytes (ulpes_common.cdr_messages).
        self._reference_encoder = cdr_messages.AssistReferenceEncoder()
        # The desired path (3.1) for viewers: once (transient-local) and again at every cycle
        # end, so a player that seeks into a recording shows it again within one cycle.
        self._pub_path = pub(self, MarkerArray, topics.PATH_MARKERS)
        self._path_marker = MarkerSpec("desired_path", 0, LINE_STRIP, (0.004, 0.0, 0.0),
                                       (0.1, 0.75, 0.2, 0.8))
        self._path_marker.points = [(x, y, 0.0) for x, y in
                                    path_polyline(self.controller.generator.path)]
        self._pub_path.publish(encode_marker_array([self._path_marker], 0))
        self.get_logger().info(f"outer loop ready: path = {p['trajectory.name']}")

    def _retry_start(self) -> None:
        if self._last_answered is not None:
            self._startup_retry.cancel()
            return
        self._answer_pending()

    def _on_input(self, name: str, msg) -> None:
        self._inbox.put(name, msg.stamp_ns, msg)
        if not self._reading_ahead:
            self._answer_pending()

    def _answer_pending(self) -> None:
        if not self._realtime:  # lock-step: every state, in order
            for pending in self._inbox.pending("patient"):
                if not self._try_answer(pending):
                    break
            return
        # Real-time: first what our readers hold already, then only the newest state.
        self._reading_ahead = True
        try:
            for reader in self._readers:
                topics.take_held(reader)
        finally:
            self._reading_ahead = False
        _, skipped = self._inbox.answer_newest("patient", self._try_answer,
                                               after=self._last_answered)
        self.counters["skipped_states"] += skipped

    def _try_answer(self, stamp: int) -> bool:
        if self._last_answered is not None and stamp <= self._last_answered:
            return True
        patient = self._inbox.get("patient", stamp)
        if patient is None:
            return False
        if self._last_answered is None and self._first_answer.missing():
            return False  # first answer: wait until every reader is matched (_retry_start)
        if self._last_answered is not None:
            previous = self._inbox.get("interaction", self._last_answered)
            if previous is None:
                if self._interaction_publishers() > 0:
                    return False
            else:
                self.controller.record_interaction(previous.assist_torque, previous.muscle_torque)
        if self.set_sim_time is not None:
            self.set_sim_time(stamp)
        out = self.controller.update(stamp * 1e-9, patient.position, patient.velocity)
        self._pub_reference.publish(self._reference_encoder.encode(
            stamp, out.cycle, out.cycle_duration, out.cycle_time,
            (float(out.endpoint_desired[0]), float(out.endpoint_desired[1]), 0.0),
            out.position, out.velocity, out.acceleration, out.assist_torque))
        report = out.cycle_report
        if report is not None:
            msg = CycleReport()
            topics.ns_to_stamp(stamp, msg.header.stamp)
            msg.cycle = report.cycle
            msg.start_time = float(report.start_time)
            msg.duration = float(report.duration)
            msg.mean_assist = float(report.mean_assist)
            msg.mean_assist_definition = report.mean_assist_definition
            msg.next_duration = float(report.next_duration)
            self._pub_cycle.publish(msg)
            self._pub_path.publish(encode_marker_array([self._path_marker], stamp))
            self.get_logger().info(
                f"cycle {report.cycle} ended at {stamp * 1e-9:.3f} s: k_d = {report.duration:.3f}"
                f" s, mean assist = {report.mean_assist:.2f} ({report.mean_assist_definition}),"
                f" next k_d = {report.next_duration:.3f} s")
        self._inbox.discard_through(stamp - 1)  # keep this step's interaction for step k+1
        self._last_answered = stamp
        self.counters["answered_steps"] += 1
        if stamp % STATUS_PERIOD_NS == 0:
            self._publish_status(stamp)
        return True


def main(args=None) -> None:
    main_for(OuterLoopNode)


if __name__ == "__main__":
    main()
