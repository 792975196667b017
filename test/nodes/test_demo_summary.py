"""The demo's summary without ROS: a prediction a window for the paper's models, and for a
tracker the windows it predicted with what its state was elsewhere."""

import threading

from eva_ros.nodes.demo import _summary
from eva_ros.topics import EVENTS, IMAGES


class FakeListener:
    def __init__(self, diag):
        self.lock = threading.Lock()
        self.counts = {EVENTS.name: 240, IMAGES.name: 11}
        self.diag = diag


ROWS = [(i * 20_000_000, 0.1, -0.2, 0.5 - 0.02 * i, 0.1, -0.2, 0.5 - 0.02 * i, 1.0)
        for i in range(5)]


def test_a_prediction_a_window_for_the_paper_models(capsys):
    _summary(ROWS, None, FakeListener({'latency p50 ms': '2.1'}), 'replayed', 'fusion')
    out = capsys.readouterr().out
    assert 'predictions: 5 over 0.10 s of sensor time = 50.0 Hz (one per 20 ms window)' in out


def test_a_tracker_says_where_it_did_not_predict(capsys):
    diag = {'tracks': '1', 'in-hand windows': '3', 'coasting windows': '2'}
    _summary(ROWS, None, FakeListener(diag), 'replayed', 'track-evs')
    out = capsys.readouterr().out
    assert ('predictions: 5 over 0.10 s of sensor time, while the tracker had a free-flying '
            'track (3 windows in the hand, 2 coasting; collision_estimate every window)') in out
    assert 'one per 20 ms window' not in out


class FakeTruth:
    def __init__(self, release_ns):
        self.release_ns = release_ns


def test_the_windows_before_the_release_are_shown_apart(capsys):
    # windows end at 0, 20, ..., 80 ms; released at 30 ms: the windows ending at 60 and
    # 80 ms start after it, the three before are the hold and wind-up
    rows = [(i * 20_000_000, 0.1 + (0.3 if i < 3 else 0.0), -0.2, 0.5 - 0.02 * i, 0.1, -0.2,
             0.5 - 0.02 * i, 1.0) for i in range(5)]
    _summary(rows, FakeTruth(30_000_000), FakeListener({}), 'replayed', 'fusion')
    out = capsys.readouterr().out
    assert ('errors while the ball flies (from the release on, true TTC in (0, 3] s): 2 windows; '
            'before the release (the hold and wind-up, not scored): 3 predictions, 300 mm / 0 ms '
            'off the collision that followed') in out
    (line,) = [x for x in out.splitlines() if x.strip().startswith('all')]
    assert line.split()[1:3] == ['2', '0']  # two windows, 0 mm


def test_without_a_release_time_every_window_in_flight_counts(capsys):
    _summary(ROWS, FakeTruth(None), FakeListener({}), 'replayed', 'fusion')
    out = capsys.readouterr().out
    assert 'true TTC in (0, 3] s): 5 windows\n' in out


def test_a_trackers_rows_carry_its_sds_and_the_summary_its_coverage(capsys):
    from eva_ros.nodes.demo import _print_row

    # errors 0.1 m in y (SD 0.2: inside), 0.3 m in z (SD 0.2: outside), 50 ms in TTC
    # (SD 0.1 s on two rows, 0.01 s on the other two)
    rows = [(i * 20_000_000, 0.2, 0.1, 0.5 - 0.02 * i + 0.05, 0.1, -0.2, 0.5 - 0.02 * i, 1.0,
             0.2, 0.2, 0.1 if i < 2 else 0.01, 0.25 * (i + 1), 1 if i < 3 else 2)
            for i in range(4)]
    _print_row(rows[0], None, 1, 0)
    line = capsys.readouterr().out.split()
    assert line[-4:] == ['200', '200', '100', 'plane']  # sd y mm, sd z mm, sd ms, point
    _print_row(rows[3], None, 1, 0)
    assert capsys.readouterr().out.split()[-1] == 'closest'  # a closest approach
    _summary(rows, FakeTruth(None), FakeListener({}), 'replayed', 'track-evs')
    out = capsys.readouterr().out
    assert ('the truth within one of its predicted SDs (68 % if calibrated), those windows: '
            'y 100%, z 0%, TTC 50%') in out
    # the point's larger-axis SDs 0.25, 0.5, 0.75, 1 m: two kept at 0.5 m, all four at 1 m
    rows_out = {x.split()[0]: ' '.join(x.split()) for x in out.splitlines()
                if x.strip().endswith(' ms') and 'mm:' in x}
    assert rows_out['500'] == '500 mm: 2 of 4 (50%), 316 mm / 50 ms'
    assert rows_out['1000'] == '1000 mm: 4 of 4 (100%), 316 mm / 50 ms'
    assert ("points: 3 crossings of the drone's plane, 1 closest approaches (the plane not "
            'crossed within the horizon)') in out


def test_the_paper_models_rows_have_no_sd_columns(capsys):
    from eva_ros.nodes.demo import _print_row

    _print_row(ROWS[0], None, 1, 0)
    assert len(capsys.readouterr().out.split()) == 10
    _summary(ROWS, FakeTruth(None), FakeListener({}), 'replayed', 'fusion')
    assert 'predicted SDs' not in capsys.readouterr().out
