"""EventInput: packets and frames in, windows out; every kind of bad input."""

import numpy as np
import pytest

from eva_ros.errors import ConfigError
from eva_ros.events import EVENT_DTYPE
from eva_ros.stream.evt3 import Evt3Encoder
from eva_ros.stream.input import EventInput, InputParams
from eva_ros.stream.windows import EventTensorConfig, bin_events, binning, scale_counts

OFFSET_NS = 5_000_000_000  # ROS time = sensor time + 5 s


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def make_events(rng, t0, t1, n):
    events = np.zeros(n, dtype=EVENT_DTYPE)
    events['t'] = np.sort(rng.integers(t0, t1, n))
    events['x'] = rng.integers(0, 320, n)
    events['y'] = rng.integers(0, 320, n)
    events['p'] = rng.integers(0, 2, n)
    return events


def packets(events, packet_us=1000, seq0=0, encoder=None):
    """(stamp_ns, seq, payload) per 1 ms of events, stamped like metavision_driver."""
    enc = encoder or Evt3Encoder()
    t = events['t']
    out = []
    starts = range(int(t[0]) // packet_us * packet_us, int(t[-1]) + 1, packet_us)
    for k, a in enumerate(starts):
        part = events[np.searchsorted(t, a) : np.searchsorted(t, a + packet_us)]
        if part.size == 0:
            continue
        stamp = int(part['t'][0]) * 1000 + OFFSET_NS + 300_000  # 0.3 ms latency
        out.append((stamp, seq0 + k, enc.encode(part)))
    return out


def push(inp, pkts, width=320, height=320, encoding='evt3'):
    out = []
    for stamp, seq, payload in pkts:
        out += inp.push_packet(stamp, seq, width, height, encoding, 0, False, payload)
    return out


@pytest.fixture
def log():
    lines = []
    return lines


def make_input(log, clock=None, **params):
    return EventInput(
        params=InputParams(**params), topic='/cam/events', image_topic='/cam/image',
        log=log.append, clock=clock or Clock(),
    )  # fmt: skip


def test_windows_from_packets(rng, log):
    events = make_events(rng, 1_000, 101_000, 20_000)
    inp = make_input(log)
    windows = push(inp, packets(events))
    assert [w.index for w in windows] == [0, 1, 2, 3, 4]  # window 5 still open
    grid = binning(320, 320)
    for w in windows:
        inside = events[(events['t'] >= w.t_start_us) & (events['t'] < w.t_end_us)]
        assert w.n_events == inside.size
        assert w.frame.shape == (1, 80, 80) and w.frame.dtype == np.float32
        expected = scale_counts(bin_events(inside, grid), EventTensorConfig())
        np.testing.assert_array_equal(w.frame[0], expected)
        assert abs(w.stamp_ns - (w.t_end_us * 1000 + OFFSET_NS + 300_000)) < 1000
        assert w.rgb is None
    assert inp.stats.packets == 100 and inp.stats.bad_packets == 0
    assert log == []
    assert [w.index for w in inp.flush()] == [5]


def test_quiet_scene_gives_windows_on_the_clock(rng, log):
    events = make_events(rng, 0, 10_000, 500)
    inp = make_input(log, max_wait_ns=10_000_000)
    push(inp, packets(events))
    out = []
    for now_ms in range(10, 111, 5):  # a 200 Hz timer, no more packets
        out += inp.tick(OFFSET_NS + now_ms * 1_000_000)
    # Window k ends at 20(k+1) ms sensor time; closes at end + 0.3 ms + 10 ms wait.
    assert [w.index for w in out] == [0, 1, 2, 3]
    assert [w.n_events for w in out] == [500, 0, 0, 0]
    assert inp.window_stats.empty_windows == 3


def test_truncated_payload_dropped_stream_goes_on(rng, log):
    events = make_events(rng, 0, 60_000, 3000)
    pkts = packets(events)
    stamp, seq, payload = pkts[10]
    pkts[10] = (stamp, seq, payload[:-1])
    inp = make_input(log)
    windows = push(inp, pkts)
    assert inp.stats.truncated == 1
    assert [w.index for w in windows] == [0, 1]
    assert len(log) == 1
    assert '/cam/events' in log[0] and 'seq 10' in log[0]
    assert f'odd byte count {len(payload) - 1}' in log[0]


def test_unknown_encoding_and_bad_geometry(log):
    inp = make_input(log)
    assert inp.push_packet(1, 0, 320, 320, 'libcaer_cmp', 0, False, b'') == []
    assert inp.push_packet(2, 1, 0, 320, 'evt3', 0, False, b'') == []
    assert inp.stats.unknown_encoding == 1 and inp.stats.bad_geometry == 1
    assert "unknown encoding 'libcaer_cmp'" in log[0]
    assert 'sensor size 0x320' in log[1]


def test_truncated_first_packet_starts_no_stream(rng, log):
    # A first packet that is dropped (truncated) fixes neither encoding nor size: a
    # good packet of another size right after it starts the stream, no confirmation.
    events = make_events(rng, 0, 30_000, 1000)
    pkts = packets(events)
    stamp, seq, payload = pkts[0]
    inp = make_input(log)
    assert inp.push_packet(stamp, seq, 320, 320, 'evt3', 0, False, payload[:-1]) == []
    assert inp.stats.truncated == 1
    assert inp.decoder.encoding is None and inp.builder is None
    push(inp, pkts[1:], width=640, height=480)
    assert inp.decoder.width == 640 and inp.stats.geometry_changes == 0
    assert inp.stats.packets == len(pkts) - 1


def test_default_topic_names_are_the_sensor_topics(log):
    from eva_ros.topics import EVENTS, IMAGES

    inp = EventInput(log=log.append)
    assert (inp.topic, inp.image_topic) == (EVENTS.name, IMAGES.name)
    inp.push_packet(1, 0, 320, 320, 'evt4', 0, False, b'')
    assert log[0].startswith(f'{EVENTS.name}: dropped packet: seq 0: unknown encoding')


def test_geometry_change_dropped_then_confirmed(rng, log):
    events = make_events(rng, 0, 40_000, 2000)
    pkts = packets(events)
    inp = make_input(log, geometry_confirm=3)
    push(inp, pkts[:5])
    push(inp, pkts[5:7], width=640, height=480)
    assert inp.stats.geometry_changes == 2
    assert 'sensor 640x480' in log[0] and 'stream is 320x320' in log[0]
    push(inp, pkts[7:8], width=640, height=480)  # third in a row: the camera changed
    assert inp.stats.restarts == 1 and inp.decoder.width == 640
    assert 'sensor changed to 640x480' in inp.stats.last_restart_reason


def test_seq_gap_counts_lost_and_resyncs(rng, log):
    events = make_events(rng, 0, 50_000, 5000)
    pkts = packets(events)
    del pkts[20:23]
    inp = make_input(log)
    windows = push(inp, pkts) + inp.flush()
    assert inp.stats.lost_packets == 3
    assert any('3 packets lost before seq 23' in line for line in log)
    # Every event is in a window but those of the lost packets (20-22 ms) and those
    # after the gap until the next TIME_HIGH (6 * 4096 = 24576 us): the lost packets may
    # have held TIME_HIGH steps, so their time is not trusted (dropped, not misplaced).
    kept = np.count_nonzero((events['t'] < 20_000) | (events['t'] >= 6 * 4096))
    assert sum(w.n_events for w in windows) == kept
    assert inp.decoder_counters.dropped_no_time == np.count_nonzero(
        (events['t'] >= 23_000) & (events['t'] < 6 * 4096))
    assert inp.stats.bad_packets == 0


def test_out_of_order_and_duplicate_dropped(rng, log):
    events = make_events(rng, 0, 30_000, 3000)
    pkts = packets(events)
    pkts[5], pkts[6] = pkts[6], pkts[5]
    pkts.insert(10, pkts[9])
    inp = make_input(log)
    push(inp, pkts)
    assert inp.stats.out_of_order == 2
    assert inp.stats.lost_packets == 1  # seq 5 was skipped when 6 came first
    assert 'seq 5 after seq 6' in log[1]


def test_stamp_backwards_small_dropped_large_restarts(rng, log):
    events = make_events(rng, 0, 30_000, 3000)
    pkts = packets(events)
    stamp, seq, payload = pkts[5]
    pkts[5] = (pkts[4][0] - 2_000_000, seq, payload)  # 2 ms before the previous one
    inp = make_input(log)
    push(inp, pkts)
    assert inp.stats.stamp_backwards == 1
    assert 'stamp' in log[0] and 'before the previous one' in log[0]
    # The bag loops: stamps go back by 10 s, seq continues.
    more = [(s - 10_000_000_000, q + 100, p) for s, q, p in packets(events)]
    push(inp, more)
    assert inp.stats.restarts == 1
    assert 'header stamp went back by' in inp.stats.last_restart_reason


def test_seq_restart_and_sensor_time_loop(rng, log):
    first = make_events(rng, 2_000_000, 2_100_000, 5000)
    inp = make_input(log)
    push(inp, packets(first))
    # Same publisher, sensor time back to 0.5 s but stamps still increasing (a replayer
    # that re-stamps): the window builder sees time going back and restarts the grid.
    enc = Evt3Encoder()
    second = make_events(rng, 500_000, 600_000, 5000)
    pkts = [(s + 2 * 10**9, q + 200, p) for s, q, p in packets(second, encoder=enc)]
    windows = push(inp, pkts)
    assert inp.window_stats.time_resets == 1
    assert windows[0].index == 104  # the last window of the first part, emitted
    assert [w.index for w in windows[1:]] == [25, 26, 27, 28]
    for w in windows[1:]:  # the clock offset restarted from the new packets
        assert abs(w.stamp_ns - (w.t_end_us * 1000 + OFFSET_NS + 300_000 + 2 * 10**9)) < 10_000
    assert any('sensor time went back' in line for line in log)
    # Now seq restarts from 0 (a restarted driver): a stream restart.
    push(inp, packets(make_events(rng, 0, 10_000, 100)))
    assert inp.stats.restarts == 1 and 'seq went back' in inp.stats.last_restart_reason


def test_rate_limited_log(rng):
    lines = []
    clock = Clock()
    inp = EventInput(log=lines.append, clock=clock, topic='/ev')
    for seq in range(100):
        inp.push_packet(seq, seq, 320, 320, 'evt3', 0, False, b'\x00')
    assert inp.stats.truncated == 100
    assert len(lines) == 1
    clock.t = 10.0
    inp.push_packet(100, 100, 320, 320, 'evt3', 0, False, b'\x00')
    assert len(lines) == 2 and '(99 similar suppressed)' in lines[1]


def test_never_raises_on_garbage(log):
    inp = make_input(log)
    assert inp.push_packet(1, 0, 320, 320, 'evt3', 0, False, None) == []
    assert inp.push_packet(2, 1, 320, 320, 'mono', 0, False, b'123') == []
    assert inp.stats.internal_errors == 1  # a payload that is not bytes at all
    assert inp.stats.truncated == 1
    assert 'mono payload byte count 3' in log[1]


def test_images_paired_and_bad_images(rng, log):
    events = make_events(rng, 0, 100_000, 5000)
    clock = Clock()
    inp = make_input(log, clock, use_images=True, max_image_age_ns=40_000_000)
    img = np.full((120, 160, 3), 255, np.uint8)
    out = []
    pkts = packets(events)
    for k, (stamp, seq, payload) in enumerate(pkts):
        out += inp.push_packet(stamp, seq, 320, 320, 'evt3', 0, False, payload)
        if k % 20 == 10:  # a frame in the middle of each window, 50 fps
            out += inp.push_image(stamp, 'rgb8', 160, 120, 480, False, img.tobytes())
    assert [w.index for w in out] == [0, 1, 2, 3]
    assert all(w.rgb.shape == (3, 80, 80) and (w.rgb == 1).all() for w in out)
    assert all(w.t_start_us * 1000 < w.rgb_stamp_ns - OFFSET_NS < w.t_end_us * 1000 for w in out)
    assert inp.push_image(1, 'rgb8', 160, 120, 470, False, img.tobytes()) == []
    clock.t = 10.0  # past the log rate limit
    assert inp.push_image(1, 'nv21', 160, 120, 480, False, img.tobytes()) == []
    assert inp.stats.bad_images == 2
    assert '/cam/image' in log[0] and 'image step 470' in log[0]
    assert "unsupported image encoding 'nv21'" in log[1]


def test_stacked_windows(rng, log):
    events = make_events(rng, 0, 100_000, 5000)
    inp = EventInput(
        config=EventTensorConfig(stack=2), params=InputParams(use_images=True),
        log=log.append,
    )  # fmt: skip
    windows = []
    for stamp, seq, payload in packets(events):
        windows += inp.push_packet(stamp, seq, 320, 320, 'evt3', 0, False, payload)
    windows += inp.flush()
    assert [w.index for w in windows] == [0, 1, 2, 3, 4]
    assert windows[1].frame.shape == (2, 80, 80) and windows[1].rgb.shape == (6, 80, 80)
    np.testing.assert_array_equal(windows[1].frame[0], windows[0].frame[1])
    assert not windows[0].frame[0].any()  # no window before the first: zeros


def test_mono_and_legacy_paths(rng, log):
    events = make_events(rng, 0, 50_000, 2000)
    raw = (
        (events['p'].astype(np.uint64) << np.uint64(63))
        | (events['y'].astype(np.uint64) << np.uint64(48))
        | (events['x'].astype(np.uint64) << np.uint64(32))
        | (events['t'].astype(np.uint64) * np.uint64(1000))
    )
    inp = make_input(log)
    out = inp.push_packet(OFFSET_NS, 0, 320, 320, 'mono', 0, False, raw.astype('<u8').tobytes())
    assert [w.index for w in out] == [0, 1]
    assert sum(w.n_events for w in out) == np.count_nonzero(events['t'] < 40_000)
    legacy = make_input(log)
    out2 = legacy.push_events(OFFSET_NS, events, 320, 320)
    np.testing.assert_array_equal(out[1].frame, out2[1].frame)


def test_params_validation():
    from eva_ros.stream.image import ImageConfig

    with pytest.raises(ConfigError, match='image size 64 != event tensor size 80'):
        EventInput(image_config=ImageConfig(size=64))
    with pytest.raises(ConfigError, match='max_wait_ns -1 must be >= 0'):
        InputParams(max_wait_ns=-1)
    with pytest.raises(ConfigError, match='reorder_window 0 must be >= 1'):
        InputParams(reorder_window=0)
