"""Quantizers and binarizers for quantization-aware training (formulas: quant.md).

Each method is an ``autograd.Function`` with the method's backward written out, and
a small ``nn.Module`` that holds its parameters and state:

============  =================================  ======================================
method        weights                            activations
============  =================================  ======================================
LSQ+          :class:`LsqPlusQuantizer` signed,  :class:`LsqPlusQuantizer` asymmetric,
              learned scale                      learned scale and offset
DoReFa-Net    :class:`DoReFaWeight`              :class:`DoReFaActivation`
IR-Net        :class:`IrNetWeight` (Libra-PB,    :class:`EdeSign` (EDE backward)
              EDE backward)
IR-Net*       :class:`IrNetWeight` without the   :class:`EdeSign`
              divide-by-std
ReActNet      :class:`ReActWeight`               :class:`RSign` (ApproxSign backward);
                                                 :class:`RPReLU` replaces the activation
============  =================================  ======================================

Binary values are +1 and -1: ``sign(0)`` is +1 here (``torch.sign`` would give 0,
a third level that a 1-bit code cannot hold).

The Functions run only when autograd or plain execution needs them; while a model is
exported to ONNX the modules use the same forward arithmetic in plain torch ops
(round, clamp, where), so compressed models export as ordinary float graphs.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from eva_ros.errors import ConfigError

T_MIN, T_MAX = 1e-3, 10.0
"""IR-Net EDE schedule bounds of t."""


def binary_sign(x: torch.Tensor) -> torch.Tensor:
    """+1 where ``x >= 0``, else -1 (same dtype as ``x``)."""
    return torch.where(x >= 0, 1.0, -1.0).to(x.dtype)


def _exporting() -> bool:
    return torch.onnx.is_in_onnx_export() or torch.jit.is_tracing()


# ---------------------------------------------------------------- straight-through estimators
# ``ctx`` (autograd's FunctionCtx) is typed Any: the Functions store attributes of their
# own on it (ctx.n, ctx.t...), which FunctionCtx does not declare.
class RoundSTE(torch.autograd.Function):
    """round(x) forward, identity backward (the straight-through estimator)."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor) -> torch.Tensor:
        return torch.round(x)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> torch.Tensor:
        return grad


def round_ste(x: torch.Tensor) -> torch.Tensor:
    """round(x), with the straight-through gradient."""
    return torch.round(x) if _exporting() else RoundSTE.apply(x)


class SignSTE(torch.autograd.Function):
    """``binary_sign(x) * scale`` forward; identity backward to ``x`` (DoReFa, k = 1)."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        return binary_sign(x) * scale

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        return grad, None


# ---------------------------------------------------------------------------------- LSQ+
class LsqPlusFunction(torch.autograd.Function):
    """x_hat = s * round(clamp((x - beta) / s, n, p)) + beta, with LSQ+'s gradients.

    Backward, with z = (x - beta) / s and the gradient scale g:
    d/dx = 1 inside [n, p], 0 outside; d/ds = g * (round(z) - z inside, n below,
    p above); d/dbeta = g * (0 inside, 1 outside). ``beta`` may be None (weights).
    """

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, s: torch.Tensor, beta: torch.Tensor | None, n: int,
                p: int, g: float) -> torch.Tensor:
        b = 0.0 if beta is None else beta
        z = (x - b) / s
        ctx.save_for_backward(z)
        ctx.n, ctx.p, ctx.g = n, p, g
        ctx.has_beta = beta is not None
        return torch.round(torch.clamp(z, n, p)) * s + b

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor,
                                                         torch.Tensor | None, None, None, None]:
        (z,) = ctx.saved_tensors
        n, p, g = ctx.n, ctx.p, ctx.g
        below, above = z < n, z > p
        inside = ~(below | above)
        grad_x = grad * inside
        ds = torch.where(inside, torch.round(z) - z, torch.where(below, float(n), float(p)))
        grad_s = (grad * ds).sum().reshape(()) * g
        grad_beta = (grad * ~inside).sum().reshape(()) * g if ctx.has_beta else None
        return grad_x, grad_s, grad_beta, None, None, None


class LsqPlusQuantizer(nn.Module):
    """LSQ+ quantizer of one tensor: learnable scale ``s`` (and offset ``beta``).

    ``kind='weight'``: signed, Q_N = 2^(b-1), Q_P = 2^(b-1) - 1, no offset; ``s`` is
    initialised at the first forward (after any weight copy) to
    max(|mu - 3 sigma|, |mu + 3 sigma|) / 2^(b-1).
    ``kind='activation'``: asymmetric, integers 0 .. 2^b - 1 shifted by the learned
    ``beta``, so that signed inputs (events in [-1, 1], LeakyReLU outputs) keep their
    negative side; initialised from the running min and max of the first
    ``init_batches`` training batches: s = (max - min) / (2^b - 1), beta = min.
    Gradients of ``s`` and ``beta`` are scaled by g = 1 / sqrt(N * Q_P), N = elements
    of the weight tensor, or of one sample for activations (LSQ's "features").

    The learned parameter is ``log_s`` (``s = exp(log_s)``, so d/dlog_s = s * d/ds):
    Adam's steps are about ``lr`` in size whatever the gradient's scale, so a scale
    learnt directly moves by ~lr per step, which at 8 bits (weight scales ~1e-3) is a
    large relative change; in log space each step is a relative change of ~lr, at every
    bit width, and the scale can never reach zero or flip sign.

    Raises:
        ConfigError: bits outside 2..8 or an unknown kind.
    """

    init_count: torch.Tensor  # buffers (registered in __init__)
    seen_min: torch.Tensor
    seen_max: torch.Tensor

    def __init__(self, bits: int, kind: str, init_batches: int = 4) -> None:
        super().__init__()
        if not 2 <= bits <= 8:
            raise ConfigError(f'LSQ+ needs 2 to 8 bits, got {bits!r}')
        if kind not in ('weight', 'activation'):
            raise ConfigError(f"LSQ+ kind must be 'weight' or 'activation', got {kind!r}")
        self.bits, self.kind = bits, kind
        self.init_batches = 1 if kind == 'weight' else max(1, int(init_batches))
        self.beta: nn.Parameter | None
        if kind == 'weight':
            self.n, self.p = -(2 ** (bits - 1)), 2 ** (bits - 1) - 1
            self.beta = None
        else:
            self.n, self.p = 0, 2**bits - 1
            self.beta = nn.Parameter(torch.tensor(0.0))
        self.log_s = nn.Parameter(torch.tensor(0.0))
        self.register_buffer('init_count', torch.tensor(0, dtype=torch.long))
        if kind == 'activation':
            self.register_buffer('seen_min', torch.tensor(0.0))
            self.register_buffer('seen_max', torch.tensor(0.0))

    @torch.no_grad()
    def _initialise(self, x: torch.Tensor) -> None:
        count = int(self.init_count)
        if self.kind == 'weight':
            mu, sigma = x.mean(), x.std()
            s = torch.maximum((mu - 3 * sigma).abs(), (mu + 3 * sigma).abs()) / 2 ** (self.bits - 1)
        else:
            lo, hi = x.min(), x.max()
            if count:
                lo, hi = torch.minimum(lo, self.seen_min), torch.maximum(hi, self.seen_max)
            self.seen_min.copy_(lo)
            self.seen_max.copy_(hi)
            s = (hi - lo) / (self.p - self.n)
            if self.beta is not None:  # always, for activations
                self.beta.copy_(lo - self.n * s)
        self.log_s.copy_(s.clamp_min(1e-8).log())
        self.init_count += 1

    @property
    def s(self) -> torch.Tensor:
        """The step size (scale), exp(log_s)."""
        return self.log_s.exp()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not _exporting():
            count = int(self.init_count)
            if count < self.init_batches and (self.training or count == 0):
                self._initialise(x)
        s = self.s
        if _exporting():
            b = 0.0 if self.beta is None else self.beta
            return torch.round(torch.clamp((x - b) / s, self.n, self.p)) * s + b
        per = x.numel() if self.kind == 'weight' or x.dim() < 2 else x[0].numel()
        g = 1.0 / math.sqrt(per * self.p)
        out: torch.Tensor = LsqPlusFunction.apply(x, s, self.beta, self.n, self.p, g)
        return out

    def extra_repr(self) -> str:
        return f'bits={self.bits}, kind={self.kind!r}, range=[{self.n}, {self.p}]'


# -------------------------------------------------------------------------------- DoReFa
def quantize_k(r: torch.Tensor, k: int) -> torch.Tensor:
    """round((2^k - 1) r) / (2^k - 1), straight-through; ``r`` in [0, 1]."""
    levels = 2**k - 1
    return round_ste(r * levels) / levels


class DoReFaWeight(nn.Module):
    """DoReFa-Net weights: k = 1: sign(w) * mean|w| (identity backward, per tensor);
    k > 1: 2 quantize_k(tanh(w) / (2 max|tanh(w)|) + 1/2) - 1."""

    def __init__(self, bits: int) -> None:
        super().__init__()
        if not 1 <= bits <= 8:
            raise ConfigError(f'DoReFa needs 1 to 8 bits, got {bits!r}')
        self.bits = bits

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        if self.bits == 1:
            scale = w.abs().mean().detach()
            return binary_sign(w) * scale if _exporting() else SignSTE.apply(w, scale)
        t = torch.tanh(w)
        return 2 * quantize_k(t / (2 * t.abs().max()) + 0.5, self.bits) - 1

    def extra_repr(self) -> str:
        return f'bits={self.bits}'


class DoReFaActivation(nn.Module):
    """DoReFa-Net activations: quantize_k(clip(a, 0, 1)); gradient 1 inside [0, 1]."""

    def __init__(self, bits: int) -> None:
        super().__init__()
        if not 1 <= bits <= 8:
            raise ConfigError(f'DoReFa needs 1 to 8 bits, got {bits!r}')
        self.bits = bits

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        return quantize_k(torch.clamp(a, 0.0, 1.0), self.bits)

    def extra_repr(self) -> str:
        return f'bits={self.bits}'


# -------------------------------------------------------------------------------- IR-Net
def ede_schedule(epoch: int, epochs: int) -> tuple[float, float]:
    """IR-Net's EDE (t, k) at ``epoch`` of ``epochs``: t = T_min 10^((e/E) log10(T_max /
    T_min)), k = max(1/t, 1).

    Raises:
        ConfigError: epochs < 1 or epoch outside [0, epochs].
    """
    if epochs < 1 or not 0 <= epoch <= epochs:
        raise ConfigError(f'EDE schedule needs 0 <= epoch <= epochs, epochs >= 1; got '
                          f'epoch={epoch!r}, epochs={epochs!r}')
    t = T_MIN * 10 ** (epoch / epochs * math.log10(T_MAX / T_MIN))
    return t, max(1.0 / t, 1.0)


class EdeSignFunction(torch.autograd.Function):
    """binary_sign(x) forward; backward k t (1 - tanh^2(t x)) (IR-Net's EDE)."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, t: float, k: float) -> torch.Tensor:
        ctx.save_for_backward(x)
        ctx.t, ctx.k = t, k
        return binary_sign(x)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None, None]:
        (x,) = ctx.saved_tensors
        return grad * ctx.k * ctx.t * (1 - torch.tanh(ctx.t * x) ** 2), None, None


class _Ede(nn.Module):
    """Holds the EDE (t, k) of the current epoch, set by :meth:`set_epoch`."""

    def __init__(self) -> None:
        super().__init__()
        self.t, self.k = ede_schedule(0, 1)

    def set_epoch(self, epoch: int, epochs: int) -> None:
        """Move the EDE schedule to ``epoch`` of ``epochs`` (call once per epoch)."""
        self.t, self.k = ede_schedule(epoch, epochs)

    def _sign(self, x: torch.Tensor) -> torch.Tensor:
        if _exporting():
            return binary_sign(x)
        out: torch.Tensor = EdeSignFunction.apply(x, self.t, self.k)
        return out


class EdeSign(_Ede):
    """IR-Net activation binarizer: sign(a), EDE backward."""

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        return self._sign(a)

    def extra_repr(self) -> str:
        return f't={self.t:.4g}, k={self.k:.4g}'


class IrNetWeight(_Ede):
    """IR-Net weights (Libra-PB): per output channel W_hat = (W - mean) / std
    (``standardise=False``: IRNet*, W - mean only), then
    sign(W_hat) * 2^round(log2 mean|W_hat|) with the scale detached and EDE backward.
    std is the unbiased (n - 1) one, as in the IR-Net code."""

    def __init__(self, standardise: bool = True) -> None:
        super().__init__()
        self.standardise = standardise

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        flat = w.reshape(w.shape[0], -1)
        shape = (-1,) + (1,) * (w.dim() - 1)
        wh = w - flat.mean(1).reshape(shape)
        if self.standardise:
            wh = wh / wh.reshape(w.shape[0], -1).std(1).reshape(shape)
        mean_abs = wh.reshape(w.shape[0], -1).abs().mean(1)
        scale = torch.pow(2.0, torch.round(torch.log2(mean_abs))).reshape(shape).detach()
        return self._sign(wh) * scale

    def extra_repr(self) -> str:
        return f'standardise={self.standardise}, t={self.t:.4g}, k={self.k:.4g}'


# ------------------------------------------------------------------------------ ReActNet
class ApproxSignFunction(torch.autograd.Function):
    """binary_sign(x) forward; backward 2 + 2x on [-1, 0), 2 - 2x on [0, 1), else 0."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(x)
        return binary_sign(x)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> torch.Tensor:
        (x,) = ctx.saved_tensors
        neg = (x >= -1) & (x < 0)
        pos = (x >= 0) & (x < 1)
        slope = torch.where(neg, 2 + 2 * x, torch.where(pos, 2 - 2 * x, torch.zeros_like(x)))
        return grad * slope


def _channel_shape(x: torch.Tensor) -> tuple[int, ...]:
    """Broadcast shape of a per-channel (dim 1) parameter against ``x``."""
    return (1, -1) + (1,) * (x.dim() - 2)


class RSign(nn.Module):
    """ReActNet activation binarizer: sign(x - alpha_c), learnable per-channel alpha
    (channel = dim 1; features for (B, F) inputs), ApproxSign backward."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.alpha = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        u = x - self.alpha.reshape(_channel_shape(x))
        if _exporting():
            return binary_sign(u)
        out: torch.Tensor = ApproxSignFunction.apply(u)
        return out

    def extra_repr(self) -> str:
        return f'channels={self.alpha.numel()}'


class RPReLU(nn.Module):
    """ReActNet's RPReLU, per channel: x - gamma + zeta if x > gamma, else
    beta (x - gamma) + zeta. ``slope`` initialises beta (the float model's LeakyReLU
    slope, so that an RPReLU network starts as the float one)."""

    def __init__(self, channels: int, slope: float = 0.25) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.zeros(channels))
        self.beta = nn.Parameter(torch.full((channels,), float(slope)))
        self.zeta = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = _channel_shape(x)
        u = x - self.gamma.reshape(shape)
        return torch.where(u > 0, u, self.beta.reshape(shape) * u) + self.zeta.reshape(shape)

    def extra_repr(self) -> str:
        return f'channels={self.gamma.numel()}'


class ReActWeight(nn.Module):
    """ReActNet weights: sign(W) * mean|W| per output channel (scale detached); the
    gradient goes straight through clamp(W, -1, 1) (1 inside, 0 outside)."""

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        shape = (-1,) + (1,) * (w.dim() - 1)
        scale = w.reshape(w.shape[0], -1).abs().mean(1).reshape(shape).detach()
        binary = binary_sign(w) * scale
        if _exporting():
            return binary
        clipped = torch.clamp(w, -1.0, 1.0)
        return binary.detach() - clipped.detach() + clipped


# ----------------------------------------------------------------------------- training
def set_epoch(model: nn.Module, epoch: int, epochs: int) -> int:
    """Call ``set_epoch(epoch, epochs)`` on every sub-module that has it (IR-Net's
    EDE schedule); returns how many were set. Call at the start of each epoch.

    Raises:
        ConfigError: see :func:`ede_schedule`.
    """
    count = 0
    for module in model.modules():
        set_module_epoch = getattr(module, 'set_epoch', None)
        if module is not model and callable(set_module_epoch):
            set_module_epoch(epoch, epochs)
            count += 1
    return count


def distillation_loss(student: torch.Tensor, teacher: torch.Tensor) -> torch.Tensor:
    """ReActNet's distributional loss for this regression task: MSE between the
    binary student's outputs and the float teacher's (teacher detached)."""
    return torch.nn.functional.mse_loss(student, teacher.detach())
