"""A learned temporal alternative to the tracker, for comparison: a recurrent head over
per-window features, trained on whole recordings.

**Features** of each window (:func:`window_features`, F = embed + 5):

- the embedding of the shipped events-only paper model (``evs.pt``: its encoder's
  output, the vector its last layer maps to y, z, TTC; frozen);
- the ball detection as the tracker gets it (the events-only detector ``evs_det.pt``,
  refined on the window's events, :func:`eva_ros.learn.detections.refined_outputs`):
  detected (0 / 1), u and v scaled to [-1, 1] over the sensor, ln r (px) / 4, and
  ln(1 + r) of nothing (0) where there is no detection.

**Net** (:class:`SequenceNet`): Linear(F, h) + tanh, a GRU(h, h), Linear(h, 3) to the
normalised targets (y, z, TTC; :class:`~eva_ros.models.config.TargetNorm` of the
training targets); causal: the prediction of window k depends on windows 0..k of its
recording only. Trained on the train split's recordings as sequences in window order
(the cached windows: TTC in (0, 3] s, after the release), L1 loss on every window,
Adam, the epoch with the lowest validation error kept.

It is run by ``eva_ros evaluate --sequence NAME=PATH``, recording by recording, and is
not a node model: the node's tracker (docs/tracker.md) is the product; this is the
comparison the issue asks for (docs/tracker.md, "A learned alternative").

    eva_ros sequence --data data/cache --out seq.pt [--epochs 300] [--hidden 16]

Chosen on val (mean position + TTC error beyond 0.5 m) among hidden 16 / 32 / 64 and
lr 1e-3 / 3e-3 at 300 full-batch epochs: hidden 16, lr 1e-3 (docs/tracker.md).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import time
from pathlib import Path

import numpy as np

from eva_ros.errors import ConfigError, EvaError, ModelLoadError, user_error

FORMAT = 'eva_ros.sequence'
FORMAT_VERSION = 1
EMBED_MODEL = 'eva_ros/models/shipped/evs.pt'
DETECTOR = 'eva_ros/models/shipped/evs_det.pt'
DETECTION_FEATURES = 5


def _digest(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _features_digest(path: str) -> str:
    """What a feature model's outputs depend on: its weights (the digest its checkpoint
    verifies on load) and its target normalisation; not the rest of its metadata (e.g.
    the training camera written into a detector later)."""
    from eva_ros.models.checkpoint import load_checkpoint

    ckpt = load_checkpoint(path)
    norm = ckpt.norm
    return hashlib.sha256(
        f'{ckpt.weights_sha256} {list(norm.low)} {list(norm.high)}'.encode()).hexdigest()


_FEATURE_MODELS = (('embed_model', EMBED_MODEL), ('detector', DETECTOR))


def window_features(cache, rows: np.ndarray, embed_model: str = EMBED_MODEL,
                    detector: str = DETECTOR, refine: bool = True,
                    batch: int = 256) -> np.ndarray:
    """Features (len(rows), F) float32 of cache ``rows`` (module doc).

    Raises:
        ModelLoadError: a model file that cannot be read.
        BagError: with ``refine``, a recording's bag that cannot be read.
    """
    import torch

    from eva_ros.learn.detections import detector_outputs, refined_outputs
    from eva_ros.models.backend import load_backend
    from eva_ros.models.checkpoint import load_model

    rows = np.asarray(rows, np.int64)
    net, ckpt = load_model(embed_model)
    if ckpt.config.modality != 'evs' or ckpt.config.task != 'regress' \
            or ckpt.config.windows_stacked != 1:
        raise ModelLoadError(f'{embed_model!r} is not a 50 Hz events-only collision model')
    emb = np.empty((len(rows), ckpt.config.embed), np.float32)
    with torch.no_grad():
        for s in range(0, len(rows), batch):
            d = cache.gather(rows[s:s + batch, None])
            emb[s:s + batch] = net.encoder(torch.from_numpy(d['events'])).numpy()
    det_model = load_backend(detector, backend='torch')
    try:
        out = detector_outputs(det_model, cache, rows)
    finally:
        det_model.close()
    if refine:
        out = refined_outputs(cache, rows, out)
    w, h = det_model.config.event_width, det_model.config.event_height
    found = (out[:, 0] >= 0.5) & np.isfinite(out).all(axis=1)
    det = np.zeros((len(rows), DETECTION_FEATURES), np.float32)
    det[found, 0] = 1.0
    det[found, 1] = (2 * out[found, 1] + 1) / w - 1
    det[found, 2] = (2 * out[found, 2] + 1) / h - 1
    det[found, 3] = np.log(np.maximum(out[found, 3], 0.5)) / 4
    det[found, 4] = np.log1p(out[found, 6]) / 2  # its SD: near the border, larger
    return np.concatenate([emb, det], axis=1)


def recordings_of(cache, rows: np.ndarray) -> list[np.ndarray]:
    """Per recording of ``rows``: all its cached rows in flight (from the release on: the
    windows the model is trained and run on), in window order."""
    rec = np.asarray(cache.recording)
    win = np.asarray(cache.window)
    flying = np.asarray(cache.in_flight, bool)
    out = []
    for r in sorted({int(v) for v in rec[np.asarray(rows, np.int64)]}):
        mine = np.flatnonzero((rec == r) & flying)
        out.append(mine[np.argsort(win[mine], kind='stable')])
    return out


def _net(features: int, hidden: int):
    import torch
    from torch import nn

    class SequenceNet(nn.Module):
        """Linear + tanh, GRU, Linear to 3 normalised targets (module doc)."""

        def __init__(self) -> None:
            super().__init__()
            self.inp = nn.Linear(features, hidden)
            self.gru = nn.GRU(hidden, hidden, batch_first=True)
            self.out = nn.Linear(hidden, 3)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            y, _ = self.gru(torch.tanh(self.inp(x)))
            return self.out(y)

    return SequenceNet()


def _padded(feats: np.ndarray, targets: np.ndarray | None, seqs: list[np.ndarray],
            where: dict[int, int]):
    """(B, T, F) features, (B, T, 3) targets, (B, T) mask of the sequences ``seqs``
    (cache rows; ``where`` maps a row to its index in ``feats``)."""
    t_max = max(len(s) for s in seqs)
    x = np.zeros((len(seqs), t_max, feats.shape[1]), np.float32)
    y = np.zeros((len(seqs), t_max, 3), np.float32)
    m = np.zeros((len(seqs), t_max), bool)
    for b, s in enumerate(seqs):
        idx = [where[int(r)] for r in s]
        x[b, :len(s)] = feats[idx]
        if targets is not None:
            y[b, :len(s)] = targets[idx]
        m[b, :len(s)] = True
    return x, y, m


def train(cache, features: np.ndarray, rows: np.ndarray, epochs: int = 300,
          hidden: int = 16, lr: float = 1e-3, seed: int = 0, log=print) -> dict:
    """Train on the train split's recordings, keep the epoch best on val; returns the
    checkpoint dict (:func:`save`). ``features`` (len(rows), F) are of cache ``rows``
    (all windows of the train and val recordings)."""
    import torch

    from eva_ros.models.config import TargetNorm

    torch.manual_seed(seed)
    where = {int(r): i for i, r in enumerate(rows)}
    split = np.asarray(cache.split_of)[np.asarray(cache.recording)]
    targets = np.asarray(cache.targets, np.float64)
    train_seqs = [s for s in recordings_of(cache, rows) if split[s[0]] == 'train']
    val_seqs = [s for s in recordings_of(cache, rows) if split[s[0]] == 'val']
    if not train_seqs or not val_seqs:
        raise ConfigError('the sequence model needs train and val recordings in the cache')
    norm = TargetNorm.from_targets(targets[np.concatenate(train_seqs)])
    lo, hi = np.asarray(norm.low), np.asarray(norm.high)

    def normed(t):
        return ((t - lo) / (hi - lo) * 2 - 1).astype(np.float32)

    all_t = targets[rows]
    xt, yt, mt = (torch.from_numpy(a) for a in _padded(features, normed(all_t), train_seqs,
                                                        where))
    xv, yv, mv = _padded(features, all_t.astype(np.float32), val_seqs, where)
    xv_t = torch.from_numpy(xv)
    net = _net(features.shape[1], hidden)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=1e-5)
    best, best_state, best_epoch, t0 = math.inf, None, -1, time.monotonic()
    for epoch in range(epochs):
        net.train()
        opt.zero_grad()
        loss = (net(xt) - yt).abs().mean(dim=2)[mt].mean()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        net.eval()
        with torch.no_grad():
            pv = (net(xv_t).numpy() + 1) / 2 * (hi - lo) + lo
        pos = np.hypot(*(pv[..., :2] - yv[..., :2]).transpose(2, 0, 1))[mv].mean()
        ttc = np.abs(pv[..., 2] - yv[..., 2])[mv].mean()
        score = pos + ttc  # m + s: equal weight to 100 mm and 100 ms
        if score < best:
            best, best_epoch = score, epoch
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        if epoch % 50 == 0 or epoch == epochs - 1:
            log(f'epoch {epoch:4d}: train L1 {loss.item():.4f}, val {1000 * pos:.0f} mm / '
                f'{1000 * ttc:.0f} ms ({time.monotonic() - t0:.0f} s)')
    log(f'best epoch {best_epoch}: val score {best:.3f}')
    return {'format': FORMAT, 'format_version': FORMAT_VERSION, 'hidden': hidden,
            'features': int(features.shape[1]), 'state_dict': best_state,
            'low': list(norm.low), 'high': list(norm.high), 'best_epoch': best_epoch,
            **{f'{key}_features_sha256': _features_digest(file) for key, file in _FEATURE_MODELS}}


def save(ckpt: dict, path: str) -> None:
    from eva_ros.models.checkpoint import atomic_torch_save

    atomic_torch_save(ckpt, path)


def load(path: str) -> dict:
    """A sequence checkpoint, checked (format, its feature models unchanged).

    Raises:
        ModelLoadError: missing, not a sequence checkpoint, or made with other models.
    """
    import torch

    if not Path(path).is_file():
        raise ModelLoadError(f'sequence checkpoint {path!r} does not exist')
    try:
        raw = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:  # corrupt file: one line
        raise ModelLoadError(f'sequence checkpoint {path!r} is unreadable: '
                             f'{type(exc).__name__}') from None
    if not isinstance(raw, dict) or raw.get('format') != FORMAT:
        raise ModelLoadError(f'{path!r} is not an eva_ros sequence checkpoint')
    for key, file in _FEATURE_MODELS:
        # the weights and normalisation its features came from (older checkpoints: the
        # whole file)
        same = (raw[f'{key}_features_sha256'] == _features_digest(file)
                if f'{key}_features_sha256' in raw else raw.get(f'{key}_sha256') == _digest(file))
        if not same:
            raise ModelLoadError(f'sequence checkpoint {path!r} was trained on other features '
                                 f'({file} has changed since): retrain it')
    return raw


def predict(ckpt: dict, cache, rows: np.ndarray, features: np.ndarray | None = None,
            refine: bool = True) -> np.ndarray:
    """Predictions (len(rows), 3) y m, z m, TTC s of cache ``rows``: each recording run
    from its first cached window, in order."""
    import torch

    rows = np.asarray(rows, np.int64)
    seqs = recordings_of(cache, rows)
    all_rows = np.concatenate(seqs) if seqs else np.zeros(0, np.int64)
    if features is None:
        features = window_features(cache, all_rows, refine=refine)
    where = {int(r): i for i, r in enumerate(all_rows)}
    net = _net(ckpt['features'], ckpt['hidden'])
    net.load_state_dict(ckpt['state_dict'])
    net.eval()
    lo, hi = np.asarray(ckpt['low']), np.asarray(ckpt['high'])
    x, _, m = _padded(features, None, seqs, where)
    with torch.no_grad():
        p = (net(torch.from_numpy(x)).numpy() + 1) / 2 * (hi - lo) + lo
    out = np.empty((len(all_rows), 3))
    out[[where[int(r)] for s in seqs for r in s]] = p[m]
    return out[[where[int(r)] for r in rows]]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='eva_ros sequence', description=__doc__.split('\n')[0])
    parser.add_argument('--data', required=True, help='dataset cache folder')
    parser.add_argument('--out', required=True, help='checkpoint to write')
    parser.add_argument('--epochs', type=int, default=300)
    parser.add_argument('--hidden', type=int, default=16)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    try:
        from eva_ros.learn.dataset import Cache

        if args.epochs < 1 or args.hidden < 1:
            raise ConfigError(f'--epochs {args.epochs} and --hidden {args.hidden} must be >= 1')
        cache = Cache(args.data)
        rows = np.concatenate(recordings_of(cache, cache.samples(['train', 'val'], 1)[:, 0]))
        print(f'features of {len(rows)} windows (embedding, refined detection)...', flush=True)
        feats = window_features(cache, rows)
        ckpt = train(cache, feats, rows, args.epochs, args.hidden, seed=args.seed)
        save(ckpt, args.out)
        print(f'wrote {args.out}')
    except EvaError as exc:
        return user_error('eva_ros sequence', exc)
    return 0
