"""Properties of the tracker with its hand model (hypothesis): whatever the wind-up, the
release and the detection noise, a step never raises, the hand's probability stays in
[0, 1] and never comes back once dropped, the covariance stays symmetric positive
definite, and a prediction comes only with a state that has one."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from track_helpers import fly, project, visible

from eva_ros.track import DRAG_K, GRAVITY, BallDetection, BallTracker, CameraModel, TrackerConfig

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)
WINDOW_S = 0.02


@SETTINGS
@given(release=st.tuples(st.floats(1.5, 3.5), st.floats(-0.6, 0.6), st.floats(-0.5, 0.8)),
       speed=st.floats(2.0, 8.0), up=st.floats(-0.5, 3.0),
       wind=st.one_of(st.just(0.0), st.floats(0.05, 0.3)),
       hold=st.integers(0, 5), noise=st.floats(0.0, 3.0), drop=st.floats(0.0, 0.5),
       seed=st.integers(0, 2**16))
def test_any_wind_up_and_flight_keeps_the_tracker_sound(release, speed, up, wind, hold, noise,
                                                        drop, seed):
    cam = CameraModel()
    p_rel = np.array(release)
    v_rel = np.array([-speed, -p_rel[1] * speed / p_rel[0], up])
    start = p_rel - 0.5 * v_rel * wind
    times = np.arange(0.0, hold * WINDOW_S + wind + 0.6, WINDOW_S)
    rng = np.random.default_rng(seed)
    tracker = BallTracker(TrackerConfig(), cam)
    dropped = False
    for t in times:
        s = t - hold * WINDOW_S  # time since the wind-up began
        if s < 0:
            p = start
        elif s < wind:
            p = start + 0.5 * (v_rel / wind) * s * s
        else:
            p = fly(tuple(p_rel), tuple(v_rel), DRAG_K, GRAVITY, [s - wind])[0][0]
        det = None
        if p[0] > 0.2 and rng.random() >= drop:
            uvr = project(cam, p)
            if visible(cam, uvr):
                u, v, r = uvr
                det = BallDetection(u + rng.normal(0, noise), v + rng.normal(0, noise),
                                    max(0.5, r + rng.normal(0, 0.3 * noise)))
        est = tracker.step(float(t), det)
        h = tracker.hand_probability
        assert 0.0 <= h <= 1.0
        if est.state != 'no_ball' and est.n_updates == 1:
            dropped = False  # a new track: in the hand with hand_prior again
        if dropped:
            assert h == 0.0  # once dropped, the hand model does not come back in a track
        dropped = dropped or (est.state != 'no_ball' and h == 0.0)
        if est.state == 'no_ball':
            dropped = False
        predicted = est.state in ('tracking', 'coasting')
        assert predicted == math.isfinite(est.y_m) == math.isfinite(est.ttc_s)
        if predicted:
            assert np.all(np.isfinite(est.cov_yz)) and est.ttc_std_s >= 0.0
        if est.state != 'no_ball':
            cov = tracker.covariance
            assert np.allclose(cov, cov.T)
            assert np.linalg.eigvalsh(cov).min() > -1e-12 * max(1.0, np.abs(cov).max())
