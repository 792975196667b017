"""int8 ONNX export: an integer graph, loadable by the predictor backend, close to float."""

from pathlib import Path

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



# -- the gate: a trained net (the shipped one), compared on windows it was not calibrated on
BAGS = Path(__file__).resolve().parents[2] / 'bags'


def bag_windows(cfg: ModelConfig, name: str) -> dict[str, np.ndarray]:
    """{input name: (N, C, 80, 80)} of every window of a bundled bag, as the predictor
    makes them (EventInput over the recorded messages, in order)."""
    from ros_helpers import bag_windows as windows_of

    from eva_ros.runtime.engine import input_configs
    from eva_ros.stream.input import EventInput, InputParams

    events_cfg, image_cfg = input_configs(cfg)
    inp = EventInput(events_cfg, image_cfg, InputParams(use_images=cfg.uses_rgb))
    windows = windows_of(BAGS / name, inp)
    out = {'events': np.stack([w.frame for w in windows])}
    if cfg.uses_rgb:
        out['rgb'] = np.stack([w.rgb for w in windows])
    return out


def joined(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


@pytest.mark.parametrize(('model', 'calibrate_on', 'held_out'), [
    # as `eva_ros int8` without --calib: synthetic frames; judged on the three throws
    ('evs', None, ('throw_000', 'throw_001', 'throw_002')),
    # calibrated on one throw's windows (events and camera frames), judged on the others
    ('fusion', 'throw_000', ('throw_001', 'throw_002')),
])
def test_int8_of_a_trained_model_is_close_to_float_on_held_out_windows(model, calibrate_on,
                                                                       held_out, tmp_path):
    """On real windows it was not calibrated on, the int8 graph of a shipped (trained)
    model stays within 3 cm and 30 ms of the float graph everywhere, 1.5 cm and 15 ms on
    average (measured: 1.6 cm / 18 ms max, 0.8 cm / 8 ms mean), while the float outputs
    themselves vary over those windows several times more than that."""
    from eva_ros.runtime.engine import resolve_model

    ckpt = load_checkpoint(resolve_model(model).with_suffix('.pt'))
    cfg = ckpt.config
    calib = (int8.synthetic_event_frames(64, seed=0) if calibrate_on is None
             else bag_windows(cfg, calibrate_on))
    held = joined([bag_windows(cfg, name) for name in held_out])
    assert len(held['events']) >= 26
    data = int8.quantize_int8(ckpt, calib)
    float_graph = export_bytes(ckpt)
    diff = int8.compare_outputs(float_graph, data, held)
    print(f'{model} int8 vs float on {len(held["events"])} held-out windows: '
          f'{ {k: round(v, 4) for k, v in diff.items() if not k[-1].isdigit()} }')
    assert diff['max_yz_m'] < 0.03 and diff['max_ttc_s'] < 0.03
    assert diff['mean_yz_m'] < 0.015 and diff['mean_ttc_s'] < 0.015
    with load_backend(write_atomic(float_graph, tmp_path / 'f.onnx')) as pred:
        spread = pred.predict_batch(**held).std(axis=0)
    assert spread[:2].mean() > 3 * diff['mean_yz_m'] and spread[2] > 3 * diff['mean_ttc_s']
