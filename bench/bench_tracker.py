"""Per-window cost of the ball tracker: one BallTracker.step (predict, gated update,
collision prediction with its covariance through 15 sigma points), one thread.

The windows: 200 seeded throws from 2-4 m aimed within 0.5 m of the drone centre
(0.35-0.8 s of flight, drag of the simulator's ball), 20 ms windows from release to
0.1 s past the plane, detections with 1 px / 0.5 px noise while the ball is whole in
the image, each with its image velocity (5 px/s of noise: the refinement's motion fit).
The detections are made first; only the steps are timed. Prints the median,
p99 and mean per window, split by what the window needed. Target: <= 0.2 ms per window
(median) on one core.

    .venv/bin/python bench/bench_tracker.py [--throws N]
"""

import os

for var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[var] = '1'

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from eva_ros.track import (  # noqa: E402
    BallDetection,
    BallTracker,
    CameraModel,
    TrackerConfig,
    crossing,
    propagate,
)

TARGET_MS = 0.2
WINDOW_S = 0.02


def _throws(n: int, cam: CameraModel, config: TrackerConfig):
    """Per throw: window times and detections (None where the ball is not seen)."""
    rng = np.random.default_rng(0)
    rot_t, origin = cam.rotation().T, np.asarray(cam.position)
    out = []
    for _ in range(n):
        p0 = np.array([rng.uniform(2.0, 4.0), rng.uniform(-0.6, 0.6), rng.uniform(-0.4, 0.6)])
        ft = rng.uniform(0.35, 0.8)
        target = np.array([0.0, rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)])
        v0 = (target - p0) / ft + np.array([0.0, 0.0, 0.5 * config.gravity * ft])
        s = np.concatenate([p0, v0])[:, None]
        tc = float(crossing(s, config.drag_k, config.gravity, 8)[0, 0])
        seq = []
        for t in np.arange(0.0, tc + 0.1, WINDOW_S):
            state = propagate(s, float(t), config.drag_k, config.gravity, max_step=0.005)
            p, vel = state[:3, 0], state[3:, 0]
            x, y, z = rot_t @ (p - origin)
            dx, dy, dz = rot_t @ vel
            det = None
            if z > 0.05:
                r = 0.5 * (cam.fx + cam.fy) * config.ball_radius_m / z
                u, v = cam.fx * x / z + cam.cx, cam.fy * y / z + cam.cy
                # the image velocity, as the refinement measures it (5 px/s of noise)
                du, dv = cam.fx * (dx - x * dz / z) / z, cam.fy * (dy - y * dz / z) / z
                if r < 40 and r < u < cam.width - r and r < v < cam.height - r:
                    det = BallDetection(u + rng.normal(), v + rng.normal(),
                                        r + rng.normal(0.0, 0.5), 1.0, 1.0, 0.5,
                                        du + rng.normal(0.0, 5.0), dv + rng.normal(0.0, 5.0),
                                        5.0)
            seq.append((float(t), det))
        out.append(seq)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--throws', type=int, default=200)
    args = parser.parse_args(argv)
    if hasattr(os, 'sched_setaffinity'):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    cam, config = CameraModel(), TrackerConfig()
    throws = _throws(args.throws, cam, config)
    for seq in throws[:10]:  # warm-up
        tracker = BallTracker(config, cam)
        for t, det in seq:
            tracker.step(t, det)
    wall, cpu, kind = [], [], []
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    for seq in throws:
        tracker = BallTracker(config, cam)
        for t, det in seq:
            c0, t0 = cpu_clock(), clock()
            est = tracker.step(t, det)
            t1, c1 = clock(), cpu_clock()
            wall.append(t1 - t0)
            cpu.append(c1 - c0)
            kind.append(est.case or est.state)
    ms, cpu_ms = np.array(wall) / 1e6, np.array(cpu) / 1e6
    kinds = np.array(kind)
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'{ms.size} windows of {len(throws)} throws, one thread, load average {load:.1f} '
          f'on {os.cpu_count()} cores')
    print('  wall clock per window (CPU time of the thread in brackets: a shared machine\'s '
          'preemptions left out)')
    for name in ('crossing', 'closest', 'in_hand', 'no_ball'):
        sel = kinds == name
        if sel.any():
            print(f'  {name:9s} {sel.sum():5d} windows ({100 * sel.mean():4.1f} %): median '
                  f'{np.median(ms[sel]):.3f} ({np.median(cpu_ms[sel]):.3f}) ms, p99 '
                  f'{np.percentile(ms[sel], 99):.3f} ({np.percentile(cpu_ms[sel], 99):.3f}) ms')
    median, p99 = float(np.median(ms)), float(np.percentile(ms, 99))
    print(f'tracker_step_ms median {median:.3f} p99 {p99:.3f} mean {ms.mean():.3f}; CPU time '
          f'median {np.median(cpu_ms):.3f} p99 {np.percentile(cpu_ms, 99):.3f} '
          f'(target <= {TARGET_MS} ms median: {"met" if median <= TARGET_MS else "NOT met"})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
