"""The paper's networks, their checkpoints, ONNX export and inference backends."""
