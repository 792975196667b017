"""The fields of the predictor's input messages, read straight from their CDR bytes.

The predictor subscribes with ``raw=True`` and reads only what it needs: the event
payload and the image data stay zero-copy ``memoryview`` slices of the received buffer,
and no Python message object is built per packet (1 kHz of event packets). Read here:
EventPacket, sensor_msgs/Image and sensor_msgs/CompressedImage. The layout
is plain CDR (XCDR1, as rmw_fastrtps and rosbags write it): a 4-byte encapsulation
header (representation id 0x0000 big-endian, 0x0001 little-endian, then 2 option
bytes), then the fields in order, each aligned to its size relative to the end of the
header; a string is a uint32 length (including the trailing NUL) and the bytes; a
sequence is a uint32 count and the elements.

Garbage (truncated, wrong header, impossible lengths) raises
:class:`eva_ros.errors.DecodeError` naming what is wrong; it never reads out of bounds.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

from eva_ros.errors import DecodeError

Payload = bytes | bytearray | memoryview | np.ndarray
"""The bytes of a field (an event payload, image data) as the core takes them: a
message's bytes, a zero-copy memoryview of the received buffer (as read here), or a
numpy array (uint8 bytes, or words already viewed). (numpy's stubs make an ndarray a
buffer for Python >= 3.12 only: ``memoryview(payload)`` needs a narrow type: ignore.)"""


class EventPacketFields(NamedTuple):
    """``event_camera_msgs/msg/EventPacket``: stamp in ns, ``events`` a memoryview."""

    stamp_ns: int
    frame_id: str
    height: int
    width: int
    seq: int
    time_base: int
    encoding: str
    is_bigendian: bool
    events: memoryview


class ImageFields(NamedTuple):
    """``sensor_msgs/msg/Image``: stamp in ns, ``data`` a memoryview."""

    stamp_ns: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: bool
    step: int
    data: memoryview


class CompressedImageFields(NamedTuple):
    """``sensor_msgs/msg/CompressedImage``: stamp in ns, ``format`` (e.g. ``'rgb8; jpeg
    compressed bgr8'``), ``data`` a memoryview of the JPEG / PNG bytes."""

    stamp_ns: int
    frame_id: str
    format: str
    data: memoryview


class _Reader:
    __slots__ = ('buf', 'end', 'pos', 'prefix', 'what')

    def __init__(self, buf: Payload, what: str) -> None:
        self.buf = (memoryview(buf).cast('B')  # type: ignore[arg-type]  # ndarray: see Payload
                    if not isinstance(buf, memoryview) else buf)  # fmt: skip
        if self.buf.format != 'B':
            self.buf = self.buf.cast('B')
        self.what = what
        self.end = len(self.buf)
        if self.end < 4:
            raise DecodeError(f'{what}: {self.end} bytes is too short for a CDR message')
        rep = bytes(self.buf[0:2])
        if rep == b'\x00\x01':
            self.prefix = '<'
        elif rep == b'\x00\x00':
            self.prefix = '>'
        else:
            raise DecodeError(f'{what}: CDR representation {rep.hex()!r} is not plain CDR '
                              '(0000 or 0001)')
        self.pos = 4

    def _take(self, size: int, align: int) -> int:
        pos = self.pos
        if align > 1:
            pos += -(pos - 4) % align
        if pos + size > self.end:
            raise DecodeError(f'{self.what}: truncated ({self.end} bytes, field at {pos} needs '
                              f'{size})')
        self.pos = pos + size
        return pos

    def u32(self) -> int:
        return struct.unpack_from(self.prefix + 'I', self.buf, self._take(4, 4))[0]

    def i32(self) -> int:
        return struct.unpack_from(self.prefix + 'i', self.buf, self._take(4, 4))[0]

    def u64(self) -> int:
        return struct.unpack_from(self.prefix + 'Q', self.buf, self._take(8, 8))[0]

    def u8(self) -> int:
        return self.buf[self._take(1, 1)]

    def string(self, limit: int = 4096) -> str:
        n = self.u32()
        if n == 0:  # some writers send an empty string as length 0
            return ''
        if n > limit:
            raise DecodeError(f'{self.what}: string length {n} is over {limit}')
        pos = self._take(n, 1)
        raw = self.buf[pos:pos + n]
        if raw[-1] != 0:
            raise DecodeError(f'{self.what}: string is not NUL-terminated')
        try:
            return bytes(raw[:-1]).decode('utf-8')
        except UnicodeDecodeError:
            raise DecodeError(f'{self.what}: string is not UTF-8') from None

    def octets(self) -> memoryview:
        n = self.u32()
        pos = self._take(n, 1)
        return self.buf[pos:pos + n]

    def stamp_ns(self) -> int:
        sec = self.i32()
        nanosec = self.u32()
        if nanosec >= 1_000_000_000:
            raise DecodeError(f'{self.what}: header nanosec {nanosec} is over 1e9')
        return sec * 1_000_000_000 + nanosec


_STAMP_LEN = struct.Struct('<iII')  # header.stamp, then the frame_id's length
_U32 = struct.Struct('<I')
_layouts: dict[tuple[int, int], tuple[struct.Struct, int, int]] = {}


def _layout(frame_len: int, enc_len: int) -> tuple[struct.Struct, int, int]:
    """For a little-endian EventPacket whose frame_id and encoding (NUL included) take
    these many bytes: the Struct of (height, width, seq, time_base, encoding length)
    from the end of the frame_id, the offset of the encoding's first byte and of the
    events' length (the CDR alignment, relative to byte 4, worked once)."""
    key = (frame_len, enc_len)
    got = _layouts.get(key)
    if got is None:
        pos = 16 + frame_len  # after the stamp, the frame_id's length and its bytes
        pad32 = -(pos - 4) % 4
        pad64 = -(pos + pad32 + 8 - 4) % 8
        head = struct.Struct(f'<{pad32}xII{pad64}xQQI')
        enc = pos + head.size
        after = enc + enc_len + 1  # the encoding, then is_bigendian
        events_len = after + -(after - 4) % 4
        got = (head, enc, events_len)
        if len(_layouts) < 64:  # a few frame_id / encoding pairs in any real system
            _layouts[key] = got
    return got


def _fast_event_packet(buf: Payload) -> EventPacketFields | None:
    """:func:`read_event_packet` for the common case (little-endian CDR, ASCII
    frame_id and encoding of sane lengths, every field inside ``buf``); None when any
    of that does not hold (the full reader then decides, with its message)."""
    if type(buf) is not bytes or len(buf) < 24 or buf[0:2] != b'\x00\x01':
        return None
    sec, nanosec, frame_len = _STAMP_LEN.unpack_from(buf, 4)
    if not 0 < frame_len <= 4096 or nanosec >= 1_000_000_000:
        return None
    pos = 16 + frame_len
    # the encoding's length is read where it would be for its frame_id length
    head, enc, _ = _layout(frame_len, 0)
    if enc > len(buf):
        return None
    height, width, seq, time_base, enc_len = head.unpack_from(buf, pos)
    if not 0 < enc_len <= 256:
        return None
    head, enc, events_len = _layout(frame_len, enc_len)
    end_enc = enc + enc_len
    if events_len + 4 > len(buf) or buf[pos - 1] != 0 or buf[end_enc - 1] != 0:
        return None
    (n,) = _U32.unpack_from(buf, events_len)
    start = events_len + 4
    if start + n > len(buf):
        return None
    try:
        frame_id = buf[16:pos - 1].decode('ascii')
        encoding = buf[enc:end_enc - 1].decode('ascii')
    except UnicodeDecodeError:
        return None
    return EventPacketFields(sec * 1_000_000_000 + nanosec, frame_id, height, width, seq,
                             time_base, encoding, bool(buf[end_enc]),
                             memoryview(buf)[start:start + n])


def read_event_packet(buf: Payload) -> EventPacketFields:
    """The fields of a serialized EventPacket; ``events`` is a view into ``buf``.

    Raises:
        DecodeError: the bytes are not a whole EventPacket (names the problem).
    """
    fast = _fast_event_packet(buf)
    if fast is not None:
        return fast
    r = _Reader(buf, 'EventPacket')
    stamp = r.stamp_ns()
    frame_id = r.string()
    height = r.u32()
    width = r.u32()
    seq = r.u64()
    time_base = r.u64()
    encoding = r.string(256)
    is_bigendian = bool(r.u8())
    events = r.octets()
    return EventPacketFields(stamp, frame_id, height, width, seq, time_base, encoding,
                             is_bigendian, events)


def read_image(buf: Payload) -> ImageFields:
    """The fields of a serialized sensor_msgs/Image; ``data`` is a view into ``buf``.

    Raises:
        DecodeError: the bytes are not a whole Image (names the problem).
    """
    r = _Reader(buf, 'Image')
    stamp = r.stamp_ns()
    frame_id = r.string()
    height = r.u32()
    width = r.u32()
    encoding = r.string(256)
    is_bigendian = bool(r.u8())
    step = r.u32()
    data = r.octets()
    return ImageFields(stamp, frame_id, height, width, encoding, is_bigendian, step, data)


def read_compressed_image(buf: Payload) -> CompressedImageFields:
    """The fields of a serialized sensor_msgs/CompressedImage; ``data`` is a view into
    ``buf``.

    Raises:
        DecodeError: the bytes are not a whole CompressedImage (names the problem).
    """
    r = _Reader(buf, 'CompressedImage')
    stamp = r.stamp_ns()
    frame_id = r.string()
    fmt = r.string(256)
    data = r.octets()
    return CompressedImageFields(stamp, frame_id, fmt, data)


# ------------------------------------------------------------------------------ writing
def _cdr_string(s: str, pos: int) -> tuple[bytes, int]:
    """A CDR string (aligned uint32 length with the NUL, bytes, NUL) written at body
    offset ``pos``; returns (bytes incl. alignment padding, new offset)."""
    raw = s.encode('utf-8') + b'\x00'
    pad = -pos % 4
    out = b'\x00' * pad + struct.pack('<I', len(raw)) + raw
    return out, pos + len(out)


class OutputWriter:
    """The predictor's two outputs as little-endian CDR bytes, for ``publish(bytes)``:
    the same bytes rclpy would serialize, without building a Python message and
    converting it per prediction. The frame id and source are fixed at construction;
    only the stamps and values change.

    - ``geometry_msgs/PointStamped``: header (stamp, frame_id), point (x, y, z float64);
    - ``sensor_msgs/TimeReference``: header, time_ref (builtin_interfaces/Time), source.
    """

    def __init__(self, frame_id: str, source: str):
        head, pos = _cdr_string(frame_id, 8)  # after header.stamp (sec, nanosec)
        self._frame = head
        self._point_pad = b'\x00' * (-pos % 8)  # point's float64 x aligned to 8
        self._ref_pad = b'\x00' * (-pos % 4)
        source_bytes, _ = _cdr_string(source, pos + len(self._ref_pad) + 8)
        self._source = source_bytes

    @staticmethod
    def _stamp(ns: int) -> bytes:
        sec, nanosec = divmod(int(ns), 1_000_000_000)
        return struct.pack('<iI', sec, nanosec)

    def point_stamped(self, stamp_ns: int, x: float, y: float, z: float) -> bytes:
        return (b'\x00\x01\x00\x00' + self._stamp(stamp_ns) + self._frame + self._point_pad
                + struct.pack('<ddd', x, y, z))

    def time_reference(self, stamp_ns: int, time_ref_ns: int) -> bytes:
        return (b'\x00\x01\x00\x00' + self._stamp(stamp_ns) + self._frame + self._ref_pad
                + self._stamp(time_ref_ns) + self._source)
