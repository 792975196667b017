"""The predictor's engine with a ball detector and the tracker, without ROS: one estimate
per window, predictions only while there is a track, resets on stream restarts, the
camera parameters, the tracker's diagnostics.

The flights are the tracker's physics (gravity and drag of the simulator's ball),
integrated in time with small RK4 steps (ball_helpers), and projected with the camera
model; the crossing of the drone's plane is found on that flight, not by the code under
test.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from ball_helpers import fly, packet_bytes, true_crossing
from detector_helpers import ScriptedDetector, raw_outputs, tiny_detector
from ros_helpers import event_packet, evt3_packets

from eva_ros.bag.types import typestore
from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.runtime.diagnostics import diagnostics
from eva_ros.runtime.engine import (
    TRACKER_SUFFIX,
    Engine,
    PredictorConfig,
    load_model,
    resolve_model,
)
from eva_ros.track import CameraModel

T0 = 1_700_000_000 * 10**9
PACKET = 'event_camera_msgs/msg/EventPacket'
WINDOW_S = 0.02
CAM = CameraModel()
THROW = ((3.0, 0.2, 0.1), (-6.0, -0.3, 2.0))  # 0.5 s to the drone's plane
SLOW = ((4.0, 0.1, 0.0), (-4.0, 0.0, 2.0))  # ~1.1 s, in view for the first 0.6 s








def project(p):
    """(u, v, r) px of a ball at p (base_link, m) by the default camera."""
    po = CAM.rotation().T @ (p - np.asarray(CAM.position))
    return CAM.fx * po[0] / po[2] + CAM.cx, CAM.fy * po[1] / po[2] + CAM.cy, \
        CAM.fx * 0.075 / po[2]


def throw_script(throw, start_window=0):
    """Detections of ``throw`` released at the start of window ``start_window``: the
    call-th window (its middle at (call + 1/2) * 20 ms) sees the ball when it is whole
    in the image; before the release, and out of view, p = 0.1 (no detection)."""
    def script(call):
        t = (call + 0.5) * WINDOW_S - start_window * WINDOW_S
        if t >= 0:
            u, v, r = project(fly(*throw, t))
            if 0 < r < 40 and r < u < CAM.width - r and r < v < CAM.height - r:
                return (0.95, u, v, r, 0.5, 0.5, 0.2)
        return (0.1, 100.0, 100.0, 5.0, 1.0, 1.0, 1.0)
    return script


def engine_for(model, **kw):
    kw.setdefault('max_window_wait_ms', 1000.0)  # windows close by data only
    kw.setdefault('refine_events', False)  # the scripted detections as they are given
    # the scripts start at the release: free flight from the first detection (the hand
    # model's own test below)
    kw.setdefault('hand_prior', 0.0)
    cfg = PredictorConfig(model='scripted', **kw).validate()
    preds, estimates, logs = [], [], []
    engine = Engine(cfg, model, preds.append, lambda: 0, log=logs.append,
                    publish_estimate=estimates.append)
    return engine, preds, estimates, logs


def feed(engine, packets):
    for stamp, seq, payload, _ in packets:
        engine.offer_packet(packet_bytes(stamp, seq, payload))
        engine.step()


# -- a throw seen by a detector --------------------------------------------------------
def test_one_estimate_per_window_predictions_only_with_a_track():
    detector = ScriptedDetector(throw_script(THROW, start_window=5))
    engine, preds, estimates, _ = engine_for(detector)
    feed(engine, evt3_packets(0.8, 1e5, T0))
    n = engine.counters.windows
    assert n >= 38 and engine.counters.dropped_windows == 0 and detector.calls == n
    # one estimate per window, in window order, stamped at the window's end
    assert [e.window_index for e in estimates] == list(range(n))
    assert all(abs(e.stamp_ns - (T0 + e.t_end_us * 1000)) < 1000 for e in estimates)
    states = [e.state for e in estimates]
    # no detection before the throw: no ball, every value NaN, no prediction
    assert states[:5] == ['no_ball'] * 5
    for e in estimates[:5]:
        assert math.isnan(e.y) and math.isnan(e.z) and math.isnan(e.ttc)
        assert math.isnan(e.ttc_std) and all(math.isnan(c) for c in e.cov_yz)
        assert (e.updates, e.windows_since_update) == (0, 0)
    assert states[5] == 'tracking' and estimates[5].updates == 1
    # the ball leaves the view before it reaches the drone: the track coasts on
    assert 'coasting' in states
    first_coast = states.index('coasting')
    assert set(states[5:first_coast]) == {'tracking'}
    coasting = [e for e in estimates if e.state == 'coasting']
    assert [e.windows_since_update for e in coasting[:3]] == [1, 2, 3]
    # a prediction for exactly the windows with a track, with the tracker's values
    tracked = {e.stamp_ns: e for e in estimates if e.state != 'no_ball'}
    assert sorted(p.stamp_ns for p in preds) == sorted(tracked)
    for p in preds:
        e = tracked[p.stamp_ns]
        assert (p.y, p.z, p.ttc) == (e.y, e.z, e.ttc)
    assert engine.counters.predictions == len(preds)
    assert engine.counters.estimates == n
    assert engine.counters.coasting_windows == len(coasting)


def test_in_hand_estimates_get_no_prediction():
    """With the hand model (the default hand_prior): the first windows of a track are
    'in_hand' (the tracker cannot yet tell the throw from a wind-up), estimated but not
    predicted; then tracking, with predictions, as without it."""
    detector = ScriptedDetector(throw_script(THROW, start_window=5))
    engine, preds, estimates, _ = engine_for(detector, hand_prior=0.8)
    feed(engine, evt3_packets(0.8, 1e5, T0))
    states = [e.state for e in estimates]
    assert states[:5] == ['no_ball'] * 5 and states[5] == 'in_hand'
    held = [e for e in estimates if e.state == 'in_hand']
    assert all(math.isnan(e.y) and math.isnan(e.ttc) and e.updates >= 1 for e in held)
    assert 'tracking' in states and states.index('tracking') < 5 + 10
    predicted = {e.stamp_ns for e in estimates if e.state in ('tracking', 'coasting')}
    assert sorted(p.stamp_ns for p in preds) == sorted(predicted)
    assert not predicted & {e.stamp_ns for e in held}
    assert engine.counters.coasting_windows == states.count('coasting')
    assert engine.counters.in_hand_windows == len(held)
    values = dict(diagnostics(None, engine.snapshot())[2])
    assert values['in-hand windows'] == str(len(held)) and len(held) >= 1


def test_estimates_converge_to_the_crossing_with_ttc_from_the_window_end():
    """The wiring's units and times: detections at the window's middle, TTC counted
    from its end (the stamp): a 10 ms slip would show as 10 ms of TTC error."""
    detector = ScriptedDetector(throw_script(THROW, start_window=5))
    engine, _, estimates, _ = engine_for(detector)
    feed(engine, evt3_packets(0.8, 1e5, T0))
    tc, yc, zc = true_crossing(*THROW)
    release_s = 5 * WINDOW_S
    checked = 0
    for e in estimates:
        if e.state == 'tracking' and e.updates >= 8:
            ttc_true = release_s + tc - e.t_end_us * 1e-6
            assert abs(e.y - yc) < 0.01 and abs(e.z - zc) < 0.01, e
            assert abs(e.ttc - ttc_true) < 0.003, (e.ttc, ttc_true)
            # (the reported SD: the filter's times output_sigma_scale, 1.2 for TTC)
            assert 0 < e.ttc_std < 0.1 and e.cov_yz[0] > 0 and e.cov_yz[3] > 0
            assert e.cov_yz[1] == e.cov_yz[2]
            checked += 1
    assert checked >= 5
    # coasting to the crossing: the tracker's default (0.2 s) would have dropped it
    last = [e for e in estimates if e.state == 'coasting'][-1]
    assert last.ttc < 0.05


def test_a_seq_restart_resets_the_tracker():
    """Seq back (a restarted driver), sensor time and stamps going on: the input side
    restarts the stream and the first window after it starts a new track."""
    detector = ScriptedDetector(throw_script(SLOW))
    engine, _, estimates, _ = engine_for(detector)
    packets = list(evt3_packets(0.6, 1e5, T0))
    feed(engine, packets[:300])
    before = len(estimates)
    assert estimates[-1].state == 'tracking' and estimates[-1].updates > 10
    feed(engine, [(s, q - 300, p, n) for s, q, p, n in packets[300:]])
    assert engine.input.stats.restarts == 1
    after = estimates[before]
    assert after.state == 'tracking' and after.updates == 1  # a new track
    stats = engine.tracker.stats
    assert (stats.resets, stats.restarts, stats.tracks) == (1, 0, 2)
    assert estimates[-1].updates == len(estimates) - before


def test_sensor_time_going_back_resets_the_tracker():
    """A loop of sensor time (seq and stamps going on): the window grid starts again,
    and so does the track, counted as the engine's reset."""
    detector = ScriptedDetector(throw_script(SLOW))
    engine, _, estimates, _ = engine_for(detector)
    first = list(evt3_packets(0.3, 1e5, T0))
    feed(engine, first)
    before = len(estimates)
    again = [(s + 300_000_000, q + 300, p, n) for s, q, p, n in evt3_packets(0.3, 1e5, T0)]
    feed(engine, again)
    assert engine.input.stats.restarts == 0 and engine.input.window_stats.time_resets == 1
    idx = [e.window_index for e in estimates]
    back = next(i for i in range(1, len(idx)) if idx[i] <= idx[i - 1])
    assert back >= before  # the old stream's last window first, then the new grid
    assert estimates[back].updates == 1 and estimates[back - 1].updates > 5
    stats = engine.tracker.stats
    assert (stats.resets, stats.restarts) == (1, 0)


def test_a_sensor_other_than_the_camera_is_said_once():
    detector = ScriptedDetector(lambda call: (0.1, 100.0, 100.0, 5.0, 1.0, 1.0, 1.0))
    engine, _, estimates, logs = engine_for(detector)
    store = typestore()
    for stamp, seq, payload, _ in evt3_packets(0.2, 1e5, T0, width=640, height=480):
        msg = event_packet(stamp, seq, payload, width=640, height=480)
        engine.offer_packet(bytes(store.serialize_cdr(msg, PACKET)))
        engine.step()
    assert len(estimates) >= 8
    said = [line for line in logs if 'event sensor is 640x480' in line]
    assert said == ["event sensor is 640x480, the tracker's camera and detector 320x320: "
                    'its detections are meaningless']


def test_threshold_and_sigma_scale():
    """p below detect_threshold is no detection; the sigmas reach the tracker scaled."""
    detector = ScriptedDetector(lambda call: (0.6, 159.5, 159.5, 10.0, 1.0, 1.0, 0.5))
    engine, preds, estimates, _ = engine_for(detector, detect_threshold=0.7)
    feed(engine, evt3_packets(0.2, 1e5, T0))
    assert estimates and {e.state for e in estimates} == {'no_ball'} and not preds
    assert engine.tracker.stats.detections == 0

    def first_cov(scale):
        det = ScriptedDetector(lambda call: (0.9, 159.5, 159.5, 10.0, 1.0, 1.0, 0.5))
        eng, _, est, _ = engine_for(det, detect_sigma_scale=scale, aim_std_m=0.0)
        feed(eng, evt3_packets(0.03, 1e5, T0))
        return np.array(est[0].cov_yz)

    # a new track's position covariance is the detection's, through the projection:
    # larger sigmas, a larger variance of the collision point (without the aim, which
    # would take its part in the first estimate)
    small, large = first_cov(1.0), first_cov(2.0)
    assert large[0] > small[0] and large[3] > small[3]


def test_tracker_counters_in_the_diagnostics():
    detector = ScriptedDetector(throw_script(THROW, start_window=5))
    engine, _, _, _ = engine_for(detector)
    feed(engine, evt3_packets(0.8, 1e5, T0))
    snap = engine.snapshot()
    level, message, values = diagnostics(None, snap)
    v = dict(values)
    assert v['model'] == snap.model == 'evs-detect-50Hz' + TRACKER_SUFFIX
    assert v['tracks'] == '1' and int(v['track updates']) >= 10
    assert v['rejected detections'] == '0'
    assert int(v['coasting windows']) == engine.counters.coasting_windows > 0
    assert v['in-hand windows'] == '0'  # hand_prior 0 here (engine_for)
    assert int(v['detections']) == engine.tracker.stats.detections
    assert v['track resets'] == '0' and 'estimates/s' in v
    # the nominal rate is that of the estimates (predictions only come with a track)
    later = dataclasses.replace(engine.snapshot(), mono_ns=snap.mono_ns + 10**9,
                                last_packet_mono_ns=snap.mono_ns + 10**9)
    _, message, _ = diagnostics(snap, later)
    assert message.startswith('0.0 estimates/s, below 50')


# -- a detector file: the backend's 7 outputs, the camera parameters ------------------
@pytest.fixture(scope='module')
def detectors(tmp_path_factory):
    folder = tmp_path_factory.mktemp('detectors')
    seen = raw_outputs(0.9, 170.0, 150.0, 12.0, 0.5, 0.5, 0.2)
    unseen = raw_outputs(0.2, 170.0, 150.0, 12.0, 0.5, 0.5, 0.2)
    return {'seen': tiny_detector(folder, raw=seen, name='seen'),
            'unseen': tiny_detector(folder, raw=unseen, name='unseen'),
            'fusion': tiny_detector(folder, 'fusion', raw=seen, name='fusion_det')}


@pytest.mark.parametrize('suffix', ['.onnx', '.pt'])
def test_a_detector_file_runs_the_tracker(detectors, suffix):
    # one runtime at f32: under auto a timing probe may pick OpenVINO at bf16 (within its
    # 1e-2 of f32), and the outputs below are checked to 1e-5
    cfg = PredictorConfig(model=str(detectors['seen'].with_suffix(suffix)), backend='onnxruntime',
                          max_window_wait_ms=1000.0).validate()
    model = load_model(cfg)
    out = model.predict(events=np.zeros((1, 80, 80), np.float32))
    np.testing.assert_allclose(out, (0.9, 170.0, 150.0, 12.0, 0.5, 0.5, 0.2), rtol=1e-5)
    preds, estimates = [], []
    engine = Engine(cfg, model, preds.append, lambda: 0, publish_estimate=estimates.append)
    assert engine.warm_up() > 0 and engine.tracker is not None
    feed(engine, evt3_packets(0.3, 1e5, T0))
    assert len(estimates) == engine.counters.windows >= 13
    # the same detection every window: a ball at rest, as in the thrower's hand
    assert estimates[0].state == 'in_hand' and estimates[0].updates == 1
    assert {p.stamp_ns for p in preds} <= {e.stamp_ns for e in estimates}


def test_the_warm_up_compiles_the_refinement(detectors, tmp_path):
    """The first refinement compiles (or loads) its numba kernel, holding the GIL: the
    warm-up does it, so that it does not stall the first window with a ball (a fresh
    clone's first `make demo`). In a process of its own: a kernel this one already ran
    would pass without the warm-up."""
    import subprocess
    import sys

    script = tmp_path / 'warm.py'
    script.write_text(f"""
from eva_ros.runtime.engine import Engine, PredictorConfig, load_model
from eva_ros.track import refine
cfg = PredictorConfig(model={str(detectors['seen'].with_suffix('.onnx'))!r}).validate()
engine = Engine(cfg, load_model(cfg), lambda p: None, lambda: 0)
assert not refine._cloud.signatures
engine.warm_up()
print(len(refine._cloud.signatures))
""")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[-1]) >= 1


def test_an_unseen_ball_gives_no_ball_estimates_and_no_predictions(detectors):
    cfg = PredictorConfig(model=str(detectors['unseen'].with_suffix('.onnx')),
                          max_window_wait_ms=1000.0).validate()
    preds, estimates = [], []
    engine = Engine(cfg, load_model(cfg), preds.append, lambda: 0,
                    publish_estimate=estimates.append)
    feed(engine, evt3_packets(0.3, 1e5, T0))
    assert len(estimates) == engine.counters.windows >= 13 and not preds
    assert all(e.state == 'no_ball' and math.isnan(e.y) for e in estimates)


def test_camera_parameters_reach_the_tracker_and_are_checked(detectors):
    model = str(detectors['seen'].with_suffix('.onnx'))
    cfg = PredictorConfig(model=model, camera_fx=300.0, camera_fy=310.0, camera_cx=150.0,
                          camera_cy=170.0, camera_x=0.1, camera_y=-0.02, camera_z=0.03,
                          max_coast_s=0.5).validate()
    engine = Engine(cfg, load_model(cfg), lambda p: None, lambda: 0)
    cam = engine.tracker.camera
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.position) == (300.0, 310.0, 150.0, 170.0,
                                                              (0.1, -0.02, 0.03))
    assert (cam.width, cam.height, cam.rpy) == (320, 320, (0.0, 0.0, 0.0))
    assert engine.tracker.config.max_coast_s == 0.5
    # the defaults are the simulator's camera, and a coast long enough for the last
    # ~0.35 s of a flight the camera does not see
    default = PredictorConfig(model=model).validate()
    assert default.camera() == CameraModel() and default.max_coast_s == 1.0
    # the detector's pixels are those of the sensor it was trained on
    other = PredictorConfig(model=model, camera_width=640, camera_height=480).validate()
    with pytest.raises(ModelLoadError, match=r'model evs-detect-50Hz detects the ball on a '
                                             r'320x320 event sensor, camera_width x '
                                             r'camera_height is 640x480'):
        Engine(other, load_model(other), lambda p: None, lambda: 0)


def test_camera_parameter_errors_name_the_value():
    with pytest.raises(ConfigError, match=r'camera_cx 400 px is outside the sensor '
                                          r'\[-0.5, 319.5\]'):
        PredictorConfig(camera_cx=400.0).validate()
    with pytest.raises(ConfigError, match=r'detect_threshold must be in \[0, 1\], got 1.5'):
        PredictorConfig(detect_threshold=1.5).validate()
    with pytest.raises(ConfigError, match=r'max_coast_s must be in \[0.02, 10\] s, got 0.0'):
        PredictorConfig(max_coast_s=0.0).validate()


def test_a_collision_predictor_has_no_tracker(tmp_path):
    from ros_helpers import tiny_model

    cfg = PredictorConfig(model=str(tiny_model(tmp_path).with_suffix('.onnx')),
                          max_window_wait_ms=1000.0).validate()
    preds, estimates = [], []
    engine = Engine(cfg, load_model(cfg), preds.append, lambda: 0,
                    publish_estimate=estimates.append)
    feed(engine, evt3_packets(0.2, 1e5, T0))
    assert engine.tracker is None and engine.model_name == 'evs-50Hz'
    assert preds and not estimates
    assert 'tracks' not in dict(diagnostics(None, engine.snapshot())[2])


# -- shipped names ----------------------------------------------------------------------
def test_shipped_tracker_names(detectors, tmp_path, monkeypatch):
    import eva_ros.runtime.engine as engine_module

    shipped = tmp_path / 'eva_ros' / 'models' / 'shipped'
    shipped.mkdir(parents=True)
    monkeypatch.setattr(engine_module, '__file__',
                        str(tmp_path / 'eva_ros' / 'runtime' / 'engine.py'))
    with pytest.raises(ModelLoadError, match=r"shipped model 'track-evs' is not installed "
                                             r'\(none of evs_det.int8.onnx, evs_det.onnx, '
                                             r'evs_det.pt in'):
        resolve_model('track-evs')
    (shipped / 'evs_det.pt').write_bytes(detectors['seen'].read_bytes())
    assert resolve_model('track-evs') == shipped / 'evs_det.pt'
    (shipped / 'evs_det.onnx').write_bytes(detectors['seen'].with_suffix('.onnx').read_bytes())
    assert resolve_model('track-evs') == shipped / 'evs_det.onnx'
    (shipped / 'evs_det.int8.onnx').write_bytes(b'')
    assert resolve_model('track-evs') == shipped / 'evs_det.int8.onnx'
    (shipped / 'evs_det.int8.onnx').unlink()
    model = load_model(PredictorConfig(model='track-evs').validate())
    assert model.config.task == 'detect' and model.config.modality == 'evs'
    # a shipped tracker name must hold a detector of its modality
    (shipped / 'fusion_det.onnx').write_bytes(detectors['seen'].with_suffix('.onnx')
                                              .read_bytes())
    with pytest.raises(ModelLoadError, match="has modality='evs', expected 'fusion'"):
        load_model(PredictorConfig(model='track-fusion').validate())
    (shipped / 'fusion_det.onnx').write_bytes(detectors['fusion'].with_suffix('.onnx')
                                              .read_bytes())
    assert load_model(PredictorConfig(model='track-fusion').validate()).config.uses_rgb


# -- the refinement on the window's own events ----------------------------------------
def ball_packets(throw, windows, start_window=2, n_per_window=4000, packet_us=1000):
    """EVT3 packets of a ball flying ``throw`` from the start of window ``start_window``:
    per window, the events of its disc (track_helpers.ball_events) at the flight's image
    at the window's middle; and the true (u, v, r) per window (None out of view)."""
    from ball_helpers import ball_events

    from eva_ros.events import EVENT_DTYPE
    from eva_ros.stream.evt3 import Evt3Encoder

    enc, truth, parts = Evt3Encoder(), [], []
    for k in range(windows):
        t = (k + 0.5 - start_window) * WINDOW_S
        seen = None
        if t >= 0:
            u, v, r = project(fly(*throw, t))
            u1, v1, _ = project(fly(*throw, t + 0.5 * WINDOW_S))
            u0, v0, _ = project(fly(*throw, t - 0.5 * WINDOW_S))
            if 3 * r < u < CAM.width - 3 * r and 3 * r < v < CAM.height - 3 * r:
                seen = (u, v, r)
                parts.append(ball_events((u, v), (u1 - u0, v1 - v0), r, k * 20_000,
                                         (k + 1) * 20_000, n_per_window, seed=k))
        truth.append(seen)
        # a few events far away so that every window closes
        far = np.zeros(2, EVENT_DTYPE)
        far['t'] = (k * 20_000 + 10, k * 20_000 + 19_990)
        far['x'], far['y'] = 2, 317
        parts.append(far)
    ev = np.concatenate(parts)
    ev = ev[np.argsort(ev['t'], kind='stable')]
    out, t = [], ev['t']
    for seq, lo in enumerate(range(0, windows * 20_000, packet_us)):
        part = ev[np.searchsorted(t, lo):np.searchsorted(t, lo + packet_us)]
        out.append((T0 + lo * 1000, seq, enc.encode(part), len(part)))
    return out, truth


@pytest.mark.parametrize('refine', [True, False])
def test_detections_are_refined_on_the_windows_events(refine):
    packets, truth = ball_packets(THROW, 12)
    first = next(k for k, s in enumerate(truth) if s is not None)

    def script(call):  # the detector 6 px off and its radius a third small
        s = truth[call] if call < len(truth) else None
        if s is None:
            return (0.1, 100.0, 100.0, 5.0, 1.0, 1.0, 1.0)
        return (0.95, s[0] + 6.0, s[1] - 3.0, s[2] * 0.67, 4.0, 4.0, 2.0)

    # (without the aim: its update also moves a new track's position, by a fraction of
    # the detection's SD)
    engine, _, estimates, _ = engine_for(ScriptedDetector(script), refine_events=refine,
                                         aim_std_m=0.0)
    feed(engine, packets[:(first + 1) * 20 + 1])  # up to the first window with the ball
    assert estimates[first].state == 'tracking' and estimates[first].updates == 1
    # the new track's position projects to the detection it started from
    u, v, r = project(engine.tracker.mean[:3])
    tu, tv, tr = truth[first]
    if refine:  # the ball's own events: within a pixel, radius within 8 %
        assert np.hypot(u - tu, v - tv) < 1.0 and abs(r - tr) / tr < 0.08
    else:
        assert np.hypot(u - tu - 6.0, v - tv + 3.0) < 0.1 and r == pytest.approx(0.67 * tr)
    assert engine.input.params.keep_events is refine


def test_a_detection_without_events_near_it_is_not_used():
    packets, truth = ball_packets(THROW, 10)
    engine, _, estimates, _ = engine_for(
        ScriptedDetector(lambda call: (0.95, 250.0, 60.0, 8.0, 2.0, 2.0, 1.0)),
        refine_events=True)
    feed(engine, packets)
    # nothing of the ball at (250, 60): every detection refused by the refinement
    assert engine.counters.unrefined == engine.counters.windows > 0
    assert all(e.state == 'no_ball' for e in estimates)
    values = dict(diagnostics(None, engine.snapshot())[2])
    assert values['detections not refined'] == str(engine.counters.windows)


def test_the_debug_view_is_the_latest_window_and_only_when_asked():
    """publish_debug_image: the engine keeps the latest window's frame, the detection
    given to the tracker and the prediction, taken once; off, it keeps nothing."""
    detector = ScriptedDetector(throw_script(THROW, start_window=5))
    engine, preds, estimates, _ = engine_for(detector, publish_debug_image=True)
    feed(engine, evt3_packets(0.3, 1e5, T0))
    view = engine.take_debug_view()
    assert view is not None and engine.take_debug_view() is None  # at most one per window
    last = estimates[-1]
    assert view.stamp_ns == last.stamp_ns and view.frame.shape == (80, 80)
    assert view.rgb is None  # an events-only detector
    assert view.frame_id == 'event_camera'  # the packets' (ros_helpers.event_packet)
    u, v, r = project(fly(*THROW, (last.window_index + 0.5) * WINDOW_S - 5 * WINDOW_S))
    assert view.ball == pytest.approx((u, v, r)) and view.sensor_size == (CAM.width,
                                                                          CAM.height)
    assert preds[-1].stamp_ns == last.stamp_ns
    assert view.collision == (preds[-1].y, preds[-1].z, preds[-1].ttc)
    assert view.render().shape == (320, 320, 3)

    engine, *_ = engine_for(ScriptedDetector(throw_script(THROW, 5)))
    feed(engine, evt3_packets(0.3, 1e5, T0))
    assert engine.counters.windows > 10 and engine.take_debug_view() is None
