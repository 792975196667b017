"""Ball detections on cache windows, as the node makes them: a detector's outputs, and
those refined on each window's events at full resolution (read back from the bags).

Used by the evaluation (detector + tracker columns) and the learned sequence model's
features.
"""

from __future__ import annotations

import numpy as np

from eva_ros.errors import BagError, ConfigError, EvaError

DETECT_THRESHOLD = 0.5
"""visible_p from which a detector's window is a detection (the node's default)."""


def detector_outputs(pred, cache, rows: np.ndarray, batch: int = 256) -> np.ndarray:
    """A loaded ball detector's decoded outputs (N, 7), :data:`DETECT_OUTPUTS` order
    (probability; px), on cache rows ``rows``; NaN where a 25 Hz detector has no previous
    window of the same recording to stack."""
    from eva_ros.models.config import DETECT_OUTPUTS

    rows = np.asarray(rows, np.int64)
    k = pred.config.windows_stacked
    rec, win = np.asarray(cache.recording), np.asarray(cache.window)
    ok = np.ones(len(rows), bool)
    for j in range(1, k):
        prev = np.maximum(rows - j, 0)
        ok &= (rows - j >= 0) & (rec[prev] == rec[rows]) & (win[prev] == win[rows] - j)
    idx = np.stack([rows - (k - 1 - j) for j in range(k)], axis=1)[ok]
    res = np.empty((len(idx), len(DETECT_OUTPUTS)))
    for s in range(0, len(idx), batch):
        d = cache.gather(idx[s:s + batch])
        res[s:s + batch] = pred.predict_batch(events=d['events'], rgb=d['rgb'])
    out = np.full((len(rows), len(DETECT_OUTPUTS)), np.nan)
    out[ok] = res
    return out


def recording_events(path: str) -> np.ndarray:
    """All CD events (EVENT_DTYPE, t in us of sensor time, in stream order) of a bag's
    first event topic, decoded as the node decodes them (one stream, in order)."""
    from eva_ros.bag.reader import Bag
    from eva_ros.learn.dataset import EVENT_TYPES
    from eva_ros.stream.cdr import read_event_packet
    from eva_ros.stream.decode import StreamDecoder

    with Bag(path) as bag:
        topics = [t for t, i in bag.topics.items() if i.msgtype in EVENT_TYPES]
        if not topics:
            raise ConfigError(f'bag {path!r} has no EventPacket topic')
        decoder, parts = StreamDecoder(), []
        for r in bag.records(topics[:1]):
            f = read_event_packet(r.data)
            parts.append(decoder.decode(f.encoding, f.width, f.height, f.time_base,
                                        f.events)[0])
    from eva_ros.events import empty_events

    return np.concatenate(parts) if parts else empty_events()


def refined_outputs(cache, rows: np.ndarray, outputs: np.ndarray,
                    threshold: float = DETECT_THRESHOLD, config=None,
                    motion: bool = False) -> np.ndarray:
    """Detector ``outputs`` (N, 7) of cache ``rows`` with every detection (visible_p >=
    ``threshold``, finite) refined on its window's events at full resolution
    (:func:`eva_ros.track.refine.refine`; the events read back from each recording's bag,
    the manifest's ``path``): centre, radius and their SDs replaced, visible_p set to 0
    where the refinement finds no ball. The node does the same on the live window. With
    ``motion``: (N, 10), three more columns, the image velocity (du, dv px/s) and its SD
    of every refined detection that has one (NaN elsewhere).

    Raises:
        BagError: a recording's bag cannot be read.
    """
    from eva_ros.track.camera import CameraModel
    from eva_ros.track.refine import refine
    from eva_ros.track.tracker import BallDetection

    rows = np.asarray(rows, np.int64)
    out = np.array(outputs, np.float64, copy=True)
    det = (out[:, 0] >= threshold) & np.isfinite(out).all(axis=1)
    if motion:
        out = np.hstack((out, np.full((len(out), 3), np.nan)))
    rec = np.asarray(cache.recording)[rows]
    win = np.asarray(cache.window)[rows]
    w_us = int(cache.params.window_us)
    for r in sorted({int(v) for v in rec[det]}):
        meta = cache.recordings[r]
        cam = CameraModel.from_meta(meta.get('meta', {}))
        try:
            events = recording_events(meta['path'])
        except EvaError as exc:
            raise BagError(f"cannot refine the detections of {meta['name']}: {exc} (its bag "
                           'holds the events; --no-refine scores the detector as it is)') from None
        t = events['t']
        for i in np.flatnonzero(det & (rec == r)):
            lo, hi = np.searchsorted(t, [int(win[i]) * w_us, (int(win[i]) + 1) * w_us])
            found = refine(events[lo:hi], BallDetection(*out[i, 1:4]), cam.width, cam.height,
                           config)
            if found is None:
                out[i, 0] = 0.0
            else:
                out[i, 1:7] = (found.u, found.v, found.r, found.sigma_u, found.sigma_v,
                               found.sigma_r)
                if motion and found.du is not None:
                    out[i, 7:] = found.du, found.dv, found.sigma_d
    return out


def detections(pred, cache, threshold: float = DETECT_THRESHOLD, refine: bool = True,
               inputs=None):
    """The detections of a loaded ball detector ``pred`` as a function of cache rows (M,)
    to (M, 7) outputs, as the node makes them: :func:`detector_outputs` on ``inputs`` (the
    same windows through the detector's own RGB pairing; default ``cache``), then, with
    ``refine``, :func:`refined_outputs` on ``cache``'s windows at ``threshold``, with the
    image velocities (M, 10)."""
    source = cache if inputs is None else inputs

    def detect(rows: np.ndarray) -> np.ndarray:
        out = detector_outputs(pred, source, rows)
        return refined_outputs(cache, rows, out, threshold, motion=True) if refine else out

    return detect
