"""The control-law interface and registry of the inner loop (pure math, no ROS).

A law is one class: subclass :class:`ControlLaw`, list its parameters in ``PARAMS`` (ParamSpecs
named ``<law name>.<parameter>``), implement ``reset()`` and ``update(inputs) -> LawOutput``, and
register it by name::

    @register_law("my_pd")
    class MyPd(ControlLaw):
        PARAMS = (ParamSpec("my_pd.kp", 100.0, "stiffness", "1/s^2", 0, math.inf),)

        def update(self, inputs):
            tau = tuple(-(inputs.lumped_estimate[j] - inputs.reference_acceleration[j]
                          + self.params["my_pd.kp"] * (inputs.exo_position[j]
                                                       - inputs.reference_position[j]))
                        / self.context.alpha for j in range(2))
            return self.output(inputs, tau)

Once the module defining it is imported, ``law: my_pd`` is a valid inner-loop parameter and its
``PARAMS`` are part of the inner-loop parameter table. ``TUNABLE`` (optional) names the control
gains among them that a tuner may change, each with a search range inside the parameter's valid
range and a scale (:class:`Tunable`; ``scripts/tune.py`` searches exactly these)::

        TUNABLE = (Tunable("my_pd.kp", 1.0, 1e4, "log"),)
 The inner loop imports it for you when it is
named in its parameter ``laws.modules`` (a module name on the Python path or a ``.py`` file) or
offered by an installed package in the entry-point group ``ulpes_control.laws``
(:func:`load_laws`).

Per-joint values are tuples of floats, [shoulder, elbow]; laws return the *unsaturated* torque
tau_c; the inner loop saturates it (2.4) and runs the auxiliary system (3.13).
"""
from __future__ import annotations

import contextlib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from ulpes_common.paramspec import ParameterError, ParamSpec, validate
from ulpes_control.funnels import (
    FUNNEL_PARAMS,
    SHIFTING_PARAMS,
    PerformanceFunnel,
    ShiftingFunction,
    check_funnel_params,
    funnels_from_params,
    shifting_from_params,
)
from ulpes_control.tde import ALPHA_SPEC, AUXILIARY_PARAMS, TDE_DELAY_SPEC, TORQUE_LIMIT_SPEC

Pair = tuple  # per-joint tuple of floats

# Parameters every law may read (through LawContext); owned by the inner-loop table.
CONTEXT_PARAMS: tuple[ParamSpec, ...] = (
    (ALPHA_SPEC, TDE_DELAY_SPEC, TORQUE_LIMIT_SPEC) + FUNNEL_PARAMS + SHIFTING_PARAMS
    + AUXILIARY_PARAMS[:1])


@dataclass(frozen=True)
class LawContext:
    """Settings shared by all laws: ULM input gain alpha (3.7), nominal control period (= the
    TDE delay Delta, used before the first measured step), torque limits (2.4), funnels
    (3.11)-(3.12) with the barrier clip, shifting function (3.14), auxiliary phi (3.13)."""

    alpha: float
    control_period: float
    torque_limit: tuple[float, ...]
    funnel_lower: PerformanceFunnel
    funnel_upper: PerformanceFunnel
    barrier_clip: float
    shifting: ShiftingFunction
    phi: tuple[float, ...]

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> LawContext:
        """From validated CONTEXT_PARAMS values (runs the funnel cross-checks)."""
        check_funnel_params(values)
        lower, upper = funnels_from_params(values)
        return cls(alpha=values["tde.alpha"], control_period=values["tde.delay"],
                   torque_limit=tuple(values["model.torque_limit"]),
                   funnel_lower=lower, funnel_upper=upper,
                   barrier_clip=values["funnel.barrier_clip"],
                   shifting=shifting_from_params(values), phi=tuple(values["auxiliary.phi"]))


@dataclass(slots=True)
class LawInputs:
    """What a law sees at one step (tuples per joint, SI units, rad).

    time t (s, from 0), dt (s since the previous step), theta_e, theta_e', theta_r, theta_r',
    theta_r'' (3.5)-(3.6), F_hat (3.8), auxiliary state q (3.13), the funnels mu_el, mu_eu and
    their rates (3.11)-(3.12), the shifting function g_s and g_s' (3.14)."""

    time: float
    dt: float
    exo_position: Pair
    exo_velocity: Pair
    reference_position: Pair
    reference_velocity: Pair
    reference_acceleration: Pair
    lumped_estimate: Pair
    auxiliary: Pair
    funnel_lower: Pair
    funnel_upper: Pair
    funnel_lower_rate: Pair
    funnel_upper_rate: Pair
    shifting: float
    shifting_rate: float


@dataclass(slots=True)
class LawOutput:
    """A law's answer: tau_c (unsaturated, N·m) and its internal signals for logging.

    funnel_lower/upper, shifting and auxiliary echo the inputs the law used; adaptive_estimate is
    zeta_hat of (3.47) (zeros for laws without adaptation); funnel_violation is True where the
    barrier argument was clipped (laws without a barrier: |e| outside the funnel)."""

    torque: Pair
    funnel_lower: Pair
    funnel_upper: Pair
    shifting: float
    auxiliary: Pair
    adaptive_estimate: Pair
    funnel_violation: tuple[bool, ...]


@dataclass(frozen=True)
class Tunable:
    """A control gain of a law that a tuner may change: the law's parameter ``name`` (one of its
    ``PARAMS``, a number or a per-joint array of numbers: one search dimension per element),
    searched over [``low``, ``high``] on a ``"log"`` or ``"linear"`` scale. The range must lie
    inside the parameter's valid range (checked when the law is registered); a log scale needs
    ``low`` > 0. Funnels, the plant and the scenario are never a law's parameters, so they are
    never tuned."""

    name: str
    low: float
    high: float
    scale: str = "log"


SCALES = ("log", "linear")


def check_tunable(law: str, params: tuple[ParamSpec, ...], tunable) -> None:
    """ValueError unless every :class:`Tunable` of ``law`` names one of its numeric ``params``
    once, with low < high, both in the parameter's valid range, and a known scale."""
    specs = {s.name: s for s in params}
    seen = set()
    for t in tunable:
        where = f"law {law!r}: TUNABLE {getattr(t, 'name', t)!r}"
        if not isinstance(t, Tunable):
            raise ValueError(f"{where} must be a Tunable")
        spec = specs.get(t.name)
        if spec is None:
            raise ValueError(f"{where} is not one of the law's PARAMS")
        if t.name in seen:
            raise ValueError(f"{where} is declared twice")
        seen.add(t.name)
        numeric = (spec.choices is None and not isinstance(spec.default, (bool, str))
                   and not spec.is_string_array)
        if not numeric or isinstance(spec.default, int):
            raise ValueError(f"{where}: only float parameters (or float arrays) can be tuned")
        if t.scale not in SCALES:
            raise ValueError(f"{where}: scale {t.scale!r} is not one of {', '.join(SCALES)}")
        bounds = []
        for x in (t.low, t.high):
            try:
                spec.check([x] * (spec.length or 1) if spec.is_array else x)
                bounds.append(float(x))
            except (ParameterError, TypeError):
                raise ValueError(f"{where}: search bound {x!r} is outside the valid range "
                                 f"{spec.allowed()}") from None
        if not bounds[0] < bounds[1]:
            raise ValueError(f"{where}: needs low < high, got [{t.low!r}, {t.high!r}]")
        if t.scale == "log" and bounds[0] <= 0.0:
            raise ValueError(f"{where}: a log scale needs low > 0, got {t.low!r}")


_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
_REGISTRY: dict[str, type[ControlLaw]] = {}


class ControlLaw:
    """Base class of inner-loop control laws (see the module docstring for how to add one).

    ``USES_AUXILIARY``: True if tau_c depends on the auxiliary state q; the law then implements
    ``torque_given_auxiliary(joint, auxiliary, velocity_change)`` so the auxiliary system (3.13)
    can be integrated on substeps with tau_v(q) re-evaluated (docs/errata.md#n2): the inner loop
    calls it after ``update`` with the auxiliary state of a substep and the change of the error
    rate e' predicted by the ultra-local model since that update."""

    NAME: ClassVar[str] = ""
    PARAMS: ClassVar[tuple[ParamSpec, ...]] = ()
    #: the control gains among PARAMS a tuner may change (:class:`Tunable`); () = none
    TUNABLE: ClassVar[tuple[Tunable, ...]] = ()
    USES_AUXILIARY: ClassVar[bool] = False

    def __init__(self, params: Mapping[str, Any], common: LawContext):
        self.params = dict(params)
        self.context = common
        self.joints = len(common.torque_limit)

    def reset(self) -> None:
        """Clear internal state (adaptive estimates, memories); called at start and on reset."""

    def update(self, inputs: LawInputs) -> LawOutput:  # pragma: no cover - interface
        """tau_c per joint for one control step from ``inputs``; every law implements it."""
        raise NotImplementedError

    def torque_given_auxiliary(self, joint: int, auxiliary: float,
                               velocity_change: float = 0.0) -> float:
        """tau_v of ``joint`` for the last update's inputs but auxiliary state ``auxiliary`` (q of
        (3.13)) and error rate e' + ``velocity_change`` (rad/s). Only called when
        ``USES_AUXILIARY`` is True; a law may ignore ``velocity_change``."""
        raise NotImplementedError(f"{type(self).__name__} does not use the auxiliary state")

    # helpers for subclasses
    def output(self, inputs: LawInputs, torque, adaptive=None, violation=None) -> LawOutput:
        """LawOutput echoing the inputs; torques that are not finite become 0 (never NaN/inf)."""
        if not math.isfinite(sum(torque)):  # one check for the common all-finite case
            torque = [t if math.isfinite(t) else 0.0 for t in torque]
        torque = tuple(torque)
        if violation is None:
            violation = self.outside_funnel(inputs)
        return LawOutput(torque, inputs.funnel_lower, inputs.funnel_upper, inputs.shifting,
                         inputs.auxiliary, adaptive or (0.0,) * self.joints, tuple(violation))

    @staticmethod
    def outside_funnel(inputs: LawInputs) -> tuple[bool, ...]:
        """-mu_el < e < mu_eu violated, per joint (for laws without a barrier function)."""
        return tuple([not (-lo < p - r < up) for p, r, lo, up in zip(
            inputs.exo_position, inputs.reference_position, inputs.funnel_lower,
            inputs.funnel_upper, strict=True)])


def register_law(name: str):
    """Class decorator: register a ControlLaw subclass under ``name`` (lowercase identifier).

    Its PARAMS must all be named ``<name>.<something>`` and its TUNABLE must pass
    :func:`check_tunable`. Registering a second class under a
    taken name raises ValueError (re-registering the same class, e.g. on reload, is allowed)."""
    if not _NAME.match(name):
        raise ValueError(f"law name {name!r} must be a lowercase identifier")

    def decorate(cls):
        if not (isinstance(cls, type) and issubclass(cls, ControlLaw)):
            raise TypeError(f"@register_law({name!r}) needs a ControlLaw subclass, got {cls!r}")
        for spec in cls.PARAMS:
            if not spec.name.startswith(name + "."):
                raise ValueError(f"law {name!r}: parameter {spec.name!r} must be named "
                                 f"'{name}.<parameter>'")
        check_tunable(name, tuple(cls.PARAMS), tuple(cls.TUNABLE))
        known = _REGISTRY.get(name)
        if known is not None and known.__qualname__ != cls.__qualname__:
            raise ValueError(f"a control law named {name!r} is already registered ({known})")
        cls.NAME = name
        _REGISTRY[name] = cls
        return cls
    return decorate


#: Entry-point group through which an installed package offers laws: each entry point names a
#: module (or a ControlLaw class) whose import registers them, e.g. in its pyproject.toml
#: ``[project.entry-points."ulpes_control.laws"] my_pd = "my_pkg.my_pd"``.
ENTRY_POINT_GROUP = "ulpes_control.laws"
_loaded_entry_points = {"done": False}
_loaded_modules: dict[str, object] = {}


def load_entry_point_laws() -> list[str]:
    """Import every module of the ``ulpes_control.laws`` entry-point group (once); returns the
    entry points that failed, each as "name: error" (a broken plug-in must not hide the others)."""
    if _loaded_entry_points["done"]:
        return []
    _loaded_entry_points["done"] = True
    from importlib.metadata import entry_points
    failed = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as exc:  # noqa: BLE001  (report, do not crash every user of laws)
            failed.append(f"{ep.name} ({ep.value}): {type(exc).__name__}: {exc}")
    return failed


def load_laws(modules=()) -> None:
    """Make user laws available: the entry-point group's, and ``modules`` (the inner loop's
    ``laws.modules``: importable module names like ``my_pkg.my_law``, or paths of ``.py`` files).
    A module that cannot be imported raises ParameterError naming ``laws.modules``."""
    import importlib
    import importlib.util
    import sys
    from pathlib import Path

    load_entry_point_laws()
    for entry in modules:
        if not entry or entry in _loaded_modules:
            continue
        try:
            if entry.endswith(".py"):
                path = Path(entry).expanduser().resolve()
                if not path.is_file():
                    raise FileNotFoundError(f"no such file {path}")
                name = f"ulpes_user_law_{path.stem}"
                spec = importlib.util.spec_from_file_location(name, path)
                module = importlib.util.module_from_spec(spec)
                sys.modules[name] = module
                spec.loader.exec_module(module)
            else:
                module = importlib.import_module(entry)
        except ParameterError:
            raise
        except Exception as exc:  # noqa: BLE001
            sys.modules.pop(f"ulpes_user_law_{Path(entry).stem}", None)
            raise ParameterError("laws.modules", entry, "importable modules or .py files that "
                                 f"register laws ({type(exc).__name__}: {exc})") from None
        _loaded_modules[entry] = module


@contextlib.contextmanager
def registry_scope():
    """The laws and law modules loaded in the block are forgotten after it: a process that runs
    one run after another (a study's warm worker) gives each run the laws a fresh process
    would, a plug-in of one run is not there for the next, and a plug-in file edited between
    two runs is imported again. The entry-point group's laws are loaded first and kept."""
    import sys

    load_entry_point_laws()
    registry, modules = dict(_REGISTRY), dict(_loaded_modules)
    imported = set(sys.modules)
    try:
        yield
    finally:
        _REGISTRY.clear()
        _REGISTRY.update(registry)
        for entry, module in list(_loaded_modules.items()):
            if entry not in modules:
                name = getattr(module, "__name__", "")
                if name not in imported:
                    sys.modules.pop(name, None)
        _loaded_modules.clear()
        _loaded_modules.update(modules)


def available_laws() -> tuple[str, ...]:
    """Names of the registered laws, sorted."""
    return tuple(sorted(_REGISTRY))


def law_class(name: str) -> type[ControlLaw]:
    """The registered law class ``name``; ParameterError on ``law`` if there is none."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ParameterError("law", name, "one of: " + ", ".join(available_laws())) from None


def all_law_params() -> tuple[ParamSpec, ...]:
    """Every registered law's PARAMS, in registry order of names."""
    return tuple(spec for name in available_laws() for spec in _REGISTRY[name].PARAMS)


def make_law(name: str, params: Mapping[str, Any] | None = None,
             context: LawContext | None = None) -> ControlLaw:
    """Build the law ``name``. ``params`` may hold any inner-loop parameters: the law's own
    (``name.*``, unknown ones raise ParameterError) and the shared CONTEXT_PARAMS (used when no
    ``context`` is given); others are ignored. Missing values take their defaults."""
    cls = law_class(name)
    params = dict(params or {})
    own = {k: v for k, v in params.items() if k.startswith(name + ".")}
    own_values = validate(cls.PARAMS, own)
    if context is None:
        names = {s.name for s in CONTEXT_PARAMS}
        context = LawContext.from_params(
            validate(CONTEXT_PARAMS, {k: v for k, v in params.items() if k in names}))
    return cls(own_values, context)
