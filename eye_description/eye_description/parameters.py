"""Declaring node parameters with descriptors and ranges (shell, like :mod:`.node_main`).

:func:`declare` is the one way the project's nodes declare a parameter: a description, an
optional ``(low, high)`` range (a floating-point range for floats, an integer range for ints,
checked by rclpy on every set) and ``read_only`` for what is fixed at start. It returns the
value. :func:`declare_string_array` does the same for a string array that may be left empty
(rclpy cannot infer the type of an empty default).
"""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter


def declare(node: Node, name: str, default, description: str, value_range: tuple[float, float] | None = None,
            read_only: bool = False):
    """Declare ``name`` on ``node`` with ``default``; return its value (the default or an override)."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if value_range is not None:
        low, high = value_range
        if isinstance(default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
        elif isinstance(default, int) and not isinstance(default, bool):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            raise TypeError(f"parameter {name}: a range needs a float or int default, got {default!r}")
    return node.declare_parameter(name, default, descriptor).value


def declare_string_array(node: Node, name: str, description: str, read_only: bool = False) -> list[str]:
    """Declare a string-array parameter that defaults to empty; return its value."""
    node.declare_parameter(name, Parameter.Type.STRING_ARRAY, ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING_ARRAY, description=description, read_only=read_only))
    try:
        return list(node.get_parameter(name).value or [])
    except ParameterUninitializedException:
        return []
