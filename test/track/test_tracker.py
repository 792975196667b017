"""The tracker: convergence on exact detections, calibration under noise, coasting,
track starts and ends, gating, errors.

Truths are flown by the tests' own RK4 (track_helpers) and projected with CameraModel;
the crossing of x = 0 is found on that reference flight, not by the code under test.
"""

import dataclasses
import math

import numpy as np
import pytest
from track_helpers import fly, project, sample_throw, true_crossing, visible

from eva_ros.errors import ConfigError, WindowError
from eva_ros.track import (
    DRAG_K,
    GRAVITY,
    TRACK_STATES,
    BallDetection,
    BallTracker,
    CameraModel,
    TrackerConfig,
    flight,
)

WINDOW_S = 0.02
EXACT = dict(sigma_uv_px=0.01, sigma_r_px=0.01)  # detections known to be (nearly) exact
FREE = dict(hand_prior=0.0)  # no hand model: every track is free flight from its start
THROW = ((3.0, 0.2, 0.1), (-6.0, -0.3, 2.0))  # the labels' worked drag example
TILTED = CameraModel(fx=225.0, fy=231.0, cx=161.2, cy=158.3, position=(0.08, -0.02, 0.05),
                     rpy=(0.02, -0.15, 0.1))


def _windows(p0, v0, k, g, cam, t_end=None):
    """Window times (s), true positions (n, 3) and exact detections (None: not visible)."""
    tc, _, _ = true_crossing(p0, v0, k, g)
    times = np.arange(0.0, (t_end if t_end is not None else tc + 0.2), WINDOW_S)
    pos, _ = fly(p0, v0, k, g, times)
    dets = []
    for p in pos:
        uvr = project(cam, p)
        dets.append(BallDetection(*uvr) if visible(cam, uvr) else None)
    return times, pos, dets


@pytest.mark.parametrize('cam', [CameraModel(), TILTED], ids=['default', 'tilted'])
@pytest.mark.parametrize('drag', [False, True], ids=['drag-free', 'drag'])
def test_exact_detections_converge_to_the_true_crossing(cam, drag):
    k, g = (DRAG_K, GRAVITY) if drag else (0.0, 9.81)
    config = TrackerConfig(drag_k=k, gravity=g, drag_k_std=0.007 if drag else 0.0, **EXACT,
                           **FREE)
    tc, yc, zc = true_crossing(*THROW, k, g)
    if not drag:  # the parabola: x = 3 - 6t = 0 at 0.5 s
        assert (tc, yc, zc) == pytest.approx((0.5, 0.05, 0.1 + 1.0 - 4.905 * 0.25), abs=1e-9)
    times, _, dets = _windows(*THROW, k, g, cam, t_end=0.4)
    tracker = BallTracker(config, cam)
    errors = []
    for t, det in zip(times, dets, strict=True):
        est = tracker.step(t, det)
        assert est.state == 'tracking' and est.case == 'crossing'
        errors.append((est.n_updates, est.y_m - yc, est.z_m - zc, est.ttc_s - (tc - t)))
    for n, dy, dz, dt in errors:
        if n >= 5:  # ~5 windows: within a few mm and ms
            assert abs(dy) < 2e-3 and abs(dz) < 3e-3 and abs(dt) < 1e-3, (n, dy, dz, dt)
    _, dy, dz, dt = errors[-1]  # 20 windows: well under a millimetre
    assert abs(dy) < 2e-4 and abs(dz) < 3e-4 and abs(dt) < 1e-4
    st = tracker.stats
    assert st.tracks == 1 and st.rejected == 0 and st.updates == len(times) - 1


def _coverage(seeds, vary_k):
    """Normalised errors of (y, z) and TTC over tracking windows with >= 5 updates of
    seeded noisy throws: Mahalanobis d^2 of (y, z), |e_y| / sd, |e_z| / sd, |e_t| / sd."""
    # the filter's own uncertainty (the shipped output_sigma_scale calibrates the
    # refined detections of the simulator's recordings, test_output_sigma_scale)
    cam, config = CameraModel(), TrackerConfig(output_sigma_scale=(1.0, 1.0, 1.0))
    rows, sizes = [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        k = rng.uniform(0.0653, 0.0897) if vary_k else config.drag_k  # the simulator's Cd
        p0, v0 = sample_throw(rng, config.gravity)
        tc, yc, zc = true_crossing(p0, v0, k, config.gravity)
        times = np.arange(0.0, tc, WINDOW_S)
        pos, _ = fly(p0, v0, k, config.gravity, times)
        tracker = BallTracker(config, cam)
        for t, p in zip(times, pos, strict=True):
            uvr = project(cam, p)
            det = None
            if visible(cam, uvr):
                u, v, r = np.asarray(uvr) + rng.normal(0.0, (1.0, 1.0, 0.5))
                det = BallDetection(u, v, r)  # the tracker's default sigmas
            est = tracker.step(t, det)
            if est.state == 'tracking' and est.n_updates >= 5 and est.case == 'crossing':
                e = np.array([est.y_m - yc, est.z_m - zc])
                sd = np.sqrt(np.diag(est.cov_yz))
                rows.append((e @ np.linalg.solve(est.cov_yz, e), *(np.abs(e) / sd),
                             abs(est.ttc_s - (tc - t)) / est.ttc_std_s))
                sizes.append(sd)
    return np.array(rows), np.array(sizes)


@pytest.mark.parametrize('vary_k', [False, True], ids=['k-known', 'k-of-the-simulator'])
def test_noisy_detections_give_calibrated_uncertainty(vary_k):
    """40 seeded throws, noise 1 px on the centre and 0.5 px on the radius. For a Gaussian
    error the 1-sigma interval of one coordinate holds 68.3 %, 2 sigma 95.4 %; the
    ellipses d^2 <= 2.30 and 5.99 (chi^2, 2 dof) hold 68.3 % and 95 %. Seen on seeds
    0-119: 71-84 % and 94-99 %, slightly conservative (the velocity prior is broader
    than these throws; k's spread is carried even when k is known). A covariance off by
    a factor 2 either way would give ~44 % or ~90 % inside the 68 % ellipse and fail."""
    r, sd = _coverage(range(40), vary_k)
    assert len(r) > 400
    for name, inside in [('ellipse 68', r[:, 0] <= 2.30), ('y 1 sd', r[:, 1] <= 1),
                         ('z 1 sd', r[:, 2] <= 1), ('ttc 1 sd', r[:, 3] <= 1)]:
        assert 0.55 <= inside.mean() <= 0.88, (name, inside.mean())
    for name, inside in [('ellipse 95', r[:, 0] <= 5.99), ('y 2 sd', r[:, 1] <= 2),
                         ('z 2 sd', r[:, 2] <= 2), ('ttc 2 sd', r[:, 3] <= 2)]:
        assert 0.88 <= inside.mean() <= 0.995, (name, inside.mean())
    # not calibrated by being vague: median sd ~2 cm (y), ~10 cm (z: depth from size)
    assert np.median(sd[:, 0]) < 0.04 and np.median(sd[:, 1]) < 0.15


def _run(tracker, times, dets):
    return [tracker.step(t, d) for t, d in zip(times, dets, strict=True)]


def test_coasting_keeps_the_prediction_and_reacquires():
    times, _, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel(), t_end=0.4)
    tc, yc, zc = true_crossing(*THROW, DRAG_K, GRAVITY)
    dropped = [d if not 8 <= i < 13 else None for i, d in enumerate(dets)]
    tracker = BallTracker(TrackerConfig(**EXACT))
    out = _run(tracker, times, dropped)
    before, gap, after = out[7], out[8:13], out[13:]
    assert before.state == 'tracking'
    assert [e.state for e in gap] == ['coasting'] * 5
    assert [e.windows_since_update for e in gap] == [1, 2, 3, 4, 5]
    assert all(e.n_updates == 8 for e in gap)
    # more uncertain than with the detections (the state's covariance grows: next test)
    clean = _run(BallTracker(TrackerConfig(**EXACT)), times, dets)[8:13]
    for e, c in zip(gap, clean, strict=True):
        assert np.trace(e.cov_yz) > np.trace(c.cov_yz) and e.ttc_std_s > c.ttc_std_s
    assert np.trace(gap[-1].cov_yz) > 2 * np.trace(clean[-1].cov_yz)
    for e, t in zip(gap, times[8:13], strict=True):  # still close: a few mm, ms
        assert abs(e.y_m - yc) < 3e-3 and abs(e.z_m - zc) < 5e-3
        assert abs(e.ttc_s - (tc - t)) < 2e-3
    assert after[0].state == 'tracking' and after[0].n_updates == 9
    assert after[0].windows_since_update == 0
    assert tracker.stats.tracks == 1 and tracker.stats.rejected == 0


def test_coasting_grows_the_state_covariance():
    times, _, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel(), t_end=0.3)
    tracker = BallTracker(TrackerConfig(**EXACT))
    _run(tracker, times[:8], dets[:8])
    traces = [np.trace(tracker.covariance[:3, :3])]
    for t in times[8:13]:
        est = tracker.step(t, None)
        traces.append(np.trace(tracker.covariance[:3, :3]))
        assert est.state == 'coasting'
    assert all(b > a for a, b in zip(traces, traces[1:], strict=False))


def test_coasting_longer_than_the_limit_ends_the_track():
    times, _, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel(), t_end=0.4)
    tracker = BallTracker(TrackerConfig(max_coast_s=0.1))
    lost = [d if i < 6 else None for i, d in enumerate(dets)]
    states = [e.state for e in _run(tracker, times, lost)]
    # the last update at window 5; coasting through 0.1 s (windows 6-10), ended at 11
    assert states[5] == 'tracking' and states[6:11] == ['coasting'] * 5
    assert set(states[11:]) == {'no_ball'}
    assert tracker.stats.ended_lost == 1


def test_the_track_ends_after_the_ball_passes_the_plane():
    times, pos, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel())
    tracker = BallTracker()
    out = _run(tracker, times, dets)
    states = [e.state for e in out]
    first_gone = states.index('no_ball')
    margin = TrackerConfig().pass_margin_m
    assert pos[first_gone - 1, 0] > -margin - 0.15 and pos[first_gone, 0] < -margin + 0.15
    assert set(states[first_gone:]) == {'no_ball'}
    assert 'coasting' in states[:first_gone]  # too close to be seen, then behind the camera
    assert tracker.stats.ended_passed == 1 and tracker.stats.tracks == 1
    nan = out[-1]
    assert math.isnan(nan.y_m) and math.isnan(nan.ttc_s) and nan.case == ''
    assert nan.n_updates == 0 and np.isnan(nan.cov_yz).all()


def test_a_crossing_just_past_is_reported_with_a_negative_ttc():
    times, _, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel())
    tc, yc, zc = true_crossing(*THROW, DRAG_K, GRAVITY)
    tracker = BallTracker(TrackerConfig(**EXACT))
    for t, d in zip(times, dets, strict=True):
        est = tracker.step(t, d)
        if est.state != 'no_ball' and t > tc:
            assert est.ttc_s < 0 and est.ttc_s == pytest.approx(tc - t, abs=2e-3)
            assert (est.y_m, est.z_m) == pytest.approx((yc, zc), abs=5e-3)


def test_reset_drops_the_track_and_the_next_detection_starts_one():
    times, _, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel(), t_end=0.3)
    tracker = BallTracker(TrackerConfig(**FREE))
    _run(tracker, times[:6], dets[:6])
    assert tracker.state == 'tracking'
    tracker.reset()
    assert tracker.state == 'no_ball'
    assert tracker.step(0.0, None).state == 'no_ball'  # time may start again after reset
    est = tracker.step(0.02, dets[1])
    assert est.state == 'tracking' and est.n_updates == 1
    st = tracker.stats
    assert st.resets == 1 and st.tracks == 2 and st.restarts == 0


def test_a_stamp_going_backwards_restarts_and_says_so():
    times, _, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel(), t_end=0.3)
    tracker = BallTracker(TrackerConfig(**FREE))
    _run(tracker, times[:6], dets[:6])
    est = tracker.step(0.0, dets[0])  # the bag looped
    assert est.state == 'tracking' and est.n_updates == 1
    assert tracker.stats.restarts == 1 and tracker.stats.tracks == 2


def test_an_outlier_is_gated_out_and_counted():
    times, _, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel(), t_end=0.4)
    clean = _run(BallTracker(TrackerConfig(**EXACT)), times, dets)
    bad = list(dets)
    d = bad[9]
    bad[9] = BallDetection(d.u + 30.0, d.v - 20.0, d.r * 1.5)  # another blob
    tracker = BallTracker(TrackerConfig(**EXACT))
    out = _run(tracker, times, bad)
    assert out[9].state == 'coasting' and out[9].windows_since_update == 1
    assert tracker.stats.rejected == 1 and tracker.stats.tracks == 1
    assert out[10].state == 'tracking'
    for a, b in zip(clean[10:], out[10:], strict=True):
        assert abs(a.y_m - b.y_m) < 1e-3 and abs(a.z_m - b.z_m) < 1e-3
        assert abs(a.ttc_s - b.ttc_s) < 1e-3


def test_rejects_in_a_row_end_the_track_and_start_a_new_one():
    times, _, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel(), t_end=0.3)
    tracker = BallTracker(TrackerConfig(max_rejects=3, **FREE))
    _run(tracker, times[:6], dets[:6])
    other = BallDetection(40.0, 250.0, 12.0)  # a second ball, elsewhere
    states = [tracker.step(t, other).state for t in times[6:9]]
    assert states == ['coasting', 'coasting', 'tracking']
    st = tracker.stats
    assert st.ended_rejects == 1 and st.rejected == 3 and st.tracks == 2


def test_a_ball_moving_away_gets_its_closest_approach():
    p0, v0 = (1.5, 0.3, 0.2), (2.0, 0.0, 1.0)
    times = np.arange(0.0, 0.2, WINDOW_S)
    pos, _ = fly(p0, v0, DRAG_K, GRAVITY, times)
    tracker = BallTracker(TrackerConfig(**EXACT, **FREE))
    for t, p in zip(times, pos, strict=True):
        est = tracker.step(t, BallDetection(*project(CameraModel(), p)))
    assert est.case == 'closest'
    assert est.ttc_s == pytest.approx(0.0, abs=1e-3)  # it only gets further: now
    assert (est.y_m, est.z_m) == pytest.approx((pos[-1, 1], pos[-1, 2]), abs=2e-3)
    # the point is the ball's, in front of the drone: not on its plane
    assert est.x_m == pytest.approx(pos[-1, 0], abs=5e-3) and est.x_m > 1.5


def test_a_crossing_is_on_the_drones_plane_and_no_point_has_no_x():
    p0, v0 = (2.0, 0.2, 0.1), (-6.0, 0.0, 1.0)
    times = np.arange(0.0, 0.1, WINDOW_S)
    pos, _ = fly(p0, v0, DRAG_K, GRAVITY, times)
    tracker = BallTracker(TrackerConfig(**EXACT, **FREE))
    assert math.isnan(tracker.step(-WINDOW_S, None).x_m)  # no_ball
    for t, p in zip(times, pos, strict=True):
        est = tracker.step(t, BallDetection(*project(CameraModel(), p)))
    assert est.case == 'crossing' and est.x_m == 0.0


def test_with_the_hand_model_a_first_free_flight_away_from_the_drone_is_not_taken():
    # A thrown object comes at the drone: a track whose free flight, once the likelier,
    # recedes was started wrong (on the hand's inflated radius, the depth too short, its
    # next detections read as a ball moving away) or follows a ball that is no threat.
    # It stays in_hand, with no collision point ("closest approach now", TTC 0, was
    # published for it); without the hand model the same flight gets its closest approach.
    p0, v0 = (1.5, 0.3, 0.2), (2.0, 0.0, 1.0)
    times = np.arange(0.0, 0.3, WINDOW_S)
    pos, _ = fly(p0, v0, DRAG_K, GRAVITY, times)
    tracker = BallTracker(TrackerConfig(**EXACT))
    estimates = [tracker.step(t, BallDetection(*project(CameraModel(), p)))
                 for t, p in zip(times, pos, strict=True)]
    assert tracker.hand_probability < TrackerConfig().hand_threshold  # free flight likelier
    assert all(e.state == 'in_hand' and math.isnan(e.ttc_s) and e.case == ''
               and math.isnan(e.x_m) for e in estimates)
    assert estimates[-1].n_updates == len(times)


# the filter's own uncertainty, detections of 0.5 px and 0.2 px of noise, as they are
CLOSEST = TrackerConfig(sigma_uv_px=0.5, sigma_r_px=0.2, output_sigma_scale=(1.0, 1.0, 1.0),
                        **FREE)


def _track_quiet_detections(p0, v0, config, rng):
    """A tracker of ``config`` after 0.2 s of detections of the flight (p0, v0) with the
    noise ``config`` assumes, and its last estimate."""
    times = np.arange(0.0, 0.2, WINDOW_S)
    pos, _ = fly(p0, v0, DRAG_K, GRAVITY, times)
    tracker = BallTracker(config)
    for t, p in zip(times, pos, strict=True):
        u, v, r = project(CameraModel(), p)
        est = tracker.step(t, BallDetection(u + rng.normal(0, config.sigma_uv_px),
                                            v + rng.normal(0, config.sigma_uv_px),
                                            r + rng.normal(0, config.sigma_r_px)))
    return tracker, est


def test_a_receding_ball_gets_the_spread_of_its_closest_approach_time_not_zero():
    # Every sigma point of a ball believed receding has its closest approach now: clipped
    # to the same 0, they once gave a TTC standard deviation of exactly 0 s. The spread
    # is that of the instant of the closest approach, past or future: here, to first
    # order, of -p.v / |v|^2 over the track's state distribution (Monte Carlo).
    rng = np.random.default_rng(3)
    tracker, est = _track_quiet_detections((1.5, 0.3, 0.2), (2.0, 0.0, 1.0), CLOSEST, rng)
    assert est.state == 'tracking' and est.case == 'closest'
    assert est.ttc_s == pytest.approx(0.0, abs=1e-3)
    draws = rng.multivariate_normal(tracker.mean, tracker.covariance, 20000)
    p, v = draws[:, :3], draws[:, 3:]
    past = -np.einsum('ij,ij->i', p, v) / np.einsum('ij,ij->i', v, v)
    assert np.mean(past < 0) > 0.999  # receding in (nearly) every draw: all clipped to 0
    assert est.ttc_std_s == pytest.approx(float(np.std(past)), rel=0.2)


def test_a_lob_beyond_the_horizon_gets_the_spread_of_its_closest_approach_time_not_zero():
    # Slow and far: within horizon_s (1 s) its closest approach to the drone origin is at
    # the horizon for every sigma point, still approaching. The spread is that of the
    # closest approach beyond it (Monte Carlo, searched over 3 s).
    rng = np.random.default_rng(3)
    config = dataclasses.replace(CLOSEST, drag_k_std=0.0)
    # its closest approach 1.14 s after the last window
    tracker, est = _track_quiet_detections((3.0, 0.2, 0.1), (-1.5, 0.0, 6.5), config, rng)
    assert est.state == 'tracking' and est.case == 'closest'
    assert est.ttc_s == pytest.approx(config.horizon_s, abs=1e-6)
    draws = rng.multivariate_normal(tracker.mean, tracker.covariance, 4000).T
    t_far, _ = flight.closest(draws, DRAG_K, GRAVITY, 3.0)
    assert np.mean(t_far > config.horizon_s) > 0.999
    assert est.ttc_std_s == pytest.approx(float(np.std(t_far)), rel=0.2)


def test_ttc_is_counted_from_the_reference_time():
    times, _, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel(), t_end=0.2)
    a, b = BallTracker(), BallTracker()
    for t, d in zip(times, dets, strict=True):
        ea, eb = a.step(t, d), b.step(t, d, t_ref_s=t + 0.01)  # the window's end
    assert eb.ttc_s == pytest.approx(ea.ttc_s - 0.01, abs=1e-12)
    assert eb.t_s == pytest.approx(times[-1] + 0.01) and eb.y_m == ea.y_m


def test_no_detection_no_ball():
    tracker = BallTracker()
    est = tracker.step(1.0, None)
    assert est.state == 'no_ball' and est.t_s == 1.0 and est.windows_since_update == 0
    assert tracker.stats.windows == 1 and tracker.stats.tracks == 0
    assert set(TRACK_STATES) == {'no_ball', 'tracking', 'coasting', 'in_hand'}


def test_the_estimate_is_frozen():
    est = BallTracker().step(0.0, BallDetection(160.0, 150.0, 6.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        est.y_m = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError, match='read-only'):
        est.cov_yz[0, 0] = 0.0


def test_a_new_track_starts_at_the_detection_with_depth_from_size():
    cam = CameraModel()
    r = cam.fx * 0.075 / 2.94  # a ball centred 3 m in front of the camera
    tracker = BallTracker(camera=cam)
    tracker.step(0.0, BallDetection(cam.cx, cam.cy, r))
    x = tracker.mean
    np.testing.assert_allclose(x[:3], np.add(cam.position, (2.94, 0.0, 0.0)), atol=1e-12)
    speed = TrackerConfig().init_speed_mps  # towards the drone origin
    np.testing.assert_allclose(x[3:], -speed * x[:3] / np.linalg.norm(x[:3]), atol=1e-12)
    # depth sd = Z sigma_r / r, lateral sd = Z sigma_u / fx (on the optical axis)
    p = tracker.covariance
    assert np.sqrt(p[0, 0]) == pytest.approx(2.94 * TrackerConfig().sigma_r_px / r, rel=1e-9)
    assert np.sqrt(p[1, 1]) == pytest.approx(2.94 * TrackerConfig().sigma_uv_px / cam.fx)
    # a detection's own sigmas replace the defaults
    tracker = BallTracker(camera=cam)
    tracker.step(0.0, BallDetection(cam.cx, cam.cy, r, sigma_u=0.2, sigma_v=3.0, sigma_r=2.0))
    sd = np.sqrt(np.diag(tracker.covariance)[:3])
    np.testing.assert_allclose(sd, 2.94 * np.array([2.0 / r, 0.2 / cam.fx, 3.0 / cam.fy]))


@pytest.mark.parametrize(('field', 'value', 'message'), [
    ('sigma_r_px', 0.0, 'sigma_r_px 0.0 must be a positive number'),
    ('horizon_s', math.nan, 'horizon_s nan must be a positive number'),
    ('drag_k', -0.1, 'drag_k -0.1 must be a non-negative number'),
    ('gate_chi2', -1, 'gate_chi2 -1 must be a positive number'),
    ('max_rejects', 0, 'max_rejects 0 must be an integer >= 1'),
    ('max_rejects', 2.5, 'max_rejects 2.5 must be an integer >= 1'),
    ('hand_prior', 1.0, r'hand_prior 1.0 must be a number in \[0, 1\)'),
    ('hand_threshold', -0.1, r'hand_threshold -0.1 must be a number in \[0, 1\)'),
    ('hand_accel_noise', 0.0, 'hand_accel_noise 0.0 must be a positive number'),
    ('hand_release_s', math.inf, 'hand_release_s inf must be a positive number'),
    ('aim_std_m', -0.5, 'aim_std_m -0.5 must be a non-negative number'),
    ('sigma_motion_pxps', 0.0, 'sigma_motion_pxps 0.0 must be a positive number'),
    ('use_motion', 1, 'use_motion 1 must be True or False'),
    ('motion_mode_evidence', 'yes', "motion_mode_evidence 'yes' must be True or False"),
])
def test_bad_parameters_raise_config_error_naming_them(field, value, message):
    with pytest.raises(ConfigError, match=f'^{message}$'):
        BallTracker(TrackerConfig(**{field: value}))


@pytest.mark.parametrize(('det', 'message'), [
    (BallDetection(1.0, 2.0, 0.0), 'detection radius 0.0 px must be positive'),
    (BallDetection(1.0, 2.0, -3.0), 'detection radius -3.0 px must be positive'),
    (BallDetection(math.nan, 2.0, 3.0), 'has a non-finite value'),
    (BallDetection(1.0, 2.0, 3.0, sigma_r=0.0), r'standard deviations \(1.0, 1.0, 0.0\) px'),
])
def test_bad_detections_raise_window_error_naming_them(det, message):
    with pytest.raises(WindowError, match=message):
        BallTracker().step(0.0, det)


def test_bad_times_raise_window_error():
    with pytest.raises(WindowError, match='step time nan s is not finite'):
        BallTracker().step(math.nan, None)
    with pytest.raises(WindowError, match='reference time inf s is not finite'):
        BallTracker().step(0.0, None, t_ref_s=math.inf)


def test_a_track_too_uncertain_ends():
    cam = CameraModel()
    tracker = BallTracker(TrackerConfig(max_position_std_m=0.05, max_coast_s=10.0, **FREE), cam)
    assert tracker.step(0.0, BallDetection(*project(cam, (3.0, 0.0, 0.0)))).state == 'tracking'
    # predicting only: the velocity prior (3 m/s each axis) spreads the position by
    # sqrt(3) * 3 m/s * 20 ms = 10 cm > 5 cm in the first window without a detection
    assert tracker.step(0.02, None).state == 'no_ball'
    assert tracker.stats.ended_uncertain == 1


def _last_estimate(config, p0, v0, t_end):
    """The estimate after the exact detections of a throw's windows up to ``t_end`` s."""
    times, _, dets = _windows(p0, v0, config.drag_k, config.gravity, CameraModel(), t_end)
    return _run(BallTracker(config), times, dets)[-1]


def test_output_sigma_scale_scales_the_reported_uncertainty_only():
    p0, v0 = (3.0, 0.2, 0.1), (-6.0, -0.3, 2.0)
    a, b = (_last_estimate(TrackerConfig(output_sigma_scale=scale), p0, v0, 0.3)
            for scale in ((1.0, 1.0, 1.0), (0.5, 2.0, 3.0)))
    assert (a.y_m, a.z_m, a.ttc_s) == (b.y_m, b.z_m, b.ttc_s)
    np.testing.assert_allclose(b.cov_yz, a.cov_yz * np.array([[0.25, 1.0], [1.0, 4.0]]))
    assert b.ttc_std_s == pytest.approx(3.0 * a.ttc_std_s)
    for bad in ((1.0, 1.0), (1.0, 0.0, 1.0), (1.0, math.nan, 1.0)):
        with pytest.raises(ConfigError, match='output_sigma_scale'):
            TrackerConfig(output_sigma_scale=bad).validate()


def test_output_correlation_scale_shrinks_the_reported_correlation_only():
    p0, v0 = (3.0, 0.4, 0.1), (-6.0, -0.5, 2.5)
    out = {corr: _last_estimate(TrackerConfig(output_sigma_scale=(0.5, 2.0, 3.0),
                                              output_correlation_scale=corr), p0, v0, 0.16)
           for corr in (1.0, 0.25, 0.0)}
    a = out[1.0]
    assert abs(a.cov_yz[0, 1]) > 1e-3 * math.sqrt(a.cov_yz[0, 0] * a.cov_yz[1, 1])
    for corr in (0.25, 0.0):
        b = out[corr]
        assert (a.y_m, a.z_m, a.ttc_s, a.ttc_std_s) == (b.y_m, b.z_m, b.ttc_s, b.ttc_std_s)
        np.testing.assert_allclose(np.diag(b.cov_yz), np.diag(a.cov_yz))
        np.testing.assert_allclose(b.cov_yz[[0, 1], [1, 0]], corr * a.cov_yz[[0, 1], [1, 0]])
    for bad in (-0.1, 1.5, math.nan, True, '0.5'):
        with pytest.raises(ConfigError, match='output_correlation_scale'):
            TrackerConfig(output_correlation_scale=bad).validate()


# ----------------------------------------------------------------------------- the hand

P_RELEASE, V_RELEASE, T_WIND = (2.5, 0.2, 0.0), (-5.0, -0.3, 1.5), 0.2


def _wind_up_then_flight(seed, t_end=0.55):
    """Window times, True where the ball is still in the hand, noisy detections (1 px,
    0.3 px of radius): accelerated uniformly from rest for T_WIND s to the release, as the
    simulator's thrower, then free flight."""
    cam = CameraModel()
    times = np.arange(0.0, t_end, WINDOW_S)
    hand = times < T_WIND
    pos = np.empty((len(times), 3))
    start = np.array(P_RELEASE) - 0.5 * np.array(V_RELEASE) * T_WIND
    pos[hand] = start + 0.5 * (np.array(V_RELEASE) / T_WIND) * times[hand, None] ** 2
    pos[~hand], _ = fly(P_RELEASE, V_RELEASE, DRAG_K, GRAVITY, times[~hand] - T_WIND)
    rng = np.random.default_rng(seed)
    dets = []
    for p in pos:
        u, v, r = project(cam, p)
        assert visible(cam, (u, v, r))
        dets.append(BallDetection(u + rng.normal(0, 1.0), v + rng.normal(0, 1.0),
                                  r + rng.normal(0, 0.3)))
    return times, hand, dets


@pytest.mark.parametrize('seed', range(4))
def test_a_wind_up_is_held_in_hand_and_the_flight_after_it_predicted(seed):
    times, hand, dets = _wind_up_then_flight(seed)
    tc, yc, zc = true_crossing(P_RELEASE, V_RELEASE, DRAG_K, GRAVITY)
    with_hand = _run(BallTracker(), times, dets)
    free = _run(BallTracker(TrackerConfig(**FREE)), times, dets)

    def error(e):
        return math.hypot(e.y_m - yc, e.z_m - zc)

    # without the hand model, the accelerating ball is taken for a free flight: every
    # window of the wind-up gets a prediction, most of them far off
    assert all(e.state == 'tracking' or e.state == 'coasting' for e in free[:10])
    assert np.median([error(e) for e in free[:10]]) > 0.3
    # with it, most of the wind-up is 'in_hand', with no prediction (NaN), the
    # detections still counted
    held = [e for e in with_hand[:10] if e.state == 'in_hand']
    assert len(held) >= 6
    assert all(math.isnan(e.y_m) and math.isnan(e.ttc_s) and math.isnan(e.ttc_std_s)
               and np.isnan(e.cov_yz).all() and e.case == '' and e.n_updates >= 1
               for e in held)
    # after the release: tracking within 6 windows (0.12 s), and converging on the crossing
    assert with_hand[16].state == 'tracking'
    assert all(e.state == 'tracking' for e in with_hand[16:])
    assert np.mean([error(e) for e in with_hand[-4:]]) < 0.08
    assert with_hand[-1].ttc_s == pytest.approx(tc + T_WIND - times[-1], abs=0.02)


def _first_seen_in_flight(seed, t_end, motion):
    """The states and hand probabilities of a default tracker over THROW, first seen in
    free flight: noisy detections (1 px, 0.3 px of radius), with ``motion`` also the
    centre's image velocity (5 px/s of noise); and the tracker."""
    cam = CameraModel()
    times = np.arange(0.0, t_end, WINDOW_S)
    pos, _ = fly(*THROW, DRAG_K, GRAVITY, times)
    rng = np.random.default_rng(seed)
    tracker = BallTracker(camera=cam)
    states, hand_p = [], []
    for t, p in zip(times, pos, strict=True):
        u, v, r = project(cam, p)
        centre = (u + rng.normal(0, 1.0), v + rng.normal(0, 1.0), r + rng.normal(0, 0.3))
        if motion:
            du, dv = _image_velocity(cam, *THROW, t)
            det = BallDetection(*centre, 1.0, 1.0, 0.3, du + rng.normal(0, 5.0),
                                dv + rng.normal(0, 5.0), 5.0)
        else:
            det = BallDetection(*centre)
        states.append(tracker.step(t, det).state)
        hand_p.append(tracker.hand_probability)
    return states, hand_p, tracker


@pytest.mark.parametrize('seed', range(4))
def test_a_ball_first_seen_in_free_flight_leaves_the_hand_model_behind(seed):
    states, hand_p, tracker = _first_seen_in_flight(seed, 0.4, motion=False)
    assert hand_p[0] == TrackerConfig().hand_prior and states[0] == 'in_hand'
    assert all(s == 'tracking' for s in states[8:])  # within 8 windows: 0.16 s
    assert all(p == 0.0 for p in hand_p[13:])  # below hand_drop_p: the model dropped
    st = tracker.stats
    assert st.tracks == 1 and st.updates == len(states) - 1 and st.rejected == 0


@pytest.mark.parametrize('seed', range(4))
def test_with_its_image_velocity_a_ball_in_flight_leaves_the_hand_sooner(seed):
    # the same throw, each detection with its image velocity: free flight is the
    # likelier from the third window (within 2-6 without it, above)
    states, _, _ = _first_seen_in_flight(seed, 0.2, motion=True)
    assert states[0] == 'in_hand' and all(s == 'tracking' for s in states[3:])


def test_without_the_hand_model_a_track_is_free_flight_from_the_start():
    times, _, dets = _windows(*THROW, DRAG_K, GRAVITY, CameraModel(), t_end=0.1)
    tracker = BallTracker(TrackerConfig(**FREE))
    assert [tracker.step(t, d).state for t, d in zip(times, dets, strict=True)] == \
        ['tracking'] * len(times)
    assert tracker.hand_probability == 0.0


def test_reset_in_the_hand_drops_the_track():
    times, hand, dets = _wind_up_then_flight(0)
    tracker = BallTracker()
    _run(tracker, times[:3], dets[:3])
    assert tracker.state == 'in_hand' and tracker.hand_probability > 0.5
    tracker.reset()
    assert tracker.state == 'no_ball' and tracker.hand_probability == 0.0
    assert tracker.stats.resets == 1


def test_a_track_lost_in_the_hand_stays_in_hand_until_a_detection_shows_the_flight():
    # the ball leaves the view while the hand is the likelier (a lob thrown up out of the
    # top of the view): coasting, the hand's probability decays by the chance of a
    # release alone and falls below the threshold, yet no detection has shown a free
    # flight; the free flight's state is then the prior's guess, and no prediction is made
    # (a track kept however uncertain its position: the rule, not the end of the track)
    times, hand, dets = _wind_up_then_flight(0)
    tracker = BallTracker(TrackerConfig(max_position_std_m=100.0))
    _run(tracker, times[:4], dets[:4])
    assert tracker.state == 'in_hand'
    coasted = [tracker.step(t, None) for t in times[4:40]]
    assert tracker.hand_probability < TrackerConfig().hand_threshold  # decayed
    assert all(e.state == 'in_hand' and math.isnan(e.y_m) and math.isnan(e.ttc_s)
               for e in coasted)
    # once a detection makes free flight the likelier, the track predicts
    tracker = BallTracker()
    estimates = _run(tracker, times, dets)
    assert estimates[-1].state == 'tracking' and math.isfinite(estimates[-1].ttc_s)


# ---------------------------------------------------------------------------- the aim

LOB = ((1.8, 0.1, 0.1), (-1.9, -0.1, 5.2))  # up out of the view, down at the drone


def _lob_errors(config, seed):
    """Mean |error| of the crossing's z and of TTC over the windows a lob coasts out of
    view, after noisy detections (1 px, 4 % of the radius) while it rises through it."""
    cam = CameraModel()
    tc, _, zc = true_crossing(*LOB, DRAG_K, GRAVITY)
    times = np.arange(0.0, tc - 0.1, WINDOW_S)
    pos, _ = fly(*LOB, DRAG_K, GRAVITY, times)
    rng = np.random.default_rng(seed)
    tracker = BallTracker(config, cam)
    errors = []
    for t, p in zip(times, pos, strict=True):
        u, v, r = project(cam, p)
        det = BallDetection(u + rng.normal(0, 1.0), v + rng.normal(0, 1.0),
                            r * (1 + rng.normal(0, 0.04))) if visible(cam, (u, v, r)) else None
        e = tracker.step(t, det)
        if det is None and e.state == 'coasting':
            errors.append((abs(e.z_m - zc), abs(e.ttc_s - (tc - t))))
    assert len(errors) > 30  # seen for 10 windows, it coasts 0.8 s
    return np.mean(errors, axis=0)


@pytest.mark.parametrize('hand', [True, False], ids=['hand-model', 'free-flight'])
def test_the_aim_narrows_a_lob_that_leaves_the_view(hand):
    # a few windows of a rising ball say little of its speed towards the drone (its size
    # barely changes): the aim (the throw is at the drone, as here: it crosses 0.1 m
    # below the origin) takes a share of the coasting prediction's error
    tc, yc, zc = true_crossing(*LOB, DRAG_K, GRAVITY)
    assert 1.0 < tc < 1.2 and math.hypot(yc, zc) < 0.15
    base = TrackerConfig() if hand else TrackerConfig(**FREE)
    without = np.mean([_lob_errors(dataclasses.replace(base, aim_std_m=0.0), seed)
                       for seed in range(6)], axis=0)
    aimed = np.mean([_lob_errors(base, seed) for seed in range(6)], axis=0)
    assert base.aim_std_m == 0.75  # the default
    assert aimed[0] < 0.85 * without[0] and aimed[1] < 0.9 * without[1]



def _image_velocity(cam, p0, v0, t, dt=1e-4):
    """(du, dv) px/s of the ball's centre at t (central differences of the flight)."""
    (pa, pb), _ = fly(p0, v0, DRAG_K, GRAVITY, np.array([t - dt, t + dt]))
    (ua, va, _), (ub, vb, _) = project(cam, pa), project(cam, pb)
    return (ub - ua) / (2 * dt), (vb - va) / (2 * dt)


def test_an_image_velocity_measured_in_the_window_sharpens_the_velocity():
    # Four noisy detections of a throw: from the centres alone the lateral velocity is
    # a difference of 1 px noise over 20 ms; a detection's own image velocity (5 px/s
    # here) gives it at once. Same draws with and without it.
    cam = CameraModel()
    p0, v0 = (2.5, 0.4, 0.1), (-6.0, -0.8, 1.2)
    times = np.arange(0.0, 0.08, WINDOW_S)
    pos, vel = fly(p0, v0, DRAG_K, GRAVITY, times)
    errors = {}
    for motion in (False, True):
        rng = np.random.default_rng(7)
        tracker = BallTracker(TrackerConfig(sigma_uv_px=1.0, sigma_r_px=0.2, **FREE))
        for t, p in zip(times, pos, strict=True):
            u, v, r = project(cam, p)
            du, dv = _image_velocity(cam, p0, v0, t)
            extra = (du + rng.normal(0, 5.0), dv + rng.normal(0, 5.0), 5.0)
            tracker.step(t, BallDetection(u + rng.normal(0, 1.0), v + rng.normal(0, 1.0),
                                          r + rng.normal(0, 0.2), 1.0, 1.0, 0.2,
                                          *(extra if motion else ())))
        errors[motion] = float(np.linalg.norm(tracker.mean[4:] - vel[-1, 1:]))
    assert errors[True] < 0.5 * errors[False]  # y and z velocity, m/s
    assert tracker.stats.motion_rejected == 0


def test_an_image_velocity_the_track_cannot_have_is_gated_out_not_the_detection():
    cam = CameraModel()
    p0, v0 = (2.5, 0.0, 0.0), (-6.0, 0.0, 1.0)
    times = np.arange(0.0, 0.1, WINDOW_S)
    pos, _ = fly(p0, v0, DRAG_K, GRAVITY, times)
    tracker = BallTracker(TrackerConfig(**EXACT, **FREE))
    for k, (t, p) in enumerate(zip(times, pos, strict=True)):
        du, dv = _image_velocity(cam, p0, v0, t)
        if k == len(times) - 1:
            du += 5000.0  # px/s: a hand's events in the box, say
        est = tracker.step(t, BallDetection(*project(cam, p), 0.01, 0.01, 0.01, du, dv, 2.0))
    assert est.state == 'tracking' and est.windows_since_update == 0
    assert tracker.stats.motion_rejected == 1
    # use_motion off: never looked at
    off = BallTracker(TrackerConfig(**EXACT, **FREE, use_motion=False))
    off.step(0.0, BallDetection(*project(cam, pos[0]), 0.01, 0.01, 0.01, math.nan, 0.0, 2.0))
    assert off.stats.motion_rejected == 0


def _wind_up_position(t):
    """The ball of :func:`_wind_up_then_flight` at times t (s, array): (N, 3) m."""
    t = np.asarray(t, float)
    pos = np.empty((len(t), 3))
    hand = t < T_WIND
    start = np.array(P_RELEASE) - 0.5 * np.array(V_RELEASE) * T_WIND
    pos[hand] = start + 0.5 * (np.array(V_RELEASE) / T_WIND) * t[hand, None] ** 2
    if (~hand).any():
        pos[~hand], _ = fly(P_RELEASE, V_RELEASE, DRAG_K, GRAVITY, t[~hand] - T_WIND)
    return pos


def _windows_to_predict_after_release(config, seed, sigma_d):
    """Windows from the release to the first prediction, the detections of a wind-up and
    its flight carrying image velocities (noise ``sigma_d`` px/s)."""
    cam = CameraModel()
    times = np.arange(0.0, 0.5, WINDOW_S)
    rng = np.random.default_rng(seed)
    tracker = BallTracker(config, cam)
    for t in times:
        (pa, p, pb) = _wind_up_position([t - 1e-4, t, t + 1e-4])
        (ua, va, _), (u, v, r), (ub, vb, _) = (project(cam, q) for q in (pa, p, pb))
        det = BallDetection(u + rng.normal(0, 1.0), v + rng.normal(0, 1.0),
                            r + rng.normal(0, 0.3), 1.0, 1.0, 0.3,
                            (ub - ua) / 2e-4 + rng.normal(0, sigma_d),
                            (vb - va) / 2e-4 + rng.normal(0, sigma_d), sigma_d)
        if tracker.step(t, det).state == 'tracking' and t >= T_WIND:
            return round((t - T_WIND) / WINDOW_S)
    raise AssertionError('never predicted')


def test_the_image_velocity_weighs_the_hand_and_the_release_is_seen_sooner():
    # a ball just let go moves as free flight predicts within a few px/s, where the
    # hand's wide random acceleration spreads its prediction thin: the velocity's
    # likelihoods weigh the two models, as the centre's and radius' do
    on = [_windows_to_predict_after_release(TrackerConfig(), seed, 5.0) for seed in range(6)]
    off = [_windows_to_predict_after_release(TrackerConfig(motion_mode_evidence=False),
                                             seed, 5.0) for seed in range(6)]
    assert TrackerConfig().motion_mode_evidence  # the default
    assert np.mean(on) < np.mean(off) - 1.0


def test_an_image_velocity_without_its_sd_gets_the_default_in_px_per_s():
    cam = CameraModel()
    p0, v0 = (2.5, 0.4, 0.1), (-6.0, -0.8, 1.2)
    times = np.arange(0.0, 0.08, WINDOW_S)
    pos, _ = fly(p0, v0, DRAG_K, GRAVITY, times)
    means = []
    for sd in (None, TrackerConfig().sigma_motion_pxps, 1.0):
        tracker = BallTracker(TrackerConfig(**FREE), cam)
        for t, p in zip(times, pos, strict=True):
            du, dv = _image_velocity(cam, p0, v0, t)
            tracker.step(t, BallDetection(*project(cam, p), 1.0, 1.0, 0.2, du + 20.0, dv, sd))
        means.append(tracker.mean)
    assert TrackerConfig().sigma_motion_pxps == 5.0
    np.testing.assert_array_equal(means[0], means[1])
    assert not np.allclose(means[0], means[2])


@pytest.mark.parametrize('du, sd', [(math.nan, 2.0), (math.inf, 2.0), (10.0, 0.0),
                                    (10.0, -1.0)])
def test_a_bad_image_velocity_is_refused_naming_it(du, sd):
    tracker = BallTracker(TrackerConfig())
    with pytest.raises(WindowError, match='image velocity'):
        tracker.step(0.0, BallDetection(160.0, 160.0, 10.0, 1.0, 1.0, 0.5, du, 0.0, sd))
