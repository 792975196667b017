"""Bad input into a running predictor, live (#14): this process plays the sensors in real
time over DDS (EVT3 packets at 1 kHz, frames at 50 Hz) and, while they play, sends what a
careless or unlucky set-up sends. Predictions stay at 50 Hz, the predictor's memory stays
bounded, and every case shows in /diagnostics under its own name.

The bad input, each at its own moment of the 4 s:

- 20 messages on the event topic whose bytes are not an EventPacket (unreadable);
- 5 old packets sent again (late duplicates: seq and stamp of 50 ms before);
- 10 frames in a row stamped an hour ahead, then 5 an hour behind (a camera clock far off);
- oversized frames, 2900 x 2900 mono8, just over the 2^23 px limit: three with their
  8.4 MB of pixels (best effort: DDS itself may drop them on a busy machine, and the
  image queue those behind them), three header only, 80 ms apart;
- a burst: 0.3 s of packets at 30 M events/s, 150 times the stream's rate.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from ros_helpers import (
    EVENTS,
    IMAGES,
    diag_values,
    event_packet,
    image_msg,
    probe,
    spawn,
    subscribe_outputs,
    tiny_model,
)

from eva_ros.bag.types import typestore

__all__ = ['probe', 'spawn']

T0 = 1_800_000_000 * 10**9  # stamps far from this machine's clock: windows close by them
SECONDS = 4.0


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def rss_mb(pid: int) -> float:
    with open(f'/proc/{pid}/status') as f:
        return next(int(line.split()[1]) for line in f if line.startswith('VmRSS:')) / 1024


def cdr(msg, msgtype: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msgtype))


def stream():
    """(stamp, seq, payload) of the 4 s of EVT3 packets (1 ms each), 200 k events/s with
    the burst, packets 2500-2799, at 30 M events/s: one encoder, so sensor time runs on."""
    from eva_ros.events import EVENT_DTYPE
    from eva_ros.stream.evt3 import Evt3Encoder

    rng = np.random.default_rng(0)
    enc = Evt3Encoder()
    for seq in range(int(SECONDS * 1000)):
        n = int(rng.poisson(30_000 if 2500 <= seq < 2800 else 200))
        ev = np.empty(n, dtype=EVENT_DTYPE)
        ev['t'] = np.sort(rng.integers(seq * 1000, seq * 1000 + 1000, n))
        ev['x'] = rng.integers(0, 320, n)
        ev['y'] = rng.integers(0, 320, n)
        ev['p'] = rng.integers(0, 2, n)
        yield T0 + (int(ev['t'][0]) if n else seq * 1000) * 1000, seq, enc.encode(ev)


def plan():
    """[per packet index: [(kind, serialized bytes)]] of everything this process sends,
    in order: the stream's packet and frames and the bad input; built before playing."""
    packet_type, image_type = 'event_camera_msgs/msg/EventPacket', 'sensor_msgs/msg/Image'
    packets = list(stream())
    out = []
    for i, (stamp, seq, payload) in enumerate(packets):
        msgs = [('packet', cdr(event_packet(stamp, seq, payload), packet_type))]
        if i % 20 == 10:  # a frame stamped mid-window, sent as the window goes on; the 10
            # frames from 1.5 s an hour ahead, the next 5 an hour behind (a clock far off)
            off = (3600 * 10**9 if 1500 <= i < 1700 else
                   -3600 * 10**9 if 1700 <= i < 1800 else 0)
            msgs.append(('image', cdr(image_msg(T0 + i * 1_000_000 + off, 64, 48, i % 255),
                                      image_type)))
        if 500 <= i < 520:
            msgs.append(('packet', b'\x00\x01\x00\x00 not an EventPacket'))
        if i == 1200:  # packets 1150-1154 again (within reorder_window: late, not a restart)
            msgs += [('packet', cdr(event_packet(*packets[k]), packet_type))
                     for k in range(1150, 1155)]
        if i in (2000, 2080, 2160, 2240, 2320, 2400):  # 80 ms apart: the worker catches up
            big = image_msg(T0 + i * 1_000_000, 16, 12)
            big.width, big.height, big.encoding, big.step = 2900, 2900, 'mono8', 2900
            big.data = np.zeros(2900 * 2900 if i < 2240 else 16, np.uint8)
            msgs.append(('image', cdr(big, image_type)))
        out.append(msgs)
    return out


@pytest.fixture(scope='module')
def model(tmp_path_factory):
    return tiny_model(tmp_path_factory.mktemp('models'), 'fusion')


def test_bad_input_live_keeps_50_hz_bounded_memory_and_says_each_case(spawn, probe, model):
    from event_camera_msgs.msg import EventPacket
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    sends = plan()
    subscribe_outputs(probe)
    sensor = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    pubs = {'packet': probe.node.create_publisher(EventPacket, EVENTS, sensor),
            'image': probe.node.create_publisher(Image, IMAGES, QoSProfile(
                depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))}
    node = spawn('eva_ros.nodes.predictor', '--model', str(model), '--backend', 'onnxruntime',
                 name='predictor')
    probe.wait_for_publisher('/predictor/collision_point', timeout=30)
    probe.wait(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 10,
               'predictor subscribed')
    time.sleep(1.0)  # both sides matched (as the replayer waits): no packet lost to discovery
    rss, late = {}, 0
    start = time.monotonic_ns() + 50_000_000
    for i in range(len(sends)):
        due = start + i * 1_000_000
        while (left := due - time.monotonic_ns()) > 0:
            time.sleep(left / 1e9)
        late = max(late, time.monotonic_ns() - due)
        for kind, raw in sends[i]:
            pubs[kind].publish(raw)
        if i == 400:  # warmed up, before any bad input
            rss['before'] = rss_mb(node.proc.pid)
    rss['after'] = rss_mb(node.proc.pid)
    points = probe.wait_for_count('/predictor/collision_point', 180, timeout=10)
    assert node.running(), node.stderr()
    # 50 Hz all along: (almost) every 20 ms window of the 4 s has its prediction
    k = np.unique(np.round((np.array([stamp_ns(m) for _, m in points]) - T0) / 20e6))
    print(f'{len(k)} windows predicted of {int(k[-1] - k[0] + 1)}; RSS {rss}; this '
          f'process at most {late / 1e6:.1f} ms behind its schedule')
    assert len(k) >= 0.9 * SECONDS / 0.02
    assert rss['after'] - rss['before'] < 150, rss  # the 8.4 MB frame is never converted
    # at least two of the six (on a slow machine DDS and the image queue drop some)
    probe.wait(lambda: int(diag_values(probe).get('oversized images', 0)) >= 2, 10,
               'the oversized frames counted')
    values = diag_values(probe)
    assert int(values['unreadable messages']) == 20
    assert int(values['bad packets']) >= 5  # the late duplicates (unreadable ones too)
    assert int(values['images off the event clock']) == 15
    assert 2 <= int(values['oversized images']) <= 6
    assert int(values['dropped windows']) <= 0.1 * SECONDS / 0.02
    # each case named where it happened: the event input WARNs, the model never fails
    messages = ' '.join(m.status[i].message for _, m in probe.messages('/diagnostics')
                        for i in range(len(m.status)))
    for words in ('unreadable messages (+', 'bad packets (+', 'images off the event clock (+',
                  'oversized images (+'):
        assert words in messages, (words, messages)
    assert not any(s.level[0] == 2 and s.name.endswith(': model')
                   for _, m in probe.messages('/diagnostics') for s in m.status)
    assert node.stop() == 0 and 'Traceback' not in node.stderr()
