"""Admittance controller (3.5)-(3.6): exoskeleton reference from patient motion and desired assist.

theta_r = theta_p + Delta_theta (3.5), (B_s·s + K_s)·Delta_theta = tau_da per joint (3.6).

Discretisation (exact, no numerical differentiation of Delta_theta):

* Delta_theta is the first-order filter integrated *exactly* under a first-order hold of tau_da
  (tau_da linear between samples), so a step or ramp input gives the continuous-time response at
  the sample instants, without the one-sample lag of a zero-order hold:
  x_k = a·x_{k-1} + b0·u_k + b1·u_{k-1}, a = e^{-h/T}, T = B_s/K_s,
  b0 = (1 - (T/h)(1 - a))/K_s, b1 = ((T/h)(1 - a) - a)/K_s.
* Delta_theta' = (tau_da - K_s·Delta_theta)/B_s: the filter's own ODE, exact at the sample.
* Delta_theta'' = (tau_da' - K_s·Delta_theta')/B_s with tau_da' = (u_k - u_{k-1})/h, the slope of
  the hold segment (the same assumption as the integration).
* theta_p'' by backward difference of the measured (exact) patient velocity.

The filter starts at rest (Delta_theta = 0) with tau_da constant before the first sample, so the
first step has tau_da' = 0 and theta_p'' = 0.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

from ulpes_common.paramspec import ParamSpec

ADMITTANCE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("model.strap_stiffness", [200.0, 200.0],
              "K_s in (2.3)/(3.6): strap stiffness per joint (default: docs/model.md#straps)",
              "N*m/rad",
              0.0, math.inf, low_open=True, length=2),
    ParamSpec("model.strap_damping", [20.0, 20.0],
              "B_s in (2.3)/(3.6): strap damping per joint (default: docs/model.md#straps); the "
              "filter time constant is B_s/K_s", "N*m*s/rad", 0.0, math.inf, low_open=True,
              length=2),
)


class AdmittanceFilter:
    """(3.5)-(3.6) per joint with exact first-order-hold discretisation (module docstring)."""

    def __init__(self, stiffness: Sequence[float], damping: Sequence[float]):
        self.stiffness = tuple(float(v) for v in stiffness)
        self.damping = tuple(float(v) for v in damping)
        if len(self.stiffness) != len(self.damping):
            raise ValueError("stiffness and damping need one value per joint")
        self._coeff_dt = None
        self.reset()

    def reset(self) -> None:
        """Zero offset Delta_theta and forget the last input (the next update starts afresh)."""
        n = len(self.stiffness)
        self.offset = (0.0,) * n           # Delta_theta
        self._last_torque = None           # u_{k-1}
        self._last_patient_velocity = None

    def _coefficients(self, dt: float) -> list[tuple[float, float, float]]:
        if dt != self._coeff_dt:  # recompute only when the step changes
            self._coeff_dt = dt
            coeffs = []
            for k, b in zip(self.stiffness, self.damping, strict=True):
                tc = b / k
                a = math.exp(-dt / tc)
                ratio = (tc / dt) * (1.0 - a)   # in (0, 1) for any dt > 0
                coeffs.append((a, (1.0 - ratio) / k, (ratio - a) / k))
            self._coeffs = coeffs
        return self._coeffs

    def update(self, patient_position: Sequence[float], patient_velocity: Sequence[float],
               assist_torque_desired: Sequence[float], dt: float
               ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """Advance by dt (time since the previous sample; ignored on the first) and return
        (theta_r, theta_r', theta_r'') per joint."""
        u = assist_torque_desired
        if self._last_torque is None or dt <= 0.0:
            # first sample (or no time passed): state unchanged, no difference quotients
            u_prev, v_prev, inv_dt, coeffs = u, patient_velocity, 0.0, None
        else:
            u_prev, v_prev = self._last_torque, self._last_patient_velocity
            inv_dt, coeffs = 1.0 / dt, self._coefficients(dt)
        offsets, pos, vel, acc = [], [], [], []
        for j, (k, b) in enumerate(zip(self.stiffness, self.damping, strict=True)):
            x = self.offset[j]
            if coeffs is not None:
                a, b0, b1 = coeffs[j]
                x = a * x + b0 * u[j] + b1 * u_prev[j]
            x_dot = (u[j] - k * x) / b
            x_ddot = ((u[j] - u_prev[j]) * inv_dt - k * x_dot) / b
            offsets.append(x)
            pos.append(patient_position[j] + x)
            vel.append(patient_velocity[j] + x_dot)
            acc.append((patient_velocity[j] - v_prev[j]) * inv_dt + x_ddot)
        self.offset = tuple(offsets)
        self._last_torque = tuple(u)
        self._last_patient_velocity = tuple(patient_velocity)
        return tuple(pos), tuple(vel), tuple(acc)
