#!/usr/bin/env python3
"""Write config/predictor.yaml, the predictor's parameters file, from their declarations.

Every parameter of ``PredictorConfig`` (eva_ros/runtime/engine.py, one ``param(...)``
each) at its default, with a one-line comment (what it does, its unit and allowed
values), in the ROS 2 params-file format that ``--ros-args --params-file`` and launch
files read. The file is generated, never edited: change a declaration, then run

    .venv/bin/python tools/write_params_yaml.py            # rewrite config/predictor.yaml
    .venv/bin/python tools/write_params_yaml.py --check    # exit 1 if it is out of date

(test/nodes/test_params_file.py fails while the shipped file and the declarations differ).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable
from pathlib import Path

from eva_ros.models.checkpoint import atomic_write
from eva_ros.runtime.engine import PredictorConfig
from eva_ros.runtime.params import Param, Value, declarations

ROOT = Path(__file__).resolve().parents[1]
PREDICTOR_YAML = ROOT / 'config' / 'predictor.yaml'

HEADER = """\
# Parameters of the eva_ros predictor, each at its default, with what it does.
# Generated from the declarations (PredictorConfig, eva_ros/runtime/engine.py) by
# tools/write_params_yaml.py: edit those and rerun it, not this file. Copy it to change it:
#   ros2 run eva_ros predictor --ros-args --params-file my_predictor.yaml
#   ros2 launch eva_ros predictor.launch.py params_file:=my_predictor.yaml
# '/**' matches the node under any name and namespace. use_sim_time, rclpy's own
# parameter, is not here: the launch files set it (use_sim_time:=true).
"""


def yaml_value(value: Value) -> str:
    """``value`` as the params-file parser types it: true/false, an integer, a number with
    a point or an exponent (a double), a double-quoted string, a list of strings.

    Raises:
        ValueError: an empty list (it has no ROS type; write no line for it instead).
    """
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # always has '.' or 'e': read back as a double, bit for bit
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a YAML double-quoted scalar
    if not value:
        raise ValueError('an empty list has no ROS parameter type')
    return '[' + ', '.join(json.dumps(v) for v in value) + ']'


def comment(p: Param) -> str:
    """The one line above a parameter: description; allowed values (with the unit)."""
    allowed = p.constraint()
    return f'{p.description}; {allowed}' if allowed else p.summary()


def params_yaml(params: Iterable[Param]) -> str:
    """The params file of a node with these parameters, each at its default."""
    lines = [HEADER.rstrip('\n'), '/**:', '  ros__parameters:']
    for p in params:
        lines.append(f'    # {comment(p)}')
        if isinstance(p.default, tuple) and not p.default:
            lines.append(f'    # {p.name}: []  (unset by default; give it one string or more)')
        else:
            lines.append(f'    {p.name}: {yaml_value(p.default)}')
    return '\n'.join(lines) + '\n'


def predictor_yaml() -> str:
    """config/predictor.yaml as the declarations give it."""
    return params_yaml(declarations(PredictorConfig))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--check', action='store_true',
                    help='write nothing; exit 1 if the file differs from the declarations')
    ap.add_argument('--out', type=Path, default=PREDICTOR_YAML,
                    help='where to write (default config/predictor.yaml)')
    args = ap.parse_args(argv)
    text = predictor_yaml()
    if args.check:
        current = args.out.read_text() if args.out.exists() else ''
        if current != text:
            print(f'{args.out} is out of date: run tools/write_params_yaml.py', file=sys.stderr)
            return 1
        return 0
    atomic_write(args.out, lambda f: f.write(text.encode()))
    print(f'wrote {args.out} ({len(declarations(PredictorConfig))} parameters)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
