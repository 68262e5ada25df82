"""Patient muscle model (Eq. 3.3), movement-capability schedule k_m(t) and tremor (no ROS).

τ_p = k_m(t)·(K_p(θ_d − θ_p) + B_p(θ̇_d − θ̇_p))                                  (3.3)

K_p, B_p diagonal ([shoulder, elbow]); θ_d, θ̇_d the patient's desired joint trajectory (the
outer loop's IK of P_d); k_m ∈ (0, 1] the movement capability (1 = unimpaired).

k_m(t) is a piecewise-linear list of (time, value) knots, held constant before the first and after
the last knot. The paper's Case 1 schedule (0.1 until 6 s, +0.05/s, 1 from 24 s) is the knots
(0, 0.1), (6, 0.1), (24, 1.0): :data:`CASE1_CAPABILITY_KNOTS`.

Case 3 muscle shaking ("tremor"): 0.075·sin(8πt) N·m on both joints, i.e. amplitude 0.075 N·m at
4 Hz; here per-joint amplitudes, a frequency and a phase, added to τ_p by the plant. It is not part
of the voluntary torque τ_p (docs/model.md excludes it from the assistance share).

Plain floats throughout (called once per physics substep).
"""
from __future__ import annotations

import math
from bisect import bisect_right
from itertools import pairwise

from ulpes_common.paramspec import require

CASE1_CAPABILITY_TIMES = (0.0, 6.0, 24.0)
CASE1_CAPABILITY_VALUES = (0.1, 0.1, 1.0)
CASE1_CAPABILITY_KNOTS = tuple(zip(CASE1_CAPABILITY_TIMES, CASE1_CAPABILITY_VALUES, strict=True))


class CapabilitySchedule:
    """k_m(t): piecewise-linear interpolation of (time s, value) knots, constant outside them.

    Raises ParameterError (naming ``times_name`` / ``values_name``) unless there is at least one
    knot, times are finite and strictly increasing, and every value is in (0, 1] (Eq. 3.3)."""

    def __init__(self, times, values, times_name: str = "patient.capability_times",
                 values_name: str = "patient.capability_values"):
        times = tuple(float(t) for t in times)
        values = tuple(float(v) for v in values)
        require(len(times) >= 1 and all(math.isfinite(t) for t in times), times_name, times,
                "at least one finite knot time (s)")
        require(len(values) == len(times), values_name, values,
                f"as many values as {times_name} has times ({len(times)})")
        require(all(b > a for a, b in pairwise(times)), times_name, times,
                "strictly increasing knot times (s)")
        require(all(0.0 < v <= 1.0 for v in values), values_name, values,
                "every value in (0, 1] (k_m, Eq. 3.3)")
        self.times, self.values = times, values
        # Per-segment slopes, precomputed: evaluation is one bisect and one multiply-add.
        self._slopes = tuple((values[i + 1] - values[i]) / (times[i + 1] - times[i])
                             for i in range(len(times) - 1))

    @property
    def knots(self) -> tuple[tuple[float, float], ...]:
        """The (time s, k_m) knots."""
        return tuple(zip(self.times, self.values, strict=True))

    def piece(self, t: float) -> tuple[float, float, float, float, float]:
        """The linear piece of k_m at ``t`` s: (start, end, value, slope, knot) such that for
        start <= s < end, k_m(s) is value + slope·(s − knot), the same float as ``__call__``
        returns (outside the knots slope = 0, and value + 0 is value). For a caller that
        evaluates k_m many times in a short window (the plant's substeps)."""
        times = self.times
        i = bisect_right(times, t) - 1
        if i < 0:
            return -math.inf, times[0], self.values[0], 0.0, times[0]
        if i >= len(self._slopes):
            return times[-1], math.inf, self.values[-1], 0.0, times[-1]
        return times[i], times[i + 1], self.values[i], self._slopes[i], times[i]

    def __call__(self, t: float) -> float:
        """k_m at time ``t`` s."""
        i = bisect_right(self.times, t) - 1
        if i < 0:
            return self.values[0]
        if i >= len(self._slopes):
            return self.values[-1]
        return self.values[i] + self._slopes[i] * (t - self.times[i])


def muscle_torque(k_m: float, stiffness, damping, desired_position, desired_velocity,
                  position, velocity) -> tuple[float, float]:
    """Voluntary patient torque τ_p of Eq. (3.3), N·m, per joint [shoulder, elbow].

    ``stiffness`` = diag K_p (N·m/rad), ``damping`` = diag B_p (N·m·s/rad)."""
    return (k_m * (stiffness[0] * (desired_position[0] - position[0])
                   + damping[0] * (desired_velocity[0] - velocity[0])),
            k_m * (stiffness[1] * (desired_position[1] - position[1])
                   + damping[1] * (desired_velocity[1] - velocity[1])))


class Tremor:
    """Muscle shaking τ_t(t) = a_i·sin(2π f t + φ), N·m per joint (Case 3: a = 0.075, f = 4 Hz,
    φ = 0, i.e. 0.075·sin(8πt)). Zero amplitudes switch it off at no cost."""

    def __init__(self, amplitude=(0.0, 0.0), frequency: float = 4.0, phase: float = 0.0):
        self.amplitude = (float(amplitude[0]), float(amplitude[1]))
        self.omega = 2.0 * math.pi * float(frequency)
        self.phase = float(phase)
        self.active = self.amplitude != (0.0, 0.0)

    def __call__(self, t: float) -> tuple[float, float]:
        """τ_t(t) per joint [shoulder, elbow], N·m."""
        if not self.active:
            return 0.0, 0.0
        s = math.sin(self.omega * t + self.phase)
        return self.amplitude[0] * s, self.amplitude[1] * s
