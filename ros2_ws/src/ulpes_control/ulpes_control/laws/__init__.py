"""Inner-loop control laws: one interface (:class:`ControlLaw`), a registry, the built-in laws.

Importing this package registers ``uptac`` (3.45), ``tde_smc`` (4.1), ``blf_smc`` (4.2) and
``ipd`` (4.3). Add a law by subclassing ControlLaw and decorating it with
``@register_law("name")`` (see ``laws/base.py``); ``load_laws`` imports users' law modules.
"""
from ulpes_control.laws import blf_smc, ipd, tde_smc, uptac  # noqa: F401  (register built-ins)
from ulpes_control.laws.base import (
    CONTEXT_PARAMS,
    ENTRY_POINT_GROUP,
    ControlLaw,
    LawContext,
    LawInputs,
    LawOutput,
    Tunable,
    all_law_params,
    available_laws,
    law_class,
    load_laws,
    make_law,
    register_law,
    registry_scope,
)

__all__ = ["CONTEXT_PARAMS", "ENTRY_POINT_GROUP", "load_laws", "ControlLaw", "LawContext",
           "LawInputs", "LawOutput", "Tunable", "all_law_params", "available_laws", "law_class",
           "make_law", "register_law", "registry_scope"]
