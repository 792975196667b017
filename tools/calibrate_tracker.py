#!/usr/bin/env python3
"""Fit the tracker's ``output_sigma_scale`` and ``output_correlation_scale`` on held-out
throws, and show what they give.

    .venv/bin/python tools/calibrate_tracker.py \\
        --fit data/cache:val --fit data/cache_calib:calib \\
        --check data/cache:test1 --check data/cache:test2 \\
        [--detector eva_ros/models/shipped/evs_det.pt] [--min-distance 0.5]

The detector + tracker run as ``eva_ros evaluate`` runs them (recording by recording,
detections refined on the windows' events, :func:`eva_ros.learn.evaluate.track_cache`),
with the filter's own uncertainty (scale 1, 1, 1). On the ``--fit`` splits, pooled, each
factor is the 68.3 % quantile of |error| / SD of y, z and TTC over the windows beyond
``--min-distance`` m with a track: the factor that puts 68.3 % of them inside 1 sigma.
Then, with those factors, the correlation's factor c (0 to 1 in steps of 0.05, the
off-diagonal of the collision point's covariance times c) whose 68 % ellipse holds the
share of the true points nearest 68.3 % (the largest c of equal shares).
The ``--check`` splits are only reported, never fitted on: their 1- and 2-sigma shares
with the fitted factors and with the shipped ones (TrackerConfig's defaults), and how
much a share moves with the throws drawn (the SD of the share over bootstrap draws of
whole recordings, since the windows of one throw are not independent).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from eva_ros.learn.dataset import Cache
from eva_ros.learn.detections import detections
from eva_ros.learn.evaluate import DETECT_THRESHOLD, coverage, track_cache, training_prior
from eva_ros.models.backend import load_backend
from eva_ros.track.tracker import TrackerConfig, scaled_uncertainty

SHIPPED = Path(__file__).resolve().parents[1] / 'eva_ros' / 'models' / 'shipped'
Q68 = 0.6827


def run_split(cache_dir: str, split: str, detector, threshold: float, min_distance: float):
    """Tracked windows of ``split`` beyond ``min_distance``: (errors (N, 3), cov_yz (N, 2, 2),
    ttc_std (N,), recording (N,))."""
    cache = Cache(cache_dir)
    rows = np.sort(cache.samples(split, 1)[:, -1])
    if not len(rows):
        raise SystemExit(f'cache {cache_dir!r} has no {split!r} windows')

    config = TrackerConfig(output_sigma_scale=(1.0, 1.0, 1.0))
    res = track_cache(cache, rows, detections(detector, cache, threshold),
                      training_prior(cache), config, threshold,
                      (detector.config.event_width, detector.config.event_height))
    true = np.asarray(cache.targets[rows], np.float64)
    far = np.asarray(cache.distance[rows], np.float64) > min_distance
    keep = far & res.tracked & np.isfinite(res.ttc_std)
    rec = np.asarray(cache.recording[rows])
    return (true - res.pred)[keep], res.cov_yz[keep], res.ttc_std[keep], rec[keep]


def z_scores(err, cov, std) -> np.ndarray:
    """(N, 3) |error| / SD of y, z, TTC."""
    return np.abs(err) / np.stack([np.sqrt(cov[:, 0, 0]), np.sqrt(cov[:, 1, 1]), std], axis=1)


def fit_scale(err, cov, std) -> tuple[float, float, float]:
    """The factors on the SDs of y, z and TTC that put 68.3 % of ``err`` inside 1 sigma."""
    return tuple(float(v) for v in np.quantile(z_scores(err, cov, std), Q68, axis=0))


def fit_correlation(err, cov, std, scale) -> float:
    """The correlation factor whose 68 % ellipse holds the share nearest 68.3 % (module
    doc), given the SDs' factors ``scale``."""
    grid = np.round(np.linspace(0.0, 1.0, 21), 2)[::-1]  # the largest first: kept on ties
    gaps = [abs(shares(err, cov, std, scale, float(c))['yz_68'] - Q68) for c in grid]
    return float(grid[int(np.argmin(gaps))])


def shares(err, cov, std, scale, corr: float = 1.0) -> dict:
    c, s = scaled_uncertainty(cov, std, scale, corr)
    return coverage(-err, c, s, np.zeros_like(err))  # coverage takes pred and true


def bootstrap_sd(err, cov, std, rec, scale, corr: float = 1.0, draws: int = 400,
                 seed: int = 0) -> dict:
    """SD of each 1-sigma share over resamples of whole recordings."""
    rng = np.random.default_rng(seed)
    recs = np.unique(rec)
    by = {r: np.flatnonzero(rec == r) for r in recs}
    out = {k: [] for k in ('y_1sd', 'z_1sd', 'ttc_1sd', 'yz_68')}
    for _ in range(draws):
        idx = np.concatenate([by[r] for r in rng.choice(recs, len(recs))])
        s = shares(err[idx], cov[idx], std[idx], scale, corr)
        for k in out:
            out[k].append(s[k])
    return {k: float(np.std(v)) for k, v in out.items()}


def fmt(s: dict) -> str:
    return (f'y {100 * s["y_1sd"]:.0f} / {100 * s["y_2sd"]:.0f} %, '
            f'z {100 * s["z_1sd"]:.0f} / {100 * s["z_2sd"]:.0f} %, '
            f'TTC {100 * s["ttc_1sd"]:.0f} / {100 * s["ttc_2sd"]:.0f} %, '
            f'68 % ellipse {100 * s["yz_68"]:.0f} %')


def split_arg(text: str) -> tuple[str, str]:
    cache, sep, split = text.rpartition(':')
    if not sep or not cache or not split:
        raise argparse.ArgumentTypeError(f'{text!r}: expected CACHE:SPLIT')
    return cache, split


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--fit', action='append', type=split_arg, required=True, metavar='CACHE:SPLIT')
    p.add_argument('--check', action='append', type=split_arg, default=[],
                   metavar='CACHE:SPLIT')
    p.add_argument('--detector', default=str(SHIPPED / 'evs_det.pt'))
    p.add_argument('--threshold', type=float, default=DETECT_THRESHOLD)
    p.add_argument('--min-distance', type=float, default=0.5, help='m (default 0.5)')
    args = p.parse_args(argv)
    shipped = TrackerConfig().output_sigma_scale
    shipped_corr = TrackerConfig().output_correlation_scale
    with load_backend(args.detector, 'auto', threads=1) as detector:
        runs = {}
        for cache, split in [*args.fit, *args.check]:
            runs[(cache, split)] = run_split(cache, split, detector, args.threshold,
                                             args.min_distance)
            err, _, _, rec = runs[(cache, split)]
            print(f'{cache}:{split}: {len(err)} windows with a track beyond '
                  f'{args.min_distance:g} m, {len(np.unique(rec))} recordings', flush=True)
    fit = [runs[k] for k in args.fit]
    err, cov, std, rec = (np.concatenate([f[i] for f in fit]) for i in range(4))
    scale = fit_scale(err, cov, std)
    corr = fit_correlation(err, cov, std, scale)
    print(f'\nfilter\'s own uncertainty on the fit splits: {fmt(shares(err, cov, std, (1, 1, 1)))}')
    print(f'fitted output_sigma_scale (68.3 % quantiles of |error| / SD, {len(err)} windows): '
          f'({scale[0]:.2f}, {scale[1]:.2f}, {scale[2]:.2f}); shipped ({shipped[0]:.2f}, '
          f'{shipped[1]:.2f}, {shipped[2]:.2f})')
    print(f'fitted output_correlation_scale (the ellipse\'s share nearest 68.3 %): {corr:.2f} '
          f'(with it {100 * shares(err, cov, std, scale, corr)["yz_68"]:.0f} %, without '
          f'{100 * shares(err, cov, std, scale)["yz_68"]:.0f} %); shipped {shipped_corr:.2f}')
    for key, (e, c, s, r) in runs.items():
        role = 'fit' if key in args.fit else 'check'
        print(f'\n{key[0]}:{key[1]} ({role}, {len(np.unique(r))} recordings)')
        for label, sc, cc in (('fitted', scale, corr), ('shipped', shipped, shipped_corr)):
            sd = bootstrap_sd(e, c, s, r, sc, cc)
            print(f'  {label:<8} {fmt(shares(e, c, s, sc, cc))}; 1-sigma shares vary by '
                  f'y {100 * sd["y_1sd"]:.0f}, z {100 * sd["z_1sd"]:.0f}, '
                  f'TTC {100 * sd["ttc_1sd"]:.0f}, ellipse {100 * sd["yz_68"]:.0f} points (SD '
                  'over resampled recordings)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
