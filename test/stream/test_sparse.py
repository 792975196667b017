"""Sparse EVT3 streams as a Prophesee sensor writes them (issue 16): one address per
event (``[TIME_LOW] ADDR_Y ADDR_X``), EXT_TRIGGER and OTHERS words among them, no vector
word; decoded through the node's input path (EventInput.push_packet, a payload that is a
view into a CDR message) and through the fused kernel's address loop.

Known answers are worked out from the format (shared/reference/events.md) and the
binning rule (windows.py: 640x480 -> factor 6, the central 480x480, x0 = 80, y0 = 0).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eva_ros.errors import DecodeError
from eva_ros.events import EVENT_DTYPE, TRIGGER_DTYPE
from eva_ros.stream.decode import StreamDecoder
from eva_ros.stream.evt3 import (
    HIST_PAD,
    INFO_SIZE,
    INFO_T_END,
    INFO_T_LATE,
    INFO_T_RESET,
    OTHERS,
    Evt3Decoder,
    Evt3Encoder,
    bin_kernel,
    payload_view,
)
from eva_ros.stream.input import EventInput, InputParams
from eva_ros.stream.windows import (
    EventTensorConfig,
    FrameStack,
    WindowBuilder,
    bin_events,
    binning,
    scale_counts,
)

WIDTH, HEIGHT = 640, 480
OFFSET_NS = 5_000_000_000


def in_message(payload: bytes, pad: int = 3) -> memoryview:
    """``payload`` as the CDR reader hands it on: a byte view into a larger message."""
    return memoryview(bytes(pad) + payload + bytes(5))[pad : pad + len(payload)]


def words(*w: int) -> bytes:
    return np.array(w, dtype='<u2').tobytes()


# A packet worked out by hand from the EVT3 layout.
HAND = words(
    0x8001,          # TIME_HIGH 1: t = 4096 us
    0x6010,          # TIME_LOW 16: t = 4112 us
    0x000D,          # ADDR_Y 13 (bin row 13 // 6 = 2)
    0x2800 | 86,     # ADDR_X 86 ON: bin column (86 - 80) // 6 = 1
    0xA101,          # EXT_TRIGGER channel 1, rising: nothing binned
    0xE000,          # OTHERS: skipped, counted
    0x6020,          # TIME_LOW 32: t = 4128 us
    0x0000 | 479,    # ADDR_Y 479 (row 79)
    0x2000 | 559,    # ADDR_X 559 OFF: column 79, the crop's last
    0x0000 | 200,    # ADDR_Y 200
    0x2800 | 10,     # ADDR_X 10 ON: on the sensor, left of the crop: counted, not binned
    0x2000 | 700,    # ADDR_X 700: off the sensor (x >= 640): dropped, out of range
    0x0000 | 500,    # ADDR_Y 500: off the sensor (y >= 480)
    0x2000 | 100,    # ADDR_X 100 on that row: dropped, out of range
    0x0006,          # ADDR_Y 6
    0x2800 | 560,    # ADDR_X 560 ON: right of the crop ([80, 560)): counted, not binned
    0xF000,          # CONTINUED_12: skipped, counted
    0x9999,          # padding (undefined type): skipped, counted unknown
)  # fmt: skip
# The next packet: TIME_HIGH 6 (24576 us) is past the first window's end (20000 us).
NEXT = words(0x8006, 0x6000, 0x0001, 0x2800 | 81)


@pytest.mark.parametrize('kind', ['memoryview', 'bytes', 'array'])
def test_hand_worked_packet_through_the_input(kind):
    inp = EventInput()
    wrap = {'memoryview': in_message, 'bytes': bytes,
            'array': lambda p: np.frombuffer(p, '<u2').copy()}[kind]  # fmt: skip
    out = []
    for seq, payload in enumerate((HAND, NEXT)):
        out += inp.push_packet(OFFSET_NS + seq * 1_000_000, seq, WIDTH, HEIGHT, 'evt3', 0,
                               False, wrap(payload))  # fmt: skip
    out += inp.flush()
    assert [w.index for w in out] == [0, 1]
    first, second = out
    assert first.n_events == 4  # 86 ON, 559 OFF, 10 ON, 560 ON
    counts = np.zeros((80, 80), np.float32)
    counts[2, 1] = 1 / 16
    counts[79, 79] = -1 / 16
    np.testing.assert_array_equal(first.frame[0], counts)
    assert second.n_events == 1
    assert second.frame[0, 0, 0] == 1 / 16  # y 1, x 81: bin (0, 0)
    c = inp.decoder_counters
    assert (c.dropped_out_of_range, c.dropped_no_time, c.dropped_no_address) == (2, 0, 0)
    assert (c.other_words, c.unknown_words, c.triggers_no_time) == (2, 1, 0)
    assert inp.stats.packets == 2 and inp.stats.bad_packets == 0


def test_hand_worked_packet_decoded_to_events():
    events, triggers = Evt3Decoder(WIDTH, HEIGHT).decode(in_message(HAND))
    assert events[['x', 'y', 'p', 't']].tolist() == [
        (86, 13, 1, 4112), (559, 479, 0, 4128), (10, 200, 1, 4128), (560, 6, 1, 4128)]
    assert triggers.tolist() == [(4112, 1, 1)]


def real_like(rng, n_packets, per_packet=300, t0=1_234_000, others=6, width=WIDTH,
              height=HEIGHT):  # fmt: skip
    """(payloads, events, triggers, OTHERS words) of a real-like sparse stream in 1 ms
    packets: uniform events over the whole sensor at distinct (t, y, p) or more than 12
    px apart (one ADDR_X each: the encoder writes no vector word), a trigger pair per
    ms, OTHERS words at random word positions."""
    enc = Evt3Encoder()
    payloads, parts, trigs = [], [], []
    for k in range(n_packets):
        a = t0 + k * 1000
        e = np.zeros(rng.poisson(per_packet), EVENT_DTYPE)
        e['t'] = rng.integers(a, a + 1000, e.size)
        e['x'], e['y'] = rng.integers(0, width, e.size), rng.integers(0, height, e.size)
        e['p'] = rng.integers(0, 2, e.size)
        e = e[np.lexsort((e['x'], e['p'], e['y'], e['t']))]
        near = ((e['t'][1:] == e['t'][:-1]) & (e['y'][1:] == e['y'][:-1])
                & (e['p'][1:] == e['p'][:-1]) & (np.diff(e['x'].astype(int)) < 12))
        e = e[np.concatenate([[True], ~near])]
        tr = np.zeros(2, TRIGGER_DTYPE)
        tr['t'], tr['edge'] = (a + 250, a + 750), (1, 0)
        w = np.frombuffer(enc.encode(e, tr), '<u2')
        assert not np.isin(w >> 12, (0x3, 0x4, 0x5)).any()  # no vector word
        w = np.insert(w, np.sort(rng.integers(0, w.size + 1, others)), np.uint16(OTHERS << 12))
        payloads.append(w.tobytes())
        parts.append(e)
        trigs.append(tr)
    return payloads, np.concatenate(parts), np.concatenate(trigs), others * n_packets


@pytest.mark.parametrize('keep_events', [False, True])
def test_real_like_stream_through_the_node_input_path(rng, keep_events):
    payloads, events, triggers, n_others = real_like(rng, 70)
    inp = EventInput(params=InputParams(keep_events=keep_events))
    out = []
    for seq, p in enumerate(payloads):
        stamp = OFFSET_NS + (1_234_000 + seq * 1000) * 1000 + 300_000
        out += inp.push_packet(stamp, seq, WIDTH, HEIGHT, 'evt3', 0, False, in_message(p))
    out += inp.flush()
    grid, cfg = binning(WIDTH, HEIGHT), EventTensorConfig()
    assert sum(w.n_events for w in out) == events.size
    for w in out:
        mine = events[(events['t'] >= w.t_start_us) & (events['t'] < w.t_end_us)]
        assert w.n_events == mine.size
        np.testing.assert_array_equal(w.frame[0], scale_counts(bin_events(mine, grid), cfg))
        if keep_events:  # (in stream order: the encoder's, time then y, p, x)
            np.testing.assert_array_equal(w.events, mine)
    c = inp.decoder_counters
    assert c.other_words == n_others and c.dropped_events == 0 and c.unknown_words == 0
    assert c.triggers_no_time == 0
    assert inp.stats.packets == len(payloads) and inp.stats.bad_packets == 0
    # The decoder's own output: the same events, and the triggers the encoder wrote.
    ev, tr = Evt3Decoder(WIDTH, HEIGHT).decode(b''.join(payloads))
    np.testing.assert_array_equal(ev, events)
    np.testing.assert_array_equal(tr, triggers)


def dense_packets(rng, t0, n_packets, width, height):
    """1 ms packets of rows of events (vector words), on the whole sensor."""
    enc = Evt3Encoder()
    out = []
    for k in range(n_packets):
        a = t0 + k * 1000
        rows = []
        for t in range(a, a + 1000, 50):
            y = int(rng.integers(0, height))
            x = np.unique(rng.integers(0, width, 40))
            e = np.zeros(x.size, EVENT_DTYPE)
            e['x'], e['y'], e['t'], e['p'] = x, y, t, int(rng.integers(0, 2))
            rows.append(e)
        out.append(enc.encode(np.concatenate(rows)))
    return out


@pytest.mark.parametrize(('width', 'height'), [(640, 480), (320, 320), (346, 260)])
def test_sparse_then_vectors_then_sparse_split_anywhere(rng, width, height):
    # The address loop hands over to the vector loop at the first vector word of a call,
    # and back at the next call: whole streams switching between the two, cut into
    # packets at any word (not only between groups), give the windows and counts of
    # decoding to events and binning those.
    size = {'width': width, 'height': height}
    sparse_a = real_like(rng, 30, per_packet=400, **size)[0]
    dense = dense_packets(rng, 1_264_000, 30, width, height)
    sparse_b = real_like(rng, 30, per_packet=400, t0=1_294_000, **size)[0]
    # One encoder per part: each part starts with its own TIME_HIGH + TIME_LOW.
    stream = np.frombuffer(b''.join(sparse_a + dense + sparse_b), '<u2')
    cfg = EventTensorConfig()
    ref = Evt3Decoder(width, height)
    events, _ = ref.decode(stream)
    expected = WindowBuilder(cfg, width, height).push_events(events)
    dec, wb = StreamDecoder(), WindowBuilder(cfg, width, height)
    got = []
    for part in np.split(stream, np.sort(rng.integers(0, stream.size, 120))):
        got += wb.push_evt3(dec, dec.check('evt3', width, height, in_message(part.tobytes())))
    assert len(expected) > 3
    assert [w.index for w in got] == [w.index for w in expected]
    for a, b in zip(expected, got, strict=True):
        np.testing.assert_array_equal(a.counts, b.counts)
        assert (a.n_on, a.n_off) == (b.n_on, b.n_off)
    assert dec.counters == ref.counters
    assert dec.evt3.time_us == ref.time_us


# Hypothesis: groups as a sensor writes them, on the sensor, among other words.
small_y = st.integers(0, 479)
small_x = st.integers(0, 639)
group = st.one_of(
    st.builds(lambda low, y, x, p: [0x6000 | low, y, 0x2000 | p << 11 | x],
              st.integers(0, 0xFFF), small_y, small_x, st.integers(0, 1)),
    st.builds(lambda y, x, p: [y, 0x2000 | p << 11 | x], small_y, small_x, st.integers(0, 1)),
    st.builds(lambda x, p: [0x2000 | p << 11 | x], small_x, st.integers(0, 1)),
    st.builds(lambda high: [0x8000 | high], st.integers(0, 0xFFF)),
    st.sampled_from([[0xA101], [0xE000], [0x7000], [0xF000], [0x9999], [0x6FFF]]),
)
stream_st = st.builds(lambda high, low, y, rest: [0x8000 | high, 0x6000 | low, y]
                      + [w for g in rest for w in g],
                      st.integers(0, 0xFFF), st.integers(0, 0xFFF), small_y,
                      st.lists(group, max_size=400))


@settings(max_examples=120, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(stream=stream_st, cuts=st.lists(st.integers(0, 1300), max_size=6),
       window_us=st.sampled_from([1_000, 20_000]))
def test_any_address_stream_fused_equals_decode_then_bin(stream, cuts, window_us):
    w = np.array(stream, dtype='<u2')
    cfg = EventTensorConfig(window_us=window_us)
    ref = Evt3Decoder(WIDTH, HEIGHT)
    events, _ = ref.decode(w)
    expected = WindowBuilder(cfg, WIDTH, HEIGHT).push_events(events)
    dec, wb = StreamDecoder(), WindowBuilder(cfg, WIDTH, HEIGHT)
    got = []
    bounds = [0, *sorted(min(c, w.size) for c in cuts), w.size]
    for a, b in zip(bounds[:-1], bounds[1:]):
        got += wb.push_evt3(dec, dec.check('evt3', WIDTH, HEIGHT, w[a:b].tobytes()))
    assert [r.index for r in got] == [r.index for r in expected]
    for a, b in zip(expected, got, strict=True):
        np.testing.assert_array_equal(a.counts, b.counts)
        assert (a.n_on, a.n_off) == (b.n_on, b.n_off)
    assert dec.counters == ref.counters


# ------------------------------------------------------------------ payload_view, kernel


def test_payload_view_passes_byte_buffers_as_they_are():
    data = words(0x8001, 0x6002)
    view = in_message(data)
    assert payload_view(view) is view  # the CDR reader's view, as it is
    assert payload_view(data).obj is data  # bytes: a view of them (one compiled kernel)
    assert payload_view(bytearray(data)).tolist() == [0x8001, 0x6002]  # numpy's view
    assert payload_view(memoryview(np.array([0x8001, 0x6002], '<u2'))).tolist() == [
        0x8001, 0x6002]  # (a memoryview of words, not bytes)
    with pytest.raises(DecodeError, match='evt3 payload has an odd byte count 3'):
        payload_view(b'abc')
    with pytest.raises(DecodeError, match='odd byte count 5'):
        payload_view(in_message(bytes(5)))


def test_kernel_same_result_from_bytes_memoryview_and_words(rng):
    payload = b''.join(real_like(rng, 3)[0])
    table = binning(WIDTH, HEIGHT).table
    results = []
    for given_as in (payload, in_message(payload), np.frombuffer(payload, '<u2')):
        state = np.zeros(16, np.int64)
        hist = np.zeros(80 * 80 + HIST_PAD, np.int32)
        info = np.zeros(INFO_SIZE, np.int64)
        info[INFO_T_END], info[INFO_T_LATE], info[INFO_T_RESET] = 1 << 62, -(1 << 62), -(1 << 62)
        assert bin_kernel(given_as, 0, state, table, hist, info) == (len(payload) // 2, 0)
        results.append((state, hist, info))
    for state, hist, info in results[1:]:
        np.testing.assert_array_equal(state, results[0][0])
        np.testing.assert_array_equal(hist, results[0][1])
        np.testing.assert_array_equal(info, results[0][2])


def test_frame_stack_never_writes_an_array_it_returned():
    one = FrameStack(1, 4)
    a = one.push(np.ones((4, 4), np.float32))
    one.clear()
    b = one.push(np.full((4, 4), 2, np.float32))
    assert (a == 1).all() and (b == 2).all() and a.shape == (1, 4, 4)
    two = FrameStack(2, 4)
    c = two.push(np.ones((4, 4), np.float32))
    c[:] = 7  # the caller's copy: the stack keeps its own
    d = two.push(np.full((4, 4), 2, np.float32))
    assert (d[0] == 1).all() and (d[1] == 2).all()
    two.clear()
    assert (d[0] == 1).all()


def test_bytes_and_a_view_into_a_message_run_one_compiled_kernel():
    # The engine's warm-up pushes bytes; the node then gets views into CDR messages: the
    # warm-up must have loaded the kernel those run (a first load holds the GIL).
    inp = EventInput()
    inp.push_packet(OFFSET_NS, 0, WIDTH, HEIGHT, 'evt3', 0, False, HAND)
    compiled = set(bin_kernel.signatures)
    inp.push_packet(OFFSET_NS + 1_000_000, 1, WIDTH, HEIGHT, 'evt3', 0, False, in_message(NEXT))
    assert set(bin_kernel.signatures) == compiled
