"""``eva_ros int8``: calibration inputs (dataset cache, .npy frames, synthetic) and the command."""

import numpy as np
import pytest
import torch
from cache_helpers import make_cache

from eva_ros.cli import COMMANDS
from eva_ros.errors import ConfigError
from eva_ros.learn import int8
from eva_ros.models.build import build_model
from eva_ros.models.checkpoint import save_checkpoint
from eva_ros.models.config import ModelConfig, TargetNorm
from eva_ros.models.int8 import synthetic_event_frames

SMALL = ModelConfig(channels=(8, 8, 8, 8, 8, 8), hidden=16, embed=4)
FUSION = ModelConfig(modality='fusion', channels=(4,) * 6, hidden=8, embed=4)


@pytest.fixture(scope='module')
def cache(tmp_path_factory):
    return make_cache(tmp_path_factory.mktemp('int8') / 'cache')[0]


def test_calibration_on_a_cache_takes_train_windows_evenly(cache):
    from eva_ros.learn.dataset import Cache

    inputs, what = int8.calibration_inputs(cache, FUSION, n=5)
    assert sorted(inputs) == ['events', 'rgb']
    assert inputs['events'].shape == (5, 1, 80, 80) and inputs['rgb'].shape == (5, 3, 80, 80)
    assert all(v.dtype == np.float32 for v in inputs.values())
    train = Cache(cache).samples('train', 1)  # 3 recordings of 12 windows
    assert what == f'5 train windows of {cache.name}'
    want = Cache(cache).gather(train[np.linspace(0, len(train) - 1, 5).astype(np.int64)])
    np.testing.assert_array_equal(inputs['events'], want['events'])
    events, _ = int8.calibration_inputs(cache, FUSION, n=1000, names=('events',))
    assert list(events) == ['events'] and len(events['events']) == len(train)


def test_calibration_without_a_cache(tmp_path):
    inputs, what = int8.calibration_inputs(None, SMALL, n=4, seed=3)
    np.testing.assert_array_equal(inputs['events'], synthetic_event_frames(4, seed=3))
    assert what == '4 synthetic ball frames'
    np.save(tmp_path / 'f.npy', inputs['events'])
    inputs, what = int8.calibration_inputs(tmp_path / 'f.npy', SMALL)
    assert what == '4 frames of f.npy' and inputs['events'].shape == (4, 1, 80, 80)
    with pytest.raises(ConfigError, match="fusion-50Hz has an RGB input: calibrate it on a "
                                          r"dataset cache \(--calib CACHE\), got 'no source'"):
        int8.calibration_inputs(None, FUSION)


def test_empty_train_split_is_an_error(tmp_path):
    folder = make_cache(tmp_path / 'cache', splits=('val', 'test1'))[0]
    with pytest.raises(ConfigError, match='has no train windows to calibrate on'):
        int8.calibration_inputs(folder, SMALL)


def test_command(tmp_path, capsys):
    torch.manual_seed(0)
    path = tmp_path / 'evs.pt'
    save_checkpoint(path, build_model(SMALL).eval(), SMALL, TargetNorm())
    out = tmp_path / 'x.onnx'
    assert int8.main([str(path), '-o', str(out), '--frames', '8']) == 0
    assert out.is_file()
    assert 'calibrated on 8 synthetic ball frames' in capsys.readouterr().out
    assert int8.main([str(path), '--frames', '0']) == 2
    assert capsys.readouterr().err == 'eva_ros int8: --frames must be >= 1, got 0\n'
    assert COMMANDS['int8'][0] == 'eva_ros.learn.int8'
