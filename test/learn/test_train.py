"""Training: a 1-epoch tiny run, determinism, resume, augmentations, errors."""

import csv
import json

import numpy as np
import pytest
import torch
from cache_helpers import make_cache

from eva_ros.errors import ConfigError
from eva_ros.learn.train import TrainConfig, augment_events, main, train
from eva_ros.models.checkpoint import load_checkpoint


@pytest.fixture(scope='module')
def cache(tmp_path_factory):
    return make_cache(tmp_path_factory.mktemp('data') / 'cache')[0]


def _run(cache, out, *extra):
    return main(['--data', str(cache), '--out', str(out), '--no-progress', '--bf16', 'off',
                 '--threads', '1', *extra])


def test_one_epoch_run_writes_model_state_and_metrics(cache, tmp_path, capsys):
    out = tmp_path / 'evs.pt'
    assert main(['--data', str(cache), '--out', str(out), '--epochs', '1', '--no-progress']) == 0
    log = capsys.readouterr().out
    assert 'bf16 autocast measured on cpu' in log and 'ms/step' in log
    assert 'wall time' in log
    ckpt = load_checkpoint(out)
    assert ckpt.config.modality == 'evs' and ckpt.data_manifest and ckpt.metrics['epochs'] == 1
    assert ckpt.metrics['wall_s'] > 0 and np.isfinite(ckpt.metrics['val_pos_mm'])
    assert json.loads(ckpt.config.event_scaling) == {'full_scale': 16.0, 'size': 80, 'stack': 1,
                                                     'window_us': 20000}
    assert json.loads(ckpt.config.rgb_scaling)['size'] == 80
    assert ckpt.train_state is None  # the shipped file carries no optimizer state
    assert load_checkpoint(tmp_path / 'evs.state.pt').train_state['epoch'] == 1
    rows = list(csv.DictReader((tmp_path / 'evs.metrics.csv').open()))
    assert len(rows) == 1 and float(rows[0]['val_pos_mm']) > 0


def test_fusion_25hz_one_epoch(cache, tmp_path):
    out = tmp_path / 'f.pt'
    assert _run(cache, out, '--modality', 'fusion', '--windows', '2', '--epochs', '1') == 0
    cfg = load_checkpoint(out).config
    assert cfg.modality == 'fusion' and cfg.windows_stacked == 2 and cfg.name == 'fusion-25Hz'


def test_deterministic_runs_are_identical(cache, tmp_path):
    a, b = tmp_path / 'a.pt', tmp_path / 'b.pt'
    for out in (a, b):
        assert _run(cache, out, '--epochs', '2', '--deterministic', '--seed', '7') == 0
    assert load_checkpoint(a).weights_sha256 == load_checkpoint(b).weights_sha256


def test_resume_continues_the_same_run(cache, tmp_path):
    full, part = tmp_path / 'full.pt', tmp_path / 'part.pt'
    assert _run(cache, full, '--epochs', '3', '--swa-start', '0.5') == 0

    def interrupt_in_epoch_2(line):
        if line.startswith('epoch 2:'):  # logged before epoch 2's state is saved
            raise KeyboardInterrupt

    tc = TrainConfig(data=str(cache), out=str(part), epochs=3, swa_start=0.5, bf16='off',
                     threads=1, progress=False)
    with pytest.raises(KeyboardInterrupt):
        train(tc, log=interrupt_in_epoch_2)
    assert load_checkpoint(tmp_path / 'part.state.pt').train_state['epoch'] == 1
    assert main(['--resume', str(tmp_path / 'part.state.pt'), '--no-progress']) == 0
    assert load_checkpoint(part).metrics['epochs'] == 3
    assert load_checkpoint(part).weights_sha256 == load_checkpoint(full).weights_sha256
    rows = list(csv.DictReader((tmp_path / 'part.metrics.csv').open()))
    assert [int(r['epoch']) for r in rows] == [1, 2, 3]


def test_augmentations_known_values():
    gen = torch.Generator().manual_seed(0)
    ev = torch.zeros(4, 1, 80, 80)
    noisy = augment_events(ev, gen, noise_units=1 / 16, noise_counts=5, drop=0.0, p=1.0)
    counts = noisy * 16
    assert torch.allclose(counts, counts.round(), atol=1e-5)  # whole counts
    assert counts.min() == -5 and counts.max() == 5
    full = torch.full((4, 1, 80, 80), 0.9)
    clipped = augment_events(full, gen, noise_units=1 / 16, noise_counts=5, drop=0.0, p=1.0)
    assert clipped.max() == 1.0  # clipped back to [-1, 1]
    dropped = augment_events(full, gen, noise_units=1 / 16, noise_counts=0, drop=0.2, p=1.0)
    assert (dropped == 0).float().mean().item() == pytest.approx(0.2, abs=0.02)
    untouched = augment_events(full, gen, noise_units=1 / 16, noise_counts=5, drop=0.2, p=0.0)
    assert torch.equal(untouched, full)


def test_errors(cache, tmp_path, capsys):
    assert main(['--out', str(tmp_path / 'x.pt')]) == 2
    assert '--data CACHE is required' in capsys.readouterr().err
    with pytest.raises(ConfigError, match="has no 'dev' samples"):
        train(TrainConfig(data=str(cache), out=str(tmp_path / 'x.pt'), val_split='dev'))
    with pytest.raises(ConfigError, match="bf16 must be 'auto', 'on' or 'off'"):
        TrainConfig(bf16='maybe')
    with pytest.raises(ConfigError, match="unknown modality 'ir'"):
        TrainConfig(modality='ir')
    assert _run(cache, tmp_path / 'm.pt', '--epochs', '1') == 0
    assert main(['--resume', str(tmp_path / 'm.pt')]) == 2
    assert 'holds no training state to resume from' in capsys.readouterr().err
    assert main(['--data', str(tmp_path), '--out', str(tmp_path / 'y.pt')]) == 2
    assert 'is not a dataset cache' in capsys.readouterr().err


def test_fusion_branches_start_from_trained_evs_and_rgb(cache, tmp_path, capsys):
    from eva_ros.learn.train import load_branches
    from eva_ros.models.build import build_model

    evs, rgb, fusion = tmp_path / 'evs.pt', tmp_path / 'rgb.pt', tmp_path / 'fusion.pt'
    assert _run(cache, evs, '--epochs', '1') == 0
    assert _run(cache, rgb, '--epochs', '1', '--modality', 'rgb') == 0
    capsys.readouterr()
    assert _run(cache, fusion, '--epochs', '1', '--modality', 'fusion', '--init-events',
                str(evs), '--init-rgb', str(rgb)) == 0
    log = capsys.readouterr().out
    assert f'event_encoder from {evs}' in log and f'rgb_encoder from {rgb}' in log
    cfg = load_checkpoint(fusion).config
    model = build_model(cfg)
    load_branches(model, cfg, str(evs), str(rgb))
    for branch, src in (('event_encoder', evs), ('rgb_encoder', rgb)):
        want = {k[len('encoder.'):]: v for k, v in load_checkpoint(src).state_dict.items()
                if k.startswith('encoder.')}
        got = getattr(model, branch).state_dict()
        assert want.keys() == got.keys()
        assert all(torch.equal(got[k], want[k]) for k in want)
    with pytest.raises(ConfigError, match=r"holds a rgb-50Hz model; the event_encoder starts "
                                          r"from a float evs one"):
        load_branches(build_model(cfg), cfg, events=str(rgb))
    assert _run(cache, tmp_path / 'x.pt', '--init-events', str(evs)) == 2
    assert "this run trains modality 'evs'" in capsys.readouterr().err

    # --freeze-branches: the started branches stay exactly as loaded (weights and batch-norm
    # statistics), attention and output layer train
    frozen = tmp_path / 'frozen.pt'
    assert _run(cache, frozen, '--modality', 'fusion', '--init-events',
                str(evs), '--init-rgb', str(rgb), '--freeze-branches', '--epochs', '3') == 0
    assert 'trained, the branches fixed' in capsys.readouterr().out
    got, start = load_checkpoint(frozen).state_dict, build_model(cfg)
    load_branches(start, cfg, str(evs), str(rgb))
    for k, v in start.state_dict().items():
        if k.startswith(('event_encoder.', 'rgb_encoder.')):
            assert torch.equal(got[k], v), k
    assert not all(torch.equal(got[k], v) for k, v in start.state_dict().items()
                   if k.startswith(('attention.', 'out.')))
    assert _run(cache, tmp_path / 'y.pt', '--modality', 'fusion', '--freeze-branches') == 2
    assert '--freeze-branches keeps the branches started by' in capsys.readouterr().err


def test_rgb_jitter_changes_colours_within_range_and_leaves_missing_frames():
    from eva_ros.learn.train import augment_rgb

    gen = torch.Generator().manual_seed(0)
    rgb = torch.rand(8, 6, 5, 5) * 2 - 1  # two stacked frames
    rgb[3] = 0.0  # a window without a frame
    assert torch.equal(augment_rgb(rgb, gen, 0.0, 1.0), rgb)
    assert torch.equal(augment_rgb(rgb, gen, 0.3, 0.0), rgb)
    out = augment_rgb(rgb, gen, 0.3, 1.0)
    assert out.abs().max() <= 1.0 and torch.equal(out[3], rgb[3])
    changed = [i for i in range(8) if not torch.equal(out[i], rgb[i])]
    assert changed == [0, 1, 2, 4, 5, 6, 7]
    # one colour cast for both stacked frames: the per-channel ratio of the two frames'
    # deviations from the sample mean agrees (where nothing was clipped)
    x = torch.full((1, 6, 2, 2), 0.1)
    x[:, :, 0, 0] = -0.1  # mean 0.05 in every channel
    y = augment_rgb(x, torch.Generator().manual_seed(1), 0.3, 1.0)
    assert torch.allclose(y[0, :3], y[0, 3:])


def test_after_epoch_keeps_the_best_starts_swa_at_the_lr_drop_and_stops_early():
    """The selection rules on validation losses 1.0, 0.5, 0.6, 0.7 over a 10-epoch run
    (SWA from epoch 7.5), plateau patience 1, early-stopping patience 2, worked by hand:
    epoch 1 is the best; epoch 3 is the second without improvement, so the plateau
    schedule cuts the LR (1e-4 -> 1e-5), SWA starts and averages once, and the run stops."""
    import dataclasses
    import math
    import time

    from eva_ros.learn import train as steps

    tc = TrainConfig(epochs=10, plateau_patience=1, early_stop_patience=2)
    model = torch.nn.Linear(2, 1)
    opt = torch.optim.Adam(model.parameters(), lr=tc.lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=tc.plateau_factor,
                                                       patience=tc.plateau_patience)
    optim = steps.Optimisation(opt, sched, torch.optim.swa_utils.AveragedModel(model))
    proc = steps.Process(0, 1, torch.device('cpu'), None, print, time.monotonic())
    run = steps.Run(tc, proc, data=None, cfg=None, norm=None, nets=steps.Nets(model, [], None),
                    ddp_model=model, optim=optim, bf16=False, loader=None, val_loader=None)
    progress = steps.Progress(0, math.inf, -1, 0, False, 0.0, {})
    seen = []
    for epoch, val_loss in enumerate((1.0, 0.5, 0.6, 0.7)):
        with torch.no_grad():
            model.weight.fill_(epoch)  # each epoch's weights tell it apart
        progress = steps.after_epoch(run, progress, epoch, val_loss, opt.param_groups[0]['lr'])
        seen.append((progress.epoch, progress.best_epoch, progress.bad_epochs, progress.swa_on,
                     steps.stop_reason(tc, progress, over_budget=False)))
    assert seen == [(1, 0, 0, False, ''), (2, 1, 0, False, ''), (3, 1, 1, False, ''),
                    (4, 1, 2, True, 'early stopping (no improvement for 2 epochs)')]
    assert progress.best_val == 0.5 and torch.equal(progress.best_state['weight'],
                                                    torch.ones(1, 2))
    assert opt.param_groups[0]['lr'] == pytest.approx(1e-5)
    assert int(optim.swa.n_averaged) == 1
    over = dataclasses.replace(tc, max_minutes=2.0)
    assert steps.stop_reason(over, progress, over_budget=True) == 'time budget of 2 min'
