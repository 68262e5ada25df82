"""The scenario parameters the studies set, by role: {role: (node section, parameter name)}.

The one place that knows parameter names (a rename, like the inner loop's ``alpha`` into
``tde.alpha``, changes one line here): a study asks for :func:`override` ``(tde_alpha=2.0)`` and
never spells a node parameter itself.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

PARAMETERS: dict[str, tuple[str, str]] = {
    "exo_armature": ("plant", "exo.armature"),            # J_r [kg·m²], per joint
    "exo_offset": ("plant", "initial.exo_offset"),        # θ_e(0) − θ_p(0) [rad], per joint
    "command_delay": ("plant", "command.delay_steps"),    # loop delay d [plant steps]
    "tde_alpha": ("inner_loop", "tde.alpha"),             # TDE input gain α
    "uptac_epsilon": ("inner_loop", "uptac.epsilon"),     # UPTAC ε
    "settling_time": ("inner_loop", "funnel.predefined_time"),  # T_d [s]
    "handover": ("outer_loop", "handover.enabled"),       # smooth cycle hand-over
    "mass_spread": ("plant", "uncertainty.mass_spread"),  # Table 4 spread drawn by the seed
    "angle_noise": ("plant", "noise.angle_amplitude"),    # measurement noise drawn by the seed
    "velocity_noise": ("plant", "noise.velocity_amplitude"),
    "initial_mode": ("plant", "initial.mode"),            # "random": the seed draws θ_p(0)
    "law": ("inner_loop", "law"),
    "seed": ("plant", "seed"),
    "duration": ("plant", "duration"),
}


def override(**roles: Any) -> dict[str, dict[str, Any]]:
    """{node: {parameter: value}} for the given roles: ``override(tde_alpha=2.0)`` →
    ``{"inner_loop": {"tde.alpha": 2.0}}``."""
    out: dict[str, dict[str, Any]] = {}
    for role, value in roles.items():
        try:
            node, name = PARAMETERS[role]
        except KeyError:
            raise KeyError(f"unknown study parameter {role!r} (known: "
                           f"{', '.join(sorted(PARAMETERS))})") from None
        out.setdefault(node, {})[name] = value
    return out


def merge(*overrides: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Several {node: {parameter: value}} into one (later ones win)."""
    out: dict[str, dict[str, Any]] = {}
    for o in overrides:
        for node, params in o.items():
            out.setdefault(node, {}).update(params)
    return out


def value(doc: Mapping, role: str, default=None):
    """The value of ``role`` in a scenario document (None/``default`` when unset)."""
    node, name = PARAMETERS[role]
    return ((doc.get(node) or {}).get("ros__parameters") or {}).get(name, default)
