"""The predictor's engine without ROS: configuration, windows in, predictions out."""

from __future__ import annotations

import numpy as np
import pytest
from ros_helpers import event_packet as _event_packet
from ros_helpers import evt3_packets, image_msg, sensor_messages

from eva_ros.bag.types import typestore
from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.runtime.diagnostics import diagnostics
from eva_ros.runtime.engine import Engine, PredictorConfig, load_model, resolve_model

T0 = 1_700_000_000 * 10**9
PACKET = 'event_camera_msgs/msg/EventPacket'


def packet_bytes(stamp, seq, payload, encoding='evt3'):
    return bytes(typestore().serialize_cdr(_event_packet(stamp, seq, payload, encoding), PACKET))


def image_bytes(stamp, value=0):
    return bytes(typestore().serialize_cdr(image_msg(stamp, 64, 48, value),
                                           'sensor_msgs/msg/Image'))


# -- parameters -------------------------------------------------------------------------
def test_config_validation_names_the_value():
    with pytest.raises(ConfigError, match="unknown backend 'tensorrt'"):
        PredictorConfig(backend='tensorrt').validate()
    with pytest.raises(ConfigError, match="unknown missing_image_policy 'guess'"):
        PredictorConfig(missing_image_policy='guess').validate()
    with pytest.raises(ConfigError, match="drone_frame '/base_link' is not a frame id"):
        PredictorConfig(drone_frame='/base_link').validate()
    with pytest.raises(ConfigError, match='windows_stacked must be 0'):
        PredictorConfig(windows_stacked=3).validate()
    with pytest.raises(ConfigError, match=r'pending_windows must be in \[1, 1000\], got 0'):
        PredictorConfig(pending_windows=0).validate()
    with pytest.raises(ModelLoadError, match="model 'nope.pt' does not exist"):
        resolve_model('nope.pt')


def test_window_parameters_must_match_the_model(models):
    cfg = PredictorConfig(model=str(models['evs']), window_ms=10.0).validate()
    with pytest.raises(ModelLoadError, match='window_us=20000, expected 10000'):
        load_model(cfg)


# -- the engine, no ROS -----------------------------------------------------------------
def run_engine(model_path, messages, **kw):
    """Feed (kind, raw) into an Engine one message per step; return predictions."""
    # a long max_window_wait_ms: windows close by data only (not by the clock), so the
    # result does not depend on how fast this machine is
    kw.setdefault('max_window_wait_ms', 1000.0)
    cfg = PredictorConfig(model=str(model_path), backend='onnxruntime', **kw).validate()
    model = load_model(cfg)
    out, logs = [], []
    engine = Engine(cfg, model, out.append, lambda: 0, log=logs.append)
    for kind, raw in messages:
        (engine.offer_packet if kind == 'packet' else engine.offer_image)(raw)
        engine.step()
    return engine, out, logs


def test_one_prediction_per_window_stamped_at_window_end(models):
    msgs = [('packet', packet_bytes(s, q, p)) for s, q, p, _ in evt3_packets(0.5, 2e5, T0)]
    engine, preds, _ = run_engine(models['evs'], msgs)
    stamps = np.array([p.stamp_ns for p in preds])
    assert len(preds) >= 23  # 0.5 s = 25 windows; the last one stays open
    assert np.all(np.diff(stamps) == 20_000_000)  # 50 Hz in sensor time
    # header.stamp = T0 + sensor time of the first event: window end = T0 + t_end
    assert all(abs(p.stamp_ns - (T0 + p.t_end_us * 1000)) < 1000 for p in preds)
    assert engine.counters.dropped_windows == 0 and engine.counters.predictions == len(preds)


def test_engine_survives_garbage_and_unknown_encodings(models):
    good = list(evt3_packets(0.3, 2e5, T0))
    msgs = []
    for s, q, p, _ in good:
        msgs.append(('packet', packet_bytes(s, q, p)))
        if q == 50:
            msgs.append(('packet', b'\x00\x01\x00\x00garbage'))
            msgs.append(('packet', b'\xff' * 3))
            msgs.append(('packet', packet_bytes(s, 10_000, b'\x00' * 8, encoding='evt4')))
    engine, preds, logs = run_engine(models['evs'], msgs)
    assert len(preds) >= 12
    assert engine.counters.garbage == 2
    assert engine.input.stats.unknown_encoding == 1
    assert any("unknown encoding 'evt4'" in line for line in logs)
    level, message, values = diagnostics(None, engine.snapshot())
    assert dict(values)['unreadable messages'] == '2'
    assert dict(values)['unknown encoding packets'] == '1'


def test_pending_windows_beyond_the_bound_are_dropped_oldest_first(models):
    cfg = PredictorConfig(model=str(models['evs']), backend='onnxruntime', pending_windows=2,
                          max_window_wait_ms=1000.0).validate()
    out = []
    engine = Engine(cfg, load_model(cfg), out.append, lambda: 0)
    for s, q, p, _ in evt3_packets(0.2, 2e5, T0):  # 10 windows queued, one step
        engine.offer_packet(packet_bytes(s, q, p))
    engine.step()
    assert [p.window_index for p in out] == [7, 8]  # newest two of 0..8
    assert engine.counters.dropped_windows == 7


def test_fusion_model_pairs_images_and_reports_missing_ones(models):
    msgs = []
    for topic, _, msg in sensor_messages(0.4, 2e5, T0):
        kind = 'packet' if topic.endswith('events') else 'image'
        raw = typestore().serialize_cdr(msg, PACKET if kind == 'packet'
                                        else 'sensor_msgs/msg/Image')
        msgs.append((kind, bytes(raw)))
    engine, preds, _ = run_engine(models['fusion'], msgs)
    assert len(preds) >= 17 and all(p.image_stamp_ns is not None for p in preds[1:])
    no_images = [m for m in msgs if m[0] == 'packet']
    engine, preds, _ = run_engine(models['fusion'], no_images, image_wait_ms=0.0)
    snap = engine.snapshot()
    level, message, _ = diagnostics(None, snap)
    assert snap.missing_images == len(preds) > 0
    assert level == 1 and 'no images on /camera/image_raw' in message


# -- pre-warm ------------------------------------------------------------------------------
def test_prewarm_runs_the_model_once_per_window_before_it_closes_and_changes_nothing(models):
    msgs = [('packet', packet_bytes(s, q, p)) for s, q, p, _ in evt3_packets(0.3, 2e5, T0)]
    off, preds_off, _ = run_engine(models['evs'], msgs, prewarm_ms=0.0)
    assert off.counters.prewarms == 0

    assert PredictorConfig().prewarm_ms == 0.0  # off by default: it costs an inference
    cfg = PredictorConfig(model=str(models['evs']), backend='onnxruntime',
                          max_window_wait_ms=1000.0, prewarm_ms=1.0).validate()
    model = load_model(cfg)
    out, left = [], []
    warm = model.warm

    def recorded_warm():  # where in its window each pre-warm ran (us before its end)
        left.append((engine.input.builder.open_index, engine.input.builder.us_to_close()))
        warm()

    model.warm = recorded_warm
    engine = Engine(cfg, model, out.append, lambda: 0)
    for _, raw in msgs:
        engine.offer_packet(raw)
        engine.step()
    # the same outputs: a pre-warm's result is never used
    assert [(p.stamp_ns, p.y, p.z, p.ttc) for p in out] == \
        [(p.stamp_ns, p.y, p.z, p.ttc) for p in preds_off]
    indices = [i for i, _ in left]
    assert len(indices) == len(set(indices))  # at most once per window
    assert len(left) >= len(out)  # every window that closed was warmed first
    assert engine.counters.prewarms == len(left) and engine.counters.prewarm_ns > 0
    # in the window's last part (1 ms plus the longest recent pre-warm, at most 10 ms),
    # never after its end
    assert all(0 <= us <= 11_000 for _, us in left), left
    assert min(us for _, us in left) < 5_000


def test_a_failing_prewarm_is_said_once_and_predictions_go_on(models):
    msgs = [('packet', packet_bytes(s, q, p)) for s, q, p, _ in evt3_packets(0.2, 2e5, T0)]
    cfg = PredictorConfig(model=str(models['evs']), backend='onnxruntime',
                          max_window_wait_ms=1000.0, prewarm_ms=1.0).validate()
    model = load_model(cfg)

    def broken():
        raise RuntimeError('no memory')

    model.warm = broken
    out, logs = [], []
    engine = Engine(cfg, model, out.append, lambda: 0, log=logs.append)
    for _, raw in msgs:
        engine.offer_packet(raw)
        engine.step()
    assert len(out) >= 8 and engine.counters.inference_errors == 0
    said = [line for line in logs if 'pre-warm' in line]
    assert said == ['pre-warming the model failed: RuntimeError: no memory']
