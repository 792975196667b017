"""The ball's free flight in base_link and where it meets the drone's plane (pure numpy).

Model (as the labels, docs/labels.md): ``dv/dt = -g z - k |v| v``, gravity ``g`` (m/s^2)
along -z and quadratic drag ``k`` (1/m). The drone is treated as static over a throw
(~1 s), so ``base_link`` (REP 103: x forward towards the thrower, y left, z up) is taken
as an inertial frame: no rotation or motion of the drone enters the model.

Everything here is batched over the last axis: a state is an array (6, B) of rows
x, y, z (m), vx, vy, vz (m/s) and B flights (the unscented transform's sigma points) are
flown with the same few numpy calls as one; ``k`` is (B,) or a scalar.

The crossing of the plane x = 0 is integrated with x as the independent variable
(:func:`crossing`): the flight from x0 to x = 0 in a fixed number of RK4 steps, so no
root is searched for and the end point lies on the plane exactly. In x, a drag-free
flight is a polynomial (t linear, z quadratic) that RK4 integrates exactly, and the
direction of the horizontal velocity never changes (drag acts along v, so vy / vx is
constant and y is exact too); drag only bends t(x) and z(x), on the scale of 1 / k ~ 13 m
and of the fall. Steps of at most 0.25 s of flight stay under 0.15 mm and 0.03 ms on
flights of up to 1 s (test/track/test_flight.py).
"""

from __future__ import annotations

import math

import numpy as np

BALL_RADIUS_M = 0.075
"""Radius of the foam ball (m): 15 cm diameter (simulation.md)."""

# The simulator's ball (eva_ros.sim.physics.Ball), written out: the tracker sits below it.
_RHO_AIR, _MASS_KG, _CD, _CD_RANGE = 1.2, 0.065, 0.47, (0.40, 0.55)
_K_PER_CD = _RHO_AIR * math.pi * BALL_RADIUS_M**2 / (2 * _MASS_KG)

DRAG_K = _CD * _K_PER_CD
"""Drag k = rho Cd A / (2 m) of the simulator's ball (1/m): air 1.2 kg/m^3, Cd 0.47,
15 cm, 65 g: 0.0767 (``Ball().drag_k``)."""

DRAG_K_STD = (_CD_RANGE[1] - _CD_RANGE[0]) * _K_PER_CD / math.sqrt(12)
"""Spread (1/m) of k over the simulator's Cd, uniform in 0.40-0.55 (k 0.065-0.090):
0.0070."""

GRAVITY = 9.81 * (1 - _RHO_AIR * (4 / 3) * math.pi * BALL_RADIUS_M**3 / _MASS_KG)
"""Downward acceleration of the foam ball (m/s^2): g = 9.81 less its buoyancy (the air
it displaces: 0.32), 9.490 (``Ball().gravity``)."""


_ONES3 = np.ones(3)


def derivative(state: np.ndarray, k: np.ndarray | float, g: float) -> np.ndarray:
    """d(state)/dt (6, B) of states (6, B): velocities, then gravity and drag."""
    v = state[3:]
    speed = np.sqrt(_ONES3 @ (v * v))
    out = np.empty_like(state)
    out[:3] = v
    np.multiply(v, -k * speed, out=out[3:])
    out[5] -= g
    return out


def propagate(state: np.ndarray, dt: float, k: np.ndarray | float, g: float,
              max_step: float = 0.05) -> np.ndarray:
    """States (6, B) after ``dt`` s (RK4, steps of at most ``max_step`` s; dt may be < 0)."""
    n = max(1, math.ceil(abs(dt) / max_step - 1e-9))
    h = dt / n
    s = state
    for _ in range(n):
        d1 = derivative(s, k, g)
        d2 = derivative(s + 0.5 * h * d1, k, g)
        d3 = derivative(s + 0.5 * h * d2, k, g)
        d4 = derivative(s + h * d3, k, g)
        s = s + h / 6 * (d1 + 2 * (d2 + d3) + d4)
    return s


def _d_dx(q: np.ndarray, nk: np.ndarray | float, g: float) -> np.ndarray:
    """d/dx of q = (t, y, z, vx, vy, vz) (6, B): dt/dx = 1 / vx, the rest d/dt over vx;
    ``nk`` = -k. (Ten numpy calls: their overhead, not the B columns, is the cost.)"""
    v = q[3:]
    out = np.empty_like(q)
    out[0] = 1.0
    out[1:3] = v[1:]
    np.multiply(v, nk * np.sqrt(_ONES3 @ (v * v)), out=out[3:])
    out[5] -= g
    out /= v[0]
    return out


def crossing(state: np.ndarray, k: np.ndarray | float, g: float, steps: int) -> np.ndarray:
    """Where and when flights (6, B) meet the plane x = 0: rows t (s, from now), y, z (m),
    vx, vy, vz (m/s) at the crossing, (6, B).

    Integrated in x (module doc), forwards for x > 0 and backwards for a ball already past
    the plane (t < 0 then). Needs vx < 0 (approaching) in every flight; the caller clips it.
    """
    h = -state[0] / steps  # (B,) the x step of each flight
    half, sixth = 0.5 * h, h / 6
    nk = -np.asarray(k, dtype=np.float64)
    q = state.copy()
    q[0] = 0.0
    for _ in range(steps):
        d1 = _d_dx(q, nk, g)
        d2 = _d_dx(q + half * d1, nk, g)
        d3 = _d_dx(q + half * d2, nk, g)
        d4 = _d_dx(q + h * d3, nk, g)
        q += sixth * (d1 + 2 * (d2 + d3) + d4)
    return q


def closest(state: np.ndarray, k: np.ndarray | float, g: float, horizon: float,
            max_step: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Closest approach to the drone origin within ``horizon`` s of flights (6, B):
    times (B,) s from now and positions (3, B) m.

    RK4 nodes every ``max_step`` s at most; the minimum lies in the two intervals around
    the nearest node, where the flight is the cubic Hermite through the nodes' positions
    and velocities (as accurate as RK4), searched on a grid of 1/128 of a step and
    refined by a parabola through the best three grid points: with steps of 0.25 s,
    within ~0.1 mm of the flight and 50 um of its distance.
    """
    n = max(2, math.ceil(horizon / max_step - 1e-9))
    h = horizon / n
    nodes = np.empty((n + 1,) + state.shape)
    nodes[0] = state
    for i in range(n):
        nodes[i + 1] = propagate(nodes[i], h, k, g, max_step=h)
    cols = np.arange(state.shape[1])
    near = np.argmin(np.einsum('nib,nib->nb', nodes[:, :3], nodes[:, :3]), axis=0)
    lo = np.clip(near - 1, 0, n - 2)
    ends = [nodes[lo + j, :, cols].T for j in range(3)]  # (6, B) at nodes lo, lo+1, lo+2
    m = 128
    w = _hermite_weights(np.arange(m) / m).T  # (m, 4)
    pos = np.concatenate([
        (w @ np.stack((a[:3], h * a[3:], c[:3], h * c[3:])).reshape(4, -1)).reshape(m, 3, -1)
        for a, c in ((ends[0], ends[1]), (ends[1], ends[2]))
    ] + [ends[2][None, :3]])  # (2m + 1, 3, B)
    d2 = np.einsum('gib,gib->gb', pos, pos)
    best = np.argmin(d2, axis=0)
    inner = np.clip(best, 1, 2 * m - 1)
    f0, f1, f2 = d2[inner - 1, cols], d2[inner, cols], d2[inner + 1, cols]
    den = f0 - 2 * f1 + f2
    shift = np.clip(0.5 * (f0 - f2) / np.where(den > 0, den, np.inf), -1.0, 1.0)
    at_end = (best == 0) | (best == 2 * m)
    t = (lo + np.where(at_end, best, inner + shift) / m) * h
    t = np.clip(t, 0.0, horizon)
    return t, _hermite_at(nodes, t, h)


def _hermite_weights(u: np.ndarray) -> np.ndarray:
    """Cubic Hermite basis (4, ...) at u in [0, 1]: p0, h v0, p1, h v1."""
    u2, u3 = u * u, u * u * u
    return np.stack([2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2])


def _hermite_at(nodes: np.ndarray, t: np.ndarray, h: float) -> np.ndarray:
    """Positions (3, B) at times t (B,) on the Hermite cubics through the nodes."""
    n = nodes.shape[0] - 1
    b = np.arange(nodes.shape[2])
    j = np.clip(np.floor(t / h).astype(int), 0, n - 1)
    u = t / h - j
    a, c = nodes[j, :, b].T, nodes[j + 1, :, b].T  # (6, B)
    w = _hermite_weights(u)
    return w[0] * a[:3] + w[1] * h * a[3:] + w[2] * c[:3] + w[3] * h * c[3:]
