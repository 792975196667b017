"""Compressed variants of the networks: LSQ+ (2-8 bit) and binary quantizers, XNOR conv."""

from eva_ros._exports import lazy_exports

__all__, __getattr__ = lazy_exports(__name__, {
    'compress_model': 'models', 'xnor_conv2d': 'xnor',
})
