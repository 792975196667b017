"""The shipped parameters file (config/predictor.yaml): generated from the declarations
and never stale, read by rcl into a real predictor process (real DDS, the session's
domain) whose parameters then hold its values; a missing or broken ``--params-file``
is one line on stderr and exit code 2 for both nodes."""

from __future__ import annotations

import subprocess

import pytest
from ros_helpers import PY, ROOT, probe, spawn
from script_helpers import loaded_script

from eva_ros.runtime.engine import PredictorConfig
from eva_ros.runtime.params import declarations

__all__ = ['probe', 'spawn']

SHIPPED = ROOT / 'config' / 'predictor.yaml'


def _tool():
    with loaded_script('tools/write_params_yaml.py') as module:
        return module


def test_the_shipped_file_is_what_the_declarations_give():
    assert SHIPPED.read_text() == _tool().predictor_yaml(), (
        'config/predictor.yaml is out of date: run .venv/bin/python tools/write_params_yaml.py')


def test_the_shipped_file_holds_every_parameter_at_its_default_with_a_comment():
    """Read back by a YAML parser (not the writer's code): one entry per declaration,
    of the declared type, at the default, and a comment line above each."""
    from ruamel.yaml import YAML

    doc = YAML(typ='safe').load(SHIPPED.read_text())
    assert list(doc) == ['/**'] and list(doc['/**']) == ['ros__parameters']
    values = doc['/**']['ros__parameters']
    decls = declarations(PredictorConfig)
    assert list(values) == [p.name for p in decls]
    for p in decls:
        assert type(values[p.name]) is p.py_type, p.name  # 20.0, not 20: a double for rcl
        assert values[p.name] == p.default, p.name
    lines = SHIPPED.read_text().splitlines()
    for p in decls:
        at = next(i for i, ln in enumerate(lines) if ln.startswith(f'    {p.name}: '))
        assert lines[at - 1].startswith('    # ') and len(lines[at - 1]) > 10, p.name


def test_the_writer_types_values_as_rcl_reads_them():
    tool = _tool()
    assert [tool.yaml_value(v) for v in (True, 3, 20.0, 1e-05, 'on', ('a', 'b'))] == [
        'true', '3', '20.0', '1e-05', '"on"', '["a", "b"]']
    with pytest.raises(ValueError, match='empty list'):
        tool.yaml_value(())


def _get_parameters(probe, node: str, names: list[str], timeout: float = 30.0) -> dict:
    """The values of ``names`` on a running node, from its get_parameters service."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    client = probe.node.create_client(GetParameters, f'/{node}/get_parameters')
    assert client.wait_for_service(timeout_sec=timeout), f'/{node}/get_parameters not up'
    future = client.call_async(GetParameters.Request(names=names))
    probe.wait(future.done, timeout, 'no answer from get_parameters')
    return {n: parameter_value_to_python(v) for n, v in zip(names, future.result().values)}


def test_a_params_file_sets_the_parameters_of_a_real_predictor(tmp_path, spawn, probe):
    """The shipped file, then a file that changes four values (the later file wins, as
    in a launch file's list): the node's parameters hold them and the engine runs with
    them (its start-up line names the model and the threads)."""
    changes = tmp_path / 'changes.yaml'
    changes.write_text('/**:\n  ros__parameters:\n    model: "evs-int8"\n    threads: 2\n'
                       '    drone_frame: "drone1/base_link"\n    max_image_age_ms: 15.0\n')
    node = spawn('eva_ros.nodes.predictor', '--ros-args', '--params-file', str(SHIPPED),
                 '--params-file', str(changes), name='predictor')
    names = ['model', 'threads', 'drone_frame', 'max_image_age_ms', 'window_ms',
             'missing_image_policy', 'use_sim_time']
    values = _get_parameters(probe, 'predictor', names)
    assert values == {'model': 'evs-int8', 'threads': 2, 'drone_frame': 'drone1/base_link',
                      'max_image_age_ms': 15.0, 'window_ms': 0.0,
                      'missing_image_policy': 'zeros', 'use_sim_time': False}
    probe.wait(lambda: '2 thread(s)' in node.stderr(), 30, 'the start-up line')
    line = next(ln for ln in node.stderr().splitlines() if '2 thread(s)' in ln)
    assert 'model evs' in line and 'evs.int8.onnx' in line, line
    assert node.stop() == 0 and 'Traceback' not in node.stderr()


@pytest.mark.parametrize('module', ['predictor', 'replayer'])
@pytest.mark.parametrize(('content', 'says'), [
    (None, 'Error opening YAML file'),                         # no such file
    ('/**:\n  ros__parameters:\n    threads: [1,\n', 'Error parsing'),  # not YAML
])
def test_a_missing_or_broken_params_file_is_one_line_and_exit_2(tmp_path, module, content,
                                                                 says):
    path = tmp_path / 'params.yaml'
    if content is not None:
        path.write_text(content)
    bag = [str(ROOT / 'bags' / 'throw_000')] if module == 'replayer' else []
    out = subprocess.run([PY, '-m', f'eva_ros.nodes.{module}', *bag, '--ros-args',
                          '--params-file', str(path)],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith(f'{module}: error: ') and str(path) in lines[0]
    assert says in lines[0] and ', at /' not in lines[0]


@pytest.mark.parametrize(('value', 'says'), [('0', 'threads'), ('2.5', 'threads')])
def test_a_bad_value_in_a_params_file_is_one_line_and_exit_2(tmp_path, value, says):
    path = tmp_path / 'params.yaml'
    path.write_text(f'/**:\n  ros__parameters:\n    threads: {value}\n')
    out = subprocess.run([PY, '-m', 'eva_ros.nodes.predictor', '--ros-args', '--params-file',
                          str(path)], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 2, out.stderr
    assert says in out.stderr and 'Traceback' not in out.stderr
