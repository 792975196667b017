"""Labels from poses, against closed-form trajectories (no drag: known answers) and, for
drag, against a trajectory integrated here with a known drag coefficient."""

import functools
import math

import numpy as np
import pytest

from eva_ros.errors import ConfigError, WindowError
from eva_ros.learn.labels import (
    LabelConfig,
    ball_distance,
    find_collision,
    fit_free_flight,
    label_windows,
    window_targets,
)

G = 9.81
BARRIER = LabelConfig(rule='barrier')
NO_CUT = LabelConfig(rule='barrier', barrier_x=None)
PLANE = LabelConfig(rule='plane')
DRONE = np.array([0.0, 0.0, 1.5])
"""Drone origin in the world (m) for rule 'plane': the floor is world z = 0."""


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
    assert not col.at_barrier and col.case == 'closest' and col.flight is None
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
    col = find_collision(t, ball, np.zeros(3), config=BARRIER)
    assert col.at_barrier and col.case == 'barrier'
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
    col = find_collision(t, ball, np.zeros(3), config=BARRIER)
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
    with pytest.raises(ConfigError, match=r"rule 'wall' is not one of \('barrier', 'plane'\)"):
        find_collision(t, ball, d, config=LabelConfig(rule='wall'))
    with pytest.raises(ConfigError, match='horizon 0 must be positive'):
        find_collision(t, ball, d, config=LabelConfig(rule='plane', horizon=0))
    with pytest.raises(ConfigError, match='flight_tolerance -0.001 must be positive'):
        find_collision(t, ball, d, config=LabelConfig(rule='plane', flight_tolerance=-0.001))
    with pytest.raises(ConfigError, match='floor_z nan must be finite or None'):
        find_collision(t, ball, d, config=LabelConfig(rule='plane', floor_z=math.nan))
    # A ball lying still (on a table, in the hand) has no free flight.
    still = np.tile([2.0, 0.0, 1.0], (t.size, 1))
    with pytest.raises(WindowError, match='no free flight in the ball poses'):
        find_collision(t, still, DRONE, config=PLANE)
    with pytest.raises(WindowError, match='no free flight in the ball poses'):
        fit_free_flight(t, still)


# Rule 'plane': where the free flight crosses the drone's plane x = 0 (docs/labels.md).
# Throws are written in the drone frame and put into the world at DRONE (axes aligned).


def test_the_default_rule_is_the_plane():
    # The output contract's rule (msg_docs/README.md); the paper's stays selectable.
    assert LabelConfig().rule == 'plane'
    assert LabelConfig(rule='barrier').rule == 'barrier'


@pytest.mark.parametrize('t1', [0.8, 0.4])
def test_plane_drag_free_parabola_crossing(t1):
    # From x = 3 m at 5 m/s towards the drone: x = 3 - 5 t is 0 at t = 0.6 s, where
    # y = 0.1 + 0.2 * 0.6 = 0.22 m and z = -0.2 + 3.0 * 0.6 - 9.81 / 2 * 0.36 = -0.1658 m.
    # t1 = 0.4: the poses end 1 m before the plane; the flight is extrapolated.
    t = vicon_times(t1=t1)
    ball = parabola(t, (3.0, 0.1, -0.2), (-5.0, 0.2, 3.0)) + DRONE
    col = find_collision(t, ball, DRONE, config=PLANE)
    assert col.case == 'crossing' and not col.at_barrier
    assert col.t == pytest.approx(0.6, abs=1e-9)
    assert col.point == pytest.approx((0.0, 0.22, -0.1658), abs=1e-9)
    assert col.point_world == pytest.approx((0.0, 0.22, 1.5 - 0.1658), abs=1e-9)
    assert col.distance == pytest.approx(math.hypot(0.22, 0.1658), abs=1e-9)
    assert col.inside
    # Drag-free comes out exact: no drag, standard gravity, every pose in the flight.
    assert col.flight.drag_k == pytest.approx(0.0, abs=1e-9)
    assert col.flight.gravity == pytest.approx(G, abs=1e-9)
    assert col.flight.samples == t.size and col.flight.rms < 1e-9


def test_plane_miss_beside_the_drone():
    # 1 m to the side: y stays 1.0 m; x = 3 - 5 t is 0 at t = 0.6 s, where
    # z = 2.5 * 0.6 - 9.81 / 2 * 0.36 = -0.2658 m. Still a crossing, outside the square.
    t = vicon_times(t1=0.9)
    ball = parabola(t, (3.0, 1.0, 0.0), (-5.0, 0.0, 2.5)) + DRONE
    col = find_collision(t, ball, DRONE, config=PLANE)
    assert col.case == 'crossing'
    assert col.t == pytest.approx(0.6, abs=1e-9)
    assert col.point == pytest.approx((0.0, 1.0, -0.2658), abs=1e-9)
    assert not col.inside
    # The barrier rule labels its closest approach instead, off the drone's plane.
    old = find_collision(t, ball, DRONE, config=BARRIER)
    assert old.case == 'closest' and old.point[0] > 0.1


def test_plane_ball_that_falls_short():
    # The drone 1.0 m above the floor; from (3, 0.3, 0.2) m at (-3, 0, 1) m/s the ball's
    # centre comes down to the floor plus its radius (drone z = -1 + 0.075) when
    # 4.905 t^2 - t - 1.125 = 0, t_f = (1 + sqrt(1 + 4 * 4.905 * 1.125)) / 9.81 = 0.5916 s,
    # at x = 3 - 3 t_f = 1.23 m: it never reaches the plane. Then it bounces (restitution
    # 0.6, friction 0.8). The label is its closest approach to the drone before t_f.
    drone = np.array([0.0, 0.0, 1.0])
    r0, v0 = np.array([3.0, 0.3, 0.2]), np.array([-3.0, 0.0, 1.0])
    t_f = (1 + math.sqrt(1 + 4 * (G / 2) * 1.125)) / G
    t = vicon_times(t1=0.8)
    ball = parabola(t, r0, v0)
    after = t > t_f
    s = t[after] - t_f
    ball[after, 0] = 3 - 3 * t_f - 0.8 * 3 * s
    ball[after, 2] = -1 + 0.075 + 0.6 * (G * t_f - 1) * s - G / 2 * s * s
    # Closest approach: the real root in (0, t_f) of d/dt |r|^2 / 2 = 0 (the cubic of
    # test_parabola_closest_approach_matches_the_cubic), if nearer than the ends.
    a = np.array([0, 0, -G])
    roots = np.roots([a @ a / 2, 1.5 * v0 @ a, v0 @ v0 + r0 @ a, r0 @ v0])
    cands = [0.0, t_f] + [z.real for z in roots if abs(z.imag) < 1e-12 and 0 < z.real < t_f]
    tc = min(cands, key=lambda c: np.linalg.norm(r0 + v0 * c + a * c * c / 2))
    expected = r0 + v0 * tc + a * tc * tc / 2
    assert tc == pytest.approx(0.5723, abs=1e-4)  # before the floor: a true minimum
    col = find_collision(t, ball + drone, drone, config=PLANE)
    assert col.case == 'closest'
    assert col.flight.t_end < t_f
    assert col.t == pytest.approx(tc, abs=1e-7)
    assert col.point == pytest.approx(tuple(expected), abs=1e-7)  # (1.2831, 0.3, -0.8342)
    assert col.distance == pytest.approx(np.linalg.norm(expected), abs=1e-7)  # 1.5596 m


def test_plane_flies_through_the_barrier():
    # barrier_throw: it meets the barrier's contact plane x = 0.375 at t = 0.45 s and
    # bounces back. Its free flight x = 0.375 - 4 (t - 0.45) reaches x = 0 at
    # t = 0.45 + 0.375 / 4 = 0.54375 s, where y = 0.1 - 0.2 t = -0.00875 m and
    # z = 0.3 + 0.8 t - 9.81 / 2 t^2 = -0.71523 m.
    t, ball, tc, contact = barrier_throw(bounce=True)
    keep = t < 0.7
    t, ball = t[keep], ball[keep] + DRONE
    col = find_collision(t, ball, DRONE, config=PLANE)
    tx = 0.45 + 0.375 / 4
    assert col.case == 'crossing'
    assert col.flight.t_end < tc < col.flight.t_end + 0.005  # the last pose before contact
    assert col.t == pytest.approx(tx, abs=1e-9)
    assert col.point == pytest.approx((0.0, 0.1 - 0.2 * tx, 0.3 + 0.8 * tx - G / 2 * tx**2),
                                      abs=1e-9)  # fmt: skip
    assert col.point[2] == pytest.approx(-0.71523, abs=1e-5)
    # The paper's rule on the same poses: the contact at x = 0.375 m.
    old = find_collision(t, ball, DRONE, config=BARRIER)
    assert old.case == 'barrier'
    assert old.t == pytest.approx(tc, abs=1e-7)
    assert old.point == pytest.approx(tuple(contact), abs=1e-7)  # (0.375, 0.01, -0.33326)


K_DRAG = 0.08
"""Drag k = rho Cd A / (2 m) (1/m) of the drag tests: a 15 cm, 65 g ball with Cd 0.49."""


def rk4_flight(r0, v0, k, t, h=1e-4):
    """Ball centre at times t (s) for dv/dt = -g z - k |v| v, by RK4 with steps of h
    (at most; fine against the 5 ms the code under test uses), from r0, v0 at t = 0."""
    def acc(v):
        return -k * np.linalg.norm(v) * v - np.array([0.0, 0.0, G])

    p, v, now, out = np.array(r0, float), np.array(v0, float), 0.0, []
    for target in t:
        n = max(1, math.ceil((target - now) / h))
        step = (target - now) / n
        for _ in range(n):
            a1 = acc(v)
            a2 = acc(v + step / 2 * a1)
            a3 = acc(v + step / 2 * a2)
            a4 = acc(v + step * a3)
            p = p + step * v + step * step / 6 * (a1 + a2 + a3)
            v = v + step / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        now = target
        out.append(p)
    return np.array(out)


DRAG_R0, DRAG_V0 = (3.0, 0.2, 0.1), (-6.0, -0.3, 2.0)


@functools.cache
def drag_flight():
    """The drag flight at 200 Hz, t = 0 .. 0.895 s, and the time (s) and point where it
    crosses x = 0: the fine-step path (0.1 ms) interpolated linearly around it."""
    tf = np.arange(1, 9000) * 1e-4
    path = rk4_flight(DRAG_R0, DRAG_V0, K_DRAG, tf)
    i = int(np.flatnonzero(path[:, 0] <= 0)[0])
    w = path[i - 1, 0] / (path[i - 1, 0] - path[i, 0])
    poses = np.vstack([DRAG_R0, path[49::50]])  # every 5 ms
    crossing = path[i - 1] + w * (path[i] - path[i - 1])
    return np.arange(poses.shape[0]) * 0.005, poses, tf[i - 1] + w * 1e-4, crossing


@pytest.mark.parametrize('noise', [0.0, 0.0003])
@pytest.mark.parametrize('bounce', [False, True])
def test_plane_with_drag_matches_the_integrated_flight(bounce, noise):
    # Thrown at 6.3 m/s with k = 0.08 1/m (drag ~3 m/s^2): it crosses x = 0 at
    # t = 0.5671 s, (y, z) = (0.0500, -0.3545) m (y: drag keeps the horizontal path
    # straight, 0.2 - 0.3 * 3 / 6); drag-free it would at 0.5 s, z = -0.1263 m.
    # bounce: it meets the barrier (x = 0.375 m, restitution 0.45); the flight before
    # the contact is extrapolated through it, drag included. noise: Vicon-like, 0.3 mm.
    t, ball, tc, pc = drag_flight()
    ball = ball.copy()
    if bounce:
        hit = ball[:, 0] <= 0.375  # poses past the contact plane: mirrored, slowed
        ball[hit, 0] = 0.375 + 0.45 * (0.375 - ball[hit, 0])
    rng = np.random.default_rng(7)
    ball = ball + DRONE + rng.normal(0, noise, ball.shape)
    drone = DRONE + rng.normal(0, noise, ball.shape)
    col = find_collision(t, ball, drone, config=PLANE)
    assert col.case == 'crossing'
    tol = 1e-5 if noise == 0 else 2e-3  # m: a few mm with noise
    assert col.point[1:] == pytest.approx(tuple(pc[1:]), abs=tol)
    assert col.t == pytest.approx(tc, abs=tol / 6)  # s: the ball moves ~6 m/s
    assert col.flight.drag_k == pytest.approx(K_DRAG, rel=1e-6 if noise == 0 else 0.05)
    # The reference itself: drag delays the crossing by 67 ms and lowers it by 23 cm.
    assert tc == pytest.approx(0.5671, abs=1e-4)
    assert pc[1:] == pytest.approx((0.05, -0.3545), abs=1e-4)


def test_plane_ignores_the_throwers_hand():
    # The ball rests in the hand for 0.1 s, is pushed uniformly for 0.15 s to
    # (-5, 0.2, 2.5) m/s at (3, 0.1, 0) m, then flies drag-free: x = 3 - 5 s reaches 0
    # at s = 0.6 s after release (t = 0.85 s), y = 0.1 + 0.2 s = 0.22 m,
    # z = 2.5 s - 9.81 / 2 s^2 = -0.2658 m.
    t_hold, t_wind = 0.1, 0.15
    rel, v_rel = np.array([3.0, 0.1, 0.0]), np.array([-5.0, 0.2, 2.5])
    t = vicon_times(t1=1.2)
    ball = parabola(t - t_hold - t_wind, rel, v_rel)
    start = rel - v_rel * t_wind / 2
    push = (t >= t_hold) & (t < t_hold + t_wind)
    ball[push] = start + v_rel / t_wind / 2 * (t[push, None] - t_hold) ** 2
    ball[t < t_hold] = start
    col = find_collision(t, ball + DRONE, DRONE, config=PLANE)
    assert col.case == 'crossing'
    # Hand poses within flight_tolerance (2 mm) of the flight may join it: a pose or two.
    assert t_hold + t_wind - 0.011 <= col.flight.t_start <= t_hold + t_wind + 0.005
    assert col.t == pytest.approx(0.85, abs=1e-5)
    assert col.point == pytest.approx((0.0, 0.22, -0.2658), abs=5e-5)


def test_plane_drone_offset_and_orientation():
    # test_plane_drag_free_parabola_crossing's throw, with the drone at (1, 2, 1.2) m
    # yawed by 90 degrees (its x axis is the world's y axis): the same label.
    t = vicon_times(t1=0.8)
    local = parabola(t, (3.0, 0.1, -0.2), (-5.0, 0.2, 3.0))
    yaw = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])  # world_from_drone
    drone = np.array([1.0, 2.0, 1.2])
    q = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    col = find_collision(t, local @ yaw.T + drone, drone, drone_quat=q, config=PLANE)
    assert col.t == pytest.approx(0.6, abs=1e-9)
    assert col.point == pytest.approx((0.0, 0.22, -0.1658), abs=1e-9)
    assert col.point_world == pytest.approx(tuple(yaw @ [0, 0.22, -0.1658] + drone), abs=1e-9)


def test_plane_horizon_ends_the_search():
    # The poses end at t = 0.3963 s, 1 m short of the plane, which the flight reaches
    # at 0.6 s; with a horizon of 0.1 s the arc ends at 0.4963 s first, still nearing
    # the drone: the closest approach is that end of the arc.
    t = vicon_times(t1=0.4)
    r0, v0 = np.array([3.0, 0.1, -0.2]), np.array([-5.0, 0.2, 3.0])
    ball = parabola(t, r0, v0) + DRONE
    col = find_collision(t, ball, DRONE, config=LabelConfig(rule='plane', horizon=0.1))
    end = t[-1] + 0.1
    assert col.case == 'closest'
    assert col.t == pytest.approx(end, abs=1e-9)
    assert col.point == pytest.approx(tuple(r0 + v0 * end - [0, 0, G / 2 * end**2]), abs=1e-9)


def test_plane_windows_count_down_to_the_crossing():
    t = vicon_times(t1=0.8)
    ball = parabola(t, (3.0, 0.1, -0.2), (-5.0, 0.2, 3.0)) + DRONE
    labels = label_windows(t, ball, DRONE, np.array([0.2, 0.5, 0.7]), config=PLANE)
    expected = [[0.22, -0.1658, 0.4], [0.22, -0.1658, 0.1], [0.22, -0.1658, -0.1]]
    assert labels.targets == pytest.approx(np.array(expected), abs=1e-9)
    assert labels.collision.case == 'crossing'
