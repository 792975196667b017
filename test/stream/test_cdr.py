"""CDR field readers: known messages from rosbags and rclpy, and garbage."""

import numpy as np
import pytest
from ros_helpers import event_packet, image_msg

from eva_ros.bag.types import typestore
from eva_ros.errors import DecodeError
from eva_ros.stream.cdr import read_event_packet, read_image

STAMP = 1_700_000_123 * 10**9 + 456_789


@pytest.mark.parametrize('little', [True, False])
def test_event_packet_fields_match_rosbags(little):
    payload = bytes(range(37))
    msg = event_packet(STAMP, 2**40 + 3, payload, encoding='evt3', width=320, height=240)
    raw = typestore().serialize_cdr(msg, 'event_camera_msgs/msg/EventPacket',
                                    little_endian=little)
    f = read_event_packet(raw)
    assert (f.stamp_ns, f.frame_id, f.height, f.width, f.seq, f.time_base, f.encoding) == (
        STAMP, 'event_camera', 240, 320, 2**40 + 3, 0, 'evt3')
    assert f.is_bigendian is False and bytes(f.events) == payload


def test_image_fields_match_rosbags_and_rclpy():
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Image

    msg = image_msg(STAMP, width=5, height=3, value=7)
    raw = typestore().serialize_cdr(msg, 'sensor_msgs/msg/Image')
    ros = Image(height=3, width=5, encoding='rgb8', is_bigendian=0, step=15,
                data=bytes([7]) * 45)
    ros.header.frame_id = 'rgb_camera'
    ros.header.stamp.sec, ros.header.stamp.nanosec = divmod(STAMP, 10**9)
    # Byte equality would compare CDR padding, which Fast CDR leaves uninitialised:
    # compare the decoded messages both ways instead.
    assert deserialize_message(bytes(raw), Image) == ros
    for wire in (raw, serialize_message(ros)):
        f = read_image(wire)
        assert (f.stamp_ns, f.frame_id, f.height, f.width, f.encoding, f.step) == (
            STAMP, 'rgb_camera', 3, 5, 'rgb8', 15)
        assert bytes(f.data) == bytes([7]) * 45


def test_truncated_and_garbage_bytes_raise_decode_error_only():
    raw = typestore().serialize_cdr(event_packet(STAMP, 1, b'\x01' * 10),
                                    'event_camera_msgs/msg/EventPacket')
    for n in range(len(raw)):
        with pytest.raises(DecodeError):
            read_event_packet(raw[:n])
    with pytest.raises(DecodeError, match="CDR representation '0700' is not plain CDR"):
        read_event_packet(b'\x07\x00\x00\x00' + raw[4:])
    with pytest.raises(DecodeError, match='too short'):
        read_image(b'\x00')
    rng = np.random.default_rng(3)
    for _ in range(300):
        junk = b'\x00\x01\x00\x00' + rng.integers(0, 256, rng.integers(0, 200),
                                                  dtype=np.uint8).tobytes()
        try:
            read_event_packet(junk)
            read_image(junk)
        except DecodeError:
            pass


@pytest.mark.parametrize('frame_id, source', [('base_link', 'fusion-50Hz'), ('', ''),
                                              ('a', 'x'), ('abc', 'evs-50Hz'),
                                              ('drone1/base_link', 'modèle')])
def test_output_writer_bytes_equal_the_serializer(frame_id, source):
    """The predictor's hand-written outputs: byte for byte what a CDR serializer writes,
    for frame ids and sources of every length mod 4 / 8 (padding)."""
    from rosbags.typesys import Stores, get_typestore

    from eva_ros.stream.cdr import OutputWriter

    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    stamp = t['builtin_interfaces/msg/Time'](sec=1_700_000_123, nanosec=456_789_012)
    header = t['std_msgs/msg/Header'](stamp=stamp, frame_id=frame_id)
    w = OutputWriter(frame_id, source)
    ns = 1_700_000_123_456_789_012
    point = t['geometry_msgs/msg/PointStamped'](
        header=header, point=t['geometry_msgs/msg/Point'](x=0.0, y=0.25, z=-1.5))
    assert w.point_stamped(ns, 0.0, 0.25, -1.5) == bytes(
        ts.serialize_cdr(point, 'geometry_msgs/msg/PointStamped'))
    ref = t['sensor_msgs/msg/TimeReference'](
        header=header, time_ref=t['builtin_interfaces/msg/Time'](sec=1_700_000_124,
                                                                 nanosec=456_789_011),
        source=source)
    assert w.time_reference(ns, ns + 999_999_999) == bytes(
        ts.serialize_cdr(ref, 'sensor_msgs/msg/TimeReference'))


@pytest.mark.parametrize('fmt', ['', 'png', 'rgb8; jpeg compressed bgr8'])
def test_compressed_image_fields_match_rosbags_and_rclpy(fmt):
    """sensor_msgs/CompressedImage: header, format, data, for formats of every length
    mod 4 (the data's length aligned after them); each truncation raises DecodeError."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import CompressedImage

    from eva_ros.stream.cdr import read_compressed_image

    data = bytes(range(251))
    store = typestore()
    t = store.types
    msg = t['sensor_msgs/msg/CompressedImage'](header=image_msg(STAMP).header, format=fmt,
                                               data=np.frombuffer(data, np.uint8).copy())
    raw = store.serialize_cdr(msg, 'sensor_msgs/msg/CompressedImage')
    ros = CompressedImage(format=fmt, data=data)
    ros.header.frame_id = 'rgb_camera'
    ros.header.stamp.sec, ros.header.stamp.nanosec = divmod(STAMP, 10**9)
    for wire in (raw, serialize_message(ros)):
        f = read_compressed_image(wire)
        assert (f.stamp_ns, f.frame_id, f.format) == (STAMP, 'rgb_camera', fmt)
        assert bytes(f.data) == data
    for n in range(len(raw)):
        with pytest.raises(DecodeError):
            read_compressed_image(raw[:n])
