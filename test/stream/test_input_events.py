"""EventInput with ``keep_events``: each window carries exactly its own CD events at full
resolution (for the tracker's refinement), whatever the packets' cut, after lost packets
and a sensor-time reset, and the held events stay bounded."""

from __future__ import annotations

import numpy as np
import pytest
from test_input import make_events, packets, push

from eva_ros.errors import ConfigError, DecodeError
from eva_ros.events import EVENT_DTYPE
from eva_ros.stream.decode import StreamDecoder
from eva_ros.stream.evt3 import Evt3Encoder
from eva_ros.stream.input import EventInput, InputParams
from eva_ros.stream.windows import EventTensorConfig

W_US = 20_000


def keyed(ev):
    """Events as a sorted list of (t, x, y, p): the decoder orders events within 1 us
    its own way."""
    return sorted(zip(ev['t'].tolist(), ev['x'].tolist(), ev['y'].tolist(),
                      ev['p'].tolist()))


def make(keep=True, **params):
    return EventInput(EventTensorConfig(), params=InputParams(keep_events=keep, **params))


@pytest.mark.parametrize('packet_us', [1000, 7000, 45_000])
def test_each_window_carries_its_own_events(packet_us):
    rng = np.random.default_rng(3)
    ev = make_events(rng, 0, 200_000, 30_000)
    out = push(make(), packets(ev, packet_us))
    assert [w.index for w in out] == list(range(len(out))) and len(out) >= 8
    for w in out:
        mine = ev[(ev['t'] >= w.t_start_us) & (ev['t'] < w.t_end_us)]
        assert w.events is not None and w.events.dtype == EVENT_DTYPE
        assert keyed(w.events) == keyed(mine)
        assert len(w.events) == w.n_events


def test_without_keep_events_windows_carry_none():
    ev = make_events(np.random.default_rng(4), 0, 100_000, 5000)
    out = push(make(keep=False), packets(ev))
    assert out and all(w.events is None for w in out)


def test_lost_packets_resync_both_decoders():
    rng = np.random.default_rng(5)
    ev = make_events(rng, 0, 120_000, 12_000)
    pkts = packets(ev)
    del pkts[30:33]  # three packets lost: both decoders resync on the next TIME_HIGH
    inp = make()
    out = push(inp, pkts)
    assert inp.stats.lost_packets == 3
    for w in out:  # what each window counted is what it carries
        assert len(w.events) == w.n_events


def test_sensor_time_reset_keeps_windows_consistent():
    rng = np.random.default_rng(6)
    first = make_events(rng, 0, 100_000, 8000)
    second = make_events(rng, 0, 100_000, 8000)
    enc = Evt3Encoder()
    pkts = packets(first, encoder=enc)
    enc.reset()
    later = [(s + 10**9, q + len(pkts), p) for s, q, p in packets(second, encoder=enc)]
    out = push(make(), pkts + later)
    assert out
    for w in out:
        assert len(w.events) <= w.n_events
        assert (w.events['t'] >= w.t_start_us).all() and (w.events['t'] < w.t_end_us).all()


def test_held_events_are_bounded_and_counted():
    ev = make_events(np.random.default_rng(7), 0, 60_000, 20_000)
    inp = make(max_kept_events=1000)
    out = push(inp, packets(ev))
    assert inp.stats.events_not_kept > 0
    assert all(len(w.events) <= 1000 + 400 for w in out)  # a packet's worth over the cap
    with pytest.raises(ConfigError, match='max_kept_events'):
        InputParams(max_kept_events=0)


def test_stream_decoder_decode_words_is_the_streams_decoder():
    ev = make_events(np.random.default_rng(8), 0, 5000, 500)
    payload = Evt3Encoder().encode(ev)
    d = StreamDecoder()
    assert keyed(d.decode_words(d.check('evt3', 320, 320, payload))) == keyed(ev)
    mono = StreamDecoder()
    words = mono.check('mono', 320, 320, np.zeros(8, np.uint8))
    with pytest.raises(DecodeError, match="decode_words on a stream of encoding 'mono'"):
        mono.decode_words(words)
