"""Packet decoding from raw fields: dispatch, 'mono', legacy arrays."""

import numpy as np
import pytest

from eva_ros.bag.types import typestore
from eva_ros.errors import DecodeError
from eva_ros.events import EVENT_DTYPE
from eva_ros.stream.decode import (
    GeometryError,
    StreamChangedError,
    StreamDecoder,
    UnknownEncodingError,
    decode_legacy_array,
    decode_mono,
)
from eva_ros.stream.evt3 import INFO_SIZE, encode_evt3, payload_words
from eva_ros.stream.windows import binning


def mono_word(p, y, x, dt_ns):
    return (p << 63) | (y << 48) | (x << 32) | dt_ns


def test_mono_known_answer():
    # time_base 5 s; dt 1500 ns -> 5_000_001.5 us -> 5_000_001 us (floor).
    raw = [mono_word(1, 7, 300, 1500), mono_word(0, 319, 0, 4_000_000_000), mono_word(1, 2, 320, 0)]
    payload = np.array(raw, dtype='<u8').tobytes()
    events = decode_mono(payload, 320, 320, 5_000_000_000)
    expected = np.array(
        [(300, 7, 1, 5_000_001), (0, 319, 0, 9_000_000)], dtype=EVENT_DTYPE
    )  # the third is at x = 320 = width: dropped
    np.testing.assert_array_equal(events, expected)


def test_mono_truncated():
    with pytest.raises(DecodeError, match='mono payload byte count 12 is not a multiple of 8'):
        decode_mono(bytes(12), 320, 320, 0)


def test_stream_decoder_dispatch_evt3(rng):
    events = np.zeros(100, dtype=EVENT_DTYPE)
    events['t'] = np.arange(100) * 10
    events['x'] = rng.integers(0, 320, 100)
    events['y'] = rng.integers(0, 320, 100)
    events['p'] = 1
    dec = StreamDecoder()
    got, triggers = dec.decode('evt3', 320, 320, 0, encode_evt3(events))
    np.testing.assert_array_equal(got, events)
    assert triggers.size == 0


def test_stream_decoder_mono_and_counters():
    payload = np.array([mono_word(1, 1, 1, 1000), mono_word(1, 1, 999, 0)], '<u8').tobytes()
    dec = StreamDecoder()
    events, _ = dec.decode('mono', 320, 320, 0, payload)
    assert events['t'].tolist() == [1]
    assert dec.counters.dropped_out_of_range == 1


def test_stream_decoder_errors():
    dec = StreamDecoder()
    with pytest.raises(DecodeError, match="unknown encoding 'libcaer'"):
        dec.decode('libcaer', 320, 320, 0, b'')
    with pytest.raises(DecodeError, match='sensor size 0x320 is out of 1..2048'):
        dec.decode('evt3', 0, 320, 0, b'')
    dec.decode('evt3', 320, 320, 0, b'')
    with pytest.raises(DecodeError, match='sensor size changed from 320x320 to 640x480'):
        dec.decode('evt3', 640, 480, 0, b'')
    with pytest.raises(DecodeError, match="encoding changed from 'evt3' to 'mono'"):
        dec.decode('mono', 320, 320, 0, b'')
    with pytest.raises(DecodeError, match='odd byte count 5'):
        dec.decode('evt3', 320, 320, 0, bytes(5))
    dec.reset()
    dec.decode('mono', 640, 480, 0, b'')


def test_stream_decoder_check_kinds_and_words():
    dec = StreamDecoder()
    known = r"unknown encoding 'evt4' \(known: evt3, mono\)"
    with pytest.raises(UnknownEncodingError, match=known):
        dec.check('evt4', 320, 320, b'')
    with pytest.raises(GeometryError, match='sensor size 320x4096 is out of 1..2048'):
        dec.check('evt3', 320, 4096, b'')
    with pytest.raises(DecodeError, match='odd byte count 3'):
        dec.check('evt3', 320, 320, bytes(3))
    assert dec.encoding is None and dec.evt3 is None  # a bad first packet starts nothing
    payload = np.array([0x8001, 0x6002], '<u2').tobytes()
    words = dec.check('evt3', 320, 320, payload)
    assert words.obj is payload  # a view of the bytes: the fused kernel reads them as words
    assert payload_words(words).tolist() == [0x8001, 0x6002]
    assert dec.check('evt3', 320, 320, bytearray(payload)).tolist() == [0x8001, 0x6002]
    assert (dec.encoding, dec.width, dec.height) == ('evt3', 320, 320)
    with pytest.raises(StreamChangedError, match='sensor size changed from 320x320 to 640x480'):
        dec.check('evt3', 640, 480, b'')
    with pytest.raises(StreamChangedError, match="encoding changed from 'evt3' to 'mono'"):
        dec.check('mono', 320, 320, b'')
    mono = StreamDecoder()
    assert mono.check('mono', 320, 320, bytes(16)).dtype == np.dtype('<u8')
    with pytest.raises(DecodeError, match='mono payload byte count 12 is not a multiple of 8'):
        mono.check('mono', 320, 320, bytes(12))


def test_stream_decoder_bins_evt3_only():
    grid = binning(320, 320)
    hist = np.zeros(80 * 80 + 16, np.int32)
    info = np.zeros(INFO_SIZE, np.int64)
    mono = StreamDecoder()
    words = mono.check('mono', 320, 320, b'')
    with pytest.raises(DecodeError, match="bin_evt3 on a stream of encoding 'mono', not evt3"):
        mono.bin_evt3(words, 0, grid.table, hist, info)
    mono.resync()  # nothing to forget in a 'mono' stream


@pytest.mark.parametrize('pkg', ['dvs_msgs', 'prophesee_event_msgs'])
def test_legacy_array(pkg):
    store = typestore()
    event_cls = store.types[f'{pkg}/msg/Event']
    array_cls = store.types[f'{pkg}/msg/EventArray']
    time_cls = store.types['builtin_interfaces/msg/Time']
    header_cls = store.types['std_msgs/msg/Header']
    items = [
        event_cls(x=3, y=4, ts=time_cls(sec=2, nanosec=1999), polarity=True),
        event_cls(x=5, y=6, ts=time_cls(sec=2, nanosec=3000), polarity=False),
        event_cls(x=346, y=0, ts=time_cls(sec=2, nanosec=4000), polarity=False),
    ]
    msg = array_cls(
        header=header_cls(stamp=time_cls(sec=2, nanosec=0), frame_id='cam'),
        height=260, width=346, events=items,
    )  # fmt: skip
    # Round trip through CDR, as it comes out of a bag.
    msgtype = array_cls.__msgtype__
    msg = store.deserialize_cdr(store.serialize_cdr(msg, msgtype), msgtype)
    events = decode_legacy_array(msg)
    expected = np.array([(3, 4, 1, 2_000_001), (5, 6, 0, 2_000_003)], dtype=EVENT_DTYPE)
    np.testing.assert_array_equal(events, expected)
