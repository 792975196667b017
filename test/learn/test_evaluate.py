"""The paper table: statistics (known answers), ranges, outputs of eva_ros evaluate."""

import csv
import math

import numpy as np
import pytest
import torch
from cache_helpers import make_cache

from eva_ros.learn.evaluate import (
    Entry,
    best_constant,
    describe,
    errors,
    floor_predictions,
    geometric_median,
    main,
    markdown,
    table_rows,
    visibility_bound,
)
from eva_ros.models.build import build_model
from eva_ros.models.checkpoint import save_checkpoint
from eva_ros.models.config import ModelConfig, TargetNorm


def test_describe_known_answer():
    d = describe([1.0, 2.0, 3.0, 6.0])
    assert d['n'] == 4 and d['mean'] == 3.0 and d['median'] == 2.5
    assert d['sd'] == pytest.approx(math.sqrt((4 + 1 + 0 + 9) / 3))  # ddof 1
    assert d['maxdev'] == 3.0  # max |x - mean|
    assert math.isnan(describe([])['mean']) and describe([])['n'] == 0


def test_visibility_bound_known_answer():
    # four windows, two show the ball (exact there), two do not: the best constants are
    # any point on the segment between their collision points and the median TTC
    true = np.array([[0.0, 0.0, 0.5], [1.0, 1.0, 0.1], [0.0, 0.0, 0.2], [0.3, 0.4, 0.6]])
    visible = np.array([True, True, False, False])
    pos, ttc = visibility_bound(true, visible)
    assert pos == pytest.approx(0.5 / 4, rel=1e-6)  # |(0,0)-(0.3,0.4)| = 0.5 over 4 windows
    assert ttc == pytest.approx(0.4 / 4)  # |0.2 - 0.4| + |0.6 - 0.4| over 4
    assert visibility_bound(true, np.ones(4, bool)) == (0.0, 0.0)
    # the bound is a floor: no constant does better on the hidden windows
    hidden = true[~visible, :2]
    for c in ([0.0, 0.0], [0.15, 0.2], [1.0, 1.0]):
        assert np.linalg.norm(hidden - c, axis=1).sum() / 4 >= pos - 1e-9
    pts = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [0.1, 0.1]])
    m = geometric_median(pts)
    for c in ([0.0, 0.0], [0.5, 0.5], [0.1, 0.1], [0.6, 0.6]):
        assert np.linalg.norm(pts - m, axis=1).sum() <= np.linalg.norm(pts - c, axis=1).sum() + 1e-9


def test_floor_predictions_are_exact_where_known_and_the_best_constant_elsewhere():
    true = np.array([[0.0, 0.0, 0.5], [1.0, 1.0, 0.1], [0.0, 0.0, 0.2], [0.3, 0.4, 0.6],
                     [0.0, 0.0, 0.3]])
    known = np.array([True, True, False, False, False])
    pred = floor_predictions(true, known)
    np.testing.assert_array_equal(pred[known], true[known])
    # unknown (0, 0) twice and (0.3, 0.4): geometric median (0, 0); TTC median of
    # 0.2, 0.6, 0.3 is 0.3
    np.testing.assert_allclose(pred[~known], [[0, 0, 0.3]] * 3, atol=1e-6)
    # the constant chosen over the windows of a mask: the unknown 3 and 4 only
    masked = floor_predictions(true, known, np.array([True, True, False, True, True]))
    np.testing.assert_allclose(masked[2:, 2], [0.45] * 3)
    np.testing.assert_allclose(best_constant(true[2:]), [0, 0, 0.3], atol=1e-6)


def test_errors_are_2d_norm_and_abs_time():
    pred = np.array([[0.3, 0.4, 1.0], [0.0, 0.0, 0.2]])
    true = np.array([[0.0, 0.0, 1.1], [0.0, 0.0, 0.5]])
    pos, tim = errors(pred, true)
    np.testing.assert_allclose(pos, [0.5, 0.0])
    np.testing.assert_allclose(tim, [0.1, 0.3])


def test_ranges_and_units():
    true = np.zeros((6, 3))
    pred = np.zeros((6, 3))
    pred[:, 0] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]  # 100..600 mm
    pred[:, 2] = 0.01  # 10 ms
    dist = np.array([0.1, 0.2, 0.49, 0.5, 1.9, 2.5])
    rows = table_rows([Entry('A', pred)], true, dist)
    by = {r['range_m']: r for r in rows}
    assert list(by) == ['0.2-0.5', '0.5-1.0', '1.0-1.5', '1.5-2.0', '2.0+', 'all', '0.5+']
    assert by['0.2-0.5']['n'] == 2 and by['0.2-0.5']['pos_mean_mm'] == pytest.approx(250)
    assert by['0.5-1.0']['n'] == 1 and by['1.0-1.5']['n'] == 0
    assert by['2.0+']['pos_max' + 'dev_mm'] == 0.0
    assert by['all']['n'] == 5  # windows nearer than 0.2 m are outside the table
    assert by['0.5+']['time_mean_ms'] == pytest.approx(10)
    md = markdown(rows, 'T')
    assert '| 0.2-0.5 | 2 | 250 / 250 / 71 / 50 |' in md
    assert '| 1.0-1.5 | 0 | - / - / - / - |' in md


def _model(tmp_path, name, **cfg):
    torch.manual_seed(0)
    config = ModelConfig(**cfg)
    return str(save_checkpoint(tmp_path / f'{name}.pt', build_model(config), config,
                               TargetNorm()))


def test_evaluate_command_writes_tables_and_plots(tmp_path, capsys):
    cache = make_cache(tmp_path / 'cache', n=16)[0]
    evs = _model(tmp_path, 'evs')
    fus25 = _model(tmp_path, 'fus25', modality='fusion', windows_stacked=2)
    out = tmp_path / 'docs'
    assert main(['--data', str(cache), '--split', 'test1', '--model', f'EVS={evs}',
                 '--model', f'Fusion 25 Hz={fus25}', '--baseline', '--out-dir', str(out),
                 '--backend', 'torch']) == 0
    printed = capsys.readouterr().out
    assert 'Baseline' in printed and 'position' in printed
    md = (out / 'eval_test1.md').read_text()
    assert '| EVS | Fusion 25 Hz | Baseline |' in md and '## Time error (ms)' in md
    assert "## Mean errors, ball in the event camera's view" in md
    assert 'no one-window model can do better than exact where it is seen' in md
    assert '# Evaluation on test1, the paper\'s protocol' in md
    rows = list(csv.DictReader((out / 'eval_test1.csv').open()))
    assert {r['model'] for r in rows} == {'EVS', 'Fusion 25 Hz', 'Baseline',
                                          'Floor (one window)', 'Floor (temporal)'}
    assert {r['view'] for r in rows} == {'all', 'paper'}
    assert {'all', 'visible'} < {r['subset'] for r in rows}
    # every entry scored on the same windows (those with a previous window: 15 of 16)
    n_all = {r['model']: r['n'] for r in rows if r['range_m'] == 'all' and r['subset'] == 'all'
             and r['view'] == 'all'}
    assert len(set(n_all.values())) == 1
    assert not (out / 'eval_test1_calibration.csv').exists()  # no tracker
    for png in ('error_vs_distance', 'pred_vs_true', 'framerate'):
        assert (out / f'eval_test1_{png}.png').stat().st_size > 1000


def test_evaluate_errors(tmp_path, capsys):
    cache = make_cache(tmp_path / 'cache', splits=('train', 'val'))[0]
    assert main(['--data', str(cache), '--split', 'test1', '--baseline', '--out-dir',
                 str(tmp_path)]) == 2
    assert "has no 'test1' windows" in capsys.readouterr().err
    assert main(['--data', str(cache)]) == 2
    assert 'nothing to evaluate' in capsys.readouterr().err
    assert main(['--data', str(cache), '--model', f'X={tmp_path / "no.pt"}']) == 2
    assert 'does not exist' in capsys.readouterr().err
