"""The predictor node over real DDS: help, bad parameters, a replayed bag, its intake."""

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
    fresh_diag_values,
    image_msg,
    probe,
    sensor_messages,
    spawn,
    subscribe_outputs,
    tiny_model,
    write_bag,
)

from eva_ros.bag.types import typestore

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
