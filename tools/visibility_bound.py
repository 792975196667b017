#!/usr/bin/env python3
"""The floor under the mean error of any one-window predictor on a cached split.

A window whose ball the event camera does not see (the cache's ``visible`` flag) tells
nothing of the throw and can only be answered with a constant. The predictor that is
exact on every window showing the ball and answers the others with the best constant
(chosen with the split's own labels) sets a floor no single-window model goes below
(``eva_ros.learn.evaluate.visibility_bound``). Printed per split and distance range, the
ranges of ``eva_ros evaluate``:

    .venv/bin/python tools/visibility_bound.py --data data/cache --split test1 test2
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from eva_ros.learn.dataset import Cache
from eva_ros.learn.evaluate import RANGES, SUMMARY_RANGES, range_label, visibility_bound


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--data', default='data/cache')
    ap.add_argument('--split', nargs='+', default=['test1', 'test2'])
    args = ap.parse_args(argv)
    cache = Cache(args.data)
    y = np.asarray(cache.targets, np.float64)
    dist = np.asarray(cache.distance)
    vis = np.asarray(cache.visible, bool)
    bins = [(range_label(lo, hi), lo, hi) for lo, hi in RANGES] + list(SUMMARY_RANGES)
    print('| split | true distance (m) | windows | without the ball '
          '| floor: position mm / time ms |')
    print('|---|---|---:|---:|---|')
    for split in args.split:
        rows = cache.samples(split)[:, 0]
        for label, lo, hi in bins:
            r = rows[(dist[rows] >= lo) & (dist[rows] < hi)]
            if len(r):
                pos, ttc = visibility_bound(y[r], vis[r])
                print(f'| {split} | {label} | {len(r)} | {(~vis[r]).mean():.0%} | '
                      f'{1e3 * pos:.0f} / {1e3 * ttc:.0f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
