"""Realism of the simulated event sensor, on controlled scenes (known answers)."""

import dataclasses

import numpy as np
import pytest

from eva_ros.sim import evsim
from eva_ros.sim.physics import Trajectory
from eva_ros.sim.scenario import SimConfig, sample_scenario

BG = 0.1  # a uniform dark background (linear intensity)


def quiet(scenario, t_end, shot=0.0, leak=0.0):
    """The scenario on a bare stage: no reflections, no vibration, chosen noise."""
    es = dataclasses.replace(
        scenario.event_sensor, shot_rate_hz=shot, leak_rate_hz=leak, hot_pixels=0
    )
    look = dataclasses.replace(scenario.ball_look, emissive_ir=1.0)  # a bright ball
    return dataclasses.replace(
        scenario, event_sensor=es, vibration=None, ball_look=look, t_start=0.0, t_end=t_end,
        reflections_event=(),
    )  # fmt: skip


def simulator(scenario):
    cam = scenario.event_camera
    shape = (cam.height, cam.width)
    return evsim.EventSimulator(scenario, np.full(shape, BG), np.ones(shape))


def line(p0, v, t_end):
    """Constant-velocity ball (drone frame, m, m/s) from t = 0 to t_end."""
    p0, v = np.asarray(p0, float), np.asarray(v, float)
    return Trajectory(np.array([0.0, t_end]), np.stack([p0, p0 + v * t_end]), np.stack([v, v]))


@pytest.fixture(scope='module')
def base():
    return sample_scenario(11, 'inside', SimConfig(rgb=False))


def window(events, scenario, t0, t1):
    us = scenario.event_sensor.clock_start_us
    return events[(events['t'] >= us + t0 * 1e6) & (events['t'] < us + t1 * 1e6)]


@pytest.fixture(scope='module')
def approach(base):
    """A ball flying head-on at 5 m/s along the event camera's axis from 3.0 m."""
    sc = quiet(base, t_end=0.5)
    cam = sc.event_camera
    axis = cam.rotation[:, 2]
    start = np.asarray(cam.position) + 3.0 * axis
    traj = line(start, -5.0 * axis, 0.5)
    events, stats = simulator(sc).run(traj, None)
    return sc, traj, events, stats


def test_event_counts_grow_as_the_ball_approaches(approach):
    sc, _, events, stats = approach
    assert stats.dropped_events == 0
    # The ring of events at the ball's edge grows like 1 / distance^3 (perimeter times
    # radial speed) from 2.75 m to 0.75 m.
    counts = [window(events, sc, t, t + 0.02).size for t in (0.04, 0.14, 0.24, 0.34, 0.44)]
    assert all(b > 1.3 * a for a, b in zip(counts, counts[1:])), counts
    assert counts[-1] > 20 * counts[0], counts


def test_event_extent_matches_the_pinhole_size(approach):
    sc, traj, events, _ = approach
    cam = sc.event_camera
    for t_end in (0.1, 0.25, 0.4):
        ev = window(events, sc, t_end - 0.005, t_end)
        pos, _ = traj.sample([t_end])
        distance = np.linalg.norm(cam.to_optical(pos)[0])
        diameter = 2 * cam.fx * sc.ball.radius / np.sqrt(distance**2 - sc.ball.radius**2)
        width = int(ev['x'].max()) - int(ev['x'].min()) + 1
        height = int(ev['y'].max()) - int(ev['y'].min()) + 1
        assert width == pytest.approx(diameter, abs=2.5), (t_end, diameter)
        assert height == pytest.approx(diameter, abs=2.5), (t_end, diameter)


@pytest.mark.parametrize(('distance', 'off_axis'), [(1.0, 0.0), (2.5, 0.0), (0.6, 0.25)])
def test_rendered_ball_matches_the_pinhole_model(base, distance, off_axis):
    # A glowing ball (no shading, no albedo) at rest: its silhouette must be the set of
    # pixels whose ray lies within the sphere's angular radius asin(r / d) of its centre.
    sc = quiet(base, t_end=0.1)
    sc = dataclasses.replace(sc, ball_look=dataclasses.replace(sc.ball_look, albedo_rgb=(0, 0, 0)))
    cam = sc.event_camera
    centre_opt = np.array([off_axis * distance, -0.1 * off_axis * distance, distance])
    centre = cam.rotation @ centre_opt + np.asarray(cam.position)
    img = simulator(sc).frame(line(centre, np.zeros(3), 0.1), 0.05)
    glow = sc.ball_look.emissive_ir
    half = sc.transmission * (BG + glow) / 2  # half-covered pixels
    rendered = img > half

    u = (np.arange(cam.width) - cam.cx) / cam.fx
    v = (np.arange(cam.height) - cam.cy) / cam.fy
    rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], 1.0), axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    d = np.linalg.norm(centre_opt)
    inside_cone = rays @ (centre_opt / d) > np.cos(np.arcsin(sc.ball.radius / d))

    assert rendered.sum() == pytest.approx(inside_cone.sum(), rel=0.02)
    ys, xs = np.nonzero(rendered)
    ye, xe = np.nonzero(inside_cone)
    assert xs.mean() == pytest.approx(xe.mean(), abs=0.3)
    assert ys.mean() == pytest.approx(ye.mean(), abs=0.3)
    # On the axis, the diameter is 2 f tan(asin(r / d)) (pinhole).
    if off_axis == 0:
        diameter = 2 * cam.fx * sc.ball.radius / np.sqrt(d * d - sc.ball.radius**2)
        assert rendered.sum() == pytest.approx(np.pi * diameter**2 / 4, rel=0.03)


def test_on_leading_edge_off_trailing_edge(base):
    # A bright ball crossing the image to the right (towards -y) at 1.5 m, 3 m/s.
    sc = quiet(base, t_end=0.3)
    cam = sc.event_camera
    traj = line((1.5, 0.45, 0.02), (0.0, -3.0, 0.0), 0.3)
    events, _ = simulator(sc).run(traj, None)
    ev = window(events, sc, 0.14, 0.16)
    pos, _ = traj.sample([0.15])
    u, _ = cam.project(cam.to_optical(pos))[0]
    lead = ev[ev['x'] > u]
    trail = ev[ev['x'] < u]
    assert lead.size > 100 and trail.size > 100
    assert lead['p'].mean() > 0.9  # ON where the bright ball arrives
    assert trail['p'].mean() < 0.1  # OFF where it leaves


def test_static_scene_noise_rate_matches_the_configured_rates(base):
    shot, leak, duration = 0.5, 0.05, 2.0
    sc = quiet(base, t_end=duration, shot=shot, leak=leak)
    sc = dataclasses.replace(
        sc, event_sensor=dataclasses.replace(sc.event_sensor, shot_on_fraction=0.4)
    )
    # The ball rests in view: a static scene.
    traj = line((1.2, 0.0, 0.0), np.zeros(3), duration)
    events, stats = simulator(sc).run(traj, None)
    assert stats.signal_events == 0
    npix = sc.event_camera.width * sc.event_camera.height
    rate = events.size / (npix * duration)
    assert rate == pytest.approx(shot + leak, rel=0.02)
    on_share = (0.4 * shot + leak) / (shot + leak)
    assert events['p'].mean() == pytest.approx(on_share, abs=0.01)
    # Spread over the sensor: every 40 x 40 tile gets its share.
    tiles = np.histogram2d(events['x'], events['y'], bins=8, range=[[0, 320], [0, 320]])[0]
    assert tiles.min() > 0.8 * tiles.mean()


def test_recording_events_are_sorted_and_complete(base):
    from eva_ros.sim.recording import simulate

    # The first 0.1 s of free flight: this lob comes down onto the drone's plane from
    # above the event camera's view, which it leaves 0.5 s before the collision.
    tr = base.throw.t_release
    sc = dataclasses.replace(base, t_start=tr, t_end=tr + 0.1)
    rec = simulate(sc)
    t = rec.events['t']
    assert np.all(np.diff(t) >= 0)
    us = sc.event_sensor.clock_start_us
    assert us + sc.t_start * 1e6 - 1 <= t[0] and t[-1] < us + sc.t_end * 1e6
    assert rec.event_stats.dropped_events == 0
    assert rec.event_stats.signal_events > 1000
