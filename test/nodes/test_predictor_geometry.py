"""A tracker model's event camera from the bag over real DDS: a replayed CameraInfo and
/tf_static that differ from the parameters are used (camera_geometry auto), or ignored
(camera_geometry parameters); a CameraInfo of the wrong size is refused and counted.

The bag's camera, worked by hand: fx = fy = 300 px (the parameters: 228.50), mounted
10 cm higher than the parameters say (z 0.12 m, not 0.02), level; /tf_static is the
chain base_link -> event_camera_link (that translation) -> event_camera_optical_frame
(the optical rotation). A 640 x 480 CameraInfo comes first and must be refused. The
detector sees the ball at the same pixel in every window (its output layer set so), so
the first estimate of every track is a known function of the camera: that of a
tracker given this detection, through the bag's camera or through the parameters'.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from detector_helpers import raw_outputs, tiny_detector
from ros_helpers import (
    event_packet,
    evt3_packets,
    fresh_diag_values,
    header,
    node_subscriptions,
    output_qos,
    probe,
    spawn,
    subscribe_outputs,
)

from eva_ros.bag.types import typestore
from eva_ros.topics import EVENT_CAMERA_INFO, EVENTS, TF_STATIC, Qos

__all__ = ['probe', 'spawn']

T0 = 1_700_000_000 * 10**9
OPTICAL = 'event_camera_optical_frame'
DETECTION = (0.9, 180.0, 140.0, 12.0, 0.5, 0.5, 0.2)  # p, u, v, r, sigma u, v, r (px)


def _qos(qos: Qos):
    """The rosbags offered-QoS profile of ``qos`` (keep_last)."""
    from rosbags.interfaces import (
        Qos as BagQos,
    )
    from rosbags.interfaces import (
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    forever = QosTime(2147483647, 4294967295)
    return BagQos(QosHistory.KEEP_LAST, qos.depth,
                  QosReliability.RELIABLE if qos.reliable else QosReliability.BEST_EFFORT,
                  QosDurability.TRANSIENT_LOCAL if qos.transient_local
                  else QosDurability.VOLATILE, forever, forever, QosLiveliness.AUTOMATIC,
                  forever, False)


def geometry_bag(path):
    """/tf_static (latched), a 640 x 480 CameraInfo, the 320 x 320 one, then 1 s of EVT3
    packets (frame_id 'event_camera': not in the tree, the CameraInfo names the frame)."""
    from rosbags.rosbag2 import Writer

    store = typestore()
    types = store.types

    def transform(parent, child, xyz, q):
        return types['geometry_msgs/msg/TransformStamped'](
            header=header(T0, parent), child_frame_id=child,
            transform=types['geometry_msgs/msg/Transform'](
                translation=types['geometry_msgs/msg/Vector3'](*xyz),
                rotation=types['geometry_msgs/msg/Quaternion'](*q)))

    def info(width, height):
        k = np.array([300.0, 0, 159.5, 0, 300.0, 159.5, 0, 0, 1])
        return types['sensor_msgs/msg/CameraInfo'](
            header=header(T0, OPTICAL), height=height, width=width,
            distortion_model='plumb_bob', d=np.zeros(5), k=k, r=np.eye(3).reshape(-1),
            p=np.hstack([k.reshape(3, 3), np.zeros((3, 1))]).reshape(-1), binning_x=0,
            binning_y=0, roi=types['sensor_msgs/msg/RegionOfInterest'](0, 0, 0, 0, False))

    tf = types['tf2_msgs/msg/TFMessage'](transforms=[
        transform('base_link', 'event_camera_link', (0.06, 0.025, 0.12), (0.0, 0.0, 0.0, 1.0)),
        transform('event_camera_link', OPTICAL, (0.0, 0.0, 0.0), (-0.5, 0.5, -0.5, 0.5))])
    msgs = [(TF_STATIC.name, T0 - 3_000_000, tf),
            (EVENT_CAMERA_INFO.name, T0 - 2_000_000, info(640, 480)),
            (EVENT_CAMERA_INFO.name, T0 - 1_000_000, info(320, 320))]
    msgs += [(EVENTS.name, stamp + 500_000, event_packet(stamp, seq, payload))
             for stamp, seq, payload, _ in evt3_packets(1.0, 2e5, T0)]
    with Writer(path, version=9) as writer:
        conns = {t.name: writer.add_connection(t.name, t.msgtype, typestore=store,
                                               offered_qos_profiles=[_qos(t.qos)])
                 for t in (TF_STATIC, EVENT_CAMERA_INFO, EVENTS)}
        for topic, t, msg in msgs:
            writer.write(conns[topic], t, store.serialize_cdr(msg, conns[topic].msgtype))
    return path


def first_estimate(detector_onnx, camera):
    """(y, z, TTC) of the first estimate of a track started by DETECTION through
    ``camera`` (None: the parameters'): the tracker of the node's config, its one
    detection at the window's middle, TTC from its end (10 ms later). One backend here
    and in the node: ``auto`` picks by a timing probe, and runtimes differ in the last
    digits, more than the comparisons allow."""
    from eva_ros.runtime.engine import PredictorConfig, load_model, make_tracker
    from eva_ros.track.tracker import BallDetection

    cfg = PredictorConfig(model=str(detector_onnx), backend='onnxruntime',
                          hand_prior=0.0).validate()  # as the node below
    model = load_model(cfg)
    out = model.predict(events=np.zeros((1, 80, 80), np.float32))
    tracker = make_tracker(cfg, model.config)
    if camera is not None:
        tracker.set_camera(camera)
    track = tracker.step(0.0, BallDetection(*(float(v) for v in out[1:7])), 0.01)
    return track.y_m, track.z_m, track.ttc_s


def replay(tmp_path, spawn, probe, detector, bag, *args):
    """Run a predictor of ``detector`` (extra ``args``) over ``bag``; (estimates,
    diagnostics, its subscriptions, the node)."""
    from eva_ros_msgs.msg import CollisionEstimate

    subscribe_outputs(probe)
    probe.subscribe('/predictor/collision_estimate', CollisionEstimate, output_qos())
    node = spawn('eva_ros.nodes.predictor', '--model', str(detector), '--backend', 'onnxruntime',
                 *args, '--ros-args', '-p', 'refine_events:=false',
                 # a track's first estimate predicts (no hand model: its first is in_hand)
                 '-p', 'hand_prior:=0.0', name='predictor')
    probe.wait_for_publisher('/predictor/collision_estimate', timeout=30)
    probe.wait(lambda: '/event_camera/events' in node_subscriptions(probe), 10,
               "the predictor's subscriptions discovered")
    subs = node_subscriptions(probe)
    player = spawn('eva_ros.nodes.replayer', str(bag), '--wait-for', '/event_camera/events',
                   name='replayer')
    assert player.wait(timeout=30) == 0
    probe.wait_for_count('/predictor/collision_estimate', 45, timeout=10)
    values = fresh_diag_values(probe)
    estimates = [m for _, m in probe.messages('/predictor/collision_estimate')]
    return estimates, values, subs, node


@pytest.fixture
def setup(tmp_path):
    det = tiny_detector(tmp_path, raw=raw_outputs(*DETECTION)).with_suffix('.onnx')
    return det, geometry_bag(tmp_path / 'bag')


def _starts(estimates):
    """(y, z, TTC) of the first estimate of each track."""
    return [(e.point.y, e.point.z, e.time_to_collision) for e in estimates if e.updates == 1]


def test_the_bags_geometry_is_used_and_a_wrong_size_refused(tmp_path, spawn, probe, setup):
    from eva_ros.track.camera import CameraModel

    detector, bag = setup
    estimates, values, subs, node = replay(tmp_path, spawn, probe, detector, bag)
    assert subs['/event_camera/camera_info'] == ['sensor_msgs/msg/CameraInfo']
    assert subs['/tf_static'] == ['tf2_msgs/msg/TFMessage']
    # diagnostics name the sources and the values, the refused CameraInfo counted
    assert values['camera intrinsics'] == ('camera_info /event_camera/camera_info: 320x320, '
                                           'fx 300.00, fy 300.00, cx 159.50, cy 159.50 px')
    assert values['camera mounting'] == (f'tf_static base_link -> {OPTICAL}: at (0.060, 0.025, '
                                         '0.120) m, rpy (0.00, 0.00, 0.00) deg')
    assert values['refused camera infos'] == '1' and values['refused transforms'] == '0'
    assert int(values['camera geometry changes']) in (1, 2)  # CameraInfo, TF: either first
    assert node.stop() == 0
    log = node.stderr()
    assert log.count("refused (1 so far): 640x480 is not the detector's 320x320 event "
                     'sensor') == 1
    assert 'Traceback' not in log
    # the track running through the bag's camera starts where that camera says
    published = first_estimate(detector, CameraModel(fx=300.0, fy=300.0,
                                                     position=(0.06, 0.025, 0.12)))
    params = first_estimate(detector, None)
    starts = _starts(estimates)
    assert starts[-1] == pytest.approx(published, abs=1e-9)
    # (a track started before the geometry was taken in began through the parameters')
    assert all(s == pytest.approx(published, abs=1e-9) or s == pytest.approx(params, abs=1e-9)
               for s in starts), (starts, published, params)
    # the two cameras put the same pixel in other places: 10 cm higher, and further
    # (fx 300: the same 12 px radius is a ball 31 % further away than with 228.5)
    assert math.hypot(published[0] - params[0], published[1] - params[1]) > 0.05


def test_camera_geometry_parameters_ignores_the_bag(tmp_path, spawn, probe, setup):
    detector, bag = setup
    estimates, values, subs, node = replay(tmp_path, spawn, probe, detector, bag,
                                           '--camera-geometry', 'parameters')
    assert '/event_camera/camera_info' not in subs and '/tf_static' not in subs
    assert values['camera intrinsics'] == ('parameters: 320x320, fx 228.50, fy 228.50, '
                                           'cx 159.50, cy 159.50 px')
    assert values['camera mounting'] == ('parameters: at (0.060, 0.025, 0.020) m, rpy (0.00, '
                                         '0.00, 0.00) deg')
    assert values['camera geometry changes'] == '0' and values['refused camera infos'] == '0'
    params = first_estimate(detector, None)
    starts = _starts(estimates)
    assert starts and all(s == pytest.approx(params, abs=1e-9) for s in starts)
    assert node.stop() == 0 and 'Traceback' not in node.stderr()
