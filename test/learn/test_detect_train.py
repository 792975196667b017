"""Training the ball detector: a tiny seeded run learns, its checkpoint loads and exports;
the losses and the selection score by hand; errors."""

import csv
import math

import numpy as np
import pytest
import torch
from cache_helpers import make_cache

from eva_ros.errors import ConfigError
from eva_ros.learn.train import (
    DETECT_CSV_HEADER,
    TrainConfig,
    detect_losses,
    detection_score,
    main,
    train,
)
from eva_ros.models.checkpoint import load_checkpoint
from eva_ros.models.export import CHECK_ATOL, check_export, export_bytes

SMALL = '8,8,16,16,16,16'


@pytest.fixture(scope='module')
def cache(tmp_path_factory):
    return make_cache(tmp_path_factory.mktemp('det') / 'cache', hide_unseen=True)[0]


def _run(cache, out, *extra):
    return main(['--data', str(cache), '--out', str(out), '--no-progress', '--bf16', 'off',
                 '--threads', '1', '--task', 'detect', *extra])


def test_tiny_run_learns_and_saves_a_model_that_loads_and_exports(cache, tmp_path, capsys):
    out = tmp_path / 'det.pt'
    assert _run(cache, out, '--channels', SMALL, '--epochs', '8', '--dropout', '0', '--lr',
                '1e-3', '--seed', '0') == 0
    log = capsys.readouterr().out
    assert 'training evs-detect-50Hz' in log and 'the ball in view in 27 of 36 train' in log
    assert 'val score' in log and 'visibility' in log and 'wall time' in log
    rows = list(csv.DictReader((tmp_path / 'det.metrics.csv').open()))
    assert ','.join(rows[0]) == DETECT_CSV_HEADER and len(rows) == 8
    losses = [float(r['train_loss']) for r in rows]
    assert losses[-1] < 0.6 * losses[0]  # 5.9 -> 2.1 when written
    assert float(rows[-1]['train_nll']) < float(rows[0]['train_nll'])
    ckpt = load_checkpoint(out)
    assert ckpt.config.task == 'detect' and ckpt.config.channels == (8, 8, 16, 16, 16, 16)
    for key in ('val_vis_acc', 'val_centre_px', 'val_radius_px', 'val_score_px', 'val_nll'):
        assert np.isfinite(ckpt.metrics[key]), key
    assert 0.0 <= ckpt.metrics['val_vis_acc'] <= 1.0 and ckpt.metrics['val_visible'] == 9
    assert ckpt.metrics['val_score_px'] == pytest.approx(detection_score(
        ckpt.metrics['val_vis_acc'], ckpt.metrics['val_centre_px'],
        ckpt.metrics['val_radius_px'], 32.0))
    assert check_export(ckpt, export_bytes(ckpt)) < CHECK_ATOL


def test_fusion_detector_25hz_one_epoch_and_deterministic(cache, tmp_path):
    a, b = tmp_path / 'a.pt', tmp_path / 'b.pt'
    for out in (a, b):
        assert _run(cache, out, '--modality', 'fusion', '--windows', '2', '--channels', SMALL,
                    '--epochs', '2', '--deterministic', '--seed', '3') == 0
    cfg = load_checkpoint(a).config
    assert cfg.name == 'fusion-detect-25Hz' and cfg.task == 'detect'
    assert load_checkpoint(a).weights_sha256 == load_checkpoint(b).weights_sha256


def test_resume_continues_a_detector_run(cache, tmp_path):
    full, part = tmp_path / 'full.pt', tmp_path / 'part.pt'
    common = ('--channels', SMALL, '--epochs', '3', '--swa-start', '0.5')
    assert _run(cache, full, *common) == 0

    def interrupt_in_epoch_2(line):
        if line.startswith('epoch 2:'):
            raise KeyboardInterrupt

    tc = TrainConfig(data=str(cache), out=str(part), task='detect', channels=(8, 8, 16, 16, 16,
                     16), epochs=3, swa_start=0.5, bf16='off', threads=1, progress=False)
    with pytest.raises(KeyboardInterrupt):
        train(tc, log=interrupt_in_epoch_2)
    assert main(['--resume', str(tmp_path / 'part.state.pt'), '--no-progress']) == 0
    assert load_checkpoint(part).weights_sha256 == load_checkpoint(full).weights_sha256
    assert (tmp_path / 'part.metrics.csv').read_text().splitlines()[0] == DETECT_CSV_HEADER


def test_losses_known_values():
    out = torch.zeros(2, 7)  # logit 0, mean 0, sigma 1 (normalised units)
    visible = torch.tensor([True, False])
    target = torch.tensor([[0.5, -1.0, 2.0], [9.0, 9.0, 9.0]])  # the second is not seen
    bce, nll = detect_losses(out, visible, target)
    assert bce.item() == pytest.approx(math.log(2.0))
    assert nll.item() == pytest.approx(0.5 * (0.25 + 1.0 + 4.0))
    out[0, 4:7] = torch.tensor([math.log(0.5), 0.0, math.log(2.0)])  # sigmas 0.5, 1, 2
    _, nll = detect_losses(out, visible, target)
    assert nll.item() == pytest.approx(0.5 * (1.0 + 1.0 + 1.0) + math.log(0.5) + math.log(2.0))
    _, none = detect_losses(out, torch.tensor([False, False]), target)
    assert none.item() == 0.0 and none.requires_grad is False  # constant on a batch without ball
    out.requires_grad_(True)
    _, none = detect_losses(out, torch.tensor([False, False]), target)
    none.backward()  # still part of the graph
    assert torch.all(out.grad == 0)


def test_selection_score_known_values():
    assert detection_score(0.9, 3.0, 1.5, 32.0) == pytest.approx(3.0 + 1.5 + 3.2)
    assert detection_score(1.0, math.nan, math.nan, 32.0) == 0.0


def test_errors(cache, tmp_path, capsys):
    with pytest.raises(ConfigError, match="unknown task 'segment'"):
        TrainConfig(task='segment')
    assert _run(cache, tmp_path / 'q.pt', '--quant', 'lsq+:4') == 2
    assert 'a ball detector trains in float' in capsys.readouterr().err
    with pytest.raises(SystemExit, match='2'):  # argparse's usage error
        _run(cache, tmp_path / 'c.pt', '--channels', '8,8,x')
    assert "channels '8,8,x' are not comma-separated integers" in capsys.readouterr().err
    # a cache of before the ball targets
    import json
    import shutil

    old = tmp_path / 'old'
    shutil.copytree(cache, old)
    manifest = json.loads((old / 'manifest.json').read_text())
    (old / 'manifest.json').write_text(json.dumps({**manifest, 'version': 1}))
    assert _run(old, tmp_path / 'o.pt') == 2
    assert 'has no ball targets for a detector; rebuild it' in capsys.readouterr().err


def test_architectures_of_the_two_detectors(cache):
    from eva_ros.learn.dataset import Cache
    from eva_ros.learn.train import _new_config
    from eva_ros.models.config import SMALL_CHANNELS, ModelConfig

    data = Cache(cache)
    evs = _new_config(TrainConfig(task='detect', modality='evs'), data)
    fusion = _new_config(TrainConfig(task='detect', modality='fusion'), data)
    assert evs.channels == ModelConfig().channels == (48, 56, 64, 72, 84, 96)  # the paper's
    assert fusion.channels == SMALL_CHANNELS == (24, 28, 32, 36, 42, 48)  # <= 1 ms in int8
    assert _new_config(TrainConfig(modality='fusion'), data).channels == ModelConfig().channels
    wide = _new_config(TrainConfig(task='detect', modality='fusion', channels=(48, 56, 64, 72,
                                                                               84, 96)), data)
    assert wide.channels == ModelConfig().channels
