"""The predictor: parameters, the engine without ROS, then the node over real DDS."""

from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest
from ros_helpers import (
    PY,
    ROOT,
    SENSOR_TOPICS,
    event_packet,
    evt3_packets,
    image_msg,
    probe,
    sensor_messages,
    spawn,
    tiny_model,
    write_bag,
)

from eva_ros.bag.types import typestore
from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.runtime.engine import Engine, PredictorConfig, diagnostics, load_model, resolve_model

__all__ = ['probe', 'spawn']

T0 = 1_700_000_000 * 10**9
PACKET = 'event_camera_msgs/msg/EventPacket'


@pytest.fixture(scope='session')
def models(tmp_path_factory):
    folder = tmp_path_factory.mktemp('models')
    return {m: tiny_model(folder, m) for m in ('evs', 'fusion')}


def packet_bytes(stamp, seq, payload, encoding='evt3'):
    return bytes(typestore().serialize_cdr(event_packet(stamp, seq, payload, encoding), PACKET))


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


# -- the node ---------------------------------------------------------------------------
def test_help_is_fast_and_needs_no_ros_graph():
    start = time.monotonic()
    out = subprocess.run([PY, '-m', 'eva_ros.nodes.predictor', '--help'], capture_output=True,
                         text=True, timeout=30, cwd=ROOT)
    assert out.returncode == 0 and '--missing-image-policy' in out.stdout
    assert time.monotonic() - start < 5


def test_bad_parameter_is_a_one_line_error_exit_2():
    out = subprocess.run([PY, '-m', 'eva_ros.nodes.predictor', '--model', 'nope.pt'],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 2, out.stderr
    assert "predictor: error: model 'nope.pt' does not exist" in out.stderr
    assert 'Traceback' not in out.stderr
    out = subprocess.run([PY, '-m', 'eva_ros.nodes.predictor', '--ros-args', '-p',
                          'threads:=0'], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 2 and 'threads' in out.stderr and 'Traceback' not in out.stderr


def output_qos():
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def subscribe_outputs(probe, node='predictor'):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import TimeReference

    probe.subscribe(f'/{node}/collision_point', PointStamped, output_qos())
    probe.subscribe(f'/{node}/time_to_collision', TimeReference, output_qos())
    probe.subscribe('/diagnostics', DiagnosticArray, output_qos())


def fresh_diag_values(probe) -> dict:
    """The diagnostics of a status published after this call (they come at 1 Hz: the
    last one seen may predate the end of a replay)."""
    n = len(probe.messages('/diagnostics'))
    probe.wait(lambda: len(probe.messages('/diagnostics')) >= n + 2, 5, 'fresh diagnostics')
    return diag_values(probe)


def diag_values(probe) -> dict:
    msgs = probe.messages('/diagnostics')
    assert msgs, 'no diagnostics'
    status = msgs[-1][1].status[0]
    return {'level': status.level[0], 'message': status.message,
            **{kv.key: kv.value for kv in status.values}}


def test_node_predicts_50hz_over_a_replayed_bag(tmp_path, spawn, probe, models):
    """replayer -> predictor -> probe: one prediction per 20 ms window, stamps on the
    window grid, frame_id and units per msg_docs, TTC pairs by stamp, diagnostics."""
    bag = write_bag(tmp_path / 'bag', SENSOR_TOPICS, sensor_messages(2.0, 5e5, T0))
    subscribe_outputs(probe)
    node = spawn('eva_ros.nodes.predictor', '--model', str(models['evs']), name='predictor')
    probe.wait_for_publisher('/predictor/collision_point', timeout=30)
    player = spawn('eva_ros.nodes.replayer', str(bag), '--wait-for', '/event_camera/events',
                   name='replayer')
    assert player.wait(timeout=30) == 0
    points = probe.wait_for_count('/predictor/collision_point', 95, timeout=10)
    ttcs = probe.wait_for_count('/predictor/time_to_collision', len(points), timeout=5)
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in points])
    # the stamps are window ends: on the T0 + k * 20 ms grid, one per window (50 Hz of
    # sensor time); a window may be missing only if the node says it dropped it (a host
    # stall longer than pending_windows * 20 ms)
    k = (stamps - T0) / 20_000_000
    assert np.all(np.abs(k - np.round(k)) < 1e-4)
    k = np.round(k).astype(int)
    assert np.all(np.diff(k) >= 1)
    missing = int(np.sum(np.diff(k) - 1))
    rate = len(k) / ((k[-1] - k[0] + 1) * 0.02)
    print(f'{len(k)} predictions, {missing} windows missing, {rate:.2f} Hz of sensor time')
    values = fresh_diag_values(probe)
    assert missing <= int(values['dropped windows'])
    assert rate >= (49.0 if missing == 0 else 45.0)
    # the bag holds 2 s of events: 100 windows, + stream_timeout (50 ms) of quiet ones
    assert 95 <= k[-1] - k[0] + 1 <= 100 + 3
    assert all(m.header.frame_id == 'base_link' and m.point.x == 0.0 for _, m in points)
    assert all(abs(m.point.y) < 10 and abs(m.point.z) < 10 for _, m in points)  # metres
    by_stamp = {(m.header.stamp.sec, m.header.stamp.nanosec): m for _, m in ttcs}
    for _, p in points:
        t = by_stamp[(p.header.stamp.sec, p.header.stamp.nanosec)]
        assert t.source == 'evs-50Hz'
        assert t.time_ref.sec * 10**9 + t.time_ref.nanosec >= 0
    assert values['model'] == 'evs-50Hz' and float(values['latency p50 ms']) > 0
    assert node.stop() == 0 and 'Traceback' not in node.stderr()  # Ctrl-C: clean exit


def test_intake_thread_serves_its_subscriptions_and_the_executor_does_not(probe):
    """eva_ros.nodes.intake: the executor leaves the intake group's subscriptions alone
    (not even in its wait set); the intake thread drains them in order and stops."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from eva_ros.nodes.intake import IntakeGroup, SensorIntake

    node = probe.node
    got, logs = [], []
    group = IntakeGroup()
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    sub = node.create_subscription(String, '/eva_intake_test', got.append, qos, raw=True,
                                   callback_group=group)
    assert not probe.executor.can_execute(sub)
    intake = SensorIntake(node, group, [sub], logs.append)
    intake.start()
    pub = node.create_publisher(String, '/eva_intake_test', qos)
    deadline = time.monotonic() + 10
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    for i in range(20):
        pub.publish(String(data=f'm{i}'))
    while len(got) < 20 and time.monotonic() < deadline:
        time.sleep(0.02)
    intake.stop()
    assert not intake._thread.is_alive() and not logs
    assert all(isinstance(b, bytes) for b in got)
    assert [b[8:-1].decode() for b in got] == [f'm{i}' for i in range(20)]  # CDR strings
