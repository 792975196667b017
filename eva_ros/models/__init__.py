"""The paper's networks: configs, building, checkpoints, ONNX export, inference backends."""

from eva_ros._exports import lazy_exports

__all__, __getattr__ = lazy_exports(__name__, {
    'ModelConfig': 'config', 'CompressionSpec': 'spec', 'parse_compression': 'spec',
    'build_model': 'build',
    'Checkpoint': 'checkpoint', 'load_checkpoint': 'checkpoint', 'save_checkpoint': 'checkpoint',
    'export_onnx': 'export', 'read_metadata': 'export',
    'Predictor': 'backend', 'load_backend': 'backend',
    'model_cost': 'cost', 'quantize_int8': 'int8',
})
