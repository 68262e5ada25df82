"""The plant node: a thin ROS 2 adapter around ``ulpes_sim.plant_model.Plant``.

It owns time. Lock-step mode (default), step k:
  1. publish ``/clock`` = t_k and the joint states of step k (stamp t_k);
  2. wait for the ``JointTorqueCommand`` stamped t_k and, while a publisher of it exists, the
     ``AssistReference`` stamped t_k (the patient's muscle model follows its θ_d);
  3. apply them (saturated, 2.4), publish ``Interaction`` (stamp t_k), integrate one Δ.
A command missing after ``command.timeout`` wall seconds is a deadline miss: the safe command
(zero motor torque) is applied, the miss counted and logged. A bad command (NaN/Inf, wrong size)
for the pending step is rejected, counted, and the safe command used; one whose stamp answers no
pending step is rejected and counted. Bytes that do not decode as a JointTorqueCommand (or an
AssistReference) answer nothing: they are dropped and counted per reason (``undecodable.*`` on
/diagnostics, ``ulpes_common.wire``), and the pending step keeps waiting for a valid answer.

Lossless recording (lock-step): the state of step k is published only once every recorder of
the run has written step k − ``topics.RECORD_WINDOW`` (its progress on
``/ulpes/recorder/progress``, ``ulpes_common.recorder_gate``); meanwhile the step is *held*
(counters ``recorder_holds``, ``longest_recorder_hold``), no deadline runs. At the end the plant
waits until its recorders have written its last step before its writers go. A recorder hosted
in the plant's process offers no progress and holds nothing: it takes the payloads at their
publishers, so no writer history lies between them.

Real-time mode steps on a wall-clock timer (step k due at t_start + k·Δ wall) with the latest
command and reference, however old, instead of waiting. What that costs is counted, in the log's
final line and on /diagnostics: ``late_steps`` (a step that began more than Δ after it was due;
the pacer catches up by running due steps back to back, at most ``_MAX_CATCH_UP`` per tick, and
slips its schedule beyond that), ``stale_command_steps`` (the applied command answered an older
state than the step's) with ``command_age_max`` / ``command_age_mean`` (how many steps older,
over the steps that had a command), and ``no_command_steps`` (no command yet: the safe command).

Loop delay ``command.delay_steps`` = d (default 0): the command answering step k (or the safe
command that replaced a missing or rejected one) enters a delay line, and over step k the plant
applies the one that answered step k − d; the first d steps apply the safe command. Lock-step
still waits for step k's command, so a delayed run is as reproducible as any; real-time mode
puts its latest command through the same line (d paced steps on top of its own latency).

Joint-state ``effort`` at stamp t_k is the torque applied over [t_{k-1}, t_k] (motor torque τ_m
for the exoskeleton, muscle torque τ_p for the patient): what the time-delay estimator needs.
"""
from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from ulpes_common import cdr_messages, topics, wire
from ulpes_common.lockstep import CachedCount, CommandDelay
from ulpes_common.node_runtime import EXECUTOR_PARAM, main_for, request_shutdown
from ulpes_common.outcome import EXIT_DEADLINE, EXIT_DIVERGED, EXIT_FAILED, report
from ulpes_common.paramspec import ParamSpec
from ulpes_common.recorder_gate import RecorderGate, decode_progress
from ulpes_common.ros_params import declare_parameters, refuse_undeclared
from ulpes_msgs.msg import AssistReference, Interaction, JointTorqueCommand
from ulpes_sim.plant_model import PLANT_PARAMS, InvalidCommand, Plant, PlantDiverged
from ulpes_sim.visualization import VISUALIZATION_PARAMS, PlantVisualization

#: Parameters of the node's plumbing (the physics parameters are PLANT_PARAMS).
NODE_PARAMS = (
    ParamSpec("mode", "lockstep", "lockstep: wait for each step's command; realtime: pace to the "
              "wall clock and use the latest command", choices=("lockstep", "realtime")),
    ParamSpec("duration", 40.0, "sim time after which the run ends (0 = never)", "s", low=0.0),
    ParamSpec("command.timeout", 2.0, "wall time to wait for a step's command before applying "
              "the safe command (lock-step)", "s", low=0.0, low_open=True),
    ParamSpec("command.delay_steps", 0, "loop delay d: over step k the plant applies the command "
              "that answered step k - d (the first d steps: the safe command); lock-step still "
              "waits for step k's command", "steps", low=0, high=10000),
    ParamSpec("command.on_timeout", "continue", "after a deadline miss: continue with the safe "
              "command, or apply it to the missed step and stop the run",
              choices=("continue", "stop")),
    ParamSpec("command.stall_after", 0.1, "lock-step: a step whose command came later than this "
              "after its state was published (a stalled link or node, shorter than "
              "command.timeout) is counted as a stall (counters stalls, longest_wait)", "s",
              low=0.0, low_open=True),
    ParamSpec("command.reject_above", 1e6, "a command with an effort magnitude above this is "
              "rejected as implausible (counted, safe command used); below it, it is saturated "
              "to exo.torque_limit (2.4)", "N*m", low=0.0, low_open=True),
    ParamSpec("startup.wait_for_publishers", (topics.TORQUE_COMMAND,),
              "topics that must have a publisher before step 0 is published"),
    ParamSpec("startup.timeout", 60.0, "wall time to wait for the start-up condition", "s",
              low=0.0, low_open=True),
    ParamSpec("seed", 0, "seed of the plant's random draws (Case 3 masses, noise, initial pose)",
              low=0, high=2**31 - 1),
    ParamSpec("gui", False, "open the pybullet GUI window"),
    ParamSpec("diagnostics.period", 1.0, "sim time between /diagnostics summaries", "s",
              low=0.0, low_open=True),
    EXECUTOR_PARAM,
    *VISUALIZATION_PARAMS,
)

#: Old names of renamed parameters -> their names now (refused with that hint).
RENAMED_PARAMS = {"command_timeout": "command.timeout", "on_timeout": "command.on_timeout",
                  "diagnostics_period": "diagnostics.period",
                  "command_delay_steps": "command.delay_steps"}

_WATCHDOG_PERIOD = 0.01  # s wall: resolution of deadline-miss detection and start-up polling
_MAX_CATCH_UP = 5  # real-time mode: due steps run back to back per pacer tick, at most


class PlantNode(Node):
    def __init__(self):
        super().__init__("plant")
        p = declare_parameters(self, NODE_PARAMS + PLANT_PARAMS)
        refuse_undeclared(self, RENAMED_PARAMS)
        self._reject_above = p["command.reject_above"]
        self._delay = CommandDelay(p["command.delay_steps"])
        self.executor_kind = p["executor"]
        self._mode, self._timeout, self._stop_on_miss = (p["mode"], p["command.timeout"],
                                                         p["command.on_timeout"] == "stop")
        self._stall_after = p["command.stall_after"]
        self._startup_topics = [t for t in p["startup.wait_for_publishers"] if t]
        self._startup_timeout = p["startup.timeout"]
        plant_params = {s.name: p[s.name] for s in PLANT_PARAMS}
        try:
            self.plant = Plant(plant_params, seed=p["seed"], gui=p["gui"])
        except ValueError as exc:  # ParameterError from cross-checks (unreachable pose, ...)
            from ulpes_common.ros_params import fail
            fail(self, exc)
        self._dt_ns = int(round(self.plant.dt * 1e9))
        self._end_step = (int(round(p["duration"] / self.plant.dt)) if p["duration"] > 0
                          else None)
        self._diag_every = max(1, int(round(p["diagnostics.period"] / self.plant.dt)))

        sub_qos = topics.subscription_qos()
        pub, sub = topics.create_table_publisher, topics.create_graph_subscription
        self._pub_clock = pub(self, ClockMsg, topics.CLOCK)
        self._pub_exo = pub(self, JointState, topics.EXO_JOINT_STATES)
        self._pub_patient = pub(self, JointState, topics.PATIENT_JOINT_STATES)
        self._pub_interaction = pub(self, Interaction, topics.INTERACTION)
        self._pub_diag = pub(self, DiagnosticArray, topics.DIAGNOSTICS)
        # Raw subscriptions: the fields used are read from the wire bytes (ulpes_common.wire);
        # bytes that do not decode are dropped and counted, never taken for an answer.
        self.undecodable = wire.DropCounts()
        self._sub_command = sub(self, JointTorqueCommand, topics.TORQUE_COMMAND, wire.raw_callback(
            self, topics.TORQUE_COMMAND, wire.torque_command, self._on_command, self.undecodable),
            sub_qos, raw=True)
        self._sub_reference = sub(self, AssistReference, topics.ASSIST_REFERENCE, wire.raw_callback(
            self, topics.ASSIST_REFERENCE, wire.assist_reference, self._on_reference,
            self.undecodable), sub_qos, raw=True)
        # The recorders' progress (what they wrote): in lock-step, the gate on our publishing.
        # Over DDS also in one process: the recorders it counts are the ones in other processes.
        self._sub_progress = sub(self, Header, topics.RECORDER_PROGRESS, self._on_progress_bytes,
                                 topics.subscription_qos(depth=10), raw=True, local=False)
        # Start-up: our readers must have matched the named topics' writers, and our step-0
        # writers every reader of the graph (volatile readers get nothing sent before that).
        self._own_readers = {topics.TORQUE_COMMAND: self._sub_command,
                             topics.ASSIST_REFERENCE: self._sub_reference}
        self._step_writers = {topics.CLOCK: self._pub_clock,
                              topics.EXO_JOINT_STATES: self._pub_exo,
                              topics.PATIENT_JOINT_STATES: self._pub_patient,
                              topics.INTERACTION: self._pub_interaction}
        self._reference_publishers = CachedCount(
            lambda: self.count_publishers(topics.ASSIST_REFERENCE))
        self._vis = PlantVisualization(self, self.plant, p)  # /robot_description, /tf, markers

        self._step = 0
        self._command = None       # effort answering the pending step
        self._reference = None     # AssistReference answering the pending step
        self._latest_command = None  # real-time mode: (stamp ns, effort) of the newest answer
        self._latest_reference = None  # real-time mode
        self._deadline = math.inf
        self._running = False
        self._finished = False
        self.counters = {"steps": 0, "deadline_misses": 0, "rejected_commands": 0}
        self._end_reason = (0, "duration reached")
        self._gate = None
        self._held = None    # (record, reference) of the step whose state waits for a recorder
        self._held_since = 0.0
        self._ending = None  # (code) of a finished run waiting for its recorders' last step
        if self._mode == "lockstep":  # waits for a command longer than command.stall_after
            self.counters.update(stalls=0, longest_wait=0.0, recorder_holds=0,
                                 longest_recorder_hold=0.0)
            self._gate = RecorderGate(topics.RECORD_WINDOW, self._dt_ns,
                                      self._sub_progress.get_publisher_count)
        if self._mode == "realtime":
            self.counters.update(late_steps=0, stale_command_steps=0, no_command_steps=0,
                                 command_age_max=0, command_age_mean=0.0)
            self._age_sum = 0
            self._commanded_steps = 0
            self._latest_stamp = -1
            self._t_due = None  # wall time the next step is due
        self._t_start_wall = time.monotonic()
        self._t_run_wall = None

        # Per-step messages are published as exact CDR bytes (ulpes_common.cdr_messages): no
        # message objects to refill and no rclpy conversion on the per-step path.
        self._exo_encoder = cdr_messages.JointStateEncoder(topics.EXO_JOINT_NAMES)
        self._patient_encoder = cdr_messages.JointStateEncoder(topics.PATIENT_JOINT_NAMES)
        self._interaction_encoder = cdr_messages.InteractionEncoder()
        self._applied_motor = (0.0, 0.0)
        self._applied_muscle = (0.0, 0.0)
        #: Called with t_k (ns) right after /clock = t_k is published: a process that hosts the
        #: other nodes sets their sim time from here (ulpes_bringup.composition) instead of a
        #: /clock reader per node.
        self.clock_listeners: list = []

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(_WATCHDOG_PERIOD, self._on_watchdog, clock=steady)
        self._pacer = None
        if self._mode == "realtime":
            self._pacer = self.create_timer(self.plant.dt, self._on_pace, clock=steady)
        self.get_logger().info(
            f"plant ready: {self._mode}, dt = {self.plant.dt * 1e3:g} ms, duration = "
            f"{p['duration']:g} s"
            + (f", command delay {self._delay.steps} steps" if self._delay.steps else "")
            + f"; waiting for publishers on {self._startup_topics}")

    # ----- time and state -------------------------------------------------------------------
    def _stamp_ns(self) -> int:
        return self._step * self._dt_ns

    def _publish_state(self) -> None:
        ns = self._stamp_ns()
        self._pub_clock.publish(cdr_messages.encode_clock(ns))
        for listener in self.clock_listeners:
            listener(ns)
        m = self.plant.measure()
        self._pub_exo.publish(self._exo_encoder.encode(ns, m.exo_position, m.exo_velocity,
                                                       self._applied_motor))
        self._pub_patient.publish(self._patient_encoder.encode(
            ns, m.patient_position, m.patient_velocity, self._applied_muscle))
        self._command = None
        self._reference = None
        self._deadline = time.monotonic() + self._timeout

    def _advance(self, command) -> None:
        """Apply the command of step k − d (``command`` answers step k, None = safe command; d =
        ``command.delay_steps``) and the pending reference; integrate one Δ."""
        command = self._delay.push(command)
        ref = self._reference
        desired_pos = ref.position if ref is not None else None
        desired_vel = ref.velocity if ref is not None else None
        try:
            try:
                rec = self.plant.apply_and_step(command, desired_pos, desired_vel)
            except InvalidCommand as exc:
                self._reject(f"step {self._step}: {exc}")
                rec = self.plant.apply_and_step(None, desired_pos, desired_vel)
                command = None
        except PlantDiverged as exc:
            # The closed loop is unstable (e.g. a TDE gain alpha too small for the inertia):
            # stop the run cleanly, state restored, recording intact.
            self.get_logger().error(f"plant diverged at step {self._step} "
                                    f"(t = {self._step * self.plant.dt:.3f} s): {exc}")
            self._finish(code=EXIT_DIVERGED, reason=f"plant diverged at t = "
                         f"{self._step * self.plant.dt:.3f} s sim: {exc}")
            return
        self._pub_interaction.publish(self._interaction_encoder.encode(
            self._stamp_ns(), rec.assist_torque, rec.muscle_torque, rec.tremor_torque,
            (rec.endpoint[0], rec.endpoint[1], 0.0), rec.motor_torque,
            rec.movement_capability, command is not None))
        self._applied_motor = rec.motor_torque
        self._applied_muscle = rec.muscle_torque
        self._step += 1
        self.counters["steps"] = self._step
        if self._step % self._diag_every == 0:
            self._publish_diagnostics()
        if self._end_step is not None and self._step >= self._end_step:
            self._finish(*self._end_reason)
        elif self._gate is not None and self._step > self._gate.limit \
                and not self._gate.allows(self._step):
            self._hold(rec, ref)
        else:
            self._publish_state()
            self._vis.after_step(self._step, rec, ref)  # after the state: off the critical path

    # ----- the recorders' gate (lock-step) ----------------------------------------------------
    def _hold(self, rec, ref) -> None:
        """A recorder is more than the window behind: the state of this step waits for it."""
        self._held = (rec, ref)
        self._held_since = time.monotonic()
        self._deadline = math.inf  # nothing is asked of the controllers meanwhile
        self.counters["recorder_holds"] += 1
        behind = min(self._gate.confirmed().values(), default=-1)
        self.get_logger().info(
            f"holding step {self._step}: a recorder has written only through step {behind} "
            f"(window {self._gate.window} steps); the state goes out when it catches up",
            throttle_duration_sec=1.0)

    def _release(self) -> None:
        """Publish a held step's state once every recorder is within the window again."""
        if self._held is None or self._finished or not self._gate.allows(self._step):
            return
        rec, ref = self._held
        self._held = None
        waited = time.monotonic() - self._held_since
        c = self.counters
        c["longest_recorder_hold"] = max(c["longest_recorder_hold"], round(waited, 3))
        if waited > self._stall_after:
            self.get_logger().info(f"step {self._step} released after {waited:.3f} s",
                                   throttle_duration_sec=1.0)
        self._publish_state()
        self._vis.after_step(self._step, rec, ref)

    def _recorded(self) -> bool:
        """Whether every recorder has written the last step this plant integrated."""
        gate = self._gate
        return gate is None or gate.refresh() - gate.window >= self._step - 1

    def _on_progress_bytes(self, data: bytes) -> None:
        progress = decode_progress(data)
        if progress is None or self._gate is None:  # not a progress payload: dropped
            return
        self._gate.on_progress(progress)
        if self._held is not None:
            self._release()
        elif self._ending is not None and self._recorded():
            self._end_now()

    def _end_now(self) -> None:
        code, self._ending = self._ending, None
        request_shutdown(self, code)

    def _finish(self, code: int = 0, reason: str = "duration reached") -> None:
        if self._finished:
            return
        self._finished = True
        self._running = False
        self._publish_state()  # the final state, so every listener sees t_end
        self._publish_diagnostics()
        # request_shutdown waits until every reader acknowledged these before the writers go
        # (per-node; the one-process host does the same once the others have answered).
        wall = time.monotonic() - (self._t_run_wall or self._t_start_wall)
        sim = self._step * self.plant.dt
        if code:
            report(self.get_name(), code, reason)
        self.get_logger().info(
            f"run finished ({reason}): {self._step} steps = {sim:.3f} s sim in {wall:.1f} s wall "
            f"(real-time factor {sim / wall if wall > 0 else 0:.2f}); " + ", ".join(
                f"{k} = {v}" for k, v in self.counters.items() if k != "steps")
            + (f", undecodable payloads = {self.undecodable.summary()}"
               if self.undecodable.total else ""))
        # The recorders' own "written" for the last step, not a fixed wait for acknowledgements:
        # however late a recorder is, the end waits for it (while it is there).
        self._ending = code
        if self._recorded():
            self._end_now()

    # ----- inputs ---------------------------------------------------------------------------
    def _reject(self, why: str) -> None:
        self.counters["rejected_commands"] += 1
        self.get_logger().error(f"rejected torque command ({why}); safe command used",
                                throttle_duration_sec=1.0)

    def _on_command(self, msg: wire.TorqueCommandView) -> None:
        if not self._running:
            return
        stamp = msg.stamp_ns
        effort = msg.effort
        if self._mode == "realtime":
            if stamp >= self._latest_stamp:  # the newest answer wins, whatever order they come
                self._latest_stamp = stamp
                self._latest_command = (stamp, effort)
            return
        if stamp != self._stamp_ns():
            self.counters["rejected_commands"] += 1
            self.get_logger().error(
                f"rejected torque command stamped {stamp * 1e-9:.3f} s: it answers no pending "
                f"step (pending {self._stamp_ns() * 1e-9:.3f} s)", throttle_duration_sec=1.0)
            return
        if self._command is not None:
            return  # duplicate answer to this step: the first one counts
        if len(effort) != 2 or not all(math.isfinite(v) and abs(v) <= self._reject_above
                                       for v in effort):
            self._reject(f"step {self._step}: effort {list(effort)} must be 2 finite values of "
                         f"at most {self._reject_above:g} N*m")
            self._advance(None)
            return
        self._command = (float(effort[0]), float(effort[1]))
        self._try_advance()

    def _on_reference(self, msg: wire.AssistReferenceView) -> None:
        if self._mode == "realtime":  # the latest reference, as for the command
            if self._running and (self._latest_reference is None
                                  or msg.stamp_ns >= self._latest_reference.stamp_ns):
                self._latest_reference = msg
            return
        if self._running and msg.stamp_ns == self._stamp_ns():
            self._reference = msg
            self._try_advance()

    def _try_advance(self) -> None:
        if self._command is None:
            return
        if self._reference is None and self._reference_publishers() > 0:
            return
        waited = time.monotonic() - (self._deadline - self._timeout)  # since the state went out
        if waited > self._stall_after:
            self.counters["stalls"] += 1
            self.counters["longest_wait"] = max(self.counters["longest_wait"], round(waited, 3))
            self.get_logger().warning(f"stall: step {self._step} waited {waited:.3f} s for its "
                                      "command", throttle_duration_sec=1.0)
        self._advance(self._command)

    def _startup_missing(self) -> list[str]:
        """What step 0 still waits for: publishers of the start-up topics (matched by our reader
        where we have one), and readers of our per-step topics that our writer has not matched."""
        missing = []
        for t in self._startup_topics:
            reader = self._own_readers.get(t)
            matched = (reader.get_publisher_count() if reader is not None
                       else self.count_publishers(t))
            if matched == 0:
                missing.append(f"no publisher on {t}")
        missing += [f"a reader of {t} not matched yet"
                    for t in topics.unmatched_readers(self, self._step_writers)]
        return missing

    # ----- timers ---------------------------------------------------------------------------
    def _on_watchdog(self) -> None:
        if self._ending is not None and self._recorded():  # a recorder gone meanwhile
            self._end_now()
        if self._held is not None:
            self._release()  # a recorder that went away holds nothing
            return
        if self._finished:
            return
        if self._gate is not None:  # a recorder that joined (or was discovered) since
            self._gate.refresh()
        if not self._running:
            missing = self._startup_missing()
            if not missing:
                self._running = True
                self._t_run_wall = time.monotonic()
                self._reference_publishers.refresh()
                self.get_logger().info("start-up condition met: publishing step 0")
                self._publish_state()
            elif time.monotonic() - self._t_start_wall > self._startup_timeout:
                self.get_logger().error(f"start-up condition not met after "
                                        f"{self._startup_timeout:g} s ({'; '.join(missing)}); "
                                        f"giving up")
                self._finish(code=EXIT_FAILED, reason="start-up timeout: " + "; ".join(missing))
            return
        if self._mode == "lockstep" and time.monotonic() > self._deadline:
            self.counters["deadline_misses"] += 1
            self.get_logger().warning(
                f"deadline miss at step {self._step} (t = {self._step * self.plant.dt:.3f} s): "
                f"no command within {self._timeout:g} s; safe command applied",
                throttle_duration_sec=1.0)
            if self._stop_on_miss:  # the safe command for the missed step, then the end
                missing = "no command" if self._command is None else "no assist reference"
                self._end_step = self._step + 1
                self._end_reason = (EXIT_DEADLINE, (
                    f"deadline miss at t = {self._step * self.plant.dt:.3f} s sim: {missing} "
                    f"within command.timeout = {self._timeout:g} s; safe command applied, run "
                    "stopped (command.on_timeout = stop)"))
                self._advance(None)
                return
            if self._reference is None:
                self._reference_publishers.refresh()
            self._advance(None)

    def _on_pace(self) -> None:
        if not self._running or self._finished:
            return
        now = time.monotonic()
        if self._t_due is None:  # step 0 was published at start-up: step 1 is due Δ later
            self._t_due = (self._t_run_wall or now) + self.plant.dt
        for _ in range(_MAX_CATCH_UP):
            if self._finished or now < self._t_due:
                return
            if now - self._t_due > self.plant.dt:
                self.counters["late_steps"] += 1
            self._t_due += self.plant.dt
            self._pace_one()
            # Hosted with the controllers (one process): let them answer this state before the
            # next catch-up step, as controllers in their own processes would meanwhile.
            topics.drain_local()
            now = time.monotonic()
        if now - self._t_due > self.plant.dt:  # still behind: slip the schedule, do not race
            self._t_due = now

    def _pace_one(self) -> None:
        """One real-time step with the newest command and reference, whatever their age."""
        self._reference = self._latest_reference
        latest = self._latest_command
        c = self.counters
        if latest is None:
            c["no_command_steps"] += 1
            self._advance(None)
            return
        stamp, cmd = latest
        age = max(0, (self._stamp_ns() - stamp) // self._dt_ns)
        c["stale_command_steps"] += age > 0
        c["command_age_max"] = max(c["command_age_max"], age)
        self._age_sum += age
        self._commanded_steps += 1
        c["command_age_mean"] = round(self._age_sum / self._commanded_steps, 3)
        if len(cmd) != 2 or not all(
                math.isfinite(v) and abs(v) <= self._reject_above for v in cmd):
            self._reject(f"step {self._step}: effort {list(cmd)} must be 2 finite values of "
                         f"at most {self._reject_above:g} N*m")
            self._advance(None)
            return
        self._advance((float(cmd[0]), float(cmd[1])))

    # ----- diagnostics ----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        status = DiagnosticStatus(name="ulpes_sim: plant", hardware_id="pybullet")
        c = self.counters
        misses = c["deadline_misses"] + c["rejected_commands"] + c.get("late_steps", 0) \
            + c.get("stale_command_steps", 0) + c.get("no_command_steps", 0) \
            + self.undecodable.total
        status.level = DiagnosticStatus.OK if misses == 0 else DiagnosticStatus.WARN
        status.message = "lock-step" if self._mode == "lockstep" else "real-time"
        values = dict(self.counters)
        values.update(self.undecodable.diagnostic_values())
        sat = self.plant.saturation_counts
        values["saturation_shoulder"], values["saturation_elbow"] = int(sat[0]), int(sat[1])
        values["sim_time"] = f"{self._step * self.plant.dt:.3f}"
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr = DiagnosticArray(status=[status])
        topics.ns_to_stamp(self._stamp_ns(), arr.header.stamp)
        self._pub_diag.publish(arr)
        # One line per simulated second: run_sim's progress bar reads it.
        self.get_logger().info(f"sim_time={self._step * self.plant.dt:.3f} " + " ".join(
            f"{k}={v}" for k, v in self.counters.items()))

    def halt(self) -> None:
        """Stop stepping now (a host's stop request); the state of the pending step stays the
        last one published."""
        if not self._finished:
            if self._running:
                self.get_logger().info(f"interrupted at step {self._step} "
                                       f"(t = {self._step * self.plant.dt:.3f} s)")
            self._finished = True
            self._running = False

    def on_shutdown(self) -> None:
        if not self._finished and self._running:
            self.get_logger().info(f"interrupted at step {self._step} "
                                   f"(t = {self._step * self.plant.dt:.3f} s)")
        plant = getattr(self, "plant", None)
        if plant is not None:
            plant.close()


def main(args=None) -> None:
    main_for(PlantNode)


if __name__ == "__main__":
    main()
