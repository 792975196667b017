"""Event packet decoding from raw fields, whatever the encoding.

The core takes the fields of an ``event_camera_msgs/EventPacket`` (encoding, width,
height, time_base, payload), never the message, so the node, the dataset builder and
the benchmarks share one path. Supported encodings:

- ``evt3``: Prophesee EVT 3.0 (:mod:`eva_ros.stream.evt3`), stateful across packets;
  ``time_base`` unused; EVT3 words are little-endian whatever ``is_bigendian`` says
  (as in the reference decoder, event_camera_codecs).
- ``mono``: one uint64 per event, bit 63 polarity, bits 62-48 y, bits 47-32 x,
  bits 31-0 dt in ns; sensor time = time_base + dt (ns), returned in us (floor).

Legacy ``dvs_msgs/EventArray`` and ``prophesee_event_msgs/EventArray`` (as rosbags
deserialises them) are turned into the same event arrays by :func:`decode_legacy_array`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from eva_ros.errors import DecodeError
from eva_ros.events import EVENT_DTYPE, TRIGGER_DTYPE
from eva_ros.stream.cdr import Payload
from eva_ros.stream.evt3 import Evt3Counters, Evt3Decoder, Words, payload_view

ENCODINGS = ('evt3', 'mono')
"""Encodings :class:`StreamDecoder` decodes."""


class UnknownEncodingError(DecodeError):
    """A packet's encoding is not one of :data:`ENCODINGS`."""


class GeometryError(DecodeError):
    """A packet's sensor size is unusable (0, or above 2048)."""


class StreamChangedError(DecodeError):
    """A packet's encoding or sensor size differs from its stream's (a camera change,
    or a stray packet: the caller decides)."""


def check_geometry(width: int, height: int) -> None:
    """Raise GeometryError unless the sensor size is usable (1..2048 px each side)."""
    if not (0 < width <= 2048 and 0 < height <= 2048):
        raise GeometryError(f'sensor size {width}x{height} is out of 1..2048')


def check_fields(encoding: str, width: int, height: int) -> None:
    """Check the fields no stream may have whatever its state: the encoding and the
    sensor size (px).

    Raises:
        UnknownEncodingError: an encoding not in ENCODINGS (named).
        GeometryError: width or height out of 1..2048 (named).
    """
    if encoding not in ENCODINGS:
        raise UnknownEncodingError(
            f'unknown encoding {encoding!r} (known: {", ".join(ENCODINGS)})'
        )
    check_geometry(width, height)


def mono_words(payload: Payload) -> np.ndarray:
    """View a ``mono`` payload as its little-endian uint64 words (one per event).

    Raises:
        DecodeError: the byte count is not a multiple of 8, naming the count.
    """
    if isinstance(payload, np.ndarray) and payload.dtype == np.dtype('<u8'):
        return payload
    view = memoryview(payload).cast('B')  # type: ignore[arg-type]  # ndarray: see cdr.Payload
    if view.nbytes % 8:
        raise DecodeError(f'mono payload byte count {view.nbytes} is not a multiple of 8')
    return np.frombuffer(view, dtype='<u8')


def decode_mono(payload: Payload, width: int, height: int, time_base: int) -> np.ndarray:
    """Decode a ``mono`` payload; events outside width x height are dropped.

    Args:
        payload: bytes-like, little-endian uint64 per event (or :func:`mono_words`).
        time_base: ns; sensor time of an event = time_base + dt (ns).

    Returns:
        EVENT_DTYPE array, t in us (floor of ns / 1000).

    Raises:
        DecodeError: the byte count is not a multiple of 8, naming the count.
    """
    raw = mono_words(payload)
    x = ((raw >> np.uint64(32)) & np.uint64(0xFFFF)).astype(np.int64)
    y = ((raw >> np.uint64(48)) & np.uint64(0x7FFF)).astype(np.int64)
    keep = (x < width) & (y < height)
    raw = raw[keep]
    events = np.empty(raw.size, dtype=EVENT_DTYPE)
    events['x'] = x[keep]
    events['y'] = y[keep]
    events['p'] = (raw >> np.uint64(63)).astype(np.int8)
    dt = (raw & np.uint64(0xFFFFFFFF)).astype(np.int64)
    events['t'] = (int(time_base) + dt) // 1000
    return events


class StreamDecoder:
    """Decode the packets of one event stream (one topic), in order.

    The one owner of the per-stream state (the EVT3 decoder): it checks each packet
    against the stream (:meth:`check`: encoding and sensor size stay the same), then
    decodes it to events (:meth:`decode`) or, the node's fast path, bins its EVT3 words
    straight into a window builder's histogram (:meth:`bin_evt3`, which
    :meth:`eva_ros.stream.windows.WindowBuilder.push_evt3` calls). :meth:`resync`
    after lost packets, :meth:`reset` when the stream restarts.

    A consumer that wants the events themselves (the tracker's refinement) decodes the
    checked words with :meth:`decode_words` instead, and bins those events.
    """

    def __init__(self) -> None:
        self.encoding: str | None = None
        self.width = 0
        self.height = 0
        self.evt3: Evt3Decoder | None = None
        self.dropped_mono = 0

    def reset(self) -> None:
        """Forget the stream (encoding, size, decoder state and counters)."""
        self.encoding, self.width, self.height = None, 0, 0
        self.evt3 = None
        self.dropped_mono = 0

    def check(self, encoding: str, width: int, height: int, payload: Payload) -> Words:
        """Check one packet against the stream; return its payload as words.

        The first packet (after construction or :meth:`reset`) starts the stream: its
        encoding and size become the stream's. Raising changes nothing.

        Args:
            encoding: 'evt3' or 'mono'.
            width, height: sensor size (px).
            payload: the packet's payload.

        Returns:
            The payload as the encoding's words, zero-copy: EVT3 words as the fused
            kernel takes them (:func:`eva_ros.stream.evt3.payload_view`: a byte
            memoryview as it is, bytes as a memoryview of them, else a uint16 array) or
            one uint64 per 'mono' event (:func:`mono_words`).

        Raises:
            UnknownEncodingError: an encoding not in ENCODINGS (named).
            GeometryError: width or height out of 1..2048 (named).
            StreamChangedError: the encoding or size differs from the stream's (the old
                and new values named).
            DecodeError: the payload's byte count does not fit the encoding (named).
        """
        if encoding == self.encoding and width == self.width and height == self.height:
            # Every packet but a stream's first: nothing else to check.
            return payload_view(payload) if encoding == 'evt3' else mono_words(payload)
        check_fields(encoding, width, height)
        if self.encoding is not None:
            if encoding != self.encoding:
                raise StreamChangedError(
                    f'encoding changed from {self.encoding!r} to {encoding!r}'
                )
            raise StreamChangedError(
                f'sensor size changed from {self.width}x{self.height} to {width}x{height}'
            )
        words = payload_view(payload) if encoding == 'evt3' else mono_words(payload)
        self.encoding, self.width, self.height = encoding, int(width), int(height)
        if encoding == 'evt3':
            self.evt3 = Evt3Decoder(width, height)
        return words

    def decode_words(self, words: Words) -> np.ndarray:
        """The CD events (EVENT_DTYPE, t in us) of EVT3 ``words`` (from :meth:`check`)
        with the stream's state: instead of :meth:`bin_evt3` for that packet, never both.

        Raises:
            DecodeError: the stream is not an EVT3 stream (no EVT3 packet checked).
        """
        if self.evt3 is None:
            raise DecodeError(f'decode_words on a stream of encoding {self.encoding!r}, '
                              'not evt3')
        return self.evt3.decode(words)[0]

    def decode(
        self, encoding: str, width: int, height: int, time_base: int, payload: Payload
    ) -> tuple[np.ndarray, np.ndarray]:
        """Decode one packet.

        Args:
            encoding: 'evt3' or 'mono'.
            width, height: sensor size (px).
            time_base: ns, used by 'mono' only.
            payload: bytes-like.

        Returns:
            (events EVENT_DTYPE with t in us, triggers TRIGGER_DTYPE).

        Raises:
            DecodeError: see :meth:`check` (the stream state is then unchanged).
        """
        words = self.check(encoding, width, height, payload)
        if self.evt3 is not None:  # an evt3 stream (check keeps the encoding the stream's)
            return self.evt3.decode(words)
        raw = mono_words(words)  # (the array check gave: no copy)
        events = decode_mono(raw, width, height, time_base)
        self.dropped_mono += raw.size - events.size
        return events, np.empty(0, dtype=TRIGGER_DTYPE)

    def bin_evt3(
        self, words: Words, start: int, table: np.ndarray, hist: np.ndarray,
        info: np.ndarray,
    ) -> tuple[int, int, int]:  # fmt: skip
        """Decode EVT3 ``words[start:]`` (from :meth:`check`) with the stream's state
        straight into a window builder's histogram (the fast path; arguments and
        result as :meth:`eva_ros.stream.evt3.Evt3Decoder.bin_into`).

        Raises:
            DecodeError: the stream is not an EVT3 stream (no EVT3 packet checked).
        """
        evt3 = self.evt3
        if evt3 is None:
            raise DecodeError(f'bin_evt3 on a stream of encoding {self.encoding!r}, not evt3')
        return evt3.bin_into(words, start, table, hist, info)

    def resync(self) -> None:
        """After lost or dropped packets: the EVT3 decoder forgets address and time
        high until they are seen again (:meth:`eva_ros.stream.evt3.Evt3Decoder.resync`);
        'mono' packets are self-contained, nothing to do."""
        if self.evt3 is not None:
            self.evt3.resync()

    @property
    def counters(self) -> Evt3Counters:
        """What the decoder dropped (for 'mono': only out-of-range events)."""
        if self.evt3 is not None:
            return self.evt3.counters
        return Evt3Counters(dropped_out_of_range=self.dropped_mono)


def decode_legacy_array(msg: Any) -> np.ndarray:
    """Events of a legacy ``dvs_msgs`` / ``prophesee_event_msgs`` EventArray.

    Args:
        msg: the deserialised message (fields height, width, events with x, y,
            ts.sec / ts.nanosec, polarity), e.g. from rosbags.

    Returns:
        EVENT_DTYPE array; t = ts in us (floor). Events outside width x height are
        dropped when the message gives a size (width and height > 0).
    """
    items = msg.events
    n = len(items)
    events = np.empty(n, dtype=EVENT_DTYPE)
    if n == 0:
        return events
    events['x'] = np.fromiter((e.x for e in items), dtype=np.int64, count=n)
    events['y'] = np.fromiter((e.y for e in items), dtype=np.int64, count=n)
    events['p'] = np.fromiter((bool(e.polarity) for e in items), dtype=np.int8, count=n)
    ns = np.fromiter(
        (e.ts.sec * 1_000_000_000 + e.ts.nanosec for e in items), dtype=np.int64, count=n
    )
    events['t'] = ns // 1000
    if msg.width > 0 and msg.height > 0:
        events = events[(events['x'] < msg.width) & (events['y'] < msg.height)]
    return events
