"""Crafted and damaged model files given to the real commands: ``predictor --model FILE``,
``eva_ros export`` and ``eva_ros model-info`` each end with one line naming the problem,
exit code 2, no traceback (they crashed with a traceback, exit 1, or loaded a graph that
predicts other values than its checkpoint)."""

from __future__ import annotations

import subprocess

import pytest
from bad_model_files import (
    huge_config,
    metadata_of_another_model,
    nan_weights,
    shipped_pair,
    zero_largest_weight,
)
from ros_helpers import PY, ROOT


def run(module, *args):
    return subprocess.run([PY, '-m', module, *map(str, args)], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def one_line_error(out, prog, want):
    """Exit 2, no traceback, and exactly one line from ``prog`` (saying ``want``); returns
    that line."""
    assert out.returncode == 2, out.stderr
    assert 'Traceback' not in out.stderr
    lines = [line for line in out.stderr.splitlines() if line.startswith(f'{prog}: ')]
    assert len(lines) == 1 and want in lines[0], out.stderr
    return lines[0]


@pytest.fixture(scope='module')
def bad_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp('bad_models')
    (folder / 'tampered').mkdir()
    tampered = shipped_pair(folder / 'tampered')
    zero_largest_weight(tampered.with_suffix('.onnx'))
    return {
        'other metadata': (metadata_of_another_model(folder),
                           "has input events of shape ['batch', 1, 80, 80], its metadata "
                           '(evs-25Hz) says (batch, 2, 80, 80)'),
        'huge config': (huge_config(folder), 'has an invalid config: hidden 1099511627776 is '
                                             'out of range [1, 65536]'),
        'nan weights': (nan_weights(folder)[0], 'has non-finite weights: '),
        'tampered sibling': (tampered, 'but differs from them by '),
    }


@pytest.mark.parametrize('case', ['other metadata', 'huge config', 'nan weights',
                                  'tampered sibling'])
def test_predictor_refuses_a_bad_model_in_one_line_exit_2(bad_files, case):
    path, want = bad_files[case]
    out = run('eva_ros.nodes.predictor', '--model', path, '--backend', 'onnxruntime')
    assert str(path) in one_line_error(out, 'predictor: error', want)


@pytest.mark.parametrize('case', ['huge config', 'nan weights'])
@pytest.mark.parametrize('command', ['export', 'model-info'])
def test_export_and_model_info_refuse_a_bad_checkpoint_in_one_line_exit_2(bad_files, case,
                                                                           command):
    path, want = bad_files[case]
    out = run('eva_ros.cli', command, path)
    assert str(path) in one_line_error(out, f'eva_ros {command}', want)
    assert not path.with_suffix('.onnx').exists()
