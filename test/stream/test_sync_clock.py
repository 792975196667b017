"""Frames stamped far off the event clock, through the predictor's engine (no ROS): what
the windows get, the log line, and the count in the diagnostics."""

from __future__ import annotations

import pytest
from ros_helpers import image_msg, sensor_messages, tiny_model

from eva_ros.bag.types import typestore
from eva_ros.runtime.diagnostics import diagnostics
from eva_ros.runtime.engine import Engine, PredictorConfig, load_model

T0 = 1_700_000_000 * 10**9
HOUR_NS = 3600 * 10**9
PACKET = 'event_camera_msgs/msg/EventPacket'
IMAGE = 'sensor_msgs/msg/Image'


@pytest.fixture(scope='module')
def fusion(tmp_path_factory):
    return tiny_model(tmp_path_factory.mktemp('models'), 'fusion')


def messages(seconds, glitch=None):
    """(kind, CDR bytes) of a synthetic recording (frames 50 fps, stamped mid-window);
    ``glitch(stamp)`` gives the stamp of an extra frame sent beside that one, or None."""
    store = typestore()
    out = []
    for topic, _, msg in sensor_messages(seconds, 2e5, T0):
        if topic.endswith('events'):
            out.append(('packet', bytes(store.serialize_cdr(msg, PACKET))))
            continue
        out.append(('image', bytes(store.serialize_cdr(msg, IMAGE))))
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        bad = glitch(stamp) if glitch else None
        if bad is not None:
            out.append(('image', bytes(store.serialize_cdr(image_msg(bad, 64, 48, 7), IMAGE))))
    return out


def run(model, msgs, **kw):
    cfg = PredictorConfig(model=str(model), backend='onnxruntime', max_window_wait_ms=1000.0,
                          **kw).validate()
    preds, logs = [], []
    engine = Engine(cfg, load_model(cfg), preds.append, lambda: 0, log=logs.append)
    for kind, raw in msgs:
        (engine.offer_packet if kind == 'packet' else engine.offer_image)(raw)
        engine.step()
    return engine, preds, logs


def test_an_hour_ahead_for_0_2_s_then_every_window_has_its_frame_again(fusion):
    """The issue: after 0.2 s of frames stamped one hour ahead, every later window got a
    zero image ('missing images' +50/s) while good frames kept coming."""
    start, stop = T0 + 200_000_000, T0 + 400_000_000  # 0.2 s of the glitch

    def glitch(stamp):
        return stamp + HOUR_NS if start <= stamp < stop else None

    engine, preds, logs = run(fusion, messages(1.0, glitch))
    # frames at T0 + 10 ms + k * 20 ms: window [T0 + 20k, T0 + 20(k + 1)) ms has frame k
    later = [p for p in preds if p.stamp_ns > stop + 40_000_000]
    assert len(later) >= 20
    assert all(p.image_stamp_ns == p.stamp_ns - 10_000_000 for p in later)
    assert engine.input.sync.stats.frames_off_clock == 10
    snap = engine.snapshot()
    assert snap.missing_images <= 1  # the first window (its frame came before the clock)
    level, message, values = diagnostics(None, snap)
    assert dict(values)['images off the event clock'] == '10'
    off = [line for line in logs if 'from the event clock' in line]
    assert len(off) == 1  # rate limited: one line for the ten frames
    assert off[0].startswith('/camera/image_raw: dropped image stamped ')
    assert '+3600.0' in off[0] and 'limit 1 s' in off[0]


def test_frames_off_the_clock_warn_in_the_diagnostics_of_their_period(fusion):
    engine, _, _ = run(fusion, messages(0.3))
    before = engine.snapshot()
    store = typestore()
    for i in range(3):  # a camera whose clock is an hour behind
        engine.offer_image(bytes(store.serialize_cdr(image_msg(T0 - HOUR_NS + i, 64, 48),
                                                     IMAGE)))
        engine.step()
    level, message, values = diagnostics(before, engine.snapshot())
    assert 'images off the event clock (+' in message and level >= 1


def test_the_skew_is_a_parameter_checked_against_the_image_age():
    from eva_ros.errors import ConfigError

    assert PredictorConfig().max_image_skew_ms == 1000.0
    with pytest.raises(ConfigError, match='max_image_skew_ms 50 must be at least '
                                          'max_image_age_ms 80'):
        PredictorConfig(max_image_skew_ms=50.0, max_image_age_ms=80.0).validate()
