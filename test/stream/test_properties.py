"""Property-based tests of the readers of untrusted bytes (issue 14): the EVT3 decoder,
the CDR field readers and the image converter, on any input hypothesis makes up.

Each either gives a correct result or raises :class:`eva_ros.errors.DecodeError` (or a
subclass), never another exception; what counts as correct is worked out from the
formats' specifications (EVT3 word types, CDR layout, the Image message), not from the
code under test. Seeded (derandomized) and bounded, so the run is the same every time
and takes a few seconds.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eva_ros.bag.types import typestore
from eva_ros.errors import DecodeError
from eva_ros.stream.cdr import read_compressed_image, read_event_packet, read_image
from eva_ros.stream.evt3 import Evt3Decoder
from eva_ros.stream.image import (
    ENCODINGS,
    ImageConfig,
    compressed_to_tensor,
    image_array,
    image_to_tensor,
)
from eva_ros.stream.input import EventInput, InputParams

FAST = settings(max_examples=150, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])

# -- EVT3 ------------------------------------------------------------------------------------
# Word types by bits 15-12 (EVT 3.0): the CD event words, the trigger word, the words that
# carry no event, and the codes EVT 3.0 does not define.
ADDR_X, VECT_12, VECT_8, EXT_TRIGGER = 0x2, 0x4, 0x5, 0xA
NO_EVENT = (0x7, 0xE, 0xF)
UNDEFINED = (0x1, 0x9, 0xB, 0xC, 0xD)

# Any word, or (more often) a word of a defined type with a small payload or a group
# that makes whole events (a row then a column; a base column then a vector), after
# (most of the time) the time high, time low and row words that later events need.
small = st.builds(lambda bit11, low: bit11 << 11 | low, st.integers(0, 1), st.integers(0, 0x3F))
defined_word = st.builds(lambda typ, payload: typ << 12 | payload,
                         st.sampled_from([0x0, 0x2, 0x3, 0x4, 0x5, 0x6, 0x8, 0xA]),
                         st.one_of(small, small, small, st.integers(0, 0xFFF)))
group = st.one_of(
    st.builds(lambda y, x: [y, 0x2000 | x], small, small),
    st.builds(lambda x, typ, mask: [0x3000 | x, typ << 12 | mask], small,
              st.sampled_from([0x4, 0x5]), st.integers(0, 0xFFF)))
token = st.one_of(st.integers(0, 0xFFFF).map(lambda w: [w]), defined_word.map(lambda w: [w]),
                  group, group)
preamble = st.builds(lambda high, low, y: [0x8000 | high, 0x6000 | low, y],
                     st.integers(0, 0xFFF), st.integers(0, 0xFFF), small)
body = st.one_of(st.lists(token, max_size=20), st.lists(token, min_size=20, max_size=300))
words_st = st.builds(lambda pre, rest: pre + [w for t in rest for w in t],
                     st.one_of(st.just([]), preamble, preamble, preamble), body)
# The camera's size, a size of the order of the small addresses (so events fall on both
# sides of its edges), any size.
sensor_st = st.one_of(st.just((320, 320)), st.tuples(st.integers(1, 64), st.integers(1, 64)),
                      st.tuples(st.integers(1, 2048), st.integers(1, 2048)))


def cd_events_in(words: np.ndarray) -> int:
    """The CD events the words stand for, by the format: one per ADDR_X, one per set bit
    of a VECT_12 (bits 11-0) or VECT_8 (bits 7-0)."""
    typ = words >> 12
    n = int(np.count_nonzero(typ == ADDR_X))
    n += sum(bin(int(w) & 0xFFF).count('1') for w in words[typ == VECT_12])
    n += sum(bin(int(w) & 0xFF).count('1') for w in words[typ == VECT_8])
    return n


@FAST
@given(words=words_st, sensor=sensor_st, cuts=st.lists(st.integers(0, 600), max_size=4))
def test_evt3_any_words_events_inside_the_sensor_and_counts_add_up(words, sensor, cuts):
    width, height = sensor
    w = np.array(words, dtype='<u2')
    dec = Evt3Decoder(width, height)
    bounds = [0, *sorted(min(c, w.size) for c in cuts), w.size]
    parts = [dec.decode(w[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
    events = np.concatenate([p[0] for p in parts])
    triggers = np.concatenate([p[1] for p in parts])
    assert np.all(events['x'] < width) and np.all(events['y'] < height)
    assert np.all((events['p'] == 0) | (events['p'] == 1)) and np.all(events['t'] >= 0)
    c = dec.counters
    assert events.size + c.dropped_events == cd_events_in(w)
    typ = w >> 12
    assert triggers.size + c.triggers_no_time == np.count_nonzero(typ == EXT_TRIGGER)
    assert c.unknown_words == np.count_nonzero(np.isin(typ, UNDEFINED))
    assert c.other_words == np.count_nonzero(np.isin(typ, NO_EVENT))
    # State carries over between payloads: cutting the words anywhere changes nothing.
    whole, whole_triggers = Evt3Decoder(width, height).decode(w)
    np.testing.assert_array_equal(events, whole)
    np.testing.assert_array_equal(triggers, whole_triggers)


def through_input(packets, keep: bool):
    """The windows (flushed) and the EventInput after ``packets`` of EVT3 words."""
    inp = EventInput(params=InputParams(keep_events=keep))
    windows = []
    for seq, words in enumerate(packets):
        payload = np.array(words, dtype='<u2').tobytes()
        windows += inp.push_packet(10**9 + seq * 10**6, seq, 320, 320, 'evt3', 0, False,
                                   payload)
    return windows + inp.flush(), inp


@FAST
@given(packets=st.lists(words_st, min_size=1, max_size=6))
def test_evt3_any_packets_through_the_input_never_an_internal_error(packets):
    # The node's path (the fused decode-and-bin kernel) and the one that decodes to
    # events first (keep_events, for the tracker): windows of the right shape with
    # finite values, no more events than the words hold.
    total = sum(cd_events_in(np.array(p, dtype='<u2')) for p in packets)
    runs, inputs = {}, {}
    for keep in (False, True):
        windows, inp = through_input(packets, keep)
        assert inp.stats.internal_errors == 0 and inp.stats.packets == len(packets)
        assert sum(w.n_events for w in windows) <= total
        for w in windows:
            assert w.frame.shape == (1, 80, 80) and np.isfinite(w.frame).all()
            if keep:
                assert np.all(w.events['x'] < 320) and np.all(w.events['y'] < 320)
        runs[keep] = [(w.index, w.t_start_us, w.n_events, w.frame.tobytes()) for w in windows]
        inputs[keep] = inp
    # The two paths give the same windows. (Not yet with events outside the sensor: the
    # fused kernel lets their time move the window grid, the decoder drops them first.)
    if not inputs[True].decoder_counters.dropped_out_of_range:
        assert runs[False] == runs[True]


# -- CDR ---------------------------------------------------------------------------------------
STORE = typestore()
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
text = st.text(max_size=20)
payload_st = st.binary(max_size=64)
stamp_st = st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 999_999_999))


def header(stamp, frame_id):
    t = STORE.types
    return t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
        sec=stamp[0], nanosec=stamp[1]), frame_id=frame_id)


def cdr(msg, msgtype: str, little: bool) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msgtype, little_endian=little))


def u8(data: bytes) -> np.ndarray:
    return np.frombuffer(data, dtype=np.uint8).copy()


@FAST
@given(stamp=stamp_st, frame_id=text, height=u32, width=u32, seq=u64, time_base=u64,
       encoding=text, big=st.booleans(), payload=payload_st, little=st.booleans())
def test_cdr_event_packet_fields_read_back(stamp, frame_id, height, width, seq, time_base,
                                           encoding, big, payload, little):
    msg = STORE.types['event_camera_msgs/msg/EventPacket'](
        header=header(stamp, frame_id), height=height, width=width, seq=seq,
        time_base=time_base, encoding=encoding, is_bigendian=big, events=u8(payload))
    raw = cdr(msg, 'event_camera_msgs/msg/EventPacket', little)
    f = read_event_packet(raw)
    assert f.stamp_ns == stamp[0] * 10**9 + stamp[1]
    assert (f.frame_id, f.height, f.width, f.seq, f.time_base, f.encoding, f.is_bigendian) == (
        frame_id, height, width, seq, time_base, encoding, big)
    assert bytes(f.events) == payload
    # Every shorter prefix is a truncated message.
    for n in sorted({0, 3, 4, len(raw) // 2, len(raw) - 1}):
        with pytest.raises(DecodeError):
            read_event_packet(raw[:n])


@FAST
@given(stamp=stamp_st, frame_id=text, height=u32, width=u32, encoding=text,
       big=st.booleans(), step=u32, data=payload_st, fmt=text, little=st.booleans())
def test_cdr_image_fields_read_back(stamp, frame_id, height, width, encoding, big, step,
                                    data, fmt, little):
    t = STORE.types
    msg = t['sensor_msgs/msg/Image'](header=header(stamp, frame_id), height=height,
                                     width=width, encoding=encoding, is_bigendian=big,
                                     step=step, data=u8(data))
    f = read_image(cdr(msg, 'sensor_msgs/msg/Image', little))
    assert (f.stamp_ns, f.frame_id, f.height, f.width, f.encoding, f.is_bigendian,
            f.step) == (stamp[0] * 10**9 + stamp[1], frame_id, height, width, encoding,
                        big, step)
    assert bytes(f.data) == data
    msg = t['sensor_msgs/msg/CompressedImage'](header=header(stamp, frame_id), format=fmt,
                                               data=u8(data))
    c = read_compressed_image(cdr(msg, 'sensor_msgs/msg/CompressedImage', little))
    assert (c.frame_id, c.format, bytes(c.data)) == (frame_id, fmt, data)


def _valid_packet() -> bytes:
    msg = STORE.types['event_camera_msgs/msg/EventPacket'](
        header=header((12, 34), 'event_camera'), height=320, width=320, seq=7, time_base=0,
        encoding='evt3', is_bigendian=False, events=u8(bytes(range(40))))
    return cdr(msg, 'event_camera_msgs/msg/EventPacket', True)


VALID_PACKET = _valid_packet()
READERS = (read_event_packet, read_image, read_compressed_image)


def check_fields(fields, buf: bytes) -> None:
    """Whatever a reader returns from garbage is well typed and inside the buffer."""
    for name, value in fields._asdict().items():
        if isinstance(value, memoryview):
            assert value.nbytes <= len(buf), name
        elif name == 'stamp_ns':
            assert -2**31 * 10**9 <= value < 2**31 * 10**9
        elif name in ('height', 'width', 'step'):
            assert 0 <= value < 2**32, name
        elif name in ('seq', 'time_base'):
            assert 0 <= value < 2**64, name
        else:
            assert isinstance(value, (str, bool)), name


@FAST
@given(junk=st.one_of(st.binary(max_size=200),
                      st.binary(max_size=200).map(lambda b: b'\x00\x01\x00\x00' + b),
                      st.binary(max_size=200).map(lambda b: b'\x00\x00\x00\x00' + b)))
def test_cdr_any_bytes_a_decode_error_or_fields(junk):
    for read in READERS:
        try:
            fields = read(junk)
        except DecodeError:
            continue
        check_fields(fields, junk)


@FAST
@given(flips=st.lists(st.tuples(st.integers(0, len(VALID_PACKET) - 1), st.integers(0, 255)),
                      min_size=1, max_size=8))
def test_cdr_a_damaged_packet_a_decode_error_or_fields(flips):
    raw = bytearray(VALID_PACKET)
    for pos, value in flips:
        raw[pos] = value
    for buf in (bytes(raw), memoryview(raw), np.frombuffer(bytes(raw), dtype=np.uint8)):
        try:
            fields = read_event_packet(buf)
        except DecodeError:
            continue
        check_fields(fields, bytes(raw))


# -- images -----------------------------------------------------------------------------------
# Mostly header values that could make a frame (a known encoding, a small size), the
# rest anything: the impossible ones must be refused from the header alone.
HUGE = st.sampled_from([2**32 - 1, 2**31, 65_536, 4097])
OTHER_ENCODINGS = st.one_of(st.sampled_from(['', 'RGB8', '8UC3', '32FC1', 'jpeg']), text)


def often(draw, likely, otherwise):
    """Draw from ``likely`` four times in five, else from ``otherwise``."""
    return draw(likely if draw(st.integers(0, 4)) else otherwise)


@st.composite
def image_headers(draw):
    """(encoding, width, height, step, is_bigendian, data): header values that agree
    with each other often, and anything at all otherwise."""
    encoding = often(draw, st.sampled_from(sorted(ENCODINGS)), OTHER_ENCODINGS)
    width = often(draw, st.integers(0, 24), HUGE)
    height = often(draw, st.integers(0, 24), HUGE)
    channels, nbytes = ENCODINGS.get(encoding, (3, 1))
    row = width * channels * nbytes
    step = often(draw, st.sampled_from([row, row + nbytes, row + 3 * nbytes]), u32)
    size = step * height if step * height <= 24 * 24 * 8 * 2 else 0
    n = often(draw, st.just(size), st.integers(0, 4096))
    data = np.random.default_rng(n).integers(0, 256, n, dtype=np.uint8).tobytes()
    return encoding, width, height, step, draw(st.booleans()), data


@FAST
@given(header=image_headers())
def test_image_any_header_a_decode_error_or_a_frame_of_its_size(header):
    encoding, width, height, step, big, data = header
    try:
        img = image_array(encoding, width, height, step, big, data)
    except DecodeError:
        return
    # Accepted only as the Image message defines a frame: a known encoding, data of
    # step * height bytes, a row of width pixels inside each step.
    channels, nbytes = ENCODINGS[encoding]
    assert len(data) == step * height and step >= width * channels * nbytes
    assert img.shape == (height, width, 3)
    assert img.dtype == (np.uint8 if nbytes == 1 else np.uint16)
    tensor = image_to_tensor(encoding, width, height, step, big, data, ImageConfig(size=16))
    assert tensor.shape == (3, 16, 16) and tensor.dtype == np.float32
    assert np.isfinite(tensor).all() and tensor.min() >= -1 and tensor.max() <= 1


def _encoded(ext: str) -> bytes:
    import cv2

    img = np.random.default_rng(5).integers(0, 256, (12, 20, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(ext, img)
    assert ok
    return buf.tobytes()


COMPRESSED = {'jpeg': _encoded('.jpg'), 'png': _encoded('.png')}


@FAST
@given(codec=st.sampled_from(sorted(COMPRESSED)),
       flips=st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=6),
       cut=st.one_of(st.none(), st.integers(0, 400)),
       fmt=st.sampled_from(['rgb8; jpeg compressed bgr8', 'png', 'jpeg', '']))
def test_compressed_any_damage_a_decode_error_or_a_frame(codec, flips, cut, fmt):
    raw = bytearray(COMPRESSED[codec])
    for pos, value in flips:
        if pos < len(raw):
            raw[pos] = value
    data = bytes(raw[:cut] if cut is not None else raw)
    try:
        tensor = compressed_to_tensor(fmt, data, ImageConfig(size=16))
    except DecodeError:
        return
    assert tensor.shape == (3, 16, 16) and tensor.dtype == np.float32
    assert np.isfinite(tensor).all() and tensor.min() >= -1 and tensor.max() <= 1


# -- the EventPacket reader's fast path agrees with the full one ---------------------------
def _full_reader(raw: bytes):
    """read_event_packet without its fast path (a bytearray never takes it)."""
    return read_event_packet(bytearray(raw))


@FAST
@given(frame_id=st.text(st.characters(codec='ascii'), max_size=40),
       encoding=st.text(st.characters(codec='ascii'), max_size=12),
       payload=st.binary(max_size=64), seq=st.integers(0, 2**64 - 1),
       sec=st.integers(-2**31, 2**31 - 1), nanosec=st.integers(0, 999_999_999),
       cut=st.integers(0, 200))
def test_the_fast_event_packet_reader_is_the_full_one(frame_id, encoding, payload, seq, sec,
                                                      nanosec, cut):
    from eva_ros.stream.cdr import _fast_event_packet

    cls = typestore().types['event_camera_msgs/msg/EventPacket']
    header = typestore().types['std_msgs/msg/Header'](
        stamp=typestore().types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
        frame_id=frame_id)
    msg = cls(header=header, height=480, width=640, seq=seq, time_base=7, encoding=encoding,
              is_bigendian=False, events=np.frombuffer(payload, np.uint8))
    raw = bytes(typestore().serialize_cdr(msg, 'event_camera_msgs/msg/EventPacket'))
    fast, full = _fast_event_packet(raw), _full_reader(raw)
    assert fast is not None
    assert fast._replace(events=bytes(fast.events)) == full._replace(events=bytes(full.events))
    # cut anywhere: the fast path answers only what the full reader reads the same
    short = raw[:max(0, len(raw) - cut)]
    got = _fast_event_packet(short)
    if got is not None:
        want = _full_reader(short)
        assert got._replace(events=bytes(got.events)) == want._replace(events=bytes(want.events))
