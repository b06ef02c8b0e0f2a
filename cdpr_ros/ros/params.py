"""Node parameters: one declarative table per node, descriptors, checks and results."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter


def describe(description: str, *, low: float | None = None, high: float | None = None,
             integer: bool = False, read_only: bool = False,
             constraints: str = "") -> ParameterDescriptor:
    """A ParameterDescriptor with an optional numeric range."""
    desc = ParameterDescriptor(description=description, read_only=read_only,
                               additional_constraints=constraints)
    if low is not None and high is not None:
        if integer:
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                            to_value=float(high), step=0.0)]
    return desc


def rejected(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accepted() -> SetParametersResult:
    return SetParametersResult(successful=True)


def finite_vector(value: Sequence[float], length: int, name: str) -> np.ndarray:
    """Check a list parameter/field: ``length`` finite floats (raises ValueError)."""
    arr = np.asarray(list(value), dtype=np.float64)
    if arr.shape != (length,):
        raise ValueError(f"{name} needs {length} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def topic_names_error(topics: Sequence[str] | None) -> str:
    """'' if every name is a valid topic name (made absolute), else the reason."""
    from rclpy.exceptions import NameValidationException
    from rclpy.validate_full_topic_name import validate_full_topic_name

    for topic in topics or ():
        try:
            validate_full_topic_name(topic if topic.startswith("/") else "/" + topic)
        except NameValidationException as exc:  # InvalidTopicNameException among them
            return f"invalid topic name {topic!r}: {' '.join(str(exc).split())}"
    return ""


def period_of(rate_hz: float) -> float:
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate must be a positive number of Hz, got {rate_hz}")
    return 1.0 / rate_hz


# ------------------------------------------------------------------------------------------
# One declarative table per node
# ------------------------------------------------------------------------------------------

ParamValue = bool | int | float | str | list[bool] | list[int] | list[float] | list[str]
Validator = Callable[[dict[str, Any], dict[str, Any]], str | None]
Applier = Callable[[dict[str, Any]], None]

_ARRAY_TYPES = {
    "string_array": Parameter.Type.STRING_ARRAY,
    "double_array": Parameter.Type.DOUBLE_ARRAY,
    "integer_array": Parameter.Type.INTEGER_ARRAY,
    "bool_array": Parameter.Type.BOOL_ARRAY,
}


@dataclass(frozen=True)
class Param:
    """One parameter of a node: everything its descriptor, checks and docs are made from.

    ``low``/``high`` become the descriptor's range (rclpy enforces it, NaN included);
    ``choices`` are checked by :class:`ParameterTable` on every set, start-up included.
    ``array`` names the element type of a list whose default is empty (``string_array``, ...).
    """

    name: str
    default: ParamValue
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    array: str = ""

    def __post_init__(self) -> None:
        if self.array and self.array not in _ARRAY_TYPES:
            raise ValueError(f"parameter {self.name}: array must be one of {list(_ARRAY_TYPES)}")
        if self.choices and self.default not in self.choices:
            raise ValueError(f"parameter {self.name}: default {self.default!r} not in choices")
        if isinstance(self.default, list) and not self.default and not self.array:
            raise ValueError(f"parameter {self.name}: an empty default needs array=...")

    @property
    def integer(self) -> bool:
        return isinstance(self.default, int) and not isinstance(self.default, bool)

    def descriptor(self) -> ParameterDescriptor:
        text = f"{self.description} [{self.unit}]" if self.unit else self.description
        return describe(text, low=self.low, high=self.high, integer=self.integer,
                        read_only=self.read_only, constraints=" | ".join(self.choices))

    def check(self, value: Any) -> str | None:
        """Reason ``value`` is not allowed beyond what the descriptor enforces, or None."""
        if self.choices and value not in self.choices:
            return (f"unknown {self.name} {value!r}: {self.name} must be one of "
                    f"{', '.join(self.choices)}")
        return None


class ParameterTable:
    """A node's parameters, declared, validated and applied from one list of :class:`Param`.

    :meth:`declare` declares them all (rclpy checks types, ranges and read-only against the
    descriptors), then checks the start-up values with the choices and the node's validator and
    raises ``ValueError`` naming the parameter. :meth:`bind` installs the same checks as the
    on-set callback (reason returned to the caller) and the node's ``apply`` as a post-set
    callback, so it runs only after rclpy has committed the new values.
    """

    def __init__(self, *params: Param) -> None:
        self.params = {p.name: p for p in params}
        if len(self.params) != len(params):
            raise ValueError("duplicate parameter names in a table")

    def __iter__(self) -> Iterator[Param]:
        return iter(self.params.values())

    def __getitem__(self, name: str) -> Param:
        return self.params[name]

    def __add__(self, other: ParameterTable) -> ParameterTable:
        return ParameterTable(*self, *other)

    def defaults(self) -> dict[str, ParamValue]:
        return {p.name: p.default for p in self}

    def declare(self, node: Node, validate: Validator | None = None) -> dict[str, Any]:
        """Declare every parameter on ``node``; return the start-up values (checked)."""
        for p in self:
            if p.array and not p.default:
                node.declare_parameter(p.name, _ARRAY_TYPES[p.array], p.descriptor())
            else:
                node.declare_parameter(p.name, p.default, p.descriptor())
        values = self.values(node)
        reason = self.check(values, values, validate)
        if reason:
            raise ValueError(reason)
        return values

    def values(self, node: Node) -> dict[str, Any]:
        """The node's current values of this table's parameters ([] for an unset list, as
        ``-p name:=[]`` leaves one)."""
        out: dict[str, Any] = {}
        for p in self:
            param = node.get_parameter_or(p.name, None)
            value = None if param is None else param.value
            out[p.name] = list(value) if isinstance(value, (list, tuple)) else value
            if value is None and (p.array or isinstance(p.default, list)):
                out[p.name] = []  # rclpy reads ``name:=[]`` on a list parameter as unset
            elif hasattr(value, "tolist"):  # array.array from rclpy
                out[p.name] = value.tolist()
        return out

    def check(self, changes: dict[str, Any], values: dict[str, Any],
              validate: Validator | None = None) -> str | None:
        """Reason to refuse ``changes`` (``values``: every value once they apply), or None."""
        for name, value in changes.items():
            if name in self.params:
                reason = self.params[name].check(value)
                if reason:
                    return reason
        return validate(changes, values) if validate is not None else None

    def bind(self, node: Node, validate: Validator | None = None,
             apply: Applier | None = None) -> None:
        """Check every later set with ``validate``; run ``apply`` once rclpy has committed."""

        def on_set(params: list[Parameter]) -> SetParametersResult:
            changes = {p.name: p.value for p in params}
            values = {**self.values(node), **changes}
            reason = self.check(changes, values, validate)
            return rejected(reason) if reason else accepted()

        node.add_on_set_parameters_callback(on_set)
        if apply is not None:
            node.add_post_set_parameters_callback(
                lambda params: apply({p.name: p.value for p in params}))

    def markdown(self) -> str:
        """The table as Markdown rows for the README (name, type, default, description)."""
        rows = ["| parameter | default | unit | range / choices | description |",
                "|---|---|---|---|---|"]
        for p in self:
            if p.choices:
                limits = " \\| ".join(p.choices)
            elif p.low is not None and p.high is not None:
                limits = f"{p.low:g} – {p.high:g}"
            else:
                limits = ""
            ro = " (read-only)" if p.read_only else ""
            rows.append(f"| `{p.name}` | `{_yaml_value(p.default)}` | {p.unit} | {limits} | "
                        f"{p.description}{ro} |")
        return "\n".join(rows)


def _yaml_value(value: ParamValue) -> str:
    """A default as it is written in a params file or after ``-p name:=``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_yaml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return value if value else "''"
    return repr(value)
