"""The predictor node over real DDS: help, bad parameters, a replayed bag, its intake."""

from __future__ import annotations

import math
import subprocess
import time

import numpy as np
import pytest
from detector_helpers import raw_outputs, tiny_detector
from ros_helpers import (
    PY,
    ROOT,
    SENSOR_TOPICS,
    fresh_diag_values,
    output_qos,
    probe,
    sensor_messages,
    spawn,
    stamp_ns,
    subscribe_outputs,
    write_bag,
)

from eva_ros.bag.types import typestore

__all__ = ['probe', 'spawn']

T0 = 1_700_000_000 * 10**9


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
    ttc_s = []
    for _, p in points:
        t = by_stamp[(p.header.stamp.sec, p.header.stamp.nanosec)]
        assert t.source == 'evs-50Hz'
        # time_ref = stamp + TTC: a TTC of seconds, not an absolute time (nor the stamp)
        ttc_s.append((t.time_ref.sec * 10**9 + t.time_ref.nanosec - stamp_ns(p)) * 1e-9)
    assert all(math.isfinite(v) and abs(v) < 10 for v in ttc_s)
    assert len(set(ttc_s)) > 1  # one per window, from its input (the blob moves)
    assert values['model'] == 'evs-50Hz' and float(values['latency p50 ms']) > 0
    assert values['pre-warms'] == '0' and values['pre-warm mean ms'] == '-'  # off by default
    assert 'tracks' not in values
    # one status per concern, named as diagnostic_updater names its tasks; hardware_id the
    # event camera (the packets' frame_id, size and encoding), not the model
    last = probe.messages('/diagnostics')[-1][1].status
    assert [s.name for s in last] == [
        'predictor: event input', 'predictor: model', 'predictor: output rate']
    assert {s.hardware_id for s in last} == {'event_camera (320x320 evt3)'}
    # a collision predictor has no tracker: no collision_estimate topic at all
    assert '/predictor/collision_estimate' not in dict(probe.node.get_topic_names_and_types())
    assert node.stop() == 0 and 'Traceback' not in node.stderr()  # Ctrl-C: clean exit


# -- a tracker model: a ball detector and the tracker ------------------------------------
@pytest.mark.parametrize('frame_id', ['', 'b', 'base_link', 'drone1/base_link', 'abcdefgh'])
@pytest.mark.parametrize('state, case', [('no_ball', ''), ('tracking', 'crossing'),
                                         ('tracking', 'closest'), ('coasting', 'crossing'),
                                         ('in_hand', '')])
def test_collision_estimate_bytes_are_what_rosbags_and_rclpy_write(frame_id, state, case):
    """EstimateWriter against the two serialisers, over every padding after frame_id."""
    from eva_ros_msgs.msg import CollisionEstimate
    from rclpy.serialization import deserialize_message, serialize_message

    from eva_ros.bag.types import COLLISION_ESTIMATE
    from eva_ros.nodes.predictor import EstimateWriter
    from eva_ros.runtime.engine import Estimate

    nan = math.nan
    values = ((nan, nan, (nan,) * 4, nan, nan, 0, 0) if state == 'no_ball' else
              (nan, nan, (nan,) * 4, nan, nan, 3, 0) if state == 'in_hand' else
              (-0.25, 1.5, (0.04, 0.01, 0.01, 0.09), 0.18, 0.03, 7, 2))
    y, z, cov, ttc, ttc_std, updates, since = values
    x = {'': nan, 'crossing': 0.0, 'closest': 0.75}[case]
    est = Estimate(12_340_000_000, state, y, z, cov, ttc, ttc_std, updates, since, 5, 100_000,
                   0.9, case, x)
    ours = EstimateWriter(frame_id).estimate(est)
    store = typestore()
    types = store.types
    cls = types[COLLISION_ESTIMATE]
    code = {'no_ball': cls.NO_BALL, 'tracking': cls.TRACKING, 'coasting': cls.COASTING,
            'in_hand': cls.IN_HAND}[state]
    kind = {'': cls.NO_POINT, 'crossing': cls.CROSSING, 'closest': cls.CLOSEST_APPROACH}[case]
    msg = cls(header=types['std_msgs/msg/Header'](
                  stamp=types['builtin_interfaces/msg/Time'](sec=12, nanosec=340_000_000),
                  frame_id=frame_id),
              state=code, kind=kind, point=types['geometry_msgs/msg/Point'](x=x, y=y, z=z),
              point_covariance=np.array(cov), time_to_collision=ttc,
              time_to_collision_std=ttc_std, updates=updates, windows_since_update=since)
    assert ours == bytes(store.serialize_cdr(msg, COLLISION_ESTIMATE))
    theirs = deserialize_message(ours, CollisionEstimate)
    assert theirs.state == code and theirs.kind == kind and theirs.header.frame_id == frame_id
    assert (theirs.header.stamp.sec, theirs.header.stamp.nanosec) == (12, 340_000_000)
    got = [theirs.point.x, theirs.point.y, theirs.point.z, *theirs.point_covariance,
           theirs.time_to_collision, theirs.time_to_collision_std]
    np.testing.assert_array_equal(got, [x, y, z, *cov, ttc, ttc_std])  # NaN == NaN here
    assert (theirs.updates, theirs.windows_since_update) == (updates, since)
    # rclpy writes the same bytes but for its padding (not zeroed, unlike rosbags and us)
    assert len(serialize_message(theirs)) == len(ours)


def test_tracker_model_publishes_collision_estimates(tmp_path, spawn, probe):
    """replayer -> predictor --model <detector> -> probe: a CollisionEstimate per window on
    ~/collision_estimate, stamped as the collision_point of the same window; the
    tracker's counters in /diagnostics."""
    from eva_ros_msgs.msg import CollisionEstimate

    # a detector that sees the ball at the same place in every window (output layer
    # set so): the tracker has a track from the first window on
    detector = tiny_detector(tmp_path, raw=raw_outputs(0.9, 180.0, 140.0, 12.0, 0.5, 0.5, 0.2))
    bag = write_bag(tmp_path / 'bag', SENSOR_TOPICS, sensor_messages(1.0, 2e5, T0))
    subscribe_outputs(probe)
    probe.subscribe('/predictor/collision_estimate', CollisionEstimate, output_qos())
    node = spawn('eva_ros.nodes.predictor', '--model', str(detector.with_suffix('.onnx')),
                 '--prewarm-ms', '1', name='predictor')
    probe.wait_for_publisher('/predictor/collision_estimate', timeout=30)
    probe.wait_for_publisher('/predictor/collision_point', timeout=10)
    types = dict(probe.node.get_topic_names_and_types())
    assert types['/predictor/collision_estimate'] == ['eva_ros_msgs/msg/CollisionEstimate']
    player = spawn('eva_ros.nodes.replayer', str(bag), '--wait-for', '/event_camera/events',
                   name='replayer')
    assert player.wait(timeout=30) == 0
    estimates = probe.wait_for_count('/predictor/collision_estimate', 45, timeout=10)
    values = fresh_diag_values(probe)
    estimates = probe.messages('/predictor/collision_estimate')
    points = probe.messages('/predictor/collision_point')
    ttcs = probe.messages('/predictor/time_to_collision')

    by_stamp = {stamp_ns(m): m for _, m in estimates}
    assert len(by_stamp) == len(estimates)  # one per window
    k = (np.array(sorted(by_stamp)) - T0) / 20_000_000
    assert np.all(np.abs(k - np.round(k)) < 1e-4)  # window ends
    assert all(m.header.frame_id == 'base_link' for _, m in estimates)
    assert points and len(points) == len(ttcs)
    for _, p in points:  # every collision point has the estimate of its window
        e = by_stamp[stamp_ns(p)]
        assert e.state in (CollisionEstimate.TRACKING, CollisionEstimate.COASTING)
        assert (p.point.x, p.point.y, p.point.z) == (0.0, e.point.y, e.point.z)
        assert e.updates >= 1 and math.isfinite(e.time_to_collision_std)
    for _, e in estimates:  # what the point is: on the plane, or the closest approach's
        if e.state in (CollisionEstimate.TRACKING, CollisionEstimate.COASTING):
            assert e.kind in (CollisionEstimate.CROSSING, CollisionEstimate.CLOSEST_APPROACH)
            assert (e.point.x == 0.0) == (e.kind == CollisionEstimate.CROSSING)
            assert math.isfinite(e.point.x)
        else:
            assert e.kind == CollisionEstimate.NO_POINT and math.isnan(e.point.x)
    for _, t in ttcs:
        assert t.source == 'evs-detect-50Hz+tracker'
        e = by_stamp[stamp_ns(t)]
        ttc_ns = t.time_ref.sec * 10**9 + t.time_ref.nanosec - stamp_ns(t)
        assert abs(ttc_ns - e.time_to_collision * 1e9) <= 1
    assert values['model'] == 'evs-detect-50Hz+tracker'
    assert int(values['tracks']) >= 1 and int(values['track updates']) >= 1
    assert 'rejected detections' in values and 'coasting windows' in values
    assert int(values['predictions']) == len(points)
    # the detector pre-warmed (before 38-90 % of the windows closed, by how busy the
    # machine is: a step that takes several packets at once may find its window closed
    # already; bench_latency prints the figures)
    assert int(values['pre-warms']) >= 1
    assert float(values['pre-warm mean ms']) > 0
    assert node.stop() == 0 and 'Traceback' not in node.stderr()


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
    try:
        probe.wait(lambda: pub.get_subscription_count() > 0, 10, 'the intake subscription')
        for i in range(20):
            pub.publish(String(data=f'm{i}'))
        probe.wait(lambda: len(got) >= 20, 10, 'the intake thread to take 20 messages')
    finally:
        intake.stop()
    assert not intake._thread.is_alive() and not logs
    assert all(isinstance(b, bytes) for b in got)
    assert [b[8:-1].decode() for b in got] == [f'm{i}' for i in range(20)]  # CDR strings



def test_a_probe_whose_executor_thread_dies_fails_the_test_that_waits_on_it():
    """The helper all node tests observe through: an exception in its executor thread
    (here a callback that raises) is raised in the test, not swallowed while the test
    waits for messages that will never come."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from ros_helpers import Probe
    from std_msgs.msg import String

    p = Probe('probe_that_breaks')
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        p.subscribe('/eva_probe_test', String, qos)

        def broken(_msg):
            raise RuntimeError('a callback failed')

        p.node.create_subscription(String, '/eva_probe_test', broken, qos)
        pub = p.node.create_publisher(String, '/eva_probe_test', qos)
        p.wait(lambda: pub.get_subscription_count() == 2, 10, 'both subscriptions')
        pub.publish(String(data='x'))
        with pytest.raises(AssertionError, match='the probe stopped receiving: RuntimeError: '
                                                 'a callback failed'):
            p.wait_for_count('/eva_probe_test', 1000, timeout=10)
    finally:
        with pytest.raises(AssertionError, match='the probe stopped receiving'):
            p.close()


# -- the debug image ------------------------------------------------------------------
def test_debug_image_only_when_asked(spawn, probe):
    """publish_debug_image: the bundled bag gives pictures of the event and RGB frames
    side by side (a fusion model: 2 x 320 x 320, rgb8), stamped as windows, at most one
    per window, frame_id the event camera's; off (the default), no publisher at all."""
    from sensor_msgs.msg import Image

    from eva_ros.runtime.engine import resolve_model

    topic = '/predictor/debug_image'
    probe.subscribe(topic, Image, output_qos())
    subscribe_outputs(probe)
    # (the bundled bags' frames are JPEG, on the compressed transport)
    node = spawn('eva_ros.nodes.predictor', '--model', str(resolve_model('fusion')),
                 '--publish-debug-image', '--image-transport', 'compressed', name='predictor')
    probe.wait_for_publisher(topic, timeout=30)
    player = spawn('eva_ros.nodes.replayer', str(ROOT / 'bags' / 'throw_000'), '--wait-for',
                   '/event_camera/events', name='replayer')
    assert player.wait(timeout=30) == 0
    images = [m for _, m in probe.wait_for_count(topic, 1, timeout=10)]
    points = {(m.header.stamp.sec, m.header.stamp.nanosec)
              for _, m in probe.wait_for_count('/predictor/collision_point', 5, timeout=10)}
    for m in images:
        assert (m.width, m.height, m.encoding, m.step) == (640, 320, 'rgb8', 640 * 3)
        assert len(m.data) == 640 * 320 * 3 and m.header.frame_id == 'event_camera_optical_frame'
        assert (m.header.stamp.sec, m.header.stamp.nanosec) in points  # a window's stamp
    stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in images]
    assert len(set(stamps)) == len(stamps)
    # the right half is the camera's frame, not a blank for a missing one
    rgb = np.asarray(images[-1].data, np.uint8).reshape(320, 640, 3)[:, 320:]
    assert rgb.std() > 10, rgb.std()
    node.stop()

    spawn('eva_ros.nodes.predictor', '--model', str(resolve_model('fusion')), name='predictor')
    n = len(probe.messages('/diagnostics'))
    probe.wait_for_count('/diagnostics', n + 1, timeout=30)  # the new node is up
    assert probe.node.get_publishers_info_by_topic(topic) == []
