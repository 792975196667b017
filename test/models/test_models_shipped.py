"""The shipped checkpoints: strict loading, matching ONNX siblings, same numbers."""

from pathlib import Path

import numpy as np
import pytest

from eva_ros.models.backend import load_backend
from eva_ros.models.checkpoint import load_checkpoint

SHIPPED = Path(__file__).resolve().parents[2] / 'eva_ros' / 'models' / 'shipped'


@pytest.mark.parametrize('name', ['evs', 'rgb', 'fusion'])
def test_shipped_model_loads_and_its_onnx_agrees(name, rng):
    ckpt = load_checkpoint(SHIPPED / f'{name}.pt', expect={'modality': name, 'windows_stacked': 1})
    assert ckpt.data_manifest and ckpt.metrics['epochs'] >= 1
    onnx = load_backend(SHIPPED / f'{name}.pt', 'onnxruntime')
    assert onnx.backend == 'onnxruntime' and onnx.source.endswith(f'{name}.onnx')
    torch_b = load_backend(SHIPPED / f'{name}.pt', backend='torch')
    ev = rng.uniform(-1, 1, (1, 80, 80)).astype(np.float32)
    rgb = rng.uniform(-1, 1, (3, 80, 80)).astype(np.float32)
    a, b = onnx.predict(events=ev, rgb=rgb), torch_b.predict(events=ev, rgb=rgb)
    assert np.all(np.isfinite(a)) and np.abs(np.subtract(a, b)).max() < 1e-4


def test_shipped_25hz_model():
    ckpt = load_checkpoint(SHIPPED / 'evs25.pt', expect={'modality': 'evs', 'windows_stacked': 2})
    assert ckpt.config.name == 'evs-25Hz'


def test_shipped_int8_evs_is_an_integer_graph_close_to_float():
    import onnx

    from eva_ros.runtime.engine import resolve_model

    path = resolve_model('evs-int8')
    assert path.name == 'evs.int8.onnx'
    ops = {n.op_type for n in onnx.load(str(path)).graph.node}
    assert 'QuantizeLinear' in ops or 'QLinearConv' in ops
    int8 = load_backend(path)
    float_b = load_backend(SHIPPED / 'evs.pt')
    assert int8.name == float_b.name == 'evs-50Hz'
    # Sparse frames like real windows: a blob of events on an empty background.
    ev = np.zeros((1, 80, 80), np.float32)
    ev[0, 30:40, 50:60] = 0.5
    a, b = np.array(int8.predict(events=ev)), np.array(float_b.predict(events=ev))
    assert np.abs(a[:2] - b[:2]).max() < 0.05 and abs(a[2] - b[2]) < 0.05  # m, s


def test_shipped_int8_fusion_is_an_integer_graph_close_to_float():
    import onnx

    from eva_ros.runtime.engine import resolve_model

    path = resolve_model('fusion-int8')
    assert path.name == 'fusion.int8.onnx'
    nodes = onnx.load(str(path)).graph.node
    assert sum(n.op_type == 'QuantizeLinear' for n in nodes) >= 8  # both branches
    int8 = load_backend(path)
    float_b = load_backend(SHIPPED / 'fusion.pt')
    assert int8.name == float_b.name == 'fusion-50Hz'
    assert int8.config.input_names == ('events', 'rgb')
    ev = np.zeros((1, 80, 80), np.float32)
    ev[0, 30:40, 50:60] = 0.5
    rgb = np.full((3, 80, 80), -0.2, np.float32)
    rgb[:, 30:40, 50:60] = 0.6
    a, b = np.array(int8.predict(events=ev, rgb=rgb)), np.array(float_b.predict(events=ev, rgb=rgb))
    assert np.abs(a[:2] - b[:2]).max() < 0.05 and abs(a[2] - b[2]) < 0.05  # m, s
