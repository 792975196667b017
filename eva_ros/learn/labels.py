"""Labels from motion capture alone: collision point, collision time, per-window targets.

Input is what a Vicon recording holds: sample times (s) and the positions (m) of the
ball and of the drone in the world frame (z up, gravity along -z; the floor at
``LabelConfig.floor_z``), optionally the drone's orientation. Nothing here knows about
the simulator, so real and synthetic recordings are labelled the same. Drone frame
``base_link`` (REP 103): x forward (towards the thrower), y left, z up. docs/labels.md
has the rules with worked examples.

Two rules (``LabelConfig.rule``):

- ``'plane'`` (the default; the output contract's rule, msg_docs/README.md): the free
  flight of the ball (from release to its first contact, found from the poses) is fitted
  with gravity and quadratic drag, ``dv/dt = -g z - k |v| v`` (k and g fitted by least
  squares), and extrapolated; the collision is where it crosses the drone's y-z plane
  (x = 0, from the thrower's side) before it would reach the floor or ``horizon`` s after
  the last free-flight pose (``case='crossing'``), else its closest approach to the drone
  origin on that arc (``case='closest'``). A barrier in front of the drone is flown
  through: the label is where the ball would have met the drone's plane.
- ``'barrier'`` (the ABCD / paper labels; selectable, e.g. to compare with the paper):
  the closest approach of the recorded trajectory to the drone: the minimum over time
  of the 3-D distance between the ball centre and the drone origin, found to
  sub-sample accuracy by fitting a quadratic in time to the drone-frame ball position
  around the minimum (exact for a drag-free parabola). **Barrier cut-off**
  (``LabelConfig.barrier_x``, default 0.30 m as in the ABCD set-up; None disables it):
  the ball cannot pass the plexiglass sheet at x = barrier_x, so the trajectory ends
  when the ball's surface reaches it, i.e. its centre reaches ``x = barrier_x +
  ball_radius`` while inside the sheet's extent. That instant is found on the quadratic
  extrapolation of the samples before it (so a bounce between two samples does not bias
  it) and ends the search for the minimum (``case='barrier'`` when the contact is the
  closest point); a ball passing beside the sheet is not cut.

Both give a window ending at ``t_end`` the target (y, z, TTC): the collision point's y
and z in the drone frame (m) and ``TTC = t_collision - t_end`` (s, negative after it);
the **true distance** of a window is the distance (m) from the ball at ``t_end``
(positions interpolated linearly) to the collision point, the axis of the paper's table
of errors by distance.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eva_ros.errors import ConfigError, WindowError

RULES = ('barrier', 'plane')
"""Collision rules of :class:`LabelConfig` (module doc)."""

G = 9.81
"""Standard gravity (m/s^2): the prior of the fitted free-flight gravity."""


@dataclasses.dataclass(frozen=True)
class LabelConfig:
    """How collisions are defined (m, s)."""

    rule: str = 'plane'
    """``'plane'`` (default): where the free flight crosses x = 0 (the output contract's
    rule, a drone in the field); ``'barrier'``: closest approach, cut at the barrier (the
    ABCD / paper labels, docs/labels.md)."""
    barrier_x: float | None = 0.30
    """x of the barrier plane in the drone frame; None: no cut-off (pure 3-D minimum).
    Rule 'barrier' only: rule 'plane' finds contacts from the poses."""
    ball_radius: float = 0.075
    barrier_half_width: float = 0.75
    """Half extent of the barrier along y; a ball centre beyond it is not stopped."""
    barrier_half_height: float = 0.75
    """Half extent of the barrier along z."""
    central_half: float = 0.30
    """Half side of the central square used by :meth:`Collision.inside`."""
    floor_z: float | None = 0.0
    """Rule 'plane': world z of the floor (m); the extrapolated flight ends where the
    ball's centre comes down to ``floor_z + ball_radius``. None: no floor."""
    horizon: float = 1.0
    """Rule 'plane': how far (s) past the last free-flight pose the flight is
    extrapolated when looking for the crossing."""
    flight_tolerance: float = 0.002
    """Rule 'plane': largest distance (m) of a free-flight pose from the fitted flight;
    raised to 5 times the pose noise estimated from the recording. A pose further off
    (a contact, the hand) ends the free flight."""

    def validate(self) -> None:
        """Raise ConfigError naming the first value out of range."""
        if self.rule not in RULES:
            raise ConfigError(f'label rule {self.rule!r} is not one of {RULES}')
        for name in ('ball_radius', 'barrier_half_width', 'barrier_half_height', 'central_half',
                     'horizon', 'flight_tolerance'):  # fmt: skip
            value = getattr(self, name)
            if not value > 0:
                raise ConfigError(f'{name} {value!r} must be positive')
        if self.barrier_x is not None and not self.barrier_x > 0:
            raise ConfigError(f'barrier_x {self.barrier_x!r} must be positive or None')
        if self.floor_z is not None and not np.isfinite(self.floor_z):
            raise ConfigError(f'floor_z {self.floor_z!r} must be finite or None')


@dataclasses.dataclass(frozen=True)
class FreeFlight:
    """The ball's free flight fitted to the poses (rule 'plane'), world frame.

    Poses ``t_start`` .. ``t_end`` (s, the input's clock; ``samples`` of them) follow
    ``dv/dt = -gravity z - drag_k |v| v`` from ``position`` (m) and ``velocity`` (m/s) at
    ``t_start``; ``rms`` (m) is their distance from the fit, ``tolerance`` (m) the
    largest distance allowed (``LabelConfig.flight_tolerance`` or 5 times the noise).
    """

    t_start: float
    t_end: float
    samples: int
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    drag_k: float
    gravity: float
    rms: float
    tolerance: float

    def sample(self, tq) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m) and velocities (m/s), each (m, 3), of the flight at times ``tq``
        (s; RK4 steps <= 5 ms; exact for drag_k = 0). Times before ``t_start`` integrate
        backwards, where drag makes the speed grow: keep them close."""
        tq = np.atleast_1d(np.asarray(tq, dtype=np.float64))
        order = np.argsort(tq, kind='stable')
        pos, vel = _integrate(
            np.asarray(self.position)[None], np.asarray(self.velocity)[None],
            np.array([self.drag_k]), np.array([self.gravity]), self.t_start, tq[order],
        )  # fmt: skip
        out_p, out_v = np.empty_like(pos[0]), np.empty_like(vel[0])
        out_p[order], out_v[order] = pos[0], vel[0]
        return out_p, out_v


CASES = ('crossing', 'closest', 'barrier')
"""Values of :attr:`Collision.case`."""


@dataclasses.dataclass(frozen=True)
class Collision:
    """The collision: time (s, the input's clock), ball centre in the drone frame and in
    the world (m), its distance to the drone origin (m), whether the barrier cut-off ended
    the trajectory (rule 'barrier'), which case it is (:data:`CASES`: ``'crossing'`` the
    free flight crosses x = 0, ``'closest'`` its closest approach, ``'barrier'`` the
    barrier contact), and the fitted free flight (rule 'plane', else None)."""

    t: float
    point: tuple[float, float, float]
    point_world: tuple[float, float, float]
    distance: float
    at_barrier: bool
    case: str = 'closest'
    central_half: float = 0.30
    flight: FreeFlight | None = None

    @property
    def yz(self) -> tuple[float, float]:
        """Collision point on the drone's plane: (y, z) in m."""
        return self.point[1], self.point[2]

    @property
    def inside(self) -> bool:
        """Whether (y, z) lies inside the central square."""
        return abs(self.point[1]) <= self.central_half and abs(self.point[2]) <= self.central_half


def _quat_matrix(q) -> np.ndarray:
    x, y, z, w = (float(c) for c in q)
    n = x * x + y * y + z * z + w * w
    if not n > 0:
        raise WindowError(f'drone orientation {tuple(q)!r} is not a rotation')
    s = 2 / n
    return np.array(
        [
            [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
            [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
            [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
        ]
    )


def _check(t, ball, drone, quat):
    t = np.asarray(t, dtype=np.float64)
    ball = np.asarray(ball, dtype=np.float64)
    drone = np.asarray(drone, dtype=np.float64)
    if t.ndim != 1 or t.size < 5:
        raise WindowError(f'need at least 5 pose samples in a 1-D time array, got shape {t.shape}')
    if ball.shape != (t.size, 3):
        raise WindowError(f'ball positions have shape {ball.shape}, expected {(t.size, 3)}')
    if drone.shape == (3,):
        drone = np.broadcast_to(drone, ball.shape)
    if drone.shape != (t.size, 3):
        raise WindowError(f'drone positions have shape {drone.shape}, expected {(t.size, 3)}')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(ball)) and np.all(np.isfinite(drone))):
        raise WindowError('pose samples contain NaN or infinite values')
    if np.any(np.diff(t) <= 0):
        bad = int(np.argmax(np.diff(t) <= 0)) + 1
        raise WindowError(f'pose times must increase strictly (t[{bad}] = {t[bad]!r})')
    if quat is None:
        rots = np.broadcast_to(np.eye(3), (t.size, 3, 3))
    else:
        q = np.asarray(quat, dtype=np.float64)
        if q.shape == (4,):
            rots = np.broadcast_to(_quat_matrix(q), (t.size, 3, 3))
        elif q.shape == (t.size, 4):
            rots = np.stack([_quat_matrix(qi) for qi in q])
        else:
            raise WindowError(f'drone orientation has shape {q.shape}, expected (4,) or (n, 4)')
    return t, ball, drone, rots


def _fit(t, r, lo, hi, t_ref):
    """Quadratic-in-time fit (least squares) of r (n, 3) over samples lo..hi inclusive;
    returns coefficients (3, 3): r(t) = c0 + c1 s + c2 s^2 with s = t - t_ref."""
    s = t[lo : hi + 1] - t_ref
    a = np.stack([np.ones_like(s), s, s * s], axis=1)
    coef, *_ = np.linalg.lstsq(a, r[lo : hi + 1], rcond=None)
    return coef


def _eval(coef, s):
    return coef[0] + coef[1] * s + coef[2] * s * s


def _closest_on_fit(coef, s_lo, s_hi):
    """s in [s_lo, s_hi] minimising |r(s)|^2 for the quadratic fit (a quartic)."""
    c0, c1, c2 = coef
    # d/ds |r|^2 / 2 = r . r' : a cubic in s.
    cubic = [
        2 * c2 @ c2,
        3 * c1 @ c2,
        c1 @ c1 + 2 * c0 @ c2,
        c0 @ c1,
    ]
    cands = [s_lo, s_hi]
    for root in np.roots(cubic) if np.any(cubic) else []:
        if abs(root.imag) < 1e-9 and s_lo <= root.real <= s_hi:
            cands.append(float(root.real))
    dist = [float(np.linalg.norm(_eval(coef, s))) for s in cands]
    return cands[int(np.argmin(dist))]


def _barrier_cut(t, r, config: LabelConfig):
    """(index k, time) where the ball reaches the barrier, or None (see module doc)."""
    cut_x = config.barrier_x + config.ball_radius
    x = r[:, 0]
    dt = np.diff(t)
    vx = np.concatenate([[0.0], np.diff(x) / dt])
    dt_next = np.concatenate([dt, dt[-1:]])
    within = (np.abs(r[:, 1]) <= config.barrier_half_width) & (
        np.abs(r[:, 2]) <= config.barrier_half_height
    )
    reach = (vx < 0) & ((x <= cut_x) | (x + vx * dt_next <= cut_x)) & within
    reach[:2] = False  # need two samples before it to fit
    hits = np.flatnonzero(reach)
    if hits.size == 0:
        return None
    k = int(hits[0])
    coef = _fit(t, r, k - 2, k, t[k])
    a, b, c = coef[2][0], coef[1][0], coef[0][0] - cut_x
    s_lo, s_hi = t[k - 2] - t[k], dt_next[k]
    roots = np.roots([a, b, c]) if abs(a) > 1e-12 else np.array([-c / b])
    good = sorted(
        float(z.real) for z in np.atleast_1d(roots) if abs(z.imag) < 1e-9 and s_lo <= z.real
    )
    # Numerically at the edge: the straight line through the last two samples.
    line = float(np.clip((cut_x - x[k]) / vx[k], s_lo, s_hi))
    s = good[0] if good and good[0] <= s_hi else line
    return k, float(t[k] + s), coef


# --- rule 'plane': the free flight and its crossing of the drone's plane -------------

_H_MAX = 0.005
"""Largest RK4 step (s): with k |v| h below 0.005 the step error stays far under a
micrometre, and drag-free flights are integrated exactly."""
_K_MAX = 0.5
"""Largest drag k (1/m) of a free flight (the foam ball: ~0.077; table tennis: ~0.2)."""
_A_TOL = 3.0
"""Acceleration (m/s^2) a free-flight window may show beyond gravity and drag: buoyancy
(~0.3), spin (Magnus, ~1.5 at 7 m/s) and the local quadratic's own error. The hand
(accelerating the ball along its velocity) and a ball at rest (no gravity) show more."""
_G_SD = 0.5
"""Prior spread (m/s^2) of the fitted gravity around G: buoyancy lowers the foam ball's
by ~0.3. It only weighs on short flights, where it keeps g out of the pose noise."""
_MIN_FLIGHT = 5
"""Fewest poses a free flight is fitted to (8 unknowns, 3 equations each)."""


def _accel(v, k, g):
    speed = np.sqrt(np.einsum('...i,...i->...', v, v))
    a = -(k * speed)[..., None] * v
    a[..., 2] -= g
    return a


def _rk4(p, v, h, k, g):
    a1 = _accel(v, k, g)
    v2 = v + 0.5 * h * a1
    a2 = _accel(v2, k, g)
    v3 = v + 0.5 * h * a2
    a3 = _accel(v3, k, g)
    v4 = v + h * a3
    a4 = _accel(v4, k, g)
    return p + h / 6 * (v + 2 * v2 + 2 * v3 + v4), v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)


def _integrate(p0, v0, k, g, t0, tq):
    """Batched flights from p0, v0 (B, 3) at t0 (s), drag k and gravity g (B,): positions
    and velocities (B, m, 3) at the sorted times tq (m,), RK4 steps <= _H_MAX."""
    p0 = np.asarray(p0, dtype=np.float64)
    v0 = np.asarray(v0, dtype=np.float64)
    pos = np.empty((p0.shape[0], tq.size, 3))
    vel = np.empty_like(pos)
    for idx in (np.flatnonzero(tq >= t0), np.flatnonzero(tq < t0)[::-1]):
        p, v, tc = p0, v0, t0
        for i in idx:
            span = tq[i] - tc
            steps = int(np.ceil(abs(span) / _H_MAX - 1e-9))
            for _ in range(steps):
                p, v = _rk4(p, v, span / steps, k, g)
            tc = tq[i]
            pos[:, i], vel[:, i] = p, v
    return pos, vel


def _pose_noise(b) -> float:
    """Pose noise (m) from third differences (1.4826 MAD / sqrt(20)): a smooth path has
    next to none, the few at a contact or a release do not move the median."""
    d3 = np.diff(b, n=3, axis=0)
    return float(1.4826 * np.median(np.abs(d3)) / np.sqrt(20)) if d3.size else 0.0


def _ballistic_run(t, b, sigma: float, tol: float):
    """First run of consecutive windows that look like free flight: (first pose, last
    pose, window length). A window passes when a quadratic in time fits it within tol
    and its acceleration is gravity plus a drag against the velocity (within _A_TOL):
    the hand's push along the velocity, a ball at rest and a bounce inside do not."""
    n = t.size
    dt = float(np.median(np.diff(t)))
    w_min = min(n, max(5, int(np.ceil(0.03 / dt)) + 1))
    w_max = min(n, max(w_min, int(np.ceil(0.10 / dt)) + 1))
    # The shortest window whose acceleration noise stays under 1 m/s^2.
    for w in range(w_min, w_max + 1):
        u = np.arange(w) - (w - 1) / 2
        design = np.stack([np.ones(w), u, u * u], axis=1)
        sd_acc = 2 * sigma * np.sqrt(np.linalg.inv(design.T @ design)[2, 2]) / dt**2
        if sd_acc <= 1.0:
            break
    j = np.arange(n - w + 1)[:, None] + np.arange(w)
    u = (t[j] - t[j].mean(axis=1, keepdims=True)) / dt  # in samples: well conditioned
    design = np.stack([np.ones_like(u), u, u * u], axis=2)
    dt_design = design.transpose(0, 2, 1)
    coef = np.linalg.solve(dt_design @ design, dt_design @ b[j])  # (m, 3 terms, 3 axes)
    misfit = np.linalg.norm(design @ coef - b[j], axis=2).max(axis=1)
    vel = coef[:, 1] / dt
    rest = 2 * coef[:, 2] / dt**2 + np.array([0.0, 0.0, G])  # acceleration less gravity
    speed = np.linalg.norm(vel, axis=1)
    unit = vel / np.maximum(speed, 1e-12)[:, None]
    along = np.einsum('mi,mi->m', rest, unit)
    across = np.linalg.norm(rest - along[:, None] * unit, axis=1)
    a_tol = _A_TOL + 3 * sd_acc
    ok = (
        (misfit <= tol)
        & (speed >= 0.05)
        & (across <= a_tol)
        & (along <= a_tol)
        & (along >= -(_K_MAX * speed**2 + a_tol))
    )
    if not ok.any():
        raise WindowError(
            f'no free flight in the ball poses: no {w}-sample window fits gravity and drag '
            f'within {tol * 1e3:.1f} mm'
        )
    j0 = j1 = int(np.argmax(ok))
    while j1 + 1 < ok.size and ok[j1 + 1]:
        j1 += 1
    return j0, j1 + w - 1, w


def _fit_flight(t, b, lo: int, hi: int, sigma: float) -> np.ndarray:
    """Least squares free flight over poses lo..hi: theta = (p0 (3), v0 (3), k, g) at
    t[lo], by Gauss-Newton from the drag-free fit (exact for a drag-free parabola),
    0 <= k <= _K_MAX, a prior N(G, _G_SD) on g."""
    tt, bb = t[lo : hi + 1], b[lo : hi + 1]
    m = tt.size
    s = tt - tt[0]
    w_g = max(sigma, 1e-4) / _G_SD  # a g off by _G_SD weighs like a pose off by the noise
    line = np.stack([np.ones(m), s], axis=1)
    cxy, *_ = np.linalg.lstsq(line, bb[:, :2], rcond=None)
    lhs = np.vstack([np.stack([np.ones(m), s, -s * s / 2], axis=1), [0.0, 0.0, w_g]])
    cz, *_ = np.linalg.lstsq(lhs, np.append(bb[:, 2], w_g * G), rcond=None)
    theta = np.array([cxy[0, 0], cxy[0, 1], cz[0], cxy[1, 0], cxy[1, 1], cz[1], 0.0, cz[2]])
    steps = np.array([1e-6, 1e-6, 1e-6, 1e-7, 1e-6])  # finite differences of v0, k, g
    jac = np.zeros((3 * m + 1, 8))
    jac[:-1, :3] = np.tile(np.eye(3), (m, 1))  # a shift of p0 shifts every pose
    jac[-1, 7] = w_g
    free = np.ones(8, bool)
    for _phase in range(2):
        for _ in range(30):
            batch = np.repeat(theta[None], 6, axis=0)
            batch[np.arange(1, 6), np.arange(3, 8)] += steps
            pos, _ = _integrate(batch[:, :3], batch[:, 3:6], batch[:, 6], batch[:, 7], tt[0], tt)
            res = np.append((pos[0] - bb).ravel(), w_g * (theta[7] - G))
            jac[:-1, 3:] = ((pos[1:] - pos[0]) / steps[:, None, None]).reshape(5, -1).T
            delta, *_ = np.linalg.lstsq(jac[:, free], -res, rcond=None)
            before = theta.copy()
            theta[free] += delta
            theta[6] = min(max(theta[6], 0.0), _K_MAX)
            if np.all(np.abs(theta - before) <= 1e-12 + 1e-10 * np.abs(theta)):
                break
        # k on a bound: the constrained optimum has it fixed there; refit the rest.
        if free[6] and theta[6] in (0.0, _K_MAX):
            free[6] = False
            continue
        break
    return theta


def _free_flight(t, b, config: LabelConfig) -> FreeFlight:
    """The ball's first free flight in the world poses b (n, 3): seeded by the first run of
    free-flight windows, then grown and trimmed pose by pose against the fitted flight
    until every pose in it lies within the tolerance and its neighbours do not."""
    sigma = _pose_noise(b)
    tol = max(config.flight_tolerance, 5 * sigma)
    lo, hi, w = _ballistic_run(t, b, sigma, tol)
    n = t.size
    for _ in range(40):
        theta = _fit_flight(t, b, lo, hi, sigma)
        first, last = max(0, lo - w), min(n - 1, hi + w)
        pos, _ = _integrate(theta[None, :3], theta[None, 3:6], theta[6:7], theta[7:8], t[lo],
                            t[first : last + 1])  # fmt: skip
        ok = np.linalg.norm(pos[0] - b[first : last + 1], axis=1) <= tol
        new_lo, new_hi = lo, hi
        while new_hi - new_lo >= _MIN_FLIGHT and not ok[new_hi - first]:
            new_hi -= 1
        while new_hi - new_lo >= _MIN_FLIGHT and not ok[new_lo - first]:
            new_lo += 1
        # Grow only from a fit that needed no trimming: one pulled by poses past a
        # contact would let more of them in.
        if (new_lo, new_hi) == (lo, hi):
            while new_hi < last and ok[new_hi + 1 - first]:
                new_hi += 1
            while new_lo > first and ok[new_lo - 1 - first]:
                new_lo -= 1
        if (new_lo, new_hi) == (lo, hi):
            break
        lo, hi = new_lo, new_hi
    else:
        theta = _fit_flight(t, b, lo, hi, sigma)
    pos, _ = _integrate(theta[None, :3], theta[None, 3:6], theta[6:7], theta[7:8], t[lo],
                        t[lo : hi + 1])  # fmt: skip
    res = np.linalg.norm(pos[0] - b[lo : hi + 1], axis=1)
    return FreeFlight(
        t_start=float(t[lo]),
        t_end=float(t[hi]),
        samples=hi - lo + 1,
        position=tuple(float(c) for c in theta[:3]),
        velocity=tuple(float(c) for c in theta[3:6]),
        drag_k=float(theta[6]),
        gravity=float(theta[7]),
        rms=float(np.sqrt(np.mean(res * res))),
        tolerance=float(tol),
    )


def fit_free_flight(t, ball_xyz, config: LabelConfig | None = None) -> FreeFlight:
    """The ball's free flight (rule 'plane', module doc): the poses from release (or the
    first pose) to the first contact, fitted with gravity and quadratic drag.

    Args:
        t: (n,) sample times (s), strictly increasing.
        ball_xyz: (n, 3) ball centre in the world frame (m), z up.
        config: ``flight_tolerance`` (m) is used.

    Raises:
        WindowError: bad poses (as :func:`find_collision`) or no free flight in them.
        ConfigError: an invalid config.
    """
    config = config or LabelConfig()
    config.validate()
    t, ball, _, _ = _check(t, ball_xyz, np.zeros(3), None)
    return _free_flight(t, ball, config)


def _hermite(tn, p, v, tq):
    """Cubic Hermite interpolation of nodes (tn, p, v) at tq (m,): exact for a parabola."""
    i = np.clip(np.searchsorted(tn, tq, side='right') - 1, 0, tn.size - 2)
    h = (tn[i + 1] - tn[i])[:, None]
    s = (tq - tn[i])[:, None] / h
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * p[i] + (s3 - 2 * s2 + s) * h * v[i]
            + (-2 * s3 + 3 * s2) * p[i + 1] + (s3 - s2) * h * v[i + 1])  # fmt: skip


def _drone_at(t, drone, rots, tq):
    """Drone origin (m, 3) and axes (m, 3, 3) at times tq: positions interpolated
    linearly, axes too and made orthonormal again; held beyond the samples."""
    d = np.stack([np.interp(tq, t, drone[:, a]) for a in range(3)], axis=1)
    j = np.clip(np.searchsorted(t, tq, side='right') - 1, 0, t.size - 2)
    w = np.clip((tq - t[j]) / (t[j + 1] - t[j]), 0.0, 1.0)[:, None, None]
    r0, r1 = rots[j], rots[j + 1]
    rot = (1 - w) * r0 + w * r1
    turning = np.any(r0 != r1, axis=(1, 2))
    if turning.any():
        u, _, vt = np.linalg.svd(rot[turning])
        rot[turning] = u @ vt
    return d, rot


def _plane_collision(t, ball, drone, rots, config: LabelConfig) -> Collision:
    flight = _free_flight(t, ball, config)
    # Nodes: the free-flight poses' times, then steps past them up to the horizon.
    h = min(float(np.median(np.diff(t))), _H_MAX)
    ahead = flight.t_end + h * np.arange(1, int(np.ceil(config.horizon / h - 1e-9)) + 1)
    ahead[-1] = flight.t_end + config.horizon
    tn = np.concatenate([t[(t >= flight.t_start) & (t <= flight.t_end)], ahead])
    pn, vn = flight.sample(tn)

    def drone_frame(tq):
        world = _hermite(tn, pn, vn, tq)
        d, rot = _drone_at(t, drone, rots, tq)
        return np.einsum('mji,mj->mi', rot, world - d), world

    def bisect(f, a, b):  # f(a) > 0 >= f(b)
        for _ in range(60):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if f(mid) > 0 else (a, mid)
        return 0.5 * (a + b)

    t_stop = tn[-1]
    if config.floor_z is not None:
        low = config.floor_z + config.ball_radius  # the centre when the ball touches it
        down = np.flatnonzero((tn > flight.t_end) & (pn[:, 2] <= low))
        if down.size:
            i = int(down[0])
            t_stop = tn[i - 1]
            if pn[i - 1, 2] > low:
                t_stop = bisect(lambda s: _hermite(tn, pn, vn, np.array([s]))[0, 2] - low,
                                tn[i - 1], tn[i])  # fmt: skip
    ts = np.append(tn[tn < t_stop], t_stop)
    r, _ = drone_frame(ts)
    cross = np.flatnonzero((r[:-1, 0] > 0) & (r[1:, 0] <= 0))
    if cross.size:
        i = int(cross[0])
        tc = bisect(lambda s: drone_frame(np.array([s]))[0][0, 0], ts[i], ts[i + 1])
        case = 'crossing'
    else:
        i = int(np.argmin(np.linalg.norm(r, axis=1)))
        a, b = ts[max(i - 1, 0)], ts[min(i + 1, ts.size - 1)]
        golden = (np.sqrt(5) - 1) / 2

        def dist(s):
            return float(np.linalg.norm(drone_frame(np.array([s]))[0][0]))

        for _ in range(80):  # golden-section search: |r| has one minimum between nodes
            c, d = b - golden * (b - a), a + golden * (b - a)
            a, b = (a, d) if dist(c) <= dist(d) else (c, b)
        tc = 0.5 * (a + b)
        if dist(ts[i]) < dist(tc):
            tc = ts[i]
        case = 'closest'
    point, world = drone_frame(np.array([tc]))
    return Collision(
        t=float(tc),
        point=tuple(float(c) for c in point[0]),
        point_world=tuple(float(c) for c in world[0]),
        distance=float(np.linalg.norm(point[0])),
        at_barrier=False,
        case=case,
        central_half=config.central_half,
        flight=flight,
    )


def find_collision(t, ball_xyz, drone_xyz, drone_quat=None, config: LabelConfig | None = None):
    """The collision of a recording, by ``config.rule`` (module doc).

    Args:
        t: (n,) sample times (s), strictly increasing.
        ball_xyz: (n, 3) ball centre in the world frame (m; z up for rule 'plane').
        drone_xyz: (n, 3) or (3,) drone origin in the world frame (m).
        drone_quat: None (drone axes = world axes), (4,) or (n, 4) quaternions (x, y, z, w)
            of the drone frame in the world.
        config: the definition (rule, barrier cut-off, floor etc.).

    Returns:
        :class:`Collision`.

    Raises:
        WindowError: fewer than 5 samples, shapes that do not match, non-finite values,
            times that do not increase, a zero quaternion; rule 'plane': no free flight
            in the ball poses.
        ConfigError: an invalid config.
    """
    config = config or LabelConfig()
    config.validate()
    t, ball, drone, rots = _check(t, ball_xyz, drone_xyz, drone_quat)
    if config.rule == 'plane':
        return _plane_collision(t, ball, drone, rots, config)
    return _barrier_collision(t, ball, drone, rots, config)


def _barrier_collision(t, ball, drone, rots, config: LabelConfig) -> Collision:
    r = np.einsum('nji,nj->ni', rots, ball - drone)  # R^T (b - d): drone frame
    n = t.size
    end = n - 1
    cut = _barrier_cut(t, r, config) if config.barrier_x is not None else None
    best_s = None
    if cut is not None:
        k, t_cut, cut_coef = cut
        end = k
    dist = np.linalg.norm(r[: end + 1], axis=1)
    i = int(np.argmin(dist))
    lo, hi = max(0, i - 2), min(end, i + 2)
    if hi - lo < 2:
        lo, hi = max(0, hi - 2), min(end, lo + 2)
    coef = _fit(t, r, lo, hi, t[i])
    s_lo = t[max(0, i - 1)] - t[i]
    s_hi = t[min(end, i + 1)] - t[i]
    if cut is not None:
        s_hi = min(s_hi, t_cut - t[i])
    best_s = _closest_on_fit(coef, s_lo, s_hi)
    t_best = t[i] + best_s
    point = _eval(coef, best_s)
    at_barrier = False
    if cut is not None:
        cut_point = _eval(cut_coef, t_cut - t[k])
        if np.linalg.norm(cut_point) <= np.linalg.norm(point) + 1e-12:
            t_best, point, at_barrier = t_cut, cut_point, True
    # World point: back through the drone pose at that time (interpolated).
    j = int(np.clip(np.searchsorted(t, t_best) - 1, 0, n - 2))
    w = (t_best - t[j]) / (t[j + 1] - t[j])
    d_t = (1 - w) * drone[j] + w * drone[j + 1]
    rot = rots[j] if w < 0.5 else rots[j + 1]
    world = rot @ point + d_t
    return Collision(
        t=float(t_best),
        point=tuple(float(c) for c in point),
        point_world=tuple(float(c) for c in world),
        distance=float(np.linalg.norm(point)),
        at_barrier=at_barrier,
        case='barrier' if at_barrier else 'closest',
        central_half=config.central_half,
    )


def window_targets(collision: Collision, t_end) -> np.ndarray:
    """Targets (n, 3) float64 of windows ending at ``t_end`` (s): collision y (m),
    collision z (m), time to collision (s, ``collision.t - t_end``)."""
    t_end = np.atleast_1d(np.asarray(t_end, dtype=np.float64))
    out = np.empty((t_end.size, 3))
    out[:, 0] = collision.point[1]
    out[:, 1] = collision.point[2]
    out[:, 2] = collision.t - t_end
    return out


def ball_distance(collision: Collision, t, ball_xyz, t_query) -> np.ndarray:
    """True distance (m) from the ball at times ``t_query`` (s) to the collision point,
    both in the world frame; ball positions interpolated linearly between samples
    (clamped at the ends)."""
    t = np.asarray(t, dtype=np.float64)
    ball = np.asarray(ball_xyz, dtype=np.float64)
    tq = np.atleast_1d(np.asarray(t_query, dtype=np.float64))
    pos = np.stack([np.interp(tq, t, ball[:, a]) for a in range(3)], axis=1)
    return np.linalg.norm(pos - np.asarray(collision.point_world), axis=1)


@dataclasses.dataclass(frozen=True)
class WindowLabels:
    """Labels of a recording's windows: targets (n, 3: y m, z m, TTC s), true distance
    (n,) m, and the collision they derive from."""

    targets: np.ndarray
    distance: np.ndarray
    collision: Collision


def label_windows(
    t, ball_xyz, drone_xyz, t_end, drone_quat=None, config: LabelConfig | None = None
) -> WindowLabels:
    """Collision of the recording, then the targets and true distance of each window
    ending at ``t_end`` (s, same clock as ``t``). Raises as :func:`find_collision`."""
    collision = find_collision(t, ball_xyz, drone_xyz, drone_quat, config)
    return WindowLabels(
        targets=window_targets(collision, t_end),
        distance=ball_distance(collision, t, ball_xyz, t_end),
        collision=collision,
    )
