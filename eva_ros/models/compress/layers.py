"""Convolution and linear layers whose weights and inputs pass through quantizers.

A quantized layer computes ``op(act_quant(x), weight_quant(W)) + bias``: the MACs run
on quantized (or binary) operands, which is what an integer or XNOR kernel would
compute; the bias (and the batch norm that follows) stays in 32 bits.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812


class QuantConv2d(nn.Conv2d):
    """``nn.Conv2d`` with ``weight_quant`` on its weight and ``act_quant`` on its input.

    ``bits`` (weights and activations, 32 for float) is recorded for cost accounting.
    """

    def __init__(self, conv: nn.Conv2d, weight_quant: nn.Module, act_quant: nn.Module,
                 bits: int) -> None:
        # nn.Conv2d stores its sizes as tuples of 2 (and padding as one or a string), which
        # its own annotations (int or tuple[int, int]) do not cover
        super().__init__(conv.in_channels, conv.out_channels,
                         conv.kernel_size,  # type: ignore[arg-type]
                         conv.stride,  # type: ignore[arg-type]
                         conv.padding,  # type: ignore[arg-type]
                         conv.dilation,  # type: ignore[arg-type]
                         conv.groups, conv.bias is not None, conv.padding_mode)
        self.weight = conv.weight  # shares the float layer's parameters
        self.bias = conv.bias
        self.weight_quant = weight_quant
        self.act_quant = act_quant
        self.bits = bits

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._conv_forward(self.act_quant(x), self.weight_quant(self.weight), self.bias)

    def extra_repr(self) -> str:
        return f'{super().extra_repr()}, bits={self.bits}'


class QuantLinear(nn.Linear):
    """``nn.Linear`` with ``weight_quant`` on its weight and ``act_quant`` on its input."""

    def __init__(self, linear: nn.Linear, weight_quant: nn.Module, act_quant: nn.Module,
                 bits: int) -> None:
        super().__init__(linear.in_features, linear.out_features, linear.bias is not None)
        self.weight = linear.weight
        self.bias = linear.bias
        self.weight_quant = weight_quant
        self.act_quant = act_quant
        self.bits = bits

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.linear(self.act_quant(x), self.weight_quant(self.weight), self.bias)

    def extra_repr(self) -> str:
        return f'{super().extra_repr()}, bits={self.bits}'


def layer_bits(module: nn.Module) -> int:
    """Bit width of a layer's weights and activations: ``bits`` of a quantized layer,
    32 for a float one."""
    return int(getattr(module, 'bits', 32))
