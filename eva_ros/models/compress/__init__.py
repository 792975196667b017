"""Compressed variants of the networks: LSQ+ (2-8 bit), binary, their cost, int8 ONNX, XNOR conv."""

from eva_ros._exports import lazy_exports

__all__, __getattr__ = lazy_exports(__name__, {
    'CompressionSpec': 'spec', 'parse_compression': 'spec',
    'compress_model': 'models', 'model_cost': 'cost', 'quantize_int8': 'int8',
    'xnor_conv2d': 'xnor',
})
