"""Write a simulated recording as a ROS 2 bag, the way the drone's drivers would record it.

Topics (contract: ``msg_docs/scenario.md``): :data:`RECORDED`, with the names, types and
offered QoS of :mod:`eva_ros.topics` (events ``/event_camera/events`` and images
``/camera/image_raw`` best_effort as the drivers offer them; poses, ``/tf_static`` and
``/eva/scenario`` reliable, the last two transient_local).

Event packets: one per ``packet_us`` (1 ms) of sensor time holding events, EVT 3.0
(one stateful encoder per stream), ``seq`` from 0, ``time_base`` 0, ``frame_id``
``event_camera_optical_frame``, 320 x 320; ``header.stamp`` = host time of the packet's
first event (sensor time + clock offset + USB latency and jitter); received (bag time)
when the packet closes plus a little transport delay. The event camera's CameraInfo
(``/event_camera/camera_info``) comes with the first packet and then with the first
packet at least 1 s after the last one (a driver publishing its calibration once a
second: a packet rate's worth would be 1000 a second), with that packet's header and
receive time. ``/tf_static``: ``base_link`` -> ``<camera>_link`` -> ``<camera>_optical_frame``
for both cameras (REP 103 / 105). Every time stamp derives from the seed: no wall clock,
so the same scenario gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np

import eva_ros
from eva_ros import topics
from eva_ros.bag import poses
from eva_ros.bag.reader import Bag
from eva_ros.bag.types import typestore
from eva_ros.errors import BagError, ConfigError
from eva_ros.sim.geometry import BODY_FROM_OPTICAL, Camera, quaternion_from_matrix
from eva_ros.sim.recording import Recording
from eva_ros.sim.scenario import to_dict

RECORDED = (topics.EVENTS, topics.EVENT_CAMERA_INFO, topics.IMAGES, topics.COMPRESSED_IMAGES,
            topics.CAMERA_INFO, topics.BALL, topics.DRONE, topics.TF_STATIC, topics.SCENARIO)
"""The topics of a simulated bag, in the order their connections are written: the RGB
frames on one of IMAGES and COMPRESSED_IMAGES, by the run's ``image_transport``."""
JPEG_QUALITY = 90
"""cv2.imencode quality of the compressed transport's frames (compressed_image_transport's
default ``jpeg_quality`` is 95): 40 KB a 640 x 480 frame, RMS 2.4 of 255 off the raw one."""

WORLD_FRAME = 'world'
DRONE_FRAME = 'base_link'
STORAGES = ('mcap', 'sqlite3')
CAMERA_INFO_PERIOD_NS = 1_000_000_000
"""The event camera's CameraInfo comes with the first packet at least this long after the
last one (and with the first packet)."""
CUSTOM_KEY = 'eva_ros.scenario'
"""Key of the scenario JSON in the bag's metadata.yaml ``custom_data``."""


def _qos(qos: topics.Qos):
    """The rosbags profile of ``qos``, as rosbag2 records an offer."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    # What rosbag2 (Jazzy) records for a default (infinite) duration.
    infinite = QosTime(9223372036, 854775807)
    return Qos(
        QosHistory.KEEP_LAST,
        qos.depth,
        QosReliability.RELIABLE if qos.reliable else QosReliability.BEST_EFFORT,
        QosDurability.TRANSIENT_LOCAL if qos.transient_local else QosDurability.VOLATILE,
        infinite,
        infinite,
        QosLiveliness.AUTOMATIC,
        infinite,
        False,
    )


def scenario_message(rec: Recording, extra: dict | None = None) -> str:
    """The /eva/scenario JSON: generator, seed, all parameters and derived truth."""
    sc = rec.scenario
    derived = {
        'contact': None if rec.contact is None else dataclasses.asdict(rec.contact),
        'event_count': int(rec.events.size),
        'frames': len(rec.frames),
        'label_rule': sc.config.label_rule,
        'rgb_exposure_s': rec.frames[0].exposure if rec.frames else None,
    }
    doc = {
        'generator': f'eva_ros.sim {eva_ros.__version__}',
        'seed': sc.seed,
        'scenario': to_dict(sc),
        'derived': derived,
    }
    if extra:
        doc.update(extra)
    return json.dumps(doc, sort_keys=True, separators=(',', ':'))


def _stamp(types, ns: int):
    return types['builtin_interfaces/msg/Time'](sec=int(ns // 10**9), nanosec=int(ns % 10**9))


def _header(types, ns: int, frame: str):
    return types['std_msgs/msg/Header'](stamp=_stamp(types, ns), frame_id=frame)


def _transform(types, ns: int, parent: str, child: str, position, rotation):
    """A geometry_msgs/TransformStamped placing ``child`` in ``parent``."""
    return types['geometry_msgs/msg/TransformStamped'](
        header=_header(types, ns, parent),
        child_frame_id=child,
        transform=types['geometry_msgs/msg/Transform'](
            translation=types['geometry_msgs/msg/Vector3'](*map(float, position)),
            rotation=types['geometry_msgs/msg/Quaternion'](*quaternion_from_matrix(rotation)),
        ),
    )


def _camera_info(types, header, cam: Camera):
    """The sensor_msgs/CameraInfo of ``cam``: a rectified pinhole (plumb_bob, zero
    distortion), K and P = [K | 0] from the scenario."""
    k = cam.intrinsics()
    return types['sensor_msgs/msg/CameraInfo'](
        header=header, height=cam.height, width=cam.width, distortion_model='plumb_bob',
        d=np.zeros(5), k=k.reshape(-1), r=np.eye(3).reshape(-1),
        p=np.hstack([k, np.zeros((3, 1))]).reshape(-1), binning_x=0, binning_y=0,
        roi=types['sensor_msgs/msg/RegionOfInterest'](0, 0, 0, 0, False),
    )


def event_packets(rec: Recording):
    """(receive ns, stamp ns, seq, payload bytes) of the EventPackets, in order."""
    from eva_ros.stream.evt3 import Evt3Encoder

    sc = rec.scenario
    es = sc.event_sensor
    packet_us = sc.config.packet_us
    ev = rec.events
    rng = np.random.default_rng(np.random.SeedSequence([sc.seed, 0xBA6]))
    if ev.size == 0:
        return []
    bins = (ev['t'] - es.clock_start_us) // packet_us
    starts = np.flatnonzero(np.concatenate([[True], bins[1:] != bins[:-1]]))
    ends = np.append(starts[1:], ev.size)
    latency = es.packet_latency_us + rng.exponential(es.packet_jitter_us, starts.size)
    transport = rng.uniform(50, 300, starts.size)
    encoder = Evt3Encoder()
    out = []
    for seq, (a, b) in enumerate(zip(starts, ends)):
        first_us = int(ev['t'][a]) - es.clock_start_us
        close_us = (int(bins[a]) + 1) * packet_us
        stamp = sc.host_start_ns + first_us * 1000 + int(latency[seq] * 1000)
        recv = sc.host_start_ns + close_us * 1000 + int((latency[seq] + transport[seq]) * 1000)
        out.append((recv, stamp, seq, encoder.encode(ev[a:b])))
    return out


def _messages(rec: Recording):
    """All (receive ns, topic, msg, msgtype) of the recording, unsorted."""
    store = typestore()
    types = store.types
    sc = rec.scenario
    ev_cam, rgb_cam = sc.event_camera, sc.rgb_camera
    rng = np.random.default_rng(np.random.SeedSequence([sc.seed, 0xA11]))
    t0_ns = sc.host_start_ns + round(sc.t_start * 1e9)
    msgs = []

    text = scenario_message(rec)
    msgs.append((t0_ns, topics.SCENARIO.name, types['std_msgs/msg/String'](data=text),
                 'std_msgs/msg/String'))  # fmt: skip
    transforms = []
    for cam in (ev_cam, rgb_cam):  # the body frame on the drone, the optical frame in it
        transforms.append(_transform(types, t0_ns, DRONE_FRAME, cam.body_frame, cam.position,
                                     cam.body_rotation))
        transforms.append(_transform(types, t0_ns, cam.body_frame, cam.frame_id, (0, 0, 0),
                                     BODY_FROM_OPTICAL))
    msgs.append((t0_ns, topics.TF_STATIC.name,
                 types['tf2_msgs/msg/TFMessage'](transforms=transforms),
                 'tf2_msgs/msg/TFMessage'))  # fmt: skip

    packet = types['event_camera_msgs/msg/EventPacket']
    info = types['sensor_msgs/msg/CameraInfo']
    next_info = None
    for recv, stamp, seq, payload in event_packets(rec):
        header = _header(types, stamp, ev_cam.frame_id)
        if next_info is None or stamp >= next_info:  # before its packet at the same time
            next_info = stamp + CAMERA_INFO_PERIOD_NS
            msgs.append((recv, topics.EVENT_CAMERA_INFO.name, _camera_info(types, header, ev_cam),
                         info.__msgtype__))
        msg = packet(
            header=header,
            height=ev_cam.height,
            width=ev_cam.width,
            seq=seq,
            time_base=0,
            encoding='evt3',
            is_bigendian=False,
            events=np.frombuffer(payload, dtype=np.uint8),
        )
        msgs.append((recv, topics.EVENTS.name, msg, packet.__msgtype__))

    image = types['sensor_msgs/msg/Image']
    compressed = types['sensor_msgs/msg/CompressedImage']
    jpeg = rec.scenario.config.image_transport == 'compressed'
    for frame in rec.frames:
        stamp = int(rec.host_ns(frame.t_stamp))
        # Delivered after exposure, read-out (~8 ms) and the driver.
        recv = int(rec.host_ns(frame.t_exposure + frame.exposure + 0.008)) + int(
            rng.uniform(0.5e6, 2e6)
        )
        header = _header(types, stamp, rgb_cam.frame_id)
        channels = 3 if frame.encoding == 'rgb8' else 1
        if jpeg:
            msgs.append((recv, topics.COMPRESSED_IMAGES.name, compressed(
                header=header, format=f'{frame.encoding}; jpeg compressed bgr8',
                data=_jpeg(frame.data),
            ), compressed.__msgtype__))  # fmt: skip
        else:
            msgs.append((recv, topics.IMAGES.name, image(
                header=header, height=rgb_cam.height, width=rgb_cam.width,
                encoding=frame.encoding, is_bigendian=0, step=rgb_cam.width * channels,
                data=np.ascontiguousarray(frame.data).reshape(-1),
            ), image.__msgtype__))  # fmt: skip
        msgs.append((recv, topics.CAMERA_INFO.name, _camera_info(types, header, rgb_cam),
                     info.__msgtype__))

    pose_t = types['geometry_msgs/msg/PoseStamped']
    pose = types['geometry_msgs/msg/Pose']
    point = types['geometry_msgs/msg/Point']
    quat = types['geometry_msgs/msg/Quaternion']
    delay = rng.uniform(0.5e6, 2e6, (rec.vicon_t.size, 2)).astype(np.int64)
    stamps = rec.host_ns(rec.vicon_t)
    for i, stamp in enumerate(stamps):
        for j, (topic, xyz) in enumerate(
            ((topics.BALL.name, rec.ball_world[i]), (topics.DRONE.name, rec.drone_world[i]))
        ):
            msg = pose_t(
                header=_header(types, int(stamp), WORLD_FRAME),
                pose=pose(position=point(*map(float, xyz)), orientation=quat(0.0, 0.0, 0.0, 1.0)),
            )
            msgs.append((int(stamp) + int(delay[i, j]), topic, msg, pose_t.__msgtype__))
    return msgs


def _jpeg(rgb: np.ndarray) -> np.ndarray:
    """An (height, width, 3) rgb8 frame as JPEG bytes in BGR order, as
    compressed_image_transport writes a colour frame ("jpeg compressed bgr8")."""
    import cv2

    ok, buf = cv2.imencode('.jpg', np.ascontiguousarray(rgb[:, :, ::-1]),
                           [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise BagError(f'cannot JPEG-encode a {rgb.shape} frame')
    return buf.reshape(-1)


TOPIC_QOS = {t.name: t.qos for t in RECORDED}
"""Offered QoS per topic name (the topics' own, from :mod:`eva_ros.topics`)."""


def write_bag(
    rec: Recording, path: str | Path, storage: str = 'mcap', compress: bool = True
) -> Path:
    """Write ``rec`` as a ROS 2 bag folder at ``path`` (rosbag2 format 9).

    ``storage``: 'mcap' (zstd chunk compression when ``compress``) or 'sqlite3'. The
    bag is written next to ``path`` and renamed into place when complete.

    Raises:
        ConfigError: unknown storage.
        BagError: ``path`` exists or the bag cannot be written.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    if storage not in STORAGES:
        raise ConfigError(f'unknown storage {storage!r}; expected one of {STORAGES}')
    path = Path(path)
    if path.exists():
        raise BagError(f'bag {str(path)!r} exists already')
    # Written inside a hidden folder under its final name (the storage file and the
    # metadata copy inside it carry that name), then moved into place.
    aside = path.with_name(f'.{path.name}.partial')
    tmp = aside / path.name
    store = typestore()
    msgs = _messages(rec)
    order = sorted(range(len(msgs)), key=lambda i: (msgs[i][0], i))
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    try:
        if aside.exists():
            shutil.rmtree(aside)
        aside.mkdir(parents=True)
        writer = Writer(tmp, version=9, storage_plugin=plugin)
        if compress and storage == 'mcap':
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.set_custom_data(CUSTOM_KEY, scenario_message(rec))
        writer.set_custom_data('eva_ros.seed', str(rec.scenario.seed))
        with writer:
            conns = {}
            for topic, qos in TOPIC_QOS.items():
                if not any(m[1] == topic for m in msgs):
                    continue
                msgtype = next(m[3] for m in msgs if m[1] == topic)
                conns[topic] = writer.add_connection(
                    topic, msgtype, typestore=store, offered_qos_profiles=[_qos(qos)]
                )
            for i in order:
                recv, topic, msg, msgtype = msgs[i]
                writer.write(conns[topic], recv, store.serialize_cdr(msg, msgtype))
    except (WriterError, OSError) as exc:
        shutil.rmtree(aside, ignore_errors=True)
        raise BagError(f'cannot write bag {str(path)!r}: {exc}') from None
    tmp.rename(path)
    aside.rmdir()
    return path


# ------------------------------------------------------------------------ reading


def read_poses(path: str | Path) -> poses.Poses:
    """The /vicon/ball and /vicon/drone samples of the bag at ``path`` (drone interpolated
    at the ball's stamps): :func:`eva_ros.bag.poses.read_poses`.

    Raises BagError when the bag cannot be read or has too few poses.
    """
    with Bag(path) as bag:
        return poses.read_poses(bag)


def read_scenario_json(path: str | Path) -> dict:
    """The /eva/scenario document of a simulated bag. Raises BagError if it has none."""
    name = topics.SCENARIO.name
    with Bag(path) as bag:
        for m in bag.messages([name]):
            return json.loads(m.msg.data)
    raise BagError(f'bag {str(path)!r} has no {name} message')
