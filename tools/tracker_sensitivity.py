"""How good must detections be? The tracker fed the cache's true ball image (centre and
apparent radius from the Vicon poses and the camera model, where the ball is in view)
plus Gaussian noise of known size, scored as ``eva_ros evaluate`` scores it (windows
without a track get the training median). Prints mean position / time error beyond
0.5 m per noise level, with the share of windows predicted by a track.

    .venv/bin/python tools/tracker_sensitivity.py [--data data/cache] [--split test1]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from eva_ros.learn.dataset import Cache
from eva_ros.learn.evaluate import common_rows, track_cache, training_prior
from eva_ros.track.tracker import TrackerConfig

LEVELS = ((0.0, 0.0), (0.5, 0.01), (1.0, 0.02), (1.5, 0.05), (3.0, 0.07), (5.0, 0.15),
          (12.0, 0.30))
"""(centre SD px, radius SD as a fraction of the radius): from nearly perfect to the
shipped detector's own errors (about 12 px and 30 %, docs/models.md)."""


def noisy(cache, sigma_uv: float, sigma_r_rel: float, seed: int = 0):
    rng = np.random.default_rng(seed)

    def detect(rows):
        vis = np.asarray(cache.ball_visible[rows], bool)
        r = np.asarray(cache.ball_radius[rows], np.float64)
        out = np.zeros((len(rows), 7))
        out[:, 0] = vis
        out[:, 1:3] = cache.ball_uv[rows] + rng.normal(0.0, sigma_uv, (len(rows), 2))
        out[:, 3] = np.maximum(r * (1.0 + rng.normal(0.0, sigma_r_rel, len(rows))), 0.5)
        out[:, 4:6] = max(sigma_uv, 0.3)  # the noise told, as a calibrated detector would
        out[:, 6] = np.maximum(sigma_r_rel * r, 0.1)
        out[~vis, 1:] = np.nan
        return out

    return detect


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--data', default='data/cache')
    parser.add_argument('--split', default='test1')
    args = parser.parse_args(argv)
    cache = Cache(args.data)
    rows = common_rows(cache, args.split, [1])
    true = np.asarray(cache.targets[rows], np.float64)
    far = np.asarray(cache.distance[rows]) > 0.5
    prior = training_prior(cache)
    config = TrackerConfig()
    print(f'{args.split}: {far.sum()} windows beyond 0.5 m')
    print('| centre SD (px) | radius SD | position (mm) | time (ms) | predicted by a track |')
    print('|---:|---:|---:|---:|---:|')
    for s_uv, s_r in LEVELS:
        res = track_cache(cache, rows, noisy(cache, s_uv, s_r), prior, config)
        e = 1000 * np.hypot(*(res.pred[:, :2] - true[:, :2]).T)
        et = 1000 * np.abs(res.pred[:, 2] - true[:, 2])
        print(f'| {s_uv:g} | {100 * s_r:g} % | {e[far].mean():.0f} | {et[far].mean():.0f} | '
              f'{100 * res.tracked[far].mean():.0f} % |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
