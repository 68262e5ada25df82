"""iPD (4.3): intelligent PD on the ultra-local model (comparison law, Case 2).

Printed: u = (F_hat - theta_r'' + K_p·e + K_d·e')/alpha, which with e = theta_e - theta_r is
unstable. Corrected (Fliess & Join, docs/errata.md#e11):
u = -(F_hat - theta_r'' + K_p·e + K_d·e')/alpha, so with an exact estimate e'' + K_d·e' + K_p·e = 0.
"""
from __future__ import annotations

import math

from ulpes_common.paramspec import ParamSpec
from ulpes_control.laws.base import (
    ControlLaw,
    LawInputs,
    LawOutput,
    Tunable,
    register_law,
)


@register_law("ipd")
class Ipd(ControlLaw):
    """iPD (4.3) with the corrected sign: tau = -(F_hat - theta_r'' + K_p·e + K_d·e')/alpha."""

    PARAMS = (
        ParamSpec("ipd.kp", 4000.0, "K_p in (4.3): proportional gain (Case 2: 4000)", "1/s^2",
                  0.0, math.inf),
        ParamSpec("ipd.kd", 50.0, "K_d in (4.3): derivative gain (Case 2: 50)", "1/s",
                  0.0, math.inf),
    )
    #: the gains a tuner may change (scripts/tune.py)
    TUNABLE = (
        Tunable("ipd.kp", 10.0, 1e5, "log"),
        Tunable("ipd.kd", 1.0, 1000.0, "log"),
    )

    def __init__(self, params, common):
        super().__init__(params, common)
        self.kp, self.kd = self.params["ipd.kp"], self.params["ipd.kd"]
        self._inv_alpha = 1.0 / common.alpha

    def update(self, inputs: LawInputs) -> LawOutput:
        """tau_c of (4.3), corrected sign, per joint for one control step."""
        torques = [
            -self._inv_alpha * (inputs.lumped_estimate[j] - inputs.reference_acceleration[j]
                                + self.kp * (inputs.exo_position[j] - inputs.reference_position[j])
                                + self.kd * (inputs.exo_velocity[j] - inputs.reference_velocity[j]))
            for j in range(self.joints)]
        return self.output(inputs, torques)
