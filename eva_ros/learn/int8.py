"""``eva_ros int8``: a checkpoint to an integer (int8) ONNX graph, calibrated on data.

    eva_ros int8 CKPT [-o OUT.onnx] [--calib CACHE_OR_NPY] [--frames 256]

The graph is made by :func:`eva_ros.models.int8.quantize_int8`; this module adds what
belongs to the learning stage: calibration on the training split of a dataset cache
(:class:`eva_ros.learn.dataset.Cache`), and the command. Without ``--calib`` an EVS
model is calibrated on synthetic frames of a moving ball; an RGB or fusion model needs
a cache (real camera frames: synthetic ones would calibrate the RGB ranges wrongly).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from eva_ros.errors import ConfigError, EvaError, user_error
from eva_ros.models.config import ModelConfig
from eva_ros.models.int8 import FORMATS, calibration_frames


def calibration_inputs(source: str | os.PathLike | None, cfg: ModelConfig, n: int = 256,
                       seed: int = 0, names: tuple[str, ...] | None = None,
                       ) -> tuple[dict[str, np.ndarray], str]:
    """({input name: (m, C, s, s) float32}, description) for calibration, m <= n: the
    model's inputs (``cfg.input_names``, or ``names``).

    ``source``: a dataset cache folder (its ``train`` split, ``n`` windows evenly
    spaced); for the events alone also an ``.npy`` file of frames or None (synthetic
    frames), as :func:`eva_ros.models.int8.calibration_frames`.

    Raises:
        ConfigError: unreadable source, wrong shape, an empty training split, or an RGB
            model without a cache.
    """
    names = tuple(cfg.input_names if names is None else names)
    path = None if source is None else Path(source)
    if path is not None and path.is_dir():
        from eva_ros.learn.dataset import Cache

        cache = Cache(path)
        idx = cache.samples('train', cfg.windows_stacked)
        if not len(idx):
            raise ConfigError(f'dataset cache {str(path)!r} has no train windows to calibrate on')
        pick = idx[np.linspace(0, len(idx) - 1, min(n, len(idx))).astype(np.int64)]
        batch = cache.gather(pick)
        return ({name: batch[name].astype(np.float32) for name in names},
                f'{len(pick)} train windows of {path.name}')
    if 'rgb' in names:
        raise ConfigError(f'{cfg.name} has an RGB input: calibrate it on a dataset cache '
                          f'(--calib CACHE), got {"no source" if path is None else str(path)!r}')
    frames, what = calibration_frames(path, cfg, n, seed)
    return {'events': frames}, what


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='eva_ros int8', description=__doc__.split('\n')[0])
    parser.add_argument('checkpoint', help='float or LSQ+ checkpoint (.pt): EVS, RGB or fusion')
    parser.add_argument('-o', '--out', help='ONNX file to write (default: CHECKPOINT.int8.onnx)')
    parser.add_argument('--calib', help='dataset cache folder, or for an EVS model .npy '
                        'frames (default: synthetic ball frames; RGB and fusion need a cache)')
    parser.add_argument('--frames', type=int, default=256, help='calibration frames')
    parser.add_argument('--format', default='qdq', choices=FORMATS)
    parser.add_argument('--all-int8', action='store_true',
                        help='quantize the first block and the output layer too')
    args = parser.parse_args(argv)
    try:
        from eva_ros.models.checkpoint import load_checkpoint
        from eva_ros.models.export import export_bytes, write_atomic
        from eva_ros.models.int8 import compare_outputs, float_checkpoint, quantize_int8

        if args.frames < 1:
            raise ConfigError(f'--frames must be >= 1, got {args.frames}')
        ckpt = load_checkpoint(args.checkpoint)
        frames, what = calibration_inputs(args.calib, ckpt.config, args.frames)
        data = quantize_int8(ckpt, frames, fmt=args.format, first_last_float=not args.all_int8,
                             description=what)
        out = Path(args.out) if args.out else Path(args.checkpoint).with_suffix('.int8.onnx')
        write_atomic(data, out)
        diff = compare_outputs(export_bytes(float_checkpoint(ckpt)), data, frames)
        if ckpt.config.task == 'detect':  # outputs in px (and a probability)
            versus = ', '.join(f'{name} {diff[f"max_{i}"]:.3g}'
                               for i, name in enumerate(ckpt.config.outputs))
            versus = f'max |int8 - float|: {versus}'
        else:
            versus = (f'max |dy,dz| {diff["max_yz_m"] * 1e3:.1f} mm, '
                      f'max |dttc| {diff["max_ttc_s"] * 1e3:.1f} ms')
        print(f'wrote {out} ({out.stat().st_size / 1e3:.0f} kB, calibrated on {what}); '
              f'vs float: {versus}')
    except EvaError as exc:
        return user_error('eva_ros int8', exc)
    return 0


if __name__ == '__main__':
    sys.exit(main())
