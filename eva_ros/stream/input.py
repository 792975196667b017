"""The input side in one object: packets and frames in, model-ready windows out.

:class:`EventInput` is what the predictor node and the dataset builder both use. It
takes raw message fields (never messages), and for one event stream (one topic):

1. checks each packet: fields no sensor has (an unknown encoding, a size out of
   1..2048: the packet is bad, and its seq is not trusted either); sequence number
   (gaps = lost packets, older = out of order, dropped; far older, older with a later
   stamp, or further ahead than any plausible gap = the stream restarted) and header
   stamp going backwards here; encoding, sensor size (0, or changed) and payload size
   in one call of
   :meth:`eva_ros.stream.decode.StreamDecoder.check` (the stream decoder owns the
   per-stream decoding state);
2. decodes it into windows on the sensor-time grid
   (:class:`eva_ros.stream.windows.WindowBuilder`): EVT3 straight into the 80x80
   histogram (``push_evt3``, through the decoder's one fast-path call), 'mono' through
   an event array;
3. estimates the sensor -> ROS clock offset from the packet stamps
   (:class:`eva_ros.stream.windows.OffsetEstimator`) and stamps each window's end in ROS time;
4. scales and stacks the event tensor (:class:`eva_ros.stream.windows.EventTensorConfig`);
5. when images are used, converts frames (:mod:`eva_ros.stream.image`; raw or compressed,
   none larger than ``max_image_pixels``, checked before converting) and pairs them
   with windows (:class:`eva_ros.stream.sync.Synchronizer`).

Bad input never raises out of ``push_*`` or ``tick``: the message is dropped, counted
in :class:`InputStats` by reason, and reported through the ``log`` callback (one line
naming the topic and the offending value, at most one per reason per
``log_interval_s``, with the number suppressed meanwhile). The stream goes on.

After a restart (the stream's time or sequence numbers went back: a looping bag, a
restarted camera) all per-stream state is dropped: decoder, open window, clock offset,
frame stacks and the synchroniser's buffers.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from eva_ros.errors import ConfigError, DecodeError, EvaError
from eva_ros.events import EVENT_DTYPE, empty_events
from eva_ros.stream.cdr import Payload
from eva_ros.stream.decode import (
    GeometryError,
    StreamChangedError,
    StreamDecoder,
    UnknownEncodingError,
    check_fields,
    check_geometry,
    decode_mono,
)
from eva_ros.stream.evt3 import Evt3Counters, Words
from eva_ros.stream.image import (
    MAX_PIXELS,
    ImageConfig,
    ImageTooLargeError,
    compressed_to_tensor,
    image_to_tensor,
)
from eva_ros.stream.sync import Pair, Synchronizer
from eva_ros.stream.windows import (
    EventTensorConfig,
    FrameStack,
    OffsetEstimator,
    RawWindow,
    Window,
    WindowBuilder,
    WindowStats,
    scale_counts,
)
from eva_ros.topics import EVENTS, IMAGES

MAX_SEQ_GAP = 10_000
"""The most packets a seq gap may hold and still be lost packets (10 s of 1 ms
packets); a seq further ahead is not a gap but a new numbering: the stream restarted
(a restarted driver, another publisher, a corrupt field). Counting it as lost would
report billions of packets for one bad number."""


@dataclasses.dataclass(frozen=True)
class InputParams:
    """Run-time parameters of the input side (not part of a checkpoint).

    Attributes:
        max_wait_ns: a window also closes when the ROS clock passes its end plus this
            (ns), so a quiet scene still yields windows; later events are late.
        use_images: pair windows with RGB frames (fusion / RGB models).
        max_image_age_ns, image_wait_ns, missing_image, max_image_skew_ns,
            image_pairing: see :class:`eva_ros.stream.sync.Synchronizer` (age, wait,
            'zeros' or 'skip', farthest a frame's stamp may be from the newest window's
            end, 'wait' or 'latest').
        max_backstep_us, max_gap_windows: see :class:`eva_ros.stream.windows.WindowBuilder`.
        reorder_window: a seq at most this much below the last one, with a stamp not
            later than the last one's nor more than ``stamp_backstep_ns`` before it, is
            a late or duplicate packet (dropped); further below, or with a stamp that
            says otherwise, the publisher restarted.
        max_seq_gap: a seq gap of at most this many missing packets is lost packets;
            a seq further ahead means the stream restarted (:data:`MAX_SEQ_GAP`).
        stamp_backstep_ns: a header stamp going back by less than this is one bad
            packet (dropped); by more, the stream restarted (a looping bag).
        geometry_confirm: this many packets in a row with a new sensor size make it
            the stream's size (the camera was changed); before that they are dropped.
        offset_alpha, offset_jump_ns: see :class:`eva_ros.stream.windows.OffsetEstimator`.
        log_interval_s: at most one log line per reason per this many seconds.
        max_image_pixels: frames larger than this (width x height, px; compressed ones
            by their header) are dropped before any conversion (``oversized_images``).
        keep_events: give each window its own CD events at full resolution
            (``Window.events``; packets are then decoded to events, and binned from
            them, instead of the fused decode-and-bin path): the tracker's
            refinement wants them. At most ``max_kept_events`` are held (the oldest
            beyond go, counted in ``InputStats.events_not_kept``).
    """

    max_wait_ns: int = 10_000_000
    use_images: bool = False
    max_image_age_ns: int = 40_000_000
    image_wait_ns: int = 30_000_000
    missing_image: str = 'zeros'
    max_image_skew_ns: int = 1_000_000_000
    image_pairing: str = 'wait'
    max_backstep_us: int = 100_000
    max_gap_windows: int = 50
    reorder_window: int = 100
    max_seq_gap: int = MAX_SEQ_GAP
    stamp_backstep_ns: int = 1_000_000_000
    geometry_confirm: int = 20
    offset_alpha: float = 0.01
    offset_jump_ns: int = 100_000_000
    log_interval_s: float = 5.0
    max_image_pixels: int = MAX_PIXELS
    keep_events: bool = False
    max_kept_events: int = 4_000_000

    def __post_init__(self) -> None:
        for name in ('max_wait_ns', 'max_image_age_ns', 'image_wait_ns', 'max_backstep_us',
                     'stamp_backstep_ns', 'offset_jump_ns'):  # fmt: skip
            if getattr(self, name) < 0:
                raise ConfigError(f'{name} {getattr(self, name)} must be >= 0')
        for name in ('max_gap_windows', 'reorder_window', 'max_seq_gap', 'geometry_confirm',
                     'max_kept_events', 'max_image_pixels'):
            if getattr(self, name) < 1:
                raise ConfigError(f'{name} {getattr(self, name)} must be >= 1')


@dataclasses.dataclass
class InputStats:
    """Counts since construction (restarts included). Each packet is counted once: as
    decoded (``packets``), or in one of the counters of :attr:`bad_packets`; a packet
    that never came is counted in ``lost_packets`` (a bad one is not also lost)."""

    packets: int = 0
    """Packets decoded."""
    lost_packets: int = 0
    """Packets missing from seq gaps of at most ``max_seq_gap``; bad packets (the
    unreadable ones and those with impossible fields, whose seq is not known or not
    trusted) are taken out of the next gap."""
    out_of_order: int = 0
    """Packets with a seq at or below the last one (late or duplicate: within
    ``reorder_window``, stamped no later), dropped."""
    truncated: int = 0
    """Packets whose payload size does not fit the encoding, dropped."""
    unknown_encoding: int = 0
    """Packets of an encoding not decoded here, dropped."""
    bad_geometry: int = 0
    """Packets with width or height 0 or above 2048 (e.g. 4294967295), dropped
    undecoded."""
    geometry_changes: int = 0
    """Packets whose sensor size differs from the stream's, dropped."""
    stamp_backwards: int = 0
    """Packets whose header stamp went back a little, dropped."""
    restarts: int = 0
    """Stream restarts (seq, stamp or sensor time went far back; seq went back with a
    later stamp or jumped more than ``max_seq_gap`` ahead; size confirmed changed)."""
    unreadable: int = 0
    """Packets whose bytes could not be read at all (:meth:`EventInput.drop_unreadable`)."""
    internal_errors: int = 0
    """Packets or frames that raised an unexpected error (a bug), dropped."""
    images: int = 0
    """Frames converted."""
    bad_images: int = 0
    """Frames dropped (encoding, step or size, undecodable compressed data)."""
    oversized_images: int = 0
    """Frames dropped unconverted: larger than ``max_image_pixels``."""
    windows: int = 0
    """Windows given out."""
    events_not_kept: int = 0
    """With ``keep_events``: events dropped from the held ones beyond
    ``max_kept_events`` (their windows' ``events`` lack them)."""
    last_restart_reason: str = ''

    @property
    def bad_packets(self) -> int:
        """Packets dropped for any reason."""
        return (self.out_of_order + self.truncated + self.unknown_encoding
                + self.bad_geometry + self.geometry_changes + self.stamp_backwards
                + self.unreadable + self.internal_errors)  # fmt: skip


class RateLimitedLog:
    """Calls ``log(message)`` at most once per ``interval_s`` per key (monotonic time),
    appending how many messages of that key were suppressed meanwhile."""

    def __init__(
        self,
        log: Callable[[str], None] | None,
        interval_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._log = log
        self._interval = float(interval_s)
        self._clock = clock
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def __call__(self, key: str, message: str) -> None:
        if self._log is None:
            return
        now = self._clock()
        last = self._last.get(key)
        if last is not None and now - last < self._interval:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        n = self._suppressed.pop(key, 0)
        self._last[key] = now
        self._log(message + (f' ({n} similar suppressed)' if n else ''))


class EventInput:
    """Input side for one event topic (and optionally one image topic).

    Args:
        config: event tensor config (from the model's checkpoint).
        image_config: image config (from the checkpoint) when images are used.
        params: run-time parameters.
        topic, image_topic: names used in log lines.
        log: callback taking one line (e.g. a node logger's warning), or None.
        clock: monotonic seconds for rate limiting (tests inject one).

    Methods return lists of :class:`eva_ros.stream.windows.Window`, oldest first; with images,
    windows come out once paired (their ``rgb`` set, or zeros / skipped by policy).
    """

    def __init__(
        self,
        config: EventTensorConfig | None = None,
        image_config: ImageConfig | None = None,
        params: InputParams | None = None,
        topic: str = EVENTS.name,
        image_topic: str = IMAGES.name,
        log: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config or EventTensorConfig()
        self.image_config = image_config or ImageConfig(size=self.config.size)
        self.params = params or InputParams()
        if self.image_config.size != self.config.size:
            raise ConfigError(
                f'image size {self.image_config.size} != event tensor size {self.config.size}'
            )
        self.topic = topic
        self.image_topic = image_topic
        self.stats = InputStats()
        self._log = RateLimitedLog(log, self.params.log_interval_s, clock)
        self.offset = OffsetEstimator(self.params.offset_alpha, self.params.offset_jump_ns)
        p = self.params
        self.sync = (
            Synchronizer(p.max_image_age_ns, p.missing_image, p.image_wait_ns,
                         (3, self.config.size, self.config.size),
                         max_skew_ns=p.max_image_skew_ns, pairing=p.image_pairing)
            if p.use_images else None
        )  # fmt: skip
        self._window_stats = WindowStats()
        self._decoder_counters = Evt3Counters()
        self._new_stream()

    # ------------------------------------------------------------------ stream state

    def _new_stream(self) -> None:
        s = self.config.size
        self.decoder = StreamDecoder()
        self._kept: list[np.ndarray] = []  # keep_events: decoded, not yet in a window
        self._kept_n = 0
        self.builder: WindowBuilder | None = None
        self._last_seq: int | None = None
        self._last_stamp: int | None = None
        self._unsequenced = 0  # bad packets of unknown seq since the last seq seen
        self._pending_geometry: tuple[int, int, str] | None = None
        self._pending_count = 0
        self._stack = FrameStack(self.config.stack, s)
        self._rgb_stack = FrameStack(self.config.stack, s, channels=3)
        self._last_index: int | None = None
        self._last_rgb_index: int | None = None
        self.offset.reset('stream restarted')
        if self.sync is not None:
            self.sync.reset()

    def _restart(self, reason: str) -> None:
        self._fold_counters()
        self.stats.restarts += 1
        self.stats.last_restart_reason = reason
        self._log('restart', f'{self.topic}: stream restarted: {reason}')
        self._new_stream()

    def _fold_counters(self) -> None:
        """Keep the counts of the decoder and window builder that are about to go."""
        c = self.decoder.counters
        d = self._decoder_counters
        self._decoder_counters = Evt3Counters(
            **{f.name: getattr(d, f.name) + getattr(c, f.name) for f in dataclasses.fields(d)}
        )
        if self.builder is not None:
            b = self.builder.stats
            w = self._window_stats
            for f in dataclasses.fields(w):
                setattr(w, f.name, getattr(w, f.name) + getattr(b, f.name))

    @property
    def decoder_counters(self) -> Evt3Counters:
        """What the decoders dropped (events without time or address, out of range,
        unknown words...), since construction."""
        c, d = self.decoder.counters, self._decoder_counters
        return Evt3Counters(
            **{f.name: getattr(d, f.name) + getattr(c, f.name) for f in dataclasses.fields(d)}
        )

    @property
    def window_stats(self) -> WindowStats:
        """Windows, empty/skipped windows, late events, time resets, since construction."""
        w = dataclasses.replace(self._window_stats)
        if self.builder is not None:
            for f in dataclasses.fields(w):
                setattr(w, f.name, getattr(w, f.name) + getattr(self.builder.stats, f.name))
        return w

    # ------------------------------------------------------------------ packets

    def _drop(self, counter: str, message: str) -> list[Window]:
        setattr(self.stats, counter, getattr(self.stats, counter) + 1)
        self._log(counter, f'{self.topic}: dropped packet: {message}')
        self.decoder.resync()  # the decoder lost words: its y / x are stale
        return []

    def _drop_unsequenced(self, counter: str, message: str) -> list[Window]:
        """Drop a packet whose seq is unknown or not trusted: counted in ``counter``,
        and taken out of the next seq gap (it is bad, not also lost)."""
        self._unsequenced += 1
        return self._drop(counter, message)

    def drop_unreadable(self, reason: str) -> None:
        """Count one event packet whose bytes could not be read (e.g. the
        :class:`~eva_ros.errors.DecodeError` of :func:`eva_ros.stream.cdr.read_event_packet`,
        ``reason`` its message): a bad packet (``unreadable``), not also a lost one when
        the next packet's seq skips it. Logged (rate limited)."""
        self.stats.unreadable += 1
        self._unsequenced += 1
        self._log('unreadable', f'{self.topic}: dropped unreadable packet: {reason}')
        self.decoder.resync()

    def push_packet(
        self,
        stamp_ns: int,
        seq: int,
        width: int,
        height: int,
        encoding: str,
        time_base: int,
        is_bigendian: bool,
        payload: Payload,
    ) -> list[Window]:
        """Add one EventPacket (its fields; stamp in ns); return the windows it closed.

        Never raises: bad packets are dropped, counted and logged.
        """
        try:
            return self._push_packet(
                stamp_ns, seq, width, height, encoding, time_base, is_bigendian, payload
            )
        except EvaError as e:
            return self._drop('internal_errors', f'seq {seq}: {e}')
        except Exception as e:  # the node must not die of one packet; counted, logged
            return self._drop('internal_errors', f'seq {seq}: {type(e).__name__}: {e}')

    def _push_packet(
        self, stamp_ns: int, seq: int, width: int, height: int, encoding: str,
        time_base: int, is_bigendian: bool, payload: Payload,
    ) -> list[Window]:  # fmt: skip
        # One EVT3 packet's way: seq and stamp checked here, then the stream decoder
        # checks it (check: encoding, size, payload) and the window builder bins its
        # words through the decoder's state (push_evt3 -> StreamDecoder.bin_evt3); the
        # windows it closes are stamped, scaled and stacked here (_after_push).
        p = self.params
        d = self.decoder
        if encoding != d.encoding or width != d.width or height != d.height:
            # Not the stream's fields (or its first packet): fields no stream may have
            # make the packet bad, and its seq is not trusted either (a corrupt packet
            # must not restart the stream, nor count the packets up to its seq lost).
            try:
                check_fields(encoding, width, height)
            except UnknownEncodingError as e:
                return self._drop_unsequenced('unknown_encoding', f'seq {seq}: {e}')
            except GeometryError as e:
                return self._drop_unsequenced('bad_geometry', f'seq {seq}: {e}')
        last = self._last_seq
        if last is not None and seq == last + 1:  # the next packet: nothing to count
            self._unsequenced = 0
        elif self._next_seq(seq, stamp_ns):
            return []
        if self._last_stamp is not None and stamp_ns < self._last_stamp:
            back = self._last_stamp - stamp_ns
            if back <= p.stamp_backstep_ns:
                self._last_seq = seq
                self.stats.stamp_backwards += 1
                self._log(
                    'stamp_backwards',
                    f'{self.topic}: dropped packet: seq {seq} stamp {stamp_ns} ns is '
                    f'{back} ns before the previous one',
                )
                self.decoder.resync()
                return []
            self._restart(f'header stamp went back by {back / 1e9:.3f} s')
        self._last_seq = seq
        try:  # (self.decoder, not d: the seq or stamp may have restarted the stream)
            words = self.decoder.check(encoding, width, height, payload)
        except DecodeError as e:  # check changed nothing: counted and logged by reason
            restarted = self._rejected(e, seq, encoding, width, height, payload)
            if restarted is None:
                return []
            words = restarted
        else:
            if self._pending_geometry is not None:  # a good packet: no new size pending
                self._pending_geometry, self._pending_count = None, 0
        self._last_stamp = stamp_ns
        if self.builder is None:  # the stream's first packet
            self.builder = WindowBuilder(
                self.config, width, height, p.max_backstep_us, p.max_gap_windows
            )
        b = self.builder
        if encoding == 'evt3':
            if p.keep_events:  # decoded once into events the windows keep, binned from them
                events = self.decoder.decode_words(words)
                self._keep(events)
                raws = b.push_events(events)
            else:
                raws = b.push_evt3(self.decoder, words)
        else:
            events = decode_mono(words, width, height, time_base)
            if p.keep_events:
                self._keep(events)
            raws = b.push_events(events)
        out = self._after_push(b, stamp_ns, raws)
        self.stats.packets += 1  # only now: a packet that raised is an internal error only
        return out

    def _next_seq(self, seq: int, stamp_ns: int) -> bool:
        """Check a packet's seq against the last one (and its stamp, to tell a late
        packet from a restarted publisher): count the packets lost before it, or restart
        the stream when the numbering started again; True when the packet is late or a
        duplicate (counted, logged: drop it)."""
        p = self.params
        last, unsequenced = self._last_seq, self._unsequenced
        if last is None:
            self._unsequenced = 0
            return False
        if seq <= last:
            back = None if self._last_stamp is None else self._last_stamp - stamp_ns
            if last - seq > p.reorder_window:
                self._restart(f'seq went back from {last} to {seq}')
            elif back is not None and back < 0:  # a late packet is stamped earlier
                self._restart(f'seq went back from {last} to {seq} with a later stamp')
            elif back is not None and back > p.stamp_backstep_ns:
                self._restart(f'seq went back from {last} to {seq} and the stamp by '
                              f'{back / 1e9:.3f} s')
            else:
                self.stats.out_of_order += 1
                self._log('out_of_order', f'{self.topic}: dropped packet: seq {seq} after '
                          f'seq {last} (late or duplicate)')
                return True  # the bad packets since the last seq may still be in its gap
        elif seq - last - 1 > p.max_seq_gap:
            self._restart(f'seq jumped from {last} to {seq} (more than max_seq_gap '
                          f'{p.max_seq_gap} packets ahead)')
        elif seq > last + 1:
            lost = seq - last - 1 - min(unsequenced, seq - last - 1)
            self.decoder.resync()
            if lost:
                self.stats.lost_packets += lost
                self._log('lost', f'{self.topic}: {lost} packets lost before seq {seq}')
        self._unsequenced = 0
        return False

    def _rejected(
        self, error: DecodeError, seq: int, encoding: str, width: int, height: int,
        payload: Payload,
    ) -> Words | None:  # fmt: skip
        """A packet :meth:`StreamDecoder.check` raised ``error`` for: dropped (counted by
        reason and logged), None; or, after ``geometry_confirm`` packets in a row with a
        new sensor size or encoding, the stream restarted with it and its words."""
        d = self.decoder
        if isinstance(error, UnknownEncodingError):
            self._drop('unknown_encoding', f'seq {seq}: {error}')
            return None
        if isinstance(error, GeometryError):
            self._drop('bad_geometry', f'seq {seq}: {error}')
            return None
        if isinstance(error, StreamChangedError):
            new = (width, height, encoding)
            if new != self._pending_geometry:
                self._pending_geometry, self._pending_count = new, 0
            self._pending_count += 1
            if self._pending_count < self.params.geometry_confirm:
                self._drop(
                    'geometry_changes',
                    f'seq {seq}: sensor {width}x{height} {encoding!r}, stream is '
                    f'{d.width}x{d.height} {d.encoding!r}',
                )
                return None
            self._restart(f'sensor changed to {width}x{height} {encoding!r}')
            try:  # starts the new stream
                words = self.decoder.check(encoding, width, height, payload)
            except DecodeError as e:
                return self._rejected(e, seq, encoding, width, height, payload)
            self._pending_geometry, self._pending_count = None, 0
            return words
        # The payload does not fit the encoding.
        self._pending_geometry, self._pending_count = None, 0  # not a new size
        self._drop('truncated', f'seq {seq}: {error}')
        return None

    def push_events(
        self, stamp_ns: int, events: np.ndarray, width: int, height: int
    ) -> list[Window]:
        """Add decoded events (EVENT_DTYPE, e.g. a legacy EventArray) stamped ``stamp_ns``.

        Never raises: bad input is dropped, counted and logged.
        """
        try:
            if events.dtype != EVENT_DTYPE:
                raise TypeError(f'events dtype {events.dtype} is not EVENT_DTYPE')
            check_geometry(width, height)
            if self.builder is None:
                self.builder = WindowBuilder(
                    self.config, width, height, self.params.max_backstep_us,
                    self.params.max_gap_windows,
                )  # fmt: skip
            b = self.builder
            if (width, height) != (b.grid.width, b.grid.height):
                return self._drop('geometry_changes', f'sensor {width}x{height} changed')
            self.stats.packets += 1
            if self.params.keep_events:
                self._keep(events)
            return self._after_push(b, stamp_ns, b.push_events(events))
        except DecodeError as e:
            return self._drop('bad_geometry', str(e))
        except Exception as e:  # the node must not die of one message; counted, logged
            return self._drop('internal_errors', f'{type(e).__name__}: {e}')

    def _after_push(self, b: WindowBuilder, stamp_ns: int, raws: list[RawWindow]) -> list[Window]:
        out: list[Window] = []
        if b.reset_flag:
            # Sensor time went back (a loop): windows before the restart carry the old
            # clock offset; the estimate restarts from the new time.
            b.reset_flag = False
            split = b.restart_split
            out += self._finish(raws[:split])
            raws = raws[split:]
            self._kept, self._kept_n = [], 0  # its own events: this packet's after the reset
            self._stack.clear()
            self._rgb_stack.clear()
            self._last_index = self._last_rgb_index = None
            self.offset.reset('sensor time went back')
            if self.sync is not None:
                out += self._pairs_to_windows(self.sync.tick(1 << 62))
                self.sync.reset()
            self.offset.update(stamp_ns, b.restart_t_us)
            self._log('time_reset', f'{self.topic}: sensor time went back to {b.restart_t_us} us')
        elif b.first_t_us is not None and self.offset.update(stamp_ns, b.first_t_us):
            self._log('offset', f'{self.topic}: {self.offset.last_reset_reason}')
        if not raws:  # most packets close no window (one in 20 at 1 ms packets)
            return out
        return out + self._finish(raws)

    # ------------------------------------------------------------------ windows

    def _finish(self, raws: list[RawWindow]) -> list[Window]:
        out: list[Window] = []
        for r in raws:
            stamp = self.offset.to_ros_ns(r.t_end_us)
            if stamp is None:  # no timed event yet (cannot happen after an event)
                continue
            if self._last_index is not None and r.index != self._last_index + 1:
                self._stack.clear()  # a skip or restart: older windows are not neighbours
            self._last_index = r.index
            frame = self._stack.push(scale_counts(r.counts, self.config))
            events = self._take(r.t_start_us, r.t_end_us) if self.params.keep_events else None
            w = Window(r.index, r.t_start_us, r.t_end_us, stamp, frame, r.n_events,
                       events=events)
            if self.sync is None:
                out.append(w)
            else:
                out += self._pairs_to_windows(self.sync.push_window(w))
        self.stats.windows += len(out)
        return out

    def _keep(self, events: np.ndarray) -> None:
        """Hold a packet's decoded events for the windows they fall in (keep_events)."""
        if not len(events):
            return
        self._kept.append(events)
        self._kept_n += len(events)
        while self._kept_n > self.params.max_kept_events and len(self._kept) > 1:
            gone = self._kept.pop(0)
            self._kept_n -= len(gone)
            self.stats.events_not_kept += len(gone)

    def _take(self, t_start_us: int, t_end_us: int) -> np.ndarray:
        """The held events of window [t_start_us, t_end_us); those before it are dropped
        (late: the builder did not count them either), those after it kept."""
        if len(self._kept) > 1:  # as bytes: a structured concatenate copies field by field
            held = np.concatenate([np.ascontiguousarray(a).view(np.uint8)
                                   for a in self._kept]).view(EVENT_DTYPE)
        else:
            held = self._kept[0] if self._kept else empty_events()
        t = held['t']
        if len(t) < 2 or bool((t[1:] >= t[:-1]).all()):  # in time order (no late events)
            lo, hi = np.searchsorted(t, (t_start_us, t_end_us))
            mine, later = held[lo:hi], held[hi:]
        else:
            mine, later = held[(t >= t_start_us) & (t < t_end_us)], held[t >= t_end_us]
        self._kept, self._kept_n = ([later], len(later)) if len(later) else ([], 0)
        return mine

    def _pairs_to_windows(self, pairs: list[Pair]) -> list[Window]:
        out: list[Window] = []
        for pair in pairs:
            w = pair.window
            if self._last_rgb_index is not None and w.index != self._last_rgb_index + 1:
                self._rgb_stack.clear()
            self._last_rgb_index = w.index
            rgb = self._rgb_stack.push(pair.image)
            out.append(dataclasses.replace(w, rgb=rgb, rgb_stamp_ns=pair.image_stamp_ns))
        return out

    def push_image(self, stamp_ns: int, encoding: str, width: int, height: int, step: int,
                   is_bigendian: bool, data: Payload) -> list[Window]:  # fmt: skip
        """Add one sensor_msgs/Image (its fields; stamp in ns); return windows it paired.

        Ignored (returns []) when images are not used. Never raises: a bad or oversized
        frame is dropped, counted and logged.
        """
        return self._push_frame(stamp_ns, lambda: image_to_tensor(
            encoding, width, height, step, is_bigendian, data, self.image_config,
            self.params.max_image_pixels))

    def push_compressed_image(self, stamp_ns: int, fmt: str, data: Payload) -> list[Window]:
        """Add one sensor_msgs/CompressedImage (stamp in ns, ``format``, JPEG / PNG bytes);
        return windows it paired. As :meth:`push_image`."""
        return self._push_frame(stamp_ns, lambda: compressed_to_tensor(
            fmt, data, self.image_config, self.params.max_image_pixels))

    def _push_frame(self, stamp_ns: int, convert: Callable[[], np.ndarray]) -> list[Window]:
        """Convert a frame (``convert()``: its model input) and pair it with windows."""
        if self.sync is None:
            return []
        try:
            tensor = convert()
        except ImageTooLargeError as e:
            self.stats.oversized_images += 1
            self._log('oversized_image',
                      f'{self.image_topic}: dropped image stamped {stamp_ns}: {e}')
            return []
        except DecodeError as e:
            self.stats.bad_images += 1
            self._log('bad_image', f'{self.image_topic}: dropped image stamped {stamp_ns}: {e}')
            return []
        except Exception as e:  # the node must not die of one frame; counted, logged
            self.stats.internal_errors += 1
            self._log('internal', f'{self.image_topic}: dropped image: {type(e).__name__}: {e}')
            return []
        self.stats.images += 1
        off_clock = self.sync.stats.frames_off_clock
        clock = self.sync.clock_ns
        out = self._pairs_to_windows(self.sync.push_image(stamp_ns, tensor))
        if self.sync.stats.frames_off_clock > off_clock and clock is not None:
            self._log('image_off_clock',
                      f'{self.image_topic}: dropped image stamped {stamp_ns}: '
                      f'{(stamp_ns - clock) / 1e9:+.1f} s from the event clock (limit '
                      f'{self.sync.max_skew_ns / 1e9:g} s)')
        self.stats.windows += len(out)
        return out

    def tick(self, now_ros_ns: int) -> list[Window]:
        """Close windows whose end + max_wait_ns the ROS clock (ns) has passed, and
        windows whose frame wait is over; return them. Call it at >= 50 Hz."""
        out: list[Window] = []
        try:
            if self.builder is not None:
                sensor_now = self.offset.to_sensor_us(now_ros_ns - self.params.max_wait_ns)
                if sensor_now is not None:
                    out += self._finish(self.builder.close_until(sensor_now))
            if self.sync is not None:
                pairs = self._pairs_to_windows(self.sync.tick(now_ros_ns))
                self.stats.windows += len(pairs)
                out += pairs
        except Exception as e:  # the node must not die of a timer; counted, logged
            self.stats.internal_errors += 1
            self._log('internal', f'{self.topic}: tick failed: {type(e).__name__}: {e}')
        return out

    def flush(self) -> list[Window]:
        """Close the open window and decide every waiting one (end of a bag)."""
        out: list[Window] = []
        if self.builder is not None and self.builder.open_index is not None:
            end = (self.builder.open_index + 1) * self.config.window_us
            out += self._finish(self.builder.close_until(end))
        if self.sync is not None:
            pairs = self._pairs_to_windows(self.sync.tick(1 << 62))
            self.stats.windows += len(pairs)
            out += pairs
        return out
