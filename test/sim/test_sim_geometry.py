"""The camera geometry a simulated bag carries, as drivers and a URDF would publish it: the
event camera's CameraInfo, /tf_static with REP 103 / 105 frame names, frame ids that
match, and the predictor's reading of them giving back the scenario's camera."""

import dataclasses
import math

import numpy as np
import pytest
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader

from eva_ros.bag.types import typestore
from eva_ros.events import EVENT_DTYPE
from eva_ros.runtime.geometry import CameraGeometry, CameraInfoFields
from eva_ros.sim import bagio
from eva_ros.sim.recording import simulate
from eva_ros.sim.scenario import SimConfig, sample_scenario
from eva_ros.topics import CAMERA_INFO, EVENT_CAMERA_INFO, EVENTS, IMAGES, TF_STATIC
from eva_ros.track.camera import CameraModel
from eva_ros.track.frames import StaticTransform

TF_MESSAGE_RIHS01 = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'


@pytest.fixture(scope='module')
def recording():
    return simulate(sample_scenario(5, 'inside', SimConfig(max_duration=0.25)))


@pytest.fixture(scope='module')
def bag(recording, tmp_path_factory):
    return bagio.write_bag(recording, tmp_path_factory.mktemp('g') / 'throw')


def read(path):
    """(connections by topic, [(topic, receive ns, message)] in bag order)."""
    store = typestore()
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        msgs = [(c.topic, t, store.deserialize_cdr(raw, c.msgtype))
                for c, t, raw in reader.messages()]
    return conns, msgs


def ns(stamp):
    return stamp.sec * 10**9 + stamp.nanosec


def test_event_camera_info_comes_with_the_first_packet(bag, recording):
    conns, msgs = read(bag)
    conn = conns[EVENT_CAMERA_INFO.name]
    assert conn.msgtype == 'sensor_msgs/msg/CameraInfo'
    (qos,) = conn.ext.offered_qos_profiles
    assert qos.reliability == QosReliability.BEST_EFFORT  # as the RGB camera's
    infos = [(i, t, m) for i, (topic, t, m) in enumerate(msgs) if topic == EVENT_CAMERA_INFO.name]
    packets = [(i, t, m) for i, (topic, t, m) in enumerate(msgs) if topic == EVENTS.name]
    (i_info, t_info, info), (i_packet, t_packet, packet) = infos[0], packets[0]
    assert len(infos) == 1  # 0.25 s: once a second
    # stamped and received like the first packet, just before it
    assert info.header == packet.header and t_info == t_packet and i_info < i_packet
    assert info.header.frame_id == 'event_camera_optical_frame'
    # the scenario's GenX320-like camera: 320 x 320, 70 deg horizontal field of view,
    # f = 160 / tan(35 deg) = 228.50 px, principal point at the centre (159.5, 159.5)
    f = 160.0 / math.tan(math.radians(35.0))
    assert (info.width, info.height) == (320, 320)
    cam = recording.scenario.event_camera
    assert cam.fx == pytest.approx(f, rel=1e-12)
    np.testing.assert_allclose(info.k, [f, 0, 159.5, 0, f, 159.5, 0, 0, 1], rtol=1e-12)
    np.testing.assert_array_equal(info.p, [cam.fx, 0, cam.cx, 0, 0, cam.fy, cam.cy, 0, 0, 0,
                                           1, 0])
    assert info.distortion_model == 'plumb_bob' and not info.d.any()
    assert (info.binning_x, info.binning_y) == (0, 0)


def test_frame_ids_and_tf_static_per_rep_103_105(bag, recording):
    conns, msgs = read(bag)
    assert conns[TF_STATIC.name].digest == TF_MESSAGE_RIHS01
    (qos,) = conns[TF_STATIC.name].ext.offered_qos_profiles
    assert qos.reliability == QosReliability.RELIABLE
    assert qos.durability == QosDurability.TRANSIENT_LOCAL  # latched, as tf2's broadcaster
    (tf,) = [m for topic, _, m in msgs if topic == TF_STATIC.name]
    pairs = [(t.header.frame_id, t.child_frame_id) for t in tf.transforms]
    assert pairs == [('base_link', 'event_camera_link'),
                     ('event_camera_link', 'event_camera_optical_frame'),
                     ('base_link', 'camera_link'), ('camera_link', 'camera_optical_frame')]
    for t in tf.transforms[1::2]:  # the optical frames: z forward, x right, y down
        q, p = t.transform.rotation, t.transform.translation
        assert (q.x, q.y, q.z, q.w) == (-0.5, 0.5, -0.5, 0.5)
        assert (p.x, p.y, p.z) == (0.0, 0.0, 0.0)
    # the headers name the optical frames
    frames = {topic: {m.header.frame_id for t2, _, m in msgs if t2 == topic}
              for topic in (EVENTS.name, IMAGES.name, CAMERA_INFO.name, EVENT_CAMERA_INFO.name)}
    assert frames == {EVENTS.name: {'event_camera_optical_frame'},
                      IMAGES.name: {'camera_optical_frame'},
                      CAMERA_INFO.name: {'camera_optical_frame'},
                      EVENT_CAMERA_INFO.name: {'event_camera_optical_frame'}}
    # the body frame carries the scenario's mounting (jitter included)
    ev = recording.scenario.event_camera
    p = tf.transforms[0].transform.translation
    assert (p.x, p.y, p.z) == ev.position


def test_the_predictor_reads_back_the_scenarios_event_camera(bag, recording):
    """What the predictor's geometry makes of the bag's CameraInfo and /tf_static is the
    camera the simulator projected the events with (and the dataset labels with)."""
    _, msgs = read(bag)
    geo = CameraGeometry(CameraModel(), 'base_link')
    for topic, _, m in msgs:
        if topic == TF_STATIC.name:
            geo.offer_transforms([StaticTransform(
                t.header.frame_id, t.child_frame_id,
                (t.transform.translation.x, t.transform.translation.y,
                 t.transform.translation.z),
                (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
                 t.transform.rotation.w)) for t in m.transforms])
        elif topic == EVENT_CAMERA_INFO.name:
            assert geo.offer_camera_info(CameraInfoFields(
                m.header.frame_id, m.width, m.height, tuple(m.k), tuple(m.d),
                m.distortion_model))
    cam, ev = geo.camera, recording.scenario.event_camera
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (ev.fx, ev.fy, ev.cx, ev.cy)
    assert cam.position == pytest.approx(ev.position, abs=1e-15)
    np.testing.assert_allclose(cam.rotation(), ev.rotation, atol=1e-12)
    assert cam.rpy == pytest.approx(ev.rpy, abs=1e-12)
    status = geo.status()
    assert status.intrinsics.startswith('camera_info /event_camera/camera_info: 320x320')
    assert status.mounting.startswith('tf_static base_link -> event_camera_optical_frame: ')


def test_camera_info_once_a_second(recording, tmp_path):
    """Events every 100 ms for 2.5 s (one packet each): the CameraInfo comes with the
    first packet and then with the first packet at least 1 s after the last one."""
    sc = recording.scenario
    ev = np.zeros(26, EVENT_DTYPE)
    ev['t'] = sc.event_sensor.clock_start_us + np.arange(26) * 100_000
    ev['x'], ev['y'] = 10, 20
    sparse = dataclasses.replace(recording, events=ev)
    _, msgs = read(bagio.write_bag(sparse, tmp_path / 'sparse'))
    packets = [ns(m.header.stamp) for topic, _, m in msgs if topic == EVENTS.name]
    infos = [ns(m.header.stamp) for topic, _, m in msgs if topic == EVENT_CAMERA_INFO.name]
    assert len(packets) == 26 and len(infos) == 3
    assert infos[0] == packets[0] and set(infos) <= set(packets)
    for before, after in zip(infos, infos[1:]):
        assert 1e9 <= after - before < 1.1e9
        assert after == min(p for p in packets if p >= before + 1e9)
