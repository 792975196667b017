"""/diagnostics as diagnostic_updater publishes them: one status per concern, each with its
level and one-line message, hardware_id the sensor, the output rate in OK/WARN/ERROR bands."""

from __future__ import annotations

import dataclasses

import pytest
from ros_helpers import event_packet, evt3_packets, image_msg

from eva_ros.bag.types import typestore
from eva_ros.runtime.diagnostics import ERROR, OK, WARN, diagnostics, statuses
from eva_ros.runtime.engine import Engine, PredictorConfig, load_model

T0 = 1_700_000_000 * 10**9
PACKET = 'event_camera_msgs/msg/EventPacket'


def engine_for(model_path, **kw) -> Engine:
    cfg = PredictorConfig(model=str(model_path), backend='onnxruntime',
                          max_window_wait_ms=1000.0, **kw).validate()
    return Engine(cfg, load_model(cfg), lambda _p: None, lambda: 0, log=lambda _m: None)


def feed_events(engine: Engine, seconds: float = 0.3, frame_id: str = 'ec_optical') -> None:
    for s, q, p, _ in evt3_packets(seconds, 2e5, T0):
        msg = event_packet(s, q, p)
        msg.header.frame_id = frame_id
        engine.offer_packet(bytes(typestore().serialize_cdr(msg, PACKET)))
        engine.step()


def by_concern(parts) -> dict:
    return {s.concern: s for s in parts}


def later(snap, seconds: float = 1.0, **counters):
    """``snap`` ``seconds`` later, its counters raised by ``counters``, the inputs fresh."""
    c = dataclasses.replace(snap.counters, **{k: getattr(snap.counters, k) + v
                                               for k, v in counters.items()})
    now = snap.mono_ns + int(seconds * 1e9)
    return dataclasses.replace(snap, mono_ns=now, counters=c, last_packet_mono_ns=now,
                               last_image_mono_ns=now)


def test_one_status_per_concern_each_with_its_sensor(models):
    evs = engine_for(models['evs'])
    before = by_concern(statuses(None, evs.snapshot()))
    # an events-only model has no image input; before any packet the sensor is the topic
    assert list(before) == ['event input', 'model', 'output rate']
    assert {s.hardware_id for s in before.values()} == {'/event_camera/events'}
    assert before['event input'].level == ERROR
    assert before['event input'].message == 'no event packets on /event_camera/events'
    assert before['model'].level == OK and before['output rate'].level == OK
    feed_events(evs)
    now = by_concern(statuses(None, evs.snapshot()))
    assert now['event input'].level == OK
    assert {s.hardware_id for s in now.values()} == {'ec_optical (320x320 evt3)'}
    assert 'evs-50Hz' not in {s.hardware_id for s in now.values()}  # the sensor, not the model
    assert now['model'].message.startswith('evs-50Hz on onnxruntime, latency p50 ')
    # every key is in exactly one status
    keys = [k for s in now.values() for k, _ in s.values]
    assert len(keys) == len(set(keys)) and 'latency p50 ms' in dict(now['model'].values)

    fusion = engine_for(models['fusion'])
    feed_events(fusion)
    image = image_msg(T0, 64, 48, 0)
    image.header.frame_id = 'rgb_optical'
    fusion.offer_image(bytes(typestore().serialize_cdr(image, 'sensor_msgs/msg/Image')))
    fusion.step()
    parts = by_concern(statuses(None, fusion.snapshot()))
    assert list(parts) == ['event input', 'image input', 'model', 'output rate']
    assert parts['image input'].hardware_id == 'rgb_optical'
    assert parts['model'].hardware_id == 'ec_optical (320x320 evt3)'


@pytest.mark.parametrize(('per_s', 'level', 'words'), [
    (50, OK, '50.0 predictions/s, latency p50'),
    (46, OK, '46.0 predictions/s, latency p50'),
    (44, WARN, '44.0 predictions/s, below 50'),
    (26, WARN, '26.0 predictions/s, below 50'),
    (24, ERROR, '24.0 predictions/s, below 50'),
    (0, ERROR, '0.0 predictions/s, below 50'),
    (56, WARN, '56.0 predictions/s, above 50'),
])
def test_output_rate_bands(models, per_s, level, words):
    engine = engine_for(models['evs'])
    feed_events(engine)
    snap = engine.snapshot()
    cur = later(snap, 2.0, predictions=2 * per_s, windows=100, packets_in=2000)
    rate = by_concern(statuses(snap, cur))['output rate']
    assert rate.level == level and rate.message.startswith(words), rate
    values = dict(rate.values)
    assert values['Actual frequency (Hz)'] == f'{per_s:.1f}'
    assert values['Events in window'] == str(2 * per_s)
    assert values['Duration of window (s)'] == '2.000'
    assert (values['Target frequency (Hz)'], values['Minimum acceptable frequency (Hz)'],
            values['Maximum acceptable frequency (Hz)']) == ('50.0', '45.0', '55.0')
    # the other concerns are not affected by the rate
    others = [s for s in statuses(snap, cur) if s.concern != 'output rate']
    assert all(s.level == OK for s in others), others


def test_each_concern_has_its_own_level(models):
    engine = engine_for(models['evs'])
    feed_events(engine)
    snap = engine.snapshot()
    cur = later(snap, 1.0, predictions=50, windows=50, inference_errors=3, dropped_packets=2)
    parts = by_concern(statuses(snap, cur))
    assert (parts['model'].level, parts['model'].message) == (ERROR, 'inference failing (+3)')
    assert parts['event input'].level == WARN
    assert parts['event input'].message == 'dropped packets (+2): worker behind'
    assert parts['output rate'].level == OK
    # the summary: the worst level, the messages not OK worst first
    level, message, values = diagnostics(snap, cur)
    assert level == ERROR
    assert message == 'inference failing (+3); dropped packets (+2): worker behind'
    assert len(values) == sum(len(s.values) for s in parts.values())


def test_the_first_status_has_no_period_yet(models):
    engine = engine_for(models['evs'])
    feed_events(engine)
    rate = by_concern(statuses(None, engine.snapshot()))['output rate']
    assert rate.level == OK and rate.message.startswith('first period')


def test_where_each_window_s_latency_goes(models):
    engine = engine_for(models['evs'])
    assert dict(statuses(None, engine.snapshot())[1].values)['stages p50 ms'] == '-'
    feed_events(engine)
    model = by_concern(statuses(None, engine.snapshot()))['model']
    text = dict(model.values)['stages p50 ms']
    stages = dict(part.split(' ') for part in text.split(', '))
    assert list(stages) == ['queue', 'input', 'waiting', 'model', 'publish']
    assert all(float(v) >= 0 for v in stages.values()) and float(stages['model']) > 0
    assert len(engine.snapshot().stages_ms) == engine.counters.predictions


def test_a_listener_merges_the_published_array_as_the_node_merges_its_statuses(models):
    # the demo reads /diagnostics (one DiagnosticArray of the node's statuses) back into
    # the node's own summary: the same merge on both sides
    from eva_ros.nodes.demo import merged_status
    from eva_ros.nodes.predictor import diagnostic_array

    engine = engine_for(models['evs'])
    feed_events(engine)
    snap = engine.snapshot()
    for kw in ({}, {'inference_errors': 3, 'dropped_packets': 2}, {'predictions': 20}):
        cur = later(snap, 1.0, **{'predictions': 50, 'windows': 50, **kw})
        parts = statuses(snap, cur)
        level, message, values = diagnostics(snap, cur)
        merged = merged_status(diagnostic_array(parts, 'drone1/predictor'), 'drone1/predictor')
        assert merged == {'level': level, 'message': message, **dict(values)}
        assert merged_status(diagnostic_array(parts, 'other'), 'drone1/predictor') is None
