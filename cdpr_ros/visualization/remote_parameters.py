"""ROS parameters as a Foxglove client names and sends them: ``<node>.<parameter>`` (the node's
fully qualified name, as ros-foxglove-bridge names them) and JSON values, which carry no
integer/float distinction, so a value is made the type the parameter has now."""

from __future__ import annotations

import math
from typing import Any


def parameter_name(node: str, parameter: str) -> str:
    """The Foxglove name of ``parameter`` of ``node`` (``/ns/node.param``)."""
    return f"{node if node.startswith('/') else '/' + node}.{parameter}"


def split_name(name: str) -> tuple[str, str]:
    """``(node, parameter)`` of a Foxglove parameter name; ValueError if it has no node part.
    ROS node names have no '.', so the first '.' ends the node's name."""
    node, dot, parameter = name.partition(".")
    if not dot or not parameter or not node.startswith("/") or len(node) < 2:
        raise ValueError(f"parameter {name!r}: expected '/<node>.<parameter>', e.g. "
                         "'/command_arbiter.active_controller'")
    return node, parameter


def coerce(name: str, value: Any, current: Any) -> Any:
    """``value`` as the type of ``current`` (the parameter's value now); ValueError naming
    ``name`` and both types if it cannot be."""
    if current is None:
        raise ValueError(f"parameter {name!r} is not set on its node; it cannot be set from here")
    if isinstance(current, list):
        if not isinstance(value, list):
            raise ValueError(f"parameter {name!r} is a list; got {type(value).__name__} "
                             f"{value!r}")
        element = current[0] if current else None
        if element is None:  # an empty list now: keep the elements as sent
            return list(value)
        return [coerce(f"{name}[{i}]", v, element) for i, v in enumerate(value)]
    if isinstance(current, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(current, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
    elif isinstance(current, float):
        if isinstance(value, int | float) and not isinstance(value, bool):
            if not math.isfinite(float(value)):
                raise ValueError(f"parameter {name!r} must be finite, got {value!r}")
            return float(value)
    elif isinstance(current, str):
        if isinstance(value, str):
            return value
    raise ValueError(f"parameter {name!r} is a {type(current).__name__}; got "
                     f"{type(value).__name__} {value!r}")
