"""Per-window cost of the refinement of a detection on the window's events
(eva_ros.track.refine), and of keeping the events for it, one thread.

The windows: the bundled bags (bags/throw_*), through the node's input side with
``keep_events`` (EventInput: packets decoded to events, binned from them), the shipped
events-only detector (its int8 graph, as ``predictor --model track-evs`` loads it)
giving the coarse detection. Timed, side by side in one run: the input side over the
same packets without and with ``keep_events`` (the cost of keeping), and refine() on
every window with a detection. Prints median, p99 and mean per window. Target, with the
tracker's own step (bench_tracker.py, <= 0.2 ms): the refinement within the detector's
budget of 1 ms per window.

    .venv/bin/python bench/bench_refine.py [BAG ...]
"""

import os

for var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[var] = '1'

import argparse  # noqa: E402
import glob  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from eva_ros.bag.reader import Bag  # noqa: E402
from eva_ros.runtime.engine import PredictorConfig, load_model  # noqa: E402
from eva_ros.stream.cdr import read_event_packet  # noqa: E402
from eva_ros.stream.input import EventInput, InputParams  # noqa: E402
from eva_ros.topics import EVENTS  # noqa: E402
from eva_ros.track.refine import refine  # noqa: E402
from eva_ros.track.tracker import BallDetection  # noqa: E402

REPEATS = 5


def _packets(path):
    with Bag(path) as bag:
        return [read_event_packet(r.data) for r in bag.records([EVENTS.name])]


def _run(packets, cfg, keep):
    inp = EventInput(cfg, params=InputParams(keep_events=keep, max_wait_ns=10**12))
    t0 = time.perf_counter_ns()
    out = []
    for p in packets:
        out += inp.push_packet(p.stamp_ns, p.seq, p.width, p.height, p.encoding, p.time_base,
                               p.is_bigendian, p.events)
    out += inp.flush()
    return (time.perf_counter_ns() - t0) / max(len(out), 1) / 1e6, out


def _stats(ms):
    ms = np.asarray(ms)
    return f'median {np.median(ms):.3f} ms, p99 {np.percentile(ms, 99):.3f} ms, ' \
        f'mean {ms.mean():.3f} ms'


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('bags', nargs='*', help='bags (default: bags/throw_*)')
    args = parser.parse_args(argv)
    bags = args.bags or sorted(glob.glob('bags/throw_*'))
    model = load_model(PredictorConfig(model='track-evs').validate())
    from eva_ros.runtime.engine import input_configs

    cfg, _ = input_configs(model.config)
    plain, kept, refine_ms, found, tried = [], [], [], 0, 0
    for path in bags:
        packets = _packets(path)
        _run(packets, cfg, False), _run(packets, cfg, True)  # warm: kernels loaded
        for _ in range(REPEATS):  # interleaved: the same machine state for both
            plain.append(_run(packets, cfg, False)[0])
            ms, windows = _run(packets, cfg, True)
            kept.append(ms)
        for w in windows:
            out = model.predict(events=w.frame, rgb=None)
            if out[0] < 0.5:
                continue
            det = BallDetection(*(float(v) for v in out[1:7]))
            for _ in range(REPEATS):
                t0 = time.perf_counter_ns()
                res = refine(w.events, det, 320, 320)
                refine_ms.append((time.perf_counter_ns() - t0) / 1e6)
            tried += 1
            found += res is not None
    print(f'{len(bags)} bags, {tried} windows with a detection ({found} refined), one thread')
    print(f'input side per window, plain:        {_stats(plain)}')
    print(f'input side per window, keep_events:  {_stats(kept)}  '
          f'({np.median(kept) / np.median(plain):.2f}x plain, median)')
    print(f'refine() per detected window:        {_stats(refine_ms)}')
    extra = np.median(kept) - np.median(plain) + np.median(refine_ms)
    print(f'added per detected window (median keep + refine): {extra:.3f} ms')
    return 0


if __name__ == '__main__':
    sys.exit(main())
