"""Simulated recordings as ROS 2 bags: topics, QoS, stamps, EVT3 round trip, determinism."""

import dataclasses
import json

import numpy as np
import pytest
import yaml
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader

from eva_ros.bag.types import EVENT_PACKET, EVENT_PACKET_RIHS01, typestore
from eva_ros.errors import BagError, ConfigError
from eva_ros.sim import bagio
from eva_ros.sim.recording import simulate
from eva_ros.sim.scenario import SimConfig, from_dict, sample_scenario
from eva_ros.stream.evt3 import Evt3Decoder
from eva_ros.topics import BALL, COMPRESSED_IMAGES, DRONE, EVENTS, IMAGES, SCENARIO


@pytest.fixture(scope='module')
def recording():
    """A short recording around the collision: 0.25 s, RGB included."""
    sc = sample_scenario(5, 'inside', SimConfig(max_duration=0.25))
    return simulate(sc)


@pytest.fixture(scope='module')
def bag(recording, tmp_path_factory):
    return bagio.write_bag(recording, tmp_path_factory.mktemp('a') / 'throw')


def read_all(path):
    store = typestore()
    out = {}
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, store.deserialize_cdr(raw, conn.msgtype)))
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return conns, out, info


def test_bag_topics_types_and_qos(bag, recording):
    conns, msgs, _ = read_all(bag)
    assert conns[EVENTS.name].msgtype == EVENT_PACKET
    assert conns[EVENTS.name].digest == EVENT_PACKET_RIHS01
    assert conns[IMAGES.name].msgtype == 'sensor_msgs/msg/Image'
    assert conns[BALL.name].msgtype == 'geometry_msgs/msg/PoseStamped'
    assert conns[SCENARIO.name].msgtype == 'std_msgs/msg/String'
    (qos,) = conns[EVENTS.name].ext.offered_qos_profiles
    assert qos.reliability == QosReliability.BEST_EFFORT
    assert qos.durability == QosDurability.VOLATILE
    (qos,) = conns[SCENARIO.name].ext.offered_qos_profiles
    assert qos.reliability == QosReliability.RELIABLE
    assert qos.durability == QosDurability.TRANSIENT_LOCAL
    assert len(msgs[IMAGES.name]) == len(recording.frames) >= 10
    n_poses = len(msgs[BALL.name])
    assert n_poses == len(msgs[DRONE.name]) == recording.vicon_t.size
    assert n_poses in (50, 51)  # 0.25 s at 200 Hz
    # Every topic as eva_ros.topics declares it: type and offered QoS (the frames on the
    # raw transport's topic only, by default).
    assert COMPRESSED_IMAGES.name not in conns
    for topic in (t for t in bagio.RECORDED if t != COMPRESSED_IMAGES):
        (qos,) = conns[topic.name].ext.offered_qos_profiles
        assert conns[topic.name].msgtype == topic.msgtype
        assert qos.depth == topic.qos.depth
        assert (qos.reliability == QosReliability.RELIABLE) == topic.qos.reliable
        assert (qos.durability == QosDurability.TRANSIENT_LOCAL) == topic.qos.transient_local


def ns(stamp):
    return stamp.sec * 10**9 + stamp.nanosec


def test_event_packets_like_metavision_driver(bag, recording):
    _, msgs, _ = read_all(bag)
    packets = [m for _, m in msgs[EVENTS.name]]
    assert [p.seq for p in packets] == list(range(len(packets)))
    fields = {(p.width, p.height, p.encoding, p.time_base) for p in packets}
    assert fields == {(320, 320, 'evt3', 0)}
    assert {p.header.frame_id for p in packets} == {'event_camera_optical_frame'}
    decoder = Evt3Decoder(320, 320)
    decoded = []
    offsets = []
    for recv, p in msgs[EVENTS.name]:
        ev, trig = decoder.decode(p.events)
        assert trig.size == 0
        decoded.append(ev)
        # ~1 ms of sensor time per packet, stamped at (after) its first event.
        assert ev['t'][-1] - ev['t'][0] < 1000
        offset = ns(p.header.stamp) - int(ev['t'][0]) * 1000
        offsets.append(offset)
        assert recv > ns(p.header.stamp)
    sc = recording.scenario
    base = sc.host_start_ns - sc.event_sensor.clock_start_us * 1000
    latency_us = (np.array(offsets) - base) / 1e3
    assert latency_us.min() >= sc.event_sensor.packet_latency_us
    assert np.median(latency_us) < sc.event_sensor.packet_latency_us + 200
    # The payloads decode back to the simulated events exactly.
    assert np.array_equal(np.concatenate(decoded), recording.events)


def test_images_vicon_and_scenario(bag, recording):
    _, msgs, meta = read_all(bag)
    images = [m for _, m in msgs[IMAGES.name]]
    first = images[0]
    assert (first.width, first.height, first.encoding, first.step) == (640, 480, 'rgb8', 1920)
    assert first.header.frame_id == 'camera_optical_frame'
    assert np.array_equal(first.data.reshape(480, 640, 3), recording.frames[0].data)
    stamps = np.array([ns(m.header.stamp) for m in images])
    period = np.diff(stamps) / 1e6
    assert period == pytest.approx(20.0, abs=1.5)  # 50 fps with a little jitter
    balls = [m for _, m in msgs[BALL.name]]
    assert balls[0].header.frame_id == 'world'
    assert np.diff([ns(m.header.stamp) for m in balls]) == pytest.approx(5e6, abs=1)
    p = balls[0].pose.position
    assert (p.x, p.y, p.z) == pytest.approx(tuple(recording.ball_world[0]))
    ((_, text),) = msgs[SCENARIO.name]
    doc = json.loads(text.data)
    assert doc['seed'] == recording.scenario.seed
    assert from_dict(doc['scenario']) == recording.scenario
    assert json.loads(meta['custom_data'][bagio.CUSTOM_KEY]) == doc
    assert meta['custom_data']['eva_ros.seed'] == str(recording.scenario.seed)


def test_read_poses_and_scenario(bag, recording):
    poses = bagio.read_poses(bag)
    assert poses.ball == pytest.approx(recording.ball_world)
    assert poses.t == pytest.approx(recording.vicon_t - recording.vicon_t[0], abs=1e-9)
    assert bagio.read_scenario_json(bag)['seed'] == recording.scenario.seed


def test_same_seed_same_bytes(recording, tmp_path):
    again = simulate(recording.scenario)
    a = bagio.write_bag(recording, tmp_path / 'a' / 'throw')
    b = bagio.write_bag(again, tmp_path / 'b' / 'throw')
    assert (a / 'metadata.yaml').read_bytes() == (b / 'metadata.yaml').read_bytes()
    assert (a / 'throw.mcap').read_bytes() == (b / 'throw.mcap').read_bytes()


def test_sqlite3_and_bayer(tmp_path):
    sc = sample_scenario(6, 'miss', SimConfig(max_duration=0.16, rgb_encoding='bayer_rggb8'))
    rec = simulate(sc)
    path = bagio.write_bag(rec, tmp_path / 'throw', storage='sqlite3')
    assert (path / 'throw.db3').is_file()
    _, msgs, _ = read_all(path)
    img = msgs[IMAGES.name][0][1]
    assert (img.encoding, img.step, img.data.size) == ('bayer_rggb8', 640, 640 * 480)
    assert len(msgs[EVENTS.name]) > 100


def test_compressed_transport(recording, tmp_path):
    """--image-transport compressed: the same frames as JPEG CompressedImage on the
    compressed transport's topic (as compressed_image_transport writes a colour frame),
    nothing on the raw topic; the rest of the bag as before."""
    from eva_ros.stream.image import compressed_array

    sc = dataclasses.replace(recording.scenario, config=dataclasses.replace(
        recording.scenario.config, image_transport='compressed'))
    path = bagio.write_bag(simulate(sc), tmp_path / 'throw')
    conns, msgs, _ = read_all(path)
    assert IMAGES.name not in conns
    conn = conns[COMPRESSED_IMAGES.name]
    assert conn.msgtype == COMPRESSED_IMAGES.msgtype == 'sensor_msgs/msg/CompressedImage'
    (qos,) = conn.ext.offered_qos_profiles
    assert qos.reliability == QosReliability.BEST_EFFORT
    frames = [m for _, m in msgs[COMPRESSED_IMAGES.name]]
    assert len(frames) == len(recording.frames)
    first = frames[0]
    assert first.format == 'rgb8; jpeg compressed bgr8'
    assert first.header.frame_id == 'camera_optical_frame'
    assert bytes(first.data[:2]) == b'\xff\xd8'  # JPEG
    assert first.data.size < 80_000  # a raw rgb8 frame: 921,600 bytes
    pixels = compressed_array(first.format, first.data)
    diff = pixels.astype(float) - recording.frames[0].data
    assert np.sqrt((diff ** 2).mean()) < 4.0  # JPEG quality 90, RGB order restored
    assert abs(diff.mean()) < 1.0
    _, raw_msgs, _ = read_all(bagio.write_bag(recording, tmp_path / 'raw'))
    assert [ns(m.header.stamp) for m in frames] == \
        [ns(m.header.stamp) for _, m in raw_msgs[IMAGES.name]]
    assert len(msgs[EVENTS.name]) == len(raw_msgs[EVENTS.name])
    # the scenario says so; a raw recording's scenario has no such key (its bytes as before)
    doc = json.loads(msgs[SCENARIO.name][0][1].data)
    assert doc['scenario']['config']['image_transport'] == 'compressed'
    assert 'image_transport' not in json.loads(raw_msgs[SCENARIO.name][0][1].data)[
        'scenario']['config']


@pytest.mark.parametrize('kw, match', [
    (dict(image_transport='jpeg'), "unknown image transport 'jpeg'"),
    (dict(image_transport='compressed', rgb_encoding='bayer_rggb8'),
     "compressed needs rgb encoding rgb8, not 'bayer_rggb8'"),
])
def test_image_transport_errors(kw, match):
    with pytest.raises(ConfigError, match=match):
        SimConfig(**kw).validate()


def test_write_errors(recording, tmp_path):
    with pytest.raises(ConfigError, match="unknown storage 'rosbag1'"):
        bagio.write_bag(recording, tmp_path / 'x', storage='rosbag1')
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists already'):
        bagio.write_bag(recording, tmp_path / 'exists')
    (tmp_path / 'file').write_text('')
    with pytest.raises(BagError, match='cannot write bag .*file/throw'):
        bagio.write_bag(recording, tmp_path / 'file' / 'throw')


def test_read_errors(tmp_path):
    with pytest.raises(BagError, match='does not exist'):
        bagio.read_poses(tmp_path / 'nothing')
    sc = sample_scenario(6, 'miss', SimConfig(max_duration=0.16, rgb=False))
    rec = simulate(sc)
    empty = dataclasses.replace(rec, vicon_t=rec.vicon_t[:0], ball_world=rec.ball_world[:0],
                                drone_world=rec.drone_world[:0])  # fmt: skip
    path = bagio.write_bag(empty, tmp_path / 'nopose')
    with pytest.raises(BagError, match='too few /vicon/ball'):
        bagio.read_poses(path)


def foreign_bag(path, encoding='mono'):
    """A bag from elsewhere: one EventPacket in ``encoding``, no poses, no scenario."""
    from rosbags.rosbag2 import Writer

    store = typestore()
    types = store.types
    msg = types[EVENT_PACKET](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=1, nanosec=0), frame_id='cam'
        ),
        height=320, width=320, seq=0, time_base=0, encoding=encoding, is_bigendian=False,
        events=np.zeros(8, np.uint8),
    )  # fmt: skip
    with Writer(path, version=9) as writer:
        conn = writer.add_connection(EVENTS.name, EVENT_PACKET, typestore=store)
        writer.write(conn, 10**9, store.serialize_cdr(msg, EVENT_PACKET))
    return path


def test_foreign_bag_errors(tmp_path, capsys):
    from eva_ros import cli

    path = foreign_bag(tmp_path / 'mono')
    with pytest.raises(BagError, match=r"has no /eva/scenario message"):
        bagio.read_scenario_json(path)
    with pytest.raises(BagError, match=r"too few /vicon/ball / /vicon/drone poses"):
        bagio.read_poses(path)
    assert cli.main(['render', str(path), '--out', str(tmp_path / 'x.png')]) == 2
    assert "event encoding 'mono' is not evt3" in capsys.readouterr().err


def test_corrupt_bag(tmp_path):
    (tmp_path / 'bad').mkdir()
    (tmp_path / 'bad' / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information: {version: 99, storage_identifier: mcap}')
    with pytest.raises(BagError, match="cannot read bag '.*bad'"):
        bagio.read_poses(tmp_path / 'bad')
