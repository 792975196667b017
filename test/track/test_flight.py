"""The flight model: drag constants, propagation, the crossing of x = 0, closest approach.

Expected values come from the physics (closed forms for drag-free flights, the labels'
worked drag example, a plain RK4 reference in time with 0.1 ms steps), not from the
code under test.
"""

import math

import numpy as np
import pytest
from track_helpers import fly, true_crossing

from eva_ros.track import flight
from eva_ros.track.flight import closest, crossing, propagate


def _state(p, v):
    return np.array([*p, *v], dtype=float)[:, None]


def test_the_simulator_balls_constants():
    k, k_std, g = flight.DRAG_K, flight.DRAG_K_STD, flight.GRAVITY
    area = math.pi * 0.075**2
    assert k == pytest.approx(1.2 * 0.47 * area / (2 * 0.065))  # rho Cd A / (2 m)
    assert k == pytest.approx(0.0767, abs=1e-4)
    # Cd 0.40-0.55 uniform: k from 0.0652 to 0.0897, std (range) / sqrt(12)
    k_lo, k_hi = (1.2 * cd * area / (2 * 0.065) for cd in (0.40, 0.55))
    assert k_std == pytest.approx((k_hi - k_lo) / math.sqrt(12), rel=0.01)
    volume = 4 / 3 * math.pi * 0.075**3  # buoyancy: the air it displaces
    assert g == pytest.approx(9.81 - 9.81 * 1.2 * volume / 0.065)
    assert g == pytest.approx(9.490, abs=1e-3)


def test_drag_free_propagation_is_the_parabola():
    s = propagate(_state((3.0, 0.1, -0.2), (-5.0, 0.2, 3.0)), 0.37, 0.0, 9.81)
    t = 0.37
    expected = [3 - 5 * t, 0.1 + 0.2 * t, -0.2 + 3 * t - 4.905 * t * t, -5.0, 0.2, 3 - 9.81 * t]
    np.testing.assert_allclose(s[:, 0], expected, atol=1e-12)


def test_drag_propagation_matches_the_reference():
    p0, v0 = (3.0, 0.2, 0.1), (-6.0, -0.3, 2.0)
    pos, vel = fly(p0, v0, 0.08, 9.81, [0.02, 0.4], h=1e-4)
    s = _state(p0, v0)
    one = propagate(s, 0.02, 0.08, 9.81)  # one window: a single RK4 step
    np.testing.assert_allclose(one[:3, 0], pos[0], atol=1e-9)
    far = propagate(s, 0.4, 0.08, 9.81)
    np.testing.assert_allclose(far[:3, 0], pos[1], atol=1e-6)
    np.testing.assert_allclose(far[3:, 0], vel[1], atol=1e-6)


def test_drag_free_crossing_is_exact_in_any_number_of_steps():
    # labels' first worked example: x = 3 - 5t = 0 at t = 0.6 s, y = 0.22, z = -0.1658
    s = _state((3.0, 0.1, -0.2), (-5.0, 0.2, 3.0))
    for steps in (1, 2, 5):
        q = crossing(s, 0.0, 9.81, steps)
        assert q[0, 0] == pytest.approx(0.6, abs=1e-12)
        assert q[1, 0] == pytest.approx(0.22, abs=1e-12)
        assert q[2, 0] == pytest.approx(-0.2 + 3.0 * 0.6 - 4.905 * 0.36, abs=1e-12)
        assert q[5, 0] == pytest.approx(3.0 - 9.81 * 0.6, abs=1e-12)


def test_drag_crossing_matches_the_labels_worked_example():
    # docs/labels.md: from (3, 0.2, 0.1) at (-6, -0.3, 2.0) m/s, k = 0.08 1/m:
    # t = 0.5671 s, (y, z) = (0.0500, -0.3545) m
    p0, v0 = (3.0, 0.2, 0.1), (-6.0, -0.3, 2.0)
    q = crossing(_state(p0, v0), 0.08, 9.81, 3)
    assert q[0, 0] == pytest.approx(0.5671, abs=5e-5)
    assert q[1, 0] == pytest.approx(0.0500, abs=5e-5)
    assert q[2, 0] == pytest.approx(-0.3545, abs=5e-5)
    t, y, z = true_crossing(p0, v0, 0.08, 9.81)
    assert q[0, 0] == pytest.approx(t, abs=5e-6)
    assert q[1, 0] == pytest.approx(y, abs=1e-9)
    assert q[2, 0] == pytest.approx(z, abs=2.5e-5)
    # drag along v keeps the horizontal direction: y is exact whatever the steps
    assert crossing(_state(p0, v0), 0.08, 9.81, 1)[1, 0] == pytest.approx(0.05, abs=1e-12)


@pytest.mark.parametrize('seed', range(3))
def test_crossing_steps_of_a_quarter_second_are_sub_millimetre(seed):
    """The tracker's default (crossing_step_s = 0.25 s): < 0.15 mm and 0.03 ms on flights
    of up to ~1 s, lobs included."""
    rng = np.random.default_rng(seed)
    for _ in range(4):
        p0 = (rng.uniform(1.5, 4.0), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5))
        v0 = (-rng.uniform(3.0, 8.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 4.0))
        t, y, z = true_crossing(p0, v0, flight.DRAG_K, flight.GRAVITY)
        if t > 1.0:
            continue
        steps = max(1, math.ceil(p0[0] / -v0[0] / 0.25))
        q = crossing(_state(p0, v0), flight.DRAG_K, flight.GRAVITY, steps)
        assert abs(q[0, 0] - t) < 3e-5
        assert abs(q[1, 0] - y) < 1e-6
        assert abs(q[2, 0] - z) < 1.5e-4


def test_a_ball_past_the_plane_crosses_in_the_past():
    s = _state((-0.1, 0.0, 0.0), (-5.0, 1.0, 0.0))  # drag-free: crossed at t = -0.02 s
    q = crossing(s, 0.0, 9.81, 2)
    assert q[0, 0] == pytest.approx(-0.02, abs=1e-12)
    assert q[1, 0] == pytest.approx(-0.02, abs=1e-12)
    assert q[2, 0] == pytest.approx(-4.905 * 0.02**2, abs=1e-12)


def test_batched_flights_are_flown_independently():
    cols = [((3.0, 0.2, 0.1), (-6.0, -0.3, 2.0)), ((2.0, -0.4, 0.3), (-4.0, 0.5, 1.0)),
            ((1.0, 0.0, 0.0), (-2.0, 0.0, 0.0))]
    batch = np.hstack([_state(p, v) for p, v in cols])
    k = np.array([0.08, 0.0, 0.05])
    together = crossing(batch, k, 9.81, 3)
    for i, (p, v) in enumerate(cols):
        np.testing.assert_allclose(together[:, i], crossing(_state(p, v), k[i], 9.81, 3)[:, 0],
                                   rtol=0, atol=1e-14)


def test_closest_approach_drag_free_known_answers():
    # parallel to the plane, no gravity: nearest at t = 0.5 s, (0.5, 0, 0)
    t, p = closest(_state((0.5, -1.0, 0.0), (0.0, 2.0, 0.0)), 0.0, 0.0, 1.0)
    assert t[0] == pytest.approx(0.5, abs=1e-6)
    np.testing.assert_allclose(p[:, 0], (0.5, 0.0, 0.0), atol=1e-6)
    # flying away: the nearest point is now
    t, p = closest(_state((2.0, 0.5, 0.0), (1.0, 0.2, 0.5)), 0.0, 9.81, 1.0)
    assert t[0] == 0.0
    np.testing.assert_allclose(p[:, 0], (2.0, 0.5, 0.0), atol=1e-12)
    # with gravity: d|r|^2/dt / 2 = r . v, a cubic in t
    p0, v0, g = np.array([1.0, -0.5, 0.5]), np.array([0.5, 1.0, 1.0]), 9.81
    a = np.array([0.0, 0.0, -g])
    cubic = [0.5 * a @ a, 1.5 * v0 @ a, v0 @ v0 + p0 @ a, p0 @ v0]
    roots = [r.real for r in np.roots(cubic) if abs(r.imag) < 1e-12 and 0 < r.real < 1]
    best = min(roots, key=lambda s: np.linalg.norm(p0 + v0 * s + 0.5 * a * s * s))
    t, p = closest(_state(p0, v0), 0.0, g, 1.0)
    assert t[0] == pytest.approx(best, abs=1e-5)
    np.testing.assert_allclose(p[:, 0], p0 + v0 * best + 0.5 * a * best**2, atol=2e-5)


def test_closest_approach_with_drag_matches_the_reference():
    p0, v0 = (3.0, 0.3, 0.2), (-1.5, 0.0, 1.0)  # slow: falls far below before the plane
    t, p = closest(_state(p0, v0), flight.DRAG_K, flight.GRAVITY, 1.0)
    times = np.arange(1, 10001) * 1e-4
    pos, _ = fly(p0, v0, flight.DRAG_K, flight.GRAVITY, times, h=1e-4)
    i = int(np.argmin(np.linalg.norm(pos, axis=1)))
    assert t[0] == pytest.approx(times[i], abs=2e-4)
    np.testing.assert_allclose(p[:, 0], pos[i], atol=3e-4)
    assert np.linalg.norm(p[:, 0]) == pytest.approx(np.linalg.norm(pos[i]), abs=5e-5)
