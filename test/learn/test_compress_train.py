"""Compressed variants end to end: config field, strict checkpoints, training flags."""

import numpy as np
import pytest
import torch
from cache_helpers import make_cache

from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.learn.train import TrainConfig, main
from eva_ros.models.build import build_model
from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
from eva_ros.models.compress import quantizers as q
from eva_ros.models.compress.layers import QuantConv2d
from eva_ros.models.config import ModelConfig, TargetNorm

SMALL = dict(channels=(4, 4, 4, 4, 4, 4), hidden=8, embed=4)


@pytest.fixture(scope='module')
def cache(tmp_path_factory):
    return make_cache(tmp_path_factory.mktemp('data') / 'cache')[0]


@pytest.fixture(scope='module')
def float_ckpt(cache, tmp_path_factory):
    out = tmp_path_factory.mktemp('float') / 'evs.pt'
    assert _run(cache, out, '--epochs', '1') == 0
    return out


def _run(cache, out, *extra):
    return main(['--data', str(cache), '--out', str(out), '--no-progress', '--bf16', 'off',
                 '--threads', '1', '--swa-start', '0.5', *extra])


def test_config_field_is_canonical_and_optional_in_dicts():
    cfg = ModelConfig(compression='LSQ+:4')
    assert cfg.compression == 'lsq+:4' and cfg.name == 'evs-50Hz-lsq+:4'
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    plain = ModelConfig().to_dict()
    assert 'compression' not in plain  # float checkpoints read as before
    assert ModelConfig.from_dict(plain).compression == ''
    with pytest.raises(ConfigError, match="unknown compression method 'int'"):
        ModelConfig(compression='int:8')
    with pytest.raises(ConfigError, match="single-branch models .* got modality 'fusion'"):
        ModelConfig(modality='fusion', compression='lsq+:8')


def test_build_model_dispatches_and_checkpoints_load_strictly(tmp_path):
    cfg = ModelConfig(compression='binary:irnet', **SMALL)
    torch.manual_seed(0)
    net = build_model(cfg)
    assert isinstance(net.encoder.features[5], QuantConv2d)
    x = torch.rand(2, 1, 80, 80) * 2 - 1
    net.eval()
    save_checkpoint(tmp_path / 'b.pt', net, cfg, TargetNorm())
    back = load_checkpoint(tmp_path / 'b.pt').build()
    with torch.no_grad():
        assert torch.equal(back(x), net(x))
    float_cfg = ModelConfig(**SMALL)
    save_checkpoint(tmp_path / 'f.pt', build_model(float_cfg), cfg, TargetNorm())
    with pytest.raises(ModelLoadError, match=r'does not match its config \(evs-50Hz-binary:irn'):
        load_checkpoint(tmp_path / 'f.pt')


def test_quant_from_float_init(cache, float_ckpt, tmp_path):
    out = tmp_path / 'q4.pt'
    assert _run(cache, out, '--epochs', '1', '--quant', 'lsq+:4', '--init', str(float_ckpt)) == 0
    ckpt = load_checkpoint(out)
    teacher = load_checkpoint(float_ckpt)
    assert ckpt.config.compression == 'lsq+:4'
    assert ckpt.norm == teacher.norm  # the float model's target ranges
    model = ckpt.build()
    quants = [m for m in model.modules() if isinstance(m, q.LsqPlusQuantizer)]
    assert len(quants) == 18 and all(int(m.init_count) >= 1 for m in quants)
    assert np.isfinite(ckpt.metrics['val_pos_mm'])


@pytest.mark.parametrize('flags', [('--binary', 'irnet'),
                                   ('--binary', 'reactnet', '--init', '{float}')])
def test_binary_variants_train(cache, float_ckpt, tmp_path, flags, monkeypatch):
    calls = []
    real = q.set_epoch
    monkeypatch.setattr(q, 'set_epoch', lambda m, e, n: calls.append((e, n)) or real(m, e, n))
    out = tmp_path / 'b.pt'
    flags = [f.replace('{float}', str(float_ckpt)) for f in flags]
    assert _run(cache, out, '--epochs', '2', *flags) == 0
    assert load_checkpoint(out).config.compression == f'binary:{flags[1]}'
    assert calls == [(0, 2), (1, 2)]  # the EDE schedule follows the epochs


def test_errors(cache, float_ckpt, tmp_path, capsys):
    with pytest.raises(ConfigError, match='ReActNet distils from a float model: give --init'):
        TrainConfig(compression='binary:reactnet')
    with pytest.raises(ConfigError, match='--init starts a compressed model from a float one'):
        TrainConfig(init='evs.pt')
    assert _run(cache, tmp_path / 'x.pt', '--quant', 'lsq+:4', '--binary', 'irnet') == 2
    assert 'give --quant or --binary, not both' in capsys.readouterr().err
    assert _run(cache, tmp_path / 'x.pt', '--quant', 'lsq+:12') == 2
    assert capsys.readouterr().err == 'eva_ros train: bits must be 1 or 2 to 8, got 12\n'
    q2 = tmp_path / 'q2.pt'
    assert _run(cache, q2, '--epochs', '1', '--quant', 'lsq+:2') == 0
    assert _run(cache, tmp_path / 'x.pt', '--quant', 'lsq+:4', '--init', str(q2)) == 2
    assert 'is a compressed model (lsq+:2); give a float one' in capsys.readouterr().err
    assert _run(cache, tmp_path / 'x.pt', '--quant', 'lsq+:4', '--init', str(float_ckpt),
                '--modality', 'rgb') == 2
    assert 'holds a evs-50Hz model, this run trains rgb-50Hz-lsq+:4' in capsys.readouterr().err


def test_report_labels_of_one_column_are_spread_apart():
    from eva_ros.learn.reports import spread

    assert spread([10.0, 50.0], gap=9) == [10.0, 50.0]  # far enough apart: untouched
    out = spread([100.0, 101.0, 99.0], gap=9)
    assert sorted(out) == pytest.approx([91.0, 100.0, 109.0])  # centred on the column
    assert out[2] < out[0] < out[1]  # order kept
    assert spread([], gap=9) == []


def test_report_table_and_plot(cache, float_ckpt, tmp_path, capsys):
    from eva_ros.learn.reports import main as report

    q8 = tmp_path / 'q8.pt'
    assert _run(cache, q8, '--epochs', '1', '--quant', 'lsq+:8', '--init', str(float_ckpt)) == 0
    out = tmp_path / 'docs'
    assert report(['--data', str(cache), '--model', f'float={float_ckpt}', '--model',
                   f'8 bit={q8}', '--out-dir', str(out), '--name', 'c']) == 0
    table = (out / 'c.md').read_text()
    assert '| float | float | float | ' in table and '| 8 bit | lsq+:8 | 8 bit | ' in table
    assert (out / 'c.png').stat().st_size > 1000 and (out / 'c.csv').is_file()
    assert report(['--data', str(cache)]) == 2
    assert 'nothing to report: give --model NAME=CHECKPOINT' in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize('variant', [(), ('--quant', 'lsq+:4'), ('--binary', 'irnet')])
def test_torchrun_ddp_two_processes(cache, float_ckpt, tmp_path, variant):
    """The documented DDP command, two CPU processes (gloo), float and compressed: one
    checkpoint written by rank 0, loadable strictly, from all ranks' batches."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / 'ddp.pt'
    init = ('--init', str(float_ckpt)) if variant else ()
    cmd = [sys.executable, '-m', 'torch.distributed.run', '--standalone', '--nproc-per-node',
           '2', '-m', 'eva_ros.learn.train', '--data', str(cache), '--out', str(out),
           '--no-progress', '--bf16', 'off', '--threads', '1', '--epochs', '1',
           '--swa-start', '0.5', *init, *variant]
    env = dict(os.environ, OMP_NUM_THREADS='1')
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.count('wrote ') == 1  # rank 0 only
    ckpt = load_checkpoint(out)
    expect = {(): '', ('--quant', 'lsq+:4'): 'lsq+:4',
              ('--binary', 'irnet'): 'binary:irnet'}[tuple(variant)]
    assert ckpt.config.compression == expect and ckpt.metrics['epochs'] == 1
