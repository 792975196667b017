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

import numpy as np

from eva_ros.errors import DecodeError
from eva_ros.events import EVENT_DTYPE, TRIGGER_DTYPE
from eva_ros.stream.evt3 import Evt3Counters, Evt3Decoder

ENCODINGS = ('evt3', 'mono')
"""Encodings :class:`StreamDecoder` decodes."""


def check_geometry(width: int, height: int) -> None:
    """Raise DecodeError unless the sensor size is usable (1..2048 px each side)."""
    if not (0 < width <= 2048 and 0 < height <= 2048):
        raise DecodeError(f'sensor size {width}x{height} is out of 1..2048')


def decode_mono(payload, width: int, height: int, time_base: int) -> np.ndarray:
    """Decode a ``mono`` payload; events outside width x height are dropped.

    Args:
        payload: bytes-like, little-endian uint64 per event.
        time_base: ns; sensor time of an event = time_base + dt (ns).

    Returns:
        EVENT_DTYPE array, t in us (floor of ns / 1000).

    Raises:
        DecodeError: the byte count is not a multiple of 8, naming the count.
    """
    view = memoryview(payload).cast('B')
    if view.nbytes % 8:
        raise DecodeError(f'mono payload byte count {view.nbytes} is not a multiple of 8')
    raw = np.frombuffer(view, dtype='<u8')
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

    Keeps the per-stream state (the EVT3 decoder) and checks that encoding and sensor
    size stay the same; :meth:`reset` when the stream restarts.
    """

    def __init__(self) -> None:
        self.encoding: str | None = None
        self.width = 0
        self.height = 0
        self.evt3: Evt3Decoder | None = None
        self.dropped_mono = 0

    def reset(self) -> None:
        """Forget the stream (encoding, size, decoder state and counters)."""
        self.__init__()

    def check(self, encoding: str, width: int, height: int) -> None:
        """Check a packet's encoding and size against the stream; set them up on first use.

        Raises:
            DecodeError: unknown encoding, unusable size, or a change of either
                (naming the old and new values); the stream state is unchanged.
        """
        if encoding not in ENCODINGS:
            raise DecodeError(f'unknown encoding {encoding!r} (known: {", ".join(ENCODINGS)})')
        check_geometry(width, height)
        if self.encoding is None:
            self.encoding, self.width, self.height = encoding, int(width), int(height)
            if encoding == 'evt3':
                self.evt3 = Evt3Decoder(width, height)
            return
        if encoding != self.encoding:
            raise DecodeError(f'encoding changed from {self.encoding!r} to {encoding!r}')
        if (width, height) != (self.width, self.height):
            raise DecodeError(
                f'sensor size changed from {self.width}x{self.height} to {width}x{height}'
            )

    def decode(
        self, encoding: str, width: int, height: int, time_base: int, payload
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
            DecodeError: see :meth:`check`, and a truncated payload (byte count named).
        """
        self.check(encoding, width, height)
        if encoding == 'evt3':
            return self.evt3.decode(payload)
        events = decode_mono(payload, width, height, time_base)
        self.dropped_mono += memoryview(payload).nbytes // 8 - events.size
        return events, np.empty(0, dtype=TRIGGER_DTYPE)

    @property
    def counters(self) -> Evt3Counters:
        """What the decoder dropped (for 'mono': only out-of-range events)."""
        if self.evt3 is not None:
            return self.evt3.counters
        return Evt3Counters(dropped_out_of_range=self.dropped_mono)


def decode_legacy_array(msg) -> np.ndarray:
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
