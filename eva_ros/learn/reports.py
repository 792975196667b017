"""Errors vs cost of compressed models: the paper's "error vs OPs" table and figure.

    python -m eva_ros.learn.reports --data CACHE --model float=evs.pt \\
        --model lsq+:4=evs_q4.pt ... [--split test1] [--out-dir docs] [--name compression]

For each checkpoint: its compression (and whether the first and last layers stayed at
8 bits), parameters, memory at real bit widths, OPs (:mod:`eva_ros.models.cost`), and
the mean position error (mm) and mean |TTC error| (ms) on the split, over all windows
and beyond 0.5 m. Writes ``NAME.md`` (table), ``NAME.csv`` and ``NAME.png`` (position
and time error vs OPs, log scale).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from eva_ros.errors import ConfigError, EvaError, user_error

COLUMNS = ('model', 'compression', 'first_last', 'params', 'memory_kb', 'mops', 'pos_mm',
           'ttc_ms', 'pos_mm_0.5+', 'ttc_ms_0.5+', 'n')


def report_rows(cache_dir: str, split: str, models: list[tuple[str, str]],
                log=print) -> list[dict]:
    """One row (see :data:`COLUMNS`) per (label, checkpoint path).

    Raises:
        ConfigError: no models, an empty split, or a ball detector.
        ModelLoadError: a checkpoint that cannot be loaded.
    """
    from eva_ros.learn.dataset import Cache
    from eva_ros.learn.evaluate import common_rows, errors, model_predictions
    from eva_ros.models.backend import load_backend
    from eva_ros.models.checkpoint import load_checkpoint
    from eva_ros.models.cost import model_cost
    from eva_ros.models.nets import example_inputs
    from eva_ros.models.spec import FIRST_LAST_BITS, parse_compression

    if not models:
        raise ConfigError('nothing to report: give --model NAME=CHECKPOINT')
    cache = Cache(cache_dir)
    rows_out = []
    for label, path in models:
        ckpt = load_checkpoint(path)
        if ckpt.config.task != 'regress':
            raise ConfigError(f'model {label!r} ({ckpt.config.name}) is a ball detector, not a '
                              'collision predictor: score it with eva_ros evaluate (detector + '
                              'tracker)')
        spec = parse_compression(getattr(ckpt.config, 'compression', ''))
        cost = model_cost(ckpt.build(), example_inputs(ckpt.config), label)
        with load_backend(path, 'onnxruntime', threads=1) as pred:
            rows = common_rows(cache, split, [ckpt.config.windows_stacked])
            if len(rows) == 0:
                raise ConfigError(f'cache {cache_dir!r} has no {split!r} windows')
            out = model_predictions(pred, cache, rows)
        pos, ttc = errors(out, np.asarray(cache.targets[rows], np.float64))
        far = np.asarray(cache.distance[rows]) >= 0.5
        first_last = ('float' if spec is None else f'{FIRST_LAST_BITS} bit'
                      if spec.keep_first_last and spec.bits < FIRST_LAST_BITS else
                      f'{spec.bits} bit')
        rows_out.append({
            'model': label, 'compression': str(spec) if spec else 'float',
            'first_last': first_last, 'params': cost.params,
            'memory_kb': cost.memory_bytes / 1e3, 'mops': cost.ops / 1e6,
            'pos_mm': 1e3 * pos.mean(), 'ttc_ms': 1e3 * ttc.mean(),
            'pos_mm_0.5+': 1e3 * pos[far].mean() if far.any() else math.nan,
            'ttc_ms_0.5+': 1e3 * ttc[far].mean() if far.any() else math.nan, 'n': len(rows)})
        log(f'{label}: {rows_out[-1]["pos_mm"]:.1f} mm, {rows_out[-1]["ttc_ms"]:.1f} ms at '
            f'{cost.ops / 1e6:.2f} M OPs')
    return rows_out


def markdown(rows: list[dict], split: str) -> str:
    head = ('| model | compression | first/last layer | params | memory (kB) | OPs (M) | '
            'position (mm) | time (ms) | position 0.5 m+ (mm) | time 0.5 m+ (ms) |')
    lines = [f'Mean errors on `{split}` vs cost (OPs = BOPs/64 + INT4/8 + INT8/4 + FLOPs).',
             '', head, '|' + '---|' * 10]
    for r in rows:
        lines.append(f'| {r["model"]} | {r["compression"]} | {r["first_last"]} | '
                     f'{r["params"]:,} | {r["memory_kb"]:.1f} | {r["mops"]:.2f} | '
                     f'{r["pos_mm"]:.1f} | {r["ttc_ms"]:.1f} | {r["pos_mm_0.5+"]:.1f} | '
                     f'{r["ttc_ms_0.5+"]:.1f} |')
    return '\n'.join(lines) + '\n'


def spread(values, gap: float) -> list[float]:
    """Label heights for points at ``values`` (one column), each at least ``gap`` from the
    next, moved as little as the gap allows: pushed apart from the lowest up, then the
    column shifted back by its mean displacement. Same order as ``values``."""
    order = sorted(range(len(values)), key=lambda i: values[i])
    placed: list[float] = []
    for i in order:
        placed.append(values[i] if not placed else max(values[i], placed[-1] + gap))
    shift = sum(p - values[i] for p, i in zip(placed, order)) / max(len(order), 1)
    out = [0.0] * len(values)
    for p, i in zip(placed, order):
        out[i] = p - shift
    return out


def plot(rows: list[dict], path: Path, split: str):
    """Position and time error vs OPs (log x), one labelled point per model; labels of
    models with the same OPs are spread so that they do not overlap."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, unit in ((axes[0], 'pos_mm', 'position error (mm)'),
                          (axes[1], 'ttc_ms', 'time error (ms)')):
        for r in rows:
            ax.scatter(r['mops'], r[key], color='C1' if r['compression'] == 'float' else 'C0')
        ax.set_xscale('log')
        ax.set_xlabel('OPs (M)')
        ax.set_ylabel(f'mean {unit}')
        ax.grid(True, which='both', alpha=0.3)
        ax.autoscale_view()
        to_pt = 72.0 / fig.dpi  # display pixels -> points
        columns: dict[float, list[dict]] = {}
        for r in rows:
            columns.setdefault(round(r['mops'], 6), []).append(r)
        for column in columns.values():
            y = [ax.transData.transform((r['mops'], r[key]))[1] * to_pt for r in column]
            for r, y0, y1 in zip(column, y, spread(y, gap=9.0)):
                ax.annotate(r['model'], (r['mops'], r[key]), fontsize=8,
                            xytext=(6, y1 - y0 - 3), textcoords='offset points',
                            arrowprops={'arrowstyle': '-', 'lw': 0.4, 'color': '0.5'}
                            if abs(y1 - y0) > 4 else None)
    fig.suptitle(f'EVS model: error vs cost on {split}')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    from eva_ros.learn.evaluate import model_arg

    parser = argparse.ArgumentParser(prog='python -m eva_ros.learn.reports',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--data', required=True, help='dataset cache folder')
    parser.add_argument('--split', default='test1')
    parser.add_argument('--model', action='append', default=[], type=model_arg,
                        metavar='NAME=CHECKPOINT', help='a checkpoint (.pt); repeatable')
    parser.add_argument('--out-dir', default='docs')
    parser.add_argument('--name', default='compression')
    args = parser.parse_args(argv)
    try:
        rows = report_rows(args.data, args.split, args.model)
        out = Path(args.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / f'{args.name}.md').write_text(markdown(rows, args.split))
        with (out / f'{args.name}.csv').open('w', newline='') as f:
            writer = csv.DictWriter(f, COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        plot(rows, out / f'{args.name}.png', args.split)
        print(f'wrote {out / args.name}.md, .csv, .png')
    except EvaError as exc:
        return user_error('eva_ros compress report', exc)
    return 0


if __name__ == '__main__':
    sys.exit(main())
