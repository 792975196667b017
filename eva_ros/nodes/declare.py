"""From eva_ros's plain declarations to rclpy: parameter descriptors and QoS profiles.

Each node parameter is declared once (:mod:`eva_ros.runtime.params`) and each topic's
QoS once (:mod:`eva_ros.topics`); the nodes turn them into rclpy objects here, so the
descriptor's range is the one the validation checks and ``--help`` prints.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from eva_ros.runtime.params import Param, Value
from eva_ros.topics import Qos

_INT64 = (-(2**63), 2**63 - 1)
_DOUBLE_MAX = sys.float_info.max


def descriptor(p: Param) -> ParameterDescriptor:
    """The read-only descriptor of ``p``: its description (with unit), its range (widened
    to a special value outside it, e.g. window_ms 0; an open side is +-inf / the int64
    limit) and, when a range cannot say it all (choices, such a gap), the allowed values
    in words as ``additional_constraints``."""
    d = ParameterDescriptor(description=p.summary(), read_only=True)
    lo, hi = p.bounds
    if lo is not None or hi is not None:
        if p.py_type is float:
            d.floating_point_range = [FloatingPointRange(
                from_value=-_DOUBLE_MAX if lo is None else float(lo),
                to_value=_DOUBLE_MAX if hi is None else float(hi), step=0.0)]
        elif p.py_type is int:
            d.integer_range = [IntegerRange(from_value=_INT64[0] if lo is None else int(lo),
                                            to_value=_INT64[1] if hi is None else int(hi),
                                            step=1)]
    if p.choices or p.has_gap:
        d.additional_constraints = p.constraint()
    return d


def overrides(values: Mapping[str, Value]) -> list[Parameter]:
    """``parameter_overrides`` for a Node from {name: value} (e.g. the command line's)."""
    return [Parameter(name, value=list(v) if isinstance(v, tuple) else v)
            for name, v in values.items()]


def declare_parameters(node: Node, params: Iterable[Param]) -> dict[str, Any]:
    """Declare each parameter on ``node`` (typed default, :func:`descriptor`) and return
    {name: value} (string arrays as tuples), ready for the config dataclass.

    Raises:
        rclpy.exceptions.ParameterException: a value of the wrong type or outside the
            descriptor's range.
    """
    values: dict[str, Any] = {}  # checked by the config's validate()
    for p in params:
        if p.py_type is tuple:
            # an empty list has no ROS type: declare the type, unset stays the default
            default = (list(p.default) if isinstance(p.default, tuple) and p.default
                       else Parameter.Type.STRING_ARRAY)
            node.declare_parameter(p.name, default, descriptor(p))
            try:
                values[p.name] = tuple(node.get_parameter(p.name).value)
            except ParameterUninitializedException:
                values[p.name] = p.default
        else:
            values[p.name] = node.declare_parameter(p.name, p.default, descriptor(p)).value
    return values


def qos_profile(qos: Qos, depth: int | None = None) -> QoSProfile:
    """The rclpy profile of a :class:`eva_ros.topics.Qos` (keep_last; ``depth`` replaces
    its depth when given)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=qos.depth if depth is None else depth,
        reliability=ReliabilityPolicy.RELIABLE if qos.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if qos.transient_local
                    else DurabilityPolicy.VOLATILE))
