"""``eva_ros train``: train an EVS, RGB or Fusion model on a dataset cache.

The paper's recipe: MSE on the collision point and on the time to collision (targets
min-max normalised, ranges stored in the checkpoint), Adam (lr 1e-4, weight decay
1e-5), batch 16, gradient-norm clipping, ReduceLROnPlateau (patience 5, factor 0.1)
and early stopping (patience 10) on the validation loss, stochastic weight averaging
(from ``--swa-start`` of the epochs or of the ``--max-minutes`` budget, or the first LR
reduction, whichever comes first; the SWA model is kept when it validates better than
the best single epoch), dropout 0.5 at every stage. Event augmentations of the
reference code: uniform integer noise of +-5 counts per bin (in scaled units:
5 / full_scale) and dropping 20 % of the binned pixels, each applied to a sample with
probability ``--aug-p``.

Speed on a small CPU: the cache is memory-mapped and batches are gathered on a
background thread; the network runs channels-last; bf16 autocast is used when a short
measurement at start shows it is faster (``--bf16 auto``; the result is printed).

Compressed variants (eva_ros.models.compress): ``--quant lsq+:4`` (LSQ+, 2 to 8 bits) or
``--binary irnet`` (dorefa, irnet, irnet*, reactnet); first convolution and output
layer stay at 8 bits unless the value ends in ``:all``. ``--init FLOAT.pt`` starts
from a trained float model (its config and target ranges are kept); ReActNet needs it
and learns from it (distillation: MSE to the float model's outputs instead of the
targets). IR-Net's EDE schedule follows the epochs; LSQ+ scales and offsets are
initialised from the first training batches; compressed models train in fp32.

Ball detector (``--task detect``, with ``--modality evs`` or ``fusion``): the same
networks with 7 outputs (:data:`eva_ros.models.config.DETECT_RAW`), trained per window
on the cache's ball targets (:func:`eva_ros.learn.dataset.ball_targets`): binary cross
entropy on visibility over all windows plus the Gaussian negative log-likelihood of the
normalised centre u, v and of ln r under the predicted standard deviations, over the
windows that show the ball (:func:`detect_losses`). Validation reports visibility
accuracy, the mean centre error (px) and radius error (px) over the windows showing the
ball; the plateau schedule, early stopping and model selection follow the combined
score :func:`detection_score` (px; a wrong visibility call counts ``--miss-px``). The
rest of the recipe (optimiser, SWA, augmentations, dropout) is the regression models'.
The events-only detector has the paper's EVS encoder; the events + RGB one defaults to
encoders of half the channels (:data:`eva_ros.models.config.SMALL_CHANNELS`, ``--channels``
to change), so that its int8 graph (``eva_ros int8``) runs in under 1 ms at batch 1 on
one core, as the EVS detector's does.

Outputs: ``OUT`` (the selected model), ``OUT.state.pt`` (last epoch, for ``--resume``),
``OUT.metrics.csv`` (one row per epoch). Multi-process (DDP) training is the same
command under torchrun, e.g. ``torchrun --standalone --nproc-per-node 4 -m eva_ros.learn.train
--data CACHE --modality fusion --out fusion.pt``: each process takes a disjoint share
of every epoch, gradients are averaged, rank 0 writes the files.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import queue
import sys
import threading
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch.nn import functional

from eva_ros.errors import ConfigError, EvaError, user_error
from eva_ros.models.config import (
    LOG_SIGMA_RANGE,
    MODALITIES,
    SMALL_CHANNELS,
    TASKS,
    DetectionCoding,
    ModelConfig,
    TargetNorm,
)
from eva_ros.models.spec import CompressionSpec

if TYPE_CHECKING:
    from eva_ros.learn.dataset import Cache
    from eva_ros.models.checkpoint import Checkpoint


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (saved in the resume state)."""

    data: str = ''
    out: str = 'model.pt'
    modality: str = 'evs'
    task: str = 'regress'  # 'regress' (collision point and time) or 'detect' (ball detector)
    windows_stacked: int = 1
    # conv channels of each branch; (): the paper's, for a fusion detector SMALL_CHANNELS
    channels: tuple[int, ...] = ()
    epochs: int = 100
    batch_size: int = 16
    lr: float = 1e-4
    weight_decay: float = 1e-5
    grad_clip: float = 1.0  # max gradient norm
    plateau_patience: int = 5
    plateau_factor: float = 0.1
    early_stop_patience: int = 10
    swa_start: float = 0.75  # fraction of the epochs (or time budget) before SWA averages
    dropout: float = 0.5
    time_weight: float = 1.0  # loss = MSE(y, z) + time_weight * MSE(ttc), normalised units
    miss_px: float = 32.0  # detector: a wrong visibility call in the selection score, px
    noise_counts: int = 5  # event noise amplitude, counts per bin
    drop_pixels: float = 0.2  # share of binned pixels dropped
    aug_p: float = 0.5  # probability per sample of each augmentation
    rgb_jitter: float = 0.0  # RGB photometric jitter strength (0: none; e.g. 0.3)
    epoch_windows: int = 0  # training samples per epoch (random subset); 0: all
    val_windows: int = 0  # validation samples (fixed subset); 0: all
    train_split: str = 'train'
    val_split: str = 'val'
    seed: int = 1234
    deterministic: bool = False
    threads: int = 0  # torch CPU threads; 0: torch's default
    bf16: str = 'auto'  # 'auto' (measure), 'on', 'off'
    device: str = 'auto'  # 'auto' (cuda if present), 'cpu', 'cuda'
    max_minutes: float = 0.0  # wall-time budget; 0: none
    progress: bool = True
    # a spec string of eva_ros.models.spec ('lsq+:4', 'binary:irnet'); '': float
    compression: str = ''
    init: str = ''  # float checkpoint to start from (ReActNet: also the teacher)
    init_events: str = ''  # fusion: EVS checkpoint whose encoder starts the event branch
    init_rgb: str = ''  # fusion: RGB checkpoint whose encoder starts the RGB branch
    freeze_branches: bool = False  # fusion: keep the branches started from --init-* fixed

    def __post_init__(self):
        if self.modality not in MODALITIES:
            raise ConfigError(f'unknown modality {self.modality!r}; expected one of {MODALITIES}')
        if self.task not in TASKS:
            raise ConfigError(f'unknown task {self.task!r}; expected one of {TASKS}')
        object.__setattr__(self, 'channels', tuple(int(c) for c in self.channels))
        if self.task == 'detect' and self.compression:
            raise ConfigError('a ball detector trains in float (its int8 graph: eva_ros int8); '
                              'give no --quant or --binary')
        if self.bf16 not in ('auto', 'on', 'off'):
            raise ConfigError(f"bf16 must be 'auto', 'on' or 'off', got {self.bf16!r}")
        if self.device not in ('auto', 'cpu', 'cuda'):
            raise ConfigError(f"device must be 'auto', 'cpu' or 'cuda', got {self.device!r}")
        for name in ('epochs', 'batch_size'):
            if getattr(self, name) < 1:
                raise ConfigError(f'{name} must be >= 1, got {getattr(self, name)!r}')
        for name in ('drop_pixels', 'aug_p', 'rgb_jitter'):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f'{name} must be in [0, 1], got {getattr(self, name)!r}')
        if self.compression:
            from eva_ros.models.spec import CompressionSpec

            spec = CompressionSpec.parse(self.compression)
            if spec.method == 'reactnet' and not self.init:
                raise ConfigError('ReActNet distils from a float model: give --init FLOAT.pt')
        elif self.init:
            raise ConfigError('--init starts a compressed model from a float one; give '
                              '--quant or --binary too')
        if (self.init_events or self.init_rgb) and self.modality != 'fusion':
            raise ConfigError('--init-events / --init-rgb start the branches of a fusion '
                              f'model; this run trains modality {self.modality!r}')
        if self.freeze_branches and not (self.init_events or self.init_rgb):
            raise ConfigError('--freeze-branches keeps the branches started by --init-events '
                              '/ --init-rgb fixed; give at least one of them')


# ----------------------------------------------------------------------------- data


def augment_events(ev: torch.Tensor, gen: torch.Generator, noise_units: float,
                   noise_counts: int, drop: float, p: float) -> torch.Tensor:
    """The reference code's event augmentations on a batch (B, k, H, W) in [-1, 1].

    With probability ``p`` per sample, add uniform integer noise in
    [-noise_counts, noise_counts] counts (one count = ``noise_units`` scaled units);
    independently with probability ``p``, zero a share ``drop`` of the bins. The
    result is clipped to [-1, 1] again.
    """
    b = ev.shape[0]
    per_sample = (b,) + (1,) * (ev.dim() - 1)
    if noise_counts > 0:
        noisy = (torch.rand(b, generator=gen) < p).view(per_sample)
        noise = torch.randint(-noise_counts, noise_counts + 1, ev.shape, generator=gen)
        ev = torch.where(noisy, ev + noise.to(ev.dtype) * noise_units, ev)
    if drop > 0:
        dropped = (torch.rand(b, generator=gen) < p).view(per_sample)
        gone = torch.rand(ev.shape, generator=gen) < drop
        ev = torch.where(dropped & gone, torch.zeros((), dtype=ev.dtype), ev)
    return ev.clamp(-1.0, 1.0)


def augment_rgb(rgb: torch.Tensor, gen: torch.Generator, jitter: float,
                p: float) -> torch.Tensor:
    """Photometric jitter of a batch of RGB inputs (B, 3k, H, W) in [-1, 1], so that a
    room's colours and light stop identifying its recording: with probability ``p`` per
    sample, contrast about the sample's mean x U(1 - j, 1 + j), a gain per colour channel
    x U(1 - j, 1 + j) and a brightness offset U(-j, j), then clipped to [-1, 1]. Samples
    without a frame (all zeros, the missing-image policy) are left alone."""
    if jitter <= 0:
        return rgb
    b = rgb.shape[0]

    def u(*shape):
        return (torch.rand(shape, generator=gen) * 2 - 1) * jitter

    on = (torch.rand(b, generator=gen) < p) & (rgb.reshape(b, -1).abs().amax(1) > 0)
    mean = rgb.mean(dim=(1, 2, 3), keepdim=True)
    contrast = 1 + u(b, 1, 1, 1)
    gain = 1 + u(b, 3, 1, 1).repeat(1, rgb.shape[1] // 3, 1, 1)  # same cast per stacked frame
    out = ((rgb - mean) * contrast + mean) * gain + u(b, 1, 1, 1)
    return torch.where(on.view(b, 1, 1, 1), out.clamp(-1.0, 1.0), rgb)


class BatchLoader:
    """Batches from a :class:`eva_ros.learn.dataset.Cache`, gathered on a background thread.

    Each epoch draws its own permutation (seeded by seed and epoch, so runs and
    resumes are reproducible); under DDP each rank takes every world-th sample. With
    ``detection`` (a ball detector's coding), batches also hold the ball targets:
    ``ball_visible`` (B,) bool, ``ball_targets`` (B, 3) u_norm, v_norm, ln r (0 where the
    ball is not visible), ``ball_uv`` (B, 2) and ``ball_radius`` (B,) px (NaN there).
    """

    def __init__(self, cache, samples: np.ndarray, batch: int, *, shuffle: bool, seed: int,
                 norm: TargetNorm, augment: dict | None = None, drop_last: bool = False,
                 limit: int = 0, rank: int = 0, world: int = 1, prefetch: int = 6,
                 detection: DetectionCoding | None = None):
        self.cache, self.samples, self.batch = cache, samples, batch
        self.shuffle, self.seed, self.norm, self.augment = shuffle, seed, norm, augment
        self.drop_last, self.limit, self.rank, self.world = drop_last, limit, rank, world
        self.prefetch, self.detection = prefetch, detection

    def order(self, epoch: int) -> np.ndarray:
        idx = np.arange(len(self.samples))
        if self.shuffle:
            idx = np.random.default_rng([self.seed, epoch]).permutation(idx)
        if self.limit:
            idx = idx[: self.limit]
        share = len(idx) // self.world if self.world > 1 else len(idx)
        return idx[self.rank::self.world][:share]

    def __len__(self):
        n = len(self.order(0))
        return n // self.batch if self.drop_last else math.ceil(n / self.batch)

    def _make(self, rows: np.ndarray, gen: torch.Generator | None) -> dict:
        d = self.cache.gather(self.samples[rows])
        out = {'events': torch.from_numpy(d['events']), 'rgb': torch.from_numpy(d['rgb']),
               'targets': torch.from_numpy(d['targets']),
               'distance': torch.from_numpy(d['distance'])}
        out['norm_targets'] = self.norm.normalise(out['targets'])
        if self.detection is not None:
            uv, radius = d['ball_uv'].astype(np.float32), d['ball_radius'].astype(np.float32)
            coded = np.nan_to_num(self.detection.encode(uv, radius), nan=0.0)
            out.update(ball_visible=torch.from_numpy(d['ball_visible'].astype(bool)),
                       ball_targets=torch.from_numpy(coded.astype(np.float32)),
                       ball_uv=torch.from_numpy(uv), ball_radius=torch.from_numpy(radius))
        if gen is not None and self.augment:
            if self.augment.get('events'):
                out['events'] = augment_events(out['events'], gen, **self.augment['events'])
            if self.augment.get('rgb'):
                out['rgb'] = augment_rgb(out['rgb'], gen, **self.augment['rgb'])
        return out

    def epoch(self, epoch: int):
        """Iterator over the batches of ``epoch`` (a background thread fills a queue)."""
        order = self.order(epoch)
        stops = range(0, len(order) - (self.batch - 1 if self.drop_last else 0), self.batch)
        gen = torch.Generator().manual_seed(self.seed * 1000 + epoch * 10 + self.rank)
        q: queue.Queue = queue.Queue(self.prefetch)
        stop = threading.Event()
        done = object()

        def work():
            try:
                for s in stops:
                    if stop.is_set():
                        return
                    q.put(self._make(order[s:s + self.batch], gen if self.augment else None))
                q.put(done)
            except BaseException as exc:  # handed to the consumer, raised there
                q.put(exc)

        thread = threading.Thread(target=work, daemon=True, name='batch-loader')
        thread.start()
        try:
            while True:
                item = q.get()
                if item is done:
                    return
                if isinstance(item, BaseException):
                    raise item
                yield item
        finally:
            stop.set()
            while thread.is_alive():  # unblock a producer waiting on a full queue
                try:
                    q.get_nowait()
                except queue.Empty:
                    thread.join(0.05)


# ----------------------------------------------------------------------------- training


# a fusion model's branches: the TrainConfig field naming the trained model that starts it,
# that model's modality, the branch attribute and the input contract it must share
BRANCHES = (('init_events', 'evs', 'event_encoder', 'event_scaling'),
            ('init_rgb', 'rgb', 'rgb_encoder', 'rgb_scaling'))


def load_branches(model: torch.nn.Module, cfg: ModelConfig, events: str = '',
                  rgb: str = '') -> list[str]:
    """Start a fusion model's event / RGB branch from the encoder of a trained EVS / RGB
    checkpoint (its attention and output layer stay as initialised). The checkpoints must
    have the fusion model's encoder architecture, window stacking and input contract.
    Returns one line per branch loaded.

    Raises:
        ConfigError: a checkpoint of the wrong modality, architecture or input contract.
        ModelLoadError: a missing or corrupt checkpoint.
    """
    from eva_ros.models.checkpoint import load_checkpoint

    lines = []
    for path, (_, modality, branch, contract) in zip((events, rgb), BRANCHES):
        if not path:
            continue
        ck = load_checkpoint(path)
        c = ck.config
        if c.modality != modality or c.compression:
            raise ConfigError(f'{path!r} holds a {c.name} model; the {branch} starts from a '
                              f'float {modality} one')
        for field in ('windows_stacked', 'in_size', 'channels', 'pool_after', 'hidden',
                      'embed', 'negative_slope', contract):
            if getattr(c, field) != getattr(cfg, field):
                raise ConfigError(f'{path!r} has {field} {getattr(c, field)!r}, the fusion '
                                  f'model {getattr(cfg, field)!r}')
        state = {k[len('encoder.'):]: v for k, v in ck.state_dict.items()
                 if k.startswith('encoder.')}
        getattr(model, branch).load_state_dict(state, strict=True)
        lines.append(f'{branch} from {path} ({c.name}, val {ck.metrics.get("val_pos_mm", 0):.0f}'
                     ' mm)')
    return lines


def frozen_branches(model: torch.nn.Module, tc: TrainConfig) -> list[torch.nn.Module]:
    """With ``tc.freeze_branches``, the fusion branches started from a trained model, their
    parameters fixed (no gradient); the caller keeps them in eval mode while training."""
    if not tc.freeze_branches:
        return []
    out = [getattr(model, branch) for field, _, branch, _ in BRANCHES if getattr(tc, field)]
    for branch in out:
        branch.requires_grad_(False)
    return out


def _param_groups(model: torch.nn.Module, weight_decay: float) -> list[dict]:
    """The weights with weight decay; quantizer scales and offsets (LSQ+ log_s, beta)
    without it: decay would pull log_s towards 0, i.e. every scale towards 1."""
    from eva_ros.models.compress.quantizers import LsqPlusQuantizer

    quant = {id(p) for m in model.modules() if isinstance(m, LsqPlusQuantizer)
             for p in m.parameters(recurse=False)}  # fmt: skip
    params = [p for p in model.parameters() if p.requires_grad]
    groups = [{'params': [p for p in params if id(p) not in quant], 'weight_decay': weight_decay}]
    if quant:
        groups.append({'params': [p for p in params if id(p) in quant], 'weight_decay': 0.0})
    return groups


def _inputs(batch: dict, cfg: ModelConfig, device) -> list[torch.Tensor]:
    return [batch[n].to(device, non_blocking=True).contiguous(memory_format=torch.channels_last)
            for n in cfg.input_names]


def _losses(out: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    pos = functional.mse_loss(out[:, :2], target[:, :2])
    return pos, functional.mse_loss(out[:, 2], target[:, 2])


def detect_losses(out: torch.Tensor, visible: torch.Tensor,
                  target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A ball detector's (visibility loss, position loss) on raw outputs ``out`` (B, 7)
    (:data:`eva_ros.models.config.DETECT_RAW`), ``visible`` (B,) bool and ``target``
    (B, 3) u_norm, v_norm, ln r: the mean binary cross entropy of the visibility logit
    over all windows, and over the windows showing the ball the Gaussian negative
    log-likelihood of the three, summed, sum_i ((t_i - mu_i) / sigma_i)^2 / 2 + ln sigma_i
    (without the constant; ln sigma clamped to LOG_SIGMA_RANGE, as the decoding does).
    The position loss is 0 on a batch without the ball."""
    bce = functional.binary_cross_entropy_with_logits(out[:, 0], visible.to(out.dtype))
    seen = out[visible]
    if len(seen) == 0:
        return bce, out[:, 1:].sum() * 0.0  # keeps the graph (DDP wants every gradient)
    log_sigma = seen[:, 4:7].clamp(*LOG_SIGMA_RANGE)
    z = (target[visible] - seen[:, 1:4]) * torch.exp(-log_sigma)
    return bce, (0.5 * z * z + log_sigma).sum(dim=1).mean()


def detection_score(accuracy: float, centre_px: float, radius_px: float,
                    miss_px: float) -> float:
    """The detector's selection score (px, lower is better): mean centre error plus mean
    radius error over the windows showing the ball, plus ``miss_px`` times the share of
    wrong visibility calls (a missed or imagined ball costs like a ``miss_px`` error). A
    NaN error (no window shows the ball) counts 0."""
    return (0.0 if math.isnan(centre_px) else centre_px) + \
        (0.0 if math.isnan(radius_px) else radius_px) + miss_px * (1.0 - accuracy)


def _autocast(device: torch.device, bf16: bool):
    return torch.autocast(device.type, dtype=torch.bfloat16) if bf16 else nullcontext()


def measure_bf16(cfg: ModelConfig, batch: int, device: torch.device, steps: int = 3,
                 rounds: int = 3) -> tuple[float, float]:
    """(fp32, bf16-autocast) seconds per training step of a fresh model on random inputs.

    The two modes alternate for ``rounds`` rounds of ``steps`` steps and the fastest
    round of each counts, so that a burst of load from other processes does not decide.
    Runs under a forked RNG, on its own models and optimizers: the real run is unaffected.
    """
    from eva_ros.models.build import build_model
    from eva_ros.models.nets import example_inputs

    with torch.random.fork_rng(devices=[]):
        setups = []
        for bf16 in (False, True):
            model = build_model(cfg).to(device).to(memory_format=torch.channels_last).train()
            opt = torch.optim.Adam(model.parameters(), 1e-4)
            xs = [x.uniform_(-1, 1).to(device).contiguous(memory_format=torch.channels_last)
                  for x in example_inputs(cfg, batch)]
            setups.append((bf16, model, opt, xs))
        y = torch.zeros(batch, len(cfg.outputs), device=device)
        best = [math.inf, math.inf]

        def step(bf16, model, opt, xs):
            with _autocast(device, bf16):
                out = model(*xs)
            loss = functional.mse_loss(out.float(), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        for setup in setups:  # warm-up (oneDNN primitive creation)
            step(*setup)
            step(*setup)
        for _ in range(rounds):
            for i, setup in enumerate(setups):
                if device.type == 'cuda':
                    torch.cuda.synchronize()
                t0 = time.perf_counter()
                for _ in range(steps):
                    step(*setup)
                if device.type == 'cuda':
                    torch.cuda.synchronize()
                best[i] = min(best[i], (time.perf_counter() - t0) / steps)
    return best[0], best[1]


@torch.no_grad()
def evaluate_loader(model, loader: BatchLoader, cfg: ModelConfig, norm: TargetNorm, device,
                    bf16: bool, time_weight: float, dist=None) -> dict:
    """Validation loss (normalised units) and mean errors (m, s) over ``loader``."""
    model.eval()
    sums = torch.zeros(5, dtype=torch.float64)  # n, pos mse, ttc mse, pos err m, ttc err s
    for batch in loader.epoch(0):
        with _autocast(device, bf16):
            out = model(*_inputs(batch, cfg, device))
        out = out.float().cpu()
        lp, lt = _losses(out, batch['norm_targets'])
        phys = norm.denormalise(out)
        err = phys - batch['targets']
        n = len(out)
        sums += torch.tensor([n, lp.item() * n, lt.item() * n,
                              err[:, :2].norm(dim=1).sum().item(), err[:, 2].abs().sum().item()],
                             dtype=torch.float64)
    if dist is not None:
        dist.all_reduce(sums)
    n = max(sums[0].item(), 1.0)
    pos, ttc = sums[1].item() / n, sums[2].item() / n
    return {'val_loss': pos + time_weight * ttc, 'val_pos_loss': pos, 'val_ttc_loss': ttc,
            'val_pos_mm': 1e3 * sums[3].item() / n, 'val_ttc_ms': 1e3 * sums[4].item() / n,
            'val_samples': int(sums[0].item())}


@torch.no_grad()
def evaluate_detector(model, loader: BatchLoader, cfg: ModelConfig, device, bf16: bool,
                      miss_px: float, dist=None) -> dict:
    """A ball detector's validation over ``loader`` (built with ``detection``): loss (the
    training loss, :func:`detect_losses`) and its two parts; visibility accuracy (p > 0.5
    against the target); over the windows showing the ball, the mean centre error
    ``val_centre_px`` (Euclidean, sensor px), mean |radius error| ``val_radius_px`` (px)
    and the RMS of the centre errors over their predicted sigmas ``val_centre_z`` (about
    1 when the sigmas are right); the selection score ``val_score_px``
    (:func:`detection_score`)."""
    model.eval()
    coding = cfg.detection
    # n, bce sum, nll sum, correct, visible, centre err sum, radius err sum, z^2 sum
    sums = torch.zeros(8, dtype=torch.float64)
    for batch in loader.epoch(0):
        with _autocast(device, bf16):
            out = model(*_inputs(batch, cfg, device))
        out = out.float().cpu()
        vis = batch['ball_visible']
        bce, nll = detect_losses(out, vis, batch['ball_targets'])
        dec = coding.decode(out)
        n, n_vis = len(out), int(vis.sum())
        correct = ((dec[:, 0] > 0.5) == vis).sum().item()
        d_uv = dec[vis, 1:3] - batch['ball_uv'][vis]
        sums += torch.tensor([n, bce.item() * n, nll.item() * n_vis, correct, n_vis,
                              d_uv.norm(dim=1).sum().item(),
                              (dec[vis, 3] - batch['ball_radius'][vis]).abs().sum().item(),
                              (d_uv / dec[vis, 4:6]).square().sum().item()],
                             dtype=torch.float64)
    if dist is not None:
        dist.all_reduce(sums)
    n, n_vis = max(sums[0].item(), 1.0), sums[4].item()
    per_visible = (lambda v: v / n_vis) if n_vis else (lambda v: math.nan)
    bce, nll = sums[1].item() / n, per_visible(sums[2].item())
    acc, centre, radius = sums[3].item() / n, per_visible(sums[5].item()), \
        per_visible(sums[6].item())
    return {'val_loss': bce + (0.0 if math.isnan(nll) else nll), 'val_bce': bce, 'val_nll': nll,
            'val_vis_acc': acc, 'val_centre_px': centre, 'val_radius_px': radius,
            'val_centre_z': math.sqrt(per_visible(sums[7].item()) / 2.0),
            'val_score_px': detection_score(acc, centre, radius, miss_px),
            'val_samples': int(sums[0].item()), 'val_visible': int(n_vis)}


def update_bn(model, loader: BatchLoader, cfg: ModelConfig, device, bf16: bool,
              max_batches: int = 200):
    """Recompute batch-norm statistics of ``model`` (the SWA model) on training batches;
    a batch norm whose parameters are fixed (a frozen branch) keeps its statistics."""
    bns = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)
           and (m.weight is None or m.weight.requires_grad)]
    if not bns:
        return
    momenta = {}
    for bn in bns:
        bn.reset_running_stats()
        momenta[bn] = bn.momentum
        bn.momentum = None  # cumulative average over the batches seen
    model.train()
    with torch.no_grad():
        for i, batch in enumerate(loader.epoch(0)):
            if i >= max_batches:
                break
            with _autocast(device, bf16):
                model(*_inputs(batch, cfg, device))
    for bn in bns:
        bn.momentum = momenta[bn]


def _setup_distributed(tc: TrainConfig):
    """(rank, world, device, dist module or None) from torchrun's environment."""
    want_cuda = tc.device == 'cuda' or (tc.device == 'auto' and torch.cuda.is_available())
    if tc.device == 'cuda' and not torch.cuda.is_available():
        raise ConfigError("device 'cuda' requested but no CUDA device is available")
    world = int(os.environ.get('WORLD_SIZE', '1'))
    if world <= 1:
        return 0, 1, torch.device('cuda' if want_cuda else 'cpu'), None
    import torch.distributed as dist

    local = int(os.environ.get('LOCAL_RANK', '0'))
    if want_cuda:
        torch.cuda.set_device(local)
    dist.init_process_group('nccl' if want_cuda else 'gloo')
    device = torch.device('cuda', local) if want_cuda else torch.device('cpu')
    return dist.get_rank(), dist.get_world_size(), device, dist


def _broadcast(value: float, dist, device) -> float:
    if dist is None:
        return value
    t = torch.tensor([float(value)], dtype=torch.float64,
                     device=device if device.type == 'cuda' else 'cpu')
    dist.broadcast(t, 0)
    return t.item()


def _paths(out: str) -> tuple[Path, Path, Path]:
    out_p = Path(out)
    stem = out_p.with_suffix('') if out_p.suffix == '.pt' else out_p
    return out_p, Path(f'{stem}.state.pt'), Path(f'{stem}.metrics.csv')


def event_scaling(full_scale: float, window_us: int, stack: int) -> str:
    """The event tensor contract as JSON (the fields of stream.windows.EventTensorConfig)."""
    return json.dumps({'full_scale': float(full_scale), 'size': 80, 'stack': int(stack),
                       'window_us': int(window_us)}, sort_keys=True)


def rgb_scaling() -> str:
    """The image contract as JSON (eva_ros.stream.image.ImageConfig, as the dataset used it)."""
    from eva_ros.stream.image import ImageConfig

    return json.dumps(ImageConfig().to_dict(), sort_keys=True)


CSV_HEADER = ('epoch,lr,train_loss,train_pos_loss,train_ttc_loss,val_loss,val_pos_loss,'
              'val_ttc_loss,val_pos_mm,val_ttc_ms,swa,seconds')
DETECT_VAL = ('val_loss', 'val_bce', 'val_nll', 'val_vis_acc', 'val_centre_px',
              'val_radius_px', 'val_centre_z', 'val_score_px')
"""A detector's validation metrics in its metrics CSV (:func:`evaluate_detector`)."""
DETECT_CSV_HEADER = ','.join(('epoch', 'lr', 'train_loss', 'train_bce', 'train_nll',
                              *DETECT_VAL, 'swa', 'seconds'))


def _start_csv(path: Path, start_epoch: int, header: str = CSV_HEADER):
    """A new metrics CSV, or on resume the old one without rows past ``start_epoch``."""
    rows = []
    if start_epoch and path.is_file():
        rows = [r for r in path.read_text().splitlines()[1:]
                if r and int(r.split(',')[0]) <= start_epoch]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('\n'.join([header, *rows]) + '\n')


# ----------------------------------------------------------------------------- the recipe's steps


@dataclass(frozen=True)
class Process:
    """This process of the run: its rank among ``world`` processes (1: no DDP), its
    device, ``torch.distributed`` (None without DDP), its log (silent off rank 0) and the
    ``time.monotonic()`` of its start (s)."""

    rank: int
    world: int
    device: torch.device
    dist: Any
    say: Callable[..., None]
    t_start: float

    @property
    def main(self) -> bool:
        """Rank 0, the process that writes the files."""
        return self.rank == 0

    def elapsed(self, earlier: float) -> float:
        """Wall time of the run (s): ``earlier`` (s, before a resume) plus this process's."""
        return earlier + time.monotonic() - self.t_start


def start_process(tc: TrainConfig, log: Callable[..., None]) -> Process:
    """Join DDP (under torchrun), set the CPU threads and determinism, seed torch and numpy
    with ``tc.seed`` + rank (each rank its own dropout masks).

    Raises:
        ConfigError: device 'cuda' asked for without a CUDA device.
    """
    t_start = time.monotonic()
    rank, world, device, dist = _setup_distributed(tc)
    say = log if rank == 0 else (lambda *a, **k: None)
    if tc.threads > 0:
        torch.set_num_threads(tc.threads)
    if tc.deterministic:
        torch.use_deterministic_algorithms(True)
        os.environ.setdefault('CUBLAS_WORKSPACE_CONFIG', ':4096:8')
    torch.manual_seed(tc.seed + rank)
    np.random.seed(tc.seed + rank)
    return Process(rank, world, device, dist, say, t_start)


def _end_process(proc: Process) -> None:
    if proc.dist is not None:
        proc.dist.barrier()
        proc.dist.destroy_process_group()


@dataclass(frozen=True)
class Data:
    """The dataset cache and its training and validation samples (rows of window indices,
    :meth:`eva_ros.learn.dataset.Cache.samples`)."""

    cache: Cache
    train: np.ndarray
    val: np.ndarray


def load_data(tc: TrainConfig) -> Data:
    """The cache's ``tc.train_split`` and ``tc.val_split`` samples; with ``tc.val_windows``,
    a fixed subset of the validation samples spread over the whole split.

    Raises:
        ConfigError: an empty split, or a folder that is not a dataset cache.
    """
    from eva_ros.learn.dataset import Cache

    cache = Cache(tc.data)
    train_s = cache.samples(tc.train_split, tc.windows_stacked)
    val_s = cache.samples(tc.val_split, tc.windows_stacked)
    if len(train_s) == 0:
        raise ConfigError(f'cache {tc.data!r} has no {tc.train_split!r} samples')
    if len(val_s) == 0:
        raise ConfigError(f'cache {tc.data!r} has no {tc.val_split!r} samples')
    if tc.val_windows and len(val_s) > tc.val_windows:
        val_s = val_s[np.linspace(0, len(val_s) - 1, tc.val_windows).round().astype(int)]
    if tc.task == 'detect':
        if not cache.has_ball_targets:
            raise ConfigError(f'cache {tc.data!r} (version {cache.manifest.get("version")}) has '
                              "no ball targets for a detector; rebuild it with 'eva_ros dataset'")
        if not np.asarray(cache.ball_visible)[train_s[:, -1]].any():
            raise ConfigError(f'cache {tc.data!r} has no {tc.train_split!r} window showing the '
                              'ball to the event camera')
    return Data(cache, train_s, val_s)


@dataclass(frozen=True)
class Start:
    """What the model starts from: its config and target ranges, the resume state's
    checkpoint (None: a new run) and the ``--init`` float checkpoint (None: none)."""

    cfg: ModelConfig
    norm: TargetNorm
    resumed: Checkpoint | None
    init: Checkpoint | None


def model_start(tc: TrainConfig, data: Data, resume: str | None) -> Start:
    """The model config and target ranges: a resumed run's; else, for a new run, those of
    the ``--init`` model (with this run's compression and dropout), or a new config from
    the cache's contract and target ranges (m, s) from its training targets.

    Raises:
        ConfigError: a resume state without training state or from other data; an
            ``--init`` model that is compressed or of another modality or window stacking.
        ModelLoadError: a missing or corrupt checkpoint.
    """
    from eva_ros.models.checkpoint import load_checkpoint

    resumed = None
    if resume:
        resumed = load_checkpoint(resume)
        if not resumed.train_state:
            raise ConfigError(f'{resume!r} holds no training state to resume from')
        if resumed.data_manifest != data.cache.hash:
            raise ConfigError(f'{resume!r} was trained on data {resumed.data_manifest[:12]}, '
                              f'the cache {tc.data!r} is {data.cache.hash[:12]}')
        cfg, norm = resumed.config, resumed.norm
    else:  # a detector's checkpoint carries the default ranges, unused
        norm = TargetNorm() if tc.task == 'detect' else \
            TargetNorm.from_targets(np.asarray(data.cache.targets)[data.train[:, -1]])
        cfg = _new_config(tc, data.cache)
    init = load_checkpoint(tc.init) if tc.init else None
    if init is not None:
        if init.config.compression:
            raise ConfigError(f'--init {tc.init!r} is a compressed model '
                              f'({init.config.compression}); give a float one')
        if (init.config.modality, init.config.windows_stacked) != (cfg.modality,
                                                                    cfg.windows_stacked):
            raise ConfigError(f'--init {tc.init!r} holds a {init.config.name} model, this '
                              f'run trains {cfg.name}')
        if resumed is None:  # its architecture, input contract and target ranges
            cfg = dataclasses.replace(init.config, compression=cfg.compression,
                                      dropout=tc.dropout)
            norm = init.norm
    return Start(cfg, norm, resumed, init)


def _new_config(tc: TrainConfig, cache: Cache) -> ModelConfig:
    """A new run's model config: ``tc``'s model, the cache's event and image contracts and
    the sensor geometry (pixels) of its first recording."""
    params = cache.params
    geometry = next(r for r in cache.recordings).get('meta', {})
    channels = tc.channels or (SMALL_CHANNELS if (tc.task, tc.modality) == ('detect', 'fusion')
                               else ())
    arch = {'channels': channels} if channels else {}
    return ModelConfig(
        **arch, modality=tc.modality, task=tc.task, windows_stacked=tc.windows_stacked,
        window_us=params.window_us, dropout=tc.dropout,
        event_width=int(geometry.get('event_width', 320)),
        event_height=int(geometry.get('event_height', 320)),
        rgb_width=int(geometry.get('rgb_width', 640)),
        rgb_height=int(geometry.get('rgb_height', 480)),
        event_scaling=event_scaling(params.full_scale, params.window_us, tc.windows_stacked),
        rgb_scaling=rgb_scaling(), compression=tc.compression,
        rgb_pairing=('' if tc.modality == 'evs'
                     else rgb_pairing(params.image_pairing, params.max_image_age_us)),
        event_camera=training_camera(cache.recordings, tc.train_split))


def training_camera(recordings: list[dict], split: str = 'train') -> str:
    """:attr:`ModelConfig.event_camera` of a cache's ``split`` recordings: their event
    camera's intrinsics when all agree within 0.1 % (the simulator's are one camera), ''
    when they differ or a recording does not say (a real set's metadata may not)."""
    cams = [r.get('meta', {}).get('event_camera') for r in recordings
            if r.get('split') == split]
    if not cams or any(not isinstance(c, dict) for c in cams):
        return ''
    try:
        values = [[float(c[k]) for k in ('fx', 'fy', 'cx', 'cy')] for c in cams]
    except (KeyError, TypeError, ValueError):
        return ''
    first = values[0]
    if any(abs(v - f) > 1e-3 * max(abs(f), 1.0) for row in values for v, f in zip(row, first)):
        return ''
    return json.dumps(dict(zip(('fx', 'fy', 'cx', 'cy'), first)), sort_keys=True)


def rgb_pairing(policy: str, max_age_us: int) -> str:
    """:attr:`ModelConfig.rgb_pairing` of a cache built with ``policy`` and ``max_age_us``.

    Raises:
        ConfigError: a 'wait' cache with another age than the node's 20 ms (it would run
            with pairings it was not trained on).
    """
    if policy == 'latest':
        return f'latest:{int(max_age_us)}'
    if max_age_us != 20_000:
        raise ConfigError(f'a cache paired by waiting with max_image_age_us {max_age_us}: '
                          'models record only 20000 for that policy')
    return ''


@dataclass(frozen=True)
class Nets:
    """The model being trained (on the run's device, channels-last), its fusion branches
    kept fixed (``--freeze-branches``) and ReActNet's float teacher (else None)."""

    model: torch.nn.Module
    frozen: list[torch.nn.Module]
    teacher: torch.nn.Module | None


def build_nets(tc: TrainConfig, start: Start, data: Data, proc: Process) -> Nets:
    """A new run's model: the compressed copy of the ``--init`` model (its float weights
    carried over), or a new network whose fusion branches may start from ``--init-events``
    / ``--init-rgb`` (one log line each); a resumed run's: a new network (the caller loads
    the state). A new compressed model's quantizers start from its first training batches.

    Raises:
        ConfigError, ModelLoadError: from :func:`load_branches`.
    """
    from eva_ros.models.build import build_model

    cfg, init, new = start.cfg, start.init, start.resumed is None
    if init is not None and new:
        from eva_ros.models.compress.models import compress_model

        model = compress_model(init.build(), cfg.compression)
    else:
        model = build_model(cfg)
        if new and (tc.init_events or tc.init_rgb):
            for line in load_branches(model, cfg, tc.init_events, tc.init_rgb):
                proc.say(line)
    model = model.to(proc.device).to(memory_format=torch.channels_last)
    frozen = frozen_branches(model, tc)
    teacher = None
    if cfg.compression:
        from eva_ros.models.compress.models import initialise_quantizers

        if new:  # before the SWA copy and DDP's broadcast of rank 0's values
            first = BatchLoader(data.cache, data.train, tc.batch_size, shuffle=True,
                                seed=tc.seed + 2, norm=start.norm, limit=8 * tc.batch_size,
                                rank=proc.rank, world=proc.world)
            initialise_quantizers(model, (_inputs(b, cfg, proc.device) for b in first.epoch(0)))
        if init is not None and CompressionSpec.parse(cfg.compression).method == 'reactnet':
            teacher = init.build().to(proc.device).to(memory_format=torch.channels_last).eval()
            teacher.requires_grad_(False)
    return Nets(model, frozen, teacher)


@dataclass(frozen=True)
class Optimisation:
    """Adam, its ReduceLROnPlateau schedule and the SWA average of the model."""

    opt: torch.optim.Adam
    sched: torch.optim.lr_scheduler.ReduceLROnPlateau
    swa: torch.optim.swa_utils.AveragedModel


@dataclass(frozen=True)
class Progress:
    """Where the run stands after ``epoch`` epochs (the next one's 0-based index)."""

    epoch: int
    best_val: float  # the best validation loss so far, normalised units
    best_epoch: int  # its epoch, 0-based; -1: none yet
    bad_epochs: int  # epochs since it, for early stopping
    swa_on: bool  # SWA has started averaging
    elapsed0: float  # wall time of the runs before a resume, s
    best_state: dict[str, torch.Tensor]  # the best epoch's weights


def build_optimisation(tc: TrainConfig, model: torch.nn.Module,
                       start: Start) -> tuple[Optimisation, Progress]:
    """Adam over the trained parameters (quantizer scales and offsets without weight
    decay), the plateau schedule and the SWA average, and the progress of a new run; a
    resumed run loads the model, all three, its progress and torch's RNG from the state."""
    opt = torch.optim.Adam(_param_groups(model, tc.weight_decay), lr=tc.lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, mode='min', factor=tc.plateau_factor,
                                                       patience=tc.plateau_patience)
    optim = Optimisation(opt, sched, torch.optim.swa_utils.AveragedModel(model))
    if start.resumed is None:
        best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        return optim, Progress(0, math.inf, -1, 0, False, 0.0, best_state)
    state = start.resumed.train_state
    model.load_state_dict(start.resumed.state_dict, strict=True)
    opt.load_state_dict(state['optimizer'])
    sched.load_state_dict(state['scheduler'])
    optim.swa.load_state_dict(state['swa'], strict=True)
    torch.set_rng_state(state['torch_rng'])
    return optim, Progress(state['epoch'], state['best_val'], state['best_epoch'],
                           state['bad_epochs'], state['swa_on'], state['elapsed_s'],
                           state['best_state'])


def choose_bf16(tc: TrainConfig, cfg: ModelConfig, proc: Process) -> bool:
    """Whether to train under bf16 autocast: never for a compressed model; with 'auto',
    when :func:`measure_bf16` finds it 5 % faster (rank 0's measurement decides)."""
    if cfg.compression:
        if tc.bf16 == 'on':
            proc.say('compressed model: training in fp32 (bf16 would blur the quantizer grids)')
        return False
    if tc.bf16 != 'auto':
        return tc.bf16 == 'on'
    t32, t16 = measure_bf16(cfg, tc.batch_size, proc.device)
    bf16 = bool(_broadcast(float(t16 < 0.95 * t32), proc.dist, proc.device))
    proc.say(f'bf16 autocast measured on {proc.device}: {1e3 * t16:.0f} ms/step vs fp32 '
             f'{1e3 * t32:.0f} ms/step (batch {tc.batch_size}) -> '
             f'{"using bf16" if bf16 else "using fp32"}')
    return bf16


def _data_parallel(model: torch.nn.Module, proc: Process) -> torch.nn.Module:
    """``model`` under DDP (gradients averaged over the processes), or itself alone."""
    if proc.dist is None:
        return model
    return torch.nn.parallel.DistributedDataParallel(
        model, device_ids=[proc.device.index] if proc.device.type == 'cuda' else None)


def make_loaders(tc: TrainConfig, start: Start, data: Data,
                 proc: Process) -> tuple[BatchLoader, BatchLoader]:
    """The training loader (shuffled, augmented, ``tc.epoch_windows`` samples an epoch,
    whole batches) and the validation loader (in order, batches of 256), each over this
    process's share of the samples."""
    cfg = start.cfg
    unit = 1.0 / data.cache.params.full_scale  # one event count, in scaled units
    aug = {'events': {'noise_units': unit, 'noise_counts': tc.noise_counts,
                      'drop': tc.drop_pixels, 'p': tc.aug_p} if cfg.uses_events else None,
           'rgb': {'jitter': tc.rgb_jitter, 'p': tc.aug_p}
           if cfg.uses_rgb and tc.rgb_jitter > 0 else None}
    detection = cfg.detection if cfg.task == 'detect' else None
    loader = BatchLoader(data.cache, data.train, tc.batch_size, shuffle=True, seed=tc.seed,
                         norm=start.norm, augment=aug, drop_last=True, limit=tc.epoch_windows,
                         rank=proc.rank, world=proc.world, detection=detection)
    val_loader = BatchLoader(data.cache, data.val, 256, shuffle=False, seed=0, norm=start.norm,
                             rank=proc.rank, world=proc.world, detection=detection)
    return loader, val_loader


@dataclass(frozen=True)
class Run:
    """What stays fixed once a run is set up (:class:`Progress` is what changes)."""

    tc: TrainConfig
    proc: Process
    data: Data
    cfg: ModelConfig
    norm: TargetNorm
    nets: Nets
    ddp_model: torch.nn.Module  # nets.model, under DDP with several processes
    optim: Optimisation
    bf16: bool  # train and evaluate under bf16 autocast
    loader: BatchLoader  # training batches
    val_loader: BatchLoader

    @property
    def select_key(self) -> str:
        """The validation metric that the schedule, early stopping and the model selection
        follow: the loss (normalised units), for a detector the score (px)."""
        return 'val_score_px' if self.cfg.task == 'detect' else 'val_loss'

    def validate(self, model: torch.nn.Module) -> dict:
        """:func:`evaluate_loader` (a detector: :func:`evaluate_detector`) of ``model`` on
        the validation samples (all ranks')."""
        if self.cfg.task == 'detect':
            return evaluate_detector(model, self.val_loader, self.cfg, self.proc.device,
                                     self.bf16, self.tc.miss_px, self.proc.dist)
        return evaluate_loader(model, self.val_loader, self.cfg, self.norm, self.proc.device,
                               self.bf16, self.tc.time_weight, self.proc.dist)


def describe(run: Run) -> str:
    """The run in one line: model, parameters, device, processes, threads, samples,
    batches, the data's hash and the target ranges (m, s)."""
    from eva_ros.models.nets import count_parameters

    tc, proc, model = run.tc, run.proc, run.nets.model
    total = sum(p.numel() for p in model.parameters())
    trained = count_parameters(model)
    return (f'training {run.cfg.name} ({total:,} parameters'
            f'{f", {trained:,} trained, the branches fixed" if trained < total else ""}) on '
            f'{proc.device}{f" x {proc.world} processes" if proc.world > 1 else ""}, '
            f'{torch.get_num_threads()} threads: {len(run.data.train)} train samples '
            f'({len(run.loader)} batches of {tc.batch_size} per epoch'
            f'{" per process" if proc.world > 1 else ""}), {len(run.data.val)} val samples; '
            f'data {run.data.cache.hash[:12]}; ' + _describe_targets(run))


def _describe_targets(run: Run) -> str:
    """The target ranges (m, s); a detector's: how many training samples show the ball."""
    if run.cfg.task == 'detect':
        seen = int(np.asarray(run.data.cache.ball_visible)[run.data.train[:, -1]].sum())
        return f'the ball in view in {seen} of {len(run.data.train)} train samples'
    norm = run.norm
    return (f'targets low {tuple(round(v, 3) for v in norm.low)} high '
            f'{tuple(round(v, 3) for v in norm.high)}')


def train_epoch(run: Run, epoch: int, elapsed0: float) -> tuple[np.ndarray, bool]:
    """Train epoch ``epoch`` (0-based): clipped Adam steps on the MSE of position and time
    to collision (ReActNet: to the teacher's outputs; a detector: :func:`detect_losses`).
    Returns the mean (loss, position loss, ttc loss) over its batches (normalised units;
    a detector: loss, visibility loss, position loss), and whether the time budget ran
    out (checked every 20 batches, rank 0 deciding; ``elapsed0``: s before a resume)."""
    from tqdm import tqdm

    tc, proc, nets, opt = run.tc, run.proc, run.nets, run.optim.opt
    run.ddp_model.train()
    for branch in nets.frozen:
        branch.eval()  # fixed batch-norm statistics, no dropout
    if run.cfg.compression:
        from eva_ros.models.compress.quantizers import set_epoch

        set_epoch(nets.model, epoch, tc.epochs)  # IR-Net's EDE schedule
    budget, tty = tc.max_minutes * 60.0, sys.stderr.isatty()
    sums, n_b = np.zeros(3), 0
    bar = tqdm(run.loader.epoch(epoch), total=len(run.loader),
               desc=f'epoch {epoch + 1}/{tc.epochs}', disable=not (tc.progress and proc.main),
               dynamic_ncols=True, leave=tty, mininterval=0.5 if tty else 30.0, file=sys.stderr)
    over_budget = False
    detect = run.cfg.task == 'detect'
    parts = ('bce', 'nll') if detect else ('pos', 'ttc')
    for batch in bar:
        xs = _inputs(batch, run.cfg, proc.device)
        with _autocast(proc.device, run.bf16):
            out = run.ddp_model(*xs)
        if detect:
            lp, lt = detect_losses(out.float(), batch['ball_visible'].to(proc.device),
                                   batch['ball_targets'].to(proc.device))
            loss = lp + lt
        else:
            target = batch['norm_targets'].to(proc.device)
            if nets.teacher is not None:  # ReActNet: MSE to the float model's outputs
                with torch.no_grad():
                    target = nets.teacher(*xs).float()
            lp, lt = _losses(out.float(), target)
            loss = lp + tc.time_weight * lt
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(nets.model.parameters(), tc.grad_clip)
        opt.step()
        sums += (loss.item(), lp.item(), lt.item())
        n_b += 1
        if n_b % 10 == 0:
            bar.set_postfix({'loss': f'{sums[0] / n_b:.4f}', parts[0]: f'{sums[1] / n_b:.4f}',
                             parts[1]: f'{sums[2] / n_b:.4f}'}, refresh=False)
        if (budget and n_b % 20 == 0
                and _broadcast(float(proc.elapsed(elapsed0) > budget), proc.dist, proc.device)):
            over_budget = True
            break
    bar.close()
    return sums / max(n_b, 1), over_budget


def after_epoch(run: Run, progress: Progress, epoch: int, val_loss: float,
                lr: float) -> Progress:
    """The progress after validating epoch ``epoch`` (0-based) at ``val_loss`` (the
    selection metric, :attr:`Run.select_key`: normalised units, a detector's px), trained
    at ``lr``: the plateau schedule steps; SWA starts at ``tc.swa_start`` of
    the epochs or of the time budget, or at the first LR reduction, and then averages every
    epoch; a better epoch's weights are kept, a worse one counts towards early stopping."""
    tc, optim, model = run.tc, run.optim, run.nets.model
    optim.sched.step(val_loss)
    elapsed = run.proc.elapsed(progress.elapsed0)
    budget = tc.max_minutes * 60.0
    swa_on = progress.swa_on
    if not swa_on and (epoch + 1 >= tc.swa_start * tc.epochs or
                       optim.opt.param_groups[0]['lr'] < lr or
                       (budget and elapsed >= tc.swa_start * budget)):
        swa_on = True
    if swa_on:
        optim.swa.update_parameters(model)
    if val_loss < progress.best_val:
        best_state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
        return dataclasses.replace(progress, epoch=epoch + 1, best_val=val_loss,
                                   best_epoch=epoch, bad_epochs=0, swa_on=swa_on,
                                   best_state=best_state)
    return dataclasses.replace(progress, epoch=epoch + 1, bad_epochs=progress.bad_epochs + 1,
                               swa_on=swa_on)


def record_epoch(run: Run, progress: Progress, lr: float, losses: np.ndarray, val: dict,
                 seconds: float) -> None:
    """Log the epoch just done (``losses``: train_epoch's means; ``seconds``: its wall
    time), append its row to the metrics CSV (:data:`CSV_HEADER`) and write the resume
    state: rank 0 only, the log line first."""
    from eva_ros.models.checkpoint import save_checkpoint

    tc, optim, p = run.tc, run.optim, progress
    if run.cfg.task == 'detect':
        run.proc.say(f'epoch {p.epoch}: train loss {losses[0]:.4f} (bce {losses[1]:.4f}, nll '
                     f'{losses[2]:.4f}); val {_detect_summary(val)}; lr {lr:.0e}'
                     f'{"; swa" if p.swa_on else ""}; {seconds:.0f} s')
        val_keys: tuple[str, ...] = DETECT_VAL
    else:
        run.proc.say(f'epoch {p.epoch}: train loss {losses[0]:.4f} (pos {losses[1]:.4f}, ttc '
                     f'{losses[2]:.4f}); val loss {val["val_loss"]:.4f}, pos '
                     f'{val["val_pos_mm"]:.0f} mm, ttc {val["val_ttc_ms"]:.0f} ms; lr {lr:.0e}'
                     f'{"; swa" if p.swa_on else ""}; {seconds:.0f} s')
        val_keys = ('val_loss', 'val_pos_loss', 'val_ttc_loss', 'val_pos_mm', 'val_ttc_ms')
    _, state_p, csv_p = _paths(tc.out)
    with csv_p.open('a', newline='') as f:
        csv.writer(f).writerow([p.epoch, lr, *(round(v, 6) for v in losses),
                                *(round(val[k], 6) for k in val_keys), int(p.swa_on),
                                round(seconds, 1)])
    save_checkpoint(state_p, run.nets.model, run.cfg, run.norm,
                    data_manifest=run.data.cache.hash, metrics=val,
                    info={'kind': 'resume state', 'epoch': p.epoch},
                    train_state={
                        'train_config': dataclasses.asdict(tc), 'epoch': p.epoch,
                        'optimizer': optim.opt.state_dict(),
                        'scheduler': optim.sched.state_dict(), 'swa': optim.swa.state_dict(),
                        'swa_on': p.swa_on, 'best_state': p.best_state,
                        'best_val': p.best_val, 'best_epoch': p.best_epoch,
                        'bad_epochs': p.bad_epochs,
                        'elapsed_s': run.proc.elapsed(p.elapsed0),
                        'torch_rng': torch.get_rng_state()})


def _detect_summary(val: dict) -> str:
    """A detector's validation metrics in one phrase (px)."""
    return (f'score {val["val_score_px"]:.2f} px (visibility {100 * val["val_vis_acc"]:.1f} %, '
            f'centre {val["val_centre_px"]:.2f} px, radius {val["val_radius_px"]:.2f} px, '
            f'centre/sigma {val["val_centre_z"]:.2f}), loss {val["val_loss"]:.4f}')


def stop_reason(tc: TrainConfig, progress: Progress, over_budget: bool) -> str:
    """Why the run stops after this epoch ('': it goes on): the time budget ran out, or
    ``tc.early_stop_patience`` epochs passed without a better validation loss."""
    if over_budget:
        return f'time budget of {tc.max_minutes:g} min'
    if progress.bad_epochs >= tc.early_stop_patience:
        return f'early stopping (no improvement for {progress.bad_epochs} epochs)'
    return ''


def select_model(run: Run, progress: Progress) -> tuple[str, torch.nn.Module]:
    """The better on the validation set of the best single epoch ('best') and, when SWA
    has averaged, the SWA model ('swa', its batch-norm statistics recomputed first on 40
    training batches of 64): (its name, the model)."""
    from eva_ros.models.build import build_model

    tc, proc, swa = run.tc, run.proc, run.optim.swa
    best_model = build_model(run.cfg).to(proc.device).to(memory_format=torch.channels_last)
    best_model.load_state_dict(progress.best_state, strict=True)
    candidates = {'best': (best_model, progress.best_val)}
    if progress.swa_on and int(swa.n_averaged) > 0:
        bn_loader = BatchLoader(run.data.cache, run.data.train, 64, shuffle=True,
                                seed=tc.seed + 1, norm=run.norm, limit=64 * 40,
                                rank=proc.rank, world=proc.world)
        update_bn(swa.module, bn_loader, run.cfg, proc.device, run.bf16)
        swa_val = run.validate(swa.module)
        key = run.select_key
        candidates['swa'] = (swa.module, swa_val[key])
        what = 'val score' if key == 'val_score_px' else 'val loss'
        proc.say(f'SWA over {int(swa.n_averaged)} epochs: {what} {swa_val[key]:.4f}, '
                 f'best single epoch ({progress.best_epoch + 1}): {progress.best_val:.4f}')
    chosen = min(candidates, key=lambda k: candidates[k][1])
    return chosen, candidates[chosen][0]


def final_metrics(run: Run, progress: Progress, final: torch.nn.Module,
                  epochs_run: int) -> dict:
    """The selected model's validation metrics (:func:`evaluate_loader`) and the run's:
    epochs run, best epoch (1-based), wall time (s), SWA epochs, bf16 (0 or 1)."""
    metrics = run.validate(final)
    metrics.update({'epochs': epochs_run, 'best_epoch': progress.best_epoch + 1,
                    'wall_s': run.proc.elapsed(progress.elapsed0),
                    'swa_epochs': int(run.optim.swa.n_averaged), 'bf16': float(run.bf16)})
    return metrics


def save_model(run: Run, final: torch.nn.Module, metrics: dict, chosen: str,
               stop: str) -> None:
    """Write ``tc.out``: the selected model (``chosen``), its metrics and how the run went
    (why it stopped, data, command, processes, device); log it (rank 0 only)."""
    from eva_ros.models.checkpoint import save_checkpoint

    tc, proc = run.tc, run.proc
    out_p = _paths(tc.out)[0]
    save_checkpoint(out_p, final, run.cfg, run.norm, data_manifest=run.data.cache.hash,
                    metrics=metrics,
                    info={'kind': 'model', 'selected': chosen, 'stop': stop,
                          'data': str(tc.data), 'train_split': tc.train_split,
                          'command': ' '.join(sys.argv), 'world_size': proc.world,
                          'device': str(proc.device)})
    if run.cfg.task == 'detect':
        proc.say(f'wrote {out_p} ({chosen} model): val {_detect_summary(metrics)}; wall time '
                 f'{metrics["wall_s"] / 60:.1f} min')
        return
    proc.say(f'wrote {out_p} ({chosen} model): val pos {metrics["val_pos_mm"]:.0f} mm, ttc '
             f'{metrics["val_ttc_ms"]:.0f} ms; wall time {metrics["wall_s"] / 60:.1f} min')


def train(tc: TrainConfig, resume: str | None = None,
          log: Callable[..., None] = print) -> dict:
    """Run one training; returns the final metrics (:func:`final_metrics`). The recipe is
    in the module docstring; rank 0 writes the files.

    Raises:
        ConfigError: bad data (empty split, unknown cache) or inconsistent resume.
    """
    proc = start_process(tc, log)
    data = load_data(tc)
    start = model_start(tc, data, resume)
    nets = build_nets(tc, start, data, proc)
    optim, progress = build_optimisation(tc, nets.model, start)
    bf16 = choose_bf16(tc, start.cfg, proc)
    ddp_model = _data_parallel(nets.model, proc)
    loader, val_loader = make_loaders(tc, start, data, proc)
    run = Run(tc, proc, data, start.cfg, start.norm, nets, ddp_model, optim, bf16, loader,
              val_loader)
    proc.say(describe(run))
    if start.cfg.task == 'detect':
        default = [r['name'] for r in data.cache.recordings
                   if r.get('meta', {}).get('ball_camera') == 'default']
        if default:
            proc.say(f'{len(default)} of {len(data.cache.recordings)} recordings have no event '
                     'camera in their metadata: their ball targets use the default camera model')
    if proc.main:
        _start_csv(_paths(tc.out)[2], progress.epoch,
                   DETECT_CSV_HEADER if start.cfg.task == 'detect' else CSV_HEADER)

    stop, epoch = '', progress.epoch
    for epoch in range(progress.epoch, tc.epochs):
        t_epoch = time.monotonic()
        losses, over_budget = train_epoch(run, epoch, progress.elapsed0)
        val = run.validate(ddp_model)
        lr = optim.opt.param_groups[0]['lr']  # the epoch's, before the schedule steps
        progress = after_epoch(run, progress, epoch, val[run.select_key], lr)
        if proc.main:
            record_epoch(run, progress, lr, losses, val, time.monotonic() - t_epoch)
        stop = stop_reason(tc, progress, over_budget)
        if stop:
            break
    epochs_run = epoch + 1
    stop = stop or 'epochs'
    proc.say(f'stopped after {epochs_run} epochs: {stop}')

    chosen, final = select_model(run, progress)
    metrics = final_metrics(run, progress, final, epochs_run)
    if proc.main:
        save_model(run, final, metrics, chosen, stop)
    _end_process(proc)
    return metrics


def _channels(text: str) -> tuple[int, ...]:
    """``--channels 24,28,32,36,42,48`` as a tuple (argparse ``type``)."""
    try:
        return tuple(int(c) for c in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'channels {text!r} are not comma-separated '
                                         'integers') from None


def _parser() -> argparse.ArgumentParser:
    d = TrainConfig()
    p = argparse.ArgumentParser(prog='eva_ros train', description=__doc__.split('\n')[0],
                                epilog='DDP: torchrun --standalone --nproc-per-node N -m '
                                'eva_ros.learn.train ARGS (same arguments)')
    p.add_argument('--data', help='dataset cache folder (eva_ros dataset)')
    p.add_argument('--modality', choices=MODALITIES, default=d.modality)
    p.add_argument('--task', choices=TASKS, default=d.task,
                   help="'regress': collision point and time (the paper's); 'detect': the ball "
                   'detector (visibility, centre and radius in sensor px; default %(default)s)')
    p.add_argument('--channels', type=_channels, default=d.channels, metavar='C1,...,C6',
                   help="conv channels of each branch (default: the paper's 48,56,64,72,84,96; "
                   'for --task detect --modality fusion 24,28,32,36,42,48, whose int8 graph '
                   'takes under 1 ms)')
    p.add_argument('--out', default=d.out, help='checkpoint to write (default %(default)s)')
    p.add_argument('--windows', dest='windows_stacked', type=int, choices=(1, 2),
                   default=d.windows_stacked, help='1: 50 Hz, 2: 25 Hz (two stacked windows)')
    p.add_argument('--resume', help='STATE.pt written by an earlier run (continues it)')
    for name in ('epochs', 'batch_size', 'lr', 'weight_decay', 'grad_clip', 'plateau_patience',
                 'plateau_factor', 'early_stop_patience', 'swa_start', 'dropout', 'time_weight',
                 'miss_px', 'noise_counts', 'drop_pixels', 'aug_p', 'rgb_jitter', 'epoch_windows',
                 'val_windows', 'train_split', 'val_split', 'seed', 'threads', 'bf16', 'device',
                 'max_minutes'):
        default = getattr(d, name)
        p.add_argument('--' + name.replace('_', '-'), type=type(default), default=default,
                       help=f'default {default}')
    p.add_argument('--quant', metavar='METHOD:BITS', help="quantized variant, e.g. 'lsq+:4' "
                   "(suffix ':all': first and last layer too)")
    p.add_argument('--binary', metavar='METHOD', help='binary variant: dorefa, irnet, irnet*, '
                   'reactnet')
    p.add_argument('--init', default='', help='float checkpoint to start from (ReActNet: '
                   'the teacher)')
    p.add_argument('--init-events', default='', metavar='EVS.pt',
                   help='fusion: start the event branch from this EVS model\'s encoder')
    p.add_argument('--init-rgb', default='', metavar='RGB.pt',
                   help='fusion: start the RGB branch from this RGB model\'s encoder')
    p.add_argument('--freeze-branches', action='store_true',
                   help='fusion: keep the branches started by --init-events / --init-rgb '
                   'fixed (eval mode, no gradient); train attention and output layer')
    p.add_argument('--deterministic', action='store_true', help='deterministic algorithms')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.resume:
            from eva_ros.models.checkpoint import load_checkpoint

            saved = (load_checkpoint(args.resume).train_state or {}).get('train_config')
            if not saved:
                raise ConfigError(f'{args.resume!r} holds no training state to resume from')
            # the saved run's settings, except where to find the data and the budget
            keep = {k: getattr(args, k) for k in ('epochs', 'max_minutes', 'threads')
                    if getattr(args, k) != getattr(TrainConfig(), k)}
            if args.data:
                keep['data'] = args.data
            tc = TrainConfig(**{**saved, **keep})
        else:
            if not args.data:
                raise ConfigError('--data CACHE is required')
            fields = {f.name for f in dataclasses.fields(TrainConfig)}
            values = {k: v for k, v in vars(args).items() if k in fields}
            values['progress'] = not args.no_progress
            spec = CompressionSpec.from_flags(args.quant, args.binary)
            values['compression'] = str(spec) if spec else ''
            tc = TrainConfig(**values)
        train(tc, resume=args.resume)
    except EvaError as exc:
        return user_error('eva_ros train', exc)
    except KeyboardInterrupt:
        print('eva_ros train: interrupted', file=sys.stderr)
        return 130
    return 0


if __name__ == '__main__':
    sys.exit(main())
