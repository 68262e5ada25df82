"""The inner torque loop as a plain controller object: one ``update`` per control step, no ROS.

Like a ros2_controllers controller, the update step is separate from the ROS wiring: the node
(written elsewhere) declares ``INNER_LOOP_PARAMS`` as ROS parameters, builds an
:class:`InnerLoopController` from their values and calls ``update`` for every joint-state sample.

Sequence of one step at time t (sim time, from 0; funnels and shifting start at t = 0):

1. auxiliary system (3.13) integrated over the interval that just ended [t_prev, t], with the
   previous step's tau_m - tau_v (for laws that feed q back, on substeps with tau_v(q)
   re-evaluated along the ULM-predicted error rate; see ``tde.AuxiliarySystem``). Doing it here,
   once the interval's length is known, equals the end-of-step update of the previous step for a
   fixed rate;
2. admittance (3.5)-(3.6) -> theta_r, theta_r', theta_r'';
3. TDE (3.8) -> F_hat from the measured velocity and the torque the plant applied;
4. funnels (3.11)-(3.12) and shifting function (3.14) at t;
5. the law -> tau_c (unsaturated);
6. saturation (2.4) -> tau_m, the torque to send.

A sample with the same time as the previous one returns the previous output (duplicate message);
a time earlier than the previous one (simulation restarted) resets the controller first.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ulpes_common.paramspec import ParamSpec, validate
from ulpes_control.admittance import ADMITTANCE_PARAMS, AdmittanceFilter
from ulpes_control.funnels import FUNNEL_PARAMS, SHIFTING_PARAMS
from ulpes_control.laws import (
    LawContext,
    LawInputs,
    all_law_params,
    available_laws,
    law_class,
    load_laws,
)
from ulpes_control.tde import (
    ALPHA_SPEC,
    AUXILIARY_PARAMS,
    TDE_DELAY_SPEC,
    TORQUE_LIMIT_SPEC,
    AuxiliarySystem,
    TimeDelayEstimator,
    saturate,
)

JOINTS = 2
_isfinite = math.isfinite


def law_spec() -> ParamSpec:
    """The ``law`` parameter; its choices are the laws registered when it is called."""
    return ParamSpec("law", "uptac", "inner-loop control law (registered name): uptac (3.45), "
                     "tde_smc (4.1), blf_smc (4.2), ipd (4.3), or a user's law", "",
                     choices=available_laws())


LAW_MODULES_SPEC = ParamSpec(
    "laws.modules", [], "modules that register user laws, imported before `law` is checked: "
    "module names on the Python path (my_pkg.my_law) or paths of .py files; installed packages "
    "can instead offer laws through the entry-point group ulpes_control.laws")


def inner_loop_params() -> tuple[ParamSpec, ...]:
    """The inner-loop node's parameter table for the laws registered *now* (user laws included
    once their module is imported, see ``laws.load_laws``)."""
    return ((law_spec(), LAW_MODULES_SPEC, ALPHA_SPEC, TDE_DELAY_SPEC, TORQUE_LIMIT_SPEC)
            + ADMITTANCE_PARAMS
            + FUNNEL_PARAMS + SHIFTING_PARAMS + AUXILIARY_PARAMS + all_law_params())


#: Old names of renamed parameters -> their names now (refused with that hint).
RENAMED_PARAMS = {"alpha": "tde.alpha", "tde_delay": "tde.delay",
                  "torque_limit": "model.torque_limit",
                  "strap_stiffness": "model.strap_stiffness",
                  "strap_damping": "model.strap_damping"}

# The table with the built-in laws (uptac, tde_smc, blf_smc, ipd).
INNER_LOOP_PARAMS: tuple[ParamSpec, ...] = inner_loop_params()


@dataclass(slots=True)
class InnerLoopOutput:
    """One step's result. Field names match ulpes_msgs/InnerLoopState (plus violation_count);
    per-joint fields are tuples of floats [shoulder, elbow]. ``torque_saturated`` is the torque to
    send to the plant."""

    law: str
    reference_position: tuple
    reference_velocity: tuple
    reference_acceleration: tuple
    tracking_error: tuple
    funnel_lower: tuple
    funnel_upper: tuple
    shifting: float
    auxiliary: tuple
    lumped_estimate: tuple
    adaptive_estimate: tuple
    torque_unsaturated: tuple
    torque_saturated: tuple
    funnel_violation: tuple
    violation_count: tuple  # steps with funnel_violation since the last reset, per joint


def _finite(values: tuple) -> tuple:
    return tuple(v if math.isfinite(v) else 0.0 for v in values)


class InnerLoopController:
    """Admittance + TDE + control law + saturation + auxiliary system (see the module docstring).

    ``params``: any subset of INNER_LOOP_PARAMS (others take defaults); bad values raise
    ParameterError naming the parameter."""

    def __init__(self, params: Mapping[str, Any] | None = None):
        load_laws((params or {}).get(LAW_MODULES_SPEC.name, ()))
        values = validate(inner_loop_params(), params, RENAMED_PARAMS)
        self.params = values
        self.law_name = values["law"]
        self.context = LawContext.from_params(values)
        cls = law_class(self.law_name)
        self.law = cls({k: values[k] for k in (s.name for s in cls.PARAMS)}, self.context)
        self.admittance = AdmittanceFilter(values["model.strap_stiffness"],
                                           values["model.strap_damping"])
        self.tde = TimeDelayEstimator(values["tde.alpha"], values["tde.delay"], JOINTS)
        self.auxiliary = AuxiliarySystem(values["auxiliary.phi"], values["model.torque_limit"],
                                         values["auxiliary.substeps"])
        self._torque_limit = tuple(values["model.torque_limit"])
        # tau_v(q) for the auxiliary substeps, or None: the law ignores q (bound once, not per step)
        self._torque_of_auxiliary = (self.law.torque_given_auxiliary if self.law.USES_AUXILIARY
                                     else None)
        self.reset()

    def reset(self) -> None:
        """Back to the initial state: filter at rest, no TDE history, q = 0, zeta_hat = 0."""
        self.admittance.reset()
        self.tde.reset()
        self.auxiliary.reset()
        self.law.reset()
        self._last_time = None
        self._last = None
        self._last_measured = ((0.0, 0.0),) * 6
        self.violation_count = (0,) * JOINTS
        self.repaired_samples = 0  # input values that were NaN/inf (replaced, see _repair)

    def _repair(self, measured: tuple) -> tuple:
        """Replace non-finite input values by the previous sample's (0 before the first), so a
        bad message cannot poison the filter, TDE or law states with NaN."""
        repaired = []
        for new, old in zip(measured, self._last_measured, strict=True):
            pair = []
            for v, v_old in zip(new, old, strict=True):
                if not math.isfinite(v):
                    v = v_old
                    self.repaired_samples += 1
                pair.append(v)
            repaired.append(tuple(pair))
        return tuple(repaired)

    def update(self, time: float, exo_position: Sequence[float], exo_velocity: Sequence[float],
               exo_applied_torque: Sequence[float], patient_position: Sequence[float],
               patient_velocity: Sequence[float],
               assist_torque_desired: Sequence[float]) -> InnerLoopOutput:
        """One control step at sim time ``time`` (s). ``exo_applied_torque`` is tau_m as the plant
        applied it over the last step (for the TDE); ``assist_torque_desired`` is tau_da (3.4)."""
        time = float(time)
        last_time = self._last_time
        if last_time is not None:
            if time == last_time:
                return self._last
            if time < last_time:
                self.reset()
                last_time = None
        # Plain floats from lists, tuples, numpy or array.array (numpy scalars are slow).
        qe0, qe1 = float(exo_position[0]), float(exo_position[1])
        we0, we1 = float(exo_velocity[0]), float(exo_velocity[1])
        qp0, qp1 = float(patient_position[0]), float(patient_position[1])
        wp0, wp1 = float(patient_velocity[0]), float(patient_velocity[1])
        ta0, ta1 = float(exo_applied_torque[0]), float(exo_applied_torque[1])
        td0, td1 = float(assist_torque_desired[0]), float(assist_torque_desired[1])
        measured = ((qe0, qe1), (we0, we1), (qp0, qp1), (wp0, wp1), (ta0, ta1), (td0, td1))
        # One sum: NaN or inf anywhere makes it non-finite (an overflow of finite values only
        # costs a repair that changes nothing).
        if not _isfinite(qe0 + qe1 + we0 + we1 + qp0 + qp1 + wp0 + wp1 + ta0 + ta1 + td0 + td1):
            measured = self._repair(measured)
        self._last_measured = measured
        theta_e, omega_e, theta_p, omega_p, tau_applied, tau_da = measured

        law = self.law
        if last_time is None:
            dt = 0.0
        else:
            dt = time - last_time
            last = self._last
            self.auxiliary.advance(dt, last.torque_unsaturated, last.torque_saturated,
                                   self._torque_of_auxiliary, self._predicted_error_acceleration)
        ref_pos, ref_vel, ref_acc = self.admittance.update(theta_p, omega_p, tau_da, dt)
        lumped = self.tde.update(time, omega_e, tau_applied)
        ctx = self.context
        lower, lower_rate = ctx.funnel_lower.value_and_rate(time)
        upper, upper_rate = ctx.funnel_upper.value_and_rate(time)
        g, g_rate = ctx.shifting.value_and_rate(time)
        q = self.auxiliary.state
        law_out = law.update(LawInputs(
            time, dt, theta_e, omega_e, ref_pos, ref_vel, ref_acc, lumped, q,
            lower, upper, lower_rate, upper_rate, g, g_rate))
        tau_c = law_out.torque
        tau_m = (saturate(tau_c[0], self._torque_limit[0]),
                 saturate(tau_c[1], self._torque_limit[1]))
        violation = law_out.funnel_violation
        count = self.violation_count
        self.violation_count = count = (count[0] + bool(violation[0]),
                                        count[1] + bool(violation[1]))
        error = (theta_e[0] - ref_pos[0], theta_e[1] - ref_pos[1])
        zeta = law_out.adaptive_estimate
        if not _isfinite(ref_pos[0] + ref_pos[1] + ref_vel[0] + ref_vel[1] + ref_acc[0]
                         + ref_acc[1] + error[0] + error[1] + lumped[0] + lumped[1] + zeta[0]
                         + zeta[1]):
            # only on float overflow of absurd inputs; the torques are finite (law output)
            ref_pos, ref_vel, ref_acc = _finite(ref_pos), _finite(ref_vel), _finite(ref_acc)
            error, lumped, zeta = _finite(error), _finite(lumped), _finite(zeta)
        out = InnerLoopOutput(self.law_name, ref_pos, ref_vel, ref_acc, error, lower, upper, g,
                              q, lumped, zeta, tau_c, tau_m, tuple(violation), count)
        # ULM prediction of e'' over the next interval, for the auxiliary substeps
        alpha = ctx.alpha
        self._predicted_error_acceleration = (lumped[0] + alpha * tau_m[0] - ref_acc[0],
                                              lumped[1] + alpha * tau_m[1] - ref_acc[1])
        self._last_time = time
        self._last = out
        return out
