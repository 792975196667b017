"""Benchmark: int8 vs float inference (ONNX Runtime, batch 1, one thread) of the EVS or
fusion model, and a bit-packed XNOR-popcount convolution vs the float convolution of the
same layer.

    .venv/bin/python bench/bench_int8.py [--checkpoint EVS_OR_FUSION.pt] [--calib CACHE]
                                         [--eval CACHE] [--no-xnor]

Both models run through the predictor's own path (:func:`eva_ros.models.backend.
load_backend` on an .onnx file, ``predict`` on one frame), interleaved in rounds in the
same process so that load from other processes hits both alike. Without a checkpoint
the float EVS network is randomly initialised (timings do not depend on the weights;
errors do). ``--eval CACHE`` adds the test1 position and time errors of both models. A
fusion checkpoint needs ``--calib CACHE`` (real camera frames for the RGB ranges).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from eva_ros.learn.int8 import calibration_inputs
from eva_ros.models import int8
from eva_ros.models.compress import xnor
from eva_ros.models.export import write_atomic


def _once(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def interleaved(fns: dict, rounds: int = 20, per_round: int = 50) -> dict[str, np.ndarray]:
    """Run each of ``fns`` ``per_round`` times in turn, ``rounds`` times; per-call times."""
    times = {k: [] for k in fns}
    for fn in fns.values():  # warm-up
        for _ in range(20):
            fn()
    for _ in range(rounds):
        for name, fn in fns.items():
            times[name] += [_once(fn) for _ in range(per_round)]
    return {k: np.asarray(v) for k, v in times.items()}


def fmt(t: np.ndarray) -> str:
    return f'median {np.median(t) * 1e3:6.3f} ms  p10 {np.percentile(t, 10) * 1e3:6.3f} ms'


def load_or_random(path: str | None):
    import torch

    from eva_ros.models.build import build_model
    from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
    from eva_ros.models.config import ModelConfig, TargetNorm

    if path:
        return load_checkpoint(path), path
    torch.manual_seed(0)
    cfg = ModelConfig()
    tmp = Path(tempfile.mkdtemp(prefix='eva_bench_')) / 'evs_random.pt'
    save_checkpoint(tmp, build_model(cfg).eval(), cfg, TargetNorm())
    return load_checkpoint(tmp), 'randomly initialised EVS network'


def errors(pred, cache_dir: str, split: str = 'test1') -> tuple[float, float, int]:
    """Mean position error (m) and mean |TTC error| (s) of ``pred`` on ``split``."""
    from eva_ros.learn.dataset import Cache

    cache = Cache(cache_dir)
    idx = cache.samples(split, pred.config.windows_stacked)
    pos, ttc = [], []
    for start in range(0, len(idx), 256):
        batch = cache.gather(idx[start:start + 256])
        out = pred.predict_batch(**{n: batch[n] for n in pred.config.input_names})
        err = out - batch['targets']
        pos.append(np.linalg.norm(err[:, :2], axis=1))
        ttc.append(np.abs(err[:, 2]))
    return float(np.concatenate(pos).mean()), float(np.concatenate(ttc).mean()), len(idx)


def bench_models(args):
    import onnxruntime as ort

    from eva_ros.models.backend import load_backend
    from eva_ros.models.export import export_onnx

    ckpt, what = load_or_random(args.checkpoint)
    frames, calib = calibration_inputs(args.calib, ckpt.config, args.frames)
    print(f'model: {what}; calibration: {calib}')
    print(f'onnxruntime {ort.__version__}, one intra-op thread, batch 1, predictor path '
          '(load_backend + predict)')
    tmp = Path(tempfile.mkdtemp(prefix='eva_bench_'))
    paths = {'float': export_onnx(int8.float_checkpoint(ckpt), tmp / 'float.onnx')}
    tries = {
        'int8 QDQ, all layers': dict(first_last_float=False, depthwise_pools=False),
        'int8 QDQ, pools as depthwise conv': dict(first_last_float=False),
        'int8 QDQ, first block + output float, pools as dw conv (default)': {},
        'int8 QOperator, same': dict(fmt='qoperator'),
    }
    for name, kw in tries.items():
        p = tmp / f'int8_{len(paths)}.onnx'
        write_atomic(int8.quantize_int8(ckpt, frames, description=calib, **kw), p)
        paths[name] = p
    preds = {name: load_backend(p, 'onnxruntime', threads=1) for name, p in paths.items()}
    mid = len(next(iter(frames.values()))) // 2
    one = {n: v[mid] for n, v in frames.items()}
    times = interleaved({name: (lambda p=p: p.predict(**one)) for name, p in preds.items()},
                        rounds=args.rounds)
    base = np.median(times['float'])
    print(f'\n{"":<66} {"latency":<36} speed-up')
    for name, t in times.items():
        print(f'{name:<66} {fmt(t)}  x{base / np.median(t):.2f}')
    ref = preds['float'].predict_batch(**frames)
    print('\nint8 vs float on the calibration frames (max |diff|):')
    for name, p in preds.items():
        if name != 'float':
            d = np.abs(p.predict_batch(**frames) - ref)
            print(f'  {name:<64} y,z {d[:, :2].max() * 1e3:6.2f} mm  ttc {d[:, 2].max() * 1e3:6.2f}'
                  ' ms')
    if args.eval:
        print('\ntest1 errors (mean position error, mean |TTC error|):')
        for name, p in preds.items():
            pos, tt, n = errors(p, args.eval)
            print(f'  {name:<64} {pos * 1e3:7.1f} mm  {tt * 1e3:6.1f} ms  ({n} samples)')
    for p in preds.values():
        p.close()


def bench_xnor(args):
    """The largest binary layer of the EVS model: conv 3, 56 -> 64 channels, 37x37 in."""
    import onnxruntime as ort
    import torch
    from onnx import TensorProto, helper, numpy_helper

    c, o, s = 56, 64, 37
    rng = np.random.default_rng(0)
    x = rng.standard_normal((c, s, s)).astype(np.float32)
    w = rng.standard_normal((o, c, 3, 3)).astype(np.float32)
    torch.set_num_threads(1)
    tx, tw = torch.from_numpy(x)[None], torch.from_numpy(w)
    graph = helper.make_graph(
        [helper.make_node('Conv', ['x', 'w'], ['y'])], 'conv',
        [helper.make_tensor_value_info('x', TensorProto.FLOAT, [1, c, s, s])],
        [helper.make_tensor_value_info('y', TensorProto.FLOAT, [1, o, s - 2, s - 2])],
        [numpy_helper.from_array(w, 'w')])
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(
        helper.make_model(graph, opset_imports=[helper.make_opsetid('', 17)]).SerializeToString(),
        opts, providers=['CPUExecutionProvider'])
    feed = {'x': x[None]}
    packed_a, packed_w = xnor.pack_activations(x), xnor.pack_weights(w)
    out = np.empty((o, s - 2, s - 2), np.int32)
    got = xnor.xnor_conv2d(packed_a, packed_w, c, (3, 3), out)
    sx, sw = (torch.from_numpy(np.where(v >= 0, 1.0, -1.0).astype(np.float32)) for v in (x, w))
    exact = np.array_equal(got, torch.nn.functional.conv2d(sx[None], sw)[0].numpy())
    times = interleaved({
        'float conv, ONNX Runtime (MLAS)': lambda: sess.run(None, feed),
        'float conv, torch': lambda: torch.nn.functional.conv2d(tx, tw),
        'XNOR-popcount conv (numba, packed)': lambda: xnor.xnor_conv2d(packed_a, packed_w, c,
                                                                       (3, 3), out),
        'sign + bit-pack of the input': lambda: xnor.pack_activations(x, packed_a),
    }, rounds=args.rounds, per_round=20)
    macs = o * (s - 2) ** 2 * c * 9
    print(f'\nbinary layer: conv {c}->{o}, 3x3, {s}x{s} input, {macs / 1e6:.1f} M MACs, '
          f'one thread; XNOR result equals conv(sign x, sign w): {exact}')
    base = np.median(times['float conv, ONNX Runtime (MLAS)'])
    for name, t in times.items():
        rate = '' if name.startswith('sign') else f'{macs / np.median(t) / 1e9:7.1f} G(b)MAC/s'
        print(f'{name:<40} {fmt(t)}  {rate:>16}  x{base / np.median(t):.2f}')


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--checkpoint', help='float or LSQ+ EVS or fusion checkpoint '
                        '(default: random EVS)')
    parser.add_argument('--calib', help='dataset cache for calibration (default: synthetic)')
    parser.add_argument('--eval', help='dataset cache: also report test1 errors')
    parser.add_argument('--frames', type=int, default=128, help='calibration frames')
    parser.add_argument('--rounds', type=int, default=20)
    parser.add_argument('--no-xnor', action='store_true', help='skip the XNOR conv part')
    args = parser.parse_args()
    print('tried: ONNX Runtime static int8 (QDQ and QOperator, u8 activations x s8 '
          'per-channel weights, min-max calibration), with all layers int8, with '
          'AveragePool rewritten as depthwise conv, and with the first block and output '
          'layer in float; a numba XNOR-popcount kernel for the binary layers')
    bench_models(args)
    if not args.no_xnor:
        bench_xnor(args)
    return 0


if __name__ == '__main__':
    sys.exit(main())
