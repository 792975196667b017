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
    """Collision at (y, z) = (0.1, -0.2) m at t = 1 s after stamp 0; distance 2 m/s * TTC."""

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
    est = {s0: (1, 0.11, -0.19, cov, 1.01, 0.005),  # tracking
           s1: (2, 0.13, -0.16, cov, 0.75, 0.06),  # coasting
           s2: (0, math.nan, math.nan, nan2, math.nan, math.nan),  # no ball
           s3: (1, 0.0, 0.0, cov, 0.0, 0.1)}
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
