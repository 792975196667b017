"""Benchmark: the inference runtimes side by side on the shipped graphs, one thread, batch 1.

    .venv/bin/python bench/bench_inference.py [--models evs evs-int8 fusion fusion-int8]
                                              [--rounds 10] [--per-round 50]

For each graph (EVS and Fusion, float and int8): ONNX Runtime, OpenVINO at the CPU's
default precision (bf16 where the CPU has AMX or AVX-512 BF16), OpenVINO at f32, and
torch eager (float models only: the int8 graphs exist only as ONNX), each through the
predictor's own path (:func:`eva_ros.models.backend.load_backend`, ``predict`` on one
window like a real one), interleaved in rounds in one process so that load from other
processes hits all alike. Printed: median and p99 ms a call, the speed-up over ONNX
Runtime (its median over the other's), the load time (ONNX Runtime's session, OpenVINO's
compilation, torch's checkpoint), and what ``backend 'auto'`` picks and why.

Then the same calls as the node makes them, at 50 Hz (``--paced`` calls each, 19 ms of
sleep before each): on a machine idle between windows a call finds the graph's weights
and code out of the caches, and takes several times its back-to-back time; and
pre-warmed, with a call of its own 2 ms before each (the predictor's ``prewarm_ms``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from eva_ros.models.backend import load_backend, openvino_available, probe_window
from eva_ros.runtime.engine import resolve_model

MODELS = ('evs', 'evs-int8', 'fusion', 'fusion-int8')
RUNTIMES = ('onnxruntime', 'openvino', 'openvino-f32', 'torch')


def interleaved(fns: dict, rounds: int, per_round: int) -> dict[str, np.ndarray]:
    """Run each of ``fns`` ``per_round`` times in turn, ``rounds`` times, after 20 calls
    each of warm-up; the seconds of every call."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for fn in fns.values():
        for _ in range(20):
            fn()
    for _ in range(rounds):
        for name, fn in fns.items():
            for _ in range(per_round):
                t0 = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - t0)
    return {k: np.asarray(v) for k, v in times.items()}


def paced(fns: dict, calls: int, warm: dict | None = None, gap_s: float = 0.019,
          lead_s: float = 0.002) -> dict[str, np.ndarray]:
    """As in the node at 50 Hz: each call after ``gap_s`` of sleep, the runtimes in turn;
    with ``warm``, its function runs ``lead_s`` before each timed call (the predictor's
    pre-warm, ``prewarm_ms``). The seconds of every timed call."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(calls):
        for name, fn in fns.items():
            if warm is None:
                time.sleep(gap_s)
            else:
                time.sleep(gap_s - lead_s)
                warm[name]()
                time.sleep(lead_s)
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: np.asarray(v) for k, v in times.items()}


def cpu_flags() -> str:
    """The CPU's model name and its bf16 / AMX / int8 instruction flags (Linux)."""
    try:
        text = Path('/proc/cpuinfo').read_text()
    except OSError:
        return 'unknown CPU'
    fields = dict(line.split(':', 1) for line in text.splitlines() if ':' in line)
    flags = set(fields.get('flags\t\t', '').split())
    wanted = ('avx512_bf16', 'amx_bf16', 'amx_int8', 'avx512_vnni', 'avx_vnni')
    name = fields.get('model name\t', 'unknown CPU').strip()
    return f'{name}; {" ".join(f for f in wanted if f in flags) or "no bf16 or AMX flags"}'


def versions() -> str:
    import onnxruntime
    import torch

    out = [f'onnxruntime {onnxruntime.__version__}', f'torch {torch.__version__}']
    if openvino_available():
        import openvino

        out.insert(1, f'openvino {openvino.__version__}')
    return ', '.join(out)


def bench_model(name: str, args) -> list[str]:
    """Print the table of one shipped graph; return the rows for the summary."""
    path = resolve_model(name)
    checkpoint = path.with_suffix('.pt') if path.suffix == '.onnx' else path
    runtimes = [r for r in RUNTIMES if (r != 'torch' or checkpoint.exists())
                and (not r.startswith('openvino') or openvino_available())]
    preds, load_s = {}, {}
    for runtime in runtimes:
        target = checkpoint if runtime == 'torch' else path.with_suffix('.onnx')
        t0 = time.perf_counter()
        preds[runtime] = load_backend(target, runtime, threads=1)
        load_s[runtime] = time.perf_counter() - t0
    window = probe_window(preds[runtimes[0]].config)
    fns = {r: (lambda p=p: p.predict(**window)) for r, p in preds.items()}
    times = interleaved(fns, args.rounds, args.per_round)
    at_50hz = paced(fns, args.paced) if args.paced else {}
    warmed = paced(fns, args.paced, {r: p.warm for r, p in preds.items()}) if args.paced else {}
    base = float(np.median(times['onnxruntime']))
    print(f'\n{name} ({path.name})')
    print(f'  {"runtime":<16} {"median":>9} {"p99":>9} {"vs ONNX Runtime":>16} {"load":>9}'
          + (f' {"50 Hz":>9} {"pre-warmed":>11}' if args.paced else ''))
    rows = []
    for runtime, t in times.items():
        med, p99 = float(np.median(t)), float(np.percentile(t, 99))
        label = preds[runtime].backend
        pace = ''
        if args.paced:
            paced_ms, warmed_ms = (float(np.median(d[runtime])) * 1e3 for d in (at_50hz, warmed))
            pace = f' {paced_ms:6.3f} ms {warmed_ms:8.3f} ms'

        print(f'  {label:<16} {med * 1e3:6.3f} ms {p99 * 1e3:6.3f} ms {base / med:15.2f}x '
              f'{load_s[runtime] * 1e3:6.0f} ms{pace}')
        rows.append(f'{name:<12} {label:<16} {med * 1e3:6.3f} {p99 * 1e3:6.3f} '
                    f'{base / med:6.2f}x' + pace)
    for p in preds.values():
        p.close()
    t0 = time.perf_counter()
    with load_backend(path.with_suffix('.onnx'), 'auto', threads=1) as auto:
        print(f'  auto ({(time.perf_counter() - t0) * 1e3:.0f} ms to load, probe included): '
              f'{auto.chosen}')
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--models', nargs='+', default=list(MODELS), choices=MODELS)
    parser.add_argument('--rounds', type=int, default=10)
    parser.add_argument('--per-round', type=int, default=50)
    parser.add_argument('--paced', type=int, default=50, metavar='N',
                        help='calls per runtime at 50 Hz (19 ms of sleep before each), plain '
                        'and pre-warmed 2 ms before; 0 = none')
    args = parser.parse_args(argv)
    print(f'{cpu_flags()}\n{versions()}; one thread, batch 1, the predictor path '
          '(load_backend + predict); times a call')
    if not openvino_available():
        print('openvino is not installed: ONNX Runtime and torch only (pip install openvino)')
    rows = [row for name in args.models for row in bench_model(name, args)]
    print(f'\nsummary: {"model":<12} {"runtime":<16} median   p99 (ms)  speed-up vs ONNX Runtime'
          + ('   50 Hz   pre-warmed (medians, ms)' if args.paced else ''))
    for row in rows:
        print(f'         {row}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
