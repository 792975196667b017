"""The non-learning baseline: detection, depth from size, ballistic fit, intersection."""

import math

import numpy as np
import pytest

from eva_ros.learn.baseline import (
    BALL_DIAMETER_M,
    BaselineParams,
    BaselineStats,
    Detection,
    G,
    detect,
    fit_ballistic,
    intersect,
    predict_recording,
    to_base,
)
from eva_ros.track.camera import CameraModel

PARAMS = BaselineParams(full_scale=16.0)


def _disk(cx, cy, d, value=0.25, size=80):
    yy, xx = np.mgrid[0:size, 0:size]
    return np.where((xx - cx) ** 2 + (yy - cy) ** 2 <= (d / 2) ** 2, value, 0.0)


def test_detect_disk_centre_and_diameter(rng):
    frame = _disk(30.0, 50.0, 12.0) + rng.normal(0, 0.01, (80, 80))
    frame[5, 5] = 0.5  # a lone hot pixel is not the ball
    det = detect(frame, PARAMS)
    # bin (30, 50) centre is sensor pixel 4 * 30.5 - 0.5 = 121.5 (x), 4 * 50.5 - 0.5 = 201.5
    assert det.u == pytest.approx(121.5, abs=0.5) and det.v == pytest.approx(201.5, abs=0.5)
    assert det.diameter_px == pytest.approx(4 * 12.0, rel=0.08)
    assert detect(np.zeros((80, 80)), PARAMS) is None


def test_depth_from_size_known_answer():
    cam = CameraModel(position=(0.0, 0.0, 0.0))
    # a ball straight ahead at 2 m: diameter fx * 0.15 / 2 px, at the principal point
    d_px = cam.fx * BALL_DIAMETER_M / 2.0
    p = to_base(Detection(cam.cx, cam.cy, d_px, 1.0), cam)
    np.testing.assert_allclose(p, [2.0, 0.0, 0.0], atol=1e-9)
    # right of centre in the image is -y (right) in base_link, down is -z
    p = to_base(Detection(cam.cx + cam.fx * 0.1, cam.cy + cam.fy * 0.2, d_px, 1.0), cam)
    np.testing.assert_allclose(p, [2.0, -0.2, -0.4], atol=1e-9)


def test_fit_and_intersect_known_answer():
    t = np.linspace(-0.16, 0.0, 8)
    p0, v = np.array([1.5, 0.1, 0.3]), np.array([-5.0, 0.5, 1.0])
    pts = p0 + np.outer(t, v)
    pts[:, 2] -= 0.5 * G * t**2
    q0, w = fit_ballistic(t, pts)
    np.testing.assert_allclose(q0, p0, atol=1e-9)
    np.testing.assert_allclose(w, v, atol=1e-9)
    pts[3] += [0.0, 1.0, 0.0]  # one outlier is dropped
    q0, w = fit_ballistic(t, pts)
    np.testing.assert_allclose(q0, p0, atol=1e-6)
    y, z, ts = intersect(p0, v, 3.0)
    assert ts == pytest.approx(0.3)
    assert y == pytest.approx(0.1 + 0.5 * 0.3) and z == pytest.approx(0.3 + 0.3 - 0.5 * G * 0.09)
    assert intersect(p0, np.array([1.0, 0, 0]), 3.0) is None  # moving away
    assert fit_ballistic(t[:1], pts[:1]) is None


def _last_160_ms(t, pos, t_now):
    sel = (t > t_now - 0.16) & (t <= t_now)
    return fit_ballistic(t[sel] - t_now, pos[sel])


def test_intersection_is_the_plane_label():
    # A drag-free throw at 200 Hz (drone 1.5 m above the floor): the baseline's crossing
    # of x = 0 is the label's (rule 'plane', the default), point and time.
    from eva_ros.learn.labels import find_collision

    drone = np.array([0.0, 0.0, 1.5])
    t = np.arange(0.0013, 0.8, 1 / 200)
    p0, v = np.array([3.0, 0.2, 0.1]), np.array([-6.0, -0.3, 2.0])
    pos = p0 + np.outer(t, v) - np.outer(0.5 * G * t**2, [0, 0, 1])
    col = find_collision(t, pos + drone, drone)
    assert col.case == 'crossing' and col.t == pytest.approx(0.5, abs=1e-9)
    y, z, ts = intersect(*_last_160_ms(t, pos, 0.3), 3.0)
    assert (y, z) == pytest.approx(col.yz, abs=1e-9)
    assert ts == pytest.approx(col.t - 0.3, abs=1e-9)


def test_drag_free_fit_expects_the_crossing_early():
    # The labels fit the foam ball's drag (k = 0.077 1/m); the baseline's fit does not:
    # from exact positions it predicts the crossing too early, less so as the ball nears
    # (the figures of the module doc).
    from eva_ros.learn.labels import find_collision

    k, h = 0.077, 1e-4
    p, v = np.array([3.0, 0.2, 0.1]), np.array([-6.0, -0.3, 2.0])
    path = [p]
    for _ in range(10_000):  # RK4 (positions from the velocity stages), 1 s
        def acc(u):
            return -k * np.linalg.norm(u) * u - [0.0, 0.0, G]
        a1 = acc(v)
        a2 = acc(v + h / 2 * a1)
        a3 = acc(v + h / 2 * a2)
        p = p + h * v + h * h / 6 * (a1 + a2 + a3)
        v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + acc(v + h * a3))
        path.append(p)
    path = np.array(path)
    drone = np.array([0.0, 0.0, 1.5])
    t = np.arange(0.0013, 0.9, 1 / 200)
    pos = np.stack([np.interp(t, h * np.arange(len(path)), path[:, a]) for a in range(3)], 1)
    col = find_collision(t, pos + drone, drone)
    errors = []
    for t_now in (0.2, 0.3, 0.4, 0.5):
        y, z, ts = intersect(*_last_160_ms(t, pos, t_now), 3.0)
        errors.append((math.hypot(y - col.yz[0], z - col.yz[1]), ts - (col.t - t_now)))
    pos_err, ttc_err = np.array(errors).T
    assert np.all(ttc_err < 0) and np.all(np.diff(np.abs(ttc_err)) < 0)
    assert np.all(np.diff(pos_err) < 0)
    np.testing.assert_allclose(pos_err, [0.107, 0.050, 0.018, 0.004], atol=0.002)
    np.testing.assert_allclose(ttc_err, [-0.039, -0.023, -0.012, -0.004], atol=0.001)


def _render(cam, p_base, factor=4):
    """Frame of a ball at p_base (m, base_link): disk of its projected size, in bins."""
    p_opt = cam.rotation().T @ (np.asarray(p_base) - np.asarray(cam.position))
    u = cam.fx * p_opt[0] / p_opt[2] + cam.cx
    v = cam.fy * p_opt[1] / p_opt[2] + cam.cy
    d_px = cam.fx * BALL_DIAMETER_M / p_opt[2]
    return _disk((u + 0.5) / factor - 0.5, (v + 0.5) / factor - 0.5, d_px / factor)


def test_recovers_a_simulated_throw():
    cam = CameraModel()
    p0, v = np.array([2.5, 0.3, 0.2]), np.array([-5.0, -0.2, 1.2])
    t_hit = 2.5 / 5.0
    y_hit, z_hit = 0.3 - 0.2 * t_hit, 0.2 + 1.2 * t_hit - 0.5 * G * t_hit**2
    n = 22
    t_end = 0.02 * (np.arange(n) + 1)
    frames = []
    for te in t_end:  # the ball's swept disk over the window, like an event frame
        frame = np.zeros((80, 80))
        for tau in np.linspace(te - 0.02, te, 5):
            frame = np.maximum(frame, _render(cam, p0 + v * tau - [0, 0, 0.5 * G * tau**2]))
        frames.append(frame)
    stats = BaselineStats()
    pred = predict_recording(np.array(frames), t_end - 0.01, t_end, np.arange(n), cam, PARAMS,
                             stats)
    # the first min_fit - 1 windows have too short a history for a fit; near the end the
    # ball's disk reaches the frame border (no size, no detection)
    assert stats.detected >= n - 2 and stats.fitted >= n - PARAMS.min_fit - 1
    late = slice(8, n)
    pos_err = np.hypot(pred[late, 0] - y_hit, pred[late, 1] - z_hit)
    ttc_err = np.abs(pred[late, 2] - (t_hit - t_end[late]))
    # depth from a few bins of apparent size is coarse far away, better as the ball nears
    assert pos_err.mean() < 0.12 and pos_err[-8:].mean() < 0.05
    assert ttc_err.mean() < 0.03
    assert 'ball detected in 9' in str(stats)


def test_camera_from_meta():
    cam = CameraModel.from_meta({'event_camera': {'fx': 100.0, 'position': [0, 0, 0.1],
                                                  'unused': 1}})
    assert cam.fx == 100.0 and cam.position == (0, 0, 0.1)
    assert CameraModel.from_meta({}) == CameraModel()
    assert math.isclose(CameraModel().fx, 228.5, rel_tol=1e-3)
