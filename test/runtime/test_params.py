"""Parameter declarations without ROS: the words, the checks, the command line."""

from __future__ import annotations

import argparse
import dataclasses
import doctest
import typing

import pytest

import eva_ros.runtime.params as params_module
from eva_ros.errors import ConfigError
from eva_ros.runtime.engine import PredictorConfig
from eva_ros.runtime.params import add_options, declarations, given_options, param
from eva_ros.runtime.player import ReplayConfig


def by_name(cls):
    return {p.name: p for p in declarations(cls)}


PRED = by_name(PredictorConfig)
REPLAY = by_name(ReplayConfig)


def test_module_example_runs():
    assert doctest.testmod(params_module).failed == 0


def test_constraints_in_words():
    assert PRED['threads'].constraint() == 'in [1, 64]'
    assert PRED['window_ms'].constraint() == "0 (the model's) or in [1, 1000] ms"
    assert PRED['backend'].constraint() == ('one of auto, onnxruntime, openvino, openvino-f32, '
                                            'torch')
    assert PRED['drone_frame'].constraint() == ''
    assert REPLAY['clock_hz'].constraint() == 'in [0, 10000] Hz (0 = no /clock)'
    assert REPLAY['start_offset'].constraint() == '>= 0 s'
    assert REPLAY['late_ms'].constraint() == 'in [0.001, 1000000] ms'
    # the descriptor's range: widened to a special value outside the range
    assert PRED['window_ms'].bounds == (0.0, 1000.0) and PRED['window_ms'].has_gap
    assert REPLAY['clock_hz'].bounds == (0.0, 10_000.0) and not REPLAY['clock_hz'].has_gap
    assert REPLAY['start_offset'].bounds == (0.0, None)


def test_help_lines():
    assert PRED['threads'].help() == 'inference threads; in [1, 64] (default 1)'
    assert PRED['image_wait_ms'].help() == ('how long past its end a window waits for its '
                                            'frame (image_pairing wait); in [0, 10000] ms '
                                            '(default 30.0 ms)')
    assert PRED['publish_marker'].help() == 'publish ~/marker for RViz (default False)'
    assert REPLAY['exclude'].help().endswith('(default none)')
    assert PRED['image_wait_ms'].summary() == ('how long past its end a window waits for its '
                                               'frame (image_pairing wait) (ms)')


@pytest.mark.parametrize('decl, value, message', [
    (PRED['threads'], 0, r'^threads must be in \[1, 64\], got 0$'),
    (PRED['threads'], 1.5, '^threads must be an integer, got 1.5$'),
    (PRED['threads'], True, '^threads must be an integer, got True$'),
    (PRED['window_ms'], 0.5, r"^window_ms must be 0 \(the model's\) or in \[1, 1000\] ms, "
                             'got 0.5$'),
    (PRED['window_ms'], float('nan'), '^window_ms must be .* got nan$'),
    (PRED['backend'], 'tensorrt', r"^unknown backend 'tensorrt'; expected one of \('auto', "),
    (PRED['publish_marker'], 1, '^publish_marker must be true or false, got 1$'),
    (PRED['model'], 3, '^model must be a string, got 3$'),
    (REPLAY['start_offset'], float('inf'), '^start_offset must be >= 0 s, got inf$'),
    (REPLAY['topics'], ['/a'], r"^topics must be a tuple of strings, got \['/a'\]$"),
    (REPLAY['clock_hz'], 10_000.5, r'^clock_hz must be in \[0, 10000\] Hz \(0 = no /clock\), '
                                   'got 10000.5$'),
])
def test_check_names_the_parameter_and_the_value(decl, value, message):
    with pytest.raises(ConfigError, match=message):
        decl.check(value)


def test_check_accepts_bounds_special_values_and_ints_for_floats():
    for decl, value in ((PRED['threads'], 64), (PRED['window_ms'], 0), (PRED['window_ms'], 1),
                        (PRED['windows_stacked'], 0), (REPLAY['rate'], 0.001),
                        (REPLAY['start_offset'], 1e12), (REPLAY['topics'], ('/a', '/b*'))):
        decl.check(value)


def test_configs_are_validated_from_their_declarations():
    with pytest.raises(ConfigError, match=r'^image_queue must be in \[1, 1000\], got 1001$'):
        PredictorConfig(image_queue=1001).validate()
    with pytest.raises(ConfigError, match=r'late_ms must be in \[0.001, 1000000\] ms, got 0'):
        ReplayConfig(bag='b', late_ms=0.0).validate()
    # cross-field checks stay in validate()
    with pytest.raises(ConfigError, match='stream_timeout_ms 200 must be less than'):
        PredictorConfig(stream_timeout_ms=200.0).validate()


@pytest.mark.parametrize('cls', [PredictorConfig, ReplayConfig])
def test_every_field_is_declared_with_its_annotated_type_and_default(cls):
    hints = typing.get_type_hints(cls)
    defaults = cls()
    for decl in declarations(cls):
        assert (typing.get_origin(hints[decl.name]) or hints[decl.name]) is decl.py_type
        assert getattr(defaults, decl.name) == decl.default
        assert decl.description
        assert decl.py_type not in (int, float) or decl.bounds != (None, None)


def test_declarations_refuse_what_is_not_one():
    with pytest.raises(TypeError, match=r'parameter default: default must be in \[1, 3\], got 0'):
        param(0, 'n', min=1, max=3)
    with pytest.raises(TypeError, match='is not a bool, int, float, str or tuple'):
        param([], 'a list')

    @dataclasses.dataclass(frozen=True)
    class Loose:
        n: int = 1

    with pytest.raises(TypeError, match=r'Loose.n is not declared with param\(\)'):
        declarations(Loose)


@dataclasses.dataclass(frozen=True)
class Options:
    path: str = param('', 'a file')
    threads: int = param(1, 'threads', min=1, max=4)
    wait_ms: float = param(1.5, 'wait, 100% of it', unit='ms', min=0.0, max=10.0)
    verbose: bool = param(False, 'say more')
    topics: tuple[str, ...] = param((), 'topics')


def test_command_line_from_the_declarations():
    parser = argparse.ArgumentParser()
    add_options(parser, declarations(Options), positional=['path'])
    decls = declarations(Options)
    assert given_options(parser.parse_args([]), decls) == {}
    ns = parser.parse_args(['f.txt', '--threads', '2', '--wait-ms', '3', '--no-verbose',
                            '--topics', '/a', '/b'])
    assert given_options(ns, decls) == {'path': 'f.txt', 'threads': 2, 'wait_ms': 3.0,
                                        'verbose': False, 'topics': ('/a', '/b')}
    text = ' '.join(parser.format_help().split())
    assert '--wait-ms MS wait, 100% of it; in [0, 10] ms (default 1.5 ms)' in text
    assert '--verbose, --no-verbose say more (default False)' in text
