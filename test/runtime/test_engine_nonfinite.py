"""A model that gives NaN: every window counted as an inference error, nothing published,
and the log line rate limited (it was logged for every window: 251 lines in 5 s)."""

from __future__ import annotations

from bad_model_files import nan_onnx
from ros_helpers import event_packet, evt3_packets

from eva_ros.bag.types import typestore
from eva_ros.runtime.diagnostics import diagnostics
from eva_ros.runtime.engine import Engine, PredictorConfig, load_model

T0 = 1_700_000_000 * 10**9
PACKET = 'event_camera_msgs/msg/EventPacket'


def test_non_finite_predictions_are_counted_and_logged_first_then_every_100th(tmp_path):
    cfg = PredictorConfig(model=str(nan_onnx(tmp_path)), backend='onnxruntime',
                          max_window_wait_ms=1000.0).validate()
    preds, logs = [], []
    engine = Engine(cfg, load_model(cfg), preds.append, lambda: 0, log=logs.append)
    before = engine.snapshot()
    store = typestore()
    for stamp, seq, payload, _ in evt3_packets(4.2, 2e4, T0):  # 210 windows
        engine.offer_packet(bytes(store.serialize_cdr(event_packet(stamp, seq, payload),
                                                      PACKET)))
        engine.step()
    errors = engine.counters.inference_errors
    assert preds == [] and errors >= 205
    lines = [line for line in logs if 'non-finite' in line]
    assert len(lines) == 1 + errors // 100  # the first, the 100th, the 200th
    assert lines[0].startswith('model gave a non-finite prediction (nan, nan, nan) (1 so far)')
    assert '(100 so far)' in lines[1]
    level, message, _ = diagnostics(before, engine.snapshot())
    assert level == 2 and message.startswith(f'inference failing (+{errors})')
