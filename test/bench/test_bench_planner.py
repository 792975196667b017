"""bench/bench_planner.py without ROS: bad options end in one line and exit 2, and the
scoring of received windows against the truth (hand-worked answers)."""

import math
import re

import numpy as np
import pytest
from script_helpers import loaded_script


@pytest.fixture(scope='module')
def bench():
    with loaded_script('bench/bench_planner.py') as module:
        yield module


@pytest.mark.parametrize('argv, message', [
    (['--throws', '0'], r'^bench_planner: --throws 0 must be at least 1$'),
    (['--rate', '0'], r'^bench_planner: --rate 0 must be in \[0.01, 100\]$'),
    (['--jobs', '0'], r'^bench_planner: --jobs 0 must be at least 1$'),
    (['--model', '/no/such/model.onnx'], r"^bench_planner: model '/no/such/model.onnx' does "
                                         r'not exist'),
    (['--model', 'evs-int8', '--bags', '/no/such/bags'],
     r"^bench_planner: --bags '/no/such/bags' does not exist$"),
])
def test_bad_options_one_line(bench, capsys, argv, message):
    assert bench.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1
    assert re.search(message, err.strip())


class FakeTruth:
    """Collision at (y, z) = (0.1, -0.2) m at t = 1 s after stamp 0; distance 2 m/s * TTC;
    no release known (a real recording) unless set."""

    release_ns = None

    def at(self, stamp_ns):
        ttc = 1.0 - stamp_ns * 1e-9
        return 0.1, -0.2, ttc, 2.0 * ttc


def test_score_known_answers(bench):
    ms = 10**6
    # windows ending at 0 s (TTC 1 s, 2 m), 0.2 s (TTC 0.8 s, 1.6 m), 0.9 s (TTC 0.1 s,
    # 0.2 m: no prediction, the tracker has no ball) and 1.1 s (after the collision)
    s0, s1, s2, s3 = 0, 200 * ms, 900 * ms, 1100 * ms
    points = {s0: (0.11, -0.19), s1: (0.13, -0.16), s3: (0.0, 0.0)}
    ttcs = {s0: 1.01, s1: 0.75, s3: 0.0}
    cov = np.diag([0.04**2, 0.02**2])  # std 40 mm in y, 20 mm in z
    nan2 = np.full((2, 2), math.nan)
    est = {s0: (1, 0.11, -0.19, cov, 1.01, 0.005, False),  # tracking, a crossing
           s1: (2, 0.13, -0.16, cov, 0.75, 0.06, True),  # coasting, a closest approach
           s2: (0, math.nan, math.nan, nan2, math.nan, math.nan, False),  # no ball
           s3: (1, 0.0, 0.0, cov, 0.0, 0.1, False)}
    r = bench.Throw('t', 'inside', 'm')
    bench.score(r, FakeTruth(), points, ttcs, est)
    assert r.all_windows == 4  # s3 arrived but lies after the collision: not scored
    np.testing.assert_allclose(r.dist, [2.0, 1.6, 0.2])
    assert list(r.pred) == [True, True, False]
    # errors (10, 10) mm and (30, 40) mm; TTC 10 ms and 50 ms off
    np.testing.assert_allclose(r.pos_mm[:2], [math.hypot(10, 10), 50.0])
    np.testing.assert_allclose(r.ttc_ms[:2], [10.0, 50.0])
    assert math.isnan(r.pos_mm[2]) and math.isnan(r.ttc_ms[2])
    # d^2 = (10/40)^2 + (10/20)^2 = 0.3125 <= 2.30: inside; TTC 10 ms > 5 ms: outside.
    # d^2 = (30/40)^2 + (40/20)^2 = 4.5625 > 2.30: outside; y 30 <= 40 mm in, z 40 > 20
    # mm out; TTC 50 <= 60 ms in.
    assert list(r.covered) == [True, True, False]
    assert list(r.in_ellipse) == [True, False, False]
    assert list(r.in_y) == [True, True, False]
    assert list(r.in_z) == [True, False, False]
    assert list(r.in_ttc) == [False, True, False]
    np.testing.assert_allclose(r.sd_m[:2], [0.04, 0.04])  # the larger axis: y's 40 mm
    assert math.isnan(r.sd_m[2])
    assert list(r.closest) == [False, True, False]


def test_trust_table_keeps_the_confident_predictions(bench):
    # four predicted windows with SDs 30, 80, 300 and 2000 mm and errors 10, 20, 100 and
    # 900 mm (TTC 5, 10, 50, 400 ms); a fifth without a covariance (no ball)
    covered = np.array([True, True, True, True, False])
    sd = np.array([0.03, 0.08, 0.3, 2.0, math.nan])
    pos = np.array([10.0, 20.0, 100.0, 900.0, math.nan])
    ttc = np.array([5.0, 10.0, 50.0, 400.0, math.nan])
    lines = bench.trust_table(covered, sd, pos, ttc).splitlines()
    assert lines[0].startswith('a planner acting only on predictions')
    assert lines[1].split() == ['50', 'mm:', '1', 'of', '4', '(25%),', '10', 'mm', '/', '5', 'ms']
    assert lines[2].split()[2] == '2' and lines[2].split()[6:8] == ['15', 'mm']  # <= 100 mm
    assert lines[4].split()[2] == '3' and lines[4].split()[6:8] == ['43', 'mm']  # <= 500 mm
    assert lines[5].split()[2] == '3'  # the 2 m one never kept
    empty = bench.trust_table(np.zeros(2, bool), np.full(2, math.nan), np.zeros(2), np.zeros(2))
    assert '0 of 0' in empty and '- mm' in empty


def test_windows_before_the_release_are_apart(bench):
    ms = 10**6
    truth = FakeTruth()
    truth.release_ns = 150 * ms  # the ball leaves the hand at 0.15 s
    # windows ending at 0.1 s (starts in the hand), 0.16 s (starts at -0.04 s: in the hand),
    # 0.17 s (starts at 0.15 s: in flight) and 0.3 s; a prediction for the first and last
    points = {100 * ms: (0.5, -0.2), 300 * ms: (0.1, -0.1)}
    ttcs = {100 * ms: 0.5, 300 * ms: 0.7}
    est = {s: (0, math.nan, math.nan, np.full((2, 2), math.nan), math.nan, math.nan)
           for s in (160 * ms, 170 * ms)}
    r = bench.Throw('t', 'inside', 'm')
    bench.score(r, truth, points, ttcs, est)
    assert r.all_windows == 4 and r.held == 2
    assert list(r.held_pred) == [True, False]
    np.testing.assert_allclose(r.held_pos_mm[:1], [400.0])  # 0.5 m vs 0.1 m in y
    np.testing.assert_allclose(r.held_ttc_ms[:1], [400.0])  # 0.5 s vs TTC 0.9 s
    np.testing.assert_array_equal(r.stamps, [170 * ms, 300 * ms])
    assert list(r.pred) == [False, True]
    np.testing.assert_allclose(r.pos_mm[1], 100.0)
    # without a release (a real recording): every window in the flight's count
    r = bench.Throw('t', 'inside', 'm')
    bench.score(r, FakeTruth(), points, ttcs, est)
    assert r.held == 0 and len(r.pred) == 4


def test_side_by_side_on_the_windows_both_predicted(bench, capsys):
    def throw(stamps, pred, pos):
        return bench.Throw('t', 'inside', 'm', stamps=np.array(stamps, np.int64),
                           dist=np.full(len(stamps), 1.0), pred=np.array(pred),
                           pos_mm=np.array(pos, float), ttc_ms=np.array(pos, float) / 10)
    tracker = throw([1, 2, 3], [False, True, True], [math.nan, 100.0, 300.0])
    every = throw([1, 2, 3], [True, True, True], [50.0, 200.0, 600.0])
    bench.side_by_side({'track': [tracker], 'paper': [every]})
    out = capsys.readouterr().out
    assert 'the 2 windows both predicted: track 200 mm / 20 ms, paper 400 mm / 40 ms' in out
