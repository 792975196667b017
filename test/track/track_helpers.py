"""Reference physics for the tracker tests, independent of eva_ros.track.flight: a plain
RK4 on Python floats in time with small steps, the crossing of x = 0 by bisection on
the cubic Hermite between two steps, and the pinhole projection of a ball."""

import math

import numpy as np


def accel(v, k, g):
    c = -k * math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (c * v[0], c * v[1], c * v[2] - g)


def rk4_step(p, v, h, k, g):
    a1 = accel(v, k, g)
    v2 = tuple(v[i] + 0.5 * h * a1[i] for i in range(3))
    a2 = accel(v2, k, g)
    v3 = tuple(v[i] + 0.5 * h * a2[i] for i in range(3))
    a3 = accel(v3, k, g)
    v4 = tuple(v[i] + h * a3[i] for i in range(3))
    a4 = accel(v4, k, g)
    p = tuple(p[i] + h / 6 * (v[i] + 2 * v2[i] + 2 * v3[i] + v4[i]) for i in range(3))
    v = tuple(v[i] + h / 6 * (a1[i] + 2 * a2[i] + 2 * a3[i] + a4[i]) for i in range(3))
    return p, v


def fly(p0, v0, k, g, times, h=5e-4):
    """Positions and velocities (n, 3) at the increasing times (s, from 0)."""
    p, v, t = tuple(p0), tuple(v0), 0.0
    pos, vel = [], []
    for tq in times:
        n = max(1, math.ceil((tq - t) / h)) if tq > t else 0
        for _ in range(n):
            p, v = rk4_step(p, v, (tq - t) / n, k, g)
        t = tq
        pos.append(p)
        vel.append(v)
    return np.array(pos), np.array(vel)


def true_crossing(p0, v0, k, g, h=1e-4):
    """(t s, y m, z m) where the flight from p0, v0 first meets x = 0."""
    p, v, t = tuple(p0), tuple(v0), 0.0
    while True:
        p1, v1 = rk4_step(p, v, h, k, g)
        if p1[0] <= 0.0:
            break
        p, v, t = p1, v1, t + h
        assert t < 10.0, 'no crossing'
    a, b = 0.0, h
    for _ in range(60):  # bisection on the RK4 step itself: exact to its own accuracy
        mid = 0.5 * (a + b)
        if rk4_step(p, v, mid, k, g)[0][0] > 0.0:
            a = mid
        else:
            b = mid
    q, _ = rk4_step(p, v, 0.5 * (a + b), k, g)
    return t + 0.5 * (a + b), q[1], q[2]


def project(cam, p, radius=0.075):
    """(u, v, r) px of a ball centred at p (base_link, m): pinhole, r = f R / Z with
    f = (fx + fy) / 2 (as the detector's targets)."""
    po = cam.rotation().T @ (np.asarray(p, float) - np.asarray(cam.position))
    return (cam.fx * po[0] / po[2] + cam.cx, cam.fy * po[1] / po[2] + cam.cy,
            0.5 * (cam.fx + cam.fy) * radius / po[2])


def sample_throw(rng, g):
    """A throw from 2-4 m in front of the drone, aimed (drag-free) at a point of the
    drone's plane within 0.5 m of its centre, 0.35-0.8 s of flight."""
    p0 = np.array([rng.uniform(2.0, 4.0), rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.6)])
    flight_time = rng.uniform(0.35, 0.8)
    target = np.array([0.0, rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)])
    v0 = (target - p0) / flight_time + np.array([0.0, 0.0, 0.5 * g * flight_time])
    return p0, v0


def visible(cam, uvr):
    """The ball is whole in the image and not too close (a detector would see it)."""
    u, v, r = uvr
    return 0 < r < 40 and r < u < cam.width - r and r < v < cam.height - r

