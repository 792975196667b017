"""replayer -> predictor -> probe, three processes over DDS: the node gives the offline
numbers, and bad input (garbage, unknown encodings, no images, a killed and restarted
replayer, a looping bag) never stops it; diagnostics say what happened."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import (
    ROOT,
    SENSOR_TOPICS,
    bag_windows,
    diag_messages,
    diag_values,
    event_packet,
    evt3_packets,
    fresh_diag_values,
    output_qos,
    probe,
    spawn,
    stamp_ns,
    subscribe_outputs,
    write_bag,
)

__all__ = ['probe', 'spawn']

T0 = 1_700_000_000 * 10**9
BUNDLED = ROOT / 'bags' / 'throw_000'
EVENTS = '/event_camera/events'


@pytest.fixture(scope='module')
def models():
    """The shipped (trained) models, which the package carries: outputs that vary with
    the input make the node-vs-offline comparison meaningful. Missing, these tests fail
    (an untrained stand-in would pass them on outputs that hardly vary)."""
    from eva_ros.errors import ModelLoadError
    from eva_ros.runtime.engine import resolve_model

    try:
        return {m: resolve_model(m) for m in ('evs', 'fusion')}
    except ModelLoadError as exc:
        pytest.fail(f'the shipped models are part of the package: {exc}')


def offline_predictions(bag_path: Path, model_path: Path) -> dict[int, tuple]:
    """The offline path (as the dataset builder and the evaluation): the bag's messages
    in order through EventInput, the model on every window; {stamp ns: (y, z, ttc)}."""
    from eva_ros.runtime.engine import PredictorConfig, input_configs, load_model
    from eva_ros.stream.input import EventInput, InputParams

    cfg = PredictorConfig(model=str(model_path), backend='onnxruntime').validate()
    model = load_model(cfg)
    event_cfg, image_cfg = input_configs(model.config)
    inp = EventInput(event_cfg, image_cfg, InputParams(
        use_images=model.config.uses_rgb, max_image_age_ns=round(cfg.max_image_age_ms * 1e6)))
    windows = bag_windows(bag_path, inp, EVENTS)
    return {w.stamp_ns: model.predict(events=w.frame, rgb=w.rgb) for w in windows}


def play(spawn, bag, *args, name='replayer'):
    return spawn('eva_ros.nodes.replayer', str(bag), '--wait-for', EVENTS, *args, name=name)


def test_node_gives_the_offline_numbers(tmp_path, spawn, probe, models):
    """Same windows, same model: the predictor's outputs equal the offline path's, on a
    bundled recording (the repository carries it: no synthetic stand-in)."""
    bag = BUNDLED
    assert (bag / 'metadata.yaml').is_file(), f'the bundled bag {bag} is missing'
    offline = offline_predictions(bag, models['evs'])
    subscribe_outputs(probe)
    # windows close by their next packet only (as offline): a packet held up by a host
    # stall must not find its window already closed by the clock (that path: test_pipeline's
    # quiet-scene test and test_predictor's 50 Hz node test)
    # the backend the offline path uses (auto may pick another, within its tolerance only)
    spawn('eva_ros.nodes.predictor', '--model', str(models['evs']), '--backend', 'onnxruntime',
          '--max-window-wait-ms', '500', name='predictor')
    probe.wait_for_publisher('/predictor/collision_point', timeout=30)
    assert play(spawn, bag).wait(timeout=60) == 0
    # the last window: offline, flush() closes it; live, the stream stops with the bag and
    # the window may or may not close before the stream timeout ends the stream (by design)
    comparable = len(offline) - 1
    probe.wait_for_count('/predictor/time_to_collision', int(0.9 * comparable), timeout=10)
    points = {stamp_ns(m): m for _, m in probe.messages('/predictor/collision_point')}
    ttcs = {stamp_ns(m): m for _, m in probe.messages('/predictor/time_to_collision')}
    # Pair windows by stamp within 1 ms (they are 20 ms apart): a stamp is sensor time +
    # the clock offset estimate at the moment the window closed, which may differ by a
    # few us between a window closed by the next packet (offline) and by the clock (live).
    live = np.array(sorted(points), dtype=np.int64)
    pairs = []
    for s in sorted(offline):
        i = int(np.argmin(np.abs(live - s)))
        if abs(int(live[i]) - s) < 1_000_000:
            pairs.append((s, int(live[i])))
    assert len(pairs) >= 0.9 * comparable, (len(pairs), len(offline), len(points))
    same = 0
    for s, n in pairs:
        y, z, ttc = offline[s]
        t = ttcs[n]
        node_ttc = (t.time_ref.sec * 10**9 + t.time_ref.nanosec - n) * 1e-9
        got = np.array([points[n].point.y, points[n].point.z, node_ttc])
        same += bool(np.allclose(got, [y, z, ttc], atol=2e-6))
    # a window may differ when the live stream lost a packet of it (host stalls);
    # the diagnostics count those losses
    lost = int(fresh_diag_values(probe)['lost packets'])
    print(f'{same} of {len(pairs)} windows identical to the offline path ({len(offline)} '
          f'offline, {lost} packets lost live)')
    assert same >= len(pairs) - 3 * lost - 1


def bad_input_bag(path: Path) -> Path:
    """Events only (no images), with garbage EVT3 payloads and an unknown encoding."""
    rng = np.random.default_rng(5)
    msgs = []
    for stamp, seq, payload, _ in evt3_packets(1.5, 3e5, T0):
        encoding = 'evt3'
        if seq % 100 == 30:
            payload = rng.integers(0, 256, 300, dtype=np.uint8).tobytes()  # garbage words
        elif seq % 100 == 60:
            encoding = 'evt4'
        msgs.append((EVENTS, stamp + 500_000, event_packet(stamp, seq, payload, encoding)))
    return write_bag(path, {EVENTS: SENSOR_TOPICS[EVENTS]}, msgs)


def test_bad_input_keeps_predictions_coming_and_diagnostics_say_why(tmp_path, spawn, probe,
                                                                      models):
    """A fusion model without any image topic, garbage payloads, unknown encodings and
    unreadable CDR from a second publisher: predictions at 50 Hz all along."""
    from event_camera_msgs.msg import EventPacket
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    bag = bad_input_bag(tmp_path / 'bag')
    subscribe_outputs(probe)
    junk = probe.node.create_publisher(EventPacket, EVENTS, QoSProfile(
        depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    from visualization_msgs.msg import Marker

    probe.subscribe('/predictor/marker', Marker, output_qos())
    spawn('eva_ros.nodes.predictor', '--model', str(models['fusion']), '--publish-marker',
          name='predictor')
    probe.wait_for_publisher('/predictor/collision_point', timeout=30)
    probe.wait(lambda: junk.get_subscription_count() > 0, 10, 'predictor subscribed')
    player = play(spawn, bag)
    # while it plays (the predictor's side of this second publisher may match late)
    while player.running():
        junk.publish(b'\x00\x01\x00\x00 not an EventPacket')
        time.sleep(0.05)
    assert player.wait(timeout=60) == 0
    points = probe.wait_for_count('/predictor/collision_point', 60, timeout=10)
    k = np.round((np.array([stamp_ns(m) for _, m in points]) - T0) / 20e6).astype(int)
    assert len(k) >= 0.9 * (k[-1] - k[0] + 1)  # (almost) every window predicted
    values = fresh_diag_values(probe)
    msgs = diag_messages(probe)
    print(msgs)
    assert int(values['unknown encoding packets']) >= 10
    assert int(values['unreadable messages']) >= 1
    assert int(values['missing images']) >= 0.9 * len(k)
    assert any('no images on /camera/image_raw' in m for m in msgs)
    assert any('unknown encodings' in m for m in msgs)
    # the event input WARNs while it plays (degraded, not blind) and the model never
    # fails: the bad input is the input's concern, not the model's
    concerns = [{st.name.split(': ')[1]: st.level[0] for st in m.status}
                for _, m in probe.messages('/diagnostics')]
    assert 1 in {c['event input'] for c in concerns}
    assert all(c['model'] != 2 for c in concerns), concerns
    markers = probe.messages('/predictor/marker')
    assert len(markers) >= 0.9 * len(points)
    m = markers[-1][1]
    assert m.header.frame_id == 'base_link' and m.type == Marker.SPHERE and m.scale.x == 0.15


def test_loop_kill_and_restart_of_the_replayer(tmp_path, spawn, probe, models):
    """With sim time (/clock from the replayer): a looping bag (time jumps back), the
    replayer killed (SIGKILL) mid-play and started again: the predictor follows each
    restart and predicts after it; diagnostics count the restarts."""
    bag = write_bag(tmp_path / 'bag', {EVENTS: SENSOR_TOPICS[EVENTS]},
                    [(EVENTS, s + 500_000, event_packet(s, q, p))
                     for s, q, p, _ in evt3_packets(0.6, 2e5, T0)])
    subscribe_outputs(probe)
    predictor = spawn('eva_ros.nodes.predictor', '--model', str(models['evs']), '--ros-args',
                      '-p', 'use_sim_time:=true', name='predictor')
    probe.wait_for_publisher('/predictor/collision_point', timeout=30)
    first = play(spawn, bag, '--loop', name='looping')
    topic = '/predictor/collision_point'
    # two passes of 30 windows: the stamps go back at the loop. Killed 200 ms into the
    # second pass: the restarted stream's seq then goes back by more than the input's
    # reorder window (100 packets), a restart rather than late duplicates.
    probe.wait(lambda: _passes(probe.messages(topic)) >= 2 and _last_pass(
        probe.messages(topic)) >= 10, 20, 'a second pass after the loop')
    first.stop(signal.SIGKILL)
    before = len(probe.messages(topic))
    second = play(spawn, bag, name='restarted')
    assert second.wait(timeout=30) == 0
    probe.wait(lambda: len(probe.messages(topic)) >= before + 25, 10, 'predictions after restart')
    assert _passes(probe.messages(topic)) >= 3
    # every pass, the loops' and the restarted replayer's, on the T0 + k * 20 ms grid of
    # the bag again, from its start
    stamps = np.array([stamp_ns(m) for _, m in probe.messages(topic)], dtype=np.int64)
    starts = [0, *(np.flatnonzero(np.diff(stamps) < 0) + 1)]
    for a, b in zip(starts, [*starts[1:], len(stamps)]):
        k = (stamps[a:b] - T0) / 20_000_000
        assert np.all(np.abs(k - np.round(k)) < 1e-4), k  # within 2 us of a window end
        k = np.round(k).astype(int)
        assert np.all(np.diff(k) >= 1) and 1 <= k[-1] <= 30 + 3  # + quiet windows at the end
        if a > 0:  # a pass after a loop or restart starts again at the bag's start
            assert k[0] <= 5, k
    assert predictor.running()
    probe.wait(lambda: int(diag_values(probe)['stream restarts']) >= 2, 5, 'restarts counted')
    assert diag_values(probe)['window clock'] == 'ROS clock'  # sim time matched the stamps
    assert predictor.stop(signal.SIGTERM) == 0  # clean shutdown, no traceback
    assert 'Traceback' not in predictor.stderr()


def _last_pass(points) -> int:
    """Predictions since the stamps last went back."""
    stamps = np.array([stamp_ns(m) for _, m in points], dtype=np.int64)
    back = np.flatnonzero(np.diff(stamps) < 0)
    return len(stamps) - (int(back[-1]) + 1 if back.size else 0)


def _passes(points) -> int:
    """Number of passes over the bag: 1 + how often the stamps went back."""
    stamps = np.array([stamp_ns(m) for _, m in points], dtype=np.int64)
    return 1 + int(np.sum(np.diff(stamps) < 0)) if stamps.size else 0
