"""Ball flight: gravity, buoyancy and quadratic drag (RK4), barrier and floor bounces, aiming.

Everything here is in the drone frame ``base_link`` (REP 103: x forward towards the
thrower, y left, z up; origin at the drone's centre), in metres and seconds. The drone is
static and its axes are aligned with the world (Vicon) frame, so a world position is a
drone-frame position plus the drone's world position.

Equation of motion (simulation.md): ``dv/dt = -g_eff z - k |v| v`` with
``k = rho Cd A / (2 m)`` (1/m) and ``g_eff = g (1 - rho V / m)`` when buoyancy is on.
The plexiglass barrier, when there is one (the ABCD set-up; ``barrier=None``: a drone in
the field), is the plane ``x = barrier.x`` (limited to ``|y| <= half_width``,
``|z| <= half_height``); the ball bounces off it when its surface touches it (centre at
``x = barrier.x + radius``), and off the floor at ``z = floor_z``. The drone itself is
not an obstacle: a ball flies through it.
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from eva_ros.errors import ConfigError

G = 9.81
"""Gravity (m/s^2)."""
RHO_AIR = 1.2
"""Air density (kg/m^3)."""


@dataclasses.dataclass(frozen=True)
class Ball:
    """The foam ball: 15 cm, 65 g, drag coefficient Cd (Newton regime, 0.40-0.55)."""

    diameter: float = 0.15
    mass: float = 0.065
    drag_coefficient: float = 0.47
    buoyancy: bool = True

    @property
    def radius(self) -> float:
        """Radius (m)."""
        return self.diameter / 2

    @property
    def drag_k(self) -> float:
        """k = rho Cd A / (2 m) (1/m): drag deceleration is k |v|^2."""
        area = math.pi * self.radius**2
        return RHO_AIR * self.drag_coefficient * area / (2 * self.mass)

    @property
    def gravity(self) -> float:
        """Effective downward acceleration (m/s^2), buoyancy subtracted when enabled."""
        if not self.buoyancy:
            return G
        volume = 4 / 3 * math.pi * self.radius**3
        return G * (1 - RHO_AIR * volume / self.mass)


@dataclasses.dataclass(frozen=True)
class Barrier:
    """The plexiglass sheet in front of the drone (drone frame, m)."""

    x: float = 0.30
    half_width: float = 0.75
    half_height: float = 0.75
    restitution: float = 0.45
    """Normal velocity kept (reversed) at a bounce."""
    friction: float = 0.8
    """Tangential velocity kept at a bounce."""


FLOOR_RESTITUTION = 0.6
FLOOR_FRICTION = 0.8


@numba.njit(cache=True)
def _accel(v, k, g):
    s = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    a = np.empty(3)
    a[0] = -k * s * v[0]
    a[1] = -k * s * v[1]
    a[2] = -g - k * s * v[2]
    return a


@numba.njit(cache=True)
def _rk4_step(p, v, h, k, g):
    a1 = _accel(v, k, g)
    v2 = v + 0.5 * h * a1
    a2 = _accel(v2, k, g)
    v3 = v + 0.5 * h * a2
    a3 = _accel(v3, k, g)
    v4 = v + h * a3
    a4 = _accel(v4, k, g)
    p_new = p + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_new = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return p_new, v_new


@numba.njit(cache=True)
def _integrate_to(p0, v0, duration, h_max, k, g):
    """Position and velocity after ``duration`` s (no bounces), steps <= h_max."""
    n = max(1, int(math.ceil(duration / h_max - 1e-9)))
    h = duration / n
    p = p0.copy()
    v = v0.copy()
    for _ in range(n):
        p, v = _rk4_step(p, v, h, k, g)
    return p, v


@numba.njit(cache=True)
def _contact(p, r, bx, hw, hh, floor_z):
    """Which surface the ball penetrates at p: 1 barrier, 2 floor, 0 none."""
    if p[0] - r <= bx and abs(p[1]) <= hw and abs(p[2]) <= hh:
        return 1
    if p[2] - r <= floor_z:
        return 2
    return 0


@numba.njit(cache=True)
def _fly(p0, v0, t0, duration, h, k, g, r, bx, hw, hh, e_b, f_b, floor_z, e_f, f_f):
    """Integrate a flight with bounces; returns node arrays (t, p, v) and the node count.

    A bounce adds two nodes at the contact time (velocity before, then after), so that
    piecewise Hermite interpolation never smooths over the velocity jump.
    """
    n_max = int(math.ceil(duration / h)) + 64
    ts = np.empty(n_max)
    ps = np.empty((n_max, 3))
    vs = np.empty((n_max, 3))
    ts[0] = t0
    ps[0] = p0
    vs[0] = v0
    n = 1
    t = t0
    p = p0.copy()
    v = v0.copy()
    t_end = t0 + duration
    while t < t_end - 1e-12 and n < n_max - 3:
        step = min(h, t_end - t)
        p1, v1 = _rk4_step(p, v, step, k, g)
        surface = _contact(p1, r, bx, hw, hh, floor_z)
        # Only an approaching ball bounces (it may rest against a surface after).
        if surface == 1 and not (p[0] - r > bx and v1[0] < 0):
            surface = 0
        if surface == 2 and not (p[2] - r > floor_z and v1[2] < 0):
            surface = 0
        if surface == 0:
            t += step
            p = p1
            v = v1
            ts[n] = t
            ps[n] = p
            vs[n] = v
            n += 1
            continue
        # Bisection for the contact time inside the step.
        lo = 0.0
        hi = step
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            pm, _vm = _rk4_step(p, v, mid, k, g)
            gap = pm[0] - r - bx if surface == 1 else pm[2] - r - floor_z
            if gap > 0:
                lo = mid
            else:
                hi = mid
        pc, vc = _rk4_step(p, v, hi, k, g)
        t += hi
        ts[n] = t
        ps[n] = pc
        vs[n] = vc
        n += 1
        vb = vc.copy()
        if surface == 1:
            vb[0] = -e_b * vc[0]
            vb[1] = f_b * vc[1]
            vb[2] = f_b * vc[2]
        else:
            vb[0] = f_f * vc[0]
            vb[1] = f_f * vc[1]
            vb[2] = -e_f * vc[2]
        ts[n] = t
        ps[n] = pc
        vs[n] = vb
        n += 1
        p = pc
        v = vb
    return ts, ps, vs, n


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """Ball centre over time as nodes (t, p, v), interpolated by cubic Hermite pieces.

    ``t`` (s) is non-decreasing; a repeated time marks a bounce (velocity before, then
    after). Positions in m, velocities in m/s, in the drone frame.
    """

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray

    def sample(self, tq) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m) and velocities (m/s) at times ``tq`` (s), clamped to the span."""
        tq = np.clip(np.asarray(tq, dtype=np.float64), self.t[0], self.t[-1])
        i = np.searchsorted(self.t, tq, side='right') - 1
        i = np.clip(i, 0, self.t.size - 2)
        t0 = self.t[i]
        dt = self.t[i + 1] - t0
        safe = np.where(dt > 0, dt, 1.0)
        s = np.where(dt > 0, (tq - t0) / safe, 0.0)[..., None]
        dtc = dt[..., None]
        p0, p1, v0, v1 = self.p[i], self.p[i + 1], self.v[i], self.v[i + 1]
        s2, s3 = s * s, s * s * s
        pos = (
            (2 * s3 - 3 * s2 + 1) * p0
            + (s3 - 2 * s2 + s) * dtc * v0
            + (-2 * s3 + 3 * s2) * p1
            + (s3 - s2) * dtc * v1
        )
        safe_c = safe[..., None]
        vel = (
            (6 * s2 - 6 * s) * p0 / safe_c
            + (3 * s2 - 4 * s + 1) * v0
            + (-6 * s2 + 6 * s) * p1 / safe_c
            + (3 * s2 - 2 * s) * v1
        )
        return pos, vel


def integrate(p0, v0, duration: float, ball: Ball, h: float = 1e-3):
    """Free flight without bounces: position (m) and velocity (m/s) after ``duration`` s."""
    p, v = _integrate_to(
        np.asarray(p0, float), np.asarray(v0, float), float(duration), h, ball.drag_k, ball.gravity
    )
    return p, v


def fly(
    p0,
    v0,
    t0: float,
    duration: float,
    ball: Ball,
    barrier: Barrier | None,
    floor_z: float,
    h: float = 1e-3,
) -> Trajectory:
    """Integrate a flight of ``duration`` s from (p0, v0) at time t0, with bounces off
    the barrier (None: no barrier) and the floor.

    RK4 with steps of ``h`` s (<= 1 ms); contact times are found by bisection.
    Raises ConfigError for a step above 1 ms or a non-positive duration.
    """
    if not 0 < h <= 1e-3:
        raise ConfigError(f'integration step {h} s is outside (0, 1 ms]')
    if duration <= 0:
        raise ConfigError(f'flight duration {duration} s is not positive')
    if barrier is None:  # a sheet of negative extent: nothing is ever within it
        barrier = Barrier(half_width=-1.0, half_height=-1.0)
    ts, ps, vs, n = _fly(
        np.asarray(p0, float), np.asarray(v0, float), float(t0), float(duration), float(h),
        ball.drag_k, ball.gravity, ball.radius,
        barrier.x, barrier.half_width, barrier.half_height,
        barrier.restitution, barrier.friction,
        float(floor_z), FLOOR_RESTITUTION, FLOOR_FRICTION,
    )  # fmt: skip
    return Trajectory(ts[:n].copy(), ps[:n].copy(), vs[:n].copy())


def aim(p0, target, flight_time: float, ball: Ball, h: float = 1e-3, tol: float = 1e-7):
    """Launch velocity (m/s) that takes the ball from p0 to ``target`` in ``flight_time`` s.

    Newton's method on the drag trajectory (no bounces), started from the drag-free
    solution; the Jacobian is taken by finite differences.
    Raises ConfigError if it does not converge (an impossible throw).
    """
    p0 = np.asarray(p0, float)
    target = np.asarray(target, float)
    duration = float(flight_time)
    if duration <= 0:
        raise ConfigError(f'flight time {duration} s is not positive')
    k, g = ball.drag_k, ball.gravity
    v = (target - p0) / duration + np.array([0.0, 0.0, 0.5 * g * duration])
    eps = 1e-5
    for _ in range(30):
        p, _ = _integrate_to(p0, v, duration, h, k, g)
        err = p - target
        if np.max(np.abs(err)) < tol:
            return v
        jac = np.empty((3, 3))
        for j in range(3):
            dv = v.copy()
            dv[j] += eps
            pj, _ = _integrate_to(p0, dv, duration, h, k, g)
            jac[:, j] = (pj - p) / eps
        v = v - np.linalg.solve(jac, err)
    raise ConfigError(f'cannot aim a throw from {p0.tolist()} to {target.tolist()} in {duration} s')


def ballistic_flight_time(z0: float, z1: float, rise: float, g: float = G) -> float:
    """Drag-free flight time (s) from height z0 to z1 with the apex ``rise`` m above both."""
    apex = max(z0, z1) + rise
    return math.sqrt(2 * (apex - z0) / g) + math.sqrt(2 * (apex - z1) / g)


def hand_motion(
    p_release, v_release, t_hold: float, t_wind: float, dt: float = 1e-3
) -> Trajectory:
    """The ball in the thrower's hand: still for t_hold s, then accelerated uniformly
    from rest for t_wind s to reach (p_release, v_release) at ``t_hold + t_wind``."""
    p_release = np.asarray(p_release, float)
    v_release = np.asarray(v_release, float)
    acc = v_release / t_wind
    start = p_release - 0.5 * v_release * t_wind
    n = max(2, int(math.ceil(t_wind / dt)) + 1)
    tau = np.linspace(0.0, t_wind, n)
    p = start + 0.5 * acc * tau[:, None] ** 2
    v = acc * tau[:, None]
    t = np.concatenate([[0.0], t_hold + tau])
    p = np.concatenate([start[None], p])
    v = np.concatenate([np.zeros((1, 3)), v])
    return Trajectory(t, p, v)


def join(first: Trajectory, second: Trajectory) -> Trajectory:
    """Concatenate two trajectories where ``first`` ends at ``second``'s first node."""
    return Trajectory(
        np.concatenate([first.t[:-1], second.t]),
        np.concatenate([first.p[:-1], second.p]),
        np.concatenate([first.v[:-1], second.v]),
    )
