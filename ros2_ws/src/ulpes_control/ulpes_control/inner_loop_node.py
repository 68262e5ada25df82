"""The inner-loop node: a thin ROS 2 adapter around ``InnerLoopController``.

Step k is answered once the exoskeleton and patient joint states stamped t_k are in and — while a
publisher of it exists — the ``AssistReference`` stamped t_k (computed by the outer loop from the
same patient state). Then it publishes the ``JointTorqueCommand`` stamped t_k and the
``InnerLoopState`` of that step. Answering only complete steps keeps lock-step runs deterministic.

Start-up: the first answer waits until the topics of ``startup.wait_for_publishers`` have a
publisher our reader matched, and our command writer has matched at least one reader and every
reader of it in the graph (subscriptions are volatile: nothing published before a match arrives).

Inputs that do not decode (``ulpes_common.wire``) are dropped and counted per reason; the node's
/diagnostics status (``ulpes_control: inner_loop``, every simulated second) carries the counts.
Real-time mode (``mode: realtime``, the plant's): it answers only the newest complete step it
holds (read up to what its readers hold, ``topics.take_held``) and drops the older unanswered
states (``skipped_states``).
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ulpes_common import cdr_messages, topics, wire
from ulpes_common.first_answer import FirstAnswerGate
from ulpes_common.lockstep import (
    CONTROLLER_MODE_PARAM,
    STATUS_PERIOD_NS,
    CachedCount,
    StampInbox,
)
from ulpes_common.node_runtime import EXECUTOR_PARAM, main_for
from ulpes_common.paramspec import ParamSpec
from ulpes_common.ros_params import declare_parameters, fail, override_value, refuse_undeclared
from ulpes_control.controller_status import ControllerStatus
from ulpes_control.inner_loop import (
    LAW_MODULES_SPEC,
    RENAMED_PARAMS,
    InnerLoopController,
    inner_loop_params,
)
from ulpes_control.laws import load_laws
from ulpes_msgs.msg import AssistReference, InnerLoopState, JointTorqueCommand

NODE_PARAMS = (
    ParamSpec("startup.wait_for_publishers", (),
              "topics that must have a publisher before the first step is answered (run_sim "
              "names the assist reference, so step 0 never runs without it)"),
    CONTROLLER_MODE_PARAM,
    EXECUTOR_PARAM,
)

_ZERO = (0.0, 0.0)


class InnerLoopNode(ControllerStatus, Node):
    STATUS_NAME = "ulpes_control: inner_loop"
    LOG_NAME = "inner loop"
    #: On sim time, the ROS clock is the stamp of the step last answered (set_sim_time), not a
    #: /clock reader (node_runtime.attach_sim_clock).
    SIM_CLOCK_FROM_STEPS = True
    set_sim_time = None

    def __init__(self):
        super().__init__("inner_loop")
        # The law modules first: the laws they register decide the rest of the table.
        try:
            load_laws(override_value(self, LAW_MODULES_SPEC.name, ()))
        except ValueError as exc:  # ParameterError naming laws.modules
            fail(self, exc)
        p = declare_parameters(self, NODE_PARAMS + inner_loop_params())
        refuse_undeclared(self, RENAMED_PARAMS)
        self.executor_kind = p["executor"]
        try:
            self.controller = InnerLoopController({s.name: p[s.name] for s in inner_loop_params()})
        except ValueError as exc:
            fail(self, exc)
        self._startup_topics = [t for t in p["startup.wait_for_publishers"] if t]
        self._started = False
        self._realtime = p["mode"] == "realtime"
        self._reading_ahead = False
        self.counters = {"answered_steps": 0}
        if self._realtime:
            self.counters["skipped_states"] = 0
        pub, sub = topics.create_table_publisher, topics.create_graph_subscription
        self._inbox = StampInbox(("exo", "patient", "reference"))
        # Raw subscriptions: the fields used are read from the wire bytes (ulpes_common.wire);
        # bytes that do not decode are dropped and counted.
        self.undecodable = wire.DropCounts()
        subs = {}
        for name, msg_type, topic, decode in (
                ("exo", JointState, topics.EXO_JOINT_STATES, wire.arm_state),
                ("patient", JointState, topics.PATIENT_JOINT_STATES, wire.arm_state),
                ("reference", AssistReference, topics.ASSIST_REFERENCE, wire.assist_reference)):
            subs[name] = sub(self, msg_type, topic, wire.raw_callback(
                self, topic, decode, lambda m, name=name: self._on_input(name, m),
                self.undecodable), topics.subscription_qos(topic=topic), raw=True)
        self._sub_reference = subs["reference"]
        self._readers = list(subs.values())
        # Writers after readers: whoever sees our command writer has our readers too.
        self._pub_diag = pub(self, DiagnosticArray, topics.DIAGNOSTICS)
        self._pub_state = pub(self, InnerLoopState, topics.INNER_STATE)
        self._pub_command = pub(self, JointTorqueCommand, topics.TORQUE_COMMAND)
        self._writers = {topics.TORQUE_COMMAND: self._pub_command,
                         topics.INNER_STATE: self._pub_state}
        self._first_answer = FirstAnswerGate(self, self._writers)
        # Until the first answer: retry while the start-up condition is not met (no input
        # arrives meanwhile: the plant waits for our answer).
        self._startup_retry = self.create_timer(
            0.01, self._retry_start, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._reference_publishers = CachedCount(
            lambda: self.count_publishers(topics.ASSIST_REFERENCE))
        self._last_answered = -1
        # Per-step messages as exact CDR bytes (ulpes_common.cdr_messages).
        self._command_encoder = cdr_messages.JointTorqueCommandEncoder()
        self.get_logger().info(f"inner loop ready: law = {p['law']}")

    def _on_input(self, name: str, msg) -> None:
        stamp = msg.stamp_ns
        if stamp <= self._last_answered:
            return
        self._inbox.put(name, stamp, msg)
        if self._reading_ahead:
            return
        if self._realtime:
            self._answer_newest()
        else:
            self._try_answer(stamp)

    def _answer_newest(self) -> None:
        """Real-time: first what our readers hold already, then only the newest complete step."""
        self._reading_ahead = True
        try:
            for reader in self._readers:
                topics.take_held(reader)
        finally:
            self._reading_ahead = False
        _, skipped = self._inbox.answer_newest("exo", self._try_answer,
                                               after=self._last_answered)
        self.counters["skipped_states"] += skipped

    def _startup_met(self) -> bool:
        """The start-up topics have publishers (matched by our reader where we have one), and our
        writers matched every reader in the graph, at least one of the commands."""
        for t in self._startup_topics:
            if t == topics.ASSIST_REFERENCE:
                if self._sub_reference.get_publisher_count() == 0:
                    return False
            elif self.count_publishers(t) == 0:
                return False
        return (self._pub_command.get_subscription_count() > 0
                and not self._first_answer.missing())

    def _retry_start(self) -> None:
        if self._started:
            self._startup_retry.cancel()
            return
        if self._realtime:
            self._answer_newest()
            return
        for stamp in self._inbox.pending("exo"):
            self._try_answer(stamp)

    def _try_answer(self, stamp: int) -> bool:
        """Answer step ``stamp`` if its inputs are in (True: answered)."""
        inbox = self._inbox
        exo, patient = inbox.get("exo", stamp), inbox.get("patient", stamp)
        if exo is None or patient is None:
            return False
        if not self._started:
            if not self._startup_met():
                return False  # inputs stay queued; the plant's lock-step waits for us
            self._started = True
            self._startup_retry.cancel()
            self._reference_publishers.refresh()
        ref = inbox.get("reference", stamp)
        if ref is None and self._reference_publishers() > 0:
            return False
        if self.set_sim_time is not None:
            self.set_sim_time(stamp)
        out = self.controller.update(
            stamp * 1e-9, exo.position, exo.velocity, exo.effort, patient.position,
            patient.velocity, ref.assist_torque if ref is not None else _ZERO)
        self._pub_command.publish(self._command_encoder.encode(stamp, out.torque_saturated))
        self._pub_state.publish(cdr_messages.encode_inner_loop_state(
            stamp, out.law, out.reference_position, out.reference_velocity,
            out.reference_acceleration, out.tracking_error, out.funnel_lower, out.funnel_upper,
            float(out.shifting), out.auxiliary, out.lumped_estimate, out.adaptive_estimate,
            out.torque_unsaturated, out.torque_saturated, out.funnel_violation))
        self._last_answered = stamp
        inbox.discard_through(stamp)
        self.counters["answered_steps"] += 1
        if stamp % STATUS_PERIOD_NS == 0:
            self._publish_status(stamp)
        return True


def main(args=None) -> None:
    main_for(InnerLoopNode)


if __name__ == "__main__":
    main()
