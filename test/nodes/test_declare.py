"""Each node parameter's ROS descriptor, --help text and validation agree (all three are
made from one declaration); the topics' QoS become the profiles the nodes use."""

from __future__ import annotations

import dataclasses

import pytest

from eva_ros.errors import ConfigError
from eva_ros.runtime.engine import PredictorConfig
from eva_ros.runtime.player import ReplayConfig

# (node module, a valid config to vary one field of)
NODES = {'predictor': PredictorConfig(), 'replayer': ReplayConfig(bag='b')}


def _outside(decl):
    """Values just outside the declared bounds (beyond rclpy's relative edge tolerance);
    infinities past an open side."""
    out = []
    for end, sign in zip(decl.bounds, (-1, +1)):
        if end is not None:
            step = 1 if decl.py_type is int else max(1e-3, abs(end) * 1e-3)
            out.append(decl.py_type(end + sign * step))
        elif decl.py_type is float:
            out.append(sign * float('inf'))
    return out


def _node_module(name):
    import importlib

    return importlib.import_module(f'eva_ros.nodes.{name}')


def _declared(decls, values):
    """{name: declared value, or the ParameterException} from a real rclpy Node given
    ``values`` as overrides (the path of ``--ros-args -p`` and of the options)."""
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.node import Node

    from eva_ros.nodes.declare import declare_parameters, overrides

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = Node('declare_check', context=context, parameter_overrides=overrides(values),
                    start_parameter_services=False, enable_rosout=False)
        out = {}
        for decl in decls:
            if decl.name not in values:
                continue
            try:
                out[decl.name] = declare_parameters(node, [decl])[decl.name]
            except ParameterException as exc:
                out[decl.name] = exc
        node.destroy_node()
        return out
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.parametrize('node', sorted(NODES))
def test_descriptor_help_and_validation_agree(node):
    from rclpy.exceptions import ParameterException

    from eva_ros.nodes.declare import descriptor

    module = _node_module(node)
    base = NODES[node]
    decls = module.PARAMS
    assert [d.name for d in decls] == [f.name for f in dataclasses.fields(base)]
    text = ' '.join(module.build_parser().format_help().split())
    inside, outside = {}, ({}, {})  # lower end; (below it, above the upper end)
    for decl in decls:
        # --help: every parameter, its allowed values and its default
        assert (decl.name if decl.name == 'bag' else decl.flag) in text
        assert decl.constraint() in text and f'(default {decl.default_text()})' in text
        # the descriptor: read-only, the declared description and range
        d = descriptor(decl)
        assert d.read_only and d.description == decl.summary()
        lo, hi = decl.bounds
        ranges = list(d.floating_point_range) + list(d.integer_range)
        if lo is None and hi is None:
            assert not ranges
        else:
            (r,) = ranges
            assert r.from_value == lo and (hi is None or r.to_value == hi)
            assert (r.to_value > 1e300) == (hi is None)
            inside[decl.name] = decl.py_type(lo)
        if decl.choices or decl.has_gap:  # what a range cannot say is said in words
            assert d.additional_constraints == decl.constraint()
        if decl.has_gap and decl.py_type is float:  # e.g. window_ms 0.5: inside the
            value = (decl.special[0] + decl.min) / 2  # descriptor's range, yet refused
            with pytest.raises(ConfigError, match=f'^{decl.name} must be .*, got {value!r}$'):
                dataclasses.replace(base, **{decl.name: value}).validate()
        # validation: a value just outside is refused, naming the parameter and the value
        for side, value in zip(outside, _outside(decl)):
            with pytest.raises(ConfigError, match=f'^{decl.name} must be .*, got {value!r}$'):
                dataclasses.replace(base, **{decl.name: value}).validate()
            side[decl.name] = value
        if decl.choices:
            with pytest.raises(ConfigError, match=f"^unknown {decl.name} 'nope'"):
                dataclasses.replace(base, **{decl.name: 'nope'}).validate()
        decl.check(decl.default)
    # ... and so is it by the descriptor (rclpy refuses it at declaration), the lower end
    # itself being accepted by both
    for side in outside:
        refused = _declared(decls, side)
        assert sorted(refused) == sorted(side)
        assert all(isinstance(v, ParameterException) for v in refused.values()), refused
    lows = {name: (-1.0 if v == float('-inf') else v) for name, v in inside.items()}
    accepted = _declared(decls, lows)
    for decl in decls:
        if decl.name in lows:
            assert accepted[decl.name] == lows[decl.name]
            decl.check(lows[decl.name])


@pytest.mark.parametrize('node', sorted(NODES))
def test_parameters_read_back_into_the_config(node):
    """Declared with nothing given, every parameter reads back as its default (string
    arrays unset included); given values come back typed as the dataclass wants."""
    decls = _node_module(node).PARAMS
    base = NODES[node]
    given = {'bag': 'b'} if node == 'replayer' else {}
    values = _declared(decls, {**given, **{d.name: d.default for d in decls if d.default != ()
                                           and d.name not in given}})
    values.update((d.name, ()) for d in decls if d.default == ())
    assert type(base)(**values).validate() == base
    if node == 'replayer':
        got = _declared(decls, {'topics': ('/a', '/b'), 'rate': 2.0})
        assert got == {'topics': ('/a', '/b'), 'rate': 2.0}


def test_topic_qos_becomes_the_profile():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    from eva_ros.nodes.declare import qos_profile
    from eva_ros.topics import CLOCK, COLLISION_POINT, EVENTS, SCENARIO

    events = qos_profile(EVENTS.qos, depth=7)
    assert (events.reliability, events.depth, events.history, events.durability) == (
        ReliabilityPolicy.BEST_EFFORT, 7, HistoryPolicy.KEEP_LAST, DurabilityPolicy.VOLATILE)
    out = qos_profile(COLLISION_POINT.qos)
    assert (out.reliability, out.depth) == (ReliabilityPolicy.RELIABLE, 10)
    clock = qos_profile(CLOCK.qos)
    assert (clock.reliability, clock.depth) == (ReliabilityPolicy.BEST_EFFORT, 1)
    assert qos_profile(SCENARIO.qos).durability == DurabilityPolicy.TRANSIENT_LOCAL
