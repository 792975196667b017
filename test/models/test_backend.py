"""The ONNX path imports no torch; a closed predictor says so."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from eva_ros.models.backend import load_backend
from eva_ros.models.build import build_model
from eva_ros.models.checkpoint import save_checkpoint
from eva_ros.models.config import ModelConfig, TargetNorm

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / 'eva_ros' / 'models' / 'shipped'
ONNX_MODELS = ['evs-int8', 'fusion-int8', 'track-evs', 'track-fusion',
               *(str(p) for p in sorted(SHIPPED.glob('*.onnx')))]
# outputs per model: 3 (y, z, ttc) for the paper's, 7 for a ball detector
N_OUTPUTS = {'track-evs': 7, 'track-fusion': 7}

# What the predictor node does with its model (eva_ros.nodes.predictor: load_model, then
# the Engine and its warm-up), in a fresh interpreter; prints what was imported.
_LOAD = '''
import json, sys
import numpy as np
from eva_ros.runtime.engine import Engine, PredictorConfig, load_model
out = {}
for name in sys.argv[1:]:
    config = PredictorConfig(model=name).validate()
    with load_model(config) as model:
        Engine(config, model, lambda p: None, lambda: 0).warm_up()
        inputs = {n: np.zeros(model.config.input_shape(n), np.float32)
                  for n in model.config.input_names}
        out[name] = [model.backend, *model.predict(**inputs)]
print(json.dumps({'results': out, 'torch': sorted(m for m in sys.modules
                                                  if m.split('.')[0] == 'torch')}))
'''


def _run(code: str, *args: str) -> dict:
    out = subprocess.run([sys.executable, '-c', code, *args], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1])


def test_onnx_path_modules_import_no_torch():
    modules = ['eva_ros.models', 'eva_ros.models.spec', 'eva_ros.models.config',
               'eva_ros.models.checkpoint', 'eva_ros.models.export', 'eva_ros.models.backend',
               'eva_ros.runtime.engine']
    code = ('import importlib, json, sys\n'
            'for m in sys.argv[1:]:\n'
            '    importlib.import_module(m)\n'
            "print(json.dumps({'torch': 'torch' in sys.modules}))\n")
    assert _run(code, *modules) == {'torch': False}


@pytest.mark.slow
def test_shipped_onnx_models_load_and_run_without_torch():
    # evs, rgb, fusion, the two detectors, the four int8 graphs; the shipped names
    assert len(ONNX_MODELS) == 4 + 9
    got = _run(_LOAD, *ONNX_MODELS)
    assert got['torch'] == []
    assert sorted(got['results']) == sorted(ONNX_MODELS)
    for name, (backend, *out) in got['results'].items():
        assert backend == 'onnxruntime' or backend.startswith('openvino-'), name
        n = N_OUTPUTS.get(name, 7 if Path(name).name.startswith(('evs_det', 'fusion_det')) else 3)
        assert len(out) == n and np.isfinite(out).all(), name


def test_a_checkpoint_needs_torch_and_says_so_in_sys_modules(tmp_path):
    """The contrast: a .pt model is read by torch (the check above is not vacuous)."""
    cfg = ModelConfig(channels=(4,) * 6, hidden=8, embed=4)
    torch.manual_seed(0)
    save_checkpoint(tmp_path / 'evs.pt', build_model(cfg).eval(), cfg, TargetNorm())
    got = _run(_LOAD, str(tmp_path / 'evs.pt'))
    assert 'torch' in got['torch']


def test_a_closed_torch_predictor_refuses_to_run(tmp_path):
    cfg = ModelConfig(channels=(4,) * 6, hidden=8, embed=4)
    torch.manual_seed(0)
    save_checkpoint(tmp_path / 'evs.pt', build_model(cfg).eval(), cfg, TargetNorm())
    with load_backend(tmp_path / 'evs.pt', 'torch') as pred:
        assert len(pred.predict(events=np.zeros((1, 80, 80), np.float32))) == 3
    with pytest.raises(ValueError, match=r"<TorchPredictor evs-50Hz backend=torch from '.*"
                                         r"evs.pt'> is closed"):
        pred.predict(events=np.zeros((1, 80, 80), np.float32))
