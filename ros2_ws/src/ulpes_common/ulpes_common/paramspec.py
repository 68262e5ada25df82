"""Declared parameters: one table per node, with description, unit and valid range (no rclpy).

A node's parameters are a tuple of :class:`ParamSpec`. The same table is used to declare the ROS
parameters (``ulpes_common.ros_params.declare_parameters``), to document them, and to validate
values in pure code and tests (:func:`validate`). A bad value raises :class:`ParameterError`,
whose message names the parameter, the value and the allowed range.

Per-joint arrays have ``length=2`` ([shoulder, elbow]); the range applies to every element.
"""
from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any


class ParameterError(ValueError):
    """A parameter value outside its allowed range (or an inconsistent combination)."""

    def __init__(self, name: str, value: Any, allowed: str, unknown: bool = False):
        self.name, self.value, self.allowed, self.unknown = name, value, allowed, unknown
        if unknown:  # an undeclared name: rclpy would silently ignore it
            super().__init__(f"unknown parameter '{name}'{allowed}: not declared by the node")
        else:
            super().__init__(f"parameter '{name}' = {value!r} is invalid: allowed {allowed}")


def _fmt(x: float) -> str:
    return "inf" if x == math.inf else "-inf" if x == -math.inf else f"{x:g}"


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    ``low``/``high`` bound numbers (inclusive unless ``low_open``/``high_open``); ``choices``
    restricts strings; ``length`` makes it a fixed-length float array (or None: any length)."""

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    length: int | None = None

    @property
    def is_array(self) -> bool:
        """A list-valued parameter (its default is a list or tuple)."""
        return isinstance(self.default, (list, tuple))

    @property
    def is_string_array(self) -> bool:
        """A list of strings: a string default, or an empty default with no fixed length."""
        return self.is_array and ((bool(self.default) and isinstance(self.default[0], str))
                                  or (not self.default and self.length is None))

    def allowed(self) -> str:
        """Human-readable allowed range, e.g. ``(0, inf) N*m`` or ``one of: uptac, ipd``."""
        if self.choices is not None:
            return "one of: " + ", ".join(self.choices)
        if isinstance(self.default, bool):
            return "true or false"
        if isinstance(self.default, str):
            return "a string"
        if self.is_string_array:
            return "a list of strings"
        rng = (("(" if self.low_open or self.low == -math.inf else "[") + _fmt(self.low) + ", "
               + _fmt(self.high) + (")" if self.high_open or self.high == math.inf else "]"))
        if self.is_array:
            n = f"{self.length} values" if self.length else "values"
            rng = f"{n}, each in {rng}"
        return rng + (f" {self.unit}" if self.unit else "")

    def _check_number(self, x: Any) -> bool:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            return False
        if x < self.low or (self.low_open and x == self.low):
            return False
        if x > self.high or (self.high_open and x == self.high):
            return False
        return True

    def check(self, value: Any) -> Any:
        """Return the value (arrays as tuples of float) or raise ParameterError."""
        bad = ParameterError(self.name, value, self.allowed())
        if self.choices is not None:
            if value not in self.choices:
                raise bad
            return value
        if isinstance(self.default, bool):
            if not isinstance(value, bool):
                raise bad
            return value
        if isinstance(self.default, str):
            if not isinstance(value, str):
                raise bad
            return value
        if self.is_array:
            if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
                try:
                    value = list(value)  # numpy arrays, array.array
                except TypeError:
                    raise bad from None
            if self.length is not None and len(value) != self.length:
                raise bad
            if self.is_string_array:
                if not all(isinstance(v, str) for v in value):
                    raise bad
                return tuple(value)
            if not all(self._check_number(v) for v in value):
                raise bad
            return tuple(float(v) for v in value)
        if isinstance(self.default, int):
            if (isinstance(value, bool) or not isinstance(value, int)
                    or not self._check_number(value)):
                raise bad
            return int(value)
        if not self._check_number(value):
            raise bad
        return float(value)

    def doc_line(self) -> str:
        """One markdown table row: name | default | unit | allowed | description."""
        return (f"| `{self.name}` | `{self.default}` | {self.unit or '-'} | {self.allowed()} | "
                f"{self.description} |")


def defaults(specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """{name: default} of ``specs``, each default checked against its own range."""
    return {s.name: s.check(s.default) for s in specs}


def validate(specs: Iterable[ParamSpec], values: Mapping[str, Any] | None = None,
             renamed: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Defaults overridden by ``values``, each checked; unknown names raise ParameterError (with
    the new name of a ``renamed`` one, or the closest declared names)."""
    specs = tuple(specs)
    known = {s.name: s for s in specs}
    values = dict(values or {})
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise unknown_name_error(unknown[0], values[unknown[0]], known, renamed)
    return {s.name: s.check(values.get(s.name, s.default)) for s in specs}


def unknown_name_hint(name: str, known: Iterable[str],
                      renamed: Mapping[str, str] | None = None) -> str:
    """What to tell a user who wrote the undeclared parameter ``name``: the new name of a renamed
    parameter ("renamed to tde.alpha"), else the closest declared names ("did you mean
    strap.stiffness?"), else nothing."""
    if renamed and name in renamed:
        return f"renamed to {renamed[name]}"
    close = difflib.get_close_matches(name, sorted(known), n=3, cutoff=0.6)
    if close:  # only the clear favourites: a typo has one, a vague name several
        def score(k):
            return difflib.SequenceMatcher(None, name, k).ratio()
        best = score(close[0])
        close = [k for k in close if score(k) >= best - 0.1]
    if not close:  # a right leaf in a wrong group: "stiffness" -> "strap.stiffness"
        leaf = name.rsplit(".", 1)[-1]
        close = sorted(k for k in known if k.rsplit(".", 1)[-1] == leaf)[:3]
    return f"did you mean {' or '.join(close)}?" if close else ""


def unknown_name_error(name: str, value: Any, known: Iterable[str],
                       renamed: Mapping[str, str] | None = None) -> ParameterError:
    """ParameterError for an undeclared name, with :func:`unknown_name_hint`."""
    hint = unknown_name_hint(name, known, renamed)
    return ParameterError(name, value, f" ({hint})" if hint else "", unknown=True)


def require(condition: bool, name: str, value: Any, allowed: str) -> None:
    """Cross-parameter check: raise ParameterError(name, value, allowed) unless condition."""
    if not condition:
        raise ParameterError(name, value, allowed)


def doc_table(specs: Iterable[ParamSpec]) -> str:
    """The Markdown table (parameter, default, unit, allowed, description) of ``specs``."""
    rows = ["| parameter | default | unit | allowed | description |", "|---|---|---|---|---|"]
    rows += [s.doc_line() for s in specs]
    return "\n".join(rows)
