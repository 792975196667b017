"""Model files that lie or would not fit: refused at load with one line naming them.

A sibling .onnx is checked against its checkpoint's outputs on a fixed probe, an .onnx's
input shapes against its metadata, a config's sizes before anything is built, and a
checkpoint's weights for NaN and inf (at load and at export)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from bad_model_files import (
    huge_config,
    metadata_of_another_model,
    nan_weights,
    rewrite_checkpoint,
    shipped_pair,
    tiny_checkpoint,
    zero_largest_weight,
)

from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.models.backend import load_backend
from eva_ros.models.checkpoint import load_checkpoint
from eva_ros.models.config import ModelConfig


def probe(model, seed=1):
    x = np.random.default_rng(seed).uniform(-1, 1, (1, 80, 80)).astype(np.float32)
    return np.array(model.predict(events=x))


# -- defect 5: a sibling .onnx is checked against its checkpoint ------------------------
def test_a_sibling_onnx_exported_from_the_checkpoint_is_used(tmp_path):
    pt = shipped_pair(tmp_path)
    with load_backend(pt, 'onnxruntime') as ort, load_backend(pt, 'torch') as eager:
        assert ort.backend == 'onnxruntime' and ort.source == str(pt.with_suffix('.onnx'))
        np.testing.assert_allclose(probe(ort), probe(eager), rtol=1e-4, atol=1e-5)


def test_a_sibling_onnx_whose_largest_weight_was_zeroed_is_refused(tmp_path):
    """The issue: evs.onnx with its largest weight zeroed, its metadata (and the digest
    it states) kept, was loaded for evs.pt and predicted other values than torch. The
    shipped (trained) pair: an untrained net's outputs hardly depend on its weights."""
    pt = shipped_pair(tmp_path)
    name = zero_largest_weight(pt.with_suffix('.onnx'))
    with load_backend(pt.with_suffix('.onnx'), 'onnxruntime') as alone, \
            load_backend(pt, 'torch') as eager:
        assert np.abs(probe(alone) - probe(eager)).max() > 0.05  # it does predict otherwise
    sibling = str(pt.with_suffix('.onnx'))
    with pytest.raises(ModelLoadError, match=f'{sibling!r} states the weights of {str(pt)!r} '
                                             'but differs from them by [0-9.e+-]+ on a probe '
                                             'input; re-export it with eva_ros export'):
        load_backend(pt, 'onnxruntime')
    assert name  # an initializer of the graph was zeroed
    with load_backend(pt, 'torch') as eager:  # torch does not read the sibling
        assert eager.backend == 'torch'


# -- defect 6a: an .onnx whose metadata describes another model ---------------------------
def test_onnx_whose_metadata_claims_another_model_is_refused_at_load(tmp_path):
    """25 Hz metadata on a 50 Hz graph: the input shapes differ (it failed in warm_up)."""
    path = metadata_of_another_model(tmp_path)
    with pytest.raises(ModelLoadError, match=r"ONNX file '.*evs-50Hz-claims-25Hz.onnx' has "
                                             r"input events of shape \['batch', 1, 80, 80\], "
                                             r'its metadata \(evs-25Hz\) says '
                                             r'\(batch, 2, 80, 80\)'):
        load_backend(path, 'onnxruntime')


# -- defect 6b: config sizes are bounded before anything is built -----------------------
@pytest.mark.parametrize(('field', 'value', 'message'), [
    ('hidden', 2**40, r'hidden 1099511627776 is out of range \[1, 65536\]'),
    ('embed', 10**6, r'embed 1000000 is out of range \[1, 4096\]'),
    ('channels', (4, 4, 4, 4, 4, 10**5), r'channels \(4, 4, 4, 4, 4, 100000\) must each be '
                                         r'in \[1, 4096\]'),
    ('channels', (4,) * 40, 'channels has 40 blocks, at most 16'),
    ('in_size', 10**6, r'in_size 1000000 is out of range \[1, 1024\]'),
    ('event_width', 10**9, r'event_width 1000000000 is out of range \[1, 8192\]'),
    ('window_us', 10**12, r'window_us 1000000000000 is out of range \[1, 1000000\]'),
    ('hidden', 128.5, 'hidden must be an int, got 128.5'),
    ('hidden', True, 'hidden must be an int, got True'),
    ('channels', (4, 4.5, 4, 4, 4, 4), r'channels must be ints, got \(4, 4.5, 4, 4, 4, 4\)'),
    ('dropout', 'half', "dropout must be a number, got 'half'"),
    ('modality', 3, 'modality must be a str, got 3'),
])
def test_config_values_are_typed_and_bounded(field, value, message):
    with pytest.raises(ConfigError, match=message):
        ModelConfig(**{field: value})


def test_a_config_within_every_bound_but_too_big_in_all_is_refused():
    """Each size allowed, their product not: about 1.8e9 parameters (five 4096 x 4096 3 x 3
    convolutions, 7.5e8, and the first fully connected layer, 4096 * 2 * 2 * 65536)."""
    with pytest.raises(ConfigError, match=r'evs model of about 1\.8e\+09 parameters, '
                                          r'more than 1\.0e\+08'):
        ModelConfig(channels=(4096,) * 6, hidden=65536)


def test_the_paper_models_and_the_small_detector_are_within_the_bounds():
    from eva_ros.models.build import build_model
    from eva_ros.models.config import SMALL_CHANNELS
    from eva_ros.models.nets import count_parameters

    for cfg in (ModelConfig(modality='fusion', windows_stacked=2), ModelConfig(),
                ModelConfig(modality='fusion', task='detect', channels=SMALL_CHANNELS)):
        assert cfg.parameter_estimate() == count_parameters(build_model(cfg))


def test_a_checkpoint_whose_config_is_too_big_is_refused_before_building(tmp_path):
    """The issue: hidden = 2**40 made torch try to allocate 1.7 PB (a traceback)."""
    path = huge_config(tmp_path)
    with pytest.raises(ModelLoadError, match=r"checkpoint '.*huge.pt' has an invalid config: "
                                             r'hidden 1099511627776 is out of range'):
        load_checkpoint(path)


def test_a_checkpoint_whose_config_has_a_float_size_is_refused(tmp_path):
    src = tiny_checkpoint(tmp_path, onnx=False)
    path = rewrite_checkpoint(src, tmp_path / 'float.pt', config={'hidden': 8.0})
    with pytest.raises(ModelLoadError, match='has an invalid config: hidden must be an int, '
                                             'got 8.0'):
        load_checkpoint(path)


# -- defect 7: non-finite weights -------------------------------------------------------
@pytest.mark.parametrize('value', [float('nan'), float('inf'), -float('inf')])
def test_a_checkpoint_with_non_finite_weights_is_refused_naming_the_tensor(tmp_path, value):
    path, name = nan_weights(tmp_path, value)
    with pytest.raises(ModelLoadError, match=f"checkpoint '.*nan.pt' has non-finite weights: "
                                             f'{name} holds 1 NaN or inf value'):
        load_checkpoint(path)


def test_export_refuses_non_finite_weights_even_of_a_checkpoint_in_memory(tmp_path):
    """A Checkpoint made in memory (as training makes it) does not pass load_checkpoint:
    the export checks its weights itself."""
    from eva_ros.models.checkpoint import Checkpoint, weights_digest
    from eva_ros.models.export import export_bytes

    good = load_checkpoint(tiny_checkpoint(tmp_path, onnx=False))
    state = dict(good.state_dict)
    name = next(iter(state))
    state[name] = torch.full_like(state[name], float('nan'))
    bad = Checkpoint(good.config, good.norm, state, weights_digest(state), path='mem.pt')
    with pytest.raises(ModelLoadError, match=f"checkpoint 'mem.pt' has non-finite weights: "
                                             f'{name} holds {state[name].numel()} NaN'):
        export_bytes(bad)


@pytest.mark.parametrize('make', ['nan', 'huge'])
def test_export_and_model_info_of_a_bad_checkpoint_are_one_line_exit_2(tmp_path, capsys, make):
    from eva_ros.models import export, info

    path = nan_weights(tmp_path)[0] if make == 'nan' else huge_config(tmp_path)
    want = 'non-finite weights' if make == 'nan' else 'hidden 1099511627776 is out of range'
    for main, prog in ((export.main, 'eva_ros export'), (info.main, 'eva_ros model-info')):
        assert main([str(path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f'{prog}: checkpoint ') and want in err
        assert err.count('\n') == 1
    assert not path.with_suffix('.onnx').exists()
