"""Labels from motion capture alone: collision point, collision time, per-window targets.

Input is what a Vicon recording holds: sample times (s) and the positions (m) of the
ball and of the drone in the world frame, optionally the drone's orientation. Nothing
here knows about the simulator, so real and synthetic recordings are labelled the same.

Definitions (paper.md; drone frame ``base_link``: x towards the thrower, y left, z up):

- the **collision** is the closest approach of the ball's trajectory to the drone: the
  minimum over time of the 3-D distance between the ball centre and the drone origin,
  found to sub-sample accuracy by fitting a quadratic in time to the drone-frame
  ball position around the minimum (exact for a drag-free parabola);
- **barrier cut-off** (``LabelConfig.barrier_x``, default 0.30 m as in the ABCD set-up;
  None disables it): the ball cannot pass the plexiglass sheet at x = barrier_x, so the
  trajectory ends when the ball's surface reaches it, i.e. its centre reaches
  ``x = barrier_x + ball_radius`` while inside the sheet's extent. That instant is found
  on the quadratic extrapolation of the samples before it (so a bounce between two
  samples does not bias it) and ends the search for the minimum; a ball passing beside
  the sheet is not cut;
- a window ending at ``t_end`` has the target (y, z, TTC): the collision point's y and z
  in the drone frame (m) and ``TTC = t_collision - t_end`` (s, negative after it);
- the **true distance** of a window is the distance (m) from the ball at ``t_end``
  (positions interpolated linearly) to the collision point, the axis of the paper's
  table of errors by distance.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eva_ros.errors import ConfigError, WindowError


@dataclasses.dataclass(frozen=True)
class LabelConfig:
    """How collisions are defined (m)."""

    barrier_x: float | None = 0.30
    """x of the barrier plane in the drone frame; None: no cut-off (pure 3-D minimum)."""
    ball_radius: float = 0.075
    barrier_half_width: float = 0.75
    """Half extent of the barrier along y; a ball centre beyond it is not stopped."""
    barrier_half_height: float = 0.75
    """Half extent of the barrier along z."""
    central_half: float = 0.30
    """Half side of the central square used by :meth:`Collision.inside`."""

    def validate(self) -> None:
        """Raise ConfigError naming the first value out of range."""
        for name in ('ball_radius', 'barrier_half_width', 'barrier_half_height', 'central_half'):
            value = getattr(self, name)
            if not value > 0:
                raise ConfigError(f'{name} {value!r} must be positive')
        if self.barrier_x is not None and not self.barrier_x > 0:
            raise ConfigError(f'barrier_x {self.barrier_x!r} must be positive or None')


@dataclasses.dataclass(frozen=True)
class Collision:
    """The closest approach: time (s, the input's clock), ball centre in the drone
    frame and in the world (m), its distance to the drone origin (m), and whether the
    barrier cut-off ended the trajectory."""

    t: float
    point: tuple[float, float, float]
    point_world: tuple[float, float, float]
    distance: float
    at_barrier: bool
    central_half: float = 0.30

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


def find_collision(t, ball_xyz, drone_xyz, drone_quat=None, config: LabelConfig | None = None):
    """The collision (closest approach) of a recording.

    Args:
        t: (n,) sample times (s), strictly increasing.
        ball_xyz: (n, 3) ball centre in the world frame (m).
        drone_xyz: (n, 3) or (3,) drone origin in the world frame (m).
        drone_quat: None (drone axes = world axes), (4,) or (n, 4) quaternions (x, y, z, w)
            of the drone frame in the world.
        config: the definition (barrier cut-off etc.).

    Returns:
        :class:`Collision`.

    Raises:
        WindowError: fewer than 5 samples, shapes that do not match, non-finite values,
            times that do not increase, a zero quaternion.
        ConfigError: an invalid config.
    """
    config = config or LabelConfig()
    config.validate()
    t, ball, drone, rots = _check(t, ball_xyz, drone_xyz, drone_quat)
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
