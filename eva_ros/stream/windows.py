"""Fixed event windows on a sensor-time grid, the paper's event tensor, clock offset.

Event tensor (paper, Inputs): per pixel, the number of ON events minus the number of
OFF events in one window of ``window_us`` (20 ms), binned from the sensor to
``size`` x ``size`` (80 x 80) by summing. Counts are accumulated in int32 (a 20 ms
window cannot overflow it; the original code's uint8 wrap-around is not repeated),
then scaled to [-1, 1] by the rule of :class:`EventTensorConfig`:

    frame = clip(count / full_scale, -1, 1)

so an empty bin is 0, a bin with ``full_scale`` more ON than OFF events (or more) is
+1. ``k = stack`` consecutive windows are stacked as k channels, oldest first.

Binning of other sensor sizes (:func:`binning`): one integer factor
``f = max(1, min(width, height) // size)`` for both axes (pixels stay square), and the
central ``size*f`` x ``size*f`` region of the sensor is kept (centre crop; 320x320 ->
f = 4, no crop; 640x480 -> f = 6, the central 480x480; 346x260 -> f = 3, the central
240x240). A sensor smaller than ``size`` (f = 1) is centred in the grid, zero padded.

Windows (:class:`WindowBuilder`) are ``[index * window_us, (index + 1) * window_us)``
in sensor time (us). The open window closes when an event at or past its end arrives
(:meth:`WindowBuilder.push_evt3`, :meth:`WindowBuilder.push_events`) or when told the
sensor clock has passed its end (:meth:`WindowBuilder.close_until`, which the pipeline
drives from the ROS clock plus a bounded wait, so a quiet scene still gives windows).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from eva_ros.errors import ConfigError
from eva_ros.stream.evt3 import (
    BIN_BACKWARD,
    BIN_DONE,
    BIN_PAST_END,
    HIST_PAD,
    INFO_FIRST_T,
    INFO_LATE,
    INFO_OFF,
    INFO_ON,
    INFO_OUT_OF_RANGE,
    INFO_SIZE,
    INFO_T_END,
    INFO_T_LATE,
    INFO_T_RESET,
    LUT_OUT_CROP,
    LUT_OUT_SENSOR,
    LUT_SIZE,
    Evt3Decoder,
    Words,
    bin_kernel,
    bin_table,
)

if TYPE_CHECKING:  # the decoder is only called (push_evt3), never built, here
    from eva_ros.stream.decode import StreamDecoder

# ----------------------------------------------------------------------------- config


@dataclasses.dataclass(frozen=True)
class EventTensorConfig:
    """How windows become model inputs; saved inside each checkpoint.

    Attributes:
        window_us: window length, us of sensor time (paper: 20 ms).
        size: output side, bins (paper: 80).
        full_scale: net ON-OFF count per bin that maps to +-1 (frame =
            clip(count / full_scale, -1, 1)). Default 16: one net event per pixel
            of a 4x4 bin in the window; the fast ball's edge bins saturate, single
            noise events give +-1/16.
        stack: consecutive windows stacked as channels (1: 50 Hz model; 2: the
            paper's 25 Hz variant).
    """

    window_us: int = 20_000
    size: int = 80
    full_scale: float = 16.0
    stack: int = 1

    def __post_init__(self) -> None:
        if not (1_000 <= self.window_us <= 1_000_000):
            raise ConfigError(f'window_us {self.window_us} is out of 1000..1000000')
        if not (8 <= self.size <= 1024):
            raise ConfigError(f'size {self.size} is out of 8..1024')
        if not (self.full_scale > 0):
            raise ConfigError(f'full_scale {self.full_scale} must be > 0')
        if not (1 <= self.stack <= 8):
            raise ConfigError(f'stack {self.stack} is out of 1..8')

    def to_dict(self) -> dict[str, Any]:
        """Plain dict, for a checkpoint."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EventTensorConfig:
        """Rebuild from :meth:`to_dict` output; unknown or missing keys raise ConfigError."""
        names = {f.name for f in dataclasses.fields(cls)}
        if set(d) != names:
            raise ConfigError(
                f'event tensor config keys {sorted(d)} do not match {sorted(names)}'
            )
        return cls(**d)


# ----------------------------------------------------------------------------- binning



@dataclasses.dataclass(frozen=True)
class Binning:
    """Sensor pixel -> bin mapping: bin = (pixel - offset) // factor, if in 0..size-1."""

    width: int
    height: int
    size: int
    factor: int
    x0: int
    """Sensor x of bin column 0's left edge (negative: the grid is wider, padded)."""
    y0: int

    @functools.cached_property
    def luts(self) -> tuple[np.ndarray, np.ndarray]:
        """(xlut, ylut): per sensor x the bin column, per sensor y the bin row * size;
        -1 outside the crop, -2 outside the sensor."""
        xs = np.arange(LUT_SIZE)
        ys = np.arange(LUT_SIZE)
        cx = (xs - self.x0) // self.factor
        cy = (ys - self.y0) // self.factor
        xlut = np.where((cx >= 0) & (cx < self.size), cx, LUT_OUT_CROP)
        ylut = np.where((cy >= 0) & (cy < self.size), cy * self.size, LUT_OUT_CROP)
        xlut[self.width :] = LUT_OUT_SENSOR
        ylut[self.height :] = LUT_OUT_SENSOR
        return xlut.astype(np.int32), ylut.astype(np.int32)

    @functools.cached_property
    def table(self) -> np.ndarray:
        """This binning as the fused EVT3 kernel's table (:func:`eva_ros.stream.evt3.bin_table`):
        :attr:`luts` and the binned sensor columns [max(0, x0), min(width, x0 + size * factor))."""
        xlut, ylut = self.luts
        x_lo = max(0, self.x0)
        x_hi = min(self.width, self.x0 + self.size * self.factor)
        return bin_table(xlut, ylut, self.factor, self.x0, x_lo, x_hi)


@functools.cache
def binning(width: int, height: int, size: int = 80) -> Binning:
    """The binning of a width x height sensor to size x size (see the module doc)."""
    factor = max(1, min(width, height) // size)
    return Binning(
        width=width, height=height, size=size, factor=factor,
        x0=(width - size * factor) // 2, y0=(height - size * factor) // 2,
    )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _bin_arrays(
    x: np.ndarray, y: np.ndarray, p: np.ndarray, t: np.ndarray, start: int,
    width: int, height: int, xlut: np.ndarray, ylut: np.ndarray, hist: np.ndarray,
    info: np.ndarray,
) -> tuple[int, int]:  # fmt: skip
    """Bin events[start:] into ``hist`` until one at/past t_end or before t_reset (us,
    from ``info`` as the fused EVT3 kernel reads them).

    Returns (position, status) as the fused EVT3 kernel (``evt3.bin_kernel``).
    """
    t_end = info[INFO_T_END]
    t_late = info[INFO_T_LATE]
    t_reset = info[INFO_T_RESET]
    for i in range(start, x.size):
        ti = t[i]
        if info[INFO_FIRST_T] < 0:
            info[INFO_FIRST_T] = ti
        if ti >= t_end:
            return i, BIN_PAST_END
        if ti < t_late:
            if ti < t_reset:
                return i, BIN_BACKWARD
            info[INFO_LATE] += 1
            continue
        xi = np.int64(x[i])
        yi = np.int64(y[i])
        if xi >= width or yi >= height:
            info[INFO_OUT_OF_RANGE] += 1
            continue
        c = xlut[xi]
        r = ylut[yi]
        if p[i]:
            info[INFO_ON] += 1
            if c >= 0 and r >= 0:
                hist[r + c] += 1
        else:
            info[INFO_OFF] += 1
            if c >= 0 and r >= 0:
                hist[r + c] -= 1
    return x.size, BIN_DONE


def bin_events(events: np.ndarray, grid: Binning) -> np.ndarray:
    """Net ON - OFF counts of ``events`` (EVENT_DTYPE) per bin: int32 (size, size).

    Events outside the sensor or the crop are not counted.
    """
    hist = np.zeros(grid.size * grid.size, dtype=np.int32)
    info = np.zeros(INFO_SIZE, dtype=np.int64)
    xlut, ylut = grid.luts
    big = 1 << 62
    info[INFO_T_END], info[INFO_T_LATE], info[INFO_T_RESET] = big, -big, -big
    _bin_arrays(
        events['x'], events['y'], events['p'], events['t'], 0, grid.width, grid.height,
        xlut, ylut, hist, info,
    )  # fmt: skip
    return hist.reshape(grid.size, grid.size)


@numba.njit(cache=True, nogil=True)
def _scale_int32(counts: np.ndarray, scale: float, frame: np.ndarray) -> None:
    """frame = clip(float32(counts) * float32(scale), -1, 1), C-contiguous arrays of one
    shape, in one pass."""
    c = counts.reshape(counts.size)
    f = frame.reshape(frame.size)
    s = np.float32(scale)  # (a float, not a numpy scalar, to the call: ~0.2 us less)
    for i in range(c.size):
        v = np.float32(c[i]) * s
        f[i] = min(max(v, np.float32(-1.0)), np.float32(1.0))


def scale_counts(counts: np.ndarray, config: EventTensorConfig) -> np.ndarray:
    """Scale int32 net counts to float32 in [-1, 1]: clip(count / full_scale, -1, 1)."""
    if counts.dtype == np.int32 and counts.flags.c_contiguous:
        # One pass instead of numpy's three (astype, multiply, clip): ~1 us, not ~5.7,
        # per 80x80 window; the same float32 arithmetic, so the same bits.
        frame = np.empty(counts.shape, dtype=np.float32)
        _scale_int32(counts, 1.0 / config.full_scale, frame)
        return frame
    frame = counts.astype(np.float32)
    frame *= np.float32(1.0 / config.full_scale)
    np.clip(frame, -1.0, 1.0, out=frame)
    return frame


# ----------------------------------------------------------------------------- windows

_LOW = -(1 << 62)  # a time before any other


@dataclasses.dataclass(frozen=True)
class RawWindow:
    """A closed window before scaling: net counts per bin and event totals.

    Attributes:
        index: grid index; t_start_us = index * window_us.
        t_start_us, t_end_us: sensor time, us; the window is [t_start_us, t_end_us).
        counts: int32 (size, size), ON - OFF per bin.
        n_on, n_off: CD events in the window (on the sensor, crop or not).
    """

    index: int
    t_start_us: int
    t_end_us: int
    counts: np.ndarray
    n_on: int
    n_off: int

    @property
    def n_events(self) -> int:
        """CD events in the window."""
        return self.n_on + self.n_off


@dataclasses.dataclass(frozen=True)
class Window:
    """A closed window, ready for the model: what the node and the dataset builder get.

    Attributes:
        index: grid index; t_start_us = index * window_us.
        t_start_us, t_end_us: sensor time, us; the window is [t_start_us, t_end_us).
        stamp_ns: ROS time of t_end_us (ns), through the clock offset estimate.
        frame: float32 (k, size, size) in [-1, 1], the k = stack latest windows,
            oldest first (this window last).
        n_events: CD events in this window.
        rgb: float32 (3k, size, size) in [-1, 1], the paired frames of the same k
            windows (R, G, B per window, oldest first), or None before pairing or
            when no frame was paired.
        rgb_stamp_ns: stamp of this window's paired frame (ns), or None.
        events: the window's own CD events (EVENT_DTYPE, full sensor resolution) when
            the input keeps them (``InputParams.keep_events``: tracker models), else None.
    """

    index: int
    t_start_us: int
    t_end_us: int
    stamp_ns: int
    frame: np.ndarray
    n_events: int
    rgb: np.ndarray | None = None
    rgb_stamp_ns: int | None = None
    events: np.ndarray | None = None

    @property
    def duration_ns(self) -> int:
        """Window length, ns."""
        return (self.t_end_us - self.t_start_us) * 1000


@dataclasses.dataclass
class WindowStats:
    """What a WindowBuilder noticed (counts since construction)."""

    windows: int = 0
    """Windows closed (emitted)."""
    empty_windows: int = 0
    """Windows emitted with no event (quiet scene, or a short gap)."""
    skipped_windows: int = 0
    """Windows not emitted because sensor time jumped ahead more than max_gap_windows."""
    late_events: int = 0
    """Events earlier than the open window (its predecessor already closed), dropped."""
    out_of_range_events: int = 0
    """Events of arrays outside the sensor, dropped (EVT3 counts them in its decoder)."""
    time_resets: int = 0
    """Sensor time went back more than max_backstep_us (a bag loop): grid restarted."""


class WindowBuilder:
    """Cuts one stream's events into windows on the sensor-time grid.

    Args:
        config: the event tensor config (window length, size).
        width, height: sensor size (px).
        max_backstep_us: events this much earlier than the open window are late (dropped,
            counted); earlier still means time went back (a bag loop, a sensor restart):
            the open window is emitted and the grid restarts at the new time.
        max_gap_windows: a jump ahead of at most this many windows emits the windows in
            between, empty; a longer jump skips them (counted), so that a clock jump
            never floods memory.

    State: the open window (index, int32 counts, event totals). :attr:`reset_flag` is
    set when time went back; the owner clears it after acting (e.g. resetting its clock
    offset estimate).
    """

    def __init__(
        self,
        config: EventTensorConfig,
        width: int,
        height: int,
        max_backstep_us: int = 100_000,
        max_gap_windows: int = 50,
    ) -> None:
        self.config = config
        self.grid = binning(width, height, config.size)
        self.max_backstep_us = int(max_backstep_us)
        self.max_gap_windows = int(max_gap_windows)
        self._stats = WindowStats()
        self.reset_flag = False
        self._xlut, self._ylut = self.grid.luts
        self._table = self.grid.table
        self._hist = np.zeros(config.size * config.size + HIST_PAD, dtype=np.int32)
        self._info = np.zeros(INFO_SIZE, dtype=np.int64)
        self._index: int | None = None
        self._open(None)  # the open window's bounds, in _info where the kernels read them
        self.first_t_us: int | None = None
        """Sensor time (us) of the first event of the last push (None: no event)."""
        # what tells the sensor time the stream has reached, read only when asked
        # (us_to_close), not on every packet: the EVT3 decoder of the last push (its time
        # after it), or the event times of the last event push (the last one)
        self._time_source: Evt3Decoder | np.ndarray | None = None
        self.restart_split = 0
        """When reset_flag: how many windows of the last push precede the restart."""
        self.restart_t_us = 0
        """When reset_flag: sensor time (us) of the first event after the restart."""

    @property
    def stats(self) -> WindowStats:
        """Counts since construction (late and out-of-range events included)."""
        s = self._stats
        s.late_events = int(self._info[INFO_LATE])
        s.out_of_range_events = int(self._info[INFO_OUT_OF_RANGE])
        return s

    @property
    def open_index(self) -> int | None:
        """Grid index of the open window (None before the first event)."""
        return self._index

    def reset(self) -> None:
        """Drop the open window and start again with the next event."""
        self._open(None)
        self._hist[:] = 0
        self._info[INFO_ON] = self._info[INFO_OFF] = 0

    def _open(self, index: int | None) -> None:
        self._index = index
        info = self._info
        if index is None:  # the first event stops the kernel: it opens a window
            info[INFO_T_END] = info[INFO_T_LATE] = info[INFO_T_RESET] = _LOW
        else:
            t0 = index * self.config.window_us
            info[INFO_T_END] = t0 + self.config.window_us
            info[INFO_T_LATE] = t0
            info[INFO_T_RESET] = t0 - self.max_backstep_us

    def _emit(self, index: int, out: list[RawWindow]) -> None:
        """Close window ``index`` (the open one) into ``out``."""
        info = self._info
        w = self.config.window_us
        n = self.config.size
        n_on, n_off = info.item(INFO_ON), info.item(INFO_OFF)
        # The closed window keeps the histogram's buffer as its counts, the next one
        # gets a fresh zeroed one: ~0.4 us, where copying and clearing cost ~2.7.
        hist = self._hist
        self._hist = np.zeros(hist.size, dtype=np.int32)
        out.append(RawWindow(index, index * w, (index + 1) * w, hist[: n * n].reshape(n, n),
                             n_on, n_off))  # fmt: skip
        self._stats.windows += 1
        if n_on + n_off == 0:
            self._stats.empty_windows += 1
        info[INFO_ON] = 0
        info[INFO_OFF] = 0

    def _advance(self, index: int, out: list[RawWindow]) -> None:
        """Close the open window and the ones up to ``index`` (exclusive); open ``index``."""
        if self._index is not None:
            self._emit(self._index, out)
            gap = index - self._index - 1
            if gap > self.max_gap_windows:
                self._stats.skipped_windows += gap
            else:
                for k in range(self._index + 1, index):
                    self._index = k
                    self._emit(k, out)
        self._open(index)

    def _restart(self, t_us: int, out: list[RawWindow]) -> None:
        if self._index is not None:  # always: with none open, kernels stop past its end
            self._emit(self._index, out)
        self.restart_split = len(out)
        self.restart_t_us = t_us
        self._stats.time_resets += 1
        self.reset_flag = True
        self._open(t_us // self.config.window_us)

    def _stopped(self, status: int, t: int, out: list[RawWindow]) -> None:
        if status == BIN_PAST_END:
            self._advance(t // self.config.window_us, out)
        else:
            self._restart(t, out)

    def push_evt3(self, decoder: StreamDecoder, words: Words) -> list[RawWindow]:
        """Decode EVT3 ``words`` (as :meth:`StreamDecoder.check` gives them) with
        the stream's decoder straight into windows; return the windows this closed,
        oldest first.

        One call of the fused kernel on the decoder's state (what
        :meth:`StreamDecoder.bin_evt3` calls, here without its two calls around it: a
        packet per ms), again after each window this closes (it stops at the first event
        past the open window).

        Raises:
            DecodeError: the stream is not an EVT3 stream.
        """
        evt3 = decoder.evt3
        info = self._info  # (the bounds are there; INFO_FIRST_T reset by the call at word 0)
        if evt3 is None:
            decoder.bin_evt3(words, 0, self._table, self._hist, info)  # raises: says why
            return []
        state = evt3.state
        out: list[RawWindow] = []
        pos, status = bin_kernel(words, 0, state, self._table, self._hist, info)
        while status != BIN_DONE:  # one packet in 20: it closes a window
            self._stopped(status, evt3.time_us, out)
            pos, status = bin_kernel(words, pos, state, self._table, self._hist, info)
        first = info.item(INFO_FIRST_T)
        self.first_t_us = first if first >= 0 else None
        self._time_source = evt3
        return out

    def push_events(self, events: np.ndarray) -> list[RawWindow]:
        """Add events (EVENT_DTYPE, in stream order); return the windows this closed."""
        x, y, p, t = events['x'], events['y'], events['p'], events['t']
        g = self.grid
        out: list[RawWindow] = []
        info = self._info
        info[INFO_FIRST_T] = -1
        args = (g.width, g.height, self._xlut, self._ylut)
        pos, status = _bin_arrays(x, y, p, t, 0, *args, self._hist, info)
        while status != BIN_DONE:
            self._stopped(status, int(t[pos]), out)  # (a new histogram when it closed one)
            pos, status = _bin_arrays(x, y, p, t, pos, *args, self._hist, info)
        first = info.item(INFO_FIRST_T)
        self.first_t_us = first if first >= 0 else None
        if len(t):
            self._time_source = t
        return out

    def us_to_close(self) -> int | None:
        """Sensor time (us) from where the stream has reached to the end of the open
        window (None before the first event): how soon, in sensor time, the next window
        closes."""
        src = self._time_source
        if self._index is None or src is None:
            return None
        reached = int(src[-1]) if isinstance(src, np.ndarray) else src.time_us
        return int(self._info.item(INFO_T_END)) - reached

    def close_until(self, t_us: int) -> list[RawWindow]:
        """Close every window that ends at or before sensor time ``t_us`` (us).

        At most ``max_gap_windows`` windows are emitted per call; beyond that the grid
        jumps ahead (counted as skipped). Nothing happens before the first event.
        """
        out: list[RawWindow] = []
        if self._index is None:
            return out
        w = self.config.window_us
        due = t_us // w  # windows with index < due have ended
        if due <= self._index:
            return out
        self._advance(due, out)
        return out


class FrameStack:
    """The last ``k`` frames of ``channels`` channels each, stacked oldest first:
    float32 (k * channels, size, size).

    Until k frames have been pushed since construction or :meth:`clear` the missing
    (older) channels are zeros, as at the start of a recording.
    """

    def __init__(self, k: int, size: int, channels: int = 1) -> None:
        self._c = int(channels)
        self._frames = np.zeros((k * self._c, size, size), dtype=np.float32)

    def clear(self) -> None:
        """Forget the frames (time went back or jumped: they are not neighbours)."""
        self._frames = np.zeros_like(self._frames)  # (never writes an array it returned)

    def push(self, frame: np.ndarray) -> np.ndarray:
        """Add the newest frame ((size, size) or (channels, size, size)); return a new
        stacked array."""
        f, c = self._frames, self._c
        new = np.empty_like(f)
        if len(f) > c:
            new[:-c] = f[c:]
        new[-c:] = frame.reshape(c, f.shape[1], f.shape[2])
        self._frames = new
        # One frame (k = 1): the stack keeps nothing of it for later, so the array is
        # the caller's; with older frames the caller gets a copy of the stack's own.
        return new if len(new) == c else new.copy()


# ----------------------------------------------------------------------------- clock


class OffsetEstimator:
    """Estimate of ROS time minus sensor time, from packet stamps.

    Each packet gives one measurement: ``header.stamp (ns) - 1000 * t_first (us)``, the
    sensor time of the packet's first event. The estimate starts at the first
    measurement and follows ``offset += alpha * (measurement - offset)`` (alpha 1/100,
    as the ROS event renderer), so jitter is averaged over ~100 packets (~0.1 s at the
    driver's 1 ms packets).

    Jumps: a measurement more than ``jump_ns`` from the estimate is an outlier and is
    not averaged in; ``confirm`` outliers in a row mean the clocks really jumped
    (a bag loop with recorded stamps, sim time restarted, an NTP step, the camera
    restarted) and the estimate restarts at the latest measurement. Sensor or ROS time
    going backwards (a looping bag) is detected by the caller (the window builder, the
    pipeline), which calls :meth:`reset`. Counted in :attr:`resets`, the last cause in
    :attr:`last_reset_reason`.

    Failure modes (what the estimate cannot know):

    - header.stamp is host time at arrival of the first event, so the offset includes
      the mean USB + driver latency (~1 ms) and its bursts: window stamps are late by
      that mean; a latency that changes slowly is followed slowly;
    - until ~100 packets after a start or reset, the estimate is biased by the first
      packet's latency (one noisy measurement);
    - a jump smaller than ``jump_ns`` is taken as drift and followed over ~100 packets;
    - a packet with no timed event gives no measurement; with no packets at all (quiet
      scene) the last estimate is used unchanged;
    - a replayer that re-stamps packets with its own clock gives its scheduling jitter.
    """

    def __init__(
        self, alpha: float = 0.01, jump_ns: int = 100_000_000, confirm: int = 3
    ) -> None:
        if not (0 < alpha <= 1):
            raise ConfigError(f'offset alpha {alpha} is out of (0, 1]')
        self.alpha = float(alpha)
        self.jump_ns = int(jump_ns)
        self.confirm = int(confirm)
        self.offset_ns: float | None = None
        self.resets = 0
        self.outliers = 0
        self.last_reset_reason = ''
        self._streak = 0

    def reset(self, reason: str) -> None:
        """Forget the estimate; the next measurement starts it again."""
        if self.offset_ns is not None:
            self.resets += 1
            self.last_reset_reason = reason
        self.offset_ns = None
        self._streak = 0

    def update(self, stamp_ns: int, sensor_t_us: int) -> bool:
        """Add one measurement; return True if it restarted the estimate (a jump)."""
        m = float(stamp_ns - sensor_t_us * 1000)
        offset = self.offset_ns  # (locals: this runs once per packet)
        if offset is None:
            self.offset_ns = m
            return False
        step = m - offset
        if abs(step) > self.jump_ns:
            self.outliers += 1
            self._streak += 1
            if self._streak >= self.confirm:
                self.resets += 1
                self.last_reset_reason = f'clock offset jumped by {step / 1e9:+.3f} s'
                self.offset_ns = m
                self._streak = 0
                return True
            return False
        self._streak = 0
        self.offset_ns = offset + self.alpha * step
        return False

    def to_ros_ns(self, sensor_t_us: int) -> int | None:
        """ROS time (ns) of a sensor time (us); None while no estimate."""
        if self.offset_ns is None:
            return None
        return int(sensor_t_us * 1000 + round(self.offset_ns))

    def to_sensor_us(self, ros_ns: int) -> int | None:
        """Sensor time (us, floor) of a ROS time (ns); None while no estimate."""
        if self.offset_ns is None:
            return None
        return int((ros_ns - round(self.offset_ns)) // 1000)
