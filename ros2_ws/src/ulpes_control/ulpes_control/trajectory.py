"""Desired rehabilitation trajectory P_d (Eq. 3.1, the Case-3 curve) and θ_d, θ̇_d, θ̈_d (no rclpy).

A path is a closed curve parametrised by the *phase* φ, measured in revolutions: one revolution
(φ from 0 to 1) is one rehabilitation cycle (Sect. 3.1). Paths return P(φ), dP/dφ and d²P/dφ²
analytically; the time derivatives follow from the phase schedule by the chain rule

    Ṗ = P'·φ̇,    P̈ = P''·φ̇² + P'·φ̈,

and θ_d, θ̇_d, θ̈_d from the kinematics (θ_d = IK(P_d), θ̇_d = J⁻¹Ṗ_d, θ̈_d = J⁻¹(P̈_d − J̇θ̇_d)).
No finite differences anywhere.

Time inside a cycle (a deliberate reading of (3.1)): the paper writes cos(2πt/k_d) with the global
time t. With a k_d that changes from cycle to cycle that would make P_d jump at every cycle
change (2πt/k_d is a different angle for a different k_d at the same t). Here t in (3.1) is the
time τ since the start of the current cycle, so each cycle starts at φ = 0 (the same point of the
path): P_d is continuous at a cycle change, Ṗ_d and P̈_d jump with 1/k_d (the paper's transient
at t = 29.25 s, Sect. 4.3).

Smooth hand-over (optional, the paper's future work, Sect. 4.3): the phase runs continuously and
its rate φ̇ = 1/k_d(t) is blended from the old to the new value over ``blend_time`` after the
cycle change, with a C¹ (cubic smoothstep) or C² (quintic smoothstep) blend. We blend the rate
1/k_d rather than k_d itself: both give a smooth monotone k_d(t) = 1/φ̇(t), but blending the rate
makes φ(t) an exact closed-form integral (no accumulated integration error). The k_d-rate terms
appear as φ̈ = d(1/k_d)/dt = −k̇_d/k_d² in P̈_d.

Registry: ``PATHS`` maps a name to a factory ``(centre, size) -> path``; :func:`register_path`
adds a user path (any object with ``evaluate(phase)`` as below, periodic with period 1).

Scalar ``math`` is used on purpose: this runs every 1 ms step and 2-element numpy arrays are
~10× slower than plain floats.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ulpes_common import kinematics as kin

TWO_PI = 2.0 * math.pi

# (x, y, dx/dφ, dy/dφ, d²x/dφ², d²y/dφ²), m per revolution^n
PathPoint = tuple[float, float, float, float, float, float]


class CirclePath:
    """Circle (3.1): P_d = centre + r_d (cos 2πφ, sin 2πφ), φ = τ/k_d (paper: centre (0.35, 0) m,
    r_d = 0.15 m). Starts at centre + (r_d, 0) and runs counter-clockwise."""

    name = "circle"

    def __init__(self, centre=(0.35, 0.0), radius: float = 0.15):
        self.cx, self.cy = float(centre[0]), float(centre[1])
        self.r = float(radius)

    def evaluate(self, phase: float) -> PathPoint:
        """(x, y) of (3.1) at phase φ and its first two φ-derivatives (m per revolution^n)."""
        a = TWO_PI * phase
        c, s = math.cos(a), math.sin(a)
        r, w = self.r, TWO_PI
        return (self.cx + r * c, self.cy + r * s,
                -r * w * s, r * w * c,
                -r * w * w * c, -r * w * w * s)


class Case3CurvePath:
    """Case-3 curve (Sect. 4.3): b = A sin(4πφ), P_x = c_x + b sin(2πφ), P_y = c_y + b cos(2πφ).

    The paper prints A = 0.15 m and centre (0.35, 0) m; here A is the path size parameter (the
    same ``radius`` as the circle) and the centre is the same parameter as the circle's. Starts
    at the centre (b = 0) — a two-lobed curve through the centre."""

    name = "case3_curve"

    def __init__(self, centre=(0.35, 0.0), radius: float = 0.15):
        self.cx, self.cy = float(centre[0]), float(centre[1])
        self.a = float(radius)

    def evaluate(self, phase: float) -> PathPoint:
        """(x, y) of the Sect. 4.3 curve at phase φ and its first two φ-derivatives."""
        u = TWO_PI * phase
        s1, c1 = math.sin(u), math.cos(u)
        s2, c2 = math.sin(2.0 * u), math.cos(2.0 * u)
        w = TWO_PI
        # b(φ) and its φ-derivatives
        b = self.a * s2
        db = 2.0 * w * self.a * c2
        ddb = -4.0 * w * w * self.a * s2
        x = self.cx + b * s1
        y = self.cy + b * c1
        dx = db * s1 + b * w * c1
        dy = db * c1 - b * w * s1
        ddx = ddb * s1 + 2.0 * db * w * c1 - b * w * w * s1
        ddy = ddb * c1 - 2.0 * db * w * s1 - b * w * w * c1
        return (x, y, dx, dy, ddx, ddy)


PATHS: dict[str, Callable[..., object]] = {
    CirclePath.name: CirclePath,
    Case3CurvePath.name: Case3CurvePath,
}


def register_path(name: str, factory: Callable[..., object]) -> None:
    """Add a path: ``factory(centre, radius)`` must return an object whose ``evaluate(phase)``
    gives (x, y, x', y', x'', y'') with respect to the phase in revolutions, period 1."""
    if not name or not isinstance(name, str):
        raise ValueError(f"path name must be a non-empty string, got {name!r}")
    PATHS[name] = factory


def make_path(name: str, centre=(0.35, 0.0), radius: float = 0.15):
    """Build a registered path by name; ValueError naming the known names if unknown."""
    try:
        factory = PATHS[name]
    except KeyError:
        raise ValueError(f"unknown trajectory {name!r}: known {', '.join(sorted(PATHS))}") from None
    return factory(centre, radius)


# --- phase schedule -------------------------------------------------------------------------

# Blend s(u) on [0, 1] with s(0) = 0, s(1) = 1, its derivative s'(u), and its integral S(u) = ∫₀ᵘ s.
# cubic 3u² − 2u³: s' = 0 at both ends, so φ̈ is continuous (C¹ rate); quintic 6u⁵ − 15u⁴ + 10u³:
# also s'' = 0 at the ends, so the jerk of φ is continuous (C² rate).
BLENDS = ("cubic", "quintic")


def _blend(kind: str, u: float) -> tuple[float, float, float]:
    if kind == "cubic":
        return (u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u), u * u * u * (1.0 - 0.5 * u))
    u2 = u * u
    return (u2 * u * (10.0 + u * (-15.0 + 6.0 * u)),
            30.0 * u2 * (1.0 - u) * (1.0 - u),
            u2 * u2 * (2.5 + u * (-3.0 + u)))


class PhaseSchedule:
    """Phase φ(t) (revolutions) of one cycle and its derivatives φ̇ = 1/k_d(t), φ̈.

    φ(t₀) = ``start_phase``; the rate goes from ``start_rate`` at t₀ to ``target_rate`` over
    ``blend_time`` along the chosen blend and stays there. ``blend_time = 0`` is the paper's
    behaviour: the rate jumps to ``target_rate`` at t₀ (then φ = φ₀ + (t − t₀)/k_d)."""

    __slots__ = ("t0", "phi0", "r0", "r1", "th", "blend")

    def __init__(self, start_time: float, start_phase: float, start_rate: float,
                 target_rate: float, blend_time: float = 0.0, blend: str = "quintic"):
        if blend not in BLENDS:
            raise ValueError(f"unknown blend {blend!r}: one of {', '.join(BLENDS)}")
        if not (target_rate > 0.0 and start_rate > 0.0 and blend_time >= 0.0):
            raise ValueError(f"phase rates must be > 0 and blend_time >= 0, got start_rate="
                             f"{start_rate!r}, target_rate={target_rate!r}, "
                             f"blend_time={blend_time!r}")
        self.t0, self.phi0 = float(start_time), float(start_phase)
        self.r0, self.r1 = float(start_rate), float(target_rate)
        self.th, self.blend = float(blend_time), blend

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """(φ, φ̇, φ̈) at time t ≥ t₀ (times before t₀ are treated as t₀)."""
        dt = t - self.t0
        if dt < 0.0:
            dt = 0.0
        th = self.th
        if th <= 0.0 or dt >= th:
            # After the blend (or no blend): constant rate; the blend added Δr·T_h·S(1) = Δr·T_h/2.
            extra = 0.5 * (self.r0 + self.r1) * th if th > 0.0 else 0.0
            return (self.phi0 + extra + self.r1 * (dt - th if th > 0.0 else dt), self.r1, 0.0)
        u = dt / th
        s, ds, big_s = _blend(self.blend, u)
        dr = self.r1 - self.r0
        return (self.phi0 + self.r0 * dt + dr * th * big_s, self.r0 + dr * s, dr * ds / th)


# --- desired joint state --------------------------------------------------------------------

@dataclass(slots=True)
class DesiredState:
    """P_d, Ṗ_d, P̈_d (m, m/s, m/s²) and θ_d, θ̇_d, θ̈_d (rad, rad/s, rad/s²), [shoulder, elbow]."""

    endpoint: tuple[float, float]
    endpoint_velocity: tuple[float, float]
    endpoint_acceleration: tuple[float, float]
    position: tuple[float, float]
    velocity: tuple[float, float]
    acceleration: tuple[float, float]


def path_polyline(path, samples: int = 240) -> list[tuple[float, float]]:
    """``samples`` + 1 points of P(φ), φ = 0 … 1 (closed: the last equals the first), m: the
    path as a line for display (the outer loop's path marker)."""
    if samples < 2:
        raise ValueError(f"samples must be >= 2, got {samples}")
    return [path.evaluate(i / samples)[:2] for i in range(samples + 1)]


class TrajectoryGenerator:
    """Maps a phase (and its rate and acceleration) to the desired endpoint and joint state.

    ``path`` is a path object (see :data:`PATHS`), ``l1``, ``l2`` the patient's link lengths,
    ``elbow_sign`` the IK branch kept for the whole run (docs/errata.md#e17: one branch)."""

    def __init__(self, path, l1: float = kin.DEFAULT_L1, l2: float = kin.DEFAULT_L2,
                 elbow_sign: int = 1):
        self.path, self.l1, self.l2, self.elbow_sign = path, float(l1), float(l2), int(elbow_sign)

    def sample(self, phase: float, phase_rate: float, phase_accel: float = 0.0) -> DesiredState:
        """Desired state at phase φ with φ̇ = ``phase_rate`` (1/s) and φ̈ = ``phase_accel``."""
        x, y, dx, dy, ddx, ddy = self.path.evaluate(phase)
        r, ra = phase_rate, phase_accel
        vx, vy = dx * r, dy * r
        ax, ay = ddx * r * r + dx * ra, ddy * r * r + dy * ra
        l1, l2 = self.l1, self.l2
        t1, t2 = kin.ik_angles(x, y, l1, l2, self.elbow_sign)
        w1, w2, a1, a2 = kin.joint_rates_tuple(t1, t2, vx, vy, ax, ay, l1, l2)
        return DesiredState((x, y), (vx, vy), (ax, ay), (t1, t2), (w1, w2), (a1, a2))

    def sample_cycle_time(self, cycle_time: float, cycle_duration: float) -> DesiredState:
        """Paper behaviour (3.1): φ = τ/k_d at time τ into a cycle of duration k_d."""
        return self.sample(cycle_time / cycle_duration, 1.0 / cycle_duration, 0.0)

    def check_reachable(self, samples: int = 720, min_abs_sin_elbow: float = 1e-3) -> None:
        """Raise ValueError (naming the phase and point) if the path leaves the workspace or comes
        within |sin θ2| < ``min_abs_sin_elbow`` of a singular (stretched/folded) arm, where θ̇_d
        would blow up."""
        for i in range(samples):
            phase = i / samples
            x, y = self.path.evaluate(phase)[:2]
            t2 = kin.ik_angles(x, y, self.l1, self.l2, self.elbow_sign)[1]
            if abs(math.sin(t2)) < min_abs_sin_elbow:
                raise ValueError(f"path point ({x:g}, {y:g}) m at phase {phase:g} is at a "
                                 f"singular arm configuration (θ2 = {t2:g} rad)")


def desired_state(name: str, cycle_time: float, cycle_duration: float, centre=(0.35, 0.0),
                  radius: float = 0.15, l1: float = kin.DEFAULT_L1, l2: float = kin.DEFAULT_L2,
                  elbow_sign: int = 1) -> dict:
    """Convenience (slow, for scripts): θ_d etc. as numpy arrays at τ into a cycle of k_d (3.1)."""
    gen = TrajectoryGenerator(make_path(name, centre, radius), l1, l2, elbow_sign)
    s = gen.sample_cycle_time(cycle_time, cycle_duration)
    return {k: np.array(getattr(s, k)) for k in DesiredState.__slots__}
