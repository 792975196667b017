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
