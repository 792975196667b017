"""OpenVINO beside ONNX Runtime and torch: the same graphs, the same checks at load, the
precision said in the backend's name; 'auto' picks a runtime and precision from a short
probe and says why; without openvino everything works as before."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bad_model_files import (
    metadata_of_another_model,
    shipped_pair,
    tiny_checkpoint,
    zero_largest_weight,
)
from detector_helpers import raw_outputs, tiny_detector

from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.models import backend as backend_mod
from eva_ros.models.backend import BACKENDS, load_backend, openvino_available, probe_window
from eva_ros.runtime.engine import PredictorConfig, resolve_model
from eva_ros.runtime.params import declarations

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / 'eva_ros' / 'models' / 'shipped'
needs_openvino = pytest.mark.skipif(not openvino_available(),
                                    reason='openvino is not installed (pip install openvino)')


def _real_like(cfg):
    """The probe window and a second one with the ball elsewhere: sparse, as real ones."""
    a = probe_window(cfg)
    b = {n: np.roll(x, (-20, 15), axis=(1, 2)) for n, x in a.items()}
    return {n: np.stack([a[n], b[n]]) for n in a}


# -- the same numbers as torch ----------------------------------------------------------
@needs_openvino
@pytest.mark.parametrize('name', ['evs', 'fusion'])
def test_openvino_gives_torch_outputs_on_the_shipped_models(name):
    """f32 as exactly as ONNX Runtime (the export's limit, 1e-4); the CPU's default
    precision (bf16 on AMX) within the tolerance 'auto' allows it."""
    with load_backend(SHIPPED / f'{name}.pt', 'torch') as eager, \
            load_backend(SHIPPED / f'{name}.pt', 'openvino-f32') as f32, \
            load_backend(SHIPPED / f'{name}.pt', 'openvino') as default:
        assert f32.backend == 'openvino-f32' and f32.source.endswith(f'{name}.onnx')
        assert default.backend == f'openvino-{default.precision}'
        feeds = _real_like(eager.config)
        want = eager.predict_batch(**feeds)
        assert np.abs(f32.predict_batch(**feeds) - want).max() < 1e-4
        assert np.abs(default.predict_batch(**feeds) - want).max() < backend_mod.PRECISION_TOL


@needs_openvino
@pytest.mark.parametrize('name', ['evs-int8', 'fusion-int8'])
def test_openvino_runs_the_int8_graphs_close_to_float(name):
    """As the int8 graphs under ONNX Runtime (test_models_shipped): within 5 cm, 50 ms."""
    path = resolve_model(name)
    with load_backend(SHIPPED / f'{name.removesuffix("-int8")}.pt', 'torch') as eager:
        feeds = _real_like(eager.config)
        want = eager.predict_batch(**feeds)
    for which in ('openvino', 'openvino-f32'):
        with load_backend(path, which) as int8:
            assert np.abs(int8.predict_batch(**feeds) - want).max() < 0.05, which


@needs_openvino
def test_a_batch_is_the_batch_1_graph_sample_by_sample(tmp_path):
    with load_backend(tiny_checkpoint(tmp_path), 'openvino') as pred:
        feeds = _real_like(pred.config)
        batch = pred.predict_batch(**feeds)
        assert batch.shape == (2, 3)
        for i in range(2):
            assert tuple(batch[i].tolist()) == pred.predict(events=feeds['events'][i])


@needs_openvino
def test_a_detector_predicts_its_seven_outputs_under_openvino(tmp_path):
    detection = (0.8, 100.25, 200.5, 14.0, 0.75, 1.5, 0.25)
    with load_backend(tiny_detector(tmp_path, raw=raw_outputs(*detection)),
                      'openvino-f32') as model:
        out = model.predict(events=np.zeros((1, 80, 80), np.float32))
        np.testing.assert_allclose(out, detection, rtol=1e-5)


@needs_openvino
def test_a_closed_openvino_predictor_refuses_to_run(tmp_path):
    with load_backend(tiny_checkpoint(tmp_path), 'openvino') as pred:
        pred.predict(events=np.zeros((1, 80, 80), np.float32))
    with pytest.raises(ValueError, match=r"<OpenVinoPredictor evs-50Hz backend=openvino-\w+ "
                                         r"from '.*evs.onnx'> is closed"):
        pred.predict(events=np.zeros((1, 80, 80), np.float32))


# -- the backend parameter --------------------------------------------------------------
def test_the_backend_parameter_takes_the_backend_names_and_no_other():
    (decl,) = [p for p in declarations(PredictorConfig) if p.name == 'backend']
    assert decl.choices == BACKENDS
    assert {'openvino', 'openvino-f32'} <= set(BACKENDS)
    for name in BACKENDS:
        decl.check(name)
        PredictorConfig(backend=name).validate()
    for name in ('openvino-bf16', 'OpenVINO', 'tensorrt'):
        with pytest.raises(ConfigError, match=f"unknown backend {name!r}; expected one of"):
            decl.check(name)
        with pytest.raises(ConfigError, match=f"unknown backend {name!r}"):
            load_backend(SHIPPED / 'evs.onnx', name)


# -- auto: the probe, its rule, its line ------------------------------------------------
@needs_openvino
def test_auto_picks_a_candidate_and_says_why_in_one_line():
    lines: list[str] = []
    with load_backend(SHIPPED / 'evs.onnx', 'auto', log=lines.append) as pred:
        assert lines == [pred.chosen]
        (line,) = lines
        assert line.startswith(f'backend auto: {pred.backend}, ')
        assert '\n' not in line and 'ms a call on the warm-up input (vs ' in line
        for other in ('onnxruntime', 'openvino-f32'):
            assert other in line
        if pred.precision != 'f32':
            assert f'{pred.precision} within ' in line and 'of f32 on the probe' in line


@needs_openvino
def test_auto_refuses_a_lower_precision_outside_the_tolerance(monkeypatch):
    """The rule is the tolerance, not the timing: with none allowed, bf16 is refused
    however fast it is."""
    with load_backend(SHIPPED / 'evs.onnx', 'openvino') as default:
        lower = default.precision
    if lower == 'f32':
        pytest.skip('OpenVINO runs at f32 on this CPU: no lower precision to refuse')
    monkeypatch.setattr(backend_mod, 'PRECISION_TOL', 0.0)
    with load_backend(SHIPPED / 'evs.onnx', 'auto') as pred:
        assert pred.precision == 'f32'
        assert f'; {lower} refused: ' in pred.chosen and '(limit 0e+00)' in pred.chosen


@needs_openvino
@pytest.mark.parametrize(('times_ms', 'chosen'), [
    ((1.0, 0.5, 0.95), 'openvino-bf16'),  # 50 % faster: it
    ((1.0, 0.95, 0.92), 'onnxruntime'),   # under 10 % faster: the one before stays
    ((0.3, 0.22, 0.25), 'onnxruntime'),   # 27 % but 0.08 ms: within a short probe's noise
    ((1.0, 0.85, 0.6), 'openvino-f32'),   # each switch measured against the best so far
])
def test_auto_leaves_the_runtime_before_only_for_a_clear_gain(monkeypatch, times_ms, chosen):
    if load_backend(SHIPPED / 'evs.onnx', 'openvino').precision != 'bf16':
        pytest.skip('this CPU has no bf16: OpenVINO has one precision here')
    monkeypatch.setattr(backend_mod, '_median_call_s',
                        lambda preds, inputs: [t / 1e3 for t in times_ms])
    with load_backend(SHIPPED / 'evs.onnx', 'auto') as pred:
        assert pred.backend == chosen, pred.chosen


@needs_openvino
def test_auto_goes_on_without_a_runtime_that_cannot_load_the_graph(monkeypatch):
    """An operator OpenVINO lacks (here: made to fail) leaves ONNX Runtime, said in the
    line; asked for by name, the failure is the error."""
    def refuse(self, model, config, *args):
        raise ModelLoadError('OpenVINO cannot run ONNX file: no such operator')

    monkeypatch.setattr(backend_mod.OpenVinoPredictor, '__init__', refuse)
    with load_backend(SHIPPED / 'evs.onnx', 'auto') as pred:
        assert pred.backend == 'onnxruntime'
        assert pred.chosen == ('backend auto: onnxruntime, the only candidate; openvino could '
                               'not load it: OpenVINO cannot run ONNX file: no such operator')
    with pytest.raises(ModelLoadError, match='no such operator'):
        load_backend(SHIPPED / 'evs.onnx', 'openvino')


# -- the checks at load hold under openvino ---------------------------------------------
@needs_openvino
@pytest.mark.parametrize('which', ['openvino', 'openvino-f32', 'auto'])
def test_a_sibling_onnx_whose_largest_weight_was_zeroed_is_refused_under_openvino(
        tmp_path, which):
    """Checked at f32 whatever precision then runs (bf16 alone would miss 1e-4)."""
    pt = shipped_pair(tmp_path)
    zero_largest_weight(pt.with_suffix('.onnx'))
    sibling = str(pt.with_suffix('.onnx'))
    with pytest.raises(ModelLoadError, match=f'{sibling!r} states the weights of {str(pt)!r} '
                                             'but differs from them by [0-9.e+-]+ on a probe '
                                             'input; re-export it with eva_ros export'):
        load_backend(pt, which)


@needs_openvino
def test_a_sibling_onnx_of_other_weights_is_refused_under_openvino(tmp_path):
    pt = tiny_checkpoint(tmp_path, 'm', seed=0)
    (tmp_path / 'other').mkdir()
    other = tiny_checkpoint(tmp_path / 'other', 'm', seed=1)
    other.with_suffix('.onnx').replace(pt.with_suffix('.onnx'))
    with pytest.raises(ModelLoadError, match='was exported from other weights than'):
        load_backend(pt, 'openvino')


@needs_openvino
def test_a_checked_sibling_is_used_at_the_cpus_precision(tmp_path):
    pt = shipped_pair(tmp_path)
    with load_backend(pt, 'openvino') as pred:
        assert pred.source == str(pt.with_suffix('.onnx'))


@needs_openvino
def test_onnx_whose_metadata_claims_another_model_is_refused_under_openvino(tmp_path):
    path = metadata_of_another_model(tmp_path)
    with pytest.raises(ModelLoadError, match=r"ONNX file '.*evs-50Hz-claims-25Hz.onnx' has "
                                             r"input events of shape \['\?', 1, 80, 80\], "
                                             r'its metadata \(evs-25Hz\) says '
                                             r'\(batch, 2, 80, 80\)'):
        load_backend(path, 'openvino')


@needs_openvino
def test_junk_and_foreign_onnx_files_are_refused_under_openvino(tmp_path):
    (tmp_path / 'junk.onnx').write_bytes(b'not a model')
    with pytest.raises(ModelLoadError, match=r"ONNX file '.*junk.onnx' is corrupt or not "
                                             r"ONNX: Model can't be parsed"):
        load_backend(tmp_path / 'junk.onnx', 'openvino')
    import onnx

    path = tiny_checkpoint(tmp_path).with_suffix('.onnx')
    proto = onnx.load(str(path))
    del proto.metadata_props[:]
    onnx.save(proto, str(path))
    with pytest.raises(ModelLoadError, match='has no eva_ros metadata'):
        load_backend(path, 'openvino-f32')
    with pytest.raises(ModelLoadError, match="has windows_stacked=1, expected 2"):
        load_backend(SHIPPED / 'evs.onnx', 'openvino', expect={'windows_stacked': 2})


# -- without openvino -------------------------------------------------------------------
def test_without_openvino_asking_for_it_says_so_and_auto_works_as_before(tmp_path,
                                                                         monkeypatch):
    monkeypatch.setitem(sys.modules, 'openvino', None)  # import now raises ImportError
    assert not openvino_available()
    for name in ('openvino', 'openvino-f32'):
        with pytest.raises(ModelLoadError, match=f"backend {name!r} requested but openvino is "
                                                 r'not installed \(pip install openvino, or '
                                                 "use backend 'onnxruntime'\\)"):
            load_backend(SHIPPED / 'evs.onnx', name)
    with load_backend(SHIPPED / 'evs.onnx') as pred:
        assert pred.backend == 'onnxruntime'
        assert pred.chosen == 'backend auto: onnxruntime, the only candidate'


# -- in a fresh interpreter: no torch on the .onnx path, no call home ---------------------
_LOAD = '''
import json, os, sys, threading
import numpy as np
from eva_ros.models.backend import load_backend
with load_backend(sys.argv[1], 'auto') as model:
    model.predict(events=np.zeros((1, 80, 80), np.float32))
    print(json.dumps({'backend': model.backend,
                      'torch': sorted(m for m in sys.modules if m.split('.')[0] == 'torch'),
                      'optout': os.environ.get('OPENVINO_TELEMETRY_OPTOUT'),
                      'threads': sorted(t.name for t in threading.enumerate())}))
'''


@needs_openvino
def test_openvino_loads_without_torch_and_with_its_telemetry_off(tmp_path):
    """Importing openvino sends a usage event to the vendor by default (a sender thread,
    a client id under ~/intel): eva_ros opts out unless the environment says otherwise."""
    env = {k: v for k, v in os.environ.items() if k != 'OPENVINO_TELEMETRY_OPTOUT'}
    env['HOME'] = str(tmp_path)
    out = subprocess.run([sys.executable, '-c', _LOAD, str(resolve_model('evs-int8'))],
                         capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.splitlines()[-1])
    assert got['torch'] == [] and got['optout'] == '1'
    assert not [t for t in got['threads'] if 'telemetry' in t]
    assert not (tmp_path / 'intel').exists()
