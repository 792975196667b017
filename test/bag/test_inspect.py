"""``eva_ros inspect`` on a bag written here with rosbags."""

import json

import numpy as np
import pytest

from eva_ros.bag.inspect import format_text, main, summarise
from eva_ros.bag.types import EVENT_PACKET, typestore
from eva_ros.events import EVENT_DTYPE, TRIGGER_DTYPE
from eva_ros.stream.evt3 import Evt3Encoder


def header(store, ns, frame='cam'):
    time_cls = store.types['builtin_interfaces/msg/Time']
    return store.types['std_msgs/msg/Header'](
        stamp=time_cls(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame
    )


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    from rosbags.rosbag2 import Writer

    store = typestore()
    path = tmp_path_factory.mktemp('bags') / 'throw'
    rng = np.random.default_rng(7)
    packet_cls = store.types[EVENT_PACKET]
    image_cls = store.types['sensor_msgs/msg/Image']
    pose_cls = store.types['geometry_msgs/msg/PoseStamped']
    point = store.types['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0)
    quat = store.types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)
    pose = store.types['geometry_msgs/msg/Pose'](position=point, orientation=quat)
    enc = Evt3Encoder()
    with Writer(path, version=9) as writer:
        ev_conn = writer.add_connection('/event_camera/events', EVENT_PACKET, typestore=store)
        im_conn = writer.add_connection('/camera/image', image_cls.__msgtype__, typestore=store)
        po_conn = writer.add_connection('/vicon/ball', pose_cls.__msgtype__, typestore=store)
        # 100 packets of 1 ms, 100 events each (ON where x is even), seq 5 and 6 lost;
        # a rising and a falling trigger in packet 0.
        for k in range(100):
            events = np.zeros(100, EVENT_DTYPE)
            events['t'] = 1_000_000 + k * 1000 + np.arange(100) * 10
            events['x'] = rng.integers(0, 160, 100) * 2 + (np.arange(100) % 2)
            events['y'] = rng.integers(0, 320, 100)
            events['p'] = 1 - events['x'] % 2
            triggers = None
            if k == 0:
                triggers = np.array([(1_000_005, 0, 1), (1_000_500, 0, 0)], TRIGGER_DTYPE)
            payload = enc.encode(events, triggers)
            if k in (5, 6):
                continue
            stamp = 10**9 * 100 + k * 10**6
            msg = packet_cls(
                header=header(store, stamp), height=320, width=320, seq=k, time_base=0,
                encoding='evt3', is_bigendian=False, events=np.frombuffer(payload, np.uint8),
            )  # fmt: skip
            writer.write(ev_conn, stamp, store.serialize_cdr(msg, EVENT_PACKET))
        # One truncated packet (odd byte count): counted as bad.
        msg = packet_cls(
            header=header(store, 10**9 * 101), height=320, width=320, seq=100, time_base=0,
            encoding='evt3', is_bigendian=False, events=np.zeros(3, np.uint8),
        )  # fmt: skip
        writer.write(ev_conn, 10**9 * 101, store.serialize_cdr(msg, EVENT_PACKET))
        for k in range(5):  # 50 fps
            stamp = 10**9 * 100 + k * 20 * 10**6
            data = np.zeros(64 * 48 * 3, np.uint8)
            msg = image_cls(
                header=header(store, stamp), height=48, width=64, encoding='rgb8',
                is_bigendian=0, step=192, data=data,
            )  # fmt: skip
            writer.write(im_conn, stamp, store.serialize_cdr(msg, image_cls.__msgtype__))
        for k in range(11):  # 100 Hz
            stamp = 10**9 * 100 + k * 10 * 10**6
            msg = pose_cls(header=header(store, stamp, 'world'), pose=pose)
            writer.write(po_conn, stamp, store.serialize_cdr(msg, pose_cls.__msgtype__))
    return path


def test_summary_numbers(bag):
    s = summarise(str(bag))
    (e,) = s.events
    assert e.topic == '/event_camera/events' and e.type == EVENT_PACKET
    assert e.encodings == ['evt3'] and e.sensor == [320, 320]
    assert e.packets == 98 and e.lost_packets == 2 and e.bad_packets == 1
    assert 'odd byte count 3' in e.first_error
    assert e.on_events == 98 * 50 and e.off_events == 98 * 50
    assert (e.rising_triggers, e.falling_triggers) == (1, 1)
    assert e.t_first_s == pytest.approx(1.0)
    assert e.t_last_s == pytest.approx(1.099990)
    assert e.event_rate == pytest.approx(9800 / 0.09999)
    (i,) = s.images
    assert (i.frames, i.encodings, i.sizes) == (5, ['rgb8'], [[64, 48]])
    assert i.rate == pytest.approx(50.0)
    (p,) = s.poses
    assert (p.topic, p.samples) == ('/vicon/ball', 11)
    assert p.rate == pytest.approx(100.0)


def test_text_and_json(bag, capsys):
    from eva_ros.cli import main as cli_main

    assert cli_main(['inspect', str(bag)]) == 0
    text = capsys.readouterr().out
    assert 'event topic /event_camera/events' in text
    assert 'packets: 98, lost: 2, bad: 1' in text
    assert 'CD events: 9800 (ON 4900, OFF 4900)' in text
    assert 'triggers: rising 1, falling 1' in text
    assert 'frames: 5, encodings: rgb8, size: 64x48, rate: 50.00 Hz' in text
    assert 'samples: 11, rate: 100.00 Hz' in text
    assert main([str(bag), '--json']) == 0
    data = json.loads(capsys.readouterr().out)
    assert data['events'][0]['lost_packets'] == 2
    assert data['images'][0]['frames'] == 5


def test_user_errors_exit_2_one_line(tmp_path, capsys):
    assert main([str(tmp_path / 'nope')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'does not exist' in err and 'Traceback' not in err
    (tmp_path / 'empty').mkdir()
    assert main([str(tmp_path / 'empty')]) == 2
    assert 'has no metadata.yaml' in capsys.readouterr().err
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('not: a bag\n')
    assert main([str(broken)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('eva_ros inspect: cannot read bag') and err.count('\n') == 1


def test_output_into_a_closed_pipe_is_not_an_error():
    """`eva_ros inspect BAG | head -1`: the reader leaves early; no traceback, status 0."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen([sys.executable, '-m', 'eva_ros.cli', 'inspect', 'bags/throw_000'],
                            cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # before it writes anything
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0 and 'Traceback' not in err, err


def test_an_unreadable_pose_is_counted_bad_and_the_report_goes_on(tmp_path, capsys):
    from rosbags.rosbag2 import Writer

    store = typestore()
    pose_cls = store.types['geometry_msgs/msg/PoseStamped']
    point = store.types['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0)
    quat = store.types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)
    pose = store.types['geometry_msgs/msg/Pose'](position=point, orientation=quat)
    path = tmp_path / 'poses'
    with Writer(path, version=9) as writer:
        conn = writer.add_connection('/vicon/ball', pose_cls.__msgtype__, typestore=store)
        other = writer.add_connection('/eva/scenario', 'std_msgs/msg/String', typestore=store)
        for k in range(4):  # 100 Hz, the third one unreadable (a string length past the end)
            stamp = 10**9 * 100 + k * 10 * 10**6
            data = store.serialize_cdr(pose_cls(header=header(store, stamp, 'world'), pose=pose),
                                       pose_cls.__msgtype__)
            writer.write(conn, stamp, b'\0\1\0\0' + b'\xff' * 12 if k == 2 else data)
        writer.write(other, 10**9 * 101, store.serialize_cdr(
            store.types['std_msgs/msg/String'](data='after'), 'std_msgs/msg/String'))
    (p,) = summarise(str(path)).poses
    assert (p.samples, p.bad_samples) == (3, 1)
    assert 'bad geometry_msgs/msg/PoseStamped message on /vicon/ball' in p.first_error
    assert p.rate == pytest.approx(2 / 0.03)
    assert main([str(path)]) == 0
    text = capsys.readouterr().out
    assert 'samples: 3, rate: 66.67 Hz, bad: 1' in text
    assert 'other topic /eva/scenario (std_msgs/msg/String): 1 messages' in text


def test_seq_counts_as_the_node_counts_them(tmp_path):
    """Defect 8 in inspect: a wild seq is a restart, not billions lost; a packet of
    impossible size is bad (its size not the sensor's); an unreadable packet inside a gap
    is bad, not also lost; seq going back is reported."""
    from rosbags.rosbag2 import Writer

    store = typestore()
    packet_cls = store.types[EVENT_PACKET]
    enc = Evt3Encoder()
    path = tmp_path / 'seqs'

    def packet(k, seq, height=320):
        events = np.zeros(10, EVENT_DTYPE)
        events['t'] = 1_000_000 + k * 1000 + np.arange(10)
        return store.serialize_cdr(packet_cls(
            header=header(store, 10**9 + k * 10**6), height=height, width=320, seq=seq,
            time_base=0, encoding='evt3', is_bigendian=False,
            events=np.frombuffer(enc.encode(events), np.uint8)), EVENT_PACKET)

    with Writer(path, version=9) as writer:
        conn = writer.add_connection('/event_camera/events', EVENT_PACKET, typestore=store)
        plan = [packet(0, 0), packet(1, 1, height=4294967295),  # impossible size: bad
                packet(2, 2),
                b'\0\1\0\0' + b'\xff' * 8,  # unreadable (seq 3): bad, not lost
                packet(4, 5),  # seq 4 lost
                packet(5, 5 + 2**31),  # a wild seq: a restart
                packet(6, 6 + 2**31), packet(7, 3)]  # back: a restart
        for k, data in enumerate(plan):
            writer.write(conn, 10**9 + k * 10**6, data)
    (e,) = summarise(str(path)).events
    assert e.sensor == [320, 320]
    assert (e.packets, e.bad_packets, e.lost_packets, e.seq_restarts) == (6, 2, 1, 2)
    assert 'seq restarts: 2' in format_text(summarise(str(path)))
