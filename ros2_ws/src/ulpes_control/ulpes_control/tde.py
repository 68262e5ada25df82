"""Ultra-local model (3.7), time-delay estimate (3.8), saturation (2.4), auxiliary system (3.13).

Pure math, no ROS; per-joint values are tuples of floats ordered [shoulder, elbow] (plain floats
are ~10x faster than numpy on 2-element data and this runs every control step).

Ultra-local model (3.7): theta_e'' = F + alpha·tau_m, F the unknown lumped dynamics. The
time-delay estimate (3.8) is
F_hat(t) = F(t - Delta) = theta_e''(t - Delta) - alpha·tau_m(t - Delta).

Acceleration from measured velocities. The plant publishes exact joint velocities and the torque
tau_m it applied over the last step. With its semi-implicit (symplectic) Euler integration,
v_k = v_{k-1} + h·a(x_{k-1}, v_{k-1}, tau_m,k), so (v_k - v_{k-1})/h is *exactly* the
acceleration that the torque applied over [t_{k-1}, t_k] produced (the average one if the plant
substeps). Pairing that difference with that same torque makes F_hat exactly F of that interval:
no numerical differentiation error beyond the one-step delay that TDE is built on.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence

from ulpes_common.paramspec import ParamSpec

ALPHA_SPEC = ParamSpec(
    "tde.alpha", 1.0,
    "alpha in the ultra-local model (3.7): constant input gain (about 1/M_e); TDE is stable "
    "only if the eigenvalues of M_e^-1 lie in (0, 2·alpha)", "rad/(s^2*N*m)", 0.0, math.inf,
    low_open=True)
TDE_DELAY_SPEC = ParamSpec(
    "tde.delay", 0.001,
    "Delta in (3.8): delay of the time-delay estimate (normally one control period)", "s",
    0.0, 1.0, low_open=True)
TORQUE_LIMIT_SPEC = ParamSpec(
    "model.torque_limit", [20.0, 10.0],
    "mu_tau in (2.4): symmetric exoskeleton torque limit per joint", "N*m", 0.0, math.inf,
    low_open=True, length=2)
AUXILIARY_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("auxiliary.phi", [100.0, 100.0],
              "phi_i in the auxiliary system (3.13) q' = (tau_m - tau_v) - phi·q; phi > 1",
              "1/s", 1.0, math.inf, low_open=True, length=2),
    ParamSpec("auxiliary.substeps", 4,
              "substeps per control step for (3.13) while the input saturates "
              "(docs/errata.md#n2: explicit Euler at 1 kHz can go unstable there)", "", 1, 1000),
)

# A sample counts as "at t - Delta" within a quarter delay (clock jitter, float sums of 0.001).
_DELAY_TOLERANCE = 0.25
# Step lengths whose coefficients are kept (a 40 s run at 1 kHz has 15 distinct ones).
_CACHED_STEPS = 64
_isfinite = math.isfinite


def saturate(torque: float, limit: float) -> float:
    """tau_m = sat(tau_c) of (2.4): clip to [-mu_tau, mu_tau]."""
    return -limit if torque < -limit else limit if torque > limit else torque


class TimeDelayEstimator:
    """F_hat(t) = theta_e''(t - Delta) - alpha·tau_m(t - Delta) (3.8), per joint.

    theta_e''(t - Delta) is (v_{j+1} - v_j)/(t_{j+1} - t_j) with t_j the newest sample at or
    before t - Delta, and tau_m(t - Delta) is the torque applied over [t_j, t_{j+1}] (the plant's
    ``applied torque`` reported at t_{j+1}). For Delta equal to the control period this is
    (v(t) - v(t - Delta))/Delta - alpha·tau_applied(t). F_hat = 0 until there is a sample that
    old (the first step)."""

    def __init__(self, alpha: float, delay: float, joints: int = 2):
        self.alpha = float(alpha)
        self.delay = float(delay)
        self._tolerance = _DELAY_TOLERANCE * self.delay
        self.joints = joints
        self.reset()

    def reset(self) -> None:
        """Forget the history: F_hat = 0 until there is a sample Delta old again."""
        self._history: deque = deque()  # (time, velocity tuple, applied-torque tuple)
        self._estimate = (0.0,) * self.joints

    @property
    def estimate(self) -> tuple[float, ...]:
        """The last F_hat of (3.8), per joint (0 before the first estimate)."""
        return self._estimate

    def update(self, time: float, velocity: Sequence[float],
               applied_torque: Sequence[float]) -> tuple[float, ...]:
        """Add the sample at ``time`` and return F_hat(time). A repeated (or older) time returns
        the previous estimate unchanged."""
        history = self._history
        if history and time <= history[-1][0]:
            return self._estimate
        if type(velocity) is not tuple:  # keep a copy: callers may reuse their buffers
            velocity = tuple(velocity)
        if type(applied_torque) is not tuple:
            applied_torque = tuple(applied_torque)
        history.append((time, velocity, applied_torque))
        cutoff = time - self.delay + self._tolerance
        while len(history) >= 3 and history[1][0] <= cutoff:
            history.popleft()
        if len(history) < 2 or history[0][0] > cutoff:
            return self._estimate  # zeros until the history reaches back by Delta
        t0, v0, _ = history[0]
        t1, v1, tau1 = history[1]
        inv_dt = 1.0 / (t1 - t0)
        alpha = self.alpha
        if self.joints == 2:  # written out: the per-step case
            self._estimate = ((v1[0] - v0[0]) * inv_dt - alpha * tau1[0],
                              (v1[1] - v0[1]) * inv_dt - alpha * tau1[1])
        else:
            self._estimate = tuple([(b - a) * inv_dt - alpha * tau
                                    for a, b, tau in zip(v0, v1, tau1, strict=True)])
        return self._estimate


# tau_v(joint, q, velocity_change): the law's unsaturated torque for its last step's frozen inputs
# at auxiliary state q and error rate e' + velocity_change.
TorqueOfAuxiliary = Callable[[int, float, float], float]


class AuxiliarySystem:
    """Auxiliary system (3.13): q' = Delta_tau - phi·q, Delta_tau = tau_m - tau_v, per joint.

    ``advance`` integrates q over one control interval of length dt during which the plant holds
    tau_m.

    * If the law does not feed q back (``torque_of_q`` None), Delta_tau is constant over the
      interval and the exact exponential solution is used (stable for any phi·dt).
    * If it does (UPTAC: q enters z2 = g_s(e' - alpha·q) and tau_v), the loop q -> tau_v -> q is
      very stiff while the input saturates (dtau_v/dq ~ lambda2, 10^2..10^3 1/s, unbounded as
      s2 -> 0; docs/errata.md#n2). There q is integrated on ``substeps`` substeps by linearly
      implicit (Rosenbrock-)Euler, q+ = q + h·f/(1 - h·f'), re-evaluating tau_v(q) with the
      step's other inputs frozen and Delta_tau(q) = sat(tau_v(q)) - tau_v(q);
      f' = -phi - dtau_v/dq while saturated (non-positive part only): unconditionally stable for
      the decaying modes.
      The error rate seen by tau_v advances along the ULM prediction
      e'(t + s) = e'(t) + s·error_acceleration (F_hat + alpha·tau_m - theta_r''), as it does in
      continuous time; with e' frozen, q absorbs a one-sample-old velocity and the saturated
      torque flips sign every sample (chatter that stalls UPTAC at 1 kHz).
      Delta_tau(q) rather than the held tau_m: an unsaturated interval then gives Delta_tau = 0
      and q decays exactly as e^{-phi·t} (the held tau_m would spuriously pin q). When tau_v stays
      unsaturated over the interval the exact decay is used without substeps.
    """

    def __init__(self, phi: Sequence[float], torque_limit: Sequence[float], substeps: int = 4):
        self.phi = tuple(float(v) for v in phi)
        self.torque_limit = tuple(float(v) for v in torque_limit)
        self.substeps = int(substeps)
        self._decays: dict[float, tuple[float, ...]] = {}
        self.reset()

    def reset(self) -> None:
        """q = 0 for every joint."""
        self.state = (0.0,) * len(self.phi)

    def _decay(self, dt: float) -> tuple[float, ...]:
        # e^{-phi·dt} cached per dt: steps of one period Δ differ in the last bits (differences
        # of time stamps), but there are only a few such values.
        decays = self._decays.get(dt)
        if decays is None:
            if len(self._decays) >= _CACHED_STEPS:
                self._decays.clear()
            decays = self._decays[dt] = tuple(math.exp(-p * dt) for p in self.phi)
        return decays

    def advance(self, dt: float, torque_unsaturated: Sequence[float],
                torque_saturated: Sequence[float],
                torque_of_q: TorqueOfAuxiliary | None = None,
                error_acceleration: Sequence[float] | None = None) -> tuple[float, ...]:
        """Integrate over [t, t + dt] after a step that commanded tau_v (unsaturated) and applied
        tau_m (saturated); returns the new q. ``torque_of_q(joint, q, velocity_change)`` is the
        law's tau_v (None if it ignores q); ``error_acceleration`` the predicted e'' per joint."""
        if dt <= 0.0:
            return self.state
        decays = self._decay(dt)
        if torque_of_q is None:
            new = [q * decay + (m - v) * (1.0 - decay) / phi
                   for q, phi, decay, v, m in zip(self.state, self.phi, decays,
                                                  torque_unsaturated, torque_saturated,
                                                  strict=True)]
        else:
            if error_acceleration is None:
                error_acceleration = (0.0,) * len(self.phi)
            new = []
            for j, (q, phi, decay, limit, tau_v0, accel) in enumerate(zip(
                    self.state, self.phi, decays, self.torque_limit, torque_unsaturated,
                    error_acceleration, strict=True)):
                if abs(tau_v0) <= limit:
                    q_end = q * decay
                    if q == 0.0 or abs(torque_of_q(j, q_end, accel * dt)) <= limit:
                        new.append(q_end)  # unsaturated throughout: Delta_tau = 0, exact decay
                        continue
                new.append(self._advance_saturated(j, q, dt, phi, limit, torque_of_q, accel))
        self.state = tuple([q if _isfinite(q) else 0.0 for q in new])
        return self.state

    def _advance_saturated(self, j: int, q: float, dt: float, phi: float, limit: float,
                           torque_of_q: TorqueOfAuxiliary, accel: float) -> float:
        """q over dt on substeps by linearly implicit Euler (class docstring)."""
        h = dt / self.substeps
        for n in range(self.substeps):
            velocity_change = accel * (n + 1) * h  # at the substep's end (linearly implicit)
            tau_v = torque_of_q(j, q, velocity_change)
            f = saturate(tau_v, limit) - tau_v - phi * q
            slope = -phi
            if abs(tau_v) > limit:
                # saturated: f' = -dtau_v/dq - phi. Differentiate tau_v alone (smooth), not f,
                # whose kink at the limit a difference quotient could straddle.
                dq = 1e-7 * (1.0 + abs(q))
                slope -= (torque_of_q(j, q + dq, velocity_change) - tau_v) / dq
            if not slope < 0.0:  # keep only the decaying (stiff) part; also catches NaN
                slope = 0.0
            q += h * f / (1.0 - h * slope)
        return q
