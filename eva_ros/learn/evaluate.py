"""``eva_ros evaluate``: the paper's table by true distance range, side by side.

For each model (checkpoint or ONNX file) and optionally the non-learning baseline
(:mod:`eva_ros.learn.baseline`), on the same windows of a test split of a dataset cache:

- position error = Euclidean norm of the 2-D collision-point error (y, z), in mm;
- time error = |TTC error|, in ms;

grouped by the true ball-to-collision-point distance, ranges 0.2-0.5, 0.5-1.0,
1.0-1.5, 1.5-2.0 and 2.0+ m (plus "all" from 0.2 m and "0.5+" m), with mean, median,
SD (sample, ddof = 1) and maximum absolute deviation (max |e - mean|) of each error.

Outputs in ``--out-dir`` (default ``docs``), named by ``--name`` (default
``eval_SPLIT``): ``NAME.md`` (Markdown tables; when some windows do not show the ball
to the event camera, also the mean errors over those that do), ``NAME.csv`` (one row
per subset, model and range), ``NAME_error_vs_distance.png`` (mean error and SD band
vs true distance), ``NAME_pred_vs_true.png`` and, when models of both 50 Hz and 25 Hz are given,
``NAME_framerate.png``. Models that stack two windows (25 Hz) need the previous
window of the same recording, so all entries are scored on the windows every entry
can see.

Example: ``eva_ros evaluate --data data/cache --split test1 --model EVS=evs.pt
--model RGB=rgb.pt --model Fusion=fusion.pt --baseline``
"""

from __future__ import annotations

import argparse
import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eva_ros.errors import ConfigError, EvaError, user_error

RANGES: tuple[tuple[float, float], ...] = ((0.2, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, 2.0),
                                           (2.0, math.inf))
SUMMARY_RANGES = (('all', 0.2, math.inf), ('0.5+', 0.5, math.inf))
STATS = ('mean', 'median', 'sd', 'maxdev')


def range_label(lo: float, hi: float) -> str:
    return f'{lo:.1f}+' if math.isinf(hi) else f'{lo:.1f}-{hi:.1f}'


def errors(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position error m, time error s) per sample from (N, 3) y, z, ttc arrays."""
    pred, true = np.asarray(pred, np.float64), np.asarray(true, np.float64)
    return np.linalg.norm(pred[:, :2] - true[:, :2], axis=1), np.abs(pred[:, 2] - true[:, 2])


def describe(x: np.ndarray) -> dict:
    """n, mean, median, sd (ddof 1), maxdev (max |x - mean|) of ``x``; NaN when empty."""
    x = np.asarray(x, np.float64)
    if len(x) == 0:
        return {'n': 0, **{k: math.nan for k in STATS}}
    mean = float(x.mean())
    return {'n': len(x), 'mean': mean, 'median': float(np.median(x)),
            'sd': float(x.std(ddof=1)) if len(x) > 1 else 0.0,
            'maxdev': float(np.abs(x - mean).max())}


def geometric_median(p: np.ndarray, iterations: int = 200) -> np.ndarray:
    """The point with the least summed distance to the rows of ``p`` (Weiszfeld)."""
    p = np.asarray(p, np.float64)
    m = np.median(p, axis=0)
    for _ in range(iterations):
        w = 1.0 / np.maximum(np.linalg.norm(p - m, axis=1), 1e-9)
        m = (p * w[:, None]).sum(0) / w.sum()
    return m


def visibility_bound(true: np.ndarray, visible: np.ndarray) -> tuple[float, float]:
    """A floor under the mean errors (m, s) of any one-window predictor on ``true`` (N, 3).

    A window whose ball the event camera does not see tells nothing of the throw, so it
    can only be answered with a constant. The predictor that is exact on every window
    showing the ball and answers the others with the best constant there is (chosen with
    these very labels: the geometric median of their collision points, the median of
    their TTC) has these mean errors over all N windows; no model does better.
    """
    true, visible = np.asarray(true, np.float64), np.asarray(visible, bool)
    hidden = true[~visible]
    if not len(hidden):  # every window shows the ball (or there are none)
        return 0.0, 0.0
    pos = np.linalg.norm(hidden[:, :2] - geometric_median(hidden[:, :2]), axis=1).sum()
    ttc = np.abs(hidden[:, 2] - np.median(hidden[:, 2])).sum()
    return float(pos / len(true)), float(ttc / len(true))


@dataclass
class Entry:
    """One column of the table: a model's (or the baseline's) predictions (N, 3)."""

    name: str
    pred: np.ndarray
    hz: float = 50.0
    kind: str = 'model'


def table_rows(entries: list[Entry], true: np.ndarray, distance: np.ndarray,
               mask: np.ndarray | None = None, subset: str = 'all') -> list[dict]:
    """One row per entry and range: n and the four statistics of both errors (mm, ms),
    over the windows where ``mask`` is True (default all), labelled ``subset``."""
    rows = []
    bins = [(range_label(lo, hi), lo, hi) for lo, hi in RANGES] + list(SUMMARY_RANGES)
    keep = np.ones(len(distance), bool) if mask is None else np.asarray(mask, bool)
    for e in entries:
        pos, tim = errors(e.pred, true)
        for label, lo, hi in bins:
            sel = (distance >= lo) & (distance < hi) & keep
            p, t = describe(1e3 * pos[sel]), describe(1e3 * tim[sel])
            rows.append({'subset': subset, 'model': e.name, 'range_m': label, 'n': p['n'],
                         **{f'pos_{k}_mm': p[k] for k in STATS},
                         **{f'time_{k}_ms': t[k] for k in STATS}})
    return rows


def _fmt(v) -> str:
    return '-' if isinstance(v, float) and math.isnan(v) else f'{v:.0f}' if isinstance(
        v, float) else str(v)


def markdown(rows: list[dict], title: str, notes: list[str] = (),
             extra: list[tuple[str, list[dict]]] = ()) -> str:
    """The tables: position and time error by range, each model's four statistics;
    then the mean errors, and those of each ``extra`` (heading, rows) subset."""
    models = list(dict.fromkeys(r['model'] for r in rows))
    ranges = list(dict.fromkeys(r['range_m'] for r in rows))
    by = {(r['model'], r['range_m']): r for r in rows}
    out = [f'# {title}', '']
    out += [f'{n}' for n in notes] + ([''] if notes else [])
    for metric, unit, label in (('pos', 'mm', 'Position error'), ('time', 'ms', 'Time error')):
        out += [f'## {label} ({unit}): mean / median / SD / max abs deviation', '']
        out.append('| range (m) | n | ' + ' | '.join(models) + ' |')
        out.append('|---|---:|' + '---:|' * len(models))
        for rg in ranges:
            n = by[(models[0], rg)]['n']
            cells = [' / '.join(_fmt(by[(m, rg)][f'{metric}_{k}_{unit}']) for k in STATS)
                     for m in models]
            out.append(f'| {rg} | {n} | ' + ' | '.join(cells) + ' |')
        out.append('')
    for heading, subset in [('Mean errors', rows), *extra]:
        out += [f'## {heading}', ''] + _mean_table(subset, models, ranges) + ['']
    return '\n'.join(out)


def _mean_table(rows: list[dict], models: list[str], ranges: list[str]) -> list[str]:
    by = {(r['model'], r['range_m']): r for r in rows}
    out = ['| range (m) | n | ' + ' | '.join(f'{m} pos (mm) | {m} time (ms)' for m in models)
           + ' |', '|---|---:|' + '---:|---:|' * len(models)]
    for rg in ranges:
        cells = [f'{_fmt(by[(m, rg)]["pos_mean_mm"])} | {_fmt(by[(m, rg)]["time_mean_ms"])}'
                 for m in models]
        out.append(f'| {rg} | {by[(models[0], rg)]["n"]} | ' + ' | '.join(cells) + ' |')
    return out


def write_csv(rows: list[dict], path: Path):
    with path.open('w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()})


# ----------------------------------------------------------------------------- plots


def _binned(distance, err, edges):
    centres, means, sds = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (distance >= lo) & (distance < hi)
        if sel.sum() >= 3:
            centres.append((lo + hi) / 2)
            means.append(err[sel].mean())
            sds.append(err[sel].std(ddof=1))
    return np.array(centres), np.array(means), np.array(sds)


def plot_error_vs_distance(entries: list[Entry], true, distance, path: Path, title: str):
    """Mean position and time error vs true distance, with a +-1 SD band, per entry."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    edges = np.arange(0.0, max(2.6, float(np.nanmax(distance)) + 0.1), 0.1)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for e in entries:
        pos, tim = errors(e.pred, true)
        for ax, err, scale in ((axes[0], pos, 1e3), (axes[1], tim, 1e3)):
            c, m, s = _binned(distance, err * scale, edges)
            if len(c) == 0:
                continue
            (line,) = ax.plot(c, m, label=e.name, ls='--' if e.kind == 'baseline' else '-')
            ax.fill_between(c, m - s, m + s, color=line.get_color(), alpha=0.15)
    for ax, label in ((axes[0], 'position error (mm)'), (axes[1], 'time error (ms)')):
        ax.set_xlabel('true distance to the collision point (m)')
        ax.set_ylabel(label)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        for lo, _ in RANGES[1:]:
            ax.axvline(lo, color='0.8', lw=0.8, zorder=0)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend()
    fig.suptitle(f'{title}: mean and SD band')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_pred_vs_true(entries: list[Entry], true, path: Path, title: str):
    """Predicted vs true y, z (m) and TTC (s), one row per entry."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(entries), 3, figsize=(10, 3.0 * len(entries)), squeeze=False)
    names = ('y (m)', 'z (m)', 'TTC (s)')
    for r, e in enumerate(entries):
        for c in range(3):
            ax = axes[r, c]
            ax.scatter(true[:, c], e.pred[:, c], s=2, alpha=0.3)
            lo = float(min(true[:, c].min(), np.percentile(e.pred[:, c], 1)))
            hi = float(max(true[:, c].max(), np.percentile(e.pred[:, c], 99)))
            ax.plot([lo, hi], [lo, hi], color='k', lw=0.8)
            ax.set_xlim(lo, hi)
            ax.set_ylim(lo, hi)
            ax.set_xlabel(f'true {names[c]}')
            ax.set_ylabel(f'{e.name}: predicted')
            ax.grid(alpha=0.3)
    fig.suptitle(f'{title}: predicted vs true')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_framerate(entries: list[Entry], true, distance, path: Path, title: str):
    """Mean position and time error per range, 50 Hz vs 25 Hz entries side by side."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    models = [e for e in entries if e.kind == 'model']
    labels = [range_label(lo, hi) for lo, hi in RANGES]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.8 / max(len(models), 1)
    for i, e in enumerate(models):
        pos, tim = errors(e.pred, true)
        for ax, err in ((axes[0], pos), (axes[1], tim)):
            means = [1e3 * err[(distance >= lo) & (distance < hi)].mean()
                     if np.any((distance >= lo) & (distance < hi)) else np.nan
                     for lo, hi in RANGES]
            ax.bar(np.arange(len(RANGES)) + i * width, means, width,
                   label=f'{e.name}', hatch='//' if e.hz < 40 else None)
    for ax, label in ((axes[0], 'mean position error (mm)'), (axes[1], 'mean time error (ms)')):
        ax.set_xticks(np.arange(len(RANGES)) + 0.4 - width / 2, labels)
        ax.set_xlabel('true distance range (m)')
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis='y')
    axes[0].legend(fontsize=8)
    fig.suptitle(f'{title}: 50 Hz (one window) vs 25 Hz (two stacked windows)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- running


def model_predictions(pred, cache, rows: np.ndarray, batch: int = 256) -> np.ndarray:
    """Predictions (N, 3) in m and s of a loaded predictor on cache rows ``rows`` (N,)."""
    k = pred.config.windows_stacked
    idx = np.stack([rows - (k - 1 - j) for j in range(k)], axis=1)
    out = np.empty((len(rows), 3), np.float32)
    for s in range(0, len(rows), batch):
        d = cache.gather(idx[s:s + batch])
        out[s:s + batch] = pred.predict_batch(events=d['events'], rgb=d['rgb'])
    return out


def common_rows(cache, split: str, stacks: list[int]) -> np.ndarray:
    """Newest-window rows of ``split`` usable by every window count in ``stacks``."""
    rows = cache.samples(split, max(stacks or [1]))[:, -1]
    return np.sort(rows)


def evaluate(cache_dir: str, split: str, models: list[tuple[str, str]], baseline: bool,
             out_dir: str, name: str, backend: str = 'auto', threads: int = 0,
             log=print) -> list[dict]:
    """Score ``models`` [(label, path)] (and the baseline) and write the outputs.

    Raises:
        ConfigError: no entries, empty split, a model that cannot be read or that is a
            ball detector.
    """
    import torch

    from eva_ros.learn.dataset import Cache
    from eva_ros.models.backend import load_backend

    if not models and not baseline:
        raise ConfigError('nothing to evaluate: give --model NAME=PATH and/or --baseline')
    cache = Cache(cache_dir)
    threads = threads or torch.get_num_threads()
    predictors = [(label, load_backend(path, backend=backend, threads=threads))
                  for label, path in models]
    for label, p in predictors:
        if p.config.task != 'regress':
            for _, q in predictors:
                q.close()
            raise ConfigError(f'model {label!r} ({p.name}) is a ball detector, not a collision '
                              'predictor; its validation metrics are in its checkpoint '
                              "(eva_ros train --task detect)")
    rows = common_rows(cache, split, [p.config.windows_stacked for _, p in predictors])
    if len(rows) == 0:
        raise ConfigError(f'cache {cache_dir!r} has no {split!r} windows')
    true = np.asarray(cache.targets[rows], np.float64)
    distance = np.asarray(cache.distance[rows], np.float64)
    entries = []
    for label, p in predictors:
        pred = model_predictions(p, cache, rows)
        hz = 1e6 / (p.config.window_us * p.config.windows_stacked)
        entries.append(Entry(label, pred.astype(np.float64), hz))
        log(f'{label}: {p.name} ({p.backend}) on {len(rows)} {split} windows')
    if baseline:
        from eva_ros.learn.baseline import predict_cache

        pred, info = predict_cache(cache, rows)
        entries.append(Entry('Baseline', pred, kind='baseline'))
        log(f'Baseline: {info}')
    table = table_rows(entries, true, distance)
    visible = np.asarray(cache.visible[rows], bool)
    extra = []
    if not visible.all():
        vis_rows = table_rows(entries, true, distance, visible, 'visible')
        extra.append((f"Mean errors, ball in the event camera's view ({visible.sum()} of "
                      f'{len(rows)} windows)', vis_rows))
        table = table + vis_rows
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    recs = sorted({int(r) for r in np.asarray(cache.recording[rows])})
    notes = [f'Split `{split}` of cache `{cache.hash[:12]}`: {len(rows)} windows of '
             f'{len(recs)} recordings; distance = true ball-to-collision-point distance at '
             'the end of the window.',
             'Statistics over windows: mean / median / SD (ddof 1) / max |e - mean|.',
             'Models: ' + ', '.join(f'{lb} = `{Path(p).name}`' for lb, p in models) +
             ('; Baseline = eva_ros.learn.baseline (ball detection, depth from size, ballistic '
              'fit, intersection with x = 0)' if baseline else '')]
    floors = []
    for label, lo, hi in SUMMARY_RANGES:
        sel = (distance >= lo) & (distance < hi)
        pos, ttc = visibility_bound(true[sel], visible[sel])
        floors.append(f'{1e3 * pos:.0f} mm / {1e3 * ttc:.0f} ms ({label})')
    notes.append(f'{(~visible).sum()} of {len(rows)} windows do not show the ball to the event '
                 'camera; no one-window model can do better than exact where it is seen and '
                 'the best constant elsewhere: mean ' + ', '.join(floors) +
                 ' (`eva_ros.learn.evaluate.visibility_bound`).')
    main_rows = [r for r in table if r['subset'] == 'all']
    (out / f'{name}.md').write_text(markdown(main_rows, f'Evaluation on {split}', notes, extra))
    write_csv(table, out / f'{name}.csv')
    plot_error_vs_distance(entries, true, distance, out / f'{name}_error_vs_distance.png',
                           split)
    plot_pred_vs_true(entries, true, out / f'{name}_pred_vs_true.png', split)
    hzs = {round(e.hz) for e in entries if e.kind == 'model'}
    if len(hzs) > 1:
        plot_framerate(entries, true, distance, out / f'{name}_framerate.png', split)
    log(f'wrote {out / name}.md, .csv and plots')
    return table


def model_arg(text: str) -> tuple[str, str]:
    """(label, checkpoint path) of a ``--model`` value: ``LABEL=PATH``, or ``PATH``
    labelled by its file name without suffix (argparse ``type`` of the commands that
    take models: evaluate, compress-report)."""
    if '=' in text:
        label, path = text.split('=', 1)
    else:
        label, path = Path(text).stem, text
    return label, path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='eva_ros evaluate', description=__doc__.split('\n')[0])
    parser.add_argument('--data', required=True, help='dataset cache folder')
    parser.add_argument('--split', default='test1', help='split to score (default %(default)s)')
    parser.add_argument('--model', action='append', default=[], type=model_arg,
                        metavar='NAME=PATH', help='a checkpoint or ONNX file (repeatable)')
    parser.add_argument('--baseline', action='store_true', help='add the non-learning baseline')
    parser.add_argument('--out-dir', default='docs', help='where to write (default %(default)s)')
    parser.add_argument('--name', help='output name (default eval_SPLIT)')
    parser.add_argument('--backend', default='auto', choices=('auto', 'onnxruntime', 'torch'))
    parser.add_argument('--threads', type=int, default=0, help='inference threads (0: all)')
    args = parser.parse_args(argv)
    try:
        rows = evaluate(args.data, args.split, args.model, args.baseline, args.out_dir,
                        args.name or f'eval_{args.split}', args.backend, args.threads)
        for r in rows:
            if r['range_m'] in ('all', '0.5+') and r['subset'] == 'all':
                print(f'{r["model"]:>12} {r["range_m"]:>5}: n {r["n"]}, position '
                      f'{r["pos_mean_mm"]:.0f} mm, time {r["time_mean_ms"]:.0f} ms (mean)')
    except EvaError as exc:
        return user_error('eva_ros evaluate', exc)
    return 0
