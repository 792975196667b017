"""A ball detection refined on the window's own events, at full sensor resolution.

The detectors see the window as an 80 x 80 histogram (4 sensor px a bin on the 320 x
320 sensor): their ball centre is 4-5 px off and their radius 15-19 % (median, test1
and val), and the tracker's depth comes from that radius. The events themselves are
sharper. A ball that moves during a window leaves a cloud of events along its path:
ON events where its (brighter) front edge arrives, OFF events where its back edge
leaves. So, in a box around the detection:

- **centre**: the mean of the ON events' centroid and the OFF events' centroid (each
  edge's cloud is shifted half a sweep from the centre, the two the opposite way; the
  median of each first, to place the box, the mean at the end); at the window's middle
  when the ball moves steadily;
- **radius**: the standard deviation of the cloud across its long axis (the smaller
  eigenvalue of its 2 x 2 covariance) times a ratio that depends on the cloud's
  roundness (SD across / SD along): across a sweep the cloud is the ball's width, near
  uniform (radius / SD ~ sqrt(3), less with the optics' blur), while a ball coming
  straight at the camera only grows, its events on a ring, the cloud round (radius / SD
  = sqrt(2)). The ratio is ``radius_per_sd + radius_per_sd_slope * (1 - roundness)``,
  fitted on the train split's windows clear of the border (1338: the ratio's median
  falls from 1.71 at roundness 0.55 to 1.45-1.48 above 0.9; a constant 1.64 read the
  round clouds 11 % too large on median, the depth as much too short).

- **image velocity** (``motion``): the ball's events lie on its edge at every instant,
  a circle whose centre moves and whose radius grows through the window. Fitted to the
  events near the refined ball (robust Gauss-Newton, :func:`_circle`), its centre's
  velocity is the ball's image velocity at the window's middle, ``(du, dv)`` px/s:
  measured on val against the Vicon poses to ~5 px/s (median 2-D error; the image
  speeds ~400 px/s), where the centres of two windows 20 ms apart differ by their
  noise, ~1.5 px, ~100 px/s. Its standard deviation ``motion_sigma_pxps`` plus
  ``motion_sigma_rel`` of the speed (chosen on val and the calibration set by the
  tracker's errors, docs/tracker.md). The radius' own rate is fitted too, not used.

- **centre and radius on the circle** (``circle``, on by default): the same fit's centre
  and radius at the window's middle are sharper than the cloud's moments, and need only
  an arc. On the train split's windows in flight (the fit started at the true ball
  image): clear of the border, centre 0.55 px median error (the cloud's 1.03), radius
  1.6 % with the scale ``circle_radius_scale`` 0.954 (the cloud's 2.4 %); within 1.5
  radii of the border, where the cloud's centroid is pulled inwards (8 px median, so
  those windows were dropped), 2.4 px and 4.1 %. So the circle measures the ball where
  it converges near the cloud (centre within 2 radii, radius 0.5-2x), down to
  ``circle_drop_radii`` 0.75 radii from the border, its radius' SD
  ``circle_sigma_r_rel`` 3.5 %; the cloud's rule where it does not. Events that are no
  ball's edge (their spread about the circle above ``motion_max_spread_rel`` of its
  radius: noise, a hand) give no circle at all, neither centre nor velocity.

The box starts at ``roi_radii`` detector radii (plus a margin) around the detector's
centre, then shrinks to ``box_sd`` standard deviations of the cloud around each new
centre (``iterations`` times): noise events and hot pixels far from the ball drop out.

**Uncertainty.** Measured on the val split's windows (the detector's box; the ball's
true image from the Vicon poses): centre 1.1 px median, radius 3.6 % median (7 % SD)
where the ball is clear of the image border, both several times worse within 1.5-3.5
radii of it (the cloud is cut by the border). Hence ``sigma_uv_px`` 1.5 px and
``sigma_r_rel`` 5 % of the radius, times ``border_sigma_factor`` within
``border_soft_radii`` of the border, and no detection at all within
``border_drop_radii`` of it (the cut cloud's centroid is pulled inwards; a circle
measures it down to ``circle_drop_radii``). Those values were chosen on val (and the
calibration set) by the tracker's errors (docs/tracker.md), the radius' ratio and the
circle's scale on the train split.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numba
import numpy as np

from eva_ros.errors import ConfigError
from eva_ros.track.tracker import BallDetection


@dataclass(frozen=True)
class RefineConfig:
    """Parameters of :func:`refine` (sensor px unless said); :meth:`validate` checks them."""

    roi_radii: float = 3.0
    """First box: half-size ``roi_radii`` times the detector's radius (at least
    ``min_radius_px``) plus ``roi_margin_px``: room for a radius 2x too small and the sweep."""
    roi_margin_px: float = 15.0
    min_radius_px: float = 5.0
    box_sd: float = 2.5
    """Later boxes: half-size ``box_sd`` times the cloud's RMS spread (sqrt(var u + var v))."""
    min_box_px: float = 6.0
    iterations: int = 4
    min_events: int = 8
    """Fewer events in the box: no detection (a polarity with under 4: one centroid)."""
    max_events: int = 3000
    """More in the first box (a near ball: up to ~50,000 a window): every k-th of them,
    in stream order (so spread evenly over the window), 3000 in all: the medians and
    moments of 3000 events are as good for a centre and a width, at a tenth of the cost."""
    radius_per_sd: float = 1.404
    """Apparent radius per standard deviation of the cloud across its long axis, for a
    round cloud (SD across = SD along: a ball coming straight at the camera; a sharp
    ring gives sqrt(2))."""
    radius_per_sd_slope: float = 0.733
    """Added to ``radius_per_sd`` per unit of (1 - roundness), roundness = SD across /
    SD along the cloud's long axis: 1.64 at the sweeps' typical 0.68. Both fitted
    (least absolute deviations of radius / SD on roundness) on the train split's 1338
    windows clear of the border, the true ball image as the start
    (tools/fit_refine_radius.py); 0 and 1.64: the constant ratio of before (on val's
    refined detections the radius' median error 4.4 -> 2.9 %, p90 10 -> 8 %)."""
    sigma_uv_px: float = 1.5
    sigma_r_rel: float = 0.05
    min_sigma_r_px: float = 0.2
    motion: bool = True
    """Also measure the centre's image velocity in the window (:func:`refine`'s motion
    fit); False: centre and radius only."""
    motion_box_radii: float = 3.0
    """The motion fit's box: half-size ``motion_box_radii`` radii (plus
    ``roi_margin_px`` / 2) around the refined centre."""
    motion_max_events: int = 2000
    motion_iterations: int = 8
    motion_min_events: int = 30
    motion_max_spread_rel: float = 0.15
    """No circle (neither its velocity nor its centre and radius) when the events' spread
    about it exceeds this share of its radius: not a ball's edge. On val and the
    calibration set a ball's events spread 5 % of its radius (median; 8 % at the 95th
    percentile); the 19 fits beyond 15 % were 4 radii off."""
    motion_sigma_pxps: float = 3.0
    motion_sigma_rel: float = 0.005
    """Standard deviation of the image velocity, each axis: ``motion_sigma_pxps`` px/s
    plus ``motion_sigma_rel`` of the speed (times ``border_sigma_factor`` near the
    border, as the centre's)."""
    circle: bool = True
    """Measure the centre and radius on the motion fit's circle (its centre and radius at
    the window's middle, the radius times ``circle_radius_scale``) where it converges near
    the cloud's (within 2 of its radii, its radius 0.5-2x the cloud's), rather than on
    the cloud's moments; and keep a ball cut by the border down to ``circle_drop_radii``.
    Needs ``motion``. False: the cloud's centre and radius, as before."""
    circle_radius_scale: float = 0.954
    """True radius / the circle's: the median on the train split's 1338 windows in flight
    clear of the border, started at the true ball image (the events fire a little outside
    the ball's edge; 1.6 % median error with it, the cloud's rule 2.4 %). Within 3.5 radii
    of the border the ratio is lower (0.92), a bias left to those windows' wider SD: with
    0.92 there the held-out throws scored worse (docs/tracker.md)."""
    circle_drop_radii: float = 0.75
    """No circle-measured detection with its centre nearer the border than this (radii)."""
    circle_sigma_r_rel: float = 0.035
    """Standard deviation of a circle-measured radius, relative (``sigma_r_rel`` for the
    cloud's), times ``border_sigma_factor`` within ``border_soft_radii``."""
    border_drop_radii: float = 1.5
    border_soft_radii: float = 3.5
    border_sigma_factor: float = 3.0

    def validate(self) -> None:
        """Raise ConfigError naming the first value out of range."""
        for name in ('roi_radii', 'min_radius_px', 'box_sd', 'min_box_px', 'radius_per_sd',
                     'sigma_uv_px', 'sigma_r_rel', 'min_sigma_r_px', 'border_sigma_factor'):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f'{name} {value!r} must be a positive number')
        slope = self.radius_per_sd_slope
        if not (isinstance(slope, int | float) and math.isfinite(slope)
                and self.radius_per_sd + slope > 0):
            raise ConfigError(f'radius_per_sd_slope {slope!r} must be a number with '
                              f'radius_per_sd + radius_per_sd_slope > 0 (radius_per_sd '
                              f'{self.radius_per_sd!r})')
        for name in ('roi_margin_px', 'border_drop_radii', 'border_soft_radii',
                     'circle_drop_radii'):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f'{name} {value!r} must be a non-negative number')
        for name in ('motion_box_radii', 'motion_sigma_pxps', 'motion_max_spread_rel',
                     'circle_radius_scale',
                     'circle_sigma_r_rel'):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f'{name} {value!r} must be a positive number')
        rel = self.motion_sigma_rel
        if not (isinstance(rel, int | float) and math.isfinite(rel) and rel >= 0):
            raise ConfigError(f'motion_sigma_rel {rel!r} must be a non-negative number')
        for name in ('motion', 'circle'):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f'{name} {getattr(self, name)!r} must be True or False')
        for name in ('iterations', 'min_events', 'max_events', 'motion_max_events',
                     'motion_iterations', 'motion_min_events'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f'{name} {value!r} must be an integer >= 1')


Spread = TypeVar('Spread', float, np.ndarray)
"""A spread (px): a float, or an array of them (the fitting tool's windows)."""

_SENSOR_MAX = 2048
"""Pixel coordinates are below this (EVT3 addresses are 11 bits): the medians count them."""


@numba.njit(cache=True, nogil=True)
def _median_of_counts(counts: np.ndarray, n: int) -> float:
    """Median of ``n`` integers given as ``counts`` per value (the mean of the two middle
    ones when n is even, as np.median)."""
    lo_rank, hi_rank = (n - 1) // 2, n // 2
    seen, lo = 0, -1
    for value in range(counts.size):
        seen += counts[value]
        if lo < 0 and seen > lo_rank:
            lo = value
        if seen > hi_rank:
            return 0.5 * (lo + value)
    return float(lo)


@numba.njit(cache=True, nogil=True)
def _in_box(ex: np.ndarray, ey: np.ndarray, cx: float, cy: float, half: float,
            max_events: int) -> np.ndarray:
    """Indices of the events within ``half`` px of (cx, cy) on both axes (and on an
    EVT3 sensor: x, y < _SENSOR_MAX), in stream order, every k-th of them so that at
    most ``max_events`` are kept (spread evenly over the window)."""
    n_all = ex.size
    sel = np.empty(n_all, np.int64)
    m = 0
    for i in range(n_all):
        if ex[i] < _SENSOR_MAX and ey[i] < _SENSOR_MAX and abs(ex[i] - cx) < half \
                and abs(ey[i] - cy) < half:
            sel[m] = i
            m += 1
    step = max(1, -(-m // max_events))
    return sel[:m:step].copy()


@numba.njit(cache=True, nogil=True)
def _cloud(ex: np.ndarray, ey: np.ndarray, ep: np.ndarray, cx: float, cy: float, half: float,
           iterations: int, box_sd: float, min_box: float, min_events: int,
           max_events: int) -> tuple[float, float, float, float, int]:
    """The loop of :func:`refine` over one window's events: (centre u, centre v, variance
    across the cloud's long axis, variance along it, events in the last box); n <
    min_events: none found."""
    sel = _in_box(ex, ey, cx, cy, half, max_events)
    m = sel.size
    counts = np.zeros((4, _SENSOR_MAX), np.int64)  # x ON, y ON, x OFF, y OFF
    for _ in range(iterations):
        if m < min_events:
            return cx, cy, 0.0, 0.0, m
        counts[:] = 0
        n_on = 0
        sx = sy = sxx = syy = 0.0
        for j in range(m):
            i = sel[j]
            xi, yi = np.int64(ex[i]), np.int64(ey[i])
            x, y = float(xi), float(yi)
            k = 0 if ep[i] > 0 else 2
            n_on += 1 if ep[i] > 0 else 0
            counts[k, xi] += 1
            counts[k + 1, yi] += 1
            sx += x
            sy += y
            sxx += x * x
            syy += y * y
        if n_on >= 4 and m - n_on >= 4:
            cx = 0.5 * (_median_of_counts(counts[0], n_on)
                        + _median_of_counts(counts[2], m - n_on))
            cy = 0.5 * (_median_of_counts(counts[1], n_on)
                        + _median_of_counts(counts[3], m - n_on))
        else:
            cx = _median_of_counts(counts[0] + counts[2], m)
            cy = _median_of_counts(counts[1] + counts[3], m)
        spread = (sxx - sx * sx / m + syy - sy * sy / m) / m
        half = max(box_sd * np.sqrt(max(spread, 0.0)), min_box)
        k = 0
        for j in range(m):
            i = sel[j]
            if abs(ex[i] - cx) < half and abs(ey[i] - cy) < half:
                sel[k] = i
                k += 1
        m = k
    if m < max(min_events, 2):
        return cx, cy, 0.0, 0.0, m
    on_n = 0
    on_x = on_y = off_x = off_y = 0.0
    sx = sy = sxx = syy = sxy = 0.0
    for j in range(m):
        i = sel[j]
        x, y = float(ex[i]), float(ey[i])
        if ep[i] > 0:
            on_n += 1
            on_x += x
            on_y += y
        else:
            off_x += x
            off_y += y
        sx += x
        sy += y
        sxx += x * x
        syy += y * y
        sxy += x * y
    if on_n >= 4 and m - on_n >= 4:
        cx = 0.5 * (on_x / on_n + off_x / (m - on_n))
        cy = 0.5 * (on_y / on_n + off_y / (m - on_n))
    else:
        cx, cy = sx / m, sy / m
    # the sample covariance (ddof 1, as np.cov) and its two eigenvalues
    a = (sxx - sx * sx / m) / (m - 1)
    d = (syy - sy * sy / m) / (m - 1)
    b = (sxy - sx * sy / m) / (m - 1)
    root = np.sqrt(0.25 * (a - d) ** 2 + b * b)
    return cx, cy, 0.5 * (a + d) - root, 0.5 * (a + d) + root, m


@numba.njit(cache=True, nogil=True)
def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with a x = b (a small square system; Gaussian elimination, partial pivoting;
    numba's np.linalg needs scipy)."""
    n = b.size
    m = a.copy()
    v = b.copy()
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(m[i, k]) > abs(m[p, k]):
                p = i
        if p != k:
            for j in range(n):
                m[k, j], m[p, j] = m[p, j], m[k, j]
            v[k], v[p] = v[p], v[k]
        for i in range(k + 1, n):
            f = m[i, k] / m[k, k]
            for j in range(k, n):
                m[i, j] -= f * m[k, j]
            v[i] -= f * v[k]
    x = np.zeros(n)
    for i in range(n - 1, -1, -1):
        acc = v[i]
        for j in range(i + 1, n):
            acc -= m[i, j] * x[j]
        x[i] = acc / m[i, i]
    return x


@numba.njit(cache=True, nogil=True)
def _circle_residuals(px: np.ndarray, py: np.ndarray, tt: np.ndarray, th: np.ndarray,
                      dx: np.ndarray, dy: np.ndarray, dist: np.ndarray,
                      res: np.ndarray) -> None:
    """Each event's offset (dx, dy) from the moving centre of the circle ``th`` (u, v, du,
    dv, r, dr at times ``tt``), its distance from that centre and its signed distance
    from the circle (``res``), written into the arrays given."""
    for j in range(px.size):
        dx[j] = px[j] - th[0] - th[2] * tt[j]
        dy[j] = py[j] - th[1] - th[3] * tt[j]
        dist[j] = math.sqrt(dx[j] * dx[j] + dy[j] * dy[j])
        res[j] = dist[j] - th[4] - th[5] * tt[j]


@numba.njit(cache=True, nogil=True)
def _circle(ex: np.ndarray, ey: np.ndarray, et: np.ndarray, cx: float, cy: float,
            r: float, half: float, max_events: int, iterations: int,
            min_events: int) -> tuple[float, float, float, float, float, float, int]:
    """The space-time circle of one window's events: a ball's events lie on its edge, at
    every instant t of the window a circle of centre (cx + du t, cy + dv t) and radius
    r + dr t (t in ms from the middle of the events' span). Fitted to the events in the
    box (``half`` px around (cx, cy), every k-th to ``max_events``) by Gauss-Newton on
    the distances to the circle, robust (Huber weights at 1.5 scales, none beyond 4;
    the scale 1.4826 MAD + 0.3 px), from (cx, cy, r, still), ``iterations`` at most (it
    stops once a step moves the velocity by under 0.01 px/s and the centre by 1e-3 px).
    (centre u, v px, du, dv px/ms, radius px, all at the middle of the events' span), the
    events' spread about the fitted circle (px, 1.4826 MAD of their distances from it)
    and the events used; NaN with fewer than ``min_events``."""
    sel = _in_box(ex, ey, cx, cy, half, max_events)
    m = sel.size
    if m < min_events:
        return np.nan, np.nan, np.nan, np.nan, np.nan, np.nan, m
    px = np.empty(m)
    py = np.empty(m)
    tt = np.empty(m)
    t_lo, t_hi = np.inf, -np.inf
    for j in range(m):
        i = sel[j]
        px[j], py[j], tt[j] = float(ex[i]), float(ey[i]), float(et[i])
        t_lo, t_hi = min(t_lo, tt[j]), max(t_hi, tt[j])
    mid = 0.5 * (t_lo + t_hi)
    for j in range(m):
        tt[j] = (tt[j] - mid) * 1e-3  # us -> ms
    th = np.array([cx, cy, 0.0, 0.0, r, 0.0])
    dx, dy, dist, res = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    jac = np.empty(6)
    for _ in range(iterations):
        _circle_residuals(px, py, tt, th, dx, dy, dist, res)
        scale = 1.4826 * np.median(np.abs(res)) + 0.3
        a = np.zeros((6, 6))
        b = np.zeros(6)
        for j in range(m):
            e = abs(res[j])
            if e > 4.0 * scale:
                continue
            w = 1.0 if e <= 1.5 * scale else 1.5 * scale / e
            d = dist[j] + 1e-9
            jac[0], jac[1] = -dx[j] / d, -dy[j] / d
            jac[2], jac[3] = jac[0] * tt[j], jac[1] * tt[j]
            jac[4], jac[5] = -1.0, -tt[j]
            for k in range(6):
                b[k] -= w * jac[k] * res[j]
                for q in range(6):
                    a[k, q] += w * jac[k] * jac[q]
        for k in range(6):
            a[k, k] += 1e-6
        delta = _solve(a, b)
        th = th + delta
        # converged: the velocity to 0.01 px/s, the centre to 1e-3 px
        if (abs(delta[2]) < 1e-5 and abs(delta[3]) < 1e-5 and abs(delta[0]) < 1e-3
                and abs(delta[1]) < 1e-3):
            break
    if not (math.isfinite(th[0]) and math.isfinite(th[1]) and math.isfinite(th[2])
            and math.isfinite(th[3]) and math.isfinite(th[4])):
        return np.nan, np.nan, np.nan, np.nan, np.nan, np.nan, m
    _circle_residuals(px, py, tt, th, dx, dy, dist, res)
    return th[0], th[1], th[2], th[3], th[4], 1.4826 * np.median(np.abs(res)), m


def first_box_px(config: RefineConfig, radius: float) -> float:
    """Half-size (px) of the refinement's first box around a ball of ``radius`` px."""
    return config.roi_radii * max(float(radius), config.min_radius_px) + config.roi_margin_px


def circle_box_px(config: RefineConfig, radius: float) -> float:
    """Half-size (px) of the motion fit's box around a refined ball of ``radius`` px."""
    return config.motion_box_radii * radius + 0.5 * config.roi_margin_px


def border_radii(u: float, v: float, radius: float, width: int, height: int) -> float:
    """Distance of the centre (u, v) from the nearest image border, in radii."""
    return min(u + 0.5, v + 0.5, width - 0.5 - u, height - 0.5 - v) / radius


def radius_from_spread(across: Spread, along: Spread, per_sd: float, slope: float) -> Spread:
    """Apparent radius (px) from the cloud's SDs across and along its long axis (px; along
    > 0): ``(per_sd + slope * (1 - across / along)) * across`` (RefineConfig's
    radius_per_sd and radius_per_sd_slope). Scalars or numpy arrays."""
    return (per_sd + slope * (1.0 - across / along)) * across


def refine(events: np.ndarray, detection: BallDetection, width: int, height: int,
           config: RefineConfig | None = None) -> BallDetection | None:
    """The ball of ``detection`` measured on the window's ``events`` (EVENT_DTYPE: x, y
    px, p 1 ON / 0 OFF), on a ``width`` x ``height`` sensor (module doc); its standard
    deviations from ``config``'s rule, not the detector's. None: too few events in the
    box, or the ball too close to the border to measure."""
    cfg = config or RefineConfig()
    half = first_box_px(cfg, detection.r)
    ev = events if events.flags.c_contiguous else np.ascontiguousarray(events)
    cx, cy, minor_var, major_var, n = _cloud(
        ev['x'], ev['y'], ev['p'], float(detection.u), float(detection.v), half,
        cfg.iterations, cfg.box_sd, cfg.min_box_px, cfg.min_events, cfg.max_events)
    if n < max(cfg.min_events, 2):
        return None
    sd = math.sqrt(max(minor_var, 0.0))
    along = math.sqrt(max(major_var, 0.0))  # >= sd: 0 only when both are
    r = radius_from_spread(sd, along, cfg.radius_per_sd, cfg.radius_per_sd_slope) \
        if along > 0 else 0.0
    if not r > 0:
        return None
    circle = None
    if cfg.motion:
        fu, fv, du, dv, fr, spread, m = _circle(ev['x'], ev['y'], ev['t'], float(cx),
                                                float(cy), r, circle_box_px(cfg, r),
                                                cfg.motion_max_events, cfg.motion_iterations,
                                                cfg.motion_min_events)
        if (m >= cfg.motion_min_events and math.isfinite(du + dv + fu + fv + fr)
                and spread <= cfg.motion_max_spread_rel * abs(fr)):
            circle = (fu, fv, 1e3 * du, 1e3 * dv, fr)  # px/ms -> px/s
    use_circle = False
    if circle is not None and cfg.circle:
        fu, fv, _, _, fr = circle
        use_circle = 0.5 * r < fr < 2.0 * r and math.hypot(fu - cx, fv - cy) < 2.0 * r
        if use_circle:
            cx, cy, r = fu, fv, cfg.circle_radius_scale * fr
    border = border_radii(cx, cy, r, width, height)
    if border < (cfg.circle_drop_radii if use_circle else cfg.border_drop_radii):
        return None
    k = 1.0 if border >= cfg.border_soft_radii else cfg.border_sigma_factor
    s_uv = cfg.sigma_uv_px * k
    s_r = max((cfg.circle_sigma_r_rel if use_circle else cfg.sigma_r_rel) * r,
              cfg.min_sigma_r_px) * k
    if circle is not None:
        _, _, du, dv, _ = circle
        s_d = (cfg.motion_sigma_pxps + cfg.motion_sigma_rel * math.hypot(du, dv)) * k
        return BallDetection(float(cx), float(cy), r, s_uv, s_uv, s_r, du, dv, s_d)
    return BallDetection(float(cx), float(cy), r, s_uv, s_uv, s_r)
