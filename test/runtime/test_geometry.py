"""The tracker's camera from a published CameraInfo and /tf_static, without ROS: what is
accepted, what is refused (by name, counted), when the camera changes, and that the
engine's tracker then follows the published camera.

The published camera in these tests is worked by hand: fx = fy = 300 px instead of the
parameters' 228.50, mounted 10 cm higher (z 0.12 m instead of 0.02) and level; its
/tf_static is the chain base_link -> event_camera_link (a translation) ->
event_camera_optical_frame (the optical rotation, quaternion (-0.5, 0.5, -0.5, 0.5)).
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from ball_helpers import fly, packet_bytes, true_crossing
from detector_helpers import ScriptedDetector
from ros_helpers import evt3_packets

from eva_ros.runtime.diagnostics import diagnostics
from eva_ros.runtime.engine import Engine, PredictorConfig
from eva_ros.runtime.geometry import CameraGeometry, CameraInfoFields
from eva_ros.track import CameraModel
from eva_ros.track.frames import StaticTransform

T0 = 1_700_000_000 * 10**9
PACKET = 'event_camera_msgs/msg/EventPacket'
PARAMS = CameraModel()  # the camera_* defaults: fx 228.50, at (0.06, 0.025, 0.02)
PUBLISHED = CameraModel(fx=300.0, fy=300.0, position=(0.06, 0.025, 0.12))
OPTICAL = 'event_camera_optical_frame'
TF = [StaticTransform('base_link', 'event_camera_link', (0.06, 0.025, 0.12), (0, 0, 0, 1.0)),
      StaticTransform('event_camera_link', OPTICAL, (0.0, 0.0, 0.0), (-0.5, 0.5, -0.5, 0.5))]
K300 = (300.0, 0.0, 159.5, 0.0, 300.0, 159.5, 0.0, 0.0, 1.0)
INFO = CameraInfoFields(OPTICAL, 320, 320, K300, (0.0,) * 5, 'plumb_bob')
TOPIC = '/event_camera/camera_info'


def geometry(**kw):
    logs: list[str] = []
    return CameraGeometry(PARAMS, 'base_link', log=logs.append, **kw), logs


# -- the geometry on its own --------------------------------------------------------------
def test_the_parameters_until_something_is_published():
    geo, logs = geometry()
    assert geo.camera == PARAMS and geo.take_change() is None and not logs
    status = geo.status()
    assert status.intrinsics == ('parameters: 320x320, fx 228.50, fy 228.50, cx 159.50, '
                                 'cy 159.50 px')
    assert status.mounting == 'parameters: at (0.060, 0.025, 0.020) m, rpy (0.00, 0.00, 0.00) deg'
    assert (status.changes, status.refused_camera_infos, status.refused_transforms) == (0, 0, 0)


def test_camera_info_then_tf_static():
    geo, logs = geometry()
    assert geo.offer_camera_info(INFO)
    cam = geo.take_change()
    assert cam == CameraModel(fx=300.0, fy=300.0) and geo.take_change() is None
    assert geo.status().intrinsics == (f'camera_info {TOPIC}: 320x320, fx 300.00, fy 300.00, '
                                       'cx 159.50, cy 159.50 px')
    assert geo.status().mounting.startswith('parameters: ')
    geo.offer_transforms(TF)
    cam = geo.take_change()
    assert cam.position == pytest.approx(PUBLISHED.position, abs=1e-15)
    assert cam.rpy == (0.0, 0.0, 0.0) and cam.fx == 300.0
    np.testing.assert_allclose(cam.rotation(), PUBLISHED.rotation(), atol=1e-15)
    status = geo.status()
    assert status.mounting == (f'tf_static base_link -> {OPTICAL}: at (0.060, 0.025, 0.120) m, '
                               'rpy (0.00, 0.00, 0.00) deg')
    assert status.changes == 2
    assert logs == [
        f'camera geometry 1: intrinsics from camera_info {TOPIC} (320x320, fx 300.00, fy '
        '300.00, cx 159.50, cy 159.50 px), mounting from parameters (at (0.060, 0.025, '
        '0.020) m, rpy (0.00, 0.00, 0.00) deg); the track starts again',
        f'camera geometry 2: intrinsics from camera_info {TOPIC} (320x320, fx 300.00, fy '
        f'300.00, cx 159.50, cy 159.50 px), mounting from tf_static base_link -> {OPTICAL} '
        '(at (0.060, 0.025, 0.120) m, rpy (0.00, 0.00, 0.00) deg); the track starts again']
    # the driver repeats its CameraInfo (1 Hz), the broadcaster its transforms: no change
    assert geo.offer_camera_info(INFO)
    geo.offer_transforms(TF)
    assert geo.take_change() is None and geo.status().changes == 2 and len(logs) == 2


def test_a_camera_info_saying_what_the_parameters_say_keeps_the_track():
    """A replay brings its CameraInfo with the first packets: when it holds the
    parameters' own values the projection is unchanged, so no change (no restart of the
    track), only the new source said and shown."""
    geo, logs = geometry()
    k = (PARAMS.fx, 0.0, PARAMS.cx, 0.0, PARAMS.fy, PARAMS.cy, 0.0, 0.0, 1.0)
    assert geo.offer_camera_info(CameraInfoFields(OPTICAL, 320, 320, k, (0.0,) * 5,
                                                  'plumb_bob'))
    assert geo.take_change() is None and geo.status().changes == 0
    assert geo.status().intrinsics.startswith(f'camera_info {TOPIC}: 320x320, fx 228.50')
    assert logs == [f'camera geometry: intrinsics from camera_info {TOPIC}, mounting from '
                    'parameters, the same values as before; the track goes on']
    geo.offer_transforms(TF)  # then a mounting of other values: a change
    assert geo.take_change() is not None and geo.status().changes == 1


def test_the_packets_frame_before_any_camera_info():
    """metavision_driver publishes no CameraInfo: the events' frame_id finds the mounting."""
    geo, _ = geometry()
    geo.offer_transforms(TF)
    assert geo.take_change() is None  # no frame named yet
    geo.note_packet_frame('event_camera')  # not in the tree: nothing
    assert geo.take_change() is None
    geo.note_packet_frame(OPTICAL)
    cam = geo.take_change()
    assert cam.position == pytest.approx((0.06, 0.025, 0.12)) and cam.fx == PARAMS.fx
    assert geo.status().intrinsics.startswith('parameters: ')
    # a CameraInfo naming another frame, unknown to the tree: its intrinsics, the
    # parameters' mounting again
    geo.offer_camera_info(CameraInfoFields('other_frame', 320, 320, K300))
    cam = geo.take_change()
    assert cam.position == PARAMS.position and cam.fx == 300.0
    assert geo.status().mounting.startswith('parameters: ')


@pytest.mark.parametrize(('info', 'reason'), [
    (CameraInfoFields(OPTICAL, 640, 480, K300),
     "640x480 is not the detector's 320x320 event sensor"),
    (CameraInfoFields(OPTICAL, 320, 320, (0.0,) * 9),
     r'focal lengths fx 0, fy 0 px must be positive and finite \(all zeros: an '
     r'uncalibrated camera\)'),
    (CameraInfoFields(OPTICAL, 320, 320, (math.nan, 0, 159.5, 0, 300, 159.5, 0, 0, 1)),
     'focal lengths fx nan, fy 300 px must be positive and finite'),
    (CameraInfoFields(OPTICAL, 320, 320, (300, 0, 159.5, 0, -300, 159.5, 0, 0, 1)),
     'focal lengths fx 300, fy -300 px'),
    (CameraInfoFields(OPTICAL, 320, 320, (300, 0, 400, 0, 300, 159.5, 0, 0, 1)),
     r'principal point cx 400 px is outside the sensor \[-0.5, 319.5\]'),
    (CameraInfoFields(OPTICAL, 320, 320, K300[:4]), 'K has 4 values, not 9'),
    (CameraInfoFields(OPTICAL, 320, 320, K300, binning_x=2, binning_y=2),
     'binning 2x2: the detector sees whole sensor pixels'),
    (CameraInfoFields(OPTICAL, 320, 320, K300, roi=(10, 20, 100, 200)),
     r'region of interest 200x100 at \(10, 20\)'),
])
def test_a_bad_camera_info_is_refused_by_name_counted_and_said_once(info, reason):
    geo, logs = geometry()
    assert not geo.offer_camera_info(info)
    assert not geo.offer_camera_info(info)  # a driver repeating it
    assert geo.camera == PARAMS and geo.take_change() is None
    assert geo.status().refused_camera_infos == 2 and geo.status().changes == 0
    (line,) = logs
    assert line.startswith(f'camera info on {TOPIC} refused (1 so far): ')
    assert re.search(reason, line), line


def test_a_refused_camera_info_keeps_the_last_accepted_one():
    geo, _ = geometry()
    geo.offer_camera_info(INFO)
    geo.offer_camera_info(CameraInfoFields(OPTICAL, 640, 480, K300))
    assert geo.camera.fx == 300.0 and geo.status().refused_camera_infos == 1


def test_distortion_is_said_once_and_ignored():
    geo, logs = geometry()
    d = (-0.1, 0.01, 0.0, 0.0, 0.0)
    assert geo.offer_camera_info(CameraInfoFields(OPTICAL, 320, 320, K300, d, 'plumb_bob'))
    assert geo.offer_camera_info(CameraInfoFields(OPTICAL, 320, 320, K300, d, 'plumb_bob'))
    assert geo.camera.fx == 300.0
    said = [line for line in logs if 'distortion' in line]
    assert said == [f"camera info on {TOPIC} has distortion 'plumb_bob' [-0.1, 0.01, 0.0, "
                    '0.0, 0.0]: ignored (the tracker projects through K as a pinhole)']


def test_a_bad_transform_is_refused_counted_and_the_good_ones_used():
    geo, logs = geometry()
    geo.offer_camera_info(INFO)
    bad = StaticTransform('base_link', 'x', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    geo.offer_transforms([bad, *TF])
    assert geo.camera.position == pytest.approx((0.06, 0.025, 0.12))
    assert geo.status().refused_transforms == 1
    assert ("transform on /tf_static refused (1 so far): transform 'base_link' -> 'x' has "
            'rotation (0.0, 0.0, 0.0, 0.0), not a unit quaternion (|q|^2 = 0)') in logs


def test_camera_geometry_parameters_ignores_what_is_published():
    geo, logs = geometry(use_topics=False)
    assert not geo.offer_camera_info(INFO)
    geo.offer_transforms(TF)
    geo.note_packet_frame(OPTICAL)
    assert geo.camera == PARAMS and geo.take_change() is None and not logs
    assert geo.status().intrinsics.startswith('parameters: ')


# -- the engine: its tracker follows the published camera ------------------------------
WINDOW_S = 0.02
THROW = ((3.0, 0.2, 0.4), (-6.0, -0.3, 2.0))  # 0.5 s to the drone's plane








def throw_seen_by(cam: CameraModel):
    """The detections of THROW as camera ``cam`` sees it (a detector on its pixels)."""
    def script(call):
        p = fly(*THROW, (call + 0.5) * WINDOW_S)
        po = cam.rotation().T @ (p - np.asarray(cam.position))
        u, v = cam.fx * po[0] / po[2] + cam.cx, cam.fy * po[1] / po[2] + cam.cy
        r = 0.5 * (cam.fx + cam.fy) * 0.075 / po[2]
        if 0 < r < 40 and r < u < cam.width - r and r < v < cam.height - r:
            return (0.95, u, v, r, 0.5, 0.5, 0.2)
        return (0.1, 100.0, 100.0, 5.0, 1.0, 1.0, 1.0)
    return script


def run_engine(camera_geometry: str):
    cfg = PredictorConfig(model='scripted', max_window_wait_ms=1000.0, refine_events=False,
                          camera_geometry=camera_geometry).validate()
    estimates, logs = [], []
    engine = Engine(cfg, ScriptedDetector(throw_seen_by(PUBLISHED)), lambda p: None,
                    lambda: 0, log=logs.append, publish_estimate=estimates.append)
    # as the node's executor hands them over, before the first packet
    engine.offer_transforms(TF)
    engine.offer_camera_info(INFO)
    for stamp, seq, payload, _ in evt3_packets(0.5, 1e5, T0):
        engine.offer_packet(packet_bytes(stamp, seq, payload))
        engine.step()
    return engine, estimates, logs


def test_the_engine_tracks_through_the_published_camera():
    """The detector sees the throw through the published camera: with camera_geometry
    auto the tracker converges on the true crossing; with parameters (the camera a 10 cm
    lower, fx 228.5: the same pixels read as another ball) it is far off."""
    _, yc, zc = true_crossing(*THROW)
    engine, estimates, logs = run_engine('auto')
    assert engine.tracker.camera.fx == 300.0
    assert engine.tracker.camera.position == pytest.approx((0.06, 0.025, 0.12))
    late = [e for e in estimates if e.state == 'tracking' and e.updates >= 8]
    assert len(late) >= 3
    for e in late:
        assert abs(e.y - yc) < 0.01 and abs(e.z - zc) < 0.01, e
    assert [line for line in logs if line.startswith('camera geometry')] == [
        f'camera geometry 1: intrinsics from camera_info {TOPIC} (320x320, fx 300.00, fy '
        f'300.00, cx 159.50, cy 159.50 px), mounting from tf_static base_link -> {OPTICAL} '
        '(at (0.060, 0.025, 0.120) m, rpy (0.00, 0.00, 0.00) deg); the track starts again']
    values = dict(diagnostics(None, engine.snapshot())[2])
    assert values['camera intrinsics'].startswith(f'camera_info {TOPIC}: 320x320, fx 300.00')
    assert values['camera mounting'] == (f'tf_static base_link -> {OPTICAL}: at (0.060, 0.025, '
                                         '0.120) m, rpy (0.00, 0.00, 0.00) deg')
    assert (values['camera geometry changes'], values['refused camera infos'],
            values['refused transforms']) == ('1', '0', '0')

    engine, estimates, _ = run_engine('parameters')
    assert engine.tracker.camera == PARAMS
    late = [e for e in estimates if e.state == 'tracking' and e.updates >= 8]
    assert late and all(math.hypot(e.y - yc, e.z - zc) > 0.05 for e in late)
    values = dict(diagnostics(None, engine.snapshot())[2])
    assert values['camera intrinsics'].startswith('parameters: 320x320, fx 228.50')
    assert values['camera mounting'].startswith('parameters: at (0.060, 0.025, 0.020) m')
    assert values['camera geometry changes'] == '0'


def test_a_change_mid_throw_starts_the_track_again():
    """A geometry published while a track runs: the next window starts a new track (one
    detection in), counted as a tracker reset; refused CameraInfos warn while they rise."""
    cfg = PredictorConfig(model='scripted', max_window_wait_ms=1000.0,
                          refine_events=False).validate()
    estimates = []
    engine = Engine(cfg, ScriptedDetector(throw_seen_by(PARAMS)), lambda p: None, lambda: 0,
                    publish_estimate=estimates.append)
    packets = list(evt3_packets(0.3, 1e5, T0))
    for stamp, seq, payload, _ in packets[:150]:
        engine.offer_packet(packet_bytes(stamp, seq, payload))
        engine.step()
    before = len(estimates)
    assert estimates[-1].state == 'tracking' and estimates[-1].updates > 3
    snap = engine.snapshot()
    engine.offer_camera_info(INFO)
    engine.offer_camera_info(CameraInfoFields(OPTICAL, 640, 480, K300))
    for stamp, seq, payload, _ in packets[150:]:
        engine.offer_packet(packet_bytes(stamp, seq, payload))
        engine.step()
    assert estimates[before].updates == 1 and engine.tracker.camera.fx == 300.0
    assert engine.tracker.stats.resets == 1
    level, message, values = diagnostics(snap, engine.snapshot())
    assert level == 1 and 'refused camera infos (+1)' in message
    got = dict(values)
    assert got['refused camera infos'] == '1' and got['camera geometry changes'] == '1'


# -- the camera the detector was trained on ------------------------------------------------
TRAINED = (228.50368107873834, 228.50368107873834, 159.5, 159.5)  # the shipped detectors'


def test_a_camera_other_than_the_detectors_training_one_is_said_by_name():
    geo, logs = geometry(trained=TRAINED)
    assert not logs and geo.status().off_training == ''  # the parameters are that camera
    assert geo.status().trained == 'fx 228.50, fy 228.50, cx 159.50, cy 159.50 px'
    assert geo.offer_camera_info(INFO)  # fx 300: used (the tracker needs the true one), said
    off = 'fx 300.00 px, trained 228.50 (+31%); fy 300.00 px, trained 228.50 (+31%)'
    assert geo.status().off_training == off
    assert logs[-1] == ('the event camera differs from the one the detector was trained on: '
                        f'{off} (detections may be worse)')
    n = len(logs)
    geo.offer_camera_info(INFO)  # repeated at 1 Hz: said once
    assert len(logs) == n
    # within the tolerances (2 % of fx, 2 px of the centre): nothing said
    near = CameraInfoFields(OPTICAL, 320, 320, (232.0, 0.0, 161.0, 0.0, 232.0, 158.0,
                                                0.0, 0.0, 1.0), (0.0,) * 5, 'plumb_bob')
    assert geo.offer_camera_info(near) and geo.status().off_training == ''
    moved = CameraInfoFields(OPTICAL, 320, 320, (228.5, 0.0, 165.0, 0.0, 228.5, 159.5,
                                                 0.0, 0.0, 1.0), (0.0,) * 5, 'plumb_bob')
    assert geo.offer_camera_info(moved)
    assert geo.status().off_training == 'cx 165.00 px, trained 159.50'


def test_the_parameters_off_the_training_camera_are_said_at_start():
    logs: list[str] = []
    CameraGeometry(PUBLISHED, 'base_link', log=logs.append, trained=TRAINED)
    assert logs == ['the event camera differs from the one the detector was trained on: fx '
                    '300.00 px, trained 228.50 (+31%); fy 300.00 px, trained 228.50 (+31%) '
                    '(detections may be worse)']


def test_the_diagnostics_warn_while_the_camera_is_not_the_trained_one():
    engine = Engine(PredictorConfig(model='track-evs').validate(),
                    ScriptedDetector(lambda _k: [0.0] * 7, event_camera=json.dumps(
                        dict(zip(('fx', 'fy', 'cx', 'cy'), TRAINED)))), lambda _p: None,
                    lambda: 0,
                    log=lambda _m: None)
    from eva_ros.runtime.diagnostics import statuses

    geo = next(s for s in statuses(None, engine.snapshot()) if s.concern == 'camera geometry')
    assert geo.level == 0
    assert dict(geo.values)['detector trained on'] == ('fx 228.50, fy 228.50, cx 159.50, '
                                                       'cy 159.50 px')
    engine.offer_camera_info(INFO)
    geo = next(s for s in statuses(None, engine.snapshot()) if s.concern == 'camera geometry')
    assert geo.level == 1 and geo.message.startswith(
        "camera differs from the detector's training: fx 300.00 px, trained 228.50")
