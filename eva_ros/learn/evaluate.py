"""``eva_ros evaluate``: the paper's table by true distance range, side by side.

Every entry is scored on the same windows of a test split of a dataset cache:

- position error = Euclidean norm of the 2-D collision-point error (y, z), in mm;
- time error = |TTC error|, in ms;

grouped by the true ball-to-collision-point distance, ranges 0.2-0.5, 0.5-1.0,
1.0-1.5, 1.5-2.0 and 2.0+ m (plus "all" from 0.2 m and "0.5+" m), with mean, median,
SD (sample, ddof = 1) and maximum absolute deviation (max |e - mean|) of each error.

**Entries** (columns):

- a collision predictor (``--model NAME=PATH``, a checkpoint or ONNX file of task
  ``'regress'``): its prediction of each window (two stacked windows for 25 Hz);
- a ball detector (``--model NAME=PATH`` of task ``'detect'``) runs as **detector +
  tracker** (:func:`track_cache`): the detector on every cached window of the split's
  recordings, then recording by recording in window order one
  :class:`~eva_ros.track.tracker.BallTracker` (a new one per recording, its state kept
  between the windows of one) with the recording's camera
  (:meth:`~eva_ros.track.camera.CameraModel.from_meta` of its metadata in the cache
  manifest) steps with the window's middle, its detection (when the detector's
  ``visible_p`` >= ``--detect-threshold``, else None) and the window's end (the labels'
  TTC origin). Windows where it has no track get the best constant prior, the training
  split's median target (as the baseline's fallback); the share predicted by the track is
  reported, and the calibration of its uncertainty (below);
- ``--baseline``: the non-learning baseline (:mod:`eva_ros.learn.baseline`);
- two floors, references rather than models, each exact on some windows and the best
  constant (geometric median of the collision points, median TTC, chosen with the very
  labels of the windows it answers in the view) on the others:
  *single-window floor* (:func:`visibility_bound`): exact where the window shows the ball
  to the event camera (the cache's ``visible``); *temporal floor*
  (:func:`temporal_bound`): exact from the third window of the recording that shows the
  ball on (visible windows counted per recording in window order over all its cached
  windows, :func:`seen_counts`), whether or not the later ones show it.

**Views**: all windows (``eval_SPLIT``), and the paper's protocol (:func:`paper_mask`):
windows whose end lies within the last 45 pose samples before the collision (the
reference code keeps the samples from the 45th-last pose up to the collision: TTC <=
44 / pose rate) and TTC <= 0.55 s (the real set's TTC normalisation range). The pose
rate per recording comes from its bag (``config.vicon_hz`` of ``/eva/scenario``, else
the median interval of its ``/vicon/ball`` stamps), or ``--pose-hz``; without either,
200 Hz (the simulator's) is assumed and the notes say so. Both views are always written.

Per view: the two tables by range; mean errors; mean errors over the windows that show
the ball; mean errors by throw class (``inside`` / ``outside`` / ``miss``: the
recording's scenario category, else from its label) and by apex height (the scenario's
``throw.elevation``, which the cache does not keep: read from the recording's bag where
it can be opened; where not, the notes say so); the share of windows with the ball in
view, predicted by a track, and exact for the temporal floor, by range; and for each
tracker the calibration of its uncertainty (:func:`coverage`): the share of windows with
a track whose true y, z and TTC lie within 1 and 2 of its predicted standard deviations
(1-D intervals, 68.3 % and 95.4 % if calibrated) and whose true (y, z) lies inside the
2-D ellipses of ``cov_yz`` holding 68.3 % and 95.4 % of a Gaussian (squared Mahalanobis
distance d^2 <= 2.30 and <= 6.18: the 2-D equivalents of 1 and 2 sigma; the ellipses
d^2 <= 1 and <= 4 hold only 39.3 % and 86.5 %).

Outputs in ``--out-dir`` (default ``docs``), named by ``--name`` (default
``eval_SPLIT``): ``NAME.md`` (both views), ``NAME.csv`` (one row per view, subset,
entry and range), ``NAME_calibration.csv`` (trackers' coverage per view and range, when
there is a tracker), ``NAME_error_vs_distance.png`` (mean error and SD band vs true
distance, all windows), ``NAME_pred_vs_true.png`` and, when models of both 50 Hz and 25
Hz are given, ``NAME_framerate.png``. Models that stack two windows (25 Hz) need the
previous window of the same recording, so every entry is scored on the windows every
entry can see.

Example: ``eva_ros evaluate --data data/cache --split test1 --model EVS=evs.pt
--model RGB=rgb.pt --model Fusion=fusion.pt --model "Tracker EVS=evs_det.pt" --baseline``
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eva_ros.errors import ConfigError, EvaError, user_error
from eva_ros.learn.detections import (  # noqa: F401  (part of this module's interface)
    DETECT_THRESHOLD,
    detections,
    detector_outputs,
    recording_events,
    refined_outputs,
)
from eva_ros.models.backend import BACKENDS

RANGES: tuple[tuple[float, float], ...] = ((0.2, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, 2.0),
                                           (2.0, math.inf))
SUMMARY_RANGES = (('all', 0.2, math.inf), ('0.5+', 0.5, math.inf))
STATS = ('mean', 'median', 'sd', 'maxdev')

TEMPORAL_MIN_SEEN = 3
"""The temporal floor is exact from the window in which the recording has shown the ball
this many times on (three positions fix a ballistic flight)."""
PAPER_POSE_SAMPLES = 45
"""The reference code keeps the last 45 pose samples before the collision (abcd.md,
section 6): the samples from t[-45] to t_c, t[-1] = t_c."""
PAPER_MAX_TTC_S = 0.55
"""The real set's TTC normalisation range ends at 550.1 ms (abcd.md, section 6)."""
DEFAULT_POSE_HZ = 200.0
"""Pose rate assumed for a recording whose bag says none: the simulator's Vicon rate."""
CLASSES = ('inside', 'outside', 'miss')
CENTRAL_HALF_M = 0.30
"""Half side (m) of the central square: ``inside`` (LabelConfig.central_half)."""
NEAR_HALF_M = 0.75
"""Half side (m) of the square whose crossings are ``outside``, beyond: ``miss``
(eva_ros.sim.scenario.NEAR_HALF, written out: the simulator sits above learn)."""
APEX_BINS: tuple[tuple[float, float], ...] = ((0.0, 0.1), (0.1, 0.5), (0.5, math.inf))
"""Apex height bins (m above the higher of release and collision point): the simulator
draws it log-uniform in 0.02-2.01 m, so about 0.7 decades each."""
SIGMAS = (1.0, 2.0)
COVERED = tuple(math.erf(k / math.sqrt(2.0)) for k in SIGMAS)
"""Share of a Gaussian within 1 and 2 SD of its mean (1-D): 0.683, 0.954."""
CHI2_2D = tuple(-2.0 * math.log(1.0 - p) for p in COVERED)
"""Squared Mahalanobis radii of the 2-D ellipses holding those shares: 2.30, 6.18 (the
chi-square quantiles of 2 dof; its CDF is 1 - exp(-d^2 / 2))."""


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


def best_constant(true: np.ndarray) -> np.ndarray:
    """The constant (y m, z m, ttc s) with the least summed errors on ``true`` (N, 3): the
    geometric median of the collision points (position error is their distance) and the
    median TTC (time error is its absolute difference); zeros when N = 0."""
    true = np.asarray(true, np.float64)
    if not len(true):
        return np.zeros(3)
    return np.array([*geometric_median(true[:, :2]), np.median(true[:, 2])])


def floor_predictions(true: np.ndarray, known: np.ndarray,
                      mask: np.ndarray | None = None) -> np.ndarray:
    """(N, 3): ``true`` where ``known``, elsewhere the :func:`best_constant` of the windows
    that are not known, taken over those inside ``mask`` (default all)."""
    true, known = np.asarray(true, np.float64), np.asarray(known, bool)
    keep = np.ones(len(true), bool) if mask is None else np.asarray(mask, bool)
    out = true.copy()
    pool = ~known & keep
    out[~known] = best_constant(true[pool] if pool.any() else true[~known])
    return out


def visibility_bound(true: np.ndarray, visible: np.ndarray) -> tuple[float, float]:
    """A floor under the mean errors (m, s) of any one-window predictor on ``true`` (N, 3).

    A window whose ball the event camera does not see tells nothing of the throw, so it
    can only be answered with a constant. The predictor that is exact on every window
    showing the ball and answers the others with the best constant there is (chosen with
    these very labels: the geometric median of their collision points, the median of
    their TTC) has these mean errors over all N windows; no model does better.
    """
    true, visible = np.asarray(true, np.float64), np.asarray(visible, bool)
    if not len(true) or visible.all():  # every window shows the ball (or there are none)
        return 0.0, 0.0
    pos, ttc = errors(floor_predictions(true, visible), true)
    return float(pos.mean()), float(ttc.mean())


def seen_counts(recording: np.ndarray, window: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """int64 (N,): per window, how many windows of its recording up to and including it
    (in window-index order) show the ball. Rows may come in any order."""
    rec, win = np.asarray(recording), np.asarray(window)
    vis = np.asarray(visible, bool).astype(np.int64)
    if not len(rec):
        return np.zeros(0, np.int64)
    order = np.lexsort((win, rec))
    v, r = vis[order], rec[order]
    total = np.cumsum(v)
    start = np.r_[True, r[1:] != r[:-1]]
    before = (total - v)[start]  # visible windows of the earlier recordings
    out = np.empty(len(rec), np.int64)
    out[order] = total - before[np.cumsum(start) - 1]
    return out


def temporal_bound(true: np.ndarray, seen: np.ndarray,
                   min_seen: int = TEMPORAL_MIN_SEEN) -> tuple[float, float]:
    """Mean errors (m, s) over ``true`` (N, 3) of the causal reference that is exact from
    the ``min_seen``-th window of its recording that shows the ball on (``seen`` from
    :func:`seen_counts`: exact where ``seen >= min_seen``, visible or not) and answers the
    windows before with the best constant (chosen with their own labels, as in
    :func:`visibility_bound`)."""
    return visibility_bound(true, np.asarray(seen) >= min_seen)


def paper_mask(ttc: np.ndarray, pose_hz: np.ndarray | float,
               samples: int = PAPER_POSE_SAMPLES, max_ttc_s: float = PAPER_MAX_TTC_S
               ) -> np.ndarray:
    """bool (N,): the windows the paper's protocol keeps, TTC (s) within the last
    ``samples`` pose samples before the collision (the samples t[-samples] .. t[-1] = t_c
    at ``pose_hz``: TTC <= (samples - 1) / pose_hz) and TTC <= ``max_ttc_s``.

    Raises:
        ConfigError: a pose rate that is not a positive number.
    """
    hz = np.broadcast_to(np.asarray(pose_hz, np.float64), np.shape(ttc))
    if not np.all(np.isfinite(hz) & (hz > 0)):
        raise ConfigError(f'pose rate {float(hz[~(np.isfinite(hz) & (hz > 0))][0])!r} Hz must '
                          'be a positive number')
    limit = np.minimum(max_ttc_s, (samples - 1) / hz)
    return np.asarray(ttc, np.float64) <= limit + 1e-9


def coverage(pred: np.ndarray, cov_yz: np.ndarray, ttc_std: np.ndarray, true: np.ndarray,
             mask: np.ndarray | None = None) -> dict:
    """Calibration of predictions (N, 3) with their uncertainty, over the windows in
    ``mask`` that have one (finite ``cov_yz`` (N, 2, 2) m^2, positive definite, and
    ``ttc_std`` (N,) s > 0): n and the shares (0-1)

    - ``y_1sd``, ``y_2sd``, ``z_1sd``, ``z_2sd``: true y (z) within 1 (2) marginal SD
      sqrt(cov[0, 0]) (sqrt(cov[1, 1])) of the prediction (calibrated: 0.683, 0.954);
    - ``yz_68``, ``yz_95``: true (y, z) inside the ellipse d^2 = e^T cov^-1 e <= 2.30
      (6.18), the 2-D region holding 68.3 % (95.4 %) of a Gaussian (:data:`CHI2_2D`);
    - ``ttc_1sd``, ``ttc_2sd``: |TTC error| within 1 (2) ``ttc_std``.

    NaN shares when no window qualifies.
    """
    pred, true = np.asarray(pred, np.float64), np.asarray(true, np.float64)
    cov, std = np.asarray(cov_yz, np.float64), np.asarray(ttc_std, np.float64)
    keep = np.ones(len(pred), bool) if mask is None else np.asarray(mask, bool)
    det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
    ok = keep & np.isfinite(cov).all(axis=(1, 2)) & (cov[:, 0, 0] > 0) & (det > 0) & \
        np.isfinite(std) & (std > 0) & np.isfinite(pred).all(axis=1)
    names = ('y_1sd', 'y_2sd', 'z_1sd', 'z_2sd', 'yz_68', 'yz_95', 'ttc_1sd', 'ttc_2sd')
    if not ok.any():
        return {'n': 0, **{k: math.nan for k in names}}
    e = true[ok] - pred[ok]
    c = cov[ok]
    d2 = (c[:, 1, 1] * e[:, 0] ** 2 - (c[:, 0, 1] + c[:, 1, 0]) * e[:, 0] * e[:, 1]
          + c[:, 0, 0] * e[:, 1] ** 2) / det[ok]
    zy, zz = np.abs(e[:, 0]) / np.sqrt(c[:, 0, 0]), np.abs(e[:, 1]) / np.sqrt(c[:, 1, 1])
    zt = np.abs(e[:, 2]) / std[ok]
    out = {'n': int(ok.sum())}
    for (k1, k2), z in ((('y_1sd', 'y_2sd'), zy), (('z_1sd', 'z_2sd'), zz),
                        (('ttc_1sd', 'ttc_2sd'), zt)):
        out[k1], out[k2] = float((z <= SIGMAS[0]).mean()), float((z <= SIGMAS[1]).mean())
    out['yz_68'], out['yz_95'] = (float((d2 <= CHI2_2D[0]).mean()),
                                  float((d2 <= CHI2_2D[1]).mean()))
    return {'n': out['n'], **{k: out[k] for k in names}}


@dataclass
class Entry:
    """One column of the table: predictions (N, 3) of a model, tracker, baseline or floor.

    ``kind``: 'model', 'tracker', 'baseline' or 'floor'. A tracker also has its
    uncertainty (``cov_yz`` (N, 2, 2) m^2, ``ttc_std`` (N,) s; NaN where it has no track)
    and ``tracked`` (N,) bool: whether the prediction came from a track (else the prior).
    """

    name: str
    pred: np.ndarray
    hz: float = 50.0
    kind: str = 'model'
    cov_yz: np.ndarray | None = None
    ttc_std: np.ndarray | None = None
    tracked: np.ndarray | None = None


def table_rows(entries: list[Entry], true: np.ndarray, distance: np.ndarray,
               mask: np.ndarray | None = None, subset: str = 'all',
               view: str = 'all') -> list[dict]:
    """One row per entry and range: n and the four statistics of both errors (mm, ms),
    over the windows where ``mask`` is True (default all), labelled ``view``, ``subset``."""
    rows = []
    bins = [(range_label(lo, hi), lo, hi) for lo, hi in RANGES] + list(SUMMARY_RANGES)
    keep = np.ones(len(distance), bool) if mask is None else np.asarray(mask, bool)
    for e in entries:
        pos, tim = errors(e.pred, true)
        for label, lo, hi in bins:
            sel = (distance >= lo) & (distance < hi) & keep
            p, t = describe(1e3 * pos[sel]), describe(1e3 * tim[sel])
            rows.append({'view': view, 'subset': subset, 'model': e.name, 'range_m': label,
                         'n': p['n'], **{f'pos_{k}_mm': p[k] for k in STATS},
                         **{f'time_{k}_ms': t[k] for k in STATS}})
    return rows


def _fmt(v) -> str:
    return '-' if isinstance(v, float) and math.isnan(v) else f'{v:.0f}' if isinstance(
        v, float) else str(v)


def _pct(v: float) -> str:
    return '-' if math.isnan(v) else f'{100 * v:.0f} %'


def markdown(rows: list[dict], title: str, notes: Sequence[str] = (),
             extra: Sequence[tuple[str, list[dict]]] = (),
             sections: Sequence[tuple[str, list[str]]] = ()) -> str:
    """The tables: position and time error by range, each model's four statistics;
    then the mean errors, and those of each ``extra`` (heading, rows) subset; then each
    of ``sections`` (heading, Markdown lines)."""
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
    for heading, lines in sections:
        out += [f'## {heading}', ''] + list(lines) + ['']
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


def group_table(groups: Sequence[tuple[str, list[dict], float]], models: list[str],
                key: str = 'group', range_m: str = 'all') -> list[str]:
    """Mean errors per group: rows (label, table rows of the group's subset, share of its
    windows with the ball in view); the ``range_m`` row of each subset."""
    out = [f'| {key} | n | ball in view | ' + ' | '.join(
        f'{m} pos (mm) | {m} time (ms)' for m in models) + ' |',
        '|---|---:|---:|' + '---:|---:|' * len(models)]
    for label, rows, in_view in groups:
        by = {r['model']: r for r in rows if r['range_m'] == range_m}
        cells = [f'{_fmt(by[m]["pos_mean_mm"])} | {_fmt(by[m]["time_mean_ms"])}' for m in models]
        out.append(f'| {label} | {by[models[0]]["n"]} | {_pct(in_view)} | ' + ' | '.join(cells)
                   + ' |')
    return out


def coverage_table(rows: list[dict]) -> list[str]:
    """The calibration rows (:func:`coverage` plus model and range_m) as Markdown."""
    want = ' / '.join(_pct(p) for p in COVERED)
    out = [f'| tracker | range (m) | windows with a track | y within 1 / 2 SD | z within 1 / 2 '
           f'SD | (y, z) in the d^2 <= {CHI2_2D[0]:.2f} / {CHI2_2D[1]:.2f} ellipse | TTC within '
           '1 / 2 SD |', '|---|---|---:|---:|---:|---:|---:|',
           f'| (calibrated) | | | {want} | {want} | {want} | {want} |']
    for r in rows:
        cells = [f'{_pct(r[a])} / {_pct(r[b])}' for a, b in (('y_1sd', 'y_2sd'), (
            'z_1sd', 'z_2sd'), ('yz_68', 'yz_95'), ('ttc_1sd', 'ttc_2sd'))]
        out.append(f'| {r["model"]} | {r["range_m"]} | {r["n"]} | ' + ' | '.join(cells) + ' |')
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
            style = {'baseline': '--', 'floor': ':'}.get(e.kind, '-')
            (line,) = ax.plot(c, m, label=e.name, ls=style)
            if e.kind != 'floor':  # a floor's band would hide the models' bands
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
    """Predicted vs true y, z (m) and TTC (s), one row per entry (floors left out)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    entries = [e for e in entries if e.kind != 'floor']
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


@dataclass
class TrackResult:
    """A detector + tracker run over cache rows (N,): ``pred`` (N, 3) y m, z m, TTC s;
    ``cov_yz`` (N, 2, 2) m^2 and ``ttc_std`` (N,) s, NaN without a track; ``tracked``
    (N,) bool, the prediction came from a track (else the prior); ``detected`` (N,) bool,
    the window's detection went to the tracker; ``stats`` the trackers' counters summed
    over the recordings (:class:`~eva_ros.track.tracker.TrackerStats`); ``updates`` and
    ``since_update`` (N,) int, the track's detections taken so far and the windows since
    the last one (0 without a track)."""

    pred: np.ndarray
    cov_yz: np.ndarray
    ttc_std: np.ndarray
    tracked: np.ndarray
    detected: np.ndarray
    stats: object
    updates: np.ndarray | None = None
    since_update: np.ndarray | None = None

    def __str__(self) -> str:
        s, n = self.stats, max(len(self.tracked), 1)
        return (f'{len(self.tracked)} windows, detection passed in '
                f'{100 * self.detected.sum() / n:.0f} %, predicted by the track in '
                f'{100 * self.tracked.sum() / n:.0f} % (prior elsewhere); {s.tracks} tracks, '
                f'{s.updates} updates, {s.rejected} detections gated out')


DetectFn = Callable[[np.ndarray], np.ndarray]
"""Detections of cache rows (M,) as (M, 7) decoded detector outputs (DETECT_OUTPUTS),
or (M, 10) with the refinement's image velocity (du, dv, its SD; NaN: none)."""


def track_cache(cache, rows: np.ndarray, detect: DetectFn, prior: Sequence[float],
                config=None, threshold: float = DETECT_THRESHOLD,
                sensor: tuple[int, int] | None = None) -> TrackResult:
    """Detector + tracker predictions for cache ``rows`` (newest windows), causal per recording.

    Every recording of ``rows`` is run from its first cached window, in window order, by
    one :class:`~eva_ros.track.tracker.BallTracker` (``config``; camera
    :meth:`~eva_ros.track.camera.CameraModel.from_meta` of the recording's metadata):
    ``step(t_mid, detection or None, t_end)`` (s; the window's middle and end), the
    detection being ``detect``'s output for the window when its visible_p >= ``threshold``
    and its first 7 values are finite (its image velocity where the 3 more are). Windows
    without a track get ``prior`` (y m, z m, TTC s).
    ``sensor`` (width, height) px: the detector's sensor, checked against each camera.

    Raises:
        ConfigError: ``detect`` returns another shape, or a camera's size differs from
            ``sensor``.
    """
    from eva_ros.track.camera import CameraModel
    from eva_ros.track.tracker import PREDICTING, BallDetection, BallTracker, TrackerStats

    rows = np.asarray(rows, np.int64)
    rec_all = np.asarray(cache.recording)
    runs = []
    for rec in sorted({int(r) for r in rec_all[rows]}):
        r = np.flatnonzero(rec_all == rec)
        runs.append((rec, r[np.argsort(np.asarray(cache.window[r]), kind='stable')]))
    all_rows = np.concatenate([r for _, r in runs]) if runs else np.zeros(0, np.int64)
    cams = {rec: CameraModel.from_meta(cache.recordings[rec].get('meta', {})) for rec, _ in runs}
    for rec, cam in cams.items():  # before any detection is made
        if sensor is not None and (cam.width, cam.height) != tuple(sensor):
            raise ConfigError(f'recording {cache.recordings[rec]["name"]!r} has a '
                              f'{cam.width}x{cam.height} event camera, the detector was trained '
                              f'on {sensor[0]}x{sensor[1]}')
    outputs = np.asarray(detect(all_rows), np.float64)
    if outputs.shape not in ((len(all_rows), 7), (len(all_rows), 10)):
        raise ConfigError(f'detections of {len(all_rows)} windows must have shape '
                          f'({len(all_rows)}, 7) or ({len(all_rows)}, 10), got {outputs.shape}')
    m = len(all_rows)
    pred = np.tile(np.asarray(prior, np.float64), (m, 1))
    cov, std = np.full((m, 2, 2), np.nan), np.full(m, np.nan)
    tracked, detected = np.zeros(m, bool), np.zeros(m, bool)
    updates, since = np.zeros(m, np.int64), np.zeros(m, np.int64)
    total = TrackerStats()
    half_s = 0.5e-6 * cache.params.window_us
    i = 0
    for rec, r in runs:
        tracker = BallTracker(config, cams[rec])
        # seconds from the recording's first window: ns since 1970 as float64 would round
        t_end = (np.asarray(cache.t_end_ns[r], np.int64) - int(cache.t_end_ns[r[0]])) * 1e-9
        for t in t_end:
            o = outputs[i]
            det = None
            if o[0] >= threshold and np.isfinite(o[:7]).all():
                rate = o[7:10] if len(o) > 7 and np.isfinite(o[7:10]).all() else ()
                det = BallDetection(*(float(v) for v in o[1:7]), *(float(v) for v in rate))
                detected[i] = True
            est = tracker.step(t - half_s, det, t)
            if est.state in PREDICTING and math.isfinite(est.y_m + est.z_m + est.ttc_s):
                pred[i] = est.y_m, est.z_m, est.ttc_s
                cov[i], std[i], tracked[i] = est.cov_yz, est.ttc_std_s, True
                updates[i], since[i] = est.n_updates, est.windows_since_update
            i += 1
        s = tracker.stats
        for f in dataclasses.fields(total):
            setattr(total, f.name, getattr(total, f.name) + getattr(s, f.name))
    where = {int(r): j for j, r in enumerate(all_rows)}
    sel = np.array([where[int(r)] for r in rows], np.int64)
    return TrackResult(pred[sel], cov[sel], std[sel], tracked[sel], detected[sel], total,
                       updates[sel], since[sel])


def training_prior(cache) -> tuple[float, float, float]:
    """The best constant prior: the median training target (y m, z m, TTC s), as the
    baseline's fallback (the centre of the drone plane and 0.5 s without training windows)."""
    from eva_ros.learn.baseline import BaselineParams

    train = cache.samples('train', 1)[:, 0]
    if not len(train):
        return BaselineParams.prior
    y, z, t = np.median(np.asarray(cache.targets)[train], axis=0)
    return float(y), float(z), float(t)


# ----------------------------------------------------------------------------- throws


@dataclass(frozen=True)
class ThrowInfo:
    """What the evaluation knows of one recording's throw.

    ``category`` 'inside' / 'outside' / 'miss', ``category_from`` 'scenario' (the
    simulator's, kept in the cache's metadata) or 'label' (:func:`label_category` of its
    collision point); ``apex_m`` the apex height above the higher of release and
    collision point (m, the scenario's ``throw.elevation``; NaN: unknown);
    ``pose_hz`` the pose rate (Hz) and ``pose_hz_from`` 'given' (``--pose-hz``),
    'scenario' (``config.vicon_hz``), 'poses' (median interval of the /vicon/ball
    stamps) or 'assumed' (:data:`DEFAULT_POSE_HZ`); ``bag_error`` why the bag could not
    be read ('' if it was, or was not needed).
    """

    category: str
    category_from: str
    apex_m: float
    pose_hz: float
    pose_hz_from: str
    bag_error: str = ''


def label_category(y: float, z: float) -> str:
    """The simulator's class of a collision point (m) on the drone's plane: 'inside' the
    central 0.6 m square (|y|, |z| <= 0.30), 'outside' it within the 1.5 m square, else
    'miss' (eva_ros.sim.scenario, without a barrier)."""
    a = max(abs(float(y)), abs(float(z)))
    return 'inside' if a <= CENTRAL_HALF_M else 'outside' if a <= NEAR_HALF_M else 'miss'


def pose_rate(stamps_ns: np.ndarray) -> float:
    """Pose rate (Hz) from sample stamps (ns): 1 / the median interval; NaN if < 2."""
    d = np.diff(np.sort(np.asarray(stamps_ns, np.int64)))
    d = d[d > 0]
    return float(1e9 / np.median(d)) if len(d) else math.nan


def _read_bag(path: str | None, want_poses: bool) -> tuple[dict | None, float, str]:
    """(the /eva/scenario document or None, pose rate measured from the poses when there
    is no scenario and ``want_poses`` (else NaN), error text) of a recording's bag."""
    from eva_ros.bag.poses import read_pose_series
    from eva_ros.bag.reader import Bag
    from eva_ros.topics import BALL, SCENARIO

    if not path:
        return None, math.nan, 'no bag path in the manifest'
    try:
        with Bag(path) as bag:
            for m in bag.messages([SCENARIO.name]):
                return json.loads(m.msg.data), math.nan, ''
            if not want_poses:
                return None, math.nan, ''
            stamps = read_pose_series(bag, (BALL.name,))[BALL.name].stamp_ns
            return None, pose_rate(stamps), ''
    except EvaError as exc:
        return None, math.nan, str(exc)


def throw_info(record: dict, target: Sequence[float], pose_hz: float | None = None) -> ThrowInfo:
    """:class:`ThrowInfo` of a cache manifest's recording entry (``name``, ``path``,
    ``meta``) whose label is ``target`` (y m, z m, ...), reading its bag for what the
    cache does not keep (apex, pose rate); ``pose_hz`` (Hz) overrides the bag's rate."""
    meta = record.get('meta', {})
    doc, measured, err = _read_bag(record.get('path'), pose_hz is None)
    scenario = (doc or {}).get('scenario', {})
    throw = scenario.get('throw') or {}
    category = meta.get('category') or throw.get('category')
    if category in CLASSES:
        cat_from = 'scenario'
    else:
        category, cat_from = label_category(target[0], target[1]), 'label'
    apex = float(throw['elevation']) if 'elevation' in throw else math.nan
    hz = scenario.get('config', {}).get('vicon_hz')
    if pose_hz is not None:
        rate, rate_from = float(pose_hz), 'given'
    elif hz:
        rate, rate_from = float(hz), 'scenario'
    elif math.isfinite(measured):
        rate, rate_from = measured, 'poses'
    else:
        rate, rate_from = DEFAULT_POSE_HZ, 'assumed'
    return ThrowInfo(category, cat_from, apex, rate, rate_from, err)


# ----------------------------------------------------------------------------- evaluating

ONE_WINDOW_FLOOR = 'Floor (one window)'
TEMPORAL_FLOOR = 'Floor (temporal)'


def floor_entries(true: np.ndarray, visible: np.ndarray, seen: np.ndarray,
                  mask: np.ndarray | None = None) -> list[Entry]:
    """The two floors as entries, their constants chosen over the windows in ``mask``."""
    return [Entry(ONE_WINDOW_FLOOR, floor_predictions(true, visible, mask), kind='floor'),
            Entry(TEMPORAL_FLOOR, floor_predictions(true, seen >= TEMPORAL_MIN_SEEN, mask),
                  kind='floor')]


@dataclass
class _Facts:
    """Per-window facts of the scored rows (N,) that the views group by."""

    true: np.ndarray
    distance: np.ndarray
    visible: np.ndarray
    seen: np.ndarray
    category: np.ndarray
    apex: np.ndarray
    pose_hz: np.ndarray


def _bins() -> list[tuple[str, float, float]]:
    return [(range_label(lo, hi), lo, hi) for lo, hi in RANGES] + list(SUMMARY_RANGES)


def _view(entries: list[Entry], f: _Facts, mask: np.ndarray, view: str
          ) -> tuple[list[dict], list[dict], list[tuple[str, list[dict]]],
                     list[tuple[str, list[str]]], list[str], list[dict]]:
    """(table rows of every subset, main rows, extra mean tables, sections, notes,
    calibration rows) of one view: the windows in ``mask``."""
    ventries = entries + floor_entries(f.true, f.visible, f.seen, mask)
    names = [e.name for e in ventries]
    main = table_rows(ventries, f.true, f.distance, mask, 'all', view)
    table, extra, sections = list(main), [], []
    n = int(mask.sum())
    vis = f.visible & mask
    if vis.sum() < n:
        vis_rows = table_rows(ventries, f.true, f.distance, vis, 'visible', view)
        extra.append((f"Mean errors, ball in the event camera's view ({vis.sum()} of {n} "
                      'windows)', vis_rows))
        table += vis_rows
    near = f.distance >= SUMMARY_RANGES[0][1]
    groups = []
    for c in CLASSES:
        m = mask & (f.category == c)
        if m.any():
            rows = table_rows(ventries, f.true, f.distance, m, f'class {c}', view)
            table += rows
            groups.append((c, rows, float(f.visible[m & near].mean()) if (m & near).any()
                           else math.nan))
    if groups:
        sections.append(('Mean errors by throw class (windows from 0.2 m)',
                         group_table(groups, names, 'class')))
    groups = []
    for lo, hi in APEX_BINS:
        m = mask & (f.apex >= lo) & (f.apex < hi)
        if m.any():
            label = f'{lo:g}+' if math.isinf(hi) else f'{lo:g}-{hi:g}'
            rows = table_rows(ventries, f.true, f.distance, m, f'apex {label} m', view)
            table += rows
            groups.append((label, rows, float(f.visible[m & near].mean()) if (m & near).any()
                           else math.nan))
    if groups:
        sections.append(('Mean errors by apex height (m above the higher of release and '
                         'collision point; windows from 0.2 m)',
                         group_table(groups, names, 'apex (m)')))
    trackers = [e for e in entries if e.kind == 'tracker']
    known = f.seen >= TEMPORAL_MIN_SEEN
    lines = ['| range (m) | n | ball in view | ' + ''.join(
        f'predicted by the {e.name} track | ' for e in trackers) + 'exact for the temporal '
        'floor |', '|---|---:|---:|' + '---:|' * (len(trackers) + 1)]
    cal = []
    for label, lo, hi in _bins():
        sel = mask & (f.distance >= lo) & (f.distance < hi)
        lines.append(f'| {label} | {int(sel.sum())} | {_pct(_share(f.visible, sel))} | ' +
                     ''.join(f'{_pct(_share(e.tracked, sel))} | ' for e in trackers) +
                     f'{_pct(_share(known, sel))} |')
        for e in trackers:
            cal.append({'view': view, 'model': e.name, 'range_m': label,
                        **coverage(e.pred, e.cov_yz, e.ttc_std, f.true, sel)})
    sections.append(('Windows by range: ball in view, predicted by a track, exact for the '
                     'temporal floor', lines))
    if trackers:
        sections.append(("Calibration of the trackers' uncertainty (windows with a track)", [
            f'Shares of the windows with a track whose true y, z, TTC lie within 1 / 2 of the '
            f'predicted SD (1-D intervals, {_pct(COVERED[0])} / {_pct(COVERED[1])} if '
            'calibrated) and whose true (y, z) lies inside the 2-D ellipse of cov_yz with '
            f'squared Mahalanobis distance d^2 <= {CHI2_2D[0]:.2f} / {CHI2_2D[1]:.2f}, the '
            f'ellipses that hold {_pct(COVERED[0])} / {_pct(COVERED[1])} of a 2-D Gaussian '
            "(the 2-D equivalents of 1 and 2 sigma; d^2 <= 1 / 4 hold 39 % / 86 %).", '',
            *coverage_table(cal)]))
    notes = _view_notes(f, mask, trackers)
    return table, main, extra, sections, notes, cal


def _share(flags: np.ndarray, sel: np.ndarray) -> float:
    return float(np.asarray(flags, bool)[sel].mean()) if sel.any() else math.nan


def _view_notes(f: _Facts, mask: np.ndarray, trackers: list[Entry]) -> list[str]:
    n = int(mask.sum())
    hidden = int((~f.visible & mask).sum())
    one, temporal = [], []
    for label, lo, hi in SUMMARY_RANGES:
        sel = mask & (f.distance >= lo) & (f.distance < hi)
        for out, known in ((one, f.visible), (temporal, f.seen >= TEMPORAL_MIN_SEEN)):
            pos, ttc = visibility_bound(f.true[sel], known[sel])
            out.append(f'{1e3 * pos:.0f} mm / {1e3 * ttc:.0f} ms ({label})')
    notes = [f'The ball is in the event camera\'s view in {n - hidden} of {n} windows '
             f'({_pct((n - hidden) / n if n else math.nan)}).',
             f'{hidden} of {n} windows do not show the ball to the event camera; no one-window '
             'model can do better than exact where it is seen and the best constant elsewhere: '
             'mean ' + ', '.join(one) + f' (`eva_ros.learn.evaluate.visibility_bound`; column '
             f'"{ONE_WINDOW_FLOOR}").',
             'Temporal floor: a causal reference exact once its recording has shown the ball '
             f'in {TEMPORAL_MIN_SEEN} windows (counted per recording in window order, the '
             f'window itself included; {int(((f.seen >= TEMPORAL_MIN_SEEN) & mask).sum())} of '
             f'{n} windows), the best constant before that: mean ' + ', '.join(temporal) +
             f' (`temporal_bound`; column "{TEMPORAL_FLOOR}"). The floors\' constants are the '
             'geometric median of the collision points and the median TTC of the windows they '
             'answer, chosen with these labels: here per range, in the columns over all windows '
             'of the view.']
    for e in trackers:
        k = int((e.tracked & mask).sum())
        notes.append(f'{e.name}: predicted by its track in {k} of {n} windows '
                     f'({_pct(k / n if n else math.nan)}), by the prior elsewhere.')
    return notes


def evaluate(cache_dir: str, split: str, models: list[tuple[str, str]], baseline: bool,
             out_dir: str, name: str, backend: str = 'auto', threads: int = 0,
             log=print, pose_hz: float | None = None,
             detect_threshold: float = DETECT_THRESHOLD,
             detectors: Sequence[tuple[str, DetectFn]] = (), tracker_config=None,
             refine: bool = True, sequences: Sequence[tuple[str, str]] = (),
             paired_caches: Sequence[str] = ()) -> list[dict]:
    """Score ``models`` [(label, path)] (collision predictors; ball detectors run with the
    tracker), the baseline and the floors, in both views, and write the outputs.

    An image model is scored on the cache built with the RGB pairing it was trained with
    (:meth:`~eva_ros.models.config.ModelConfig.rgb_pairing_policy`): ``cache_dir`` or one
    of ``paired_caches``, which must hold the same windows (the same recordings through
    another pairing: ``eva_ros dataset --image-pairing latest``). The labels, floors and
    the baseline come from ``cache_dir``.

    ``pose_hz``: pose rate (Hz) for the paper's protocol (None: each recording's bag,
    module doc); ``detect_threshold``: the visible_p from which a detector's window goes
    to the tracker; ``detectors``: more trackers [(label, function of cache rows (M,) to
    decoded detections (M, 7))], e.g. a perfect detector from the cache's ball targets;
    ``tracker_config``: :class:`~eva_ros.track.tracker.TrackerConfig` (None: defaults);
    ``refine``: a detector's detections are refined on the windows' events read back from
    the bags (:func:`refined_outputs`), as the node does by default (``refine_events``);
    ``sequences``: [(label, path)] of learned sequence models (:mod:`eva_ros.learn.sequence`),
    each run recording by recording.

    Raises:
        ConfigError: no entries, an empty split, a pose rate or threshold out of range, a
            detector trained on another sensor size than a recording's camera, an image
            model with no cache of its pairing, paired caches of other windows.
        ModelLoadError: a model that cannot be read.
    """
    import torch

    from eva_ros.learn.dataset import Cache
    from eva_ros.models.backend import load_backend

    if not models and not baseline and not detectors and not sequences:
        raise ConfigError('nothing to evaluate: give --model NAME=PATH and/or --baseline')
    if pose_hz is not None and not (math.isfinite(pose_hz) and pose_hz > 0):
        raise ConfigError(f'pose rate {pose_hz!r} Hz must be a positive number')
    if not 0.0 <= detect_threshold <= 1.0:
        raise ConfigError(f'detection threshold {detect_threshold!r} must be in [0, 1]')
    cache = Cache(cache_dir)
    caches = [cache] + [_same_windows(cache, Cache(d)) for d in paired_caches]
    threads = threads or torch.get_num_threads()
    predictors, model_caches = [], {}
    try:
        for label, path in models:
            p = load_backend(path, backend=backend, threads=threads, log=log)
            predictors.append((label, p))
            model_caches[label] = _cache_of(p.config, caches, label)
        return _evaluate(cache, split, models, predictors, baseline, Path(out_dir), name, log,
                         pose_hz, detect_threshold, detectors, tracker_config, refine,
                         sequences, model_caches)
    finally:
        for _, p in predictors:
            p.close()


def _pairing_of_cache(cache) -> tuple[str, int]:
    params = cache.params
    return params.image_pairing, int(params.max_image_age_us)


def _cache_of(config, caches: list, label: str):
    """The cache whose RGB pairing is the one ``config``'s model was trained with (any for
    an events-only model: the first)."""
    if not config.uses_rgb:
        return caches[0]
    want = config.rgb_pairing_policy()
    for c in caches:
        if _pairing_of_cache(c) == want:
            return c
    have = ', '.join(f'{str(c.folder)!r}: {_pairing_of_cache(c)}' for c in caches)
    raise ConfigError(f'{label} was trained with RGB pairing {want[0]} (frames up to '
                      f'{want[1] / 1000:g} ms old) and no cache given pairs so ({have}): build one '
                      f"with 'eva_ros dataset --image-pairing {want[0]}' and add --paired-data")


def _same_windows(cache, other):
    """``other``, checked to hold the windows of ``cache`` in the same rows."""
    same = (len(other.targets) == len(cache.targets)
            and [r['name'] for r in other.recordings] == [r['name'] for r in cache.recordings]
            and all(np.array_equal(np.asarray(getattr(other, a)), np.asarray(getattr(cache, a)))
                    for a in ('recording', 'window', 't_end_ns')))
    if not same:
        raise ConfigError(f'cache {str(other.folder)!r} does not hold the windows of '
                          f'{str(cache.folder)!r} (build both from the same bags and splits)')
    return other


def _evaluate(cache, split, models, predictors, baseline, out, name, log, pose_hz,
              detect_threshold, detectors, tracker_config, refine=True,
              sequences=(), model_caches=None) -> list[dict]:
    stacks = [p.config.windows_stacked for _, p in predictors if p.config.task == 'regress']
    rows = common_rows(cache, split, stacks)
    if len(rows) == 0:
        raise ConfigError(f'cache {str(cache.folder)!r} has no {split!r} windows')
    true = np.asarray(cache.targets[rows], np.float64)
    distance = np.asarray(cache.distance[rows], np.float64)
    visible = np.asarray(cache.visible[rows], bool)
    prior = training_prior(cache)
    entries = []
    for label, p in predictors:
        hz = 1e6 / (p.config.window_us * p.config.windows_stacked)
        if p.config.task == 'regress':
            pred = model_predictions(p, (model_caches or {}).get(label, cache), rows)
            entries.append(Entry(label, pred.astype(np.float64), hz))
            log(f'{label}: {p.name} ({p.backend}) on {len(rows)} {split} windows')
            continue
        detect = detections(p, cache, detect_threshold, refine,
                            (model_caches or {}).get(label, cache))
        res = track_cache(cache, rows, detect, prior, tracker_config, detect_threshold,
                          (p.config.event_width, p.config.event_height))
        entries.append(Entry(label, res.pred, hz, 'tracker', res.cov_yz, res.ttc_std,
                             res.tracked))
        log(f'{label}: {p.name} ({p.backend}) + tracker: {res}')
    for label, fn in detectors:
        res = track_cache(cache, rows, fn, prior, tracker_config, detect_threshold)
        entries.append(Entry(label, res.pred, kind='tracker', cov_yz=res.cov_yz,
                             ttc_std=res.ttc_std, tracked=res.tracked))
        log(f'{label}: given detections + tracker: {res}')
    for label, path in sequences:
        from eva_ros.learn import sequence

        pred = sequence.predict(sequence.load(path), cache, rows, refine=refine)
        entries.append(Entry(label, pred))
        log(f'{label}: sequence model {path} on {len(rows)} {split} windows')
    if baseline:
        from eva_ros.learn.baseline import predict_cache

        pred, info = predict_cache(cache, rows)
        entries.append(Entry('Baseline', pred, kind='baseline'))
        log(f'Baseline: {info}')

    rec = np.asarray(cache.recording[rows])
    recs = sorted({int(r) for r in rec})
    first = {int(r): i for i, r in reversed(list(enumerate(rec)))}
    infos = {r: throw_info(cache.recordings[r], true[first[r]], pose_hz) for r in recs}
    # sightings in flight: the wind-up before the release tells nothing of the throw
    seen = seen_counts(cache.recording, cache.window,
                       np.asarray(cache.visible, bool) & np.asarray(cache.in_flight, bool))[rows]
    facts = _Facts(true, distance, visible, seen,
                   np.array([infos[int(r)].category for r in rec]),
                   np.array([infos[int(r)].apex_m for r in rec], np.float64),
                   np.array([infos[int(r)].pose_hz for r in rec], np.float64))
    paper = paper_mask(true[:, 2], facts.pose_hz)

    described = []
    for (label, path), (_, p) in zip(models, predictors):
        kind = p.config
        described.append(f'{label} = `{Path(path).name}`' + (
            f' ({kind.name} + eva_ros.track.BallTracker, detections from visible_p >= '
            f'{detect_threshold:g}, '
            + ('refined on the events at full resolution)' if refine else 'not refined)')
            if kind.task == 'detect' else ''))
    described += [f'{label} = given detections + eva_ros.track.BallTracker'
                  for label, _ in detectors]
    described += [f'{label} = `{Path(path).name}` (eva_ros.learn.sequence: a GRU over the '
                  'EVS embedding and the refined detection, run per recording)'
                  for label, path in sequences]
    if baseline:
        described.append('Baseline = eva_ros.learn.baseline (ball detection, depth from size, '
                         'ballistic fit, intersection with x = 0)')
    common = [f'Split `{split}` of cache `{cache.hash[:12]}`: {len(rows)} windows of '
              f'{len(recs)} recordings; distance = true ball-to-collision-point distance at '
              'the end of the window.',
              'Statistics over windows: mean / median / SD (ddof 1) / max |e - mean|.',
              'Entries: ' + '; '.join(described) + '. Trackers answer windows without a track '
              'with the training median target (y, z, TTC) = '
              f'({prior[0]:.3f} m, {prior[1]:.3f} m, {prior[2]:.3f} s).',
              _throw_note(infos), _paper_note(infos, int(paper.sum()), len(rows))]
    table, cal, md = [], [], []
    for view, mask, title in (('all', np.ones(len(rows), bool), f'Evaluation on {split}'),
                              ('paper', paper, f"Evaluation on {split}, the paper's protocol")):
        t, main, extra, sections, notes, c = _view(entries, facts, mask, view)
        table += t
        cal += c
        md.append(markdown(main, title, (common if view == 'all' else common[-1:]) + notes,
                           extra, sections))
    out.mkdir(parents=True, exist_ok=True)
    (out / f'{name}.md').write_text('\n'.join(md))
    write_csv(table, out / f'{name}.csv')
    if cal:
        write_csv(cal, out / f'{name}_calibration.csv')
    shown = entries + floor_entries(true, visible, seen)
    plot_error_vs_distance(shown, true, distance, out / f'{name}_error_vs_distance.png', split)
    plot_pred_vs_true(entries, true, out / f'{name}_pred_vs_true.png', split)
    hzs = {round(e.hz) for e in entries if e.kind == 'model'}
    if len(hzs) > 1:
        plot_framerate(entries, true, distance, out / f'{name}_framerate.png', split)
    log(f'wrote {out / name}.md, .csv and plots')
    return table


def _count(values) -> str:
    counts: dict = {}
    for v in values:
        counts[v] = counts.get(v, 0) + 1
    return ', '.join(f'{k}: {v}' for k, v in counts.items())


def _throw_note(infos: dict[int, ThrowInfo]) -> str:
    r = len(infos)
    apex = sum(math.isfinite(i.apex_m) for i in infos.values())
    errors_ = sorted({i.bag_error for i in infos.values() if i.bag_error})
    text = (f'Throw class (inside / outside / miss), recordings by source: '
            f'{_count(i.category_from for i in infos.values())} (label: |y|, |z| <= '
            f'{CENTRAL_HALF_M:.2f} m inside, <= {NEAR_HALF_M:.2f} m outside, else miss); '
            f'by class: {_count(i.category for i in infos.values())}. Apex height: not in the '
            f'cache; read from the bags\' /eva/scenario (throw.elevation) for {apex} of {r} '
            'recordings')
    if apex < r:
        text += ', unknown for the others' + (f' ({errors_[0]}' + (
            f'; {len(errors_) - 1} more' if len(errors_) > 1 else '') + ')' if errors_ else
            ' (no scenario in their bags)')
    return text + '.'


def _paper_note(infos: dict[int, ThrowInfo], kept: int, n: int) -> str:
    rates = _count(f'{i.pose_hz:g} Hz ({i.pose_hz_from})' for i in infos.values())
    return (f"Paper's protocol: windows within the last {PAPER_POSE_SAMPLES} pose samples "
            f'before the collision (TTC <= {PAPER_POSE_SAMPLES - 1} / pose rate) and TTC <= '
            f'{PAPER_MAX_TTC_S:g} s: {kept} of {n} windows; recordings by pose rate (source): '
            f'{rates}.')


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
    parser.add_argument('--paired-data', action='append', default=[], metavar='CACHE',
                        help='the same windows through another RGB pairing (eva_ros dataset '
                        '--image-pairing latest): image models trained so are scored on it '
                        '(repeatable)')
    parser.add_argument('--split', default='test1', help='split to score (default %(default)s)')
    parser.add_argument('--model', action='append', default=[], type=model_arg,
                        metavar='NAME=PATH', help='a checkpoint or ONNX file (repeatable); a '
                        'ball detector runs with the tracker')
    parser.add_argument('--baseline', action='store_true', help='add the non-learning baseline')
    parser.add_argument('--out-dir', default='docs', help='where to write (default %(default)s)')
    parser.add_argument('--name', help='output name (default eval_SPLIT)')
    parser.add_argument('--backend', default='auto', choices=BACKENDS,
                        help="inference backend, as the predictor's backend parameter (default "
                        "%(default)s; openvino: the CPU's default precision, bf16 with AMX)")
    parser.add_argument('--threads', type=int, default=0, help='inference threads (0: all)')
    parser.add_argument('--pose-hz', type=float, default=None, metavar='HZ',
                        help="pose rate for the paper's protocol (default: each recording's "
                        f'bag, else {DEFAULT_POSE_HZ:g})')
    parser.add_argument('--detect-threshold', type=float, default=DETECT_THRESHOLD,
                        metavar='P', help='visible_p from which a detection goes to the tracker '
                        '(default %(default)s)')
    parser.add_argument('--sequence', action='append', default=[], type=model_arg,
                        metavar='NAME=PATH', help='a learned sequence model (eva_ros sequence; '
                        'repeatable)')
    parser.add_argument('--no-refine', action='store_true', help="a detector's detections go "
                        "to the tracker as the detector gives them (default: refined on the "
                        "window's events at full resolution, read back from the bags, as the "
                        'node does)')
    args = parser.parse_args(argv)
    try:
        rows = evaluate(args.data, args.split, args.model, args.baseline, args.out_dir,
                        args.name or f'eval_{args.split}', args.backend, args.threads,
                        pose_hz=args.pose_hz, detect_threshold=args.detect_threshold,
                        refine=not args.no_refine, sequences=args.sequence,
                        paired_caches=args.paired_data)
        for r in rows:
            if r['range_m'] in ('all', '0.5+') and r['subset'] == 'all':
                print(f'{r["view"]:>5} {r["model"]:>18} {r["range_m"]:>5}: n {r["n"]}, '
                      f'position {r["pos_mean_mm"]:.0f} mm, time {r["time_mean_ms"]:.0f} ms '
                      '(mean)')
    except EvaError as exc:
        return user_error('eva_ros evaluate', exc)
    return 0
