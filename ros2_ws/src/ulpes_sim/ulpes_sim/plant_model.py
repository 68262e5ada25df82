"""The ULPES plant: exoskeleton and patient arms in one pybullet world, coupled by straps (no ROS).

Eqs. (2.1)–(2.4) of the paper, integrated by pybullet (Featherstone, semi-implicit Euler):

    M_p(θ_p)θ̈_p + C_p θ̇_p + G_p = τ_s + τ_p (+ tremor)                                (2.1)
    (M_e(θ_e) + J_r)θ̈_e + C_e θ̇_e + G_e + τ_s = τ_m                                   (2.2)
    τ_s = K_s(θ_e − θ_p) + B_s(θ̇_e − θ̇_p)                                            (2.3)
    τ_m = clip(τ_c, −μ_τ, μ_τ) per joint                                              (2.4)

with the muscle model (3.3) τ_p = k_m(K_p(θ_d − θ_p) + B_p(θ̇_d − θ̇_p)) from ``patient``.

Choices where the paper is silent (doc/plant.md has the full list):

* **Reflected actuator inertia J_r** (docs/model.md#actuator-inertia): pybullet has no joint
  armature. Each substep the plant computes θ̈_e = (M(θ_e) + J_r)⁻¹(τ − h) with the exo's M and
  bias h = Cθ̇ + G in closed form (``arm_model``, the same rigid-body model pybullet builds from
  the URDF: they agree to 1e-13, see the tests), and applies τ − J_r θ̈_e. pybullet then
  computes exactly that θ̈_e, because M θ̈_e + h = τ − J_r θ̈_e. No approximation; plain floats
  cost ~0.4 µs per substep where pybullet's ``calculateMassMatrix`` +
  ``calculateInverseDynamics`` cost ~4 µs (doc/plant.md, Numbers).
* **Substeps**: the strap and muscle torques are explicit (computed from the state at the start
  of each substep), so the stiff strap (B_s = 20, K_s = 200 on a forearm of ~0.03 kg·m²) limits
  the physics step. At Δ = 1 ms the semi-implicit Euler map is unstable at k_m = 1 (spectral
  radius 1.08 at the path start, 3.2 with the arm stretched); 3 substeps are the minimum for
  every pose and 4 (the default) keep dt·λmax(M_p⁻¹B) ≲ 1 so τ_s does not ring. The plant
  checks this at construction (:func:`explicit_stability_radius`) and rejects a too-large
  substep with a ParameterError on ``physics.substeps``.
* Straps, muscle torque and tremor are re-evaluated every substep; the motor command and the
  desired trajectory θ_d, θ̇_d are held over the whole Δ (zero-order hold, as a real controller
  sample). A :class:`StepRecord` reports the values at the state *before* integration (the first
  substep's).
* Case 3 (Table 4) masses m·(1 + spread·(U(0, 1) − 0.5)) with the COM inertia scaled by the same
  factor; measurement noise U(−a, a) on the published angles; tremor. All seeded
  (``numpy.random.SeedSequence(seed)``, one independent stream each for masses, initial pose and
  noise, so switching one on does not change the others).

Returned arrays are tuples of two floats [shoulder, elbow] (cheaper than numpy at this size).
"""
from __future__ import annotations

import math
import random
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ulpes_common.kinematics import fk_xy, ik_angles
from ulpes_common.paramspec import ParameterError, ParamSpec, require, validate

from . import arm_model
from .arm_model import ArmParams
from .patient import CASE1_CAPABILITY_TIMES, CASE1_CAPABILITY_VALUES, CapabilitySchedule, Tremor
from .urdf import arms_urdf, temporary_urdf

#: pybullet, imported when the first :class:`Plant` is made (:func:`_load_pybullet`): checking
#: the plant's parameters (run_sim does it before it starts anything) needs none of it.
p = None


def _load_pybullet() -> None:
    global p
    if p is None:
        import pybullet

        p = pybullet


_PI = math.pi
# NamedTuple(...) runs a Python-level __new__; tuple.__new__(cls, values) builds the same object.
_new_tuple = tuple.__new__
_EXO_INERTIA = arm_model.table_inertias("exo")
_PATIENT_INERTIA = arm_model.table_inertias("patient")

#: The plant's parameters (the plant node declares them as ROS parameters). Arrays are
#: [shoulder, elbow] unless said otherwise.
PLANT_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("physics.dt", 0.001, "plant step Δ: one apply_and_step (paper: 1 kHz)", "s",
              low=0.0, high=0.01, low_open=True),
    ParamSpec("physics.substeps", 4, "pybullet steps per Δ; straps and muscle are re-evaluated "
              "each substep (explicit strap damping needs ≥ 3 at Δ = 1 ms)", low=1, high=100),
    ParamSpec("physics.max_joint_speed", 100.0, "divergence guard: a step whose summed absolute "
              "joint speed (four joints) reaches this raises PlantDiverged and restores the state "
              "(pybullet's own velocity clamp is set 10× higher so it never acts first)", "rad/s",
              low=0.0, high=1e4, low_open=True),
    ParamSpec("physics.gravity_in_plane", False, "gravity along −y of the arm plane (default: "
              "horizontal plane, gravity along the joint axes, G = 0)"),
    ParamSpec("physics.gravity", 9.81, "magnitude of gravity", "m/s^2", low=0.0, high=100.0),
    ParamSpec("exo.mass", arm_model.table_masses("exo"), "exoskeleton link masses (Table 1)",
              "kg", low=0.0, low_open=True, length=2),
    ParamSpec("exo.length", arm_model.DEFAULT_LENGTHS_M, "exoskeleton link lengths", "m",
              low=0.0, high=5.0, low_open=True, length=2),
    ParamSpec("exo.com_ratio", (0.5, 0.5), "COM distance from the proximal joint / link length",
              "", low=0.0, high=1.0, length=2),
    ParamSpec("exo.inertia", _EXO_INERTIA, "exoskeleton link inertia about z through the COM "
              "(largest moment of Table 2)", "kg*m^2", low=0.0, low_open=True, length=2),
    ParamSpec("exo.armature", arm_model.DEFAULT_REFLECTED_INERTIA, "reflected actuator inertia "
              "J_r added to the exo joint-space inertia's diagonal", "kg*m^2", low=0.0, length=2),
    ParamSpec("exo.torque_limit", (20.0, 10.0), "input constraint μ_τ (2.4): τ_m clipped to "
              "±μ_τ", "N*m",
              low=0.0, low_open=True, length=2),
    ParamSpec("patient.mass", arm_model.table_masses("patient"), "patient link masses (Table 1)",
              "kg", low=0.0, low_open=True, length=2),
    ParamSpec("patient.length", arm_model.DEFAULT_LENGTHS_M, "patient link lengths (endpoint "
              "P_p = FK with these)", "m", low=0.0, high=5.0, low_open=True, length=2),
    ParamSpec("patient.com_ratio", (0.5, 0.5), "COM distance from the proximal joint / link "
              "length", "", low=0.0, high=1.0, length=2),
    ParamSpec("patient.inertia", _PATIENT_INERTIA, "patient link inertia about z through the "
              "COM (largest moment of Table 2)", "kg*m^2", low=0.0, low_open=True, length=2),
    ParamSpec("patient.stiffness", (85.0, 85.0), "muscle stiffness K_p (3.3)", "N*m/rad",
              low=0.0, length=2),
    ParamSpec("patient.damping", (15.5, 15.5), "muscle damping B_p (3.3)", "N*m*s/rad",
              low=0.0, length=2),
    ParamSpec("patient.capability_times", CASE1_CAPABILITY_TIMES, "knot times of the movement "
              "capability k_m(t), piecewise linear, constant outside (strictly increasing)", "s",
              low=0.0),
    ParamSpec("patient.capability_values", CASE1_CAPABILITY_VALUES, "k_m at the knots (3.3; "
              "Case 1: 0.1 until 6 s, +0.05/s, 1 from 24 s)", "", low=0.0, high=1.0,
              low_open=True),
    ParamSpec("strap.stiffness", (200.0, 200.0), "strap stiffness K_s (2.3)", "N*m/rad",
              low=0.0, length=2),
    ParamSpec("strap.damping", (20.0, 20.0), "strap damping B_s (2.3)", "N*m*s/rad", low=0.0,
              length=2),
    ParamSpec("tremor.amplitude", (0.0, 0.0), "muscle shaking amplitude on the patient joints "
              "(Case 3: 0.075)", "N*m", low=0.0, length=2),
    ParamSpec("tremor.frequency", 4.0, "tremor frequency (Case 3: sin(8πt) = 4 Hz)", "Hz",
              low=0.0, high=1000.0),
    ParamSpec("tremor.phase", 0.0, "tremor phase at t = 0", "rad", low=-_PI, high=_PI),
    ParamSpec("uncertainty.mass_spread", 0.0, "Table 4 mass uncertainty: m·(1 + spread·(U(0,1) "
              "− 0.5)), COM inertia scaled alike (Case 3: 0.2)", "", low=0.0, high=2.0,
              high_open=True),
    ParamSpec("noise.angle_amplitude", 0.0, "uniform noise U(−a, a) on the measured joint angles "
              "(Case 3: 1e-4)", "rad", low=0.0, high=0.1),
    ParamSpec("noise.velocity_amplitude", 0.0, "uniform noise on the measured joint velocities",
              "rad/s", low=0.0, high=10.0),
    ParamSpec("noise.targets", "exo_and_patient", "which arms' measurements get the noise",
              choices=("exo_and_patient", "exo", "patient")),
    ParamSpec("initial.mode", "endpoint_offset", "patient start pose θ_p(0): IK(initial.endpoint)"
              " + initial.offset; initial.joint_position; or IK(initial.endpoint) + U(−r, r) "
              "with r = initial.random_range (seeded). θ_e(0) = θ_p(0), both at rest",
              choices=("endpoint_offset", "joint", "random")),
    ParamSpec("initial.endpoint", (0.50, 0.0), "path start P_d(0) whose IK (elbow θ2 > 0) is "
              "θ_d(0) (Case 1 circle: (0.50, 0); Case 3: (0.35, 0))", "m", low=-10.0, high=10.0,
              length=2),
    ParamSpec("initial.offset", (0.01, -0.01), "θ_p(0) − θ_d(0) in mode endpoint_offset", "rad",
              low=-_PI, high=_PI, length=2),
    ParamSpec("initial.joint_position", (0.0, 1.5), "θ_p(0) in mode joint", "rad",
              low=-2 * _PI, high=2 * _PI, length=2),
    ParamSpec("initial.random_range", (0.05, 0.05), "half-width r of the uniform offset in mode "
              "random", "rad", low=0.0, high=_PI, length=2),
    ParamSpec("initial.exo_offset", (0.0, 0.0), "θ_e(0) − θ_p(0): the exoskeleton starts off "
              "the patient (an initial tracking error; the straps pull from t = 0), any "
              "initial.mode", "rad", low=-0.5, high=0.5, length=2),
)

_SUBSTEPS_SPEC = next(s for s in PLANT_PARAMS if s.name == "physics.substeps")

#: Parameter overrides of the paper's Case 3 (Sect. 4.3) on top of the Case 1 defaults.
CASE3_OVERRIDES: dict[str, Any] = {
    "uncertainty.mass_spread": 0.2,
    "tremor.amplitude": (0.075, 0.075),
    "noise.angle_amplitude": 1e-4,
    "initial.endpoint": (0.35, 0.0),  # the figure-eight path starts at b = 0: (0.35, 0)
}

# Spectral radius above this is unstable (1 + a little for the marginal rigid-body modes whose
# double eigenvalue 1 numerical eig splits by ~sqrt(eps)).
_STABLE_RADIUS = 1.0 + 1e-6


class InvalidCommand(ValueError):
    """A command or desired trajectory that is not two finite numbers; raised before the physics
    is touched (the state is unchanged)."""


class PlantDiverged(RuntimeError):
    """The physics produced a non-finite state; the plant was restored to the state before the
    step. Only reachable with parameters beyond the construction-time stability check."""


@dataclass(frozen=True, eq=False)
class PlantConfig:
    """Validated plant parameters, grouped. Build with :meth:`from_params`."""

    params: Mapping[str, Any]
    dt: float
    substeps: int
    gravity_in_plane: float  # m/s² along −y of the arm plane; 0 for the horizontal plane
    exo: ArmParams            # nominal (before Case 3 sampling)
    patient: ArmParams
    torque_limit: tuple[float, float]
    patient_stiffness: tuple[float, float]
    patient_damping: tuple[float, float]
    capability: CapabilitySchedule
    strap_stiffness: tuple[float, float]
    strap_damping: tuple[float, float]
    tremor: Tremor
    mass_spread: float
    noise_angle: float
    noise_velocity: float
    noise_targets: str
    initial_mode: str
    initial_endpoint: tuple[float, float]
    initial_offset: tuple[float, float]
    initial_joint_position: tuple[float, float]
    initial_random_range: tuple[float, float]
    initial_exo_offset: tuple[float, float]

    @classmethod
    def from_params(cls, values: Mapping[str, Any] | None = None) -> PlantConfig:
        """Defaults of :data:`PLANT_PARAMS` overridden by ``values``; every value and the
        cross-parameter conditions are checked (ParameterError names parameter, value, range)."""
        v = validate(PLANT_PARAMS, values)
        cfg = cls(
            params=v,
            dt=v["physics.dt"], substeps=v["physics.substeps"],
            gravity_in_plane=v["physics.gravity"] if v["physics.gravity_in_plane"] else 0.0,
            exo=arm_model.make_arm(v["exo.mass"], v["exo.length"], v["exo.com_ratio"],
                                   v["exo.inertia"], v["exo.armature"]),
            patient=arm_model.make_arm(v["patient.mass"], v["patient.length"],
                                       v["patient.com_ratio"], v["patient.inertia"]),
            torque_limit=v["exo.torque_limit"],
            patient_stiffness=v["patient.stiffness"], patient_damping=v["patient.damping"],
            capability=CapabilitySchedule(v["patient.capability_times"],
                                          v["patient.capability_values"]),
            strap_stiffness=v["strap.stiffness"], strap_damping=v["strap.damping"],
            tremor=Tremor(v["tremor.amplitude"], v["tremor.frequency"], v["tremor.phase"]),
            mass_spread=v["uncertainty.mass_spread"],
            noise_angle=v["noise.angle_amplitude"], noise_velocity=v["noise.velocity_amplitude"],
            noise_targets=v["noise.targets"],
            initial_mode=v["initial.mode"], initial_endpoint=v["initial.endpoint"],
            initial_offset=v["initial.offset"],
            initial_joint_position=v["initial.joint_position"],
            initial_random_range=v["initial.random_range"],
            initial_exo_offset=v["initial.exo_offset"],
        )
        if cfg.initial_mode != "joint":
            l1, l2 = cfg.patient.lengths
            r = math.hypot(*cfg.initial_endpoint)
            require(abs(l1 - l2) <= r <= l1 + l2, "initial.endpoint", cfg.initial_endpoint,
                    f"a point reachable by the patient arm: distance from the shoulder in "
                    f"[{abs(l1 - l2):g}, {l1 + l2:g}] m (it is {r:g} m)")
        _check_substeps(cfg)
        return cfg


def _check_substeps(cfg: PlantConfig) -> None:
    """ParameterError on physics.substeps if the explicit strap/muscle coupling is unstable."""
    def radius(n: int) -> float:
        return explicit_stability_radius(cfg, cfg.dt / n)[0]

    if radius(cfg.substeps) <= _STABLE_RADIUS:
        return
    top = _SUBSTEPS_SPEC.high  # search only what the parameter allows (≤ ~0.5 s)
    needed = next((n for n in range(cfg.substeps + 1, int(top) + 1)
                   if radius(n) <= _STABLE_RADIUS), None)
    rho, theta2 = explicit_stability_radius(cfg, cfg.dt / cfg.substeps)
    hint = (f"at least {needed} for physics.dt = {cfg.dt:g} s" if needed
            else f"a smaller physics.dt or softer straps/muscles (even {top:g} substeps fail)")
    raise ParameterError(
        "physics.substeps", cfg.substeps,
        f"{hint}: the explicit strap/muscle coupling is unstable with these inertias, stiffnesses "
        f"and dampings (spectral radius {rho:.3f} at elbow angle {theta2:.2f} rad)")


def explicit_stability_radius(cfg: PlantConfig, dt_sub: float) -> tuple[float, float]:
    """Largest spectral radius, over elbow angles θ2 ∈ [0, π], of the semi-implicit Euler map of
    the linearised coupled system at rest (exo with J_r, straps (2.3), muscle (3.3) at the
    largest k_m of the schedule), and the θ2 where it occurs. > 1 means the physics would diverge.

    The worst case of Case 3's mass uncertainty (every mass and inertia at 1 − spread/2, the
    lightest and so least stable arms) is checked, so the answer never depends on the seed."""
    f = 1.0 - 0.5 * cfg.mass_spread
    exo = cfg.exo.with_mass_factors((f, f))
    pat = cfg.patient.with_mass_factors((f, f))
    km = max(cfg.capability.values)
    ks, bs = np.diag(cfg.strap_stiffness), np.diag(cfg.strap_damping)
    kp, bp = km * np.diag(cfg.patient_stiffness), km * np.diag(cfg.patient_damping)
    # Generalised coordinates x = [θ_e, θ_p]: the strap couples them, the muscle grounds θ_p.
    k = np.block([[ks, -ks], [-ks, ks + kp]])
    b = np.block([[bs, -bs], [-bs, bs + bp]])
    eye = np.eye(4)
    worst = (0.0, 0.0)
    for theta2 in np.linspace(0.0, math.pi, 91):
        m = np.zeros((4, 4))
        m[:2, :2] = arm_model.mass_matrix(exo, (0.0, theta2))
        m[2:, 2:] = arm_model.mass_matrix(pat, (0.0, theta2))
        minv = np.linalg.inv(m)
        # v+ = v + dt·M⁻¹(−K x − B v); x+ = x + dt·v+
        av_x, av_v = -dt_sub * minv @ k, eye - dt_sub * minv @ b
        a = np.block([[eye + dt_sub * av_x, dt_sub * av_v], [av_x, av_v]])
        rho = float(np.max(np.abs(np.linalg.eigvals(a))))
        if rho > worst[0]:
            worst = (rho, float(theta2))
    return worst


def sample_mass_factors(spread: float, rng: np.random.Generator) -> tuple[float, ...]:
    """Table 4 factors 1 + spread·(U(0, 1) − 0.5) for exo upper arm, exo forearm, patient upper
    arm, patient forearm (in that order; always four draws, so the stream does not depend on
    the spread)."""
    u = rng.random(4)
    return tuple(float(1.0 + spread * (x - 0.5)) for x in u)


def initial_patient_position(cfg: PlantConfig, rng: np.random.Generator) -> tuple[float, float]:
    """θ_p(0) per ``initial.mode`` (θ_d(0) = IK of ``initial.endpoint`` with θ2 > 0, the branch
    of the shared kinematics' default)."""
    if cfg.initial_mode == "joint":
        return cfg.initial_joint_position
    l1, l2 = cfg.patient.lengths
    t1, t2 = ik_angles(cfg.initial_endpoint[0], cfg.initial_endpoint[1], l1, l2, 1)
    if cfg.initial_mode == "endpoint_offset":
        return t1 + cfg.initial_offset[0], t2 + cfg.initial_offset[1]
    r1, r2 = cfg.initial_random_range
    d = rng.uniform(-1.0, 1.0, 2)
    return t1 + r1 * float(d[0]), t2 + r2 * float(d[1])


class PlantMeasurement(NamedTuple):
    """What the plant publishes at ``time``: measured values (noise on the angles, and on the
    velocities if configured) and the true state; ``endpoint`` P_p = FK of the true θ_p."""

    time: float
    step_index: int
    exo_position: tuple[float, float]
    exo_velocity: tuple[float, float]
    patient_position: tuple[float, float]
    patient_velocity: tuple[float, float]
    true_exo_position: tuple[float, float]
    true_exo_velocity: tuple[float, float]
    true_patient_position: tuple[float, float]
    true_patient_velocity: tuple[float, float]
    endpoint: tuple[float, float]


class StepRecord(NamedTuple):
    """One apply_and_step, with the values at the state before integration (time, step_index)."""

    time: float
    step_index: int
    motor_torque: tuple[float, float]     # τ_m after saturation (2.4); zeros for the safe command
    saturated: tuple[bool, bool]          # |τ_c,i| > μ_τ,i
    assist_torque: tuple[float, float]    # τ_a = τ_s (2.3), the torque delivered to the patient
    muscle_torque: tuple[float, float]    # τ_p (3.3); zeros for a passive patient
    tremor_torque: tuple[float, float]
    movement_capability: float            # k_m(t)
    endpoint: tuple[float, float]         # P_p = FK(θ_p)
    command_given: bool                   # False: motor_command was None (safe command)


def _finite_pair(value, what: str) -> tuple[float, float]:
    """Two finite floats from a length-2 sequence, else InvalidCommand saying what is wrong."""
    if type(value) is tuple and len(value) == 2:  # the per-step case, without conversions
        a, b = value
        if type(a) is float and type(b) is float and a - a == 0.0 and b - b == 0.0:
            return value  # x − x is NaN for ±inf and NaN: both finite
    if isinstance(value, (str, bytes)):
        raise InvalidCommand(f"{what} must be 2 finite numbers, got a string {value!r}")
    try:
        n = len(value)
    except TypeError:
        raise InvalidCommand(f"{what} must be 2 finite numbers, got {value!r}") from None
    if n != 2:
        raise InvalidCommand(f"{what} must have 2 values [shoulder, elbow], got {n}: {value!r}")
    try:
        a, b = float(value[0]), float(value[1])
    except (TypeError, ValueError):
        raise InvalidCommand(f"{what} must be 2 finite numbers, got {value!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise InvalidCommand(f"{what} must be finite, got [{a!r}, {b!r}]")
    return a, b


class Plant:
    """Exoskeleton + patient in one pybullet world (``p.DIRECT``, or ``p.GUI`` with gui=True).

    ``Plant(config_or_params=None, seed=0, gui=False)``: a :class:`PlantConfig`, or a mapping of
    :data:`PLANT_PARAMS` overrides (validated), or None for the defaults (Case 1).
    """

    def __init__(self, config_or_params: PlantConfig | Mapping[str, Any] | None = None,
                 seed: int = 0, gui: bool = False):
        cfg = (config_or_params if isinstance(config_or_params, PlantConfig)
               else PlantConfig.from_params(config_or_params))
        require(isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0, "seed", seed,
                "an integer >= 0")
        self.config = cfg
        self.seed = seed
        ss_mass, ss_init, ss_noise = np.random.SeedSequence(seed).spawn(3)
        f = sample_mass_factors(cfg.mass_spread, np.random.default_rng(ss_mass))
        #: The arms actually simulated (Case 3: sampled masses).
        self.exo_arm = cfg.exo.with_mass_factors(f[0:2])
        self.patient_arm = cfg.patient.with_mass_factors(f[2:4])
        self.mass_factors = f
        q0 = initial_patient_position(cfg, np.random.default_rng(ss_init))
        self.initial_position = (float(q0[0]), float(q0[1]))
        #: θ_e(0) = θ_p(0) + initial.exo_offset.
        self.initial_exo_position = (self.initial_position[0] + cfg.initial_exo_offset[0],
                                     self.initial_position[1] + cfg.initial_exo_offset[1])
        self._noise_rng = random.Random(int(ss_noise.generate_state(1)[0]))

        self.dt = cfg.dt
        self._substeps = cfg.substeps
        self._dt_sub = cfg.dt / cfg.substeps
        self._step_index = 0
        self._time = 0.0
        self._saturation = [0, 0]
        self._closed = False
        self._speed_limit = cfg.params["physics.max_joint_speed"]

        _load_pybullet()
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        if self.client < 0:
            self._closed = True
            raise RuntimeError("pybullet could not connect" + (" a GUI (is there a display?)"
                                                               if gui else ""))
        try:
            self._build_world(gui)
        except Exception:
            self.close()
            raise
        self._qe, self._qp = self.initial_exo_position, self.initial_position
        self._ve = self._vp = (0.0, 0.0)
        self._noisy = bool(cfg.noise_angle or cfg.noise_velocity)
        self._n_qe = self._n_qp = self._n_ve = self._n_vp = (0.0, 0.0)
        self._draw_noise()

    # ----- construction -------------------------------------------------------------------
    def _build_world(self, gui: bool) -> None:
        c = self.client
        p.resetSimulation(physicsClientId=c)
        g = self.config.gravity_in_plane
        if g:
            p.setGravity(0.0, -g, 0.0, physicsClientId=c)
        else:  # along the joint axes: no joint torque, only bearing forces
            p.setGravity(0.0, 0.0, -self.config.params["physics.gravity"], physicsClientId=c)
        p.setPhysicsEngineParameter(fixedTimeStep=self._dt_sub, numSubSteps=0,
                                    deterministicOverlappingPairs=1, physicsClientId=c)
        #: Both arms are one pybullet body (urdf.arms_urdf: the same motion, half the calls);
        #: ``exo_joints`` and ``patient_joints`` are their joint indices in it.
        self.body = self._load_arms(gui)
        self.exo_body = self.patient_body = self.body
        self.exo_joints, self.patient_joints = (0, 1), (2, 3)
        self._joints = self.exo_joints + self.patient_joints
        for j, q in zip(self._joints, self.initial_exo_position + self.initial_position,
                        strict=True):
            p.resetJointState(self.body, j, q, 0.0, physicsClientId=c)
        if gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)
            p.resetDebugVisualizerCamera(1.0, 0.0, -89.0, (0.3, 0.0, 0.0), physicsClientId=c)
        # Cached for the step (it runs 1000× per sim second).
        self._armature = self.exo_arm.armature
        self._use_armature = self._armature != (0.0, 0.0)
        # Closed-form M_e(θ) = [[m11 + 2a cos θ2, m22 + a cos θ2], [., m22]] (arm_model), without
        # J_r; and whether G_e is nonzero (gravity in the arm plane).
        u, f = self.exo_arm.upper, self.exo_arm.fore
        m22 = f.inertia + f.mass * f.com * f.com
        self._exo_inertia = (u.inertia_about_joint() + m22 + f.mass * u.length * u.length, m22,
                             f.mass * u.length * f.com)
        cfg = self.config
        # Every constant of the step, unpacked there in one go.
        self._step_constants = (*cfg.torque_limit, *cfg.strap_stiffness, *cfg.strap_damping,
                                *cfg.patient_stiffness, *cfg.patient_damping, *self._armature,
                                *self._exo_inertia, 2.0 * self._exo_inertia[2],
                                self._exo_inertia[1] + self._armature[1], self._use_armature,
                                cfg.gravity_in_plane)
        self._tremor = cfg.tremor if cfg.tremor.active else None  # inactive: zeros, no call
        self._km_piece = cfg.capability.piece(0.0)

    def _load_arms(self, gui: bool) -> int:
        """The exoskeleton (joints 0, 1) and the patient (joints 2, 3) as one fixed-base body."""
        c = self.client
        arms = (("exo", self.exo_arm, "0.2 0.4 0.9 0.8" if gui else None, 0.02),
                ("patient", self.patient_arm, "0.9 0.6 0.4 0.8" if gui else None, -0.02))
        with temporary_urdf(arms_urdf("ulpes", arms)) as path:
            body = p.loadURDF(path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE,
                              physicsClientId=c)
        names = [p.getJointInfo(body, j, physicsClientId=c)[1].decode() for j in range(4)]
        if names != ["exo_shoulder", "exo_elbow", "patient_shoulder", "patient_elbow"]:
            raise RuntimeError(f"pybullet numbered the arms' joints unexpectedly: {names}")
        for link in (-1, 0, 1, 2, 3):
            p.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                             maxJointVelocity=10.0 * self._speed_limit, physicsClientId=c)
        # Velocity motors are on by default; with force 0 they are off, TORQUE_CONTROL rules.
        p.setJointMotorControlArray(body, [0, 1, 2, 3], p.VELOCITY_CONTROL, forces=[0.0] * 4,
                                    physicsClientId=c)
        return body

    # ----- read-only state ----------------------------------------------------------------
    @property
    def time(self) -> float:
        """Sim time of the current state, s (step_index·Δ, no accumulated rounding)."""
        return self._time

    @property
    def step_index(self) -> int:
        """Steps taken so far (the current state is at time step_index·Δ)."""
        return self._step_index

    @property
    def saturation_counts(self) -> tuple[int, int]:
        """Steps in which the command was clipped (2.4), per joint [shoulder, elbow]."""
        return self._saturation[0], self._saturation[1]

    @property
    def counters(self) -> dict[str, Any]:
        """Steps and per-joint saturation counts, for a run summary."""
        return {"steps": self._step_index, "saturation": self.saturation_counts}

    def _draw_noise(self) -> None:
        """Measurement noise of the current state, drawn once per state (so measure() is
        repeatable within a step and the stream does not depend on how often it is called)."""
        self._measurement = self._endpoint = None
        if not self._noisy:
            return  # the zeros set at construction stay
        cfg = self.config
        a, v = cfg.noise_angle, cfg.noise_velocity
        u = self._noise_rng.uniform
        exo = cfg.noise_targets in ("exo_and_patient", "exo")
        pat = cfg.noise_targets in ("exo_and_patient", "patient")
        z = (0.0, 0.0)
        self._n_qe = (u(-a, a), u(-a, a)) if a and exo else z
        self._n_qp = (u(-a, a), u(-a, a)) if a and pat else z
        self._n_ve = (u(-v, v), u(-v, v)) if v and exo else z
        self._n_vp = (u(-v, v), u(-v, v)) if v and pat else z

    def endpoint(self) -> tuple[float, float]:
        """P_p = FK of the true patient angles, m (computed once per state)."""
        e = self._endpoint
        if e is None:
            l1, l2 = self.patient_arm.lengths
            e = self._endpoint = fk_xy(self._qp[0], self._qp[1], l1, l2)
        return e

    def measure(self) -> PlantMeasurement:
        """The current state: measured (noisy) and true values, and the patient endpoint."""
        m = self._measurement
        if m is None:
            qe, ve, qp, vp = self._qe, self._ve, self._qp, self._vp
            nqe, nve, nqp, nvp = self._n_qe, self._n_ve, self._n_qp, self._n_vp
            m = self._measurement = _new_tuple(PlantMeasurement, (
                self._time, self._step_index,
                (qe[0] + nqe[0], qe[1] + nqe[1]), (ve[0] + nve[0], ve[1] + nve[1]),
                (qp[0] + nqp[0], qp[1] + nqp[1]), (vp[0] + nvp[0], vp[1] + nvp[1]),
                qe, ve, qp, vp, self.endpoint()))
        return m

    def exo_effective_mass_matrix(self, theta=None) -> np.ndarray:
        """M_e(θ) + diag(J_r), 2×2 kg·m²: pybullet's ``calculateMassMatrix`` of the exo links plus
        the reflected actuator inertia, at ``theta`` (default: the current true θ_e)."""
        q = self._qe if theta is None else theta
        return self._mass_matrix(q, self._qp)[:2, :2] + np.diag(self._armature)

    def patient_mass_matrix(self, theta=None) -> np.ndarray:
        """M_p(θ), 2×2 kg·m², from pybullet (default: the current true θ_p)."""
        q = self._qp if theta is None else theta
        return self._mass_matrix(self._qe, q)[2:, 2:]

    def _mass_matrix(self, exo_theta, patient_theta) -> np.ndarray:
        """pybullet's 4×4 joint-space inertia of the body (block diagonal: the arms are not
        coupled through the fixed base)."""
        q = [float(exo_theta[0]), float(exo_theta[1]),
             float(patient_theta[0]), float(patient_theta[1])]
        return np.array(p.calculateMassMatrix(self.body, q, physicsClientId=self.client))

    # ----- the step -----------------------------------------------------------------------
    def apply_and_step(self, motor_command=None, desired_position=None,
                       desired_velocity=None) -> StepRecord:
        """Apply τ_c (saturated to ±μ_τ, 2.4; None = the safe command, zero torque) and the
        patient's desired trajectory (None position = passive patient, τ_p = 0; None velocity
        with a position = θ̇_d = 0), then integrate one Δ (all substeps).

        Raises InvalidCommand before touching anything if an input is not two finite numbers.
        Returns the :class:`StepRecord` of the state before integration."""
        given = motor_command is not None
        c1, c2 = _finite_pair(motor_command, "motor_command") if given else (0.0, 0.0)
        if desired_velocity is not None:
            dv = _finite_pair(desired_velocity, "desired_velocity")
        else:
            dv = (0.0, 0.0)
        active = desired_position is not None
        if active:
            dp = _finite_pair(desired_position, "desired_position")

        (lim1, lim2, ks1, ks2, bs1, bs2, kp1, kp2, bp1, bp2, j1, j2, m11c, m22c, ac, two_ac,
         a22, armature, gravity) = self._step_constants
        sat1, sat2 = c1 > lim1 or c1 < -lim1, c2 > lim2 or c2 < -lim2
        m1 = lim1 if c1 > lim1 else -lim1 if c1 < -lim1 else c1
        m2 = lim2 if c2 > lim2 else -lim2 if c2 < -lim2 else c2
        if active:
            dp0, dp1 = dp
            dv0, dv1 = dv

        c, body = self.client, self.body
        schedule = self.config.capability
        tremor = self._tremor
        cos, sin = math.cos, math.sin
        set_torques, step, get_states = (p.setJointMotorControlArray, p.stepSimulation,
                                         p.getJointStates)
        torque_mode, joints = p.TORQUE_CONTROL, self._joints
        # Every argument positional (keywords cost pybullet's parser ~1 µs a call): target
        # positions, velocities and gains, which TORQUE_CONTROL reads but never uses, then the
        # forces, then the client.
        unused = (0.0, 0.0, 0.0, 0.0)
        speed_limit = self._speed_limit

        t0, dts, substeps = self._time, self._dt_sub, self._substeps
        # k_m on this step's substeps from its linear piece (kept while the steps stay in it);
        # a step with a knot among its substeps calls the schedule on each.
        t_last = t0 + (substeps - 1) * dts
        piece_start, piece_end, km_value, km_slope, km_knot = self._km_piece
        if not piece_start <= t0 < piece_end:
            self._km_piece = schedule.piece(t0)
            piece_start, piece_end, km_value, km_slope, km_knot = self._km_piece
        in_piece = t_last < piece_end
        start = (self._qe, self._ve, self._qp, self._vp)
        (qe0, qe1), (ve0, ve1), (qp0, qp1), (vp0, vp1) = start
        r1 = r2 = 0.0
        record = None
        for k in range(substeps):
            t = t0 + k * dts
            # Strap (2.3): +τ_s on the patient, −τ_s on the exoskeleton.
            s1 = ks1 * (qe0 - qp0) + bs1 * (ve0 - vp0)
            s2 = ks2 * (qe1 - qp1) + bs2 * (ve1 - vp1)
            km = km_value + km_slope * (t - km_knot) if in_piece else schedule(t)
            if active:  # muscle (3.3)
                p1 = km * (kp1 * (dp0 - qp0) + bp1 * (dv0 - vp0))
                p2 = km * (kp2 * (dp1 - qp1) + bp2 * (dv1 - vp1))
            else:
                p1 = p2 = 0.0
            if tremor is not None:
                r1, r2 = tremor(t)
            if k == 0:
                record = _new_tuple(StepRecord, (t0, self._step_index, (m1, m2), (sat1, sat2),
                                                 (s1, s2), (p1, p2), (r1, r2), km,
                                                 self.endpoint(), given))
            e1, e2 = m1 - s1, m2 - s2
            if armature:
                # (M + J_r)θ̈ = τ − h  ⇒ apply τ − J_r θ̈, which pybullet turns into that θ̈.
                # M and h = Cθ̇ + G of arm_model, inlined (Eq. 2.2).
                cos2, ac_sin2 = cos(qe1), ac * sin(qe1)
                a12 = m22c + ac * cos2
                a11 = m11c + two_ac * cos2 + j1
                h1 = -ac_sin2 * (2.0 * ve0 * ve1 + ve1 * ve1)
                h2 = ac_sin2 * ve0 * ve0
                if gravity:
                    g1, g2 = arm_model.gravity_vector(self.exo_arm, (qe0, qe1), gravity)
                    h1 += g1
                    h2 += g2
                b1, b2 = e1 - h1, e2 - h2
                det = a11 * a22 - a12 * a12
                e1 -= j1 * (a22 * b1 - a12 * b2) / det
                e2 -= j2 * (a11 * b2 - a12 * b1) / det
            set_torques(body, joints, torque_mode, unused, unused,
                        (e1, e2, p1 + s1 + r1, p2 + s2 + r2), unused, unused, c)
            step(c)
            (qe0, ve0, _, _), (qe1, ve1, _, _), (qp0, vp0, _, _), (qp1, vp1, _, _) = \
                get_states(body, joints, c)
            # Divergence guard. A sum, not max(): NaN propagates through + but max() drops it,
            # and `not x < limit` is True for NaN. Positions stay finite while speeds are bounded.
            if not abs(ve0) + abs(ve1) + abs(vp0) + abs(vp1) < speed_limit:
                self._restore(start)
                raise PlantDiverged(
                    f"state diverged at t = {t + dts:g} s (exo θ {qe0, qe1}, θ̇ {ve0, ve1}; "
                    f"patient θ {qp0, qp1}, θ̇ {vp0, vp1}; limit physics.max_joint_speed = "
                    f"{speed_limit:g} rad/s on the summed speeds); restored the state of "
                    f"t = {t0:g} s")

        self._qe, self._ve, self._qp, self._vp = (qe0, qe1), (ve0, ve1), (qp0, qp1), (vp0, vp1)
        self._saturation[0] += sat1
        self._saturation[1] += sat2
        self._step_index += 1
        self._time = self._step_index * self.dt
        self._draw_noise()
        return record

    def _restore(self, state) -> None:
        qe, ve, qp, vp = state
        for j, q, v in zip(self._joints, qe + qp, ve + vp, strict=True):
            p.resetJointState(self.body, j, q, v, physicsClientId=self.client)

    # ----- lifetime -----------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect from pybullet (idempotent)."""
        if not self._closed:
            self._closed = True
            try:
                p.disconnect(physicsClientId=self.client)
            except p.error:
                pass

    def __enter__(self) -> Plant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_closed", True) is False:
            self.close()
