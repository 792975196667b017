"""The real predictor process with an int8 ONNX model never imports torch."""

from __future__ import annotations

import os
import re

import pytest
from ros_helpers import Probe, spawn

__all__ = ['spawn']

# -X importtime lines: 'import time: self [us] | cumulative | <indent>module'
_IMPORTED = re.compile(r'^import time:\s+\d+ \|\s+\d+ \|\s*(\S+)\s*$', re.MULTILINE)
# the line the node logs once its model is loaded, warmed up and subscribed
_MODEL_LINE = re.compile(r' \((onnxruntime|openvino-\w+), ')


@pytest.mark.slow
@pytest.mark.parametrize('model', ['evs-int8', 'fusion-int8'])
def test_predictor_with_an_int8_model_runs_without_torch(spawn, model):
    env = {**os.environ, 'PYTHONPROFILEIMPORTTIME': '1'}  # = python -X importtime
    node = spawn('eva_ros.nodes.predictor', '--model', model, name='predictor', env=env)
    # the node logs this line once its model is loaded, warmed up and subscribed
    Probe.wait(lambda: _MODEL_LINE.search(node.stderr()) or not node.running(), 60,
               'no model line from the predictor')
    assert node.running(), node.stderr()[-2000:]
    imported = set(_IMPORTED.findall(node.stderr()))
    assert {'eva_ros.models.backend', 'rclpy'} <= imported  # the pattern works
    assert imported & {'onnxruntime', 'openvino'}
    assert not {m for m in imported if m.split('.')[0] == 'torch'}
    assert node.stop() == 0
