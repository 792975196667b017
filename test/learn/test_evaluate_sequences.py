"""Sequence evaluation: detector + tracker in eva_ros evaluate, the temporal floor, the
paper's protocol, calibration coverage, throw classes (known answers)."""

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from cache_helpers import make_cache

from eva_ros.errors import ConfigError
from eva_ros.learn.dataset import BuildParams, Cache, Recording, Window, build_cache
from eva_ros.learn.evaluate import (
    CHI2_2D,
    coverage,
    evaluate,
    label_category,
    main,
    paper_mask,
    pose_rate,
    seen_counts,
    temporal_bound,
    throw_info,
    track_cache,
    visibility_bound,
)
from eva_ros.models.build import build_model
from eva_ros.models.checkpoint import save_checkpoint
from eva_ros.models.config import ModelConfig, TargetNorm
from eva_ros.track.camera import CameraModel
from eva_ros.track.tracker import TrackerConfig

REPO = Path(__file__).resolve().parents[2]
G = 9.81
# the throws below start at the release; the worked answers are the detections' alone
# (the aim, a prior, would move a crossing by a millimetre)
DRAG_FREE = TrackerConfig(drag_k=0.0, drag_k_std=0.0, gravity=G, max_coast_s=0.2,
                          hand_prior=0.0, aim_std_m=0.0)
TINY = {'channels': (4, 4, 4, 4, 4, 4), 'hidden': 8}

# ----------------------------------------------------------------------------- floors


def test_temporal_floor_known_answer():
    # recording 0: windows 10..14, recording 1: windows 3..5, given out of order
    rec = np.array([0, 0, 0, 0, 0, 1, 1, 1])
    win = np.array([10, 11, 12, 13, 14, 3, 4, 5])
    vis = np.array([False, True, False, True, True, False, True, True])
    order = np.array([7, 2, 0, 5, 4, 1, 6, 3])
    seen = seen_counts(rec[order], win[order], vis[order])
    np.testing.assert_array_equal(seen, np.array([0, 1, 1, 2, 3, 0, 1, 2])[order])
    # collision points: (0, 0) for recording 0, (1, 0) for recording 1
    true = np.array([[0, 0, 0.5], [0, 0, 0.4], [0, 0, 0.3], [0, 0, 0.2], [0, 0, 0.1],
                     [1, 0, 0.3], [1, 0, 0.2], [1, 0, 0.1]], float)
    seen = seen_counts(rec, win, vis)
    pos, ttc = temporal_bound(true, seen)
    # exact only at window 14 (the third visible one of recording 0); the other 7 get the
    # best constant: the geometric median of 4 x (0, 0) and 3 x (1, 0) is (0, 0), so
    # recording 1 is 1 m off in 3 windows; the median of the TTCs 0.5 0.4 0.3 0.2 0.3
    # 0.2 0.1 is 0.3, off by 0.2 0.1 0 0.1 0 0.1 0.2
    assert pos == pytest.approx(3 * 1.0 / 8, abs=1e-6)
    assert ttc == pytest.approx(0.7 / 8)
    # the one-window floor on the same windows: hidden are 10, 12 (0, 0) and 3 (1, 0)
    pos1, ttc1 = visibility_bound(true, vis)
    assert pos1 == pytest.approx(1.0 / 8, abs=1e-6) and ttc1 == pytest.approx(0.2 / 8)
    # min_seen = 1: exact from the first visible window on (10 and 3 are not)
    assert temporal_bound(true, seen, min_seen=1)[1] == pytest.approx(0.2 / 8)


def test_paper_protocol_selects_exactly_the_last_poses_and_ttc():
    # 45 samples: TTC <= 44 / rate; and TTC <= 0.55 s
    ttc = np.array([0.2199, 0.2201, 0.4399, 0.4401, 0.5499, 0.5501, 0.01, 0.8])
    hz = np.array([200.0, 200.0, 100.0, 100.0, 50.0, 50.0, 200.0, 50.0])
    np.testing.assert_array_equal(paper_mask(ttc, hz),
                                  [True, False, True, False, True, False, True, False])
    assert paper_mask(np.array([0.22, 0.44]), 200.0).tolist() == [True, False]
    assert paper_mask(np.array([0.3]), 200.0, samples=61).tolist() == [True]
    with pytest.raises(ConfigError, match=r'pose rate 0.0 Hz must be a positive number'):
        paper_mask(np.array([0.1]), np.array([0.0]))


# ----------------------------------------------------------------------------- calibration


def test_coverage_of_gaussian_predictions_with_known_covariance():
    rng = np.random.default_rng(7)
    n = 20000
    cov = np.array([[0.04, 0.012], [0.012, 0.01]])
    true = np.zeros((n, 3))
    pred = np.concatenate([rng.multivariate_normal([0, 0], cov, n),
                           rng.normal(0, 0.05, (n, 1))], axis=1)
    covs = np.broadcast_to(cov, (n, 2, 2))
    c = coverage(pred, covs, np.full(n, 0.05), true)
    assert c['n'] == n
    # 1-D within 1 / 2 SD: erf(1/sqrt 2) = 0.6827, erf(sqrt 2) = 0.9545; the 2-D ellipses
    # d^2 <= 2.30 / 6.18: 1 - exp(-d^2 / 2) = 0.683 / 0.954 (binomial SD 0.0033)
    for k in ('y_1sd', 'z_1sd', 'yz_68', 'ttc_1sd'):
        assert c[k] == pytest.approx(0.6827, abs=0.01), k
    for k in ('y_2sd', 'z_2sd', 'yz_95', 'ttc_2sd'):
        assert c[k] == pytest.approx(0.9545, abs=0.01), k
    assert pytest.approx((2.2957, 6.1801), abs=1e-4) == CHI2_2D
    # an uncertainty twice too large: d^2 / 4, so 1 - exp(-4 * 2.30 / 2) = 0.990 inside
    wide = coverage(pred, 4 * covs, np.full(n, 0.1), true)
    assert wide['yz_68'] == pytest.approx(1 - math.exp(-2 * CHI2_2D[0]), abs=0.005)
    assert wide['ttc_1sd'] == pytest.approx(math.erf(2 / math.sqrt(2)), abs=0.01)


def test_coverage_known_small_case():
    # SD 0.1 m on y and z, uncorrelated; errors of y (z 0): 0.05 (d^2 0.25), 0.15 (2.25:
    # inside the 68 % ellipse, outside 1 SD), (0.2, 0.1) (5: 95 % ellipse only), 0.3 (9)
    pred = np.array([[0.05, 0, 1.0], [0.15, 0, 1.0], [0.2, 0.1, 1.0], [0.3, 0, 1.0],
                     [0.0, 0, 1.0]])
    true = np.array([[0, 0, 1.0], [0, 0, 1.1], [0, 0, 1.25], [0, 0, 0.7], [0, 0, 1.0]])
    cov = np.stack([np.eye(2) * 0.01] * 4 + [np.full((2, 2), np.nan)])  # the last: no track
    std = np.array([0.2, 0.2, 0.1, 0.1, np.nan])
    c = coverage(pred, cov, std, true)
    assert c['n'] == 4
    assert c['y_1sd'] == 0.25 and c['y_2sd'] == 0.75
    assert c['z_1sd'] == 1.0 and c['z_2sd'] == 1.0
    assert c['yz_68'] == 0.5 and c['yz_95'] == 0.75
    # |TTC errors| 0, 0.1 (0.5 SD), 0.25 (2.5 SD), 0.3 (3 SD)
    assert c['ttc_1sd'] == 0.5 and c['ttc_2sd'] == 0.5
    assert coverage(pred, cov, std, true, np.zeros(5, bool))['n'] == 0


# ----------------------------------------------------------------------------- tracker

# Drag-free throws in the drone frame, the answers worked out by hand (docs/labels.md):
# A from (3, 0.1, -0.2) m at (-5, 0.2, 3.0) m/s: x = 0 at t = 0.6 s, y = 0.1 + 0.2 * 0.6 =
# 0.22 m, z = -0.2 + 3.0 * 0.6 - 4.905 * 0.36 = -0.1658 m; B ("miss beside") from
# (3, 1.0, 0) at (-5, 0, 2.5): t = 0.6 s, (1.0, -0.2658) m; C (training) from
# (3, -0.3, 0.1) at (-6, 0.1, 2.0): t = 0.5 s, y = -0.25 m, z = 0.1 + 1.0 - 4.905 * 0.25
# = -0.12625 m.
THROWS = {
    'throw_a': ('test1', 'inside', (3.0, 0.1, -0.2), (-5.0, 0.2, 3.0), 0.6, (0.22, -0.1658)),
    'throw_b': ('test1', 'miss', (3.0, 1.0, 0.0), (-5.0, 0.0, 2.5), 0.6, (1.0, -0.2658)),
    'throw_c': ('train', 'outside', (3.0, -0.3, 0.1), (-6.0, 0.1, 2.0), 0.5, (-0.25, -0.12625)),
}
T_OFFSET = 0.005  # window ends at 0.025, 0.045, ... s: no TTC on a protocol boundary


def _ball(p0, v0, t):
    return np.array([p0[0] + v0[0] * t, p0[1] + v0[1] * t, p0[2] + v0[2] * t - 0.5 * G * t * t])


def _project(cam, p):
    """(in view, u, v, r px) of a ball centre p (base_link, m) in camera ``cam``."""
    po = cam.rotation().T @ (p - np.asarray(cam.position))
    u, v = cam.fx * po[0] / po[2] + cam.cx, cam.fy * po[1] / po[2] + cam.cy
    seen = po[2] > 0 and -0.5 <= u < cam.width - 0.5 and -0.5 <= v < cam.height - 0.5
    return seen, u, v, cam.fx * 0.075 / po[2]


def _windows(name):
    _, _, p0, v0, t_c, (y, z) = THROWS[name]
    cam = CameraModel()
    i = 0
    while (t_end := 0.02 * (i + 1) + T_OFFSET) < t_c:
        seen, u, v, r = _project(cam, _ball(p0, v0, t_end - 0.01))
        dist = float(np.linalg.norm(_ball(p0, v0, t_end) - np.array([0.0, y, z])))
        ball = {'ball_visible': True, 'ball_uv': (u, v), 'ball_radius': r} if seen else {}
        yield Window(events=np.zeros((80, 80)), rgb=None, target=(y, z, t_c - t_end),
                     distance=dist, window=100 + i,
                     t_end_ns=10**12 + round(t_end * 1e9), visible=seen, **ball)
        i += 1


@pytest.fixture(scope='module')
def throws(tmp_path_factory):
    root = tmp_path_factory.mktemp('throws')
    recs = []
    for name, (split, category, *_) in THROWS.items():
        path = root / name
        path.mkdir()
        (path / 'metadata.yaml').write_text('not a bag\n')
        recs.append(Recording(name=name, path=path, split=split, meta={'category': category}))
    return build_cache(recs, root / 'cache', BuildParams(),
                       source=lambda rec, _p: _windows(rec.name), progress=False)[0]


def perfect(cache):
    """A perfect detector: the cache's ball targets, p = 1 where the ball is in view."""

    def detect(rows):
        vis = np.asarray(cache.ball_visible[rows], bool)
        out = np.zeros((len(rows), 7))
        out[:, 0] = vis
        out[:, 1:3] = cache.ball_uv[rows]
        out[:, 3] = cache.ball_radius[rows]
        out[:, 4:] = 0.5, 0.5, 0.25
        out[~vis, 1:] = np.nan
        return out

    return detect


def _expected_tracked(visible, t_mid, max_coast=DRAG_FREE.max_coast_s):
    """Windows with a track: from the first detection on, while the last one is at most
    ``max_coast`` s back (TrackerConfig.max_coast_s)."""
    out, last = [], None
    for seen, t in zip(visible, t_mid):
        if seen:
            last = t
        out.append(last is not None and t - last <= max_coast + 1e-9)
    return np.array(out)


def test_tracker_with_a_perfect_detector_finds_the_worked_answers(throws):
    cache = Cache(throws)
    rows = cache.samples('test1')[:, 0]
    prior = (-0.25, -0.12625, 0.245)  # throw C's label, the median of its TTCs 0.475 .. 0.015
    res = track_cache(cache, rows, perfect(cache), prior, DRAG_FREE)
    true = np.asarray(cache.targets[rows], np.float64)
    rec = np.asarray(cache.recording[rows])
    t_end = (np.asarray(cache.t_end_ns[rows]) - 10**12) * 1e-9
    for r in np.unique(rec):
        sel = rec == r
        want = _expected_tracked(np.asarray(cache.visible[rows])[sel], t_end[sel] - 0.01)
        np.testing.assert_array_equal(res.tracked[sel], want)
    # throw A is in view from its first window, B leaves the view at x ~ 1.45 m
    assert res.tracked[rec == 0].all() and not res.tracked[rec == 1].all()
    assert res.detected.sum() == np.asarray(cache.visible[rows]).sum()
    # the track's state per window: detections taken so far (one track per throw here,
    # every detection taken), windows since the last one, 0 without a track
    assert (res.updates[~res.tracked] == 0).all() and (res.since_update[~res.tracked] == 0).all()
    for r in np.unique(rec):
        idx = np.flatnonzero((rec == r) & res.tracked)
        det = res.detected[idx]
        np.testing.assert_array_equal(res.updates[idx], np.cumsum(det))
        last = np.maximum.accumulate(np.where(det, np.arange(len(idx)), 0))
        np.testing.assert_array_equal(res.since_update[idx], np.arange(len(idx)) - last)
    assert res.since_update[rec == 1].max() >= 5  # B coasts out of view
    # without a track: the prior, exactly
    np.testing.assert_array_equal(res.pred[~res.tracked], np.tile(prior, ((~res.tracked).sum(),
                                                                          1)))
    assert np.isnan(res.cov_yz[~res.tracked]).all() and np.isnan(res.ttc_std[~res.tracked]).all()
    # from the 14th window of a track on (14 detections of B before it leaves the view,
    # its coasting after): the worked answers within 0.5 mm and 0.5 ms
    late = np.zeros(len(rows), bool)
    for r in np.unique(rec):
        idx = np.flatnonzero((rec == r) & res.tracked)
        late[idx[13:]] = True
    err = np.abs(res.pred - true)
    assert late.sum() == 16 + 12 and err[late].max() < 5e-4
    assert np.allclose(true[rec == 0, :2], (0.22, -0.1658)) and np.allclose(
        true[rec == 1, :2], (1.0, -0.2658))
    # a tracker per recording: B alone gives the same predictions
    alone = track_cache(cache, rows[rec == 1], perfect(cache), prior, DRAG_FREE)
    np.testing.assert_array_equal(alone.pred, res.pred[rec == 1])
    assert res.stats.tracks == 2 and res.stats.rejected == 0 and res.stats.ended_lost == 1


def test_the_tracker_meets_the_wind_up_before_the_release(tmp_path):
    """Windows before the release (in_flight False: a ball held still in view) are not
    scored but run through the tracker, as the node sees them: the track starts in the
    hand, and its first window in flight has those detections behind it."""
    def held_then_a(rec, _p):
        p0 = THROWS['throw_a'][2]
        _, u, v, r = _project(CameraModel(), np.asarray(p0))
        for i in range(6):  # 6 windows in the hand, then throw A's flight
            yield Window(events=np.zeros((80, 80)), rgb=None, target=(0.22, -0.1658, 0.6),
                         distance=3.0, window=94 + i,
                         t_end_ns=10**12 + round((0.02 * (i - 6) + T_OFFSET) * 1e9), visible=True,
                         ball_visible=True, ball_uv=(u, v), ball_radius=r, in_flight=False)
        yield from _windows('throw_a')

    path = tmp_path / 'throw_a'
    path.mkdir()
    (path / 'metadata.yaml').write_text('not a bag\n')
    rec = Recording(name='throw_a', path=path, split='test1')
    cache = Cache(build_cache([rec], tmp_path / 'c', source=held_then_a, progress=False)[0])
    rows = cache.samples('test1')[:, 0]
    assert len(cache) == len(rows) + 6 and rows[0] == 6
    config = dataclasses.replace(DRAG_FREE, hand_prior=0.8)
    res = track_cache(cache, rows, perfect(cache), (0.0, 0.0, 0.5), config)
    assert len(res.pred) == len(rows) and res.stats.windows == len(cache)
    flight_seen = int(np.asarray(cache.visible[rows]).sum())
    assert res.stats.detections == 6 + flight_seen and res.stats.tracks == 1
    # one track from the hand on: at its first predicted window in flight it holds the
    # 6 held detections and those of the flight so far
    first = int(np.flatnonzero(res.tracked)[0])
    assert res.updates[first] == 6 + first + 1
    # the same flight without the held windows: the track starts at the release
    free_only = Cache(build_cache([rec], tmp_path / 'c2', source=lambda r, p: _windows(
        'throw_a'), progress=False)[0])
    res2 = track_cache(free_only, free_only.samples('test1')[:, 0], perfect(free_only),
                       (0.0, 0.0, 0.5), config)
    first2 = int(np.flatnonzero(res2.tracked)[0])
    assert res2.updates[first2] == first2 + 1 and res2.stats.windows == len(rows)


def test_evaluate_with_a_tracker_writes_its_tables(throws, tmp_path):
    out = tmp_path / 'docs'
    rows = evaluate(str(throws), 'test1', [], True, str(out), 'seq', pose_hz=100.0,
                    detectors=[('Perfect', perfect(Cache(throws)))], tracker_config=DRAG_FREE,
                    log=lambda *a: None)
    cache = Cache(throws)
    test = cache.samples('test1')[:, 0]
    n = len(test)
    res = track_cache(cache, test, perfect(cache), (-0.25, -0.12625, 0.245), DRAG_FREE)
    tracked = int(res.tracked.sum())
    md = (out / 'seq.md').read_text()
    assert f'Perfect: predicted by its track in {tracked} of {n} windows' in md
    assert '(-0.250 m, -0.126 m, 0.245 s)' in md  # the training median target
    # TTC <= 44 / 100 Hz = 0.44 s: 0.435, 0.415, ..., 0.015 (22 windows) of each throw
    assert "the paper's protocol" in md and f'44 of {n} windows' in md
    assert 'recordings by pose rate (source): 100 Hz (given): 2' in md
    assert 'by source: scenario: 2' in md and 'by class: inside: 1, miss: 1' in md
    assert 'Apex height: not in the cache' in md and 'for 0 of 2 recordings' in md
    assert '## Mean errors by throw class' in md and '| miss |' in md
    assert "## Calibration of the trackers' uncertainty" in md
    assert md.count('# Evaluation on test1') == 2
    table = list(csv.DictReader((out / 'seq.csv').open()))
    assert {r['view'] for r in table} == {'all', 'paper'}
    assert {r['model'] for r in table} == {'Perfect', 'Baseline', 'Floor (one window)',
                                           'Floor (temporal)'}
    assert {r['subset'] for r in table} == {'all', 'visible', 'class inside', 'class miss'}
    n_rows = {(r['view'], r['model']): int(r['n']) for r in table
              if r['range_m'] == 'all' and r['subset'] == 'all'}
    assert len({v for (view, _), v in n_rows.items() if view == 'all'}) == 1
    paper_n = {v for (view, _), v in n_rows.items() if view == 'paper'}
    d = np.asarray(cache.distance[test])
    ttc = np.asarray(cache.targets[test])[:, 2]
    assert paper_n == {int(((ttc <= 0.44) & (d >= 0.2)).sum())}
    # the temporal floor is exact from the third visible window of each throw on
    floor = {r['view']: r for r in table if r['model'] == 'Floor (temporal)' and
             r['subset'] == 'all' and r['range_m'] == 'all'}
    assert float(floor['paper']['pos_mean_mm']) == 0.0
    cal = list(csv.DictReader((out / 'seq_calibration.csv').open()))
    all_cal = next(r for r in cal if r['view'] == 'all' and r['range_m'] == 'all')
    assert int(all_cal['n']) == int((res.tracked & (d >= 0.2)).sum())
    assert len(rows) == len(table)
    for png in ('error_vs_distance', 'pred_vs_true'):
        assert (out / f'seq_{png}.png').stat().st_size > 1000


# ----------------------------------------------------------------------------- checkpoints


def _detector(tmp_path, **cfg):
    torch.manual_seed(0)
    config = ModelConfig(task='detect', **TINY, **cfg)
    return str(save_checkpoint(tmp_path / 'det.pt', build_model(config), config, TargetNorm()))


def test_a_detector_checkpoint_runs_as_detector_and_tracker(tmp_path, capsys):
    cache = make_cache(tmp_path / 'cache', n=16)[0]
    torch.manual_seed(0)
    evs = ModelConfig(**TINY)
    evs_path = str(save_checkpoint(tmp_path / 'evs.pt', build_model(evs), evs, TargetNorm()))
    det = _detector(tmp_path)
    out = tmp_path / 'docs'
    args = ['--data', str(cache), '--split', 'test1', '--model', f'EVS={evs_path}',
            '--model', f'Tracker={det}', '--out-dir', str(out), '--backend', 'torch',
            '--detect-threshold', '0.0']
    # refined detections need the recordings' events: these fake recordings have no bag
    assert main(args) == 2
    err = capsys.readouterr().err
    assert 'cannot refine the detections of throw_004' in err and '--no-refine' in err
    assert main(args + ['--no-refine']) == 0
    printed = capsys.readouterr().out
    assert 'evs-detect-50Hz (torch) + tracker: 16 windows, detection passed in 100 %' in printed
    md = (out / 'eval_test1.md').read_text()
    assert 'Tracker = `det.pt` (evs-detect-50Hz + eva_ros.track.BallTracker' in md
    assert 'not refined)' in md
    assert 'Tracker: predicted by its track in' in md
    rows = list(csv.DictReader((out / 'eval_test1.csv').open()))
    n_all = {r['model']: r['n'] for r in rows if r['range_m'] == 'all' and r['subset'] == 'all'
             and r['view'] == 'all'}
    assert n_all['EVS'] == n_all['Tracker']  # the same windows
    assert (out / 'eval_test1_calibration.csv').is_file()


def test_sequence_evaluation_errors(tmp_path, capsys):
    cache = make_cache(tmp_path / 'cache', n=8)[0]
    det = _detector(tmp_path, event_width=640, event_height=480)
    with pytest.raises(ConfigError, match=r"recording 'throw_004' has a 320x320 event camera, "
                                          r'the detector was trained on 640x480'):
        evaluate(str(cache), 'test1', [('D', det)], False, str(tmp_path), 'x', backend='torch',
                 log=lambda *a: None)
    assert main(['--data', str(cache), '--baseline', '--pose-hz', '0']) == 2
    assert 'pose rate 0.0 Hz must be a positive number' in capsys.readouterr().err
    assert main(['--data', str(cache), '--baseline', '--detect-threshold', '1.5']) == 2
    assert 'detection threshold 1.5 must be in [0, 1]' in capsys.readouterr().err
    with pytest.raises(ConfigError, match=r'detections of 8 windows must have shape \(8, 7\)'):
        track_cache(Cache(cache), Cache(cache).samples('test1')[:, 0],
                    lambda r: np.zeros((len(r), 3)), (0.0, 0.0, 0.5))


def test_the_compression_report_refuses_a_detector(tmp_path):
    from eva_ros.learn.reports import report_rows

    cache = make_cache(tmp_path / 'cache', n=8)[0]
    with pytest.raises(ConfigError, match=r"model 'D' \(evs-detect-50Hz\) is a ball detector"):
        report_rows(str(cache), 'test1', [('D', _detector(tmp_path))], log=lambda *a: None)


# ----------------------------------------------------------------------------- throws


def test_throw_info_from_a_bundled_bag_and_from_the_label():
    bag = REPO / 'bags' / 'throw_000'
    from eva_ros.bag.reader import Bag
    from eva_ros.topics import SCENARIO

    with Bag(bag) as b:
        doc = json.loads(next(iter(b.messages([SCENARIO.name]))).msg.data)
    info = throw_info({'name': 'throw_000', 'path': str(bag), 'meta': {}}, (0.0, 0.0, 0.5))
    assert info.category == doc['scenario']['throw']['category'] and \
        info.category_from == 'scenario'
    assert info.apex_m == doc['scenario']['throw']['elevation'] > 0
    assert (info.pose_hz, info.pose_hz_from) == (200.0, 'scenario')
    given = throw_info({'path': str(bag), 'meta': {}}, (0.0, 0.0, 0.5), pose_hz=120.0)
    assert (given.pose_hz, given.pose_hz_from) == (120.0, 'given')
    none = throw_info({'path': str(REPO / 'no_such_bag'), 'meta': {}}, (0.5, -0.1, 0.3))
    assert (none.category, none.category_from) == ('outside', 'label')
    assert math.isnan(none.apex_m) and (none.pose_hz, none.pose_hz_from) == (200.0, 'assumed')
    assert 'does not exist' in none.bag_error
    assert [label_category(*p) for p in ((0.3, -0.3), (0.31, 0.0), (0.0, 0.75), (0.0, -0.76))] \
        == ['inside', 'outside', 'outside', 'miss']
    assert pose_rate(np.arange(10) * 5_000_000) == pytest.approx(200.0)
    assert pose_rate(np.array([0, 10_000_000, 20_000_000, 20_000_000, 50_000_000])) == \
        pytest.approx(100.0)  # median interval 10 ms; a repeated stamp is ignored
    assert math.isnan(pose_rate(np.array([7])))
