"""ONNX export vs torch (max abs diff < 1e-4) and the inference backends."""

import dataclasses
import sys
from unittest import mock

import numpy as np
import pytest
import torch

from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.models import backend as backend_mod
from eva_ros.models.backend import load_backend
from eva_ros.models.build import build_model
from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
from eva_ros.models.config import ModelConfig, TargetNorm
from eva_ros.models.export import CHECK_ATOL, check_export, export_onnx, main
from eva_ros.models.nets import Denormalised

TINY = {'channels': (4, 4, 4, 4, 4, 4), 'hidden': 8}
NORM = TargetNorm(low=(-1.2, -0.8, 0.0), high=(1.2, 1.6, 1.5))


def _save(tmp_path, name='m', trained_bn=True, **cfg):
    torch.manual_seed(len(name))
    config = ModelConfig(**cfg)
    model = build_model(config)
    if trained_bn:  # non-trivial batch-norm statistics, as after training
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
    return save_checkpoint(tmp_path / f'{name}.pt', model, config, NORM)


def _inputs(cfg, rng, batch=None):
    shape = (lambda n: cfg.input_shape(n)) if batch is None else \
        (lambda n: (batch, *cfg.input_shape(n)))
    return {n: rng.uniform(-1, 1, shape(n)).astype(np.float32) for n in cfg.input_names}


@pytest.mark.parametrize('modality', ['evs', 'rgb', 'fusion'])
def test_paper_models_export_within_1e4(tmp_path, modality):
    ckpt = load_checkpoint(_save(tmp_path, modality=modality))
    out = export_onnx(ckpt, tmp_path / 'm.onnx')
    assert check_export(ckpt, out) < CHECK_ATOL


def test_25hz_export(tmp_path):
    ckpt = load_checkpoint(_save(tmp_path, modality='fusion', windows_stacked=2, **TINY))
    assert check_export(ckpt, export_onnx(ckpt, tmp_path / 'm.onnx')) < CHECK_ATOL


@pytest.mark.parametrize('which', ['onnxruntime', 'torch', 'auto'])
def test_backends_agree_with_torch_in_metres_and_seconds(tmp_path, rng, which):
    path = _save(tmp_path, modality='fusion', **TINY)
    model = Denormalised(load_checkpoint(path).build(), NORM).eval()
    feeds = _inputs(ModelConfig(modality='fusion', **TINY), rng)
    with torch.no_grad():
        want = model(*(torch.from_numpy(feeds[n])[None] for n in ('events', 'rgb')))[0]
    with load_backend(path, backend=which) as pred:
        if which == 'auto':  # a graph runtime, chosen by the probe, maybe at bf16
            assert pred.backend == 'onnxruntime' or pred.backend.startswith('openvino-')
        else:
            assert pred.backend == which
        atol = 1e-5 if pred.precision == 'f32' else backend_mod.PRECISION_TOL
        got = pred.predict(events=feeds['events'], rgb=feeds['rgb'])
        assert isinstance(got, tuple) and all(isinstance(v, float) for v in got)
        np.testing.assert_allclose(got, want.numpy(), atol=atol)
        # a second call with other inputs gives other outputs (buffers really refreshed);
        # at bf16 this untrained net's outputs move by less than its resolution (3e-6)
        again = pred.predict(events=-feeds['events'], rgb=feeds['rgb'])
        assert again != got or pred.precision != 'f32'
        batch = pred.predict_batch(events=np.stack([feeds['events']] * 2),
                                   rgb=np.stack([feeds['rgb']] * 2))
        np.testing.assert_allclose(batch, np.stack([want.numpy()] * 2), atol=atol)


def test_sibling_onnx_is_used_and_checked(tmp_path, rng):
    path = _save(tmp_path, **TINY)
    export_onnx(load_checkpoint(path), path.with_suffix('.onnx'))
    pred = load_backend(path, 'onnxruntime')  # one runtime for both: equal to the bit
    assert pred.source.endswith('m.onnx') and pred.backend == 'onnxruntime'
    direct = load_backend(path.with_suffix('.onnx'), 'onnxruntime')
    x = _inputs(pred.config, rng)['events']
    assert pred.predict(events=x) == direct.predict(events=x)
    _save(tmp_path, name='m', trained_bn=False, dropout=0.1, **TINY)  # other weights
    with pytest.raises(ModelLoadError, match='was exported from other weights'):
        load_backend(path)


def test_float16_and_batched_single_inputs_are_accepted(tmp_path, rng):
    pred = load_backend(_save(tmp_path, **TINY))
    x = _inputs(pred.config, rng)['events']
    a = pred.predict(events=x)
    np.testing.assert_allclose(pred.predict(events=x[None]), a, atol=1e-6)
    np.testing.assert_allclose(pred.predict(events=x.astype(np.float16)), a, atol=1e-2)


def test_input_errors(tmp_path):
    pred = load_backend(_save(tmp_path, modality='fusion', **TINY))
    ev, rgb = np.zeros((1, 80, 80), np.float32), np.zeros((3, 80, 80), np.float32)
    with pytest.raises(ConfigError, match=r'fusion-50Hz model needs rgb of shape \(3, 80, 80\), '
                       'got None'):
        pred.predict(events=ev)
    with pytest.raises(ConfigError, match=r'needs events of shape \(1, 80, 80\), '
                       r'got \(2, 80, 80\)'):
        pred.predict(events=np.zeros((2, 80, 80), np.float32), rgb=rgb)
    with pytest.raises(ConfigError, match=r'needs events of shape \(B, 1, 80, 80\), got None'):
        pred.predict_batch(rgb=rgb[None])


def test_backend_errors(tmp_path, monkeypatch):
    path = _save(tmp_path, **TINY)
    with pytest.raises(ConfigError, match="unknown backend 'tensorrt'"):
        load_backend(path, backend='tensorrt')
    with pytest.raises(ConfigError, match='threads must be >= 1, got 0'):
        load_backend(path, threads=0)
    with pytest.raises(ModelLoadError, match="checkpoint '.*missing.pt' does not exist"):
        load_backend(tmp_path / 'missing.pt')
    with pytest.raises(ModelLoadError, match="ONNX file '.*missing.onnx' does not exist"):
        load_backend(tmp_path / 'missing.onnx')
    with pytest.raises(ModelLoadError, match="has modality='evs', expected 'rgb'"):
        load_backend(path, expect={'modality': 'rgb'})
    onnx_path = export_onnx(load_checkpoint(path), tmp_path / 'e.onnx')
    with pytest.raises(ModelLoadError, match="ONNX file .* has windows_stacked=1, expected 2"):
        load_backend(onnx_path, expect={'windows_stacked': 2})
    (tmp_path / 'junk.onnx').write_bytes(b'not a model')
    with pytest.raises(ModelLoadError, match='is corrupt or not ONNX'):
        load_backend(tmp_path / 'junk.onnx')


def test_onnx_without_eva_metadata(tmp_path):
    import onnx

    out = export_onnx(load_checkpoint(_save(tmp_path, **TINY)), tmp_path / 'e.onnx')
    proto = onnx.load(out)
    del proto.metadata_props[:]
    onnx.save(proto, out)
    with pytest.raises(ModelLoadError, match='has no eva_ros metadata'):
        load_backend(out)


def test_without_onnxruntime(tmp_path, monkeypatch):
    path = _save(tmp_path, **TINY)
    monkeypatch.setitem(sys.modules, 'onnxruntime', None)  # import now raises ImportError
    monkeypatch.setitem(sys.modules, 'openvino', None)  # no graph runtime at all
    assert not backend_mod.onnxruntime_available()
    with pytest.raises(ModelLoadError, match="backend 'onnxruntime' requested but onnxruntime "
                       'is not installed'):
        load_backend(path, backend='onnxruntime')
    assert load_backend(path).backend == 'torch'  # auto falls back
    onnx_path = tmp_path / 'x.onnx'
    onnx_path.write_bytes(b'')
    with pytest.raises(ModelLoadError, match='is an ONNX file: it needs onnxruntime'):
        load_backend(onnx_path)
    with pytest.raises(ModelLoadError, match='checking an ONNX export needs onnxruntime'):
        check_export(load_checkpoint(path), b'')


def test_export_command(tmp_path, capsys):
    path = _save(tmp_path, **TINY)
    assert main([str(path)]) == 0
    assert 'max abs diff vs torch' in capsys.readouterr().out
    assert load_backend(path.with_suffix('.onnx')).name == 'evs-50Hz'
    assert main([str(tmp_path / 'nope.pt')]) == 2
    assert 'does not exist' in capsys.readouterr().err


def _wrong_graph(kind):
    """An export_bytes that writes a wrong graph for the checkpoint it is given: one of
    other weights, or one whose output is NaN (an exporter bug the check must catch)."""
    from eva_ros.models import export

    real = export.export_bytes

    def wrong(ckpt, opset=export.OPSET):
        state = {k: v.clone() for k, v in ckpt.state_dict.items()}
        bias = [k for k in state if k.endswith('.bias')][-1]  # the output layer's
        state[bias] += float('nan') if kind == 'nan' else 0.5
        other = dataclasses.replace(ckpt, state_dict=state)
        with mock.patch.object(export, 'check_finite', lambda *a: None):
            return real(other, opset)

    return wrong


@pytest.mark.parametrize('kind', ['other weights', 'nan'])
def test_export_command_exits_1_and_writes_nothing_when_onnx_differs_from_torch(
        tmp_path, capsys, monkeypatch, kind):
    from eva_ros.models import export

    path = _save(tmp_path, **TINY)
    monkeypatch.setattr(export, 'export_bytes', _wrong_graph(kind))
    assert main([str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith('eva_ros export: ONNX differs from torch by '), err
    diff = float(err.split(' by ')[1].split()[0])
    assert np.isnan(diff) if kind == 'nan' else diff > 0.1
    assert err.endswith(f'(limit 1e-04); {path.with_suffix(".onnx")} not written\n')
    assert not path.with_suffix('.onnx').exists()
    assert main([str(path), '--no-check']) == 0  # asked not to check: written as it is
    assert path.with_suffix('.onnx').exists()
