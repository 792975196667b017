"""Compressed (quantized or binary) variants of the single-branch networks.

:func:`compress_model` turns a float :class:`~eva_ros.models.nets.SingleNet` (the EVS
model, or the RGB one) into its compressed variant in place: every ``Conv2d`` and
``Linear`` becomes a :class:`~eva_ros.models.compress.layers.QuantConv2d` /
:class:`~eva_ros.models.compress.layers.QuantLinear` that quantizes **both** its weights and
its input activations (the reference code quantized activations only). With
``keep_first_last`` the first convolution and the output layer use LSQ+ at
:data:`~eva_ros.models.spec.FIRST_LAST_BITS` bits instead. ReActNet also replaces
every LeakyReLU by an RPReLU initialised to the same slope.

Parameter names stay those of the float network (the quantizers add their own under
``<layer>.weight_quant`` and ``<layer>.act_quant``), so float weights carry over when
a float model is compressed for fine-tuning. :func:`eva_ros.models.build.build_model`
builds the compressed network of a config with ``compression`` set.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

import torch
from torch import nn

from eva_ros.errors import ConfigError
from eva_ros.models.compress import quantizers as q
from eva_ros.models.compress.layers import QuantConv2d, QuantLinear
from eva_ros.models.config import ModelConfig
from eva_ros.models.spec import FIRST_LAST_BITS, CompressionSpec


def _quantizers(spec: CompressionSpec, first_or_last: bool,
                in_channels: int) -> tuple[nn.Module, nn.Module, int]:
    """(weight quantizer, input-activation quantizer, bits) of one layer."""
    bits = spec.layer_bits(first_or_last)
    if first_or_last and spec.keep_first_last and bits == FIRST_LAST_BITS:
        method = 'lsq+'
    else:
        method = spec.method
    if method == 'lsq+':
        return (q.LsqPlusQuantizer(bits, 'weight'), q.LsqPlusQuantizer(bits, 'activation'), bits)
    if method == 'dorefa':
        return q.DoReFaWeight(bits), q.DoReFaActivation(bits), bits
    if method in ('irnet', 'irnet*'):
        return q.IrNetWeight(standardise=method == 'irnet'), q.EdeSign(), 1
    return q.ReActWeight(), q.RSign(in_channels), 1  # reactnet


def compress_model(model: nn.Module, spec: CompressionSpec | str) -> nn.Module:
    """Replace the layers of ``model`` (a SingleNet) by their compressed forms, in place.

    The new layers share the float layers' weight and bias parameters. Returns
    ``model``.

    Raises:
        ConfigError: ``model`` has no conv/linear layers, or is already compressed.
    """
    if isinstance(spec, str):
        spec = CompressionSpec.parse(spec)
    named = [(name, m) for name, m in model.named_modules() if isinstance(m, nn.Conv2d | nn.Linear)]
    if not named:
        raise ConfigError(f'{type(model).__name__} has no Conv2d or Linear layer to compress')
    if any(isinstance(m, QuantConv2d | QuantLinear) for _, m in named):
        raise ConfigError(f'{type(model).__name__} is already compressed')
    last = len(named) - 1
    for i, (name, layer) in enumerate(named):
        quantized: nn.Module
        if isinstance(layer, nn.Conv2d):
            wq, aq, bits = _quantizers(spec, i in (0, last), layer.in_channels)
            quantized = QuantConv2d(layer, wq, aq, bits)
        else:
            wq, aq, bits = _quantizers(spec, i in (0, last), layer.in_features)
            quantized = QuantLinear(layer, wq, aq, bits)
        _set(model, name, quantized)
    if spec.method == 'reactnet':
        _leaky_to_rprelu(model)
    return model


def _leaky_to_rprelu(model: nn.Module) -> None:
    """Each LeakyReLU -> RPReLU over the channels of the layer that precedes it.

    Raises:
        ConfigError: a LeakyReLU before any Conv2d or Linear (no channel count).
    """
    channels = None
    for name, m in list(model.named_modules()):
        if isinstance(m, nn.Conv2d):
            channels = m.out_channels
        elif isinstance(m, nn.Linear):
            channels = m.out_features
        elif isinstance(m, nn.LeakyReLU):
            if channels is None:
                raise ConfigError(f'{name}: a LeakyReLU before any Conv2d or Linear layer has '
                                  'no channel count for its RPReLU')
            _set(model, name, q.RPReLU(channels, m.negative_slope))


def _set(root: nn.Module, dotted: str, module: nn.Module) -> None:
    parent, _, leaf = dotted.rpartition('.')
    setattr(root.get_submodule(parent) if parent else root, leaf, module)


def compressed_config(cfg: ModelConfig, spec: CompressionSpec | str | None) -> ModelConfig:
    """``cfg`` with ``compression`` set to the canonical form of ``spec`` ('' for None)."""
    text = '' if spec is None else str(spec if isinstance(spec, CompressionSpec)
                                       else CompressionSpec.parse(spec))
    return dataclasses.replace(cfg, compression=text)


def initialise_quantizers(model: nn.Module,
                          batches: Iterable[tuple[torch.Tensor, ...]]) -> int:
    """Run ``model`` in training mode, without gradients, on ``batches`` (tuples of
    inputs) until every LSQ+ quantizer has finished its data-driven initialisation;
    returns the number of batches used (0 when there is nothing to initialise).

    Do this before wrapping the model in DDP (whose constructor then broadcasts rank 0's
    scales and offsets to every rank) and before copying it for SWA.
    """
    quants = [m for m in model.modules() if isinstance(m, q.LsqPlusQuantizer)]
    need = max((m.init_batches - int(m.init_count) for m in quants), default=0)
    if need <= 0:
        return 0
    was_training = model.training
    model.train()
    used = 0
    with torch.no_grad():
        for inputs in batches:
            model(*inputs)
            used += 1
            if used >= need:
                break
    model.train(was_training)
    return used
