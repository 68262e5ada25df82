"""Declare a node's ParamSpec table as ROS 2 parameters, read and validate them.

This is the one place where parameter tables meet rclpy: each node calls
``declare_parameters(node, SPECS)`` once at start. Every parameter gets a descriptor with its
description, unit and allowed range (visible in ``ros2 param describe`` and Foxglove). A bad value
(from a scenario YAML or ``--ros-args -p``) logs the parameter, its value and the allowed range,
and stops the node with exit status 2.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.parameter import Parameter

from ulpes_common.outcome import EXIT_BAD_PARAMETER, report
from ulpes_common.paramspec import ParameterError, ParamSpec, unknown_name_error


def _declared_type(spec: ParamSpec) -> Parameter.Type:
    d = spec.default
    if isinstance(d, bool):
        return Parameter.Type.BOOL
    if isinstance(d, int):
        return Parameter.Type.INTEGER
    if isinstance(d, float):
        return Parameter.Type.DOUBLE
    if isinstance(d, str):
        return Parameter.Type.STRING
    if spec.is_string_array:
        return Parameter.Type.STRING_ARRAY
    if d and all(isinstance(v, bool) for v in d):
        return Parameter.Type.BOOL_ARRAY
    return Parameter.Type.DOUBLE_ARRAY


def _ros_default(spec: ParamSpec) -> Any:
    d = spec.default
    if isinstance(d, (list, tuple)):
        if _declared_type(spec) == Parameter.Type.DOUBLE_ARRAY:
            return [float(v) for v in d]
        return list(d)
    return d


def _coerce(spec: ParamSpec, value: Any) -> Any:
    # YAML writes `1` for 1.0 and `[20, 10]` for [20.0, 10.0]: accept ints where floats are
    # declared.
    if _declared_type(spec) == Parameter.Type.DOUBLE and isinstance(value, int) \
            and not isinstance(value, bool):
        return float(value)
    if _declared_type(spec) == Parameter.Type.DOUBLE_ARRAY and value is not None:
        try:
            return [float(v) for v in value]
        except (TypeError, ValueError):
            return value
    return value


def declare_parameters(node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare, read and validate; returns {name: checked value}. Bad value -> SystemExit(2)."""
    values: dict[str, Any] = {}
    for spec in specs:
        default = _ros_default(spec)
        descriptor = ParameterDescriptor(
            name=spec.name, description=f"{spec.description} [{spec.unit or '-'}]",
            additional_constraints=f"allowed: {spec.allowed()}", read_only=True,
            # YAML's `1` for a float parameter must not be a type error; an empty list has no
            # type of its own, so it is declared with its type instead.
            dynamic_typing=default != [])
        if default == []:
            default = _declared_type(spec)
        try:
            raw = node.declare_parameter(spec.name, default, descriptor).value
            if raw is None and isinstance(spec.default, (list, tuple)):
                raw = []
            values[spec.name] = spec.check(_coerce(spec, raw))
        except ParameterError as exc:
            fail(node, exc)
        except Exception as exc:  # rclpy's own type errors: report them the same way
            fail(node, ParameterError(spec.name, getattr(exc, "args", [exc])[0], spec.allowed()))
    return values


def override_value(node, name: str, default: Any = None) -> Any:
    """The value a params file or ``-p`` gives ``name`` before it is declared (the inner loop
    needs ``laws.modules`` to know the rest of its table); a single string counts as a list."""
    param = node._parameter_overrides.get(name)  # noqa: SLF001
    value = default if param is None or param.value is None else param.value
    return [value] if isinstance(value, str) else value


def refuse_undeclared(node, renamed: Mapping[str, str] | None = None) -> None:
    """Stop the node (exit status 2) if a parameter file or ``-p`` set a name it did not declare.

    rclpy silently ignores overrides of undeclared parameters, so a typo (``strap.stifness``) or
    an old name (``alpha``) would run on the default. Call this after every declaration; the
    message names each such parameter with its new name or the closest declared ones."""
    declared = set(node._parameters)  # noqa: SLF001  (rclpy keeps no public list of either)
    overrides = node._parameter_overrides  # noqa: SLF001
    errors = [unknown_name_error(name, getattr(overrides[name], "value", None), declared,
                                 renamed) for name in sorted(set(overrides) - declared)]
    if errors:
        fail(node, errors[0] if len(errors) == 1 else ParameterErrors(errors))


class ParameterErrors(ValueError):
    """Several parameter errors reported at once."""

    def __init__(self, errors):
        self.errors = list(errors)
        super().__init__("; ".join(str(e) for e in self.errors))


def fail(node, exc: Exception) -> None:
    """Log a parameter error and stop the node (exit status 2, the outcome reported)."""
    node.get_logger().fatal(f"{node.get_name()}: {exc}")
    report(node.get_name(), EXIT_BAD_PARAMETER, f"parameter error: {exc}")
    raise SystemExit(EXIT_BAD_PARAMETER)
