"""UPTAC outer loop: desired trajectory, impedance assist torque (3.4), task performance (3.2).

Pure Python (no rclpy). The node layer declares ``OUTER_LOOP_PARAMS`` as ROS parameters, calls
:meth:`OuterLoopController.record_interaction` with the plant's interaction of step k−1 and then
:meth:`OuterLoopController.update` at step k, and publishes the returned :class:`AssistCommand`
(ulpes_msgs/AssistReference) and, when present, its ``cycle_report`` (ulpes_msgs/CycleReport).

Choices where the paper is silent or wrong (see also ../doc/outer_loop.md):

* τ in (3.1) is the time within the current cycle, not the global time (trajectory.py).
* (3.2) is clamped to [k_min, k_max] (docs/errata.md#e14: unclamped it reaches 2k_min − k_max
  ≈ 0).
* τ̄_a ("average assistive torque of the previous cycle") is selectable; default the assistance
  share (docs/model.md#mean-assist), 100·Σ(|τ_a,1|+|τ_a,2|)/Σ(|τ_a,1|+|τ_a,2|+|τ_p,1|+|τ_p,2|)
  in %, because a plain mean torque (≲ 1 N·m here) never comes near ζ2 = 55 and sends k_d straight
  to k_min. ``mean_torque`` (mean |τ_a| over samples and joints, N·m) is the literal reading.
* The first cycle runs at k_d = k_max (no previous cycle); k_d is held for a whole cycle.
* A cycle ends at the first update whose cycle time is within half a control step of k_d
  (nearest step): a cycle of k_d s is exactly round(k_d/Δ) updates, with no float drift because
  the cycle time is the difference of the caller's time stamps, never a running sum.
* A cycle with no recorded interaction samples gives τ̄_a = 0 and keeps the previous k_d (no
  evidence to change the speed).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ulpes_common.paramspec import ParameterError, ParamSpec, require, validate
from ulpes_control import trajectory as traj

_isfinite = math.isfinite  # bound once: called every step

# Impedance (3.4) defaults: 1.25 × the patient's K_p = 85, B_p = 15.5 (docs/model.md#impedance).
_GAMMA = 1.25

OUTER_LOOP_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("trajectory.name", "circle",
              "desired path P_d: 'circle' (3.1) or 'case3_curve' (Sect. 4.3), or a path added "
              "with ulpes_control.trajectory.register_path"),
    ParamSpec("trajectory.centre", (0.35, 0.0), "path centre (p_ox, p_oy) in the arm plane (3.1)",
              "m", length=2),
    ParamSpec("trajectory.radius", 0.15, "path size: circle radius r_d (3.1); Case-3 amplitude "
              "of b", "m", low=0.0, low_open=True),
    ParamSpec("trajectory.elbow_sign", 1, "inverse-kinematics branch kept: sign of θ2 (+1: θ2 in "
              "(0, π), −1: θ2 in (−π, 0))", "", low=-1, high=1),
    ParamSpec("arm.link_lengths", (0.30, 0.28), "patient link lengths [upper arm l1, forearm l2] "
              "for the kinematics", "m", low=0.0, low_open=True, length=2),
    ParamSpec("impedance.stiffness", (_GAMMA * 85.0, _GAMMA * 85.0),
              "K_a diagonal of the assist impedance (3.4), [shoulder, elbow]", "N*m/rad",
              low=0.0, length=2),
    ParamSpec("impedance.damping", (_GAMMA * 15.5, _GAMMA * 15.5),
              "B_a diagonal of the assist impedance (3.4), [shoulder, elbow]", "N*m*s/rad",
              low=0.0, length=2),
    ParamSpec("task.k_min", 3.0, "k_min: shortest cycle duration (3.2)", "s",
              low=0.0, low_open=True),
    ParamSpec("task.k_max", 6.0, "k_max: longest cycle duration, used for the first cycle (3.2)",
              "s", low=0.0, low_open=True),
    ParamSpec("task.zeta1", 1.0 / 13.0, "ζ1: slope of the task performance function (3.2), per "
              "unit of τ̄_a", "", low=0.0, low_open=True),
    ParamSpec("task.zeta2", 55.0, "ζ2: threshold of the task performance function (3.2) in the "
              "unit of τ̄_a (paper: 55, Case 3: 60)", "", low=0.0, low_open=True),
    ParamSpec("task.mean_assist_definition", "assistance_share",
              "τ̄_a in (3.2): 'assistance_share' = strap torque magnitude as a percentage of "
              "strap + voluntary muscle torque magnitudes over the previous cycle "
              "(docs/model.md#mean-assist), or 'mean_torque' = mean absolute strap torque over "
              "samples and joints in N*m",
              choices=("assistance_share", "mean_torque")),
    ParamSpec("model.time_step", 0.001, "control period Δ; a cycle ends on the step nearest to k_d",
              "s", low=0.0, low_open=True),
    ParamSpec("handover.enabled", False, "smooth hand-over between cycles (paper Sect. 4.3 "
              "future work): phase-continuous path, 1/k_d blended over handover.time; false = "
              "paper behaviour (each cycle restarts at phase 0 with the new k_d)"),
    ParamSpec("handover.time", 1.0, "duration of the 1/k_d blend after a cycle change; at most "
              "task.k_min", "s", low=0.0, low_open=True),
    ParamSpec("handover.blend", "quintic", "blend of the phase rate: 'cubic' (C1 rate, "
              "continuous θ̈_d) or 'quintic' (C2 rate, also continuous jerk)",
              choices=traj.BLENDS),
)

#: Old names of renamed parameters -> their names now (refused with that hint).
RENAMED_PARAMS = {"time_step": "model.time_step"}


# --- task performance function and τ̄_a -----------------------------------------------------

def task_performance(mean_assist: float, k_min: float, k_max: float, zeta1: float,
                     zeta2: float) -> float:
    """Cycle duration k_d (s) from τ̄_a by the task performance function (3.2):

        k_d = k_max − (k_max − k_min)(1 − tanh(ζ1(τ̄_a − ζ2))),

    clamped to [k_min, k_max] (docs/errata.md#e14: unclamped, small τ̄_a gives
    k_d → 2k_min − k_max). It is non-decreasing in τ̄_a: more assistance needed → longer, slower
    cycle."""
    k = k_max - (k_max - k_min) * (1.0 - math.tanh(zeta1 * (mean_assist - zeta2)))
    if not k >= k_min:  # also catches NaN
        return k_min
    return k if k <= k_max else k_max


class InteractionAccumulator:
    """Running sums over one cycle of |τ_a,i| (delivered strap torque) and |τ_p,i| (voluntary
    muscle torque, 3.3, tremor excluded), from which every τ̄_a definition is computed."""

    __slots__ = ("sum_assist", "sum_muscle", "samples", "rejected")

    def __init__(self):
        self.clear()

    def clear(self) -> None:
        """Zero the sums and counts (start of a cycle)."""
        self.sum_assist = 0.0
        self.sum_muscle = 0.0
        self.samples = 0
        self.rejected = 0

    def add(self, assist_torque, muscle_torque) -> bool:
        """Add one step's sample; a non-finite sample is skipped and counted in ``rejected``."""
        a = abs(float(assist_torque[0])) + abs(float(assist_torque[1]))
        m = abs(float(muscle_torque[0])) + abs(float(muscle_torque[1]))
        if not (_isfinite(a) and _isfinite(m)):
            self.rejected += 1
            return False
        self.sum_assist += a
        self.sum_muscle += m
        self.samples += 1
        return True


def assistance_share(acc: InteractionAccumulator) -> float:
    """τ̄_a = 100·Σ(|τ_a,1|+|τ_a,2|)/Σ(|τ_a,1|+|τ_a,2|+|τ_p,1|+|τ_p,2|), % (docs/model.md).
    0 when nothing was recorded or every torque was zero (no assistance delivered)."""
    total = acc.sum_assist + acc.sum_muscle
    return 100.0 * acc.sum_assist / total if total > 0.0 else 0.0


def mean_torque(acc: InteractionAccumulator) -> float:
    """τ̄_a = mean over samples and joints of |τ_a,i|, N·m (the paper's literal wording)."""
    return acc.sum_assist / (2.0 * acc.samples) if acc.samples else 0.0


MEAN_ASSIST_DEFINITIONS: dict[str, Callable[[InteractionAccumulator], float]] = {
    "assistance_share": assistance_share,
    "mean_torque": mean_torque,
}


# --- outputs -------------------------------------------------------------------------------

@dataclass(slots=True)
class CycleSummary:
    """End-of-cycle report; fields match ulpes_msgs/CycleReport (stamp = the update's time)."""

    cycle: int
    start_time: float
    duration: float
    mean_assist: float
    mean_assist_definition: str
    next_duration: float


@dataclass(slots=True)
class AssistCommand:
    """One step's outer-loop output; fields match ulpes_msgs/AssistReference, plus
    ``cycle_report`` (a CycleSummary when the previous cycle ended at this step, else None).
    Per-joint and endpoint fields are tuples of two floats."""

    cycle: int
    cycle_duration: float
    cycle_time: float
    endpoint_desired: tuple
    position: tuple
    velocity: tuple
    acceleration: tuple
    assist_torque: tuple
    cycle_report: CycleSummary | None = None


def impedance_assist_torque(theta_d, theta_dot_d, theta_p, theta_dot_p, stiffness,
                            damping) -> np.ndarray:
    """τ_da = K_a(θ_d − θ_p) + B_a(θ̇_d − θ̇_p) (3.4), K_a, B_a diagonal, N·m."""
    return np.array([stiffness[i] * (theta_d[i] - theta_p[i])
                     + damping[i] * (theta_dot_d[i] - theta_dot_p[i]) for i in range(2)])


# --- controller ----------------------------------------------------------------------------

class OuterLoopController:
    """Outer loop of UPTAC: per step P_d → θ_d, θ̇_d, θ̈_d and τ_da (3.4); per cycle τ̄_a → k_d (3.2).

    The cycle clock starts at the time of the first :meth:`update` after construction or
    :meth:`reset`. Times passed to :meth:`update` must not decrease (call :meth:`reset` on a
    simulation reset)."""

    def __init__(self, params: dict | None = None):
        p = validate(OUTER_LOOP_PARAMS, params, RENAMED_PARAMS)
        require(p["task.k_min"] < p["task.k_max"], "task.k_min", p["task.k_min"],
                f"less than task.k_max = {p['task.k_max']:g} s")
        require(p["trajectory.elbow_sign"] != 0, "trajectory.elbow_sign",
                p["trajectory.elbow_sign"], "+1 or -1")
        require(p["trajectory.name"] in traj.PATHS, "trajectory.name", p["trajectory.name"],
                "one of: " + ", ".join(sorted(traj.PATHS)))
        require(p["model.time_step"] < p["task.k_min"], "model.time_step", p["model.time_step"],
                f"less than task.k_min = {p['task.k_min']:g} s")
        # The blend must end before the next cycle change: the phase gained during it is
        # ≤ handover.time / k_min revolutions.
        require(not p["handover.enabled"] or p["handover.time"] <= p["task.k_min"],
                "handover.time", p["handover.time"],
                f"at most task.k_min = {p['task.k_min']:g} s")
        self.params = p
        l1, l2 = p["arm.link_lengths"]
        path = traj.make_path(p["trajectory.name"], p["trajectory.centre"], p["trajectory.radius"])
        self.generator = traj.TrajectoryGenerator(path, l1, l2, p["trajectory.elbow_sign"])
        try:
            self.generator.check_reachable()
        except ValueError as err:
            raise ParameterError("trajectory.radius", p["trajectory.radius"],
                                 f"a path inside the arm's workspace ({err})") from None
        self._ka = p["impedance.stiffness"]
        self._ba = p["impedance.damping"]
        self._k_min, self._k_max = p["task.k_min"], p["task.k_max"]
        self._zeta1, self._zeta2 = p["task.zeta1"], p["task.zeta2"]
        self._definition = p["task.mean_assist_definition"]
        self._mean_assist_fn = MEAN_ASSIST_DEFINITIONS[self._definition]
        self._half_step = 0.5 * p["model.time_step"]
        self._handover = p["handover.enabled"]
        self._handover_time = p["handover.time"]
        self._blend = p["handover.blend"]
        self.interaction = InteractionAccumulator()
        self._add_interaction = self.interaction.add
        self.reset()

    def reset(self) -> None:
        """Forget all cycles: the next update starts cycle 0 at k_d = k_max."""
        self.cycle = 0
        self.cycle_duration = self._k_max
        self.cycle_start: float | None = None
        self.last_time: float | None = None
        self.last_summary: CycleSummary | None = None
        self.interaction.clear()
        self._schedule: traj.PhaseSchedule | None = None

    def record_interaction(self, assist_torque, muscle_torque) -> None:
        """Add one sample of the delivered strap torque τ_a and the voluntary muscle torque τ_p
        (N·m, [shoulder, elbow]) to the running cycle's τ̄_a. Call it with the plant's step k−1
        before update(k): the sample then belongs to the cycle that was running."""
        self._add_interaction(assist_torque, muscle_torque)

    def mean_assist(self) -> float:
        """τ̄_a of the samples recorded so far in the running cycle."""
        return self._mean_assist_fn(self.interaction)

    def _end_cycle(self, time: float) -> CycleSummary:
        acc = self.interaction
        tau_bar = self._mean_assist_fn(acc)
        if acc.samples:
            next_k = task_performance(tau_bar, self._k_min, self._k_max, self._zeta1, self._zeta2)
        else:
            next_k = self.cycle_duration
        summary = CycleSummary(self.cycle, self.cycle_start, self.cycle_duration, tau_bar,
                               self._definition, next_k)
        self.cycle += 1
        self.cycle_start = time
        self.cycle_duration = next_k
        acc.clear()
        self.last_summary = summary
        return summary

    def update(self, time: float, patient_position, patient_velocity) -> AssistCommand:
        """One outer-loop step at sim time ``time`` (s) with the patient's θ_p (rad) and θ̇_p
        (rad/s): returns θ_d, θ̇_d, θ̈_d, P_d and τ_da (3.4), and a CycleSummary when the previous
        cycle ended at this step. Raises ValueError on non-finite input or decreasing time."""
        time = float(time)
        qp0, qp1 = float(patient_position[0]), float(patient_position[1])
        vp0, vp1 = float(patient_velocity[0]), float(patient_velocity[1])
        if not math.isfinite(time + qp0 + qp1 + vp0 + vp1):
            raise ValueError(f"non-finite outer-loop input: time={time!r}, θ_p=({qp0!r}, {qp1!r})"
                             f", θ̇_p=({vp0!r}, {vp1!r})")
        if self.last_time is not None and time < self.last_time:
            raise ValueError(f"time went backwards ({time!r} < {self.last_time!r}); call reset()")
        self.last_time = time
        report = None
        if self.cycle_start is None:
            self.cycle_start = time
            if self._handover:
                rate = 1.0 / self.cycle_duration
                self._schedule = traj.PhaseSchedule(time, 0.0, rate, rate, 0.0, self._blend)

        if self._handover:
            phase, rate, accel = self._schedule.evaluate(time)
            # Cycle change on the step nearest to phase = 1 (half a step of phase ahead).
            if phase + rate * self._half_step >= 1.0:
                report = self._end_cycle(time)
                self._schedule = traj.PhaseSchedule(time, phase - 1.0, rate,
                                                    1.0 / self.cycle_duration,
                                                    self._handover_time, self._blend)
                phase, rate, accel = self._schedule.evaluate(time)
            desired = self.generator.sample(phase, rate, accel)
        else:
            if time - self.cycle_start >= self.cycle_duration - self._half_step:
                report = self._end_cycle(time)
            desired = self.generator.sample_cycle_time(time - self.cycle_start,
                                                       self.cycle_duration)

        (qd0, qd1), (vd0, vd1) = desired.position, desired.velocity
        ka, ba = self._ka, self._ba
        tau = (ka[0] * (qd0 - qp0) + ba[0] * (vd0 - vp0),
               ka[1] * (qd1 - qp1) + ba[1] * (vd1 - vp1))
        # Tuples of floats, not numpy arrays: at two elements numpy's construction alone costs
        # more than this whole update (the per-step path).
        return AssistCommand(self.cycle, self.cycle_duration, time - self.cycle_start,
                             desired.endpoint, desired.position, desired.velocity,
                             desired.acceleration, tau, report)
