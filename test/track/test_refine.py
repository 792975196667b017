"""The refinement of a detection on the window's events (eva_ros.track.refine), on event
clouds of a known disc (track_helpers.ball_events: across the motion the cloud's SD is
radius / sqrt(3), so radius_per_sd = sqrt(3) gives the radius back; a ball coming
straight at the camera: track_helpers.ring_events, a round cloud, SD radius / sqrt(2))."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from ball_helpers import ball_events, ring_events

from eva_ros.errors import ConfigError
from eva_ros.events import EVENT_DTYPE
from eva_ros.track.refine import RefineConfig, refine
from eva_ros.track.tracker import BallDetection

# the cloud's rule, the radius from its width (the sharp disc's ratio)
EXACT = RefineConfig(radius_per_sd=math.sqrt(3.0), radius_per_sd_slope=0.0, circle=False)
# the circle's centre and radius, unscaled: the synthetic events lie on the edge itself
# (the simulator's fire a little outside it: the shipped scale 0.954)
CIRCLE = RefineConfig(circle_radius_scale=1.0)
CLOUD = RefineConfig(circle=False)  # the cloud's rule as shipped
# the cloud's rule before the roundness
CONSTANT = RefineConfig(radius_per_sd=1.64, radius_per_sd_slope=0.0, circle=False)


def noise(n, seed=1, size=320):
    rng = np.random.default_rng(seed)
    ev = np.empty(n, dtype=EVENT_DTYPE)
    ev['x'], ev['y'] = rng.integers(0, size, n), rng.integers(0, size, n)
    ev['p'], ev['t'] = rng.integers(0, 2, n), np.sort(rng.integers(0, 20_000, n))
    return ev


@pytest.mark.parametrize('velocity', [(12.0, 0.0), (0.0, -9.0), (6.0, 6.0), (0.5, 0.0)])
@pytest.mark.parametrize('config, centre_px, radius_rel, sigma_r_rel', [
    (EXACT, 0.35, 0.03, 0.05), (CIRCLE, 0.15, 0.01, 0.035)], ids=['cloud', 'circle'])
def test_centre_at_the_windows_middle_and_radius_from_the_width(velocity, config, centre_px,
                                                               radius_rel, sigma_r_rel):
    ev = ball_events((150.3, 170.6), velocity, 12.0, 0, 20_000, 6000)
    coarse = BallDetection(155.0, 166.0, 8.0, 5.0, 5.0, 3.0)  # 6 px and a third off
    found = refine(ev, coarse, 320, 320, config)
    assert found is not None
    assert math.hypot(found.u - 150.3, found.v - 170.6) < centre_px
    assert found.r == pytest.approx(12.0, rel=radius_rel)
    # its own standard deviations, not the detector's: clear of the border
    assert (found.sigma_u, found.sigma_v) == (1.5, 1.5)
    assert found.sigma_r == pytest.approx(sigma_r_rel * found.r)


def test_the_circle_is_scaled_by_circle_radius_scale():
    ev = ball_events((150.3, 170.6), (12.0, 0.0), 12.0, 0, 20_000, 6000)
    coarse = BallDetection(155.0, 166.0, 8.0)
    unscaled = refine(ev, coarse, 320, 320, CIRCLE)
    shipped = refine(ev, coarse, 320, 320)
    assert unscaled is not None and shipped is not None
    assert RefineConfig().circle_radius_scale == 0.954
    assert shipped.r == pytest.approx(0.954 * unscaled.r)
    assert (shipped.u, shipped.v) == (unscaled.u, unscaled.v)


def test_noise_far_from_the_ball_drops_out():
    ball = ball_events((100.0, 200.0), (10.0, 2.0), 9.0, 0, 20_000, 3000)
    ev = np.concatenate([ball, noise(3000)])  # as many noise events, over the sensor
    ev = ev[np.argsort(ev['t'], kind='stable')]
    found = refine(ev, BallDetection(96.0, 204.0, 7.0), 320, 320, EXACT)
    assert found is not None
    assert math.hypot(found.u - 100.0, found.v - 200.0) < 1.0
    # the few noise events inside the last box (~1 %, spread over it) widen the cloud
    assert found.r == pytest.approx(9.0, rel=0.12)


def test_the_shipped_ratio_reads_a_blurred_cloud():
    # the simulator's optics blur the edge 1-2 px: the cloud is wider than the sharp
    # disc's, and the shipped ratio (fit on the simulator's train windows) is below sqrt(3)
    ev = ball_events((160.0, 160.0), (10.0, 0.0), 10.0, 0, 20_000, 8000, blur_px=1.5)
    found = refine(ev, BallDetection(162.0, 158.0, 9.0), 320, 320, CLOUD)
    assert found is not None and found.r == pytest.approx(10.0, rel=0.06)
    assert RefineConfig().radius_per_sd < math.sqrt(3.0)


@pytest.mark.parametrize('radius, growth', [(10.0, 0.4), (16.0, 1.0), (30.0, 2.5)])
def test_a_ball_coming_straight_at_the_camera_is_not_read_larger(radius, growth):
    # an expanding disc: its events on a ring, the cloud round (SD radius / sqrt(2) on
    # every axis), where a sweep's is elongated; a ratio fit on sweeps alone read it 16 %
    # too large, the depth 14 % too short
    ev = ring_events((150.0, 140.0), radius, growth, 0, 20_000, 6000, blur_px=1.0)
    coarse = BallDetection(153.0, 137.0, 0.8 * radius)
    found = refine(ev, coarse, 320, 320, CLOUD)
    assert found is not None and math.hypot(found.u - 150.0, found.v - 140.0) < 1.0
    assert found.r == pytest.approx(radius, rel=0.04)
    old = refine(ev, coarse, 320, 320, CONSTANT)
    assert old is not None and old.r > 1.12 * radius
    # a sweep at the same blur is read as before, within a few percent
    sweep = ball_events((150.0, 140.0), (radius, 0.0), radius, 0, 20_000, 6000, blur_px=1.0)
    new, before = (refine(sweep, coarse, 320, 320, c) for c in (CLOUD, CONSTANT))
    assert new is not None and before is not None
    assert new.r == pytest.approx(before.r, rel=0.03)


def test_near_the_border_less_trusted_then_refused():
    # 2.5 radii from the left border: sigmas times border_sigma_factor
    ev = ball_events((25.0, 160.0), (0.0, 8.0), 10.0, 0, 20_000, 5000)
    found = refine(ev, BallDetection(27.0, 160.0, 10.0), 320, 320, EXACT)
    assert found is not None
    assert found.sigma_u == pytest.approx(1.5 * 3) and found.sigma_r == \
        pytest.approx(0.05 * found.r * 3)
    # 1 radius from the bottom border, cut: the cloud's centroid is pulled inwards, no
    # detection
    ev = ball_events((160.0, 309.0), (8.0, 0.0), 10.0, 0, 20_000, 5000)
    ev = ev[ev['y'] <= 319]
    assert refine(ev, BallDetection(160.0, 305.0, 10.0), 320, 320, EXACT) is None


def test_the_circle_measures_a_ball_cut_by_the_border_down_to_circle_drop_radii():
    # 1 radius from the bottom border, its lower part cut off: the circle's arc still
    # gives its centre and radius, less trusted (border_sigma_factor)
    ev = ball_events((160.0, 309.0), (8.0, 0.0), 10.0, 0, 20_000, 5000)
    ev = ev[ev['y'] <= 319]
    found = refine(ev, BallDetection(160.0, 305.0, 10.0), 320, 320, CIRCLE)
    assert found is not None
    assert math.hypot(found.u - 160.0, found.v - 309.0) < 0.5
    assert found.r == pytest.approx(10.0, rel=0.02)
    assert found.sigma_u == pytest.approx(1.5 * 3) and found.sigma_r == \
        pytest.approx(0.035 * found.r * 3)
    assert found.du == pytest.approx(400.0, abs=15.0)  # 8 px over 20 ms
    # 0.5 radii from it (below circle_drop_radii, 0.75): no detection
    ev = ball_events((160.0, 314.5), (8.0, 0.0), 10.0, 0, 20_000, 5000)
    ev = ev[ev['y'] <= 319]
    assert CIRCLE.circle_drop_radii == 0.75
    assert refine(ev, BallDetection(160.0, 309.0, 10.0), 320, 320, CIRCLE) is None


def test_too_few_events_no_detection():
    ev = ball_events((160.0, 160.0), (5.0, 0.0), 10.0, 0, 20_000, 7)
    assert refine(ev, BallDetection(160.0, 160.0, 10.0), 320, 320) is None
    assert refine(np.empty(0, EVENT_DTYPE), BallDetection(160.0, 160.0, 10.0), 320, 320) \
        is None
    # events, but none near the detection
    ev = ball_events((40.0, 40.0), (5.0, 0.0), 8.0, 0, 20_000, 2000)
    assert refine(ev, BallDetection(250.0, 250.0, 8.0), 320, 320) is None


def test_one_polarity_only_takes_one_centroid():
    ev = ball_events((160.0, 160.0), (0.0, 0.0), 10.0, 0, 20_000, 4000)
    ev['p'] = 1  # a ball that only brightens (e.g. its glow comes on)
    found = refine(ev, BallDetection(158.0, 163.0, 10.0), 320, 320, EXACT)
    assert found is not None and math.hypot(found.u - 160.0, found.v - 160.0) < 0.5


@pytest.mark.parametrize('field, value', [('roi_radii', 0.0), ('sigma_uv_px', math.nan),
                                          ('border_drop_radii', -1.0), ('iterations', 0),
                                          ('min_events', 2.5), ('radius_per_sd', -1.0),
                                          ('radius_per_sd_slope', -1.5),
                                          ('radius_per_sd_slope', math.inf),
                                          ('motion_sigma_pxps', 0.0),
                                          ('motion_sigma_rel', -0.1),
                                          ('motion_iterations', 0), ('motion', 1),
                                          ('circle', 'yes'), ('circle_radius_scale', 0.0),
                                          ('circle_drop_radii', -0.5),
                                          ('circle_sigma_r_rel', math.nan),
                                          ('motion_max_spread_rel', 0.0)])
def test_config_errors_name_the_value(field, value):
    with pytest.raises(ConfigError, match=field):
        dataclasses.replace(RefineConfig(), **{field: value}).validate()


@pytest.mark.parametrize('velocity', [(12.0, 0.0), (0.0, -9.0), (6.0, 6.0)])
def test_the_image_velocity_from_the_windows_events(velocity):
    # ball_events moves the centre by ``velocity`` px over the 20 ms window
    ev = ball_events((150.3, 170.6), velocity, 12.0, 0, 20_000, 6000, blur_px=1.0)
    found = refine(ev, BallDetection(153.0, 168.0, 10.0), 320, 320)
    assert found is not None and found.du is not None and found.dv is not None
    true = np.asarray(velocity) / 0.02  # px/s
    assert math.hypot(found.du - true[0], found.dv - true[1]) < 0.03 * np.hypot(*true) + 5.0
    cfg = RefineConfig()
    assert found.sigma_d == pytest.approx(
        cfg.motion_sigma_pxps + cfg.motion_sigma_rel * math.hypot(found.du, found.dv))
    # without the motion fit: the cloud's centre and radius, no image velocity; the same
    # as with it and circle off
    plain = refine(ev, BallDetection(153.0, 168.0, 10.0), 320, 320,
                   dataclasses.replace(cfg, motion=False))
    assert plain is not None and plain.du is None and plain.sigma_d is None
    cloud = refine(ev, BallDetection(153.0, 168.0, 10.0), 320, 320, CLOUD)
    assert cloud is not None and cloud.du == found.du
    assert (plain.u, plain.v, plain.r) == (cloud.u, cloud.v, cloud.r)
    assert math.hypot(found.u - 150.3, found.v - 170.6) < 0.3


def test_a_ball_coming_straight_at_the_camera_has_no_image_velocity():
    ev = ring_events((150.0, 140.0), 16.0, 1.0, 0, 20_000, 6000, blur_px=1.0)
    found = refine(ev, BallDetection(152.0, 139.0, 14.0), 320, 320)
    assert found is not None and found.du is not None
    assert math.hypot(found.du, found.dv) < 10.0  # px/s: the edge only grows


def test_events_that_are_no_edge_get_no_circle():
    # noise around the detection, no ball: the cloud's rule still reads a centre (the
    # detector said there is a ball), but the events' spread about any circle is a large
    # share of its radius: neither the circle's centre nor a velocity
    rng = np.random.default_rng(3)
    ev = np.empty(4000, dtype=EVENT_DTYPE)
    ev['x'], ev['y'] = rng.integers(140, 181, 4000), rng.integers(140, 181, 4000)
    ev['p'], ev['t'] = rng.integers(0, 2, 4000), np.sort(rng.integers(0, 20_000, 4000))
    found = refine(ev, BallDetection(160.0, 160.0, 10.0), 320, 320)
    cloud = refine(ev, BallDetection(160.0, 160.0, 10.0), 320, 320, CLOUD)
    assert found is not None and found.du is None and found.sigma_d is None
    assert cloud is not None and (found.u, found.v, found.r) == (cloud.u, cloud.v, cloud.r)
    # a ball's edge: a spread of a few percent of its radius, kept
    ball = ball_events((160.0, 160.0), (8.0, 0.0), 10.0, 0, 20_000, 4000, blur_px=0.5)
    assert refine(ball, BallDetection(160.0, 160.0, 10.0), 320, 320).du is not None


def test_too_few_events_for_the_motion_fit_keep_the_detection():
    ev = ball_events((160.0, 160.0), (5.0, 0.0), 10.0, 0, 20_000, 20)
    cfg = dataclasses.replace(RefineConfig(), motion_min_events=40)
    found = refine(ev, BallDetection(160.0, 160.0, 10.0), 320, 320, cfg)
    assert found is not None and found.du is None
