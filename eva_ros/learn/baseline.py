"""A non-learning baseline: detect the ball in event frames, depth from its apparent
size, fit a ballistic trajectory over the recent windows, intersect with x = 0.

The classical pipeline of event-based catching (see simulation.md), on the same
80 x 80 event frames the networks see:

1. **Detect**: bins with |frame| >= ``threshold`` (net events per bin, in counts);
   the 8-connected component with the most activity is the ball. Its centroid
   (activity weighted) gives the bearing (blobs of fewer than ``min_bins`` bins or
   ``min_activity`` events are noise); its minor-axis spread the apparent
   diameter: a disk of diameter d has variance d^2 / 16 along every axis, and motion
   blur only stretches the major axis, so d = 4 sqrt(lambda_min) (times
   ``size_gain``, a calibration constant; ``calibrate_size_gain`` fits it on training
   windows by a 1-D grid search).
2. **Depth** from size (pinhole): Z = fx * D / d_px, D = 0.15 m; the 3-D point in
   the camera's optical frame is Z * ((u - cx) / fx, (v - cy) / fy, 1), moved into
   ``base_link`` by the camera's mounting pose.
3. **Fit** over the last ``history`` windows (causal: only windows up to the current
   one) x(t) = x0 + vx t, y(t) = y0 + vy t, z(t) = z0 + vz t - g t^2 / 2 (g known,
   drag ignored), least squares, dropping the worst outlier once when its residual
   is over ``outlier_m``; at least ``min_fit`` detections.
4. **Intersect** with the drone plane x = 0 (base_link): t* = -x0 / vx for a ball
   that approaches (vx < 0); collision point (y(t*), z(t*)), TTC = t* - t_now. This is
   the collision the labels define (:mod:`eva_ros.learn.labels`, rule ``'plane'``, the
   default: where the free flight crosses x = 0), exactly for a drag-free flight. The
   labels fit the ball's drag and gravity; this fit ignores drag (g = 9.81 m/s^2), so
   on a real foam ball (k ~0.077 1/m) it expects the crossing early: from exact
   positions over the last 160 ms of a 6 m/s throw, 4 ms / 4 mm off at 64 ms TTC,
   12 ms / 18 mm at 164 ms, 39 ms / 107 mm at 364 ms (test_baseline.py), less than what
   depth from a few bins of apparent size costs.

Windows where this cannot work (no ball detected, a blob cut by the frame border,
fewer than ``min_fit`` detections, a ball moving away, a collision point further than
``max_offset_m`` from the drone) get the fallback prediction: the last valid prediction of the same
recording with its TTC counted down (the ball often leaves the camera's view in the
last few hundred ms before it reaches the drone's plane: docs/simulator.md), else
``prior`` (the median training target when run on a cache, else the centre of the drone
plane and a TTC of 0.5 s). Their share is reported. The prior and the size gain are
taken from the cache's own labels, so they follow its label rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from eva_ros.errors import ConfigError
from eva_ros.track.camera import CameraModel

BALL_DIAMETER_M = 0.15
G = 9.81
SIZE_GAINS = (0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4)


@dataclass(frozen=True)
class BaselineParams:
    threshold: float = 2.0  # |net events| per bin to count as active (counts)
    min_bins: int = 3  # smallest blob taken for the ball (bins)
    min_activity: float = 24.0  # least |net events| in the blob (noise blobs have a few)
    size_gain: float = 1.0  # apparent diameter calibration
    history: int = 8  # windows in the trajectory fit (8 x 20 ms = 160 ms)
    min_fit: int = 4  # detections needed for a fit (2-3 give wild velocities)
    max_offset_m: float = 2.5  # a collision point further from the drone is a failed fit
    outlier_m: float = 0.3  # drop the worst point once if its residual is above (m)
    max_ttc_s: float = 3.0
    prior: tuple[float, float, float] = (0.0, 0.0, 0.5)  # y m, z m, ttc s
    full_scale: float = 16.0  # counts per unit of the frames (cache parameter)


@dataclass
class Detection:
    u: float  # sensor px (column) of the ball centre
    v: float  # sensor px (row)
    diameter_px: float
    activity: float


def detect(frame: np.ndarray, params: BaselineParams, factor: int = 4, x0: int = 0,
           y0: int = 0) -> Detection | None:
    """The ball in one (80, 80) frame scaled to [-1, 1], or None.

    ``factor``, ``x0``, ``y0``: the binning (sensor px per bin, crop offsets), so that
    the result is in sensor pixels.
    """
    import cv2

    act = np.abs(np.asarray(frame, np.float32)) * params.full_scale
    mask = (act >= params.threshold - 1e-3).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    sums = np.bincount(labels.ravel(), weights=act.ravel(), minlength=n)
    sums[0] = 0.0
    sums[stats[:, cv2.CC_STAT_AREA] < params.min_bins] = 0.0
    best = int(np.argmax(sums))
    if sums[best] < params.min_activity:
        return None
    x, y, w_, h_ = (int(v) for v in stats[best, :4])
    if x == 0 or y == 0 or x + w_ == frame.shape[1] or y + h_ == frame.shape[0]:
        return None  # cut by the border: its size says nothing about its depth
    rr, cc = np.nonzero(labels == best)
    w = act[rr, cc]
    w = w / w.sum()
    mr, mc = float((w * rr).sum()), float((w * cc).sum())
    dr, dc = rr - mr, cc - mc
    cov = np.array([[(w * dc * dc).sum(), (w * dc * dr).sum()],
                    [(w * dc * dr).sum(), (w * dr * dr).sum()]])
    lam_min = float(np.linalg.eigvalsh(cov)[0])
    # a bin is a square of side 1: add its own variance (1/12) back to a 1-bin-wide blob
    d_bins = 4.0 * math.sqrt(max(lam_min, 0.0) + 1.0 / 12.0) * params.size_gain
    u = x0 + factor * (mc + 0.5) - 0.5
    v = y0 + factor * (mr + 0.5) - 0.5
    return Detection(u, v, d_bins * factor, float(sums[best]))


def to_base(det: Detection, cam: CameraModel) -> np.ndarray:
    """3-D ball centre (m, base_link) from a detection, depth from apparent size."""
    z = cam.fx * BALL_DIAMETER_M / max(det.diameter_px, 1e-3)
    p_opt = np.array([z * (det.u - cam.cx) / cam.fx, z * (det.v - cam.cy) / cam.fy, z])
    return cam.rotation() @ p_opt + np.asarray(cam.position)


def fit_ballistic(t: np.ndarray, p: np.ndarray, outlier_m: float = 0.3):
    """Least-squares (x0, vx), (y0, vy), (z0, vz) at t = 0 of p (N, 3) at times t (N,),
    with gravity along -z known. Returns (p0 (3,), v (3,)) or None if N < 2."""
    t, p = np.asarray(t, np.float64), np.asarray(p, np.float64)
    keep = np.ones(len(t), bool)
    for _ in range(2):
        if keep.sum() < 2:
            return None
        a = np.stack([np.ones(keep.sum()), t[keep]], axis=1)
        target = p[keep].copy()
        target[:, 2] += 0.5 * G * t[keep] ** 2
        coef, *_ = np.linalg.lstsq(a, target, rcond=None)
        pred = coef[0] + np.outer(t, coef[1])
        pred[:, 2] -= 0.5 * G * t ** 2
        res = np.linalg.norm(pred - p, axis=1)
        res[~keep] = -1.0
        worst = int(np.argmax(res))
        if res[worst] <= outlier_m or keep.sum() <= 3:
            break
        keep[worst] = False
    return coef[0], coef[1]


def intersect(p0: np.ndarray, v: np.ndarray, max_ttc_s: float) -> tuple[float, float, float] | None:
    """(y, z, t*) where the trajectory from p0, v (at t = 0) crosses x = 0, or None."""
    if v[0] >= -1e-3:
        return None
    ts = -p0[0] / v[0]
    if not 0.0 <= ts <= max_ttc_s:
        return None
    return float(p0[1] + v[1] * ts), float(p0[2] + v[2] * ts - 0.5 * G * ts * ts), float(ts)


@dataclass
class BaselineStats:
    windows: int = 0
    detected: int = 0
    fitted: int = 0
    fallback: int = 0
    notes: list = field(default_factory=list)

    def __str__(self):
        w = max(self.windows, 1)
        return (f'{self.windows} windows, ball detected in {100 * self.detected / w:.0f}%, '
                f'trajectory fitted in {100 * self.fitted / w:.0f}%, fallback in '
                f'{100 * self.fallback / w:.0f}%')


def predict_recording(frames: np.ndarray, t_mid_s: np.ndarray, t_end_s: np.ndarray,
                      window: np.ndarray, cam: CameraModel, params: BaselineParams,
                      stats: BaselineStats | None = None, factor: int = 4, x0: int = 0,
                      y0: int = 0) -> np.ndarray:
    """(T, 3) predictions (y m, z m, ttc s) for the windows of one recording, in order.

    ``frames`` (T, 80, 80); ``t_mid_s``, ``t_end_s`` the window middles and ends (s);
    ``window`` the grid indices (a gap restarts the history).
    """
    stats = stats if stats is not None else BaselineStats()
    out = np.empty((len(frames), 3))
    hist_t: list[float] = []
    hist_p: list[np.ndarray] = []
    hist_w: list[int] = []
    last = None  # (y, z, t_collision absolute)
    for i, frame in enumerate(frames):
        stats.windows += 1
        if i and window[i] - window[i - 1] != 1:  # a gap in the windows: start afresh
            hist_t, hist_p, hist_w, last = [], [], [], None
        det = detect(frame, params, factor, x0, y0)
        if det is not None:
            stats.detected += 1
            hist_t.append(float(t_mid_s[i]))
            hist_p.append(to_base(det, cam))
            hist_w.append(int(window[i]))
        while hist_w and window[i] - hist_w[0] >= params.history:
            hist_t.pop(0)
            hist_p.pop(0)
            hist_w.pop(0)
        hit = None
        if len(hist_t) >= params.min_fit:
            t_now = float(t_end_s[i])
            fit = fit_ballistic(np.array(hist_t) - t_now, np.array(hist_p), params.outlier_m)
            if fit is not None:
                hit = intersect(fit[0], fit[1], params.max_ttc_s)
            if hit is not None and math.hypot(hit[0], hit[1]) > params.max_offset_m:
                hit = None
        if hit is not None:
            stats.fitted += 1
            out[i] = hit
            last = (hit[0], hit[1], hit[2] + float(t_end_s[i]))
        else:
            stats.fallback += 1
            if last is not None:
                out[i] = (last[0], last[1], max(last[2] - float(t_end_s[i]), 0.0))
            else:
                out[i] = params.prior
    return out


def predict_cache(cache, rows: np.ndarray, params: BaselineParams | None = None,
                  calibrate: bool = True) -> tuple[np.ndarray, BaselineStats]:
    """Baseline predictions (N, 3) for cache ``rows`` (newest windows), causal per recording.

    Every recording is run from its first cached window in flight (the release), so the
    fit has the history of the throw; only ``rows`` are returned. Default parameters take the
    fallback ``prior`` from the median training target; with ``calibrate``, the size
    gain is first fitted on training windows (:func:`calibrate_size_gain`).
    """
    if params is None:
        train = cache.samples('train', 1)[:, 0]
        prior = tuple(float(v) for v in np.median(np.asarray(cache.targets)[train], axis=0)) \
            if len(train) else BaselineParams.prior
        params = BaselineParams(full_scale=cache.params.full_scale, prior=prior)
    if calibrate:
        gain = calibrate_size_gain(cache, params)
        params = BaselineParams(**{**params.__dict__, 'size_gain': gain})
    stats = BaselineStats()
    stats.notes.append(f'size gain {params.size_gain:.2f}')
    pred = _run(cache, np.asarray(cache.recording[rows]), params, stats)
    index = {int(r): i for i, r in enumerate(pred[0])}
    out = np.stack([pred[1][index[int(r)]] for r in rows])
    return out, stats


def _run(cache, recordings: np.ndarray, params: BaselineParams, stats: BaselineStats):
    """(rows, predictions) of every cached window in flight of the given recordings (from
    the release on: the baseline has no model of the thrower's hand)."""
    from eva_ros.stream.windows import binning

    rec_all = np.asarray(cache.recording)
    flying = np.asarray(cache.in_flight, bool)
    rows_out, preds = [], []
    w_us = cache.params.window_us
    for rec in sorted({int(r) for r in recordings}):
        rows = np.flatnonzero((rec_all == rec) & flying)
        rows = rows[np.argsort(np.asarray(cache.window[rows]), kind='stable')]
        meta = cache.recordings[rec].get('meta', {})
        cam = CameraModel.from_meta(meta)
        b = binning(cam.width, cam.height, 80)
        t_end = np.asarray(cache.t_end_ns[rows], np.float64) * 1e-9
        p = predict_recording(np.asarray(cache.events[rows], np.float32), t_end - 0.5e-6 * w_us,
                              t_end, np.asarray(cache.window[rows]), cam, params, stats,
                              b.factor, b.x0, b.y0)
        rows_out.append(rows)
        preds.append(p)
    if not rows_out:
        raise ConfigError('no recordings to run the baseline on')
    return np.concatenate(rows_out), np.concatenate(preds)


def calibrate_size_gain(cache, params: BaselineParams, split: str = 'train',
                        max_recordings: int = 40,
                        gains: tuple[float, ...] = SIZE_GAINS) -> float:
    """The size gain with the lowest median position error on up to ``max_recordings``
    training recordings (a camera calibration constant, not learning)."""
    rows = cache.samples(split, 1)[:, 0]
    if len(rows) == 0:
        return params.size_gain
    recs = sorted({int(r) for r in np.asarray(cache.recording[rows])})
    recs = recs[:: max(1, len(recs) // max_recordings)][:max_recordings]
    best, best_err = params.size_gain, math.inf
    true_all = np.asarray(cache.targets)
    for g in gains:
        p = BaselineParams(**{**params.__dict__, 'size_gain': float(g)})
        r, pred = _run(cache, np.array(recs), p, BaselineStats())
        err = float(np.median(np.linalg.norm(pred[:, :2] - true_all[r, :2], axis=1)))
        if err < best_err:
            best, best_err = float(g), err
    return best
