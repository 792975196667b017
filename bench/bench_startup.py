"""Start time and memory of the predictor node for one model, and whether it imported torch.

    .venv/bin/python bench/bench_startup.py [--model evs-int8] [--runs 5] [--tree PATH]

Starts ``python -m eva_ros.nodes.predictor --model MODEL`` ``--runs`` times, one after
the other (own ROS domain, discovery on localhost, no sensor publishing), and measures
for each run, at the node's ``model ... from ...`` line (logged once the model is
loaded, warmed up and the subscriptions made: the node is ready):

- the time from just before the process is started to that line (s);
- the resident memory then (VmRSS of /proc/PID/status, MB) and its peak so far (VmHWM);
- whether torch was imported: libtorch mapped into the process (/proc/PID/maps).

``--tree PATH`` runs the eva_ros of another checkout instead (``PYTHONPATH=PATH``, which
comes before the venv's editable install), e.g. a ``git worktree`` of an older commit,
to compare before and after on the same machine. Figures depend on the machine and its
load: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
READY = re.compile(r'\]: model (\S+) \((\w+), .*? from (\S+?);')  # the node's ready line


@dataclass(frozen=True)
class Run:
    ready_s: float  # process start to the ready line (s)
    rss_mb: float  # VmRSS at the ready line (MB)
    peak_mb: float  # VmHWM at the ready line (MB)
    torch: bool  # libtorch mapped into the process
    model: str  # e.g. 'evs-50Hz (onnxruntime) from .../evs.int8.onnx'


def _status_mb(pid: int, key: str) -> float:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith(key + ':'):
            return int(line.split()[1]) / 1024  # kB
    raise RuntimeError(f'no {key} in /proc/{pid}/status')


def _has_torch(pid: int) -> bool:
    return any('libtorch' in line for line in Path(f'/proc/{pid}/maps').read_text().splitlines())


def start_once(model: str, tree: Path, env: dict[str, str], timeout: float) -> Run:
    """One predictor process of the checkout ``tree``: measured at its ready line, then
    stopped with Ctrl-C."""
    ready = threading.Event()
    found: list[Run] = []
    lines: list[str] = []
    t0 = time.perf_counter()
    # cwd: python -m puts it first on sys.path, so it picks the checkout
    proc = subprocess.Popen([sys.executable, '-m', 'eva_ros.nodes.predictor', '--model', model],
                            cwd=tree, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            m = READY.search(line)
            if m and not ready.is_set():
                elapsed = time.perf_counter() - t0
                found.append(Run(elapsed, _status_mb(proc.pid, 'VmRSS'),
                                 _status_mb(proc.pid, 'VmHWM'), _has_torch(proc.pid),
                                 f'{m.group(1)} ({m.group(2)}) from {m.group(3)}'))
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        if not ready.wait(timeout):
            raise RuntimeError(f'no ready line from the predictor in {timeout:g} s:\n'
                               + ''.join(lines[-20:]))
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        reader.join(timeout=5)
    return found[0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--model', default='evs-int8',
                        help='shipped model name or model file (default %(default)s)')
    parser.add_argument('--runs', type=int, default=5)
    parser.add_argument('--tree', help='run the eva_ros of this checkout (PYTHONPATH)')
    parser.add_argument('--timeout', type=float, default=120.0, help='per run (s)')
    args = parser.parse_args(argv)
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randrange(1, 230)))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    tree = Path(args.tree).resolve() if args.tree else ROOT
    if args.tree:
        env['PYTHONPATH'] = os.pathsep.join([str(tree), *filter(None, [env.get('PYTHONPATH')])])
    print(f'predictor --model {args.model}, eva_ros of {tree}; load average '
          f'{" ".join(f"{x:.2f}" for x in os.getloadavg())}, {os.cpu_count()} CPUs')
    runs = []
    for i in range(args.runs):
        run = start_once(args.model, tree, env, args.timeout)
        runs.append(run)
        print(f'run {i + 1}: ready after {run.ready_s:5.2f} s, RSS {run.rss_mb:6.1f} MB '
              f'(peak {run.peak_mb:6.1f} MB), torch imported: {"yes" if run.torch else "no"}, '
              f'{run.model}')
    ready = [r.ready_s for r in runs]
    rss = [r.rss_mb for r in runs]
    print(f'median of {len(runs)}: ready after {statistics.median(ready):.2f} s '
          f'(min {min(ready):.2f}, max {max(ready):.2f}), RSS {statistics.median(rss):.1f} MB '
          f'(peak {statistics.median(r.peak_mb for r in runs):.1f} MB), torch imported: '
          f'{"yes" if any(r.torch for r in runs) else "no"}')
    print(f'load average {" ".join(f"{x:.2f}" for x in os.getloadavg())}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
