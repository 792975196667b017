"""The network of a config: :func:`build_model`, float or compressed.

Above both :mod:`eva_ros.models.nets` (the float networks) and
:mod:`eva_ros.models.compress` (which turns a float network into its quantized or
binary variant), so that neither of them needs the other's module.
"""

from __future__ import annotations

from torch import nn

from eva_ros.models.compress.models import compress_model
from eva_ros.models.config import ModelConfig
from eva_ros.models.nets import FusionNet, SingleNet
from eva_ros.models.spec import parse_compression


def build_model(cfg: ModelConfig) -> nn.Module:
    """The network for ``cfg``; call it as ``model(*inputs)`` in ``cfg.input_names`` order.

    With ``cfg.compression`` set, its quantized or binary variant
    (:func:`eva_ros.models.compress.models.compress_model` of the float network; a
    compressed config is always single-branch, :class:`ModelConfig` refuses fusion).
    """
    spec = parse_compression(cfg.compression)
    if spec is None:
        return FusionNet(cfg) if cfg.modality == 'fusion' else SingleNet(cfg)
    return compress_model(SingleNet(cfg), spec)
