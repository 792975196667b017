"""Labels from poses, against closed-form trajectories (no drag: known answers)."""

import math

import numpy as np
import pytest

from eva_ros.errors import ConfigError, WindowError
from eva_ros.learn.labels import (
    LabelConfig,
    ball_distance,
    find_collision,
    label_windows,
    window_targets,
)

G = 9.81
NO_CUT = LabelConfig(barrier_x=None)


def vicon_times(t0=0.0, t1=1.0, hz=200.0, phase=0.0013):
    """Sample times not aligned with any answer (a Vicon clock with its own phase)."""
    return np.arange(t0 + phase, t1, 1 / hz)


def parabola(t, r0, v0, g=G):
    """Drag-free flight: r0 + v0 t - g t^2 / 2 z (m)."""
    t = np.asarray(t)[:, None]
    return np.asarray(r0) + np.asarray(v0) * t + np.array([0, 0, -g / 2]) * t * t


def test_straight_line_closest_approach():
    # Constant velocity, no gravity, passing 0.2 m beside the drone: the closest
    # approach is at t = x0 / v, at (0, 0.2, 0), distance 0.2 m.
    t = vicon_times()
    ball = parabola(t, (2.0, 0.2, 0.0), (-4.0, 0.0, 0.0), g=0.0)
    col = find_collision(t, ball, np.zeros(3), config=NO_CUT)
    assert col.t == pytest.approx(0.5, abs=1e-9)
    assert col.point == pytest.approx((0.0, 0.2, 0.0), abs=1e-9)
    assert col.distance == pytest.approx(0.2, abs=1e-9)
    assert not col.at_barrier
    assert col.inside


def test_parabola_through_the_drone():
    # Aimed so that it passes exactly through the drone origin at t = 0.6 s: d = 0 there.
    tc = 0.6
    v0 = np.array([-3.0, 0.5, 0.0])
    v0[2] = G * tc / 2 + 0.1 / tc  # from z0 = -0.1 back to 0 at tc
    r0 = -v0 * tc + np.array([0, 0, G * tc * tc / 2])
    t = vicon_times()
    col = find_collision(t, parabola(t, r0, v0), np.zeros(3), config=NO_CUT)
    assert col.t == pytest.approx(tc, abs=1e-7)
    assert col.point == pytest.approx((0, 0, 0), abs=1e-7)
    assert col.distance == pytest.approx(0, abs=1e-7)


def test_parabola_closest_approach_matches_the_cubic():
    # d/dt |r|^2 = 0 for r = r0 + v t + a t^2 / 2 is the cubic
    # (a.a / 2) t^3 + (3/2 v.a) t^2 + (v.v + r0.a) t + r0.v = 0.
    r0 = np.array([2.2, -0.4, 0.5])
    v = np.array([-4.5, 0.6, 1.0])
    a = np.array([0, 0, -G])
    roots = np.roots([a @ a / 2, 1.5 * v @ a, v @ v + r0 @ a, r0 @ v])
    real = [z.real for z in roots if abs(z.imag) < 1e-12 and 0 < z.real < 1]
    tc = min(real, key=lambda s: np.linalg.norm(r0 + v * s + a * s * s / 2))
    expected = r0 + v * tc + a * tc * tc / 2
    t = vicon_times()
    col = find_collision(t, parabola(t, r0, v), np.zeros(3), config=NO_CUT)
    assert col.t == pytest.approx(tc, abs=1e-7)
    assert col.point == pytest.approx(tuple(expected), abs=1e-7)


def barrier_throw(bounce: bool):
    """A throw reaching the barrier contact plane x = 0.375 at t = 0.45 s."""
    tc = 0.45
    vx = -4.0
    r0 = np.array([0.375 - vx * tc, 0.1, 0.3])
    v0 = np.array([vx, -0.2, 0.8])
    t = vicon_times()
    ball = parabola(t, r0, v0)
    contact = parabola([tc], r0, v0)[0]
    if bounce:
        # After contact: x reflected with restitution 0.5 (the ball goes back).
        after = t > tc
        s = t[after] - tc
        ball[after, 0] = 0.375 + 0.5 * -vx * s
    return t, ball, tc, contact


@pytest.mark.parametrize('bounce', [False, True])
def test_barrier_cut_off(bounce):
    t, ball, tc, contact = barrier_throw(bounce)
    col = find_collision(t, ball, np.zeros(3))
    assert col.at_barrier
    assert col.t == pytest.approx(tc, abs=1e-7)
    assert col.point == pytest.approx(tuple(contact), abs=1e-7)
    assert col.point[0] == pytest.approx(0.375, abs=1e-7)


def test_no_cut_off_is_the_pure_minimum():
    t, ball, tc, _ = barrier_throw(bounce=False)
    col = find_collision(t, ball, np.zeros(3), config=NO_CUT)
    assert not col.at_barrier
    assert col.t > tc  # it flies on towards the drone


def test_a_ball_beside_the_barrier_is_not_cut():
    t = vicon_times()
    ball = parabola(t, (2.0, 1.2, 0.0), (-4.0, 0.0, 0.0), g=0.0)
    col = find_collision(t, ball, np.zeros(3))
    assert not col.at_barrier
    assert col.point == pytest.approx((0.0, 1.2, 0.0), abs=1e-9)
    assert not col.inside


def test_drone_offset_and_orientation():
    # The same straight line, in a world where the drone sits at (1, 2, 1.2) yawed by
    # 90 degrees: its x axis (towards the thrower) is the world's y axis.
    t = vicon_times()
    local = parabola(t, (2.0, 0.2, 0.1), (-4.0, 0.0, 0.0), g=0.0)
    yaw = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])  # world_from_drone
    drone = np.array([1.0, 2.0, 1.2])
    world = local @ yaw.T + drone
    q = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    col = find_collision(t, world, drone, drone_quat=q, config=NO_CUT)
    assert col.point == pytest.approx((0.0, 0.2, 0.1), abs=1e-9)
    assert col.point_world == pytest.approx(tuple(yaw @ [0, 0.2, 0.1] + drone), abs=1e-9)
    per_sample = np.tile(q, (t.size, 1))
    col2 = find_collision(t, world, np.tile(drone, (t.size, 1)), per_sample, config=NO_CUT)
    assert col2.point == pytest.approx(col.point, abs=1e-12)


def test_window_targets_and_distance():
    t = vicon_times()
    ball = parabola(t, (2.0, 0.2, 0.0), (-4.0, 0.0, 0.0), g=0.0)
    col = find_collision(t, ball, np.zeros(3), config=NO_CUT)
    ends = np.array([0.1, 0.25, 0.5, 0.6])
    tg = window_targets(col, ends)
    assert tg.shape == (4, 3)
    assert tg[:, 0] == pytest.approx([0.2] * 4)
    assert tg[:, 1] == pytest.approx([0.0] * 4, abs=1e-9)
    assert tg[:, 2] == pytest.approx([0.4, 0.25, 0.0, -0.1], abs=1e-9)
    # The ball is 4 m/s * TTC away from the collision point (straight line).
    dist = ball_distance(col, t, ball, ends)
    assert dist == pytest.approx([1.6, 1.0, 0.0, 0.4], abs=1e-6)
    labels = label_windows(t, ball, np.zeros(3), ends, config=NO_CUT)
    assert labels.targets == pytest.approx(tg)
    assert labels.distance == pytest.approx(dist)


def test_label_errors():
    t = vicon_times()
    ball = parabola(t, (2.0, 0.2, 0.0), (-4.0, 0.0, 0.0), g=0.0)
    d = np.zeros(3)
    with pytest.raises(WindowError, match='at least 5 pose samples'):
        find_collision(t[:4], ball[:4], d)
    with pytest.raises(WindowError, match=r'ball positions have shape \(10, 3\)'):
        find_collision(t, ball[:10], d)
    with pytest.raises(WindowError, match='drone positions have shape'):
        find_collision(t, ball, np.zeros((3, 3)))
    bad = ball.copy()
    bad[3, 1] = np.nan
    with pytest.raises(WindowError, match='NaN or infinite'):
        find_collision(t, bad, d)
    t2 = t.copy()
    t2[7] = t2[6]
    with pytest.raises(WindowError, match=r'increase strictly \(t\[7\]'):
        find_collision(t2, ball, d)
    with pytest.raises(WindowError, match='drone orientation has shape'):
        find_collision(t, ball, d, drone_quat=np.ones(3))
    with pytest.raises(WindowError, match='is not a rotation'):
        find_collision(t, ball, d, drone_quat=(0, 0, 0, 0))
    with pytest.raises(ConfigError, match='ball_radius -1 must be positive'):
        find_collision(t, ball, d, config=LabelConfig(ball_radius=-1))
    with pytest.raises(ConfigError, match='barrier_x 0 must be positive or None'):
        find_collision(t, ball, d, config=LabelConfig(barrier_x=0))
