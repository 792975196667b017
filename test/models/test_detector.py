"""The ball detector: config, output coding (known values), network, ONNX and int8 graphs."""

import json
import math

import numpy as np
import onnx
import pytest
import torch

from eva_ros.errors import ConfigError
from eva_ros.models import int8
from eva_ros.models.build import build_model
from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
from eva_ros.models.config import (
    DETECT_OUTPUTS,
    DETECT_RAW,
    LOG_SIGMA_RANGE,
    OUTPUTS,
    DetectionCoding,
    ModelConfig,
    TargetNorm,
)
from eva_ros.models.export import CHECK_ATOL, check_export, export_bytes, read_metadata
from eva_ros.models.nets import Denormalised, count_parameters, example_inputs

TINY = {'channels': (4, 4, 4, 4, 4, 4), 'hidden': 8}


def test_config_outputs_name_and_dict():
    cfg = ModelConfig(modality='fusion', task='detect')
    assert cfg.outputs == DETECT_OUTPUTS and len(DETECT_RAW) == len(DETECT_OUTPUTS) == 7
    assert ModelConfig().outputs == OUTPUTS
    assert cfg.name == 'fusion-detect-50Hz' and ModelConfig().name == 'evs-50Hz'
    assert cfg.to_dict()['task'] == 'detect' and ModelConfig.from_dict(cfg.to_dict()) == cfg
    # a collision predictor's dict is the one of before detectors existed, and reads back
    assert 'task' not in ModelConfig().to_dict()
    assert ModelConfig.from_dict(ModelConfig().to_dict()).task == 'regress'
    assert cfg.detection == DetectionCoding(320, 320)


def test_config_errors():
    with pytest.raises(ConfigError, match="unknown task 'segment'"):
        ModelConfig(task='segment')
    with pytest.raises(ConfigError, match="compression is implemented for the collision "
                                          "predictors, got task 'detect'"):
        ModelConfig(task='detect', compression='lsq+:4')


def test_decoding_known_values():
    coding = DetectionCoding(320, 240)
    # raw zeros: p = 1/2, the centre of the sensor, r = 1 px, sigmas half the sensor
    np.testing.assert_allclose(coding.decode(np.zeros(7)),
                               [0.5, 159.5, 119.5, 1.0, 160.0, 120.0, 1.0], rtol=1e-12)
    raw = np.array([math.log(3.0), -1.0, 1.0, math.log(12.0), math.log(0.01), 0.0,
                    math.log(0.1)])
    np.testing.assert_allclose(coding.decode(raw),
                               [0.75, -0.5, 239.5, 12.0, 1.6, 120.0, 1.2], rtol=1e-12)
    # the log sigmas are clamped as in the loss
    big = coding.decode(np.array([0, 0, 0, 0, 50.0, -50.0, 0]))
    assert big[4] == pytest.approx(math.exp(LOG_SIGMA_RANGE[1]) * 160)
    assert big[5] == pytest.approx(math.exp(LOG_SIGMA_RANGE[0]) * 120)
    assert coding.decode(np.array([-800.0, 0, 0, 0, 0, 0, 0]))[0] == 0.0  # no overflow


def test_encoding_inverts_decoding_in_numpy_and_torch():
    coding = DetectionCoding(320, 320)
    uv = np.array([[-0.5, 319.5], [159.5, 10.25]])
    np.testing.assert_allclose(coding.encode(uv, np.array([4.0, 30.0])),
                               [[-1.0, 1.0, math.log(4.0)], [0.0, 2 * 10.75 / 320 - 1,
                                                              math.log(30.0)]], rtol=1e-12)
    assert np.isnan(coding.encode(np.array([[np.nan, np.nan]]), np.array([np.nan]))).all()
    rng = np.random.default_rng(0)
    raw = rng.normal(0, 1, (5, 7))
    dec = coding.decode(raw)
    np.testing.assert_allclose(coding.encode(dec[:, 1:3], dec[:, 3]), raw[:, 1:4], atol=1e-12)
    torch.testing.assert_close(coding.decode(torch.from_numpy(raw)), torch.from_numpy(dec))


@pytest.mark.parametrize('modality', ['evs', 'fusion'])
def test_network_is_the_paper_one_with_seven_outputs(modality):
    cfg = ModelConfig(modality=modality, task='detect')
    model = build_model(cfg).eval()
    paper = count_parameters(build_model(ModelConfig(modality=modality)))
    width = 16 if modality == 'evs' else 32  # the output layer's input
    assert count_parameters(model) == paper + 4 * (width + 1)  # 7 outputs instead of 3
    raw = model(*example_inputs(cfg, batch=2))
    assert raw.shape == (2, 7)
    decoded = Denormalised(model, TargetNorm())(*example_inputs(cfg, batch=2))
    torch.testing.assert_close(decoded, cfg.detection.decode(raw))
    assert torch.all((decoded[:, 0] > 0) & (decoded[:, 0] < 1)) and torch.all(decoded[:, 3:] > 0)


@pytest.fixture(scope='module', params=['evs', 'fusion'])
def detector(request, tmp_path_factory):
    torch.manual_seed(0)
    cfg = ModelConfig(modality=request.param, task='detect', **TINY)
    model = build_model(cfg)
    for m in model.modules():  # non-trivial batch-norm statistics, as after training
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
    path = tmp_path_factory.mktemp('det') / f'{request.param}.pt'
    return load_checkpoint(save_checkpoint(path, model, cfg, TargetNorm()))


def test_onnx_export_round_trip(detector):
    data = export_bytes(detector)
    assert check_export(detector, data) < CHECK_ATOL  # px and probability
    proto = onnx.load_from_string(data)
    meta = {p.key: p.value for p in proto.metadata_props}
    assert meta['eva_ros.outputs'].startswith('visible_p, u_px, v_px, r_px, sigma_u_px')
    cfg, _, digest = read_metadata(meta, 'x')
    assert cfg == detector.config and cfg.task == 'detect' and digest == detector.weights_sha256
    assert json.loads(meta['eva_ros.config'])['task'] == 'detect'
    shape = proto.graph.output[0].type.tensor_type.shape.dim
    assert shape[1].dim_value == 7


def test_int8_graph_of_a_detector(detector):
    import onnxruntime as ort

    cfg = detector.config
    frames = {'events': int8.synthetic_event_frames(16, seed=1)}
    if cfg.uses_rgb:
        frames['rgb'] = np.random.default_rng(2).uniform(-1, 1, (16, 3, 80, 80)).astype(
            np.float32)
    q = int8.quantize_int8(detector, frames)
    model = onnx.load_from_string(q)
    assert any(n.op_type == 'QuantizeLinear' for n in model.graph.node)
    feed = {n: v[:4] for n, v in frames.items()}
    got = ort.InferenceSession(q, providers=['CPUExecutionProvider']).run(
        ['prediction'], feed)[0]
    with torch.no_grad():
        want = Denormalised(detector.build(), detector.norm).eval()(
            *(torch.from_numpy(feed[n]) for n in cfg.input_names)).numpy()
    assert got.shape == (4, 7)
    np.testing.assert_allclose(got[:, 0], want[:, 0], atol=0.05)  # probability
    np.testing.assert_allclose(got[:, 1:3], want[:, 1:3], atol=2.0)  # px
