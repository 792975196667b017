"""GenX320-like event sensor: a per-pixel log-intensity model, rendering only what changes.

Per pixel (the ESIM / v2e model, simulation.md):

- input ``u = log(eps + I)`` of the pixel's linear intensity I (background, through the
  barrier if there is one, the ball drawn as an exact perspective sphere with Lambertian
  shading and IR glow, its edge blurred over ``blur_px`` by the optics, additive barrier
  reflections that shift with the barrier's vibration);
- a first-order low-pass photoreceptor, ``tau = 1 / (2 pi f_c)`` with
  ``f_c = cutoff_hz (I + 0.1) / 1.1`` (darker pixels are slower); it is integrated
  exactly for an input that holds, then ramps linearly, between two updates;
- a reference level; each crossing of ``ref + C_on`` / ``ref - C_off`` is an ON / OFF
  event and moves the reference by the threshold. Thresholds are per pixel
  ``C ~ N(C0, sigma)`` (clipped >= 0.01), re-drawn with ``threshold_noise`` after each
  event; a crossing within ``refractory_us`` of the pixel's last event is dropped;
- event times are interpolated between the two rendered instants (exactly inverted on
  the exponential of a hold);
- leak events (ON, periodic per pixel with a random phase, rate ~ ``leak_rate_hz``),
  shot noise (Poisson, ``shot_rate_hz`` per pixel, ON share ``shot_on_fraction``) and a
  few hot pixels are added independently of the signal.

Speed: the sensor state lives on the full 320 x 320 array, but each rendering step
("job") touches only a rectangle: the union of the ball's projected bounding boxes since
the previous step, or the soft edges of a reflection. Ball jobs are spaced so that the
ball's image moves (centre plus radius) by at most ``max_px`` between two (and at most
``max_dt`` apart); reflection jobs so that the vibration moves by at most 0.2 px. Every
pixel remembers when it was last updated and what it saw: its input has not changed
since, so when a rectangle next covers it (or at the final flush over the whole array)
its low-pass relaxation is caught up exactly, events included. Random numbers inside
the kernel come from a counter-based hash of (seed, pixel, event count): results do not
depend on the processing order.
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from eva_ros.events import EVENT_DTYPE
from eva_ros.sim.geometry import Camera
from eva_ros.sim.physics import Trajectory
from eva_ros.sim.scenario import Scenario

DARK = 0.1
"""Intensity offset of the bandwidth model: f_c = cutoff (I + DARK) / (1 + DARK)."""
GRID_DT = 5e-5
"""Time grid (s) on which the ball's image motion is measured to place the jobs."""
MAX_EVENTS_PER_PIXEL_JOB = 256
"""Room kept free in the event buffer per pixel update; more from one pixel in one
rendering step would be dropped and counted (never seen: it takes a log-intensity
jump of 256 thresholds)."""


@numba.njit(cache=True)
def _mix(z):
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True)
def _normal(seed, pixel, count):
    """Standard normal from a hash of (seed, pixel, count): order-independent."""
    base = np.uint64(seed) ^ (np.uint64(pixel) * np.uint64(0x9E3779B97F4A7C15))
    h1 = _mix(base + np.uint64(count) * np.uint64(0xD1B54A32D192ED03))
    h2 = _mix(h1 ^ np.uint64(0x632BE59BD9B4E019))
    u1 = ((h1 >> np.uint64(11)) + np.uint64(1)) * (1.0 / 9007199254740993.0)
    u2 = (h2 >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@numba.njit(cache=True)
def _sigmoid(a):
    return 1.0 / (1.0 + math.exp(-a))


@numba.njit(cache=True)
def _intensity(x, y, bg, vig, rays, fx, blur, c, radius, albedo, emissive, amb, ldir, lirr,
               trans, refl, dx, dy):  # fmt: skip
    """Linear intensity of pixel (x, y): background, ball (exact sphere), reflections."""
    value = bg[y, x]
    cz = c[2]
    if radius > 0.0 and cz > radius * 1.01:
        dxr = rays[y, x, 0]
        dyr = rays[y, x, 1]
        dzr = rays[y, x, 2]
        cc = math.sqrt(c[0] * c[0] + c[1] * c[1] + cz * cz)
        b = dxr * c[0] + dyr * c[1] + dzr * cz
        sin_a = radius / cc
        cos_a = math.sqrt(1.0 - sin_a * sin_a)
        # Signed distance to the silhouette in pixels: the angle to the cone's edge
        # (linearised in cos, exact enough where it matters, |sd| < 1), radial pixel
        # stretch 1 / cos^2 off-axis.
        sd = (b / cc - cos_a) / sin_a * fx / (dzr * dzr)
        # Optics blur the edge over ``blur`` px (a linear ramp of the coverage).
        if sd > -0.5 * blur:
            cov = min(1.0, sd / blur + 0.5)
            disc = b * b - (cc * cc - radius * radius)
            th = b - math.sqrt(max(disc, 0.0))
            nx = (th * dxr - c[0]) / radius
            ny = (th * dyr - c[1]) / radius
            nz = (th * dzr - cz) / radius
            ndl = max(0.0, nx * ldir[0] + ny * ldir[1] + nz * ldir[2])
            shade = (albedo * (amb + lirr * ndl) + emissive) * trans * vig[y, x]
            value = (1.0 - cov) * value + cov * shade
    for k in range(refl.shape[0]):
        ux = abs(x - dx - refl[k, 0])
        uy = abs(y - dy - refl[k, 1])
        soft = refl[k, 4]
        if ux > refl[k, 2] + 5 * soft or uy > refl[k, 3] + 5 * soft:
            continue
        value += (
            refl[k, 5] * vig[y, x]
            * _sigmoid((refl[k, 2] - ux) / soft) * _sigmoid((refl[k, 3] - uy) / soft)
        )  # fmt: skip
    return value


@numba.njit(cache=True)
def _tau(intensity, fc):
    return 1.0 / (2.0 * math.pi * fc * (max(intensity, 0.0) + DARK) / (1.0 + DARK))


@numba.njit(cache=True)
def _emit(x, y, pol, t, out_x, out_y, out_p, out_t, n):
    out_x[n] = x
    out_y[n] = y
    out_p[n] = pol
    out_t[n] = t
    return n + 1


@numba.njit(cache=True)
def _crossings(p, x, y, y0, y1, t0, t1, hold_u, hold_tau, ref, thr_on, thr_off, c_on, c_off,
               t_noise, last_ev, count, refractory, seed, out_x, out_y, out_p, out_t, n,
               cap, dropped):  # fmt: skip
    """Events of pixel p while its filtered level goes from y0 (t0) to y1 (t1).

    ``hold_tau`` > 0: the level relaxes exponentially towards ``hold_u`` (times exact);
    else it moves linearly (times interpolated).
    """
    if y1 == y0:
        return n
    while True:
        if y1 >= ref[p] + thr_on[p]:
            level = ref[p] + thr_on[p]
            pol = 1
        elif y1 <= ref[p] - thr_off[p]:
            level = ref[p] - thr_off[p]
            pol = 0
        else:
            return n
        if hold_tau > 0.0:
            ratio = (level - hold_u) / (y0 - hold_u)
            t = t1 if ratio <= 0.0 or ratio > 1.0 else min(t1, t0 - hold_tau * math.log(ratio))
        else:
            t = t0 + (level - y0) / (y1 - y0) * (t1 - t0)
        t = max(t0, min(t1, t))
        if t - last_ev[p] >= refractory:
            if n < cap:
                n = _emit(x, y, pol, t, out_x, out_y, out_p, out_t, n)
                last_ev[p] = t
            else:
                dropped[0] += 1
        ref[p] = level
        count[p] += 1
        if pol == 1:
            thr_on[p] = max(0.01, c_on[p] + t_noise * _normal(seed, p, count[p]))
        else:
            thr_off[p] = max(0.01, c_off[p] + t_noise * _normal(seed, p, count[p]))


@numba.njit(cache=True)
def _init_state(bg, vig, rays, fx, blur, c, radius, albedo, emissive, amb, ldir, lirr, trans,
                refl, dx, dy, log_eps, seed, c_on, c_off, lp, ref, target, thr_on,
                thr_off):  # fmt: skip
    h, w = bg.shape
    for y in range(h):
        for x in range(w):
            p = y * w + x
            i = _intensity(x, y, bg, vig, rays, fx, blur, c, radius, albedo, emissive, amb,
                           ldir, lirr, trans, refl, dx, dy)  # fmt: skip
            u = math.log(log_eps + i)
            lp[p] = u
            target[p] = u
            # A pixel starts anywhere between its two thresholds.
            r = _normal(seed ^ 0x5EED, p, 0)
            frac = 0.5 + 0.45 * math.tanh(r)
            ref[p] = u - c_on[p] + frac * (c_on[p] + c_off[p])
            thr_on[p] = c_on[p]
            thr_off[p] = c_off[p]


@numba.njit(cache=True)
def _frame(bg, vig, rays, fx, blur, c, radius, albedo, emissive, amb, ldir, lirr, trans, refl, dx,
           dy, out):  # fmt: skip
    h, w = bg.shape
    for y in range(h):
        for x in range(w):
            out[y, x] = _intensity(x, y, bg, vig, rays, fx, blur, c, radius, albedo, emissive,
                                   amb, ldir, lirr, trans, refl, dx, dy)  # fmt: skip


@numba.njit(cache=True)
def _run_jobs(j0, job_t, job_tprev, job_rect, job_ball, job_box, job_ldir, job_lirr,
              job_amb, job_disp, bg, vig, rays, fx, blur, radius, albedo, emissive, trans,
              refl, log_eps, fc, seed, c_on, c_off, t_noise, refractory, lp, ref, target,
              t_upd, thr_on, thr_off, last_ev, count, out_x, out_y, out_p, out_t, n,
              dropped):  # fmt: skip
    """Run jobs from j0 until done or the event buffer may not hold the next one.

    Returns (next job index, events written).
    """
    h, w = bg.shape
    cap = out_t.size
    n_jobs = job_t.size
    j = j0
    while j < n_jobs:
        x0, y0, x1, y1 = job_rect[j, 0], job_rect[j, 1], job_rect[j, 2], job_rect[j, 3]
        t1 = job_t[j]
        tp = job_tprev[j]
        c = job_ball[j]
        ldir = job_ldir[j]
        bx0, by0, bx1, by1 = job_box[j, 0], job_box[j, 1], job_box[j, 2], job_box[j, 3]
        for y in range(y0, y1):
            for x in range(x0, x1):
                p = y * w + x
                tu = t_upd[p]
                if tu >= t1:
                    continue
                # Out of room: stop here; the job resumes where it was (done pixels
                # are skipped by their update time).
                if n + MAX_EVENTS_PER_PIXEL_JOB > cap:
                    return j, n
                u0 = target[p]
                i0 = math.exp(u0) - log_eps
                yv = lp[p]
                # Hold: the input stayed at u0 until the previous job of this stream.
                if tp > tu:
                    tau0 = _tau(i0, fc)
                    yh = u0 + (yv - u0) * math.exp(-(tp - tu) / tau0)
                    n = _crossings(p, x, y, yv, yh, tu, tp, u0, tau0, ref, thr_on, thr_off,
                                   c_on, c_off, t_noise, last_ev, count, refractory, seed,
                                   out_x, out_y, out_p, out_t, n, cap, dropped)  # fmt: skip
                    yv = yh
                    tu = tp
                # The ball's own box at t1 (outside it, no ball maths).
                inside = bx0 <= x <= bx1 and by0 <= y <= by1
                i1 = _intensity(x, y, bg, vig, rays, fx, blur, c, radius if inside else 0.0,
                                albedo, emissive,
                                job_amb[j], ldir, job_lirr[j], trans, refl, job_disp[j, 0],
                                job_disp[j, 1])  # fmt: skip
                u1 = math.log(log_eps + i1)
                dt = t1 - tu
                if dt <= 0.0:  # a pure catch-up (the final flush)
                    lp[p] = yv
                    t_upd[p] = t1
                    continue
                tau = _tau(0.5 * (i0 + i1), fc)
                # Exact response of a first-order filter to a linear ramp u0 -> u1.
                slope = (u1 - u0) / dt
                e = math.exp(-dt / tau)
                y1v = u1 - tau * slope + (yv - u0 + tau * slope) * e
                n = _crossings(p, x, y, yv, y1v, tu, t1, 0.0, 0.0, ref, thr_on, thr_off,
                               c_on, c_off, t_noise, last_ev, count, refractory, seed,
                               out_x, out_y, out_p, out_t, n, cap, dropped)  # fmt: skip
                lp[p] = y1v
                target[p] = u1
                t_upd[p] = t1
        j += 1
    return j, n


@numba.njit(cache=True)
def _select_jobs(cum, times, step, max_dt):
    """Indices of grid points where the cumulated motion passes a multiple of ``step``
    or ``max_dt`` s have gone by (always the first and last)."""
    out = np.empty(cum.size, dtype=np.int64)
    k = 0
    last_t = times[0]
    last_c = cum[0]
    out[k] = 0
    k += 1
    for i in range(1, cum.size - 1):
        if cum[i + 1] - last_c > step or times[i + 1] - last_t > max_dt:
            out[k] = i
            k += 1
            last_t = times[i]
            last_c = cum[i]
    out[k] = cum.size - 1
    k += 1
    return out[:k]


@numba.njit(cache=True)
def _union_since(boxes, visible, idx):
    """For each job idx[a], the union of the boxes of grid points idx[a-1] .. idx[a]:
    every pixel whose intensity can change between the two jobs."""
    out = np.empty((idx.size, 4), dtype=np.float64)
    for a in range(idx.size):
        i = idx[a]
        x0 = 1e18
        y0 = 1e18
        x1 = -1e18
        y1 = -1e18
        for q in range(idx[max(0, a - 1)], i + 1):
            if visible[q]:
                x0 = min(x0, boxes[q, 0])
                y0 = min(y0, boxes[q, 1])
                x1 = max(x1, boxes[q, 2])
                y1 = max(y1, boxes[q, 3])
        out[a, 0] = x0
        out[a, 1] = y0
        out[a, 2] = x1
        out[a, 3] = y1
    return out


def sphere_boxes(camera: Camera, centres: np.ndarray, radius: float):
    """Exact image bounding boxes (n, 4: u0, v0, u1, v1 in px) of spheres at optical-frame
    centres (n, 3), and whether each is in front of the camera and near the image."""
    x, y, z = centres[:, 0], centres[:, 1], centres[:, 2]
    front = z > radius * 1.05
    zs = np.where(front, z, 1.0)
    boxes = np.empty((centres.shape[0], 4))
    for k, (a, f, cc) in enumerate(((x, camera.fx, camera.cx), (y, camera.fy, camera.cy))):
        rho = np.sqrt(a * a + zs * zs)
        phi = np.arctan2(a, zs)
        alpha = np.arcsin(np.clip(radius / rho, 0, 0.999))
        lo = np.clip(phi - alpha, -1.5, 1.5)
        hi = np.clip(phi + alpha, -1.5, 1.5)
        boxes[:, k] = f * np.tan(lo) + cc
        boxes[:, k + 2] = f * np.tan(hi) + cc
    visible = (
        front
        & (boxes[:, 2] > -2)
        & (boxes[:, 0] < camera.width + 1)
        & (boxes[:, 3] > -2)
        & (boxes[:, 1] < camera.height + 1)
    )
    return boxes, visible


def vibration_shift(scenario: Scenario, t: np.ndarray, contact: tuple[float, float] | None):
    """Shift (n, 2) in event-camera px of the barrier reflections at times t (s); zero
    without a barrier (``scenario.vibration`` None).

    ``contact``: (time s, normal speed m/s) of the ball hitting the barrier, or None.
    """
    vib = scenario.vibration
    if vib is None:
        return np.zeros((np.size(t), 2))
    a = vib.amplitude * np.sin(2 * np.pi * vib.freq * t + vib.phase)
    if contact is not None:
        tc, speed = contact
        s = np.clip(t - tc, 0, None)
        ring = vib.ring_gain * speed * np.exp(-s / vib.ring_decay) * np.sin(
            2 * np.pi * vib.ring_freq * s
        )
        a = a + np.where(t >= tc, ring, 0.0)
    return np.stack([a * math.cos(vib.direction), a * math.sin(vib.direction)], axis=-1)


@dataclasses.dataclass(frozen=True)
class EventSimStats:
    """What the renderer did (for benchmarks and tests)."""

    ball_jobs: int
    reflection_jobs: int
    pixel_updates: int
    signal_events: int
    noise_events: int
    dropped_events: int
    """Events lost to a full buffer inside one pixel update (expected 0)."""


def _rng(scenario: Scenario, tag: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([scenario.seed, 0xE7, tag]))


def noise_events(scenario: Scenario, t0: float, t1: float) -> np.ndarray:
    """Leak, shot-noise and hot-pixel events over [t0, t1) s: (x, y, p, t_s) arrays."""
    es = scenario.event_sensor
    cam = scenario.event_camera
    npix = cam.width * cam.height
    span = t1 - t0
    rng = _rng(scenario, 1)
    xs, ys, ps, ts = [], [], [], []
    # Shot noise: Poisson in time, uniform over pixels.
    n = rng.poisson(es.shot_rate_hz * npix * span)
    pix = rng.integers(0, npix, n)
    xs.append(pix % cam.width)
    ys.append(pix // cam.width)
    ps.append((rng.random(n) < es.shot_on_fraction).astype(np.int8))
    ts.append(t0 + rng.random(n) * span)
    # Leak: each pixel drifts to an ON event with its own period (rate +-30 %).
    rate = es.leak_rate_hz * np.clip(1 + 0.3 * rng.standard_normal(npix), 0.2, None)
    first = rng.random(npix)
    if es.leak_rate_hz > 0:
        period = 1.0 / rate
        first = first * period
        count = np.maximum(0, np.ceil((span - first) / period)).astype(np.int64)
        pix = np.repeat(np.arange(npix), count)
        k = np.arange(pix.size) - np.repeat(np.cumsum(count) - count, count)
        xs.append(pix % cam.width)
        ys.append(pix // cam.width)
        ps.append(np.ones(pix.size, np.int8))
        ts.append(t0 + first[pix] + k * period[pix])
    # Hot pixels: a few pixels firing at a high rate, both polarities.
    for _ in range(es.hot_pixels):
        pix = int(rng.integers(0, npix))
        n = rng.poisson(es.hot_rate_hz * span)
        xs.append(np.full(n, pix % cam.width))
        ys.append(np.full(n, pix // cam.width))
        ps.append(rng.integers(0, 2, n).astype(np.int8))
        ts.append(np.sort(t0 + rng.random(n) * span))
    return (
        np.concatenate(xs).astype(np.uint16),
        np.concatenate(ys).astype(np.uint16),
        np.concatenate(ps).astype(np.int8),
        np.concatenate(ts),
    )


def to_events(x, y, p, t_s, clock_start_us: int) -> np.ndarray:
    """Events with sensor times in us (floor), sorted by (t, y, p, x) as EVT3 decodes."""
    ev = np.empty(len(x), dtype=EVENT_DTYPE)
    ev['x'] = x
    ev['y'] = y
    ev['p'] = p
    ev['t'] = clock_start_us + np.floor(np.asarray(t_s) * 1e6 + 1e-6).astype(np.int64)
    order = np.lexsort((ev['x'], ev['p'], ev['y'], ev['t']))
    return ev[order]


class EventSimulator:
    """Renders the event stream of one scenario (see the module docstring).

    Raises nothing on valid scenarios; the event buffer grows as needed.
    """

    def __init__(
        self,
        scenario: Scenario,
        background: np.ndarray,
        vignette: np.ndarray,
        max_px: float = 0.5,
        max_dt: float = 1e-3,
    ) -> None:
        self.scenario = scenario
        self.camera = scenario.event_camera
        self.bg = np.ascontiguousarray(background, dtype=np.float64)
        self.vig = np.ascontiguousarray(vignette, dtype=np.float64)
        self.rays = np.ascontiguousarray(self.camera.rays())
        self.max_px = max_px
        self.max_dt = max_dt
        self.refl = np.array(
            [
                [r.cx, r.cy, r.half_w, r.half_h, r.softness, r.amplitude]
                for r in scenario.reflections_event
            ],
            dtype=np.float64,
        ).reshape(-1, 6)

    def _reflection_bands(self, max_shift: float) -> list[np.ndarray]:
        """Rectangles (x0, y0, x1, y1) covering the edges of each reflection."""
        w, h = self.camera.width, self.camera.height
        out = []
        for cx, cy, hw, hh, soft, _ in self.refl:
            m = 5 * soft + max_shift + 1
            xa, xb = cx - hw - m, cx + hw + m
            ya, yb = cy - hh - m, cy + hh + m
            for x0, y0, x1, y1 in (
                (xa, ya, cx - hw + m, yb),  # left edge
                (cx + hw - m, ya, xb, yb),  # right edge
                (xa, ya, xb, cy - hh + m),  # top edge
                (xa, cy + hh - m, xb, yb),  # bottom edge
            ):
                box = np.array(
                    [
                        np.clip(math.floor(x0), 0, w),
                        np.clip(math.floor(y0), 0, h),
                        np.clip(math.ceil(x1), 0, w),
                        np.clip(math.ceil(y1), 0, h),
                    ]
                )
                if box[2] > box[0] and box[3] > box[1]:
                    out.append(box)
        return out

    def _pixel_params(self):
        es = self.scenario.event_sensor
        rng = _rng(self.scenario, 2)
        npix = self.camera.width * self.camera.height
        c_on = np.clip(rng.normal(es.threshold_on, es.threshold_sigma, npix), 0.01, None)
        c_off = np.clip(rng.normal(es.threshold_off, es.threshold_sigma, npix), 0.01, None)
        return c_on, c_off

    def _ball_state(self, traj: Trajectory, t: np.ndarray, lighting):
        sc = self.scenario
        pos, _ = traj.sample(t)
        c = self.camera.to_optical(pos)
        world = pos + np.asarray(sc.drone_position)
        ldir, lirr, amb = lighting(sc, world, self.camera)
        return c, ldir, lirr, amb

    def _look(self):
        from eva_ros.sim.scene import luminance

        sc = self.scenario
        albedo = float(luminance(sc.ball_look.albedo_rgb))
        tint = float(luminance(sc.room.tint))
        return albedo, tint, sc.ball_look.emissive_ir

    def frame(self, traj: Trajectory, t: float, contact=None) -> np.ndarray:
        """Linear intensity (height, width) the pixels see at time ``t`` (s), before the
        photoreceptor: background, ball and reflections."""
        from eva_ros.sim.scene import ball_lighting

        sc = self.scenario
        albedo, tint, emissive = self._look()
        c, ldir, lirr, amb = self._ball_state(traj, np.array([float(t)]), ball_lighting)
        disp = vibration_shift(sc, np.array([float(t)]), contact)[0]
        out = np.empty(self.bg.shape)
        blur = max(sc.event_sensor.blur_px, 1.0)
        _frame(
            self.bg, self.vig, self.rays, self.camera.fx, blur, c[0], sc.ball.radius, albedo,
            emissive, amb[0] * tint, ldir[0], lirr[0] * tint, sc.transmission, self.refl,
            disp[0], disp[1], out,
        )  # fmt: skip
        return out

    def run(
        self, traj: Trajectory, contact: tuple[float, float] | None
    ) -> tuple[np.ndarray, EventSimStats]:
        """Events (EVENT_DTYPE, sensor time us, sorted) over [t_start, t_end) of the
        scenario for the ball following ``traj``; ``contact`` as in vibration_shift."""
        from eva_ros.sim.scene import ball_lighting

        sc = self.scenario
        es = sc.event_sensor
        cam = self.camera
        t0, t1 = sc.t_start, sc.t_end
        radius = sc.ball.radius
        albedo, tint, emissive = self._look()
        blur = max(es.blur_px, 1.0)
        fc = es.cutoff_hz
        seed = sc.seed & 0x7FFFFFFFFFFFFFFF
        h, w = cam.height, cam.width
        npix = h * w

        # Ball jobs: where the image of the ball has moved by max_px.
        grid = np.arange(t0, t1, GRID_DT)
        grid = np.append(grid, t1) if grid[-1] < t1 else grid
        c_grid, _ = traj.sample(grid)
        c_grid = cam.to_optical(c_grid)
        boxes, visible = sphere_boxes(cam, c_grid, radius)
        centre = 0.5 * (boxes[:, :2] + boxes[:, 2:])
        size = 0.5 * (boxes[:, 2:] - boxes[:, :2]).max(axis=1)
        both = visible[1:] & visible[:-1]
        motion = np.where(
            both, np.abs(np.diff(centre, axis=0)).sum(axis=1) + np.abs(np.diff(size)), 0.0
        )
        cum = np.concatenate([[0.0], np.cumsum(motion)])
        idx = _select_jobs(cum, grid, self.max_px, self.max_dt)
        union = _union_since(boxes, visible, idx)
        rect = np.empty((idx.size, 4), dtype=np.int64)
        m = 2 + math.ceil(blur / 2)
        rect[:, 0] = np.clip(np.floor(union[:, 0]) - m, 0, w)
        rect[:, 1] = np.clip(np.floor(union[:, 1]) - m, 0, h)
        rect[:, 2] = np.clip(np.ceil(union[:, 2]) + m + 1, 0, w)
        rect[:, 3] = np.clip(np.ceil(union[:, 3]) + m + 1, 0, h)
        empty = (rect[:, 2] <= rect[:, 0]) | (rect[:, 3] <= rect[:, 1])
        rect[empty] = 0
        ball_t = grid[idx]
        ball_tprev = np.concatenate([[t0], ball_t[:-1]])
        ball_keep = ~empty
        ball_keep[0] = False  # time t0 is the initial state

        # Reflection jobs: where the vibration has moved the reflections by 0.2 px; only
        # the soft edges of a reflection change when it shifts.
        shift = vibration_shift(sc, grid, contact)
        step = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(shift, axis=0)).sum(axis=1))])
        ridx = _select_jobs(step, grid, 0.2, 10e-3)
        max_shift = float(np.abs(shift).max()) if shift.size else 0.0
        r_t, r_tprev, r_rect = [], [], []
        rt = grid[ridx]
        rtp = np.concatenate([[t0], rt[:-1]])
        for box in self._reflection_bands(max_shift):
            r_t.append(rt[1:])
            r_tprev.append(rtp[1:])
            r_rect.append(np.repeat(box[None], rt.size - 1, axis=0))
        # Final flush: every pixel relaxes to the end with what it last saw.
        job_t = np.concatenate([ball_t[ball_keep], *r_t, [t1]])
        job_tprev = np.concatenate([ball_tprev[ball_keep], *r_tprev, [t1]])
        job_rect = np.concatenate(
            [rect[ball_keep], *r_rect, np.array([[0, 0, w, h]])]
        ).astype(np.int64)
        order = np.argsort(job_t, kind='stable')
        job_t, job_tprev, job_rect = job_t[order], job_tprev[order], job_rect[order]
        n_ball = int(ball_keep.sum())

        job_ball, job_ldir, job_lirr, job_amb = self._ball_state(traj, job_t, ball_lighting)
        job_box, job_vis = sphere_boxes(cam, job_ball, radius)
        job_box[:, :2] -= 1.0 + blur / 2
        job_box[:, 2:] += 1.0 + blur / 2
        job_box[~job_vis] = -10.0
        job_disp = vibration_shift(sc, job_t, contact)
        job_lirr = job_lirr * tint
        job_amb = job_amb * tint

        c_on, c_off = self._pixel_params()
        lp = np.empty(npix)
        ref = np.empty(npix)
        target = np.empty(npix)
        thr_on = np.empty(npix)
        thr_off = np.empty(npix)
        t_upd = np.full(npix, t0)
        last_ev = np.full(npix, -1e9)
        count = np.zeros(npix, dtype=np.int64)
        c_init, ldir0, lirr0, amb0 = self._ball_state(traj, np.array([t0]), ball_lighting)
        disp0 = vibration_shift(sc, np.array([t0]), contact)[0]
        _init_state(
            self.bg, self.vig, self.rays, cam.fx, blur, c_init[0], radius, albedo, emissive,
            amb0[0] * tint, ldir0[0], lirr0[0] * tint, sc.transmission, self.refl,
            disp0[0], disp0[1], es.log_eps, seed, c_on, c_off, lp, ref, target, thr_on,
            thr_off,
        )  # fmt: skip

        capacity = 1 << 20
        dropped = np.zeros(1, dtype=np.int64)
        chunks = []
        j = 0
        refractory = es.refractory_us * 1e-6
        while True:
            out_x = np.empty(capacity, np.uint16)
            out_y = np.empty(capacity, np.uint16)
            out_p = np.empty(capacity, np.int8)
            out_t = np.empty(capacity, np.float64)
            j_next, n = _run_jobs(
                j, job_t, job_tprev, job_rect, job_ball, job_box, job_ldir, job_lirr,
                job_amb, job_disp, self.bg, self.vig, self.rays, cam.fx, blur, radius, albedo,
                emissive, sc.transmission, self.refl, es.log_eps, fc, seed, c_on, c_off,
                es.threshold_noise, refractory, lp, ref, target, t_upd, thr_on, thr_off,
                last_ev, count, out_x, out_y, out_p, out_t, 0, dropped,
            )  # fmt: skip
            chunks.append((out_x[:n], out_y[:n], out_p[:n], out_t[:n]))
            if j_next >= job_t.size:
                break
            if n == 0:
                capacity *= 4
            j = j_next
        sx = np.concatenate([c[0] for c in chunks])
        sy = np.concatenate([c[1] for c in chunks])
        sp = np.concatenate([c[2] for c in chunks])
        st = np.concatenate([c[3] for c in chunks])
        keep = (st >= t0) & (st < t1)
        nx, ny, np_, nt = noise_events(sc, t0, t1)
        events = to_events(
            np.concatenate([sx[keep], nx]),
            np.concatenate([sy[keep], ny]),
            np.concatenate([sp[keep], np_]),
            np.concatenate([st[keep], nt]),
            es.clock_start_us,
        )
        area = np.maximum(0, job_rect[:, 2] - job_rect[:, 0]) * np.maximum(
            0, job_rect[:, 3] - job_rect[:, 1]
        )
        stats = EventSimStats(
            ball_jobs=n_ball,
            reflection_jobs=int(job_t.size - n_ball),
            pixel_updates=int(area.sum()),
            signal_events=int(keep.sum()),
            noise_events=int(nx.size),
            dropped_events=int(dropped[0]),
        )
        return events, stats
