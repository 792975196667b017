"""Compressed (quantized or binary) variants of the single-branch networks.

:func:`compress_model` turns a float :class:`~eva_ros.models.nets.SingleNet` (the EVS
model, or the RGB one) into its compressed variant in place: every ``Conv2d`` and
``Linear`` becomes a :class:`~eva_ros.models.compress.layers.QuantConv2d` /
:class:`~eva_ros.models.compress.layers.QuantLinear` that quantizes **both** its weights and
its input activations (the reference code quantized activations only). With
``keep_first_last`` the first convolution and the output layer use LSQ+ at
:data:`~eva_ros.models.compress.spec.FIRST_LAST_BITS` bits instead. ReActNet also replaces
every LeakyReLU by an RPReLU initialised to the same slope.

Parameter names stay those of the float network (the quantizers add their own under
``<layer>.weight_quant`` and ``<layer>.act_quant``), so float weights carry over when
a float model is compressed for fine-tuning.
"""

from __future__ import annotations

import dataclasses

from torch import nn

from eva_ros.errors import ConfigError
from eva_ros.models.compress import quantizers as q
from eva_ros.models.compress.layers import QuantConv2d, QuantLinear
from eva_ros.models.compress.spec import FIRST_LAST_BITS, CompressionSpec, parse_compression


def _quantizers(spec: CompressionSpec, first_or_last: bool, in_channels: int):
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
        in_ch = layer.in_channels if isinstance(layer, nn.Conv2d) else layer.in_features
        wq, aq, bits = _quantizers(spec, i in (0, last), in_ch)
        cls = QuantConv2d if isinstance(layer, nn.Conv2d) else QuantLinear
        _set(model, name, cls(layer, wq, aq, bits))
    if spec.method == 'reactnet':
        _leaky_to_rprelu(model)
    return model


def _leaky_to_rprelu(model: nn.Module):
    """Each LeakyReLU -> RPReLU over the channels of the layer that precedes it."""
    channels = None
    for name, m in list(model.named_modules()):
        if isinstance(m, nn.Conv2d):
            channels = m.out_channels
        elif isinstance(m, nn.Linear):
            channels = m.out_features
        elif isinstance(m, nn.LeakyReLU):
            _set(model, name, q.RPReLU(channels, m.negative_slope))


def _set(root: nn.Module, dotted: str, module: nn.Module):
    parent, _, leaf = dotted.rpartition('.')
    setattr(root.get_submodule(parent) if parent else root, leaf, module)


def build_compressed(cfg) -> nn.Module:
    """The compressed network of ``cfg`` (a ModelConfig whose ``compression`` is set).

    Raises:
        ConfigError: no compression in ``cfg``, or a modality without a single branch.
    """
    from eva_ros.models.nets import SingleNet

    spec = parse_compression(getattr(cfg, 'compression', ''))
    if spec is None:
        raise ConfigError('build_compressed needs a config with compression set, got none')
    if cfg.modality == 'fusion':
        raise ConfigError('compression is implemented for the single-branch models (evs, rgb), '
                          "got modality 'fusion'")
    return compress_model(SingleNet(cfg), spec)


def compressed_config(cfg, spec: CompressionSpec | str | None):
    """``cfg`` with ``compression`` set to the canonical form of ``spec`` ('' for None)."""
    text = '' if spec is None else str(spec if isinstance(spec, CompressionSpec)
                                       else CompressionSpec.parse(spec))
    return dataclasses.replace(cfg, compression=text)


def initialise_quantizers(model: nn.Module, batches) -> int:
    """Run ``model`` in training mode, without gradients, on ``batches`` (tuples of
    inputs) until every LSQ+ quantizer has finished its data-driven initialisation;
    returns the number of batches used (0 when there is nothing to initialise).

    Do this before wrapping the model in DDP (whose constructor then broadcasts rank 0's
    scales and offsets to every rank) and before copying it for SWA.
    """
    import torch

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
