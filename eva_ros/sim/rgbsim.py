"""IMX219-like RGB camera: 640 x 480 at 50 fps, motion blur, auto exposure, noise.

- Exposure: auto exposure on the static scene, once per recording: the exposure time
  (at most ``max_exposure``) and an analogue gain bring the mean of the background to
  ``target_level`` (gamma-encoded for ``rgb8``, linear for ``bayer_rggb8``).
- Motion blur: the ball is rendered at enough instants over the exposure for its image
  to move <= 0.5 px between two, and averaged; only its bounding box is re-rendered.
  Its edge is spread over ``blur_px`` by the optics.
- Noise: photon shot noise (``full_well`` electrons at full scale) and read noise, then
  the analogue gain, clipping and 8-bit quantisation.
- ``rgb8``: gray-world white balance (gains from the background), gamma 1/2.2 (what an
  ISP outputs). ``bayer_rggb8``: the raw RGGB mosaic, linear, no white balance.
- Frame ``k`` is exposed from ``phase + k / fps`` (the camera's own clock, free-running
  against the event sensor); the header stamp is the start of exposure (libcamera's
  SensorTimestamp) plus a small host jitter.
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from eva_ros.sim import scene
from eva_ros.sim.evsim import sphere_boxes, vibration_shift
from eva_ros.sim.physics import Trajectory
from eva_ros.sim.scenario import Scenario

SENSITIVITY = 75.0
"""Linear signal per unit radiance per second of exposure (before gain)."""
GAMMA = 2.2


@dataclasses.dataclass(frozen=True)
class RgbFrame:
    """One image: exposure start and length (simulation s), header stamp (simulation s),
    encoding and pixels (height, width, 3) rgb8 or (height, width) bayer_rggb8."""

    t_exposure: float
    exposure: float
    t_stamp: float
    encoding: str
    data: np.ndarray


@dataclasses.dataclass(frozen=True)
class Exposure:
    """Auto-exposure result of a recording."""

    time: float
    gain: float
    white_balance: tuple[float, float, float]


@numba.njit(cache=True)
def _render_roi(out, bg, vig, rays, fx, blur, centres, radius, albedo, amb, ldir, lirr, trans,
                x0, y0, x1, y1):  # fmt: skip
    """Average over the given ball positions of the scene in the box, into ``out``."""
    m = centres.shape[0]
    for y in range(y0, y1):
        for x in range(x0, x1):
            acc0 = 0.0
            acc1 = 0.0
            acc2 = 0.0
            dxr = rays[y, x, 0]
            dyr = rays[y, x, 1]
            dzr = rays[y, x, 2]
            for s in range(m):
                cx, cy, cz = centres[s, 0], centres[s, 1], centres[s, 2]
                b0 = bg[y, x, 0]
                b1 = bg[y, x, 1]
                b2 = bg[y, x, 2]
                if cz > radius * 1.01:
                    cc = math.sqrt(cx * cx + cy * cy + cz * cz)
                    b = dxr * cx + dyr * cy + dzr * cz
                    theta = math.acos(min(1.0, b / cc))
                    alpha = math.asin(radius / cc)
                    sd = (alpha - theta) * fx / (dzr * dzr)
                    if sd > -0.5 * blur:
                        cov = min(1.0, sd / blur + 0.5)
                        disc = b * b - (cc * cc - radius * radius)
                        th = b - math.sqrt(max(disc, 0.0))
                        nx = (th * dxr - cx) / radius
                        ny = (th * dyr - cy) / radius
                        nz = (th * dzr - cz) / radius
                        ndl = max(0.0, nx * ldir[s, 0] + ny * ldir[s, 1] + nz * ldir[s, 2])
                        e = (amb[s] + lirr[s] * ndl) * trans * vig[y, x]
                        b0 = (1 - cov) * b0 + cov * albedo[0] * e
                        b1 = (1 - cov) * b1 + cov * albedo[1] * e
                        b2 = (1 - cov) * b2 + cov * albedo[2] * e
                acc0 += b0
                acc1 += b1
                acc2 += b2
            out[y, x, 0] = acc0 / m
            out[y, x, 1] = acc1 / m
            out[y, x, 2] = acc2 / m


@numba.njit(cache=True)
def _add_reflection(img, vig, cx, cy, hw, hh, soft, amp, dx, dy):
    h, w = vig.shape
    margin = 5 * soft + abs(dx) + abs(dy) + 2
    x0 = max(0, int(cx - hw - margin))
    x1 = min(w, int(cx + hw + margin) + 1)
    y0 = max(0, int(cy - hh - margin))
    y1 = min(h, int(cy + hh + margin) + 1)
    for y in range(y0, y1):
        for x in range(x0, x1):
            ux = abs(x - dx - cx)
            uy = abs(y - dy - cy)
            v = amp * vig[y, x]
            v /= (1 + math.exp(-(hw - ux) / soft)) * (1 + math.exp(-(hh - uy) / soft))
            img[y, x, 0] += v
            img[y, x, 1] += v
            img[y, x, 2] += v


@numba.njit(cache=True)
def _finish(signal, noise, out, gain, wb, full_well, read_noise, lut):
    """Noise, gain, white balance, clipping and the output curve (12-bit LUT), per
    channel value; ``signal`` and ``out`` have the same shape, wb one gain per channel."""
    flat_s = signal.reshape(-1)
    flat_n = noise.reshape(-1)
    flat_o = out.reshape(-1)
    nc = wb.size
    r2 = read_noise * read_noise
    top = lut.size - 1
    for i in range(flat_s.size):
        s = max(flat_s[i], 0.0)
        v = gain * (s + math.sqrt(s / full_well + r2) * flat_n[i]) * wb[i % nc]
        k = int(v * top + 0.5)
        flat_o[i] = lut[min(max(k, 0), top)]


def auto_exposure(scenario: Scenario, bg: np.ndarray) -> Exposure:
    """Exposure time (s), gain and white balance that the camera settles on."""
    rs = scenario.rgb_sensor
    mean_rgb = bg.reshape(-1, 3).mean(axis=0)
    mean = float(scene.luminance(mean_rgb))
    raw = scenario.config.rgb_encoding == 'bayer_rggb8'
    target = rs.target_level if raw else rs.target_level**GAMMA
    exposure = float(np.clip(target / (mean * SENSITIVITY), 1e-4, rs.max_exposure))
    gain = float(max(1.0, target / (mean * SENSITIVITY * exposure)))
    wb = tuple(float(mean_rgb[1] / c) for c in mean_rgb)
    return Exposure(exposure, gain, wb)


def frame_times(scenario: Scenario, exposure: float) -> np.ndarray:
    """Exposure starts (simulation s) of the frames fully inside the recording."""
    rs = scenario.rgb_sensor
    k0 = math.ceil((scenario.t_start - rs.phase) * rs.fps - 1e-9)
    k1 = math.floor((scenario.t_end - exposure - rs.phase) * rs.fps + 1e-9)
    return rs.phase + np.arange(k0, k1 + 1) / rs.fps


def render_frames(
    scenario: Scenario, traj: Trajectory, contact: tuple[float, float] | None
) -> list[RgbFrame]:
    """All frames of the recording (deterministic in the scenario)."""
    cam = scenario.rgb_camera
    rs = scenario.rgb_sensor
    bg, vig = scene.background(scenario, cam, grey=False, supersample=1)
    rays = np.ascontiguousarray(cam.rays())
    vig64 = vig.astype(np.float64)
    exp = auto_exposure(scenario, bg)
    encoding = scenario.config.rgb_encoding
    rng = np.random.default_rng(np.random.SeedSequence([scenario.seed, 0xC0A]))
    albedo = np.asarray(scenario.ball_look.albedo_rgb) * np.asarray(scenario.room.tint)
    radius = scenario.ball.radius
    drone = np.asarray(scenario.drone_position)
    ev_f = scenario.event_camera.fx
    h, w = cam.height, cam.width
    blur = max(rs.blur_px, 1.0)
    margin = 2 + math.ceil(blur / 2)
    scale = SENSITIVITY * exp.time
    levels = np.linspace(0, 1, 4096)
    if encoding == 'rgb8':
        wb = np.asarray(exp.white_balance)
        lut = np.round(levels ** (1 / GAMMA) * 255).astype(np.uint8)
    else:
        wb = np.ones(1)
        lut = np.round(levels * 255).astype(np.uint8)
    frames = []
    starts = frame_times(scenario, exp.time)
    jitter = rng.normal(0, rs.stamp_jitter, starts.size)
    for t_s, jit in zip(starts, jitter):
        # Ball positions over the exposure, dense enough for <= 0.5 px of motion.
        probe = np.linspace(t_s, t_s + exp.time, 9)
        pos, _ = traj.sample(probe)
        boxes, visible = sphere_boxes(cam, cam.to_optical(pos), radius)
        img = bg.astype(np.float64)
        if visible.any():
            b = boxes[visible]
            travel = np.abs(np.diff(b, axis=0)).max(axis=1).sum() if b.shape[0] > 1 else 0
            m = int(np.clip(math.ceil(travel / 0.5) + 1, 1, 64))
            ts = t_s + (np.arange(m) + 0.5) / m * exp.time
            pos, _ = traj.sample(ts)
            c = cam.to_optical(pos)
            ldir, lirr, amb = scene.ball_lighting(scenario, pos + drone, cam)
            x0 = int(np.clip(math.floor(b[:, 0].min()) - margin, 0, w))
            y0 = int(np.clip(math.floor(b[:, 1].min()) - margin, 0, h))
            x1 = int(np.clip(math.ceil(b[:, 2].max()) + margin + 1, 0, w))
            y1 = int(np.clip(math.ceil(b[:, 3].max()) + margin + 1, 0, h))
            _render_roi(
                img, img, vig64, rays, cam.fx, blur, np.ascontiguousarray(c), radius, albedo,
                amb, np.ascontiguousarray(ldir), lirr, scenario.transmission, x0, y0, x1, y1,
            )  # fmt: skip
        shift = vibration_shift(scenario, np.array([t_s + exp.time / 2]), contact)[0]
        shift = shift * cam.fx / ev_f
        for r in scenario.reflections_rgb:
            _add_reflection(
                img, vig64, r.cx, r.cy, r.half_w, r.half_h, r.softness, r.amplitude,
                shift[0], shift[1],
            )  # fmt: skip
        signal = img * scale
        if encoding == 'bayer_rggb8':
            raw = np.empty((h, w))
            raw[0::2, 0::2] = signal[0::2, 0::2, 0]
            raw[0::2, 1::2] = signal[0::2, 1::2, 1]
            raw[1::2, 0::2] = signal[1::2, 0::2, 1]
            raw[1::2, 1::2] = signal[1::2, 1::2, 2]
            signal = raw
        noise = rng.standard_normal(signal.shape, dtype=np.float32)
        data = np.empty(signal.shape, np.uint8)
        _finish(np.ascontiguousarray(signal), noise, data, exp.gain, wb, rs.full_well,
                rs.read_noise, lut)  # fmt: skip
        frames.append(RgbFrame(float(t_s), exp.time, float(t_s + jit), encoding, data))
    return frames
