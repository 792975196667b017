"""The paper's three networks: EVS-only, RGB-only and self-attention Fusion.

Each encoder branch is six blocks of Conv3x3 (stride 1, no padding) -> BatchNorm ->
LeakyReLU(0.1015625), channels 48, 56, 64, 72, 84, 96, AvgPool2d(2) after blocks 1, 3,
5 and 6 and Dropout after every block; then Flatten (96 * 2 * 2 = 384) -> Linear(384,
128) -> LeakyReLU -> Dropout -> Linear(128, 16) -> LeakyReLU: a 16-d embedding.

- EVS / RGB: one branch + Linear(16, 3).
- Fusion: both branches; tokens [rgb, events] (2 x 16); single-head self-attention
  softmax(Q K^T / sqrt(16)) V with Q, K, V = Linear(16, 16) (the reference code divided
  by the square root of the token count, a bug not repeated here); flatten (32) ->
  Linear(32, 3).

Outputs are normalised (see :class:`eva_ros.models.config.TargetNorm`): y, z, ttc;
:class:`Denormalised` wraps a network to give metres and seconds (what ONNX export and
the torch backend run). A ball detector (``ModelConfig(task='detect')``) is the same
network with an output layer of 7 (:data:`eva_ros.models.config.DETECT_RAW`: visibility
logit, normalised u, v, log radius, three log sigmas), which :class:`Denormalised`
decodes to sensor pixels (:data:`eva_ros.models.config.DETECT_OUTPUTS`). Inputs: events
(B, k, 80, 80) and rgb (B, 3k, 80, 80), float32 in [-1, 1].
:func:`eva_ros.models.build.build_model` picks the network of a config (float, or its
compressed variant).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from eva_ros.models.config import ModelConfig, TargetNorm


class Dropout(nn.Dropout):
    """``nn.Dropout`` with a cheaper mask: one random byte per element.

    Same semantics as nn.Dropout (zero each element with probability p, scale the rest
    by 1 / (1 - p) in training, identity in eval), with p rounded to a multiple of
    1/256 (0.5 is exact). ``bernoulli_`` took a quarter to a half of every training
    step of these small networks on 2 Xeon cores; random int64 words read as bytes, in
    the memory layout of the input (channels-last included), cost about 1/7 of it.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        if not (x.is_contiguous() or x.is_contiguous(memory_format=torch.channels_last)):
            x = x.contiguous()
        threshold = min(255, round(self.p * 256))
        n = x.numel()
        words = torch.randint(-(2**63), 2**63 - 1, ((n + 7) // 8,), dtype=torch.int64,
                              device=x.device)
        u = words.view(torch.uint8)[:n].as_strided(x.shape, x.stride())
        return x * (u >= threshold).to(x.dtype).mul_(256.0 / (256 - threshold))


class Encoder(nn.Module):
    """One branch: image-like input (B, C, S, S) -> embedding (B, embed)."""

    def __init__(self, in_channels: int, cfg: ModelConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = in_channels
        for block, out in enumerate(cfg.channels, start=1):
            layers += [nn.Conv2d(c, out, 3), nn.BatchNorm2d(out),
                       nn.LeakyReLU(cfg.negative_slope)]
            if block in cfg.pool_after:
                layers.append(nn.AvgPool2d(2))
            layers.append(Dropout(cfg.dropout))
            c = out
        self.features = nn.Sequential(*layers)
        flat = c * cfg.feature_size() ** 2
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(flat, cfg.hidden), nn.LeakyReLU(cfg.negative_slope), Dropout(cfg.dropout),
            nn.Linear(cfg.hidden, cfg.embed), nn.LeakyReLU(cfg.negative_slope),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))


class SelfAttention(nn.Module):
    """Single-head scaled dot-product self-attention over tokens (B, T, d)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.q = nn.Linear(dim, dim)
        self.k = nn.Linear(dim, dim)
        self.v = nn.Linear(dim, dim)
        self.scale = 1.0 / math.sqrt(dim)  # sqrt of the token width, not of the token count

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        q, k, v = self.q(tokens), self.k(tokens), self.v(tokens)
        weights = torch.softmax(torch.matmul(q, k.transpose(-2, -1)) * self.scale, dim=-1)
        return torch.matmul(weights, v)


class SingleNet(nn.Module):
    """EVS-only or RGB-only model: one encoder + Linear(embed, 3) (a detector: 7)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        (name,) = cfg.input_names
        self.encoder = Encoder(cfg.input_shape(name)[0], cfg)
        self.out = nn.Linear(cfg.embed, len(cfg.outputs))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.encoder(x))


class FusionNet(nn.Module):
    """Two encoders, self-attention over [rgb, events] tokens, Linear(2 * embed, 3) (a
    detector: 7)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.event_encoder = Encoder(cfg.event_channels, cfg)
        self.rgb_encoder = Encoder(cfg.rgb_channels, cfg)
        self.attention = SelfAttention(cfg.embed)
        self.out = nn.Linear(2 * cfg.embed, len(cfg.outputs))

    def forward(self, events: torch.Tensor, rgb: torch.Tensor) -> torch.Tensor:
        tokens = torch.stack([self.rgb_encoder(rgb), self.event_encoder(events)], dim=1)
        return self.out(torch.flatten(self.attention(tokens), 1))


class Denormalised(nn.Module):
    """``net`` followed by de-normalisation: outputs y, z (m) and ttc (s), shape (B, 3).

    A detector (``net.cfg.task == 'detect'``) is decoded instead
    (:meth:`eva_ros.models.config.DetectionCoding.decode`): (B, 7) visibility
    probability, u, v, r and their standard deviations in sensor px; ``norm`` is unused.
    """

    def __init__(self, net: nn.Module, norm: TargetNorm) -> None:
        super().__init__()
        self.net = net
        cfg = getattr(net, 'cfg', None)
        self.detection = cfg.detection if isinstance(cfg, ModelConfig) and \
            cfg.task == 'detect' else None
        scale, offset = norm.scale_offset()
        self.scale: torch.Tensor
        self.offset: torch.Tensor
        self.register_buffer('scale', torch.tensor(scale, dtype=torch.float32))
        self.register_buffer('offset', torch.tensor(offset, dtype=torch.float32))

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.net(*inputs)
        if self.detection is not None:
            return self.detection.decode(out)
        return out * self.scale + self.offset


def example_inputs(cfg: ModelConfig, batch: int = 1) -> tuple[torch.Tensor, ...]:
    """Zero inputs of the right shapes, in ``cfg.input_names`` order (for export, FLOPs)."""
    return tuple(torch.zeros(batch, *cfg.input_shape(n)) for n in cfg.input_names)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def count_flops(model: nn.Module, cfg: ModelConfig) -> int:
    """FLOPs of one forward pass at batch 1 (torch.utils.flop_counter: 2 per MAC).

    Counts convolutions and matrix products, the way the paper's figures do; batch
    norm, activations and pooling are not counted.
    """
    from torch.utils.flop_counter import FlopCounterMode

    was_training = model.training
    model.eval()
    try:
        with torch.no_grad(), FlopCounterMode(display=False) as counter:
            model(*example_inputs(cfg))
    finally:
        model.train(was_training)
    return int(counter.get_total_flops())
