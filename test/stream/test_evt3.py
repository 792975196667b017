"""EVT3 decoder and encoder.

The decoder tests are known-answer tests: each input is a hand-built word sequence and
the expected events are worked out word by word from the format description
(shared/reference/events.md), never from the encoder.
"""

import numpy as np
import pytest

from eva_ros.errors import DecodeError
from eva_ros.events import EVENT_DTYPE, TRIGGER_DTYPE
from eva_ros.stream.evt3 import Evt3Decoder, Evt3Encoder, decode_evt3, encode_evt3


def words(*ws: int) -> bytes:
    """Pack 16-bit words little-endian, as a payload."""
    return np.array(ws, dtype='<u2').tobytes()


def th(v):  # TIME_HIGH
    return 0x8000 | v


def tl(v):  # TIME_LOW
    return 0x6000 | v


def ay(y):  # ADDR_Y
    return 0x0000 | y


def ax(x, p):  # ADDR_X
    return 0x2000 | (p << 11) | x


def vb(x, p):  # VECT_BASE_X
    return 0x3000 | (p << 11) | x


def v12(mask):
    return 0x4000 | mask


def v8(mask):
    return 0x5000 | mask


def trig(channel, edge):
    return 0xA000 | (channel << 8) | edge


def ev(*rows):
    """Expected events from (x, y, p, t) tuples."""
    return np.array(list(rows), dtype=EVENT_DTYPE)


def assert_events(got, expected):
    assert got.dtype == EVENT_DTYPE
    np.testing.assert_array_equal(got, expected)


def test_addr_x_event_at_current_y_and_time():
    # TIME_HIGH 0x001 + TIME_LOW 0x234 -> t = 0x001234 us = 4660 us.
    payload = words(th(0x001), tl(0x234), ay(5), ax(7, 1), ax(9, 0))
    events, triggers = decode_evt3(payload, 320, 320)
    assert_events(events, ev((7, 5, 1, 4660), (9, 5, 0, 4660)))
    assert triggers.size == 0


def test_vectors_advance_base_x():
    # base 10 OFF; VECT_12 mask 0b1000_0000_0101 -> x 10, 12, 21; base -> 22;
    # VECT_8 mask 0b1000_0001 -> x 22, 29; base -> 30; VECT_12 mask 1 -> x 30.
    payload = words(th(0), tl(100), ay(3), vb(10, 0), v12(0b100000000101), v8(0b10000001), v12(1))
    events, _ = decode_evt3(payload, 320, 320)
    assert_events(
        events,
        ev(*[(x, 3, 0, 100) for x in (10, 12, 21, 22, 29, 30)]),
    )


def test_vect_8_ignores_bits_8_to_11():
    # Bits 11-8 of a VECT_8 word are not part of its mask.
    payload = words(th(0), tl(1), ay(0), vb(0, 1), v8(0xF01), v8(0x002))
    events, _ = decode_evt3(payload, 320, 320)
    assert_events(events, ev((0, 0, 1, 1), (9, 0, 1, 1)))


def test_addr_x_polarity_is_its_own_and_base_x_unchanged():
    # ADDR_X carries its own polarity and does not move the vector base.
    payload = words(th(0), tl(2), ay(1), vb(100, 1), ax(5, 0), v12(0b1))
    events, _ = decode_evt3(payload, 320, 320)
    assert_events(events, ev((5, 1, 0, 2), (100, 1, 1, 2)))


def test_addr_y_system_bit_ignored():
    payload = words(th(0), tl(0), ay(0x800 | 7), ax(1, 1))
    events, _ = decode_evt3(payload, 320, 320)
    assert_events(events, ev((1, 7, 1, 0)))


def test_time_low_alone_changes_only_low_bits():
    # 0x005_123 then TIME_LOW 0x124 -> 0x005124; TIME_HIGH 0x006 keeps low -> 0x006124.
    payload = words(th(5), tl(0x123), ay(0), ax(0, 1), tl(0x124), ax(1, 1), th(6), ax(2, 1))
    events, _ = decode_evt3(payload, 320, 320)
    assert_events(events, ev((0, 0, 1, 0x5123), (1, 0, 1, 0x5124), (2, 0, 1, 0x6124)))


def test_events_before_first_time_words_dropped():
    dec = Evt3Decoder(320, 320)
    # No time at all: ADDR_X and a 3-event VECT_12 dropped; after TIME_HIGH only
    # (no TIME_LOW yet) still dropped; after TIME_LOW 5 the event has t = 0x000005.
    payload = words(ay(1), ax(3, 1), vb(0, 0), v12(0b111), th(0), ax(4, 1), tl(5), ax(6, 0))
    events, _ = dec.decode(payload)
    assert_events(events, ev((6, 1, 0, 5)))
    assert dec.counters.dropped_no_time == 5
    assert dec.counters.dropped_events == 5


def test_events_before_first_address_dropped():
    # Time is valid, but no ADDR_Y yet: its row is unknown; no VECT_BASE_X yet: its x.
    dec = Evt3Decoder(320, 320)
    events, _ = dec.decode(words(th(0), tl(9), ax(3, 1), v12(0b11), ay(2), v12(0b1), ax(4, 0)))
    assert_events(events, ev((4, 2, 0, 9)))
    assert dec.counters.dropped_no_address == 4


def test_out_of_range_dropped():
    dec = Evt3Decoder(320, 240)
    payload = words(
        th(0), tl(1),
        ay(240), ax(5, 1),          # y = height: dropped
        ay(3), ax(320, 1),          # x = width: dropped
        vb(316, 1), v12(0xFFF),     # x 316..319 kept, 320..327 dropped
        ax(319, 0),                 # last column kept
    )  # fmt: skip
    events, _ = dec.decode(payload)
    expected = [(x, 3, 1, 1) for x in range(316, 320)] + [(319, 3, 0, 1)]
    assert_events(events, ev(*expected))
    assert dec.counters.dropped_out_of_range == 10


def test_unknown_and_other_words_skipped():
    dec = Evt3Decoder(320, 320)
    payload = words(
        0x9999, th(0), 0x9999, tl(3), 0x1ABC, ay(2), 0xB000, 0xC123, 0xD000,
        ax(1, 1), 0xE123, 0x7FFF, 0xF000, ax(2, 1),
    )  # fmt: skip
    events, _ = dec.decode(payload)
    assert_events(events, ev((1, 2, 1, 3), (2, 2, 1, 3)))
    assert dec.counters.unknown_words == 6
    assert dec.counters.other_words == 3


def test_ext_trigger_kept_apart():
    dec = Evt3Decoder(320, 320)
    # A trigger before any time word is dropped; then channel 3 rising, channel 15
    # falling at t = 0x002010.
    payload = words(trig(1, 1), th(2), tl(0x010), trig(3, 1), ay(0), ax(0, 1), trig(15, 0))
    events, triggers = dec.decode(payload)
    assert_events(events, ev((0, 0, 1, 0x2010)))
    np.testing.assert_array_equal(
        triggers, np.array([(0x2010, 3, 1), (0x2010, 15, 0)], dtype=TRIGGER_DTYPE)
    )
    assert dec.counters.triggers_no_time == 1


def test_long_vect_12_run_full_row():
    # A full 320-pixel row: 26 VECT_12 words (312 pixels) then one VECT_8 (8 pixels).
    payload = words(th(1), tl(0), ay(100), vb(0, 1), *[v12(0xFFF)] * 26, v8(0xFF))
    events, _ = decode_evt3(payload, 320, 320)
    expected = np.zeros(320, dtype=EVENT_DTYPE)
    expected['x'] = np.arange(320)
    expected['y'] = 100
    expected['p'] = 1
    expected['t'] = 4096
    assert_events(events, expected)


def test_time_wrap_carried_across_packets():
    dec = Evt3Decoder(320, 320)
    # 0xFFFFFE us, then the counter wraps: 0x000001 is 2^24 + 1 us.
    e1, _ = dec.decode(words(th(0xFFF), tl(0xFFE), ay(1), ax(1, 1)))
    e2, _ = dec.decode(words(th(0x000), tl(0x001), ax(2, 1)))
    e3, _ = dec.decode(words(ax(3, 0)))  # state (y, time) carried over
    assert_events(e1, ev((1, 1, 1, 0xFFFFFE)))
    assert_events(e2, ev((2, 1, 1, (1 << 24) + 1)))
    assert_events(e3, ev((3, 1, 0, (1 << 24) + 1)))
    assert dec.counters.time_wraps == 1
    # A second wrap adds another 2^24 us.
    dec.decode(words(th(0x900)))
    e4, _ = dec.decode(words(th(0x100), tl(0), ax(4, 1)))
    assert_events(e4, ev((4, 1, 1, (2 << 24) + 0x100000)))
    assert dec.counters.time_wraps == 2


def test_small_backward_time_high_is_not_a_wrap():
    dec = Evt3Decoder(320, 320)
    # TIME_HIGH 0x010 then 0x00F: one step back (a bit error), not 16.7 s forward.
    events, _ = dec.decode(words(th(0x010), tl(0), ay(0), ax(0, 1), th(0x00F), ax(1, 1)))
    assert_events(events, ev((0, 0, 1, 0x10000), (1, 0, 1, 0xF000)))
    assert dec.counters.time_wraps == 0
    assert dec.counters.time_backsteps == 1


def test_state_carries_over_every_split():
    payload = words(
        th(3), tl(7), ay(4), vb(20, 1), v12(0b11), ax(50, 0), v8(0b1), tl(8), ay(5), v12(1)
    )
    whole, _ = decode_evt3(payload, 320, 320)
    # base 20 -> x 20, 21; base 32 after VECT_12 -> x 32; base 40 after VECT_8 -> x 40.
    t = 0x003007
    expected = ev((20, 4, 1, t), (21, 4, 1, t), (50, 4, 0, t), (32, 4, 1, t), (40, 5, 1, t + 1))
    assert_events(whole, expected)
    for cut in range(0, len(payload) + 1, 2):
        dec = Evt3Decoder(320, 320)
        a, _ = dec.decode(payload[:cut])
        b, _ = dec.decode(payload[cut:])
        assert_events(np.concatenate([a, b]), whole)


def test_reset_forgets_time_and_counters():
    dec = Evt3Decoder(320, 320)
    dec.decode(words(th(0), tl(0), ay(0), ax(400, 1)))
    assert dec.counters.dropped_out_of_range == 1
    dec.reset()
    assert dec.counters.dropped_events == 0
    events, _ = dec.decode(words(ax(1, 1)))
    assert events.size == 0
    assert dec.counters.dropped_no_time == 1


def test_resync_address_drops_until_next_addr_y():
    dec = Evt3Decoder(320, 320)
    dec.decode(words(th(0), tl(0), ay(9), ax(1, 1)))
    dec.resync_address()
    events, _ = dec.decode(words(ax(2, 1), ay(10), ax(3, 1)))
    assert_events(events, ev((3, 10, 1, 0)))
    assert dec.counters.dropped_no_address == 1


def test_resync_drops_until_next_time_high_after_lost_packets():
    # Packet 1 sets high 1 (4096 us); the lost packet held TIME_HIGH 2 and 3; packet 3
    # goes on with TIME_LOW 5 under the stale high: without resync that event would be
    # stamped 4096 + 5 us, 8 ms in the past. With resync it is dropped, and events count
    # again from the next TIME_HIGH (4 -> 16384 us).
    dec = Evt3Decoder(320, 320)
    events, _ = dec.decode(words(th(1), tl(0), ay(9), ax(1, 1)))
    assert_events(events, ev((1, 9, 1, 4096)))
    dec.resync()
    events, _ = dec.decode(words(tl(5), ay(9), ax(2, 0), th(4), tl(6), ax(3, 1)))
    assert_events(events, ev((3, 9, 1, 4 * 4096 + 6)))
    assert dec.counters.dropped_no_time == 1


def test_resync_still_detects_a_wrap():
    # high 0xFF0 before the loss, 0x001 after: a wrap (a step back of more than half the
    # range), so the time is 2^24 + 4096 + 2 us, not 4096 + 2.
    dec = Evt3Decoder(320, 320)
    dec.decode(words(th(0xFF0), tl(0), ay(0), ax(0, 1)))
    dec.resync()
    events, _ = dec.decode(words(th(0x001), tl(2), ay(0), ax(0, 1)))
    assert_events(events, ev((0, 0, 1, (1 << 24) + 4096 + 2)))


def test_accepts_buffer_types():
    payload = words(th(0), tl(1), ay(0), ax(1, 1))
    for obj in (payload, bytearray(payload), memoryview(payload), np.frombuffer(payload, 'u1')):
        events, _ = decode_evt3(obj, 320, 320)
        assert events.size == 1


def test_odd_byte_count_raises_naming_count():
    dec = Evt3Decoder(320, 320)
    with pytest.raises(DecodeError, match='odd byte count 3'):
        dec.decode(b'\x01\x80\x00')


def test_bad_sensor_size_raises():
    with pytest.raises(DecodeError, match='sensor size 0x320'):
        Evt3Decoder(0, 320)


# ----------------------------------------------------------------------------- encoder


def test_encoder_known_words():
    events = ev(
        (7, 5, 1, 0x1234), (8, 5, 1, 0x1234), (9, 5, 1, 0x1234), (50, 5, 1, 0x1234),
        (60, 5, 1, 0x1235),
        (60, 6, 0, 0x2235),
    )  # fmt: skip
    got = np.frombuffer(encode_evt3(events), dtype='<u2').tolist()
    expected = [
        th(0x001), tl(0x234),            # the stream starts with both time words
        ay(5), vb(7, 1), v8(0b111),      # x 7, 8, 9: a vector
        ax(50, 1),                       # isolated: ADDR_X
        tl(0x235), ax(60, 1),            # only the low bits changed, same y
        th(0x002), ay(6), ax(60, 0),     # only the high bits changed
    ]  # fmt: skip
    assert got == expected


def test_encoder_vect_12_and_base_reuse():
    # x 0..11 -> one VECT_12; x 12, 20, 21 fall in the next 12 pixels: a second VECT_12.
    events = ev(*[(x, 0, 0, 0) for x in range(12)], *[(x, 0, 0, 0) for x in (12, 20, 21)])
    got = np.frombuffer(encode_evt3(events), dtype='<u2').tolist()
    assert got == [th(0), tl(0), ay(0), vb(0, 0), v12(0xFFF), v12(0b1100000001)]
    # The next microsecond continues at x 12, where the base already is: no VECT_BASE_X.
    events = ev(*[(x, 0, 0, 0) for x in range(12)], (12, 0, 0, 1), (13, 0, 0, 1))
    got = np.frombuffer(encode_evt3(events), dtype='<u2').tolist()
    assert got == [th(0), tl(0), ay(0), vb(0, 0), v12(0xFFF), tl(1), v8(0b11)]


def test_encoder_triggers_interleaved():
    events = ev((1, 1, 1, 10), (2, 1, 1, 30))
    triggers = np.array([(20, 2, 1)], dtype=TRIGGER_DTYPE)
    got = np.frombuffer(encode_evt3(events, triggers), dtype='<u2').tolist()
    assert got == [th(0), tl(10), ay(1), ax(1, 1), tl(20), trig(2, 1), tl(30), ax(2, 1)]


def test_encoder_later_packets_carry_state():
    enc = Evt3Encoder()
    first = enc.encode(ev((1, 2, 1, 100)))
    second = enc.encode(ev((3, 2, 1, 100)))
    assert np.frombuffer(first, '<u2').tolist() == [th(0), tl(100), ay(2), ax(1, 1)]
    assert np.frombuffer(second, '<u2').tolist() == [ax(3, 1)]
    enc.reset()
    assert np.frombuffer(enc.encode(ev((3, 2, 1, 100))), '<u2').tolist()[:2] == [th(0), tl(100)]


def test_encoder_rejects_bad_input():
    with pytest.raises(ValueError, match='not sorted by t'):
        encode_evt3(ev((1, 1, 1, 10), (1, 1, 1, 5)))
    with pytest.raises(ValueError, match='above 2047'):
        encode_evt3(ev((2048, 1, 1, 10)))
    with pytest.raises(ValueError, match='events must have EVENT_DTYPE'):
        encode_evt3(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match='triggers must have TRIGGER_DTYPE'):
        encode_evt3(ev((1, 1, 1, 10)), np.zeros(1, dtype=EVENT_DTYPE))
    with pytest.raises(ValueError, match='trigger channel 16 above 15'):
        encode_evt3(ev((1, 1, 1, 10)), np.array([(10, 16, 1)], dtype=TRIGGER_DTYPE))
    enc = Evt3Encoder()
    enc.encode(ev((1, 1, 1, 10)))
    with pytest.raises(ValueError, match='time 5 us is before the stream time 10 us'):
        enc.encode(ev((1, 1, 1, 5)))


def canonical(events):
    return events[np.lexsort((events['x'], events['p'], events['y'], events['t']))]


def random_events(rng, n, t_span, width=320, height=320):
    events = np.zeros(n, dtype=EVENT_DTYPE)
    events['t'] = np.sort(rng.integers(0, t_span, n))
    events['x'] = rng.integers(0, width, n)
    events['y'] = rng.integers(0, height, n)
    events['p'] = rng.integers(0, 2, n)
    return events


def dense_rows(rng, n_rows, t0):
    """Dense row segments, as an edge of a fast ball makes (long vector runs)."""
    parts = []
    for r in range(n_rows):
        x0 = int(rng.integers(0, 200))
        xs = np.arange(x0, x0 + int(rng.integers(10, 120)))
        xs = xs[rng.random(xs.size) < 0.8]
        part = np.zeros(xs.size, dtype=EVENT_DTYPE)
        part['x'] = xs
        part['y'] = rng.integers(0, 320)
        part['p'] = rng.integers(0, 2)
        part['t'] = t0 + r // 3
        parts.append(part)
    return np.concatenate(parts)


def test_round_trip_exact(rng):
    events = canonical(np.concatenate([random_events(rng, 5000, 50_000), dense_rows(rng, 300, 0)]))
    events = canonical(events)
    got, _ = decode_evt3(encode_evt3(events), 320, 320)
    assert_events(got, events)


def test_round_trip_duplicates_and_unsorted_within_microsecond(rng):
    events = random_events(rng, 3000, 200, width=30, height=4)
    got, _ = decode_evt3(encode_evt3(events), 320, 320)
    assert_events(got, canonical(events))


def test_round_trip_streamed_across_wraps_and_gaps(rng):
    # 60 s of sensor time with gaps up to 9 s: several wraps, and gaps longer than half
    # the counter range, which the encoder bridges with intermediate TIME_HIGH words.
    events = random_events(rng, 4000, 60_000_000)
    events['t'][2000:] += 9_000_000
    events = canonical(events)
    triggers = np.zeros(50, dtype=TRIGGER_DTYPE)
    triggers['t'] = np.sort(rng.integers(0, 69_000_000, 50))
    triggers['channel'] = rng.integers(0, 16, 50)
    triggers['edge'] = rng.integers(0, 2, 50)
    enc, dec = Evt3Encoder(), Evt3Decoder(320, 320)
    got_e, got_t = [], []
    edges = np.arange(0, 70_000_001, 1_000_000)
    for a, b in zip(edges[:-1], edges[1:]):
        e = events[(events['t'] >= a) & (events['t'] < b)]
        t = triggers[(triggers['t'] >= a) & (triggers['t'] < b)]
        out_e, out_t = dec.decode(enc.encode(e, t))
        got_e.append(out_e)
        got_t.append(out_t)
    assert_events(np.concatenate(got_e), events)
    np.testing.assert_array_equal(np.concatenate(got_t), triggers)
    assert dec.counters.time_wraps == 69_000_000 // (1 << 24)
    assert dec.counters.dropped_events == 0
