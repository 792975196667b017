"""The predictor's camera input over real DDS: compressed frames (image_transport's
``compressed`` topic), bad and oversized frames dropped, counted and outlived."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from ros_helpers import (
    EVENTS,
    IMAGES,
    SENSOR_TOPICS,
    diag_messages,
    event_packet,
    evt3_packets,
    fresh_diag_values,
    header,
    image_msg,
    node_subscriptions,
    probe,
    spawn,
    subscribe_outputs,
    write_bag,
)

from eva_ros.bag.types import typestore

__all__ = ['probe', 'spawn']

T0 = 1_700_000_000 * 10**9
COMPRESSED = IMAGES + '/compressed'
PERIOD = 20_000_000  # 50 fps


def _png(img) -> bytes:
    import cv2

    return cv2.imencode('.png', img)[1].tobytes()


def compressed_msg(stamp_ns: int, fmt: str, data: bytes):
    cls = typestore().types['sensor_msgs/msg/CompressedImage']
    return cls(header=header(stamp_ns, 'rgb_camera'), format=fmt,
               data=np.frombuffer(data, np.uint8).copy())


def camera_bag(path: Path, seconds: float, frame) -> Path:
    """Events (2e5 ev/s) and a frame every 20 ms: ``frame(k, stamp)`` gives (topic,
    message) of frame k, or None."""
    msgs = [(EVENTS, s + 500_000, event_packet(s, q, p))
            for s, q, p, _ in evt3_packets(seconds, 2e5, T0)]
    topics = {EVENTS: SENSOR_TOPICS[EVENTS], IMAGES: SENSOR_TOPICS[IMAGES],
              COMPRESSED: ('sensor_msgs/msg/CompressedImage', 'best_effort')}
    for k in range(int(seconds * 50)):
        stamp = T0 + k * PERIOD + PERIOD // 2
        out = frame(k, stamp)
        if out is not None:
            msgs.append((out[0], stamp + 3_000_000, out[1]))
    msgs.sort(key=lambda m: m[1])
    return write_bag(path, topics, msgs)


def test_compressed_frames_and_bad_ones(tmp_path, spawn, probe):
    """--image-transport compressed: the node reads camera/image_raw/compressed (and not
    camera/image_raw), pairs windows with its JPEG / PNG frames, and drops the
    undecodable and the 4000x3000 ones (counted, logged); predictions go on."""
    import cv2

    rng = np.random.default_rng(4)
    scene = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    jpeg = cv2.imencode('.jpg', scene)[1].tobytes()
    huge = _png(np.zeros((3000, 4000), np.uint8))  # 16 kB for 12 M pixels

    def frame(k, stamp):
        if k % 10 == 3:  # bytes of neither format
            return COMPRESSED, compressed_msg(stamp, 'jpeg', rng.bytes(400))
        if k in (20, 35):
            return COMPRESSED, compressed_msg(stamp, 'mono8; png compressed mono8', huge)
        if k % 2:
            return COMPRESSED, compressed_msg(stamp, 'rgb8; png compressed bgr8', _png(scene))
        return COMPRESSED, compressed_msg(stamp, 'rgb8; jpeg compressed bgr8', jpeg)

    bag = camera_bag(tmp_path / 'bag', 1.0, frame)
    subscribe_outputs(probe)
    node = spawn('eva_ros.nodes.predictor', '--model', 'fusion-int8', '--image-transport',
                 'compressed', name='predictor')
    probe.wait_for_publisher('/predictor/collision_point', timeout=30)
    player = spawn('eva_ros.nodes.replayer', str(bag), '--wait-for', EVENTS, COMPRESSED,
                   name='replayer')
    assert player.wait(timeout=60) == 0, player.stderr()
    assert node_subscriptions(probe) == {
        EVENTS: ['event_camera_msgs/msg/EventPacket'],
        COMPRESSED: ['sensor_msgs/msg/CompressedImage']}
    points = probe.wait_for_count('/predictor/collision_point', 45, timeout=10)
    values = fresh_diag_values(probe)
    msgs = diag_messages(probe)
    print(len(points), 'predictions;', msgs)
    assert int(values['bad images']) == 5  # k % 10 == 3: each one, counted once
    assert int(values['oversized images']) == 2
    # a dropped frame leaves its window without one (the previous is 30 ms older than its
    # end, over max_image_age_ms); the first and last windows may have none
    assert int(values['missing images']) <= 5 + 2 + 2
    assert any('bad images' in m for m in msgs) and any('oversized images' in m for m in msgs)
    assert 'png image size 4000x3000 (12000000 pixels) is over the limit' in node.stderr()
    assert node.running() and node.stop() == 0 and 'Traceback' not in node.stderr()


def test_raw_4000x3000_frames_are_dropped_unconverted(tmp_path, spawn, probe):
    """Issue 14, defect 3: 4000x3000 mono8 frames from a second camera publisher, while a
    bag of 64x48 frames plays, are dropped from their header (counted, one log line
    naming the size); the node predicts throughout."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    bag = camera_bag(tmp_path / 'bag', 1.0, lambda k, stamp: (IMAGES, image_msg(stamp, 64, 48)))
    store = typestore()
    big = bytes(store.serialize_cdr(store.types['sensor_msgs/msg/Image'](
        header=header(T0, 'rgb_camera'), height=3000, width=4000, encoding='mono8',
        is_bigendian=0, step=4000, data=np.zeros(4000 * 3000, np.uint8)),
        'sensor_msgs/msg/Image'))  # 12 MB: fits the nodes' 16 MB shared-memory segments
    camera = probe.node.create_publisher(Image, IMAGES, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    subscribe_outputs(probe)
    node = spawn('eva_ros.nodes.predictor', '--model', 'fusion-int8', name='predictor')
    probe.wait_for_publisher('/predictor/collision_point', timeout=30)
    probe.wait(lambda: camera.get_subscription_count() > 0, 10, 'predictor subscribed')
    player = spawn('eva_ros.nodes.replayer', str(bag), name='replayer')
    sent, last = 0, 0.0
    while player.running():
        if sent < 3 and time.monotonic() - last > 0.25:
            camera.publish(big)
            sent, last = sent + 1, time.monotonic()
        time.sleep(0.01)
    assert player.wait(timeout=60) == 0 and sent == 3
    points = probe.wait_for_count('/predictor/collision_point', 45, timeout=10)
    values = fresh_diag_values(probe)
    print(len(points), 'predictions;', values)
    # best_effort: a 12 MB frame may be lost on the way; none is converted
    assert 1 <= int(values['oversized images']) <= 3 and int(values['bad images']) == 0
    assert int(values['missing images']) <= 2
    log = node.stderr()
    assert log.count('/camera/image_raw: dropped image stamped 1700000000000000000: image size '
                     '4000x3000 (12000000 pixels) is over the limit of 8388608 pixels') == 1
    assert node.running() and node.stop() == 0 and 'Traceback' not in log
