"""Performance funnels (3.11)-(3.12), their bounds (Assumption 3.3), shifting function (3.14).

Pure math, no ROS. Per-joint quantities are ordered [shoulder, elbow]. The scalar functions use
``math`` (plain floats are ~10x faster than numpy on 2-element data, and these run 1000x per
simulated second); the classes add per-joint convenience methods returning numpy arrays.

Paper corrections (see ``doc/inner_loop.md`` and docs/errata.md):

* (3.11)/(3.12) as printed, ``(mu0 - t/T_d)·e^{1-T_d/(T_d-t)} + mu_inf``, goes negative after
  ~1 ms for mu0 ~ 2e-3. We use ``mu0·(1 - t/T_d)·e^{1-T_d/(T_d-t)} + mu_inf`` on [0, T_d) and
  ``mu_inf`` after, so ``mu0`` is the *initial excess*: mu(0) = mu0 + mu_inf, mu(T_d) = mu_inf, and
  the function is C-infinity at T_d (every derivative of the exponential vanishes there).
* (3.14) as printed jumps from 1 + c to 1 at T_s. We use the continuous ``min(1, t/T_s + c)``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ulpes_common.paramspec import ParamSpec, require

# exp(1 - 1/w) underflows to exactly 0.0 for 1/w > ~746; below this w the funnel equals mu_inf and
# its rate 0 in double precision. Returning them directly avoids 0·inf = NaN when w -> 0.
_W_NEGLIGIBLE = 1.0 / 745.0

FUNNEL_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("funnel.lower_initial_excess", [2e-3, 3e-3],
              "mu_0l in (3.11), corrected (docs/errata.md#e1): initial excess of the lower funnel "
              "over its final width, so mu_el(0) = mu_0l + mu_inf_l. The paper requires "
              "mu_0l > mu_inf_l",
              "rad", 0.0, math.inf, low_open=True, length=2),
    ParamSpec("funnel.lower_final", [7.5e-4, 5e-4],
              "mu_inf_l in (3.11): lower funnel width from T_d on (the error must stay > -mu_el)",
              "rad", 0.0, math.inf, low_open=True, length=2),
    ParamSpec("funnel.upper_initial_excess", [3e-3, 2e-3],
              "mu_0u in (3.12), corrected (docs/errata.md#e1): initial excess of the upper funnel, "
              "mu_eu(0) = mu_0u + mu_inf_u. The paper requires mu_0u > mu_inf_u",
              "rad", 0.0, math.inf, low_open=True, length=2),
    ParamSpec("funnel.upper_final", [5e-4, 5e-4],
              "mu_inf_u in (3.12): upper funnel width from T_d on (the error must stay < mu_eu)",
              "rad", 0.0, math.inf, low_open=True, length=2),
    ParamSpec("funnel.predefined_time", 0.5,
              "T_d in (3.11)-(3.12): time at which both funnels reach their final widths",
              "s", 0.0, math.inf, low_open=True),
    ParamSpec("funnel.barrier_clip", 0.995,
              "largest barrier argument x = (|z1|/mu)^k used inside tan/sec^2 "
              "(docs/errata.md#e10); reaching it counts as a funnel violation",
              "", 0.0, 1.0, low_open=True, high_open=True),
)

SHIFTING_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("shifting.time", 0.5,
              "T_s in (3.14): the shifting function reaches 1 at (1 - c)·T_s; 0 < T_s <= T_d",
              "s", 0.0, math.inf, low_open=True),
    ParamSpec("shifting.offset", 0.01,
              "c in (3.14): initial value g_s(0) = c (small and positive)",
              "", 0.0, 1.0, low_open=True, high_open=True),
)


def check_funnel_params(values: Mapping[str, Any]) -> None:
    """Cross-parameter checks of the paper: mu_0 > mu_inf > 0 per joint, 0 < T_s <= T_d.

    The paper states mu_0 > mu_inf for its printed form. With the corrected form mu_0 is an excess
    (any mu_0 > 0 gives a shrinking funnel), but every funnel in the paper satisfies the stated
    inequality, so we keep it as the paper states it."""
    for side in ("lower", "upper"):
        excess = values[f"funnel.{side}_initial_excess"]
        final = values[f"funnel.{side}_final"]
        for joint, (m0, minf) in enumerate(zip(excess, final, strict=True)):
            require(m0 > minf, f"funnel.{side}_initial_excess", list(excess),
                    f"each value > funnel.{side}_final (joint {joint}: {m0:g} <= {minf:g}); "
                    "the paper requires mu_0 > mu_inf > 0")
    require(values["shifting.time"] <= values["funnel.predefined_time"], "shifting.time",
            values["shifting.time"],
            f"0 < T_s <= funnel.predefined_time = {values['funnel.predefined_time']:g} s")


def funnel_value(t: float, initial_excess: float, final_width: float,
                 predefined_time: float) -> float:
    """mu(t) of (3.11)/(3.12), corrected: mu0·(1 - t/T_d)·e^{1 - T_d/(T_d - t)} + mu_inf.

    The printed bracket (mu0 - t/T_d) is docs/errata.md#e1.

    Held at mu0 + mu_inf for t < 0; exactly mu_inf for t >= T_d (no 0/0 at T_d)."""
    if t >= predefined_time:
        return final_width
    w = 1.0 - t / predefined_time if t > 0.0 else 1.0  # w = (T_d - t)/T_d in (0, 1]
    if w <= _W_NEGLIGIBLE:
        return final_width
    return initial_excess * w * math.exp(1.0 - 1.0 / w) + final_width


def funnel_rate(t: float, initial_excess: float, predefined_time: float) -> float:
    """d(mu)/dt = -(mu0/T_d)·(1 + T_d/(T_d - t))·e^{1 - T_d/(T_d - t)} on [0, T_d), 0 after.

    (0 for t < 0, where the funnel is held.) Continuous at T_d: the exponential wins."""
    if t >= predefined_time or t < 0.0:
        return 0.0
    w = 1.0 - t / predefined_time
    if w <= _W_NEGLIGIBLE:
        return 0.0
    return -(initial_excess / predefined_time) * (1.0 + 1.0 / w) * math.exp(1.0 - 1.0 / w)


def funnel_rate_bound(initial_excess: float, predefined_time: float) -> float:
    """mu_M of Assumption 3.3: sup_t |d(mu)/dt| = 2·mu0/T_d, attained at t = 0.

    With w = 1 - t/T_d, |d(mu)/dt| = (mu0/T_d)·h(w), h(w) = (1 + 1/w)·e^{1 - 1/w};
    h'(w) = e^{1 - 1/w}/w^3 > 0, so h is increasing on (0, 1] and its maximum is h(1) = 2."""
    return 2.0 * initial_excess / predefined_time


@dataclass(frozen=True)
class PerformanceFunnel:
    """One side of the prescribed constraint (3.10) for every joint: mu_el (3.11) or mu_eu (3.12).

    ``initial_excess`` mu_0 and ``final_width`` mu_inf are per joint (rad); ``predefined_time``
    T_d (s) is shared."""

    initial_excess: tuple[float, ...]
    final_width: tuple[float, ...]
    predefined_time: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "initial_excess", tuple(float(v) for v in self.initial_excess))
        object.__setattr__(self, "final_width", tuple(float(v) for v in self.final_width))
        if len(self.initial_excess) != len(self.final_width):
            raise ValueError("initial_excess and final_width need one value per joint")
        object.__setattr__(self, "_zero_rate", (0.0,) * len(self.final_width))

    def value_and_rate(self, t: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(mu(t), d(mu)/dt) per joint as tuples of floats (the per-step path)."""
        td = self.predefined_time
        if t >= td:
            return self.final_width, self._zero_rate
        w = 1.0 - t / td if t > 0.0 else 1.0
        if w <= _W_NEGLIGIBLE:
            return self.final_width, self._zero_rate
        decay = math.exp(1.0 - 1.0 / w)
        shape = w * decay                                       # mu = mu0·shape + mu_inf
        slope = 0.0 if t < 0.0 else -(1.0 + 1.0 / w) * decay / td
        return (tuple([m0 * shape + mi
                       for m0, mi in zip(self.initial_excess, self.final_width, strict=True)]),
                tuple([m0 * slope for m0 in self.initial_excess]))

    def value(self, t: float) -> np.ndarray:
        """mu(t) per joint, rad."""
        return np.array(self.value_and_rate(t)[0])

    def rate(self, t: float) -> np.ndarray:
        """d(mu)/dt per joint, rad/s (analytic)."""
        return np.array(self.value_and_rate(t)[1])

    @property
    def rate_bound(self) -> np.ndarray:
        """mu_M (Assumption 3.3) per joint: max |d(mu)/dt| = 2·mu0/T_d (see funnel_rate_bound)."""
        return np.array([funnel_rate_bound(m0, self.predefined_time)
                         for m0 in self.initial_excess])

    @property
    def lower_bound(self) -> np.ndarray:
        """mu_m (Assumption 3.3) per joint: inf_t mu(t) = mu_inf (the funnel decreases to it)."""
        return np.array(self.final_width)


def funnels_from_params(values: Mapping[str, Any]) -> tuple[PerformanceFunnel, PerformanceFunnel]:
    """(lower mu_el, upper mu_eu) from validated ``funnel.*`` parameters."""
    td = values["funnel.predefined_time"]
    return tuple(PerformanceFunnel(values[f"funnel.{side}_initial_excess"],
                                   values[f"funnel.{side}_final"], td)
                 for side in ("lower", "upper"))


def shifting_value(t: float, shifting_time: float, offset: float) -> float:
    """g_s(t) = min(1, t/T_s + c) (continuous form of (3.14), docs/errata.md#e3); c for t < 0."""
    return min(1.0, max(t, 0.0) / shifting_time + offset)


def shifting_rate(t: float, shifting_time: float, offset: float) -> float:
    """d(g_s)/dt: 1/T_s while the ramp is below 1 (0 <= t < (1 - c)·T_s), else 0.

    At the kink t = (1 - c)·T_s the right derivative (0) is returned."""
    if t < 0.0 or t / shifting_time + offset >= 1.0:
        return 0.0
    return 1.0 / shifting_time


@dataclass(frozen=True)
class ShiftingFunction:
    """g_s of (3.14) (continuous form) with its time derivative; shared by all joints."""

    shifting_time: float
    offset: float

    def value_and_rate(self, t: float) -> tuple[float, float]:
        """(g_s(t), dg_s/dt) of (3.14), continuous form; see :func:`shifting_value`."""
        # max(t, 0.0) without the call (NaN stays NaN, as with max)
        ramp = (t if not t < 0.0 else 0.0) / self.shifting_time + self.offset
        if ramp >= 1.0:
            return 1.0, 0.0
        return ramp, (1.0 / self.shifting_time if t >= 0.0 else 0.0)

    def value(self, t: float) -> float:
        """g_s(t) of (3.14), continuous form."""
        return self.value_and_rate(t)[0]

    def rate(self, t: float) -> float:
        """dg_s/dt at t (the right derivative at the kink)."""
        return self.value_and_rate(t)[1]


def shifting_from_params(values: Mapping[str, Any]) -> ShiftingFunction:
    """g_s of (3.14) from validated ``shifting.*`` parameters."""
    return ShiftingFunction(values["shifting.time"], values["shifting.offset"])


def barrier_argument(error: float, lower: float, upper: float, exponent: float,
                     clip: float) -> tuple[float, bool]:
    """Barrier argument x = (|z|/mu)^k of the tan-type BLF (3.17), clipped to ``clip`` < 1.

    mu is the lower funnel for z <= 0 (a = 1 in (3.17)) and the upper one for z > 0. Returns
    (x, clipped); clipping keeps tan/sec^2 finite when |z| reaches the funnel
    (docs/errata.md#e10)."""
    ratio = abs(error) / (lower if error <= 0.0 else upper)
    if ratio >= clip ** (1.0 / exponent):  # compare before the power: no overflow for huge z
        return clip, True
    return ratio ** exponent, False


def sec_squared(x: float) -> float:
    """sec^2(pi·x/2), the barrier factor Psi/Xi of (3.19) for a barrier argument x in [0, 1)."""
    c = math.cos(0.5 * math.pi * x)
    return 1.0 / (c * c)

