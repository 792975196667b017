"""Windows on the sensor-time grid, the event tensor, binning, clock offset."""

import dataclasses

import numpy as np
import pytest

from eva_ros.errors import ConfigError
from eva_ros.events import EVENT_DTYPE
from eva_ros.stream.decode import StreamDecoder
from eva_ros.stream.evt3 import (
    HIST_PAD,
    INFO_OFF,
    INFO_ON,
    INFO_SIZE,
    INFO_T_END,
    INFO_T_LATE,
    INFO_T_RESET,
    Evt3Decoder,
    Evt3Encoder,
    payload_words,
)
from eva_ros.stream.windows import (
    EventTensorConfig,
    FrameStack,
    OffsetEstimator,
    WindowBuilder,
    bin_events,
    binning,
    scale_counts,
)

BIG = 1 << 62


def ev(*rows):
    return np.array(list(rows), dtype=EVENT_DTYPE)


def random_events(rng, n, t0, t1, width=320, height=320):
    events = np.zeros(n, dtype=EVENT_DTYPE)
    events['t'] = np.sort(rng.integers(t0, t1, n))
    events['x'] = rng.integers(0, width, n)
    events['y'] = rng.integers(0, height, n)
    events['p'] = rng.integers(0, 2, n)
    return events


# ----------------------------------------------------------------------------- binning


@pytest.mark.parametrize(
    ('width', 'height', 'factor', 'x0', 'y0'),
    [
        (320, 320, 4, 0, 0),
        (640, 480, 6, 80, 0),  # central 480x480
        (346, 260, 3, 53, 10),  # central 240x240
        (1280, 720, 9, 280, 0),
        (64, 48, 1, -8, -16),  # smaller than 80: centred, zero padded
    ],
)
def test_binning_rule(width, height, factor, x0, y0):
    grid = binning(width, height, 80)
    assert (grid.factor, grid.x0, grid.y0) == (factor, x0, y0)


def test_bin_events_known_answer():
    # 320x320 -> 4x4 bins: (0,0) and (3,3) fall in bin (0,0); (4,0) in column 1.
    events = ev((0, 0, 1, 0), (3, 3, 1, 1), (4, 0, 0, 2), (319, 319, 0, 3), (2, 1, 0, 4))
    counts = bin_events(events, binning(320, 320))
    assert counts.dtype == np.int32 and counts.shape == (80, 80)
    assert counts[0, 0] == 1  # two ON, one OFF
    assert counts[0, 1] == -1
    assert counts[79, 79] == -1
    assert np.count_nonzero(counts) == 3


def test_bin_events_crop():
    # 640x480: factor 6, x0 = 80. x 79 is cropped; x 80..85 is column 0; x 560 cropped.
    events = ev((79, 0, 1, 0), (80, 0, 1, 0), (85, 5, 1, 0), (86, 0, 0, 0), (560, 0, 1, 0))
    counts = bin_events(events, binning(640, 480))
    assert counts[0, 0] == 2 and counts[0, 1] == -1
    assert np.count_nonzero(counts) == 2


def test_no_wraparound_and_scaling():
    # 300 OFF events on one pixel: -300 in int32 (uint8 would wrap), scaled to -1.
    events = ev(*[(10, 10, 0, i) for i in range(300)], *[(100, 100, 1, 0)] * 4)
    counts = bin_events(events, binning(320, 320))
    assert counts[2, 2] == -300
    frame = scale_counts(counts, EventTensorConfig(full_scale=16.0))
    assert frame.dtype == np.float32
    assert frame[2, 2] == -1.0
    assert frame[25, 25] == pytest.approx(4 / 16)
    assert frame[0, 0] == 0.0


def test_scale_counts_one_pass_equals_numpy_formula(rng):
    # The one-pass kernel (C-contiguous int32) and the numpy path (anything else) give
    # the same float32 bits as clip(float32(count) * float32(1 / full_scale), -1, 1).
    counts = rng.integers(-(1 << 31), (1 << 31) - 1, (80, 80)).astype(np.int32)
    counts[:40] //= 1 << 24  # small counts too, zeros and exact +-1 among them
    for full_scale in (16.0, 3.0, 0.7, 1e6):
        cfg = EventTensorConfig(full_scale=full_scale)
        expected = np.clip(counts.astype(np.float32) * np.float32(1 / full_scale), -1, 1)
        for c in (counts, counts[:, ::2], counts.astype(np.int64)):
            got = scale_counts(c, cfg)
            assert got.dtype == np.float32 and got.shape == c.shape
            want = expected if c.shape == counts.shape else expected[:, ::2]
            np.testing.assert_array_equal(got.view(np.int32), want.view(np.int32))


def test_config_validation_and_round_trip():
    cfg = EventTensorConfig(window_us=40_000, stack=2)
    assert EventTensorConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.stack = 3
    with pytest.raises(ConfigError, match='window_us 10 is out of'):
        EventTensorConfig(window_us=10)
    with pytest.raises(ConfigError, match='full_scale 0 must be > 0'):
        EventTensorConfig(full_scale=0)
    with pytest.raises(ConfigError, match='stack 0 is out of'):
        EventTensorConfig(stack=0)
    with pytest.raises(ConfigError, match='size 4 is out of'):
        EventTensorConfig(size=4)
    with pytest.raises(ConfigError, match="keys .*'bogus'"):
        EventTensorConfig.from_dict({**cfg.to_dict(), 'bogus': 1})


# ------------------------------------------------------------------ fused EVT3 binning


def random_words(rng, n, high_step=37):
    """A word soup: every type, random payloads (x, y out of range too), padding;
    TIME_HIGH goes forward by ``high_step`` units of 4096 us, wraps, and steps back."""
    types = np.array([0x0, 0x2, 0x3, 0x4, 0x5, 0x6, 0x8, 0xA, 0xE, 0x9, 0x7, 0x1])
    prob = np.array([10, 10, 10, 20, 15, 8, 1, 1, 1, 1, 1, 1], dtype=float)
    typ = rng.choice(types, n, p=prob / prob.sum())
    payload = rng.integers(0, 0x1000, n)
    # Mostly small addresses, so that many events fall on the sensor.
    small = (typ <= 3) & (rng.random(n) < 0.9)
    payload[small] = (payload[small] & 0x800) | rng.integers(0, 360, small.sum())
    high = typ == 0x8
    k = np.cumsum(high)[high]
    payload[high] = (k * high_step - 40 * (k % 10 == 0)) % 0x1000
    return ((typ << 12) | payload).astype('<u2')


@pytest.mark.parametrize(('width', 'height'), [(320, 320), (640, 480), (346, 260), (64, 48)])
def test_fused_binning_equals_decode_then_bin(rng, width, height):
    grid = binning(width, height)
    for trial in range(5):
        words = random_words(rng, 20_000)
        a, b = Evt3Decoder(width, height), Evt3Decoder(width, height)
        events, _ = a.decode(words)
        assert events.size > 300 and a.counters.time_wraps > 0
        assert a.counters.time_backsteps > 0
        expected = bin_events(events, grid)
        hist = np.zeros(80 * 80 + HIST_PAD, dtype=np.int32)
        info = np.zeros(INFO_SIZE, dtype=np.int64)
        info[INFO_T_END], info[INFO_T_LATE], info[INFO_T_RESET] = BIG, -BIG, -BIG
        pos, status, t_stop = b.bin_into(words, 0, grid.table, hist, info)
        assert (pos, status, t_stop) == (words.size, 0, 0)
        np.testing.assert_array_equal(hist[: 80 * 80].reshape(80, 80), expected)
        # The scratch tail gets zeros from vector words, and the events outside the
        # binned region: their net count.
        net = 2 * np.count_nonzero(events['p'] == 1) - events.size
        assert hist[80 * 80 :].sum() == net - expected.sum()
        assert info[INFO_ON] == np.count_nonzero(events['p'] == 1)
        assert info[INFO_OFF] == np.count_nonzero(events['p'] == 0)
        assert a.counters == b.counters, trial
        assert a.time_us == b.time_us


def on_sensor(words, width, height):
    """``words`` with every address moved onto the sensor: y and x wrapped into it, and
    a vector word that would reach past the right edge made a VECT_BASE_X at x 0."""
    words = words.astype(np.int64)
    typ, pay = words >> 12, words & 0xFFF
    base = 0
    for i in range(words.size):
        if typ[i] == 0x0:
            pay[i] = (pay[i] & 0x800) | (pay[i] & 0x7FF) % height
        elif typ[i] == 0x2:
            pay[i] = (pay[i] & 0x800) | (pay[i] & 0x7FF) % width
        elif typ[i] == 0x3:
            base = (pay[i] & 0x7FF) % width
            pay[i] = (pay[i] & 0x800) | base
        elif typ[i] in (0x4, 0x5):
            if base + 12 > width:
                typ[i], pay[i], base = 0x3, pay[i] & 0x800, 0
            else:
                base += 12 if typ[i] == 0x4 else 8
    return ((typ << 12) | pay).astype('<u2')


@pytest.mark.parametrize(('width', 'height'), [(320, 320), (640, 480), (346, 260), (64, 48)])
@pytest.mark.parametrize('high_step', [1, 37])
def test_fused_windows_equal_decode_then_array_windows(rng, width, height, high_step):
    # The fused kernel's fast loop (entered once time, row and base are valid) must give
    # exactly the windows of decoding to an event array and binning that, on a soup of
    # every word type, padding, wraps and steps back, split into packets at random
    # places (windows close, go late and restart mid-packet). Addresses stay on the
    # sensor here: an out-of-sensor event word still closes a window (or counts late)
    # in the fused path, where the decoder has already dropped it from the array; the
    # binning of out-of-range words is checked by the test above.
    cfg = EventTensorConfig()
    for trial in range(3):
        words = on_sensor(random_words(rng, 40_000, high_step), width, height)
        ref = Evt3Decoder(width, height)
        events, _ = ref.decode(words)
        wb_arr = WindowBuilder(cfg, width, height)
        expected = wb_arr.push_events(events)
        dec, wb = StreamDecoder(), WindowBuilder(cfg, width, height)
        got = []
        cuts = np.sort(rng.integers(0, words.size, 30))
        for part in np.split(words, cuts):
            got += wb.push_evt3(dec, dec.check('evt3', width, height, part))
        assert len(expected) > 20, trial
        assert [w.index for w in got] == [w.index for w in expected]
        for a, b in zip(expected, got, strict=True):
            np.testing.assert_array_equal(a.counts, b.counts)
            assert (a.n_on, a.n_off) == (b.n_on, b.n_off)
        g = wb.grid
        if g.x0 <= 0 and g.y0 <= 0:  # no crop: the scratch tail only ever gets zeros
            assert not wb._hist[cfg.size * cfg.size :].any()
        assert dataclasses.replace(wb.stats, out_of_range_events=0) == wb_arr.stats
        assert dec.counters == ref.counters
        assert dec.evt3.time_us == ref.time_us


def encoded_packets(events, packet_us=1000):
    """EVT3 packets of ``packet_us`` of events each, as a driver flushes them."""
    enc = Evt3Encoder()
    t = events['t']
    out = []
    for a in range(int(t[0]) // packet_us * packet_us, int(t[-1]) + 1, packet_us):
        part = events[np.searchsorted(t, a) : np.searchsorted(t, a + packet_us)]
        out.append(payload_words(enc.encode(part)))
    return out


def test_evt3_and_array_paths_give_the_same_windows(rng):
    events = random_events(rng, 50_000, 5_000, 205_000)
    cfg = EventTensorConfig()
    wb_arr = WindowBuilder(cfg, 320, 320)
    wb_evt = WindowBuilder(cfg, 320, 320)
    dec = StreamDecoder()
    got_arr, got_evt = [], []
    for words in encoded_packets(events, 700):
        got_evt += wb_evt.push_evt3(dec, dec.check('evt3', 320, 320, words))
    for chunk in np.array_split(events, 37):
        got_arr += wb_arr.push_events(chunk)
    assert [w.index for w in got_evt] == list(range(10))
    for a, b in zip(got_arr, got_evt, strict=True):
        assert (a.index, a.t_start_us, a.t_end_us) == (b.index, b.t_start_us, b.t_end_us)
        np.testing.assert_array_equal(a.counts, b.counts)
        assert (a.n_on, a.n_off) == (b.n_on, b.n_off)
        inside = events[(events['t'] >= a.t_start_us) & (events['t'] < a.t_end_us)]
        np.testing.assert_array_equal(a.counts, bin_events(inside, binning(320, 320)))
        assert a.n_events == inside.size


# ----------------------------------------------------------------------------- windows


def test_windows_on_grid_close_on_event_at_end():
    wb = WindowBuilder(EventTensorConfig(window_us=20_000), 320, 320)
    assert wb.push_events(ev((0, 0, 1, 25_000), (4, 0, 1, 39_999))) == []
    assert wb.open_index == 1  # [20000, 40000)
    assert wb.first_t_us == 25_000
    out = wb.push_events(ev((0, 0, 0, 40_000)))  # at the end: closes window 1
    assert [(w.index, w.t_start_us, w.t_end_us, w.n_on, w.n_off) for w in out] == [
        (1, 20_000, 40_000, 2, 0)
    ]
    assert out[0].counts[0, 0] == 1 and out[0].counts[0, 1] == 1


def test_gap_gives_empty_windows_and_long_jump_skips():
    wb = WindowBuilder(EventTensorConfig(), 320, 320, max_gap_windows=5)
    wb.push_events(ev((0, 0, 1, 0)))
    out = wb.push_events(ev((0, 0, 1, 100_000)))  # window 5: windows 0..4 close
    assert [w.index for w in out] == [0, 1, 2, 3, 4]
    assert [w.n_events for w in out] == [1, 0, 0, 0, 0]
    assert wb.stats.empty_windows == 4
    out = wb.push_events(ev((0, 0, 1, 10_000_000)))  # 494 windows ahead: skipped
    assert [w.index for w in out] == [5]
    assert wb.stats.skipped_windows == 494
    assert wb.open_index == 500


def test_late_events_dropped_and_backward_time_restarts():
    wb = WindowBuilder(EventTensorConfig(), 320, 320, max_backstep_us=100_000)
    wb.push_events(ev((0, 0, 1, 200_000)))
    wb.push_events(ev((0, 0, 1, 190_000)))  # before the open window: late
    assert wb.stats.late_events == 1
    assert not wb.reset_flag
    out = wb.push_events(ev((0, 0, 1, 50_000), (1, 0, 1, 50_001)))  # 150 ms back: a loop
    assert [w.index for w in out] == [10]
    assert out[0].n_events == 1
    assert wb.reset_flag and wb.stats.time_resets == 1
    assert wb.open_index == 2


def test_close_until_gives_windows_in_a_quiet_scene():
    wb = WindowBuilder(EventTensorConfig(), 320, 320, max_gap_windows=50)
    assert wb.close_until(1_000_000) == []  # nothing before the first event
    wb.push_events(ev((0, 0, 1, 10)))
    assert wb.close_until(19_999) == []
    out = wb.close_until(20_000)
    assert [w.index for w in out] == [0]
    out = wb.close_until(100_500)
    assert [w.index for w in out] == [1, 2, 3, 4]
    out = wb.close_until(10**9)  # far ahead: bounded
    assert len(out) == 1 and wb.stats.skipped_windows > 0


def test_evt3_window_split_inside_a_packet_and_backward_jump():
    # One packet spanning three windows, then the stream loops back by 1 s.
    events = random_events(np.random.default_rng(5), 3000, 1_000_000, 1_060_000)
    enc = Evt3Encoder()
    payload = enc.encode(events)
    dec = StreamDecoder()
    wb = WindowBuilder(EventTensorConfig(), 320, 320)
    out = wb.push_evt3(dec, dec.check('evt3', 320, 320, payload))
    assert [w.index for w in out] == [50, 51]
    assert wb.first_t_us == int(events['t'][0])
    enc2 = Evt3Encoder()  # a restarted stream: time goes back to 0.1 s
    out = wb.push_evt3(dec, dec.check('evt3', 320, 320, enc2.encode(ev((1, 1, 1, 100_000)))))
    assert [w.index for w in out] == [52]
    assert wb.stats.time_resets == 1 and wb.open_index == 5


def test_frame_stack():
    stack = FrameStack(2, 4)
    a = stack.push(np.full((4, 4), 0.5, np.float32))
    assert a.shape == (2, 4, 4) and (a[0] == 0).all() and (a[1] == 0.5).all()
    b = stack.push(np.full((4, 4), -0.5, np.float32))
    assert (b[0] == 0.5).all() and (b[1] == -0.5).all()
    assert (a[1] == 0.5).all()  # earlier results are not aliased
    stack.clear()
    assert (stack.push(np.zeros((4, 4), np.float32)) == 0).all()


# ----------------------------------------------------------------------------- clock


def test_offset_ema_known_answer():
    est = OffsetEstimator(alpha=0.01)
    assert est.to_ros_ns(0) is None
    est.update(1_000_000_000, 0)  # offset 1 s
    assert est.offset_ns == 1e9
    est.update(1_000_101_000, 1)  # measurement 1 s + 100 us -> +1 us
    assert est.offset_ns == pytest.approx(1e9 + 1000)
    assert est.to_ros_ns(20_000) == 20_000_000 + 1_000_001_000
    assert est.to_sensor_us(1_000_001_000 + 5_000_000) == 5000


def test_offset_outlier_ignored_and_jump_confirmed():
    est = OffsetEstimator(jump_ns=100_000_000, confirm=3)
    est.update(10**9, 0)
    assert not est.update(10**9 + 500_000_000, 1000)  # one outlier: ignored
    assert est.offset_ns == 1e9 and est.outliers == 1
    est.update(10**9 + 2_000_000, 2000)  # back in line: averaged in, streak broken
    for k in range(3):
        jumped = est.update(10**9 - 5 * 10**9 + k, 3000 + k)
    assert jumped and est.resets == 1
    assert 'jumped by -5.003 s' in est.last_reset_reason
    assert est.offset_ns == pytest.approx(10**9 - 5 * 10**9 + 2 - 3_002_000)
    est.reset('sensor time went back')
    assert est.offset_ns is None and est.resets == 2
    with pytest.raises(ConfigError, match='offset alpha 0 is out of'):
        OffsetEstimator(alpha=0)


def test_us_to_close_follows_the_stream_on_both_paths():
    # how soon the open window closes, in sensor time: the engine's pre-warm reads it
    wb = WindowBuilder(EventTensorConfig(), 320, 320)
    assert wb.us_to_close() is None  # nothing before the first event
    wb.push_events(ev((0, 0, 1, 10), (5, 5, 0, 15_000)))
    assert wb.us_to_close() == 5_000
    wb.push_events(ev((1, 1, 1, 21_000)))  # closes window 0, opens 1 at 21 ms
    assert wb.us_to_close() == 19_000
    events = random_events(np.random.default_rng(2), 500, 40_000, 57_500)
    dec = StreamDecoder()
    wb = WindowBuilder(EventTensorConfig(), 320, 320)
    wb.push_evt3(dec, dec.check('evt3', 320, 320, Evt3Encoder().encode(events)))
    assert wb.us_to_close() == 60_000 - int(events['t'][-1])
