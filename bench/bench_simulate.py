"""Seconds to simulate one 2-s throw at full resolution on one core, bag included.

The throw: the longest flight of 40 sampled 'inside' throws, recorded for 2.0 s (events
320 x 320, RGB 640 x 480 rgb8 at 50 fps, Vicon 200 Hz, mcap with zstd). Then the mean
over 6 sampled recordings of every category, per second of recording. numba kernels are
compiled (or loaded from cache) by a warm-up run on a shorter recording first. One
thread, pinned to one core.
"""

import os

for var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS', 'NUMBA_NUM_THREADS'):
    os.environ[var] = '1'

import dataclasses  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from eva_ros.sim import bagio, scene  # noqa: E402
from eva_ros.sim.evsim import EventSimulator  # noqa: E402
from eva_ros.sim.recording import ball_trajectory, simulate  # noqa: E402
from eva_ros.sim.rgbsim import render_frames  # noqa: E402
from eva_ros.sim.scenario import SimConfig, sample_scenario  # noqa: E402

DURATION = 2.0


def two_second_throw():
    """The longest of 40 'inside' throws, the hand holding the ball still for longer so
    that the recording lasts 2.0 s (ABCD flights last at most ~1.3 s)."""
    longest = max(
        (sample_scenario(seed, 'inside', SimConfig()) for seed in range(40)),
        key=lambda sc: sc.throw.flight_time,
    )
    extra = DURATION - longest.duration
    throw = dataclasses.replace(longest.throw, t_hold=longest.throw.t_hold + extra)
    return dataclasses.replace(longest, throw=throw, t_end=longest.t_end + extra)


def main() -> int:
    if hasattr(os, 'sched_setaffinity'):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    warm = sample_scenario(0, 'inside', SimConfig(max_duration=0.3))
    with tempfile.TemporaryDirectory() as tmp:
        bagio.write_bag(simulate(warm), Path(tmp) / 'warm')
        sc = two_second_throw()
        t0 = time.perf_counter()
        traj, contact = ball_trajectory(sc)
        bg, vig = scene.background(sc, sc.event_camera, grey=True)
        t1 = time.perf_counter()
        arg = None if contact is None else (contact.t, contact.speed)
        events, stats = EventSimulator(sc, bg, vig).run(traj, arg)
        t2 = time.perf_counter()
        frames = render_frames(sc, traj, arg)
        t3 = time.perf_counter()
        rec = simulate(sc)  # the same again, then written (what `eva_ros simulate` does)
        t4 = time.perf_counter()
        path = bagio.write_bag(rec, Path(tmp) / 'throw')
        t5 = time.perf_counter()
        size = sum(f.stat().st_size for f in path.iterdir())
    total = (t1 - t0) + (t2 - t1) + (t3 - t2) + (t5 - t4)
    print(f'2-s throw (seed {sc.seed}), {events.size} events, {len(frames)} frames, '
          f'{size / 1e6:.0f} MB bag')  # fmt: skip
    print(f'  scene + physics   {t1 - t0:6.2f} s')
    print(f'  events            {t2 - t1:6.2f} s  ({stats.pixel_updates / 1e6:.1f} M pixel '
          f'updates, {stats.ball_jobs} ball steps)')  # fmt: skip
    print(f'  rgb               {t3 - t2:6.2f} s')
    print(f'  bag (evt3+mcap)   {t5 - t4:6.2f} s')
    print(f'simulate_2s_throw_seconds {total:.2f} (one core; target < 20)')
    print(f'  (full simulate() call: {t4 - t3:.2f} s)')
    spent = recorded = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(6):
            sc = sample_scenario(100 + i, ('inside', 'outside', 'miss')[i % 3], SimConfig())
            t = time.perf_counter()
            bagio.write_bag(simulate(sc), Path(tmp) / f'b{i}')
            spent += time.perf_counter() - t
            recorded += sc.duration
    print(f'6 sampled recordings: {recorded:.1f} s recorded in {spent:.1f} s '
          f'= {2 * spent / recorded:.2f} s per 2 s')  # fmt: skip
    return 0


if __name__ == '__main__':
    sys.exit(main())
