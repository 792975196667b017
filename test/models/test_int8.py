"""int8 ONNX export: an integer graph, loadable by the predictor backend, close to float."""

import numpy as np
import onnx
import pytest
import torch

from eva_ros.errors import ConfigError
from eva_ros.models import int8
from eva_ros.models.backend import load_backend
from eva_ros.models.build import build_model
from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
from eva_ros.models.config import ModelConfig, TargetNorm
from eva_ros.models.export import export_bytes, write_atomic

SMALL = ModelConfig(channels=(8, 8, 8, 8, 8, 8), hidden=16, embed=4)


@pytest.fixture(scope='module')
def ckpt(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp('int8') / 'evs.pt'
    save_checkpoint(path, build_model(SMALL).eval(), SMALL, TargetNorm())
    return load_checkpoint(path)


@pytest.fixture(scope='module')
def frames():
    return int8.synthetic_event_frames(16, seed=3)


def test_synthetic_frames_look_like_event_frames(frames):
    assert frames.shape == (16, 1, 80, 80) and frames.dtype == np.float32
    assert frames.min() >= -1 and frames.max() <= 1
    for f in frames:  # mostly empty, both polarities present
        assert 0.5 < np.mean(f == 0) < 1
        assert (f > 0).any() and (f < 0).any()


def test_int8_graph_loads_in_backend_and_matches_float(ckpt, frames, tmp_path):
    data = int8.quantize_int8(ckpt, frames, description='test frames')
    model = onnx.load_from_string(data)
    ops = {n.op_type for n in model.graph.node}
    assert {'QuantizeLinear', 'DequantizeLinear'} <= ops
    assert 'AveragePool' not in ops  # rewritten as depthwise convolutions
    weights = [t for t in model.graph.initializer if t.data_type == onnx.TensorProto.INT8]
    assert len(weights) >= 5  # convs 2..6 and the two hidden linears hold int8 weights
    meta = {p.key: p.value for p in model.metadata_props}
    assert 'int8 static QDQ' in meta['eva_ros.quantization']
    assert meta['eva_ros.weights_sha256'] == ckpt.weights_sha256
    path = write_atomic(data, tmp_path / 'evs.int8.onnx')
    with load_backend(path, 'onnxruntime') as pred:
        assert pred.config == SMALL
        got = pred.predict_batch(events=frames)
    diff = int8.compare_outputs(export_bytes(ckpt), data, frames)
    assert diff['max_yz_m'] < 0.02 and diff['max_ttc_s'] < 0.02
    assert np.isfinite(got).all()


def test_pools_to_depthwise_is_exact(ckpt, frames):
    import onnxruntime as ort

    plain = onnx.load_from_string(export_bytes(ckpt))
    rewritten = int8.pools_to_depthwise(onnx.load_from_string(export_bytes(ckpt)))
    assert sum(n.op_type == 'AveragePool' for n in plain.graph.node) == 4
    assert not any(n.op_type == 'AveragePool' for n in rewritten.graph.node)
    outs = [ort.InferenceSession(m.SerializeToString(), providers=['CPUExecutionProvider'])
            .run(None, {'events': frames})[0] for m in (plain, rewritten)]
    np.testing.assert_allclose(outs[0], outs[1], atol=1e-5)


def test_calibration_frames_from_npy(tmp_path, frames):
    path = tmp_path / 'frames.npy'
    np.save(path, frames[:, 0].astype(np.float16))
    got, what = int8.calibration_frames(path, SMALL, n=4)
    assert got.shape == (4, 1, 80, 80) and got.dtype == np.float32
    assert what == '4 frames of frames.npy'
    np.save(path, frames[:, :, :40])
    with pytest.raises(ConfigError, match=r'have shape \(16, 1, 40, 80\); expected \(N, 1, 80, '):
        int8.calibration_frames(path, SMALL)
    path.write_bytes(b'not numpy')
    with pytest.raises(ConfigError, match='cannot read calibration frames'):
        int8.calibration_frames(path, SMALL)
    got, what = int8.calibration_frames(None, SMALL, n=3, seed=3)
    np.testing.assert_array_equal(got, frames[:3])
    assert what == '3 synthetic ball frames'


def test_errors(ckpt, frames):
    with pytest.raises(ConfigError, match="unknown int8 format 'int4'"):
        int8.quantize_int8(ckpt, frames, fmt='int4')
    with pytest.raises(ConfigError, match='needs at least one frame, got none'):
        int8.quantize_int8(ckpt, frames[:0])


def test_fusion_model_int8_both_branches_attention_float(tmp_path, frames):
    torch.manual_seed(1)
    cfg = ModelConfig(modality='fusion', channels=(4,) * 6, hidden=8, embed=4)
    save_checkpoint(tmp_path / 'f.pt', build_model(cfg).eval(), cfg, TargetNorm())
    fusion = load_checkpoint(tmp_path / 'f.pt')
    with pytest.raises(ConfigError, match=r"fusion-50Hz needs inputs \['events', 'rgb'\], "
                                          r"got \['events'\]"):
        int8.quantize_int8(fusion, frames)
    rgb = np.random.default_rng(4).uniform(-1, 1, (len(frames), 3, 80, 80)).astype(np.float32)
    inputs = {'events': frames, 'rgb': rgb}
    data = int8.quantize_int8(fusion, inputs, description='test frames')
    model = onnx.load_from_string(data)
    quantized = {n.input[0] for n in model.graph.node if n.op_type == 'DequantizeLinear'}
    for node in model.graph.node:
        if node.op_type in ('MatMul', 'Softmax'):  # the attention stays float
            assert not set(node.input) & quantized, node.name
    first_convs = [n for n in model.graph.node if n.op_type == 'Conv' and
                   n.input[0] in ('events', 'rgb')]
    assert len(first_convs) == 2  # each branch's first conv reads its float input directly
    convs_int8 = [n for n in model.graph.node if n.op_type == 'Conv' and
                  any(i.endswith('_DequantizeLinear_Output') for i in n.input[:1])]
    assert len(convs_int8) >= 8  # the rest of both branches in int8
    diff = int8.compare_outputs(export_bytes(fusion), data, inputs)
    assert diff['max_yz_m'] < 0.05 and diff['max_ttc_s'] < 0.05

