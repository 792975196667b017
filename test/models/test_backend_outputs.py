"""The backends return as many outputs as the model has: a ball detector's seven, without
torch on the ONNX path; an ONNX graph whose output disagrees with its config is refused."""

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from detector_helpers import raw_outputs, tiny_detector
from ros_helpers import event_packet, evt3_packets

from eva_ros.bag.types import typestore
from eva_ros.errors import ModelLoadError
from eva_ros.models.backend import load_backend
from eva_ros.models.build import build_model
from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
from eva_ros.models.config import DETECT_OUTPUTS, ModelConfig, TargetNorm
from eva_ros.models.export import export_bytes

ROOT = Path(__file__).resolve().parents[2]
DETECTION = (0.8, 100.25, 200.5, 14.0, 0.75, 1.5, 0.25)


@pytest.fixture(scope='module')
def detector(tmp_path_factory):
    return tiny_detector(tmp_path_factory.mktemp('det'), raw=raw_outputs(*DETECTION))


@pytest.mark.parametrize('backend', ['onnxruntime', 'torch'])
def test_a_detector_predicts_its_seven_outputs(detector, backend):
    with load_backend(detector, backend) as model:
        assert model.config.outputs == DETECT_OUTPUTS
        out = model.predict(events=np.zeros((1, 80, 80), np.float32))
        assert len(out) == 7 and all(isinstance(v, float) for v in out)
        np.testing.assert_allclose(out, DETECTION, rtol=1e-5)
        batch = model.predict_batch(events=np.zeros((3, 1, 80, 80), np.float32))
        assert batch.shape == (3, 7)
        np.testing.assert_allclose(batch, np.tile(DETECTION, (3, 1)), rtol=1e-5)


def test_a_collision_predictor_still_predicts_three(tmp_path):
    cfg = ModelConfig(channels=(4,) * 6, hidden=8, embed=4)
    torch.manual_seed(0)
    save_checkpoint(tmp_path / 'evs.pt', build_model(cfg).eval(), cfg, TargetNorm())
    with load_backend(tmp_path / 'evs.pt', 'onnxruntime') as model:
        assert len(model.predict(events=np.zeros((1, 80, 80), np.float32))) == 3


def test_an_onnx_graph_whose_output_disagrees_with_its_config_is_refused(tmp_path):
    """A collision predictor's graph (3 outputs) whose metadata says 'detector' (7)."""
    cfg = ModelConfig(channels=(4,) * 6, hidden=8, embed=4)
    torch.manual_seed(0)
    ckpt = load_checkpoint(save_checkpoint(tmp_path / 'evs.pt', build_model(cfg).eval(), cfg,
                                           TargetNorm()))
    proto = onnx.load_from_string(export_bytes(ckpt))
    for entry in proto.metadata_props:
        if entry.key == 'eva_ros.config':
            entry.value = json.dumps({**json.loads(entry.value), 'task': 'detect'})
    path = tmp_path / 'wrong.onnx'
    path.write_bytes(proto.SerializeToString())
    with pytest.raises(ModelLoadError, match=r"ONNX file '.*wrong.onnx' has an output of "
                                             r"shape \['batch', 3\], its config says "
                                             r'\(batch, 7\): visible_p, u_px'):
        load_backend(path, 'onnxruntime')


# What the predictor node does with a detector (load_model, the Engine with its tracker
# and warm-up, the packets of a stream), in a fresh interpreter; prints what was imported.
_RUN = '''
import json, struct, sys
from eva_ros.runtime.engine import Engine, PredictorConfig, load_model
config = PredictorConfig(model=sys.argv[1], max_window_wait_ms=1000.0).validate()
data = open(sys.argv[2], 'rb').read()
estimates = []
with load_model(config) as model:
    engine = Engine(config, model, lambda p: None, lambda: 0, publish_estimate=estimates.append)
    engine.warm_up()
    pos = 0
    while pos < len(data):
        (n,) = struct.unpack_from('<I', data, pos)
        engine.offer_packet(data[pos + 4:pos + 4 + n])
        engine.step()
        pos += 4 + n
print(json.dumps({'backend': model.backend, 'states': [e.state for e in estimates],
                  'torch': sorted(m for m in sys.modules if m.split('.')[0] == 'torch')}))
'''


def test_a_detector_onnx_file_runs_the_tracker_without_torch(detector, tmp_path):
    packets = tmp_path / 'packets.bin'
    store = typestore()
    with packets.open('wb') as f:
        for stamp, seq, payload, _ in evt3_packets(0.1, 1e5, 10**18):
            raw = bytes(store.serialize_cdr(event_packet(stamp, seq, payload),
                                            'event_camera_msgs/msg/EventPacket'))
            f.write(struct.pack('<I', len(raw)) + raw)
    out = subprocess.run([sys.executable, '-c', _RUN, str(detector.with_suffix('.onnx')),
                          str(packets)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.splitlines()[-1])
    assert got['torch'] == [] and got['backend'].startswith(('onnxruntime', 'openvino-'))
    assert len(got['states']) >= 4  # one detection, again and again: a ball at rest, held
    assert set(got['states']) <= {'in_hand', 'tracking', 'coasting'} and 'in_hand' in got['states']
