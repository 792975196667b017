"""Tiny synthetic dataset caches for the model, training and evaluation tests."""

import numpy as np

from eva_ros.learn.dataset import BuildParams, Recording, Window, build_cache


def synthetic_windows(seed: int, n: int = 12, hide_unseen: bool = False):
    """Windows of a fake throw: a blob that grows as the ball approaches, TTC falling.

    Every fifth window (i % 5 == 1) does not show the ball to the event camera
    (``visible``, ``ball_visible`` False; with ``hide_unseen`` its frame holds no blob).
    Elsewhere the ball targets are the blob's: bin (column cx, row cy) of the 80 x 80 grid
    covers sensor px 4 cx .. 4 cx + 3 of the 320 x 320 sensor, so its centre is at
    u = 4 cx + 1.5, v = 4 cy + 1.5 and a radius of r bins is 4 r px.
    """
    rng = np.random.default_rng(seed)
    y, z = rng.uniform(-0.6, 0.6, 2)
    t_col = n * 0.02 + rng.uniform(0.0, 0.1)
    yy, xx = np.mgrid[0:80, 0:80]
    for i in range(n):
        ttc = t_col - (i + 1) * 0.02
        dist = 0.2 + 3.0 * ttc
        r = 1.0 + 6.0 / (1.0 + dist)
        cx, cy = 40 + 30 * y / (1 + dist), 40 - 30 * z / (1 + dist)
        seen = i % 5 != 1
        blob = ((xx - cx) ** 2 + (yy - cy) ** 2 < r * r).astype(np.float32)
        if hide_unseen and not seen:
            blob[:] = 0.0
        ev = np.clip(blob * 0.5 + rng.normal(0, 0.02, (80, 80)), -1, 1)
        rgb = np.clip(np.stack([blob, blob * 0.5, -blob]) + rng.normal(0, 0.02, (3, 80, 80)), -1, 1)
        ball = {'ball_visible': seen, 'ball_uv': (4 * cx + 1.5, 4 * cy + 1.5),
                'ball_radius': 4 * r} if seen else {}
        yield Window(events=ev, rgb=None if i == 3 else rgb, target=(y, z, ttc), distance=dist,
                     window=100 + i, t_end_ns=(100 + i + 1) * 20_000_000, visible=seen, **ball)


def make_cache(folder, splits=('train', 'train', 'train', 'val', 'test1', 'test2'), n=12,
               params=None, hide_unseen=False):
    recs = [Recording(name=f'throw_{i:03d}', path=folder.parent / f'bag_{i:03d}', split=s,
                      meta={'event_width': 320, 'event_height': 320})
            for i, s in enumerate(splits)]
    for i, r in enumerate(recs):
        r.path.mkdir(parents=True, exist_ok=True)
        (r.path / 'metadata.yaml').write_text(f'seed: {i}\n')

    def source(rec, _params):
        return synthetic_windows(int(rec.name.split('_')[1]), n, hide_unseen)

    folder = build_cache(recs, folder, params or BuildParams(), source=source, progress=False)[0]
    return folder, recs, source
