#!/usr/bin/env python3
"""Fit the refinement's radius ratio (RefineConfig.radius_per_sd, radius_per_sd_slope).

    .venv/bin/python tools/fit_refine_radius.py [--data data/cache] [--fit train]
        [--check val] [--plot docs/img/refine_radius.png]
        [--plot-circle docs/img/refine_circle.png]

For every window of the ``--fit`` split whose ball is in the event camera's view and
clear of the border (more than ``--min-border`` radii), the refinement's loop
(:func:`eva_ros.track.refine._cloud`) runs on the window's events from the true ball
image (centre and apparent radius from the Vicon poses and the camera model, the
cache's ``ball_uv`` / ``ball_radius``): the cloud's SD across its long axis and along
it. The ratio true radius / SD across falls with the cloud's roundness (SD across / SD
along): a sweep's cloud is elongated, a ball coming straight at the camera leaves a ring,
round. Printed: the ratio's median by roundness, the least-absolute-deviations fit of
``ratio = radius_per_sd + radius_per_sd_slope * (1 - roundness)``, and the relative
radius error of the fit and of a constant ratio (the fit split's median) on the fit and
the ``--check`` splits. ``--plot`` draws the ratios and both rules. Then the circle's
scale (``circle_radius_scale``): on every window of ``--fit`` with the ball in view, the
motion fit's circle from the cloud found at the true ball image, true radius / its
radius by distance from the border (``--plot-circle``: the cloud's and the circle's
centre and radius errors by that distance). A progress line per 20 recordings goes to stderr;
the tables to stdout.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from eva_ros.errors import EvaError, user_error
from eva_ros.learn.dataset import Cache
from eva_ros.learn.detections import recording_events
from eva_ros.track.camera import CameraModel
from eva_ros.track.refine import (
    RefineConfig,
    _circle,
    _cloud,
    border_radii,
    circle_box_px,
    first_box_px,
    radius_from_spread,
)

BINS = (0.0, 0.6, 0.7, 0.8, 0.85, 0.9, 1.0 + 1e-9)
"""Roundness bins of the table (the sweeps' clouds sit at 0.6-0.8)."""


def windows_in_view(cache: Cache, split: str):
    """Each window of ``split`` whose ball is in the event camera's view: (its camera, its
    events (EVENT_DTYPE, contiguous), the true centre u, v and radius px), recording by
    recording (its bag read back); a progress line per 20 recordings to stderr."""
    rows = cache.samples(split, 1)[:, -1]
    rows = rows[np.asarray(cache.ball_visible)[rows]]
    rec = np.asarray(cache.recording)[rows]
    win = np.asarray(cache.window)[rows]
    uv = np.asarray(cache.ball_uv, np.float64)[rows]
    radius = np.asarray(cache.ball_radius, np.float64)[rows]
    w_us = int(cache.params.window_us)
    recordings = sorted({int(r) for r in rec})
    for k, r in enumerate(recordings):
        meta = cache.recordings[r]
        cam = CameraModel.from_meta(meta.get('meta', {}))
        events = recording_events(meta['path'])
        t = events['t']
        for i in np.flatnonzero(rec == r):
            lo, hi = np.searchsorted(t, [int(win[i]) * w_us, (int(win[i]) + 1) * w_us])
            yield cam, np.ascontiguousarray(events[lo:hi]), uv[i, 0], uv[i, 1], radius[i]
        if (k + 1) % 20 == 0 or k + 1 == len(recordings):
            print(f'{split}: {k + 1} of {len(recordings)} recordings', file=sys.stderr,
                  flush=True)


def _cloud_at(cfg: RefineConfig, ev: np.ndarray, u: float, v: float, big_r: float
              ) -> tuple[float, float, float, float] | None:
    """refine's loop from the true ball image: (centre u, v, variance across and along the
    cloud's long axis), None without a cloud."""
    cx, cy, minor, major, n = _cloud(ev['x'], ev['y'], ev['p'], float(u), float(v),
                                     first_box_px(cfg, big_r), cfg.iterations, cfg.box_sd,
                                     cfg.min_box_px, cfg.min_events, cfg.max_events)
    return (cx, cy, minor, major) if n >= max(cfg.min_events, 2) and minor > 0.0 else None


def cloud_spreads(cache: Cache, split: str, min_border: float = 3.5,
                  config: RefineConfig | None = None) -> np.ndarray:
    """(N, 3): true radius px, SD across and SD along the cloud's long axis (px) of the
    windows of ``split`` whose ball is in view and clear of the border by more than
    ``min_border`` radii, the refinement's loop started at the true ball image."""
    cfg = config or RefineConfig()
    out = []
    for cam, ev, u, v, big_r in windows_in_view(cache, split):
        if border_radii(u, v, big_r, cam.width, cam.height) <= min_border:
            continue
        cloud = _cloud_at(cfg, ev, u, v, big_r)
        if cloud is not None:
            out.append((big_r, np.sqrt(cloud[2]), np.sqrt(cloud[3])))
    return np.array(out, np.float64).reshape(-1, 3)


def circle_radii(cache: Cache, split: str, config: RefineConfig | None = None) -> np.ndarray:
    """(N, 6): true radius px, the motion fit's circle radius px (refine's circle, started
    at the cloud found from the true ball image), the distance from the border (true
    radii), the cloud's and the circle's centre errors (px) and the cloud's radius (px) of
    the windows of ``split`` whose ball is in view."""
    cfg = config or RefineConfig()
    out = []
    for cam, ev, u, v, big_r in windows_in_view(cache, split):
        cloud = _cloud_at(cfg, ev, u, v, big_r)
        if cloud is None:
            continue
        cx, cy, minor, major = cloud
        rr = radius_from_spread(np.sqrt(minor), np.sqrt(major), cfg.radius_per_sd,
                                cfg.radius_per_sd_slope)
        fu, fv, _, _, fr, _, m = _circle(ev['x'], ev['y'], ev['t'], cx, cy, rr,
                                         circle_box_px(cfg, rr), cfg.motion_max_events,
                                         cfg.motion_iterations, cfg.motion_min_events)
        if m >= cfg.motion_min_events and np.isfinite(fr) and fr > 0:
            out.append((big_r, fr, border_radii(u, v, big_r, cam.width, cam.height),
                        np.hypot(cx - u, cy - v), np.hypot(fu - u, fv - v), rr))
    return np.array(out, np.float64).reshape(-1, 6)


BORDER_BINS = (0.0, 0.75, 1.5, 2.5, 3.5, 5.0, np.inf)
"""Distance from the border (radii) of the circle plot's bins."""


def plot_circle(circles: np.ndarray, split: str, path: str) -> None:
    """Median centre error (px) and radius |error| of the cloud's rule and of the circle
    (scaled by the clear windows' median ratio) by distance from the border."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    big_r, circ_r, border, cloud_c, circ_c, cloud_r = circles.T
    scale = float(np.median((big_r / circ_r)[border >= 3.5]))
    mids, rows = [], []
    for lo, hi in zip(BORDER_BINS[:-1], BORDER_BINS[1:], strict=True):
        m = (border >= lo) & (border < hi)
        if m.sum() < 5:
            continue
        mids.append(f'{lo:g}-{hi:g}' if np.isfinite(hi) else f'{lo:g}+')
        rows.append((np.median(cloud_c[m]), np.median(circ_c[m]),
                     100 * np.median(np.abs(cloud_r[m] / big_r[m] - 1)),
                     100 * np.median(np.abs(scale * circ_r[m] / big_r[m] - 1)), m.sum()))
    a = np.array(rows)
    x = np.arange(len(mids))
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.4), dpi=120)
    for ax, (i, j), unit in ((axes[0], (0, 1), 'centre error, median (px)'),
                             (axes[1], (2, 3), 'radius |error|, median (%)')):
        ax.bar(x - 0.2, a[:, i], 0.4, label="the cloud's moments")
        ax.bar(x + 0.2, a[:, j], 0.4, label=f'the circle (radius x {scale:.3f})')
        ax.set_xticks(x, mids, fontsize=7)
        ax.set_xlabel('distance of the ball from the image border (radii)', fontsize=8)
        ax.set_ylabel(unit, fontsize=8)
        ax.axvline(1.5, color='0.5', ls=':', lw=1)
    axes[0].legend(fontsize=7)
    axes[0].set_title(f'{split}: {int(a[:, 4].sum())} windows, the fit started at the true '
                      'ball image', fontsize=8)
    axes[1].set_title("below 1.5 radii the cloud's rule drops the window", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def fit_lad(roundness: np.ndarray, ratio: np.ndarray, iterations: int = 100
            ) -> tuple[float, float]:
    """(a, b) minimising sum |ratio - a - b (1 - roundness)|: iteratively reweighted
    least squares (weights 1 / |residual|, floored at 1e-6)."""
    x = np.stack([np.ones_like(roundness), 1.0 - roundness], axis=1)
    w = np.ones_like(ratio)
    coef = np.zeros(2)
    for _ in range(iterations):
        sw = np.sqrt(w)
        coef = np.linalg.lstsq(x * sw[:, None], ratio * sw, rcond=None)[0]
        w = 1.0 / np.maximum(np.abs(ratio - x @ coef), 1e-6)
    return float(coef[0]), float(coef[1])


def radius_errors(spreads: np.ndarray, a: float, b: float) -> np.ndarray:
    """Relative errors (estimate / true - 1) of the radius ``(a + b (1 - q)) * SD across``."""
    true, across, along = spreads.T
    return radius_from_spread(across, along, a, b) / true - 1.0


def describe(name: str, err: np.ndarray) -> str:
    e = np.abs(err)
    return (f'{name}: median |error| {100 * np.median(e):.1f} %, p90 '
            f'{100 * np.percentile(e, 90):.1f} %, median error {100 * np.median(err):+.1f} %')


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--data', default='data/cache')
    p.add_argument('--fit', default='train', help='split to fit on (default train)')
    p.add_argument('--check', default='val', help='split only reported (default val)')
    p.add_argument('--min-border', type=float, default=3.5, help='radii (default 3.5)')
    p.add_argument('--plot', help='write the ratios and both rules to this PNG')
    p.add_argument('--plot-circle', help="write the cloud's and the circle's errors by "
                   'distance from the border to this PNG')
    args = p.parse_args(argv)
    try:
        cache = Cache(args.data)
        fit = cloud_spreads(cache, args.fit, args.min_border)
        check = cloud_spreads(cache, args.check, args.min_border)
    except EvaError as exc:
        return user_error('fit_refine_radius: error', exc)
    if len(fit) < 10:
        print(f'fit_refine_radius: {len(fit)} windows in split {args.fit!r} to fit on',
              file=sys.stderr)
        return 1
    q, ratio = fit[:, 1] / fit[:, 2], fit[:, 0] / fit[:, 1]
    print(f'{args.fit}: {len(fit)} windows clear of the border by > {args.min_border:g} radii')
    print(f'{"roundness":>11} {"windows":>8} {"radius / SD, median":>20} {"IQR":>12}')
    for lo, hi in zip(BINS[:-1], BINS[1:], strict=True):
        m = (q >= lo) & (q < hi)
        if m.any():
            q1, q3 = np.percentile(ratio[m], [25, 75])
            print(f'{lo:5.2f}-{min(hi, 1.0):4.2f} {m.sum():8d} {np.median(ratio[m]):20.3f} '
                  f'{q1:5.3f}-{q3:5.3f}')
    a, b = fit_lad(q, ratio)
    const = float(np.median(ratio))
    print(f'fit: radius_per_sd {a:.3f}, radius_per_sd_slope {b:.3f} (ratio {a + b * 0.32:.3f} '
          f'at roundness 0.68); constant ratio (the median): {const:.3f}')
    for name, s in ((args.fit, fit), (args.check, check)):
        if len(s):
            print(f'{name} ({len(s)} windows): '
                  + describe('fit', radius_errors(s, a, b)) + '; '
                  + describe('constant', radius_errors(s, const, 0.0)))
    try:
        circles = circle_radii(cache, args.fit)
    except EvaError as exc:
        return user_error('fit_refine_radius: error', exc)
    print(f'{args.fit}: the circle (RefineConfig.circle_radius_scale), true radius / '
          'the circle\'s, median, by distance from the border (radii):')
    for lo, hi in ((args.min_border, np.inf), (1.5, args.min_border), (0.0, 1.5)):
        m = (circles[:, 2] >= lo) & (circles[:, 2] < hi)
        if m.any():
            scale = float(np.median(circles[m, 0] / circles[m, 1]))
            err = np.abs(scale * circles[m, 1] / circles[m, 0] - 1.0)
            print(f'  {lo:g}-{hi:g}: {m.sum()} windows, {scale:.3f}; with it median |error| '
                  f'{100 * np.median(err):.1f} %, p90 {100 * np.percentile(err, 90):.1f} %')
    if args.plot_circle:
        plot_circle(circles, args.fit, args.plot_circle)
        print(f'wrote {args.plot_circle}')
    if args.plot:
        import matplotlib

        matplotlib.use('Agg')
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
        ax.scatter(q, ratio, s=4, alpha=0.35, label=f'{args.fit} windows ({len(fit)})')
        grid = np.linspace(max(0.4, q.min()), 1.0, 50)
        ax.plot(grid, a + b * (1.0 - grid), 'C3', label=f'fit {a:.3f} + {b:.3f} (1 - roundness)')
        ax.axhline(const, color='C2', ls='--', label=f'constant {const:.3f}')
        ax.axhline(np.sqrt(2.0), color='0.4', ls=':', label='sharp ring: sqrt(2)')
        ax.axhline(np.sqrt(3.0), color='0.6', ls=':', label='sharp sweep: sqrt(3)')
        ax.set_xlabel('roundness of the event cloud (SD across / SD along its long axis)')
        ax.set_ylabel('true radius / SD across')
        ax.set_ylim(1.0, 2.2)
        ax.legend(fontsize=7, loc='upper right')
        ax.set_title('refinement: the apparent radius from the event cloud', fontsize=9)
        fig.tight_layout()
        fig.savefig(args.plot)
        print(f'wrote {args.plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
