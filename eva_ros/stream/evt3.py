"""Prophesee EVT 3.0: a stateful decoder and an encoder that writes what a sensor would.

The format (see ``shared/reference/events.md``): 16-bit little-endian words, type in
bits 15-12, payload in bits 11-0.

======  ===========  ===============================================================
code    word         meaning
======  ===========  ===============================================================
0x0     ADDR_Y       y = bits 10-0 (bit 11 system type, ignored); sets current y
0x2     ADDR_X       one event at (bits 10-0, y, t), polarity bit 11
0x3     VECT_BASE_X  base x = bits 10-0, vector polarity = bit 11
0x4     VECT_12      bit i of bits 11-0 set: event at base_x + i; then base_x += 12
0x5     VECT_8       bit i of bits 7-0 set: event at base_x + i; then base_x += 8
0x6     TIME_LOW     bits 11-0 of the 24-bit microsecond counter
0x8     TIME_HIGH    bits 23-12 of the 24-bit microsecond counter
0xA     EXT_TRIGGER  edge = bit 0, channel = bits 11-8 (a trigger event, not a CD one)
0x7 0xE 0xF          CONTINUED_4, OTHERS, CONTINUED_12: no CD event, skipped
other                unknown (e.g. 0x9999 padding): skipped and counted
======  ===========  ===============================================================

Decoding rules kept here, all counted in :class:`Evt3Counters`:

- an event needs a valid time (a TIME_HIGH *and* a TIME_LOW seen since the start or the
  last :meth:`Evt3Decoder.reset`) and a valid address (an ADDR_Y for every event, a
  VECT_BASE_X for vector words); events before them are dropped, never given a guess;
- the 24-bit counter wraps every 16.777216 s: a TIME_HIGH that goes back by at least
  half the range (2^23 us) is a wrap and adds 2^24 us; a smaller backward step is a bit
  error (counted, the time is taken as it is);
- events at x >= width or y >= height are dropped;
- y, base x, polarity and time carry over from one payload to the next.

Times are int64 microseconds of sensor time (no roll-over in practice). The hot loops
are numba kernels compiled once and cached on disk (``cache=True``), so a fresh process
pays only for loading them.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numba.core import types
from numba.extending import intrinsic, overload

from eva_ros.errors import DecodeError
from eva_ros.events import EVENT_DTYPE, TRIGGER_DTYPE
from eva_ros.stream.cdr import Payload

ScalarInt = int | np.integer[Any]
"""A scalar integer as the kernels take it: Python or numpy (numba compiles both as int64;
the kernels' annotations are for mypy, numba infers its own types)."""

# Word types (bits 15-12).
ADDR_Y = 0x0
ADDR_X = 0x2
VECT_BASE_X = 0x3
VECT_12 = 0x4
VECT_8 = 0x5
TIME_LOW = 0x6
CONTINUED_4 = 0x7
TIME_HIGH = 0x8
EXT_TRIGGER = 0xA
OTHERS = 0xE
CONTINUED_12 = 0xF

_WORD = np.dtype('<u2')
"""An EVT3 word: 16 bits, little-endian."""

TIME_RANGE_US = 1 << 24
"""Period of the EVT3 time counter: 16.777216 s, in us."""

_HALF_RANGE_HIGH = 1 << 11  # half the range, in TIME_HIGH units (4096 us each)
MAX_ENCODER_STEP_US = 1 << 22
"""The encoder never lets two TIME_HIGH words be further apart than this (4.19 s), so a
decoder can always tell a wrap from a forward jump."""

# Decoder state, one int64 array shared by the kernels (index -> meaning).
_Y, _BASE_X, _POL, _EPOCH, _HIGH12, _LOW, _FLAGS = range(7)
_C_NO_TIME, _C_NO_ADDR, _C_OUT_OF_RANGE, _C_UNKNOWN, _C_WRAPS, _C_BACKSTEPS = range(7, 13)
_C_TRIG_NO_TIME, _C_OTHER = 13, 14
_STATE_SIZE = 16

_HAVE_HIGH = 1
_HAVE_LOW = 2
_HAVE_TIME = _HAVE_HIGH | _HAVE_LOW
_HAVE_Y = 4
_HAVE_BASE = 8
_HAD_HIGH = 16  # a TIME_HIGH was seen before a resync: wraps are still detected against it


@dataclasses.dataclass(frozen=True)
class Evt3Counters:
    """What a decoder dropped or noticed since it was made or reset (counts)."""

    dropped_no_time: int = 0
    """CD events before the first TIME_HIGH + TIME_LOW."""
    dropped_no_address: int = 0
    """CD events before the first ADDR_Y (or VECT_BASE_X for vector words)."""
    dropped_out_of_range: int = 0
    """CD events at x >= width or y >= height."""
    unknown_words: int = 0
    """Words of a type EVT3 does not define (e.g. 0x9999 padding), skipped."""
    other_words: int = 0
    """OTHERS / CONTINUED_4 / CONTINUED_12 words, skipped (they carry no CD event)."""
    time_wraps: int = 0
    """Wrap-arounds of the 24-bit time counter (each adds 2^24 us)."""
    time_backsteps: int = 0
    """TIME_HIGH words a little behind the previous one (bit errors, not wraps)."""
    triggers_no_time: int = 0
    """EXT_TRIGGER words before the first time words, dropped."""

    @property
    def dropped_events(self) -> int:
        """All CD events dropped, whatever the reason."""
        return self.dropped_no_time + self.dropped_no_address + self.dropped_out_of_range


@intrinsic
def _ctpop(typingctx: Any, x: Any) -> tuple[Any, Callable[..., Any]]:
    """Number of set bits of an integer: LLVM's ctpop (one POPCNT instruction)."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fn = builder.module.declare_intrinsic('llvm.ctpop', [args[0].type])
        return builder.call(fn, args)

    return x(x), codegen


# numba's stub types a call of an intrinsic as its definition, (typingctx, x); in a
# kernel it takes x alone. The same object under the type its kernels call it with:
_popcount: Callable[[ScalarInt], int] = _ctpop  # type: ignore[assignment]


@numba.njit(cache=True)
def _set_high(state: np.ndarray, h12: ScalarInt) -> int:
    """Apply a TIME_HIGH payload to ``state`` (wrap detection); return the high time."""
    if state[_FLAGS] & (_HAVE_HIGH | _HAD_HIGH):
        last = state[_HIGH12]
        if h12 < last:
            if last - h12 >= _HALF_RANGE_HIGH:
                state[_EPOCH] += 1
                state[_C_WRAPS] += 1
            else:
                state[_C_BACKSTEPS] += 1
    state[_HIGH12] = h12
    state[_FLAGS] |= _HAVE_HIGH | _HAD_HIGH
    return (state[_EPOCH] << 24) + (h12 << 12)


@numba.njit(cache=True, nogil=True)
def _decode_kernel(
    words: np.ndarray, state: np.ndarray, width: int, height: int,
    ex: np.ndarray, ey: np.ndarray, ep: np.ndarray, et: np.ndarray,
    tt: np.ndarray, tc: np.ndarray, te: np.ndarray,
) -> tuple[int, int]:  # fmt: skip
    """Decode ``words`` into the preallocated event and trigger columns.

    Returns (number of CD events written, number of triggers written).
    """
    y = state[_Y]
    base = state[_BASE_X]
    vpol = state[_POL]
    flags = state[_FLAGS]
    t = (state[_EPOCH] << 24) + (state[_HIGH12] << 12) + state[_LOW]
    n = 0
    m = 0
    for i in range(words.size):
        w = np.int64(words[i])
        typ = w >> 12
        if typ == ADDR_Y:
            y = w & 0x7FF
            flags |= _HAVE_Y
        elif typ == ADDR_X:
            if (flags & _HAVE_TIME) != _HAVE_TIME:
                state[_C_NO_TIME] += 1
            elif not flags & _HAVE_Y:
                state[_C_NO_ADDR] += 1
            else:
                x = w & 0x7FF
                if x < width and y < height:
                    ex[n] = x
                    ey[n] = y
                    ep[n] = (w >> 11) & 1
                    et[n] = t
                    n += 1
                else:
                    state[_C_OUT_OF_RANGE] += 1
        elif typ == VECT_12 or typ == VECT_8:  # noqa: SIM109 (plain compares in numba)
            if typ == VECT_12:
                mask = w & 0xFFF
                nbits = 12
            else:
                mask = w & 0xFF
                nbits = 8
            if (flags & _HAVE_TIME) != _HAVE_TIME:
                state[_C_NO_TIME] += _popcount(mask)
            elif (flags & (_HAVE_Y | _HAVE_BASE)) != (_HAVE_Y | _HAVE_BASE):
                state[_C_NO_ADDR] += _popcount(mask)
            elif y >= height:
                state[_C_OUT_OF_RANGE] += _popcount(mask)
            else:
                for b in range(nbits):
                    if (mask >> b) & 1:
                        x = base + b
                        if x < width:
                            ex[n] = x
                            ey[n] = y
                            ep[n] = vpol
                            et[n] = t
                            n += 1
                        else:
                            state[_C_OUT_OF_RANGE] += 1
            base += nbits
        elif typ == VECT_BASE_X:
            base = w & 0x7FF
            vpol = (w >> 11) & 1
            flags |= _HAVE_BASE
        elif typ == TIME_LOW:
            state[_LOW] = w & 0xFFF
            flags |= _HAVE_LOW
            state[_FLAGS] = flags
            t = (state[_EPOCH] << 24) + (state[_HIGH12] << 12) + state[_LOW]
        elif typ == TIME_HIGH:
            state[_FLAGS] = flags
            t = _set_high(state, w & 0xFFF) + state[_LOW]
            flags = state[_FLAGS]
        elif typ == EXT_TRIGGER:
            if (flags & _HAVE_TIME) != _HAVE_TIME:
                state[_C_TRIG_NO_TIME] += 1
            else:
                tt[m] = t
                tc[m] = (w >> 8) & 0xF
                te[m] = w & 1
                m += 1
        elif typ == OTHERS or typ == CONTINUED_4 or typ == CONTINUED_12:  # noqa: SIM109
            state[_C_OTHER] += 1
        else:
            state[_C_UNKNOWN] += 1
    state[_Y] = y
    state[_BASE_X] = base
    state[_POL] = vpol
    state[_FLAGS] = flags
    return n, m


@numba.njit(cache=True, nogil=True)
def _count_kernel(words: np.ndarray) -> tuple[int, int]:
    """Upper bounds on the CD events and triggers ``words`` can hold."""
    n = 0
    m = 0
    for i in range(words.size):
        w = np.int64(words[i])
        typ = w >> 12
        if typ == ADDR_X:
            n += 1
        elif typ == VECT_12:
            n += _popcount(w & 0xFFF)
        elif typ == VECT_8:
            n += _popcount(w & 0xFF)
        elif typ == EXT_TRIGGER:
            m += 1
    return n, m


def payload_words(payload: Payload, what: str = 'evt3 payload') -> np.ndarray:
    """View a byte payload (bytes, bytearray, memoryview, uint8 array) as EVT3 words.

    Raises:
        DecodeError: the byte count is odd (a truncated payload), naming the count.
    """
    kind = type(payload)
    if kind is memoryview or kind is bytes:
        # The common cases, a message's bytes or the CDR reader's view into them: one
        # frombuffer (~0.3 us; the general way below costs ~0.8). A byte count that is
        # not whole words, or a view numpy does not take as it is (not contiguous),
        # goes the general way, which says why.
        try:
            return np.frombuffer(payload, dtype=_WORD)
        except (ValueError, BufferError):
            pass
    if isinstance(payload, np.ndarray) and payload.dtype == np.uint16:
        return payload
    view = memoryview(payload)  # type: ignore[arg-type]  # ndarray: see cdr.Payload
    nbytes = view.nbytes
    if nbytes % 2:
        raise DecodeError(f'{what} has an odd byte count {nbytes}; EVT3 words are 2 bytes')
    if nbytes == 0:
        return np.empty(0, dtype=_WORD)
    return np.frombuffer(view.cast('B'), dtype=_WORD)


Words = np.ndarray | bytes | memoryview
"""EVT3 words as the fused kernel takes them (:func:`payload_view`): a uint16 word array,
or a contiguous byte memoryview (or bytes) of whole words, which the kernel views as
words itself."""

_VIEW_IN_KERNEL = sys.byteorder == 'little'  # numba's uint16 is the host's order


def payload_view(payload: Payload, what: str = 'evt3 payload') -> Words:
    """A payload as the fused kernel takes it, checked: a contiguous byte memoryview of
    whole words as it is (the CDR reader's view into a message), bytes as a memoryview
    of them (so that both are one compiled kernel, the one a warm-up on bytes loads);
    the kernel views those as words without numpy's ~0.4 us per packet. Anything else
    as :func:`payload_words` gives it.

    Raises:
        DecodeError: the byte count is odd (a truncated payload), naming the count.
    """
    if _VIEW_IN_KERNEL:
        if type(payload) is memoryview:
            if payload.format == 'B' and payload.c_contiguous and not payload.nbytes % 2:
                return payload
        elif type(payload) is bytes and not len(payload) % 2:
            return memoryview(payload)
    return payload_words(payload, what)


def _as_words(payload: Words) -> np.ndarray:
    """In a kernel: :data:`Words` as a uint16 array (a byte buffer viewed, no copy)."""
    return payload_words(payload)


@overload(_as_words)
def _as_words_in_kernel(payload: Any) -> Callable[[Any], Any] | None:
    # (numba wants the implementations' parameters as this one's, annotation included)
    if isinstance(payload, types.Array):
        def words(payload: Any) -> Any:
            return payload

        return words
    if isinstance(payload, (types.Bytes, types.MemoryView)):
        def viewed(payload: Any) -> Any:
            return np.frombuffer(payload, np.uint16)

        return viewed
    return None


class Evt3Decoder:
    """Stateful EVT3 decoder for one stream (one publisher's packets, in order).

    Args:
        width, height: sensor size in pixels; events outside it are dropped.

    Use :meth:`decode` for each payload of the stream in order, :meth:`reset` when the
    stream restarts (e.g. a bag loops), :meth:`resync` after lost packets.
    """

    def __init__(self, width: int, height: int) -> None:
        if not (0 < width <= 2048 and 0 < height <= 2048):
            raise DecodeError(f'evt3 sensor size {width}x{height} is out of 1..2048')
        self.width = int(width)
        self.height = int(height)
        self._state = np.zeros(_STATE_SIZE, dtype=np.int64)

    def reset(self) -> None:
        """Forget all state (time, address, counters): the stream starts again."""
        self._state[:] = 0

    def resync_address(self) -> None:
        """Forget y and base x (not time) after a lost packet: the events until the
        next ADDR_Y / VECT_BASE_X are dropped rather than put on a stale row.

        Time is kept: the next TIME_LOW is right unless the lost packet held a TIME_HIGH
        change, in which case times are off by 4096 us until the next TIME_HIGH
        (at most 4.096 ms later, as the sensor writes one per 4096 us step).
        """
        self._state[_FLAGS] &= ~(_HAVE_Y | _HAVE_BASE)

    def resync(self) -> None:
        """After lost packets: forget y and base x, and drop events until the next
        TIME_HIGH (at most 4.096 ms later, as the sensor writes one per 4096 us step).

        A lost packet may have held TIME_HIGH steps; without this, the events that follow
        would get the stale high time (off by 4096 us per missed step, up to the length of
        the loss) and go back in time. Wrap-around is still detected against the last
        TIME_HIGH seen. Dropped events are counted as having no time.
        """
        if self._state[_FLAGS] & _HAVE_HIGH:
            self._state[_FLAGS] |= _HAD_HIGH
        self._state[_FLAGS] &= ~(_HAVE_Y | _HAVE_BASE | _HAVE_HIGH)

    @property
    def state(self) -> np.ndarray:
        """The decoder's state (int64), which the kernels update in place: what
        :func:`bin_kernel` takes, for a caller that runs it directly
        (:meth:`eva_ros.stream.windows.WindowBuilder.push_evt3`, once per packet)."""
        return self._state

    @property
    def has_time(self) -> bool:
        """Whether a TIME_HIGH and a TIME_LOW have been seen (events get a time)."""
        return (int(self._state[_FLAGS]) & _HAVE_TIME) == _HAVE_TIME

    @property
    def time_us(self) -> int:
        """The current sensor time (us), valid when :attr:`has_time`."""
        s = self._state
        return (s.item(_EPOCH) << 24) + (s.item(_HIGH12) << 12) + s.item(_LOW)

    @property
    def counters(self) -> Evt3Counters:
        """A snapshot of what was dropped or noticed since construction or reset."""
        s = self._state
        return Evt3Counters(
            dropped_no_time=int(s[_C_NO_TIME]),
            dropped_no_address=int(s[_C_NO_ADDR]),
            dropped_out_of_range=int(s[_C_OUT_OF_RANGE]),
            unknown_words=int(s[_C_UNKNOWN]),
            other_words=int(s[_C_OTHER]),
            time_wraps=int(s[_C_WRAPS]),
            time_backsteps=int(s[_C_BACKSTEPS]),
            triggers_no_time=int(s[_C_TRIG_NO_TIME]),
        )

    def decode(self, payload: Payload) -> tuple[np.ndarray, np.ndarray]:
        """Decode one payload of the stream.

        Args:
            payload: bytes-like (bytes, bytearray, memoryview, uint8 numpy array) of
                little-endian EVT3 words, or a uint16 word array.

        Returns:
            (events, triggers): EVENT_DTYPE array (t in us, in stream order) and
            TRIGGER_DTYPE array.

        Raises:
            DecodeError: odd byte count (the state is left untouched).
        """
        words = payload_words(payload)
        n_max, m_max = _count_kernel(words)
        events = np.empty(n_max, dtype=EVENT_DTYPE)
        triggers = np.empty(m_max, dtype=TRIGGER_DTYPE)
        n, m = _decode_kernel(
            words, self._state, self.width, self.height,
            events['x'], events['y'], events['p'], events['t'],
            triggers['t'], triggers['channel'], triggers['edge'],
        )  # fmt: skip
        return events[:n], triggers[:m]

    def bin_into(
        self, words: Words, start: int, table: np.ndarray, hist: np.ndarray,
        info: np.ndarray,
    ) -> tuple[int, int, int]:  # fmt: skip
        """Decode ``words[start:]`` straight into an ON-OFF histogram (fast path).

        Args:
            words: EVT3 words as :func:`payload_view` gives them (or
                :func:`payload_words`).
            start: index of the first word to decode.
            table: int32 binning table made by :func:`bin_table` (``Binning.table`` in
                eva_ros.stream.windows): per sensor x the bin column, per sensor y the
                bin row * size, TABLE_OUT_CROP or negative outside.
            hist: flat int32 histogram, += 1 per ON and -= 1 per OFF event, with
                HIST_PAD scratch elements after the size * size bins (vector words
                add zeros there, events outside the binned region land there).
            info: int64 of INFO_SIZE: the bounds (sensor times, us) INFO_T_END,
                INFO_T_LATE, INFO_T_RESET, read (see the return value); INFO_ON /
                INFO_OFF events binned or cropped, INFO_LATE events in
                [t_reset, t_late) (dropped), INFO_FIRST_T time of the payload's first
                timed event (-1 before it; a call at word 0 starts a payload), written.

        Returns:
            (next word index, status, stop time): status BIN_DONE, or BIN_PAST_END /
            BIN_BACKWARD when it stopped before an event word at time >= t_end / < t_reset,
            leaving that word for the next call; the stop time is that word's sensor
            time (us, :attr:`time_us`), 0 with BIN_DONE.
        """
        pos, status = bin_kernel(words, start, self._state, table, hist, info)
        if status == BIN_DONE:  # most calls: a packet inside the open window
            return pos, status, 0
        return pos, status, self.time_us


def decode_evt3(payload: Payload, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Decode one self-contained EVT3 payload (a fresh decoder); see Evt3Decoder."""
    return Evt3Decoder(width, height).decode(payload)


# ----------------------------------------------------------------------------- binning
# Fused decode + binning, the fast path of the node (WindowBuilder.push_evt3 runs
# bin_kernel on the decoder's state; StreamDecoder.bin_evt3 and Evt3Decoder.bin_into
# are the same call for other callers): words go straight into an int32 ON-OFF
# histogram through per-axis lookup tables, without an event array.
#
# The kernel lives here, with the decoder, not in windows.py: it is EVT3 decoding (the
# decoder's state array, its word rules and counters, kept equal to
# _decode_kernel's by test_fused_binning_equals_decode_then_bin) that writes events into
# a histogram instead of an array. Windows only hand it a lookup table and a histogram
# and cut windows where it stops; its table layout is defined and built here
# (bin_table), beside the one function that reads it.

BIN_DONE = 0
"""Binning status: all words consumed."""
BIN_PAST_END = 1
"""Binning status: stopped before an event at or past t_end."""
BIN_BACKWARD = 2
"""Binning status: stopped before an event earlier than t_reset."""
INFO_ON, INFO_OFF, INFO_LATE, INFO_FIRST_T, INFO_OUT_OF_RANGE = range(5)
INFO_T_END, INFO_T_LATE, INFO_T_RESET = range(5, 8)
"""Where the fused kernel reads its bounds (us) in ``info``: see :meth:`Evt3Decoder.bin_into`."""
INFO_SIZE = 8
LUT_SIZE = 2048 + 16
"""Lookup table length: any 11-bit x plus one vector word past it."""
TABLE_Y = LUT_SIZE
"""Offset of the row lookup (bin row * size per sensor y) in a binning table."""
TABLE_SHIFT = 2 * LUT_SIZE
"""Offset of the per-x shift ((x - x0) % factor) in a binning table."""
TABLE_GEOM = 3 * LUT_SIZE
"""Offset of (factor, x0, x_lo, x_hi) in a binning table."""
TABLE_SIZE = 3 * LUT_SIZE + 4
"""Length of a binning table (int32): column lookup, row lookup, shifts, geometry."""
HIST_PAD = 16
"""Scratch elements a histogram given to the fused kernel has after its bins."""
LUT_OUT_CROP = -1
"""Lookup value: on the sensor, outside the binned region (counted, not binned)."""
LUT_OUT_SENSOR = -2
"""Lookup value: outside the sensor (dropped, counted as out of range)."""
TABLE_OUT_CROP = 1 << 24
"""LUT_OUT_CROP as a binning table holds it: beyond any bin, so that row + column of a
pixel outside the binned region is past the last bin, whichever axis is outside, and
``min(row + column, trash)`` sends it to a scratch element of the histogram."""


def bin_table(
    xlut: np.ndarray, ylut: np.ndarray, factor: int, x0: int, x_lo: int, x_hi: int
) -> np.ndarray:
    """The fused kernel's int32 binning table, in one array (one argument per call:
    numba's dispatch costs ~0.15 us per array argument).

    Args:
        xlut, ylut: LUT_SIZE lookups: per sensor x the bin column, per sensor y the bin
            row * size; LUT_OUT_CROP or LUT_OUT_SENSOR outside.
        factor, x0: bin column = (x - x0) // factor (x0 < 0: the grid is padded).
        x_lo, x_hi: the binned sensor columns are [x_lo, x_hi).

    Returns:
        int32 of TABLE_SIZE: xlut at 0, ylut at TABLE_Y (LUT_OUT_CROP held as
        TABLE_OUT_CROP in both), the shift (x - x0) % factor per sensor x at
        TABLE_SHIFT, and (factor, x0, x_lo, x_hi) at TABLE_GEOM.
    """
    table = np.zeros(TABLE_SIZE, dtype=np.int32)
    table[:LUT_SIZE] = np.where(xlut == LUT_OUT_CROP, TABLE_OUT_CROP, xlut)
    table[TABLE_Y : TABLE_Y + LUT_SIZE] = np.where(ylut == LUT_OUT_CROP, TABLE_OUT_CROP, ylut)
    table[TABLE_SHIFT : TABLE_SHIFT + LUT_SIZE] = (np.arange(LUT_SIZE) - x0) % factor
    table[TABLE_GEOM:] = (factor, x0, x_lo, x_hi)
    return table


# How the address loop stopped (the word it stopped at is the general loop's).
_RUN_END, _RUN_OTHER, _RUN_VECTORS, _RUN_LATE = range(4)


@numba.njit(cache=True, nogil=True, error_model='numpy', boundscheck=False)
def _address_loop(
    words: np.ndarray, i: int, table: np.ndarray, hist: np.ndarray, trash: ScalarInt,
    t_high: ScalarInt, t_late: ScalarInt, t_end: ScalarInt, low: ScalarInt, row: ScalarInt,
    y: ScalarInt,
) -> tuple[int, ScalarInt, ScalarInt, ScalarInt, ScalarInt, ScalarInt, int, int]:  # fmt: skip
    """The fused kernel's address loop (see ``bin_kernel``), from word ``i`` with time
    and row valid, ``t_high + low`` in [t_late, t_end) and ``row`` on the sensor.

    A sensor writing one address per event writes ``[TIME_LOW] ADDR_Y ADDR_X``: the
    whole group is taken in one step with one test, the TIME_LOW taken or not with a
    select, not a branch (whether a new microsecond starts is random, and a mispredicted
    branch per event costs more than the decoding). Other words (ADDR_Y, ADDR_X,
    TIME_LOW alone, EXT_TRIGGER, OTHERS, CONTINUED) one at a time. An event outside the
    binned region goes to one of the histogram's scratch elements
    (``min(row + column, trash + i % 16)``, no branch; rotating, so that consecutive
    ones do not wait on each other's store).

    Returns (next word, low, row, y, events, their ON - OFF, OTHERS / CONTINUED words,
    why it stopped: _RUN_END at the end of the words; _RUN_OTHER before a word it
    does not take (TIME_HIGH, unknown, an address off the sensor); _RUN_VECTORS before
    a vector word; _RUN_LATE after a TIME_LOW outside [t_late, t_end)).
    """
    nw = words.size
    nw2 = nw - 2
    n = 0
    n_net: ScalarInt = 0
    n_other = 0
    while True:
        wy: ScalarInt = -1
        while i < nw2:  # whole [TIME_LOW] ADDR_Y ADDR_X groups
            w = np.int64(words[np.uint64(i)])
            is_low = (w >> 12) == TIME_LOW
            low2 = (w & 0xFFF) if is_low else low
            j = i + int(is_low)
            wy2 = np.int64(words[np.uint64(j)])
            wx = np.int64(words[np.uint64(j + 1)])
            t2 = t_high + low2
            if (wy2 >> 12) != ADDR_Y or (wx >> 12) != ADDR_X or not t_late <= t2 < t_end:
                break
            r2 = np.int64(table[np.uint64(TABLE_Y + (wy2 & 0x7FF))])
            c = np.int64(table[np.uint64(wx & 0x7FF)])
            if (r2 | c) < 0:  # off the sensor
                break
            low = low2
            row = r2
            wy = wy2
            s = ((wx >> 10) & 2) - 1
            hist[np.uint64(min(row + c, trash + (j & 15)))] += s
            n_net += s
            n += 1
            i = j + 2
        if wy >= 0:
            y = wy & 0x7FF
        if i >= nw:
            return i, low, row, y, n, n_net, n_other, _RUN_END
        w = np.int64(words[np.uint64(i)])  # one word
        typ = w >> 12
        if typ == ADDR_X:
            c = np.int64(table[np.uint64(w & 0x7FF)])
            if c < 0:  # off the sensor
                return i, low, row, y, n, n_net, n_other, _RUN_OTHER
            s = ((w >> 10) & 2) - 1
            hist[np.uint64(min(row + c, trash + (i & 15)))] += s
            n_net += s
            n += 1
        elif typ == ADDR_Y:
            r2 = np.int64(table[np.uint64(TABLE_Y + (w & 0x7FF))])
            if r2 < 0:
                return i, low, row, y, n, n_net, n_other, _RUN_OTHER
            y = w & 0x7FF
            row = r2
        elif typ == TIME_LOW:
            low = w & 0xFFF
            t = t_high + low
            if t >= t_end or t < t_late:
                return i + 1, low, row, y, n, n_net, n_other, _RUN_LATE
        elif typ == EXT_TRIGGER:
            pass  # time is valid: a trigger has nothing to bin or count
        elif typ == OTHERS or typ == CONTINUED_4 or typ == CONTINUED_12:  # noqa: SIM109
            n_other += 1
        elif VECT_BASE_X <= typ <= VECT_8:  # 0x3, 0x4, 0x5: the vector loop's
            return i, low, row, y, n, n_net, n_other, _RUN_VECTORS
        else:  # TIME_HIGH or an unknown word
            return i, low, row, y, n, n_net, n_other, _RUN_OTHER
        i += 1


@numba.njit(cache=True, nogil=True, error_model='numpy', boundscheck=False)
def _vector_loop(
    words: np.ndarray, i: int, table: np.ndarray, hist: np.ndarray, t_high: ScalarInt,
    t_late: ScalarInt, t_end: ScalarInt, low: ScalarInt, row: ScalarInt, y: ScalarInt,
    base: ScalarInt, vpol: ScalarInt,
) -> tuple[int, ScalarInt, ScalarInt, ScalarInt, ScalarInt, ScalarInt, ScalarInt, ScalarInt,
           int]:  # fmt: skip
    """The fused kernel's vector loop (see ``bin_kernel``), from word ``i`` with time,
    row and base valid, ``t_high + low`` in [t_late, t_end), ``row`` in the crop and
    bins of at least 4 px: ADDR_Y, ADDR_X, VECT_BASE_X, VECT_12, VECT_8, TIME_LOW of
    rows and columns inside the crop, as a plain chain on the word type (a jump table).
    A vector word adds one popcount per bin over 4 bins (zeros past the last set bit
    land in the histogram's HIST_PAD tail), no data-dependent loop.

    Returns (next word, low, row, y, base x, vector polarity, events, their ON - OFF,
    why it stopped: _RUN_END, _RUN_OTHER before a word it does not take or one outside
    the crop, _RUN_LATE after a TIME_LOW outside [t_late, t_end)).
    """
    factor = np.int64(table[TABLE_GEOM])
    x_lo = np.int64(table[TABLE_GEOM + 2])
    x_hi = np.int64(table[TABLE_GEOM + 3])
    fmask = (1 << factor) - 1
    nw = words.size
    n: ScalarInt = 0
    n_net: ScalarInt = 0
    while i < nw:
        w = np.int64(words[np.uint64(i)])
        typ = w >> 12
        if typ == ADDR_Y:
            r2 = np.int64(table[np.uint64(TABLE_Y + (w & 0x7FF))])
            if r2 < 0 or r2 >= TABLE_OUT_CROP:
                return i, low, row, y, base, vpol, n, n_net, _RUN_OTHER
            y = w & 0x7FF
            row = r2
        elif typ == ADDR_X:
            c = np.int64(table[np.uint64(w & 0x7FF)])
            if c < 0 or c >= TABLE_OUT_CROP:
                return i, low, row, y, base, vpol, n, n_net, _RUN_OTHER
            s: ScalarInt = ((w >> 10) & 2) - 1
            hist[np.uint64(row + c)] += s
            n_net += s
            n += 1
        elif typ == VECT_12 or typ == VECT_8:  # noqa: SIM109
            if base < x_lo or base + 12 > x_hi:
                return i, low, row, y, base, vpol, n, n_net, _RUN_OTHER
            if typ == VECT_12:
                mask: ScalarInt = w & 0xFFF
                nbits = 12
            else:
                mask = w & 0xFF
                nbits = 8
            s = 2 * vpol - 1
            k = _popcount(mask)
            n += k
            n_net += s * k
            cv = np.uint64(row + table[np.uint64(base)])
            m = mask << table[np.uint64(TABLE_SHIFT + base)]
            hist[cv] += s * _popcount(m & fmask)
            hist[cv + np.uint64(1)] += s * _popcount((m >> factor) & fmask)
            hist[cv + np.uint64(2)] += s * _popcount((m >> (2 * factor)) & fmask)
            hist[cv + np.uint64(3)] += s * _popcount((m >> (3 * factor)) & fmask)
            base += nbits
        elif typ == VECT_BASE_X:
            base = w & 0x7FF
            vpol = (w >> 11) & 1
        elif typ == TIME_LOW:
            low = w & 0xFFF
            t = t_high + low
            if t >= t_end or t < t_late:
                return i + 1, low, row, y, base, vpol, n, n_net, _RUN_LATE
        else:
            return i, low, row, y, base, vpol, n, n_net, _RUN_OTHER
        i += 1
    return i, low, row, y, base, vpol, n, n_net, _RUN_END


@numba.njit(cache=True, nogil=True, error_model='numpy', boundscheck=False)
def bin_kernel(
    payload: Words, start: int, state: np.ndarray, table: np.ndarray, hist: np.ndarray,
    info: np.ndarray,
) -> tuple[int, int]:  # fmt: skip
    """Decode EVT3 words[start:] (``payload`` as :func:`payload_view` gives it) straight
    into the int32 histogram ``hist`` (flat).

    Same state and decoding rules as ``_decode_kernel``; each CD event on the sensor
    adds +1 (ON) or -1 (OFF) to ``hist[row + column]`` when both are inside the binned
    region; ``row`` and ``column`` come from the binning table (:func:`bin_table`:
    columns at 0, rows at TABLE_Y, the per-x shift (x - x0) % factor at TABLE_SHIFT,
    and (factor, x0, x_lo, x_hi) at TABLE_GEOM: bin column = (x - x0) // factor,
    [x_lo, x_hi) the sensor columns that are binned). Outside the binned region a table
    value is TABLE_OUT_CROP on that axis (on the sensor: the event is counted) or
    negative (off the sensor: dropped, counted out of range). Bounds from ``info``
    (INFO_T_END, INFO_T_LATE, INFO_T_RESET, us): stops, without consuming it, at the
    first event word whose time is >= t_end (BIN_PAST_END) or < t_reset (BIN_BACKWARD);
    events in [t_reset, t_late) are counted late and dropped.

    Speed (measured in bench/bench_decode.py): ``ready`` (time and row valid, first
    time seen, time in [t_late, t_end)) is recomputed only by the words that change it;
    the rare cases are handled here, one word at a time. Once time and row are valid,
    one of two inner loops takes the common words with no readiness tests at all, each
    a function of its own (few enough values live that they stay in registers: 10-15%
    faster than the same loops inlined here): :func:`_address_loop` (every call starts
    with it, until the first vector word) for sensors that write one address per event,
    :func:`_vector_loop` for rows of vector words. Any other word, an address off the
    sensor or a time outside the window's span comes back here, which takes that word
    again. Array indices are unsigned in the hot loops: numba adds a negative-index
    wrap-around to every signed one (removing them: -30% of the time per event).

    Returns (position of the next word to decode, status).
    """
    words = _as_words(payload)
    t_end = info[INFO_T_END]
    t_late = info[INFO_T_LATE]
    t_reset = info[INFO_T_RESET]
    factor = np.int64(table[TABLE_GEOM])
    x0 = np.int64(table[TABLE_GEOM + 1])
    x_lo = np.int64(table[TABLE_GEOM + 2])
    x_hi = np.int64(table[TABLE_GEOM + 3])
    trash = np.int64(hist.size - HIST_PAD)
    fmask = (1 << factor) - 1
    # 4 bins cover a 12-bit vector at any shift s < factor iff 4 * factor >= 12 + s.
    fast_ok = factor >= 4
    y: ScalarInt = state[_Y]
    base: ScalarInt = state[_BASE_X]
    vpol: ScalarInt = state[_POL]
    flags = state[_FLAGS]
    epoch = state[_EPOCH]
    high = state[_HIGH12]
    low: ScalarInt = state[_LOW]
    t = (epoch << 24) + (high << 12) + low
    row: ScalarInt = np.int64(table[TABLE_Y + y])
    n_on: ScalarInt = 0
    n_fast = 0  # events binned (or counted in the crop's margin) by the inner loops
    n_net: ScalarInt = 0  # their ON - OFF
    n_all = 0
    n_oor = 0
    n_other = 0
    if start == 0:  # a new payload: its first timed event is still to come
        info[INFO_FIRST_T] = -1
    have_first = info[INFO_FIRST_T] >= 0
    time_ok = (flags & _HAVE_TIME) == _HAVE_TIME
    ready = time_ok and (flags & _HAVE_Y) != 0 and have_first and t_late <= t < t_end
    vready = ready and (flags & _HAVE_BASE) != 0
    vectors = False  # a vector word was seen in this call: the vector loop from now on
    i = start
    status = BIN_DONE
    nw = words.size
    while i < nw:
        if ready and row >= 0 and not vectors:
            # The address loop (its own function: few enough values to stay in registers).
            i, low, row, y, dn, dn_net, dn_other, stop = _address_loop(
                words, i, table, hist, trash, (epoch << 24) + (high << 12), t_late, t_end,
                low, row, y,
            )  # fmt: skip
            n_fast += dn
            n_net += dn_net
            n_other += dn_other
            t = (epoch << 24) + (high << 12) + low
            if stop == _RUN_LATE:
                ready = False
                vready = False
            elif stop == _RUN_VECTORS:
                vectors = True
            if i >= nw:
                break
        if vready and fast_ok and 0 <= row < TABLE_OUT_CROP and vectors:
            # The vector loop (its own function, as the address loop).
            i, low, row, y, base, vpol, dn, dn_net, stop = _vector_loop(
                words, i, table, hist, (epoch << 24) + (high << 12), t_late, t_end,
                low, row, y, base, vpol,
            )  # fmt: skip
            n_fast += dn
            n_net += dn_net
            t = (epoch << 24) + (high << 12) + low
            if stop == _RUN_LATE:
                ready = False
                vready = False
            if i >= nw:
                break
        w = np.int64(words[i])
        typ = w >> 12
        slow = False  # an event word while not ready: decided after the chain
        if typ == ADDR_Y:
            y = w & 0x7FF
            row = np.int64(table[TABLE_Y + y])
            if not flags & _HAVE_Y:
                flags |= _HAVE_Y
                ready = time_ok and have_first and t_late <= t < t_end
                vready = ready and (flags & _HAVE_BASE) != 0
        elif typ == ADDR_X:
            if ready:
                c = np.int64(table[w & 0x7FF])
                p = (w >> 11) & 1
                if (c | row) >= 0:  # on the sensor: binned, or in a scratch element
                    hist[np.uint64(min(row + c, trash))] += 2 * p - 1
                    n_on += p
                    n_all += 1
                else:
                    n_oor += 1
            else:
                slow = True
        elif typ == VECT_BASE_X:
            base = w & 0x7FF
            vpol = (w >> 11) & 1
            flags |= _HAVE_BASE
            vready = ready
            vectors = True
        elif typ == VECT_12 or typ == VECT_8:  # noqa: SIM109 (plain compares in numba)
            vectors = True
            if vready:
                if typ == VECT_12:
                    mask: ScalarInt = w & 0xFFF
                    nbits = 12
                else:
                    mask = w & 0xFF
                    nbits = 8
                s = 2 * vpol - 1
                if row >= 0 and base >= x_lo and base + nbits <= x_hi:
                    # Every pixel of the word is on the sensor: one popcount per bin.
                    n = _popcount(mask)
                    cv = np.uint64(min(row + table[base], trash))
                    if factor == 4:
                        m = mask << ((base - x0) & 3)
                        hist[cv] += s * _popcount(m & 15)
                        hist[cv + np.uint64(1)] += s * _popcount((m >> 4) & 15)
                        hist[cv + np.uint64(2)] += s * _popcount((m >> 8) & 15)
                        hist[cv + np.uint64(3)] += s * _popcount((m >> 12) & 15)
                    else:
                        m = mask << ((base - x0) % factor)
                        for k in range((nbits + factor - 1) // factor + 1):
                            hist[cv + np.uint64(k)] += s * _popcount((m >> (k * factor)) & fmask)
                elif row < 0 or base >= 2048:
                    n = 0
                    n_oor += _popcount(mask)
                else:  # partly outside the sensor or the crop: pixel by pixel
                    n = 0
                    while mask:
                        b = _popcount((mask & -mask) - 1)  # lowest set bit
                        mask &= mask - 1
                        c2 = np.int64(table[base + b])
                        if c2 < 0:
                            n_oor += 1
                        else:
                            n += 1
                            hist[np.uint64(min(row + c2, trash))] += s
                n_all += n
                n_on += n * vpol
                base += nbits
            else:
                slow = True
        elif typ == TIME_LOW:
            low = w & 0xFFF
            flags |= _HAVE_LOW
            t = (epoch << 24) + (high << 12) + low
            time_ok = (flags & _HAVE_TIME) == _HAVE_TIME
            ready = time_ok and (flags & _HAVE_Y) != 0 and have_first and t_late <= t < t_end
            vready = ready and (flags & _HAVE_BASE) != 0
        elif typ == TIME_HIGH:
            h12 = w & 0xFFF
            if flags & (_HAVE_HIGH | _HAD_HIGH) and h12 < high:
                if high - h12 >= _HALF_RANGE_HIGH:
                    epoch += 1
                    state[_C_WRAPS] += 1
                else:
                    state[_C_BACKSTEPS] += 1
            high = h12
            flags |= _HAVE_HIGH | _HAD_HIGH
            t = (epoch << 24) + (high << 12) + low
            time_ok = (flags & _HAVE_TIME) == _HAVE_TIME
            ready = time_ok and (flags & _HAVE_Y) != 0 and have_first and t_late <= t < t_end
            vready = ready and (flags & _HAVE_BASE) != 0
        elif typ == EXT_TRIGGER:
            if not time_ok:
                state[_C_TRIG_NO_TIME] += 1
        elif typ == OTHERS or typ == CONTINUED_4 or typ == CONTINUED_12:  # noqa: SIM109
            n_other += 1
        else:
            state[_C_UNKNOWN] += 1
        if slow:
            # No time or address yet, the first event of the call, or a time outside
            # [t_late, t_end): count it, stop, or make ready and take the word again.
            if typ == VECT_12:
                mask = w & 0xFFF
            elif typ == VECT_8:
                mask = w & 0xFF
            else:
                mask = 1
            if not time_ok:
                state[_C_NO_TIME] += _popcount(mask)
            elif (flags & _HAVE_Y) == 0 or (typ != ADDR_X and (flags & _HAVE_BASE) == 0):
                state[_C_NO_ADDR] += _popcount(mask)
            else:
                if not have_first:
                    info[INFO_FIRST_T] = t
                    have_first = True
                if t >= t_end:
                    status = BIN_PAST_END
                    break
                if t < t_late:
                    if t < t_reset:
                        status = BIN_BACKWARD
                        break
                    info[INFO_LATE] += _popcount(mask)
                else:
                    ready = True
                    vready = (flags & _HAVE_BASE) != 0
                    continue  # the same word again, now on an inner loop
            if typ != ADDR_X:
                base += 12 if typ == VECT_12 else 8
        i += 1
    state[_Y] = y
    state[_BASE_X] = base
    state[_POL] = vpol
    state[_FLAGS] = flags
    state[_EPOCH] = epoch
    state[_HIGH12] = high
    state[_LOW] = low
    state[_C_OUT_OF_RANGE] += n_oor
    state[_C_OTHER] += n_other
    on_fast = (n_fast + n_net) >> 1
    info[INFO_ON] += n_on + on_fast
    info[INFO_OFF] += n_all - n_on + n_fast - on_fast
    return i, status


# ----------------------------------------------------------------------------- encoder

# Encoder state (int64 array): index -> meaning.
_E_STARTED, _E_T, _E_Y, _E_BASE, _E_POL = range(5)


@numba.njit(cache=True)
def _emit_time(out: np.ndarray, k: int, state: np.ndarray, t: int) -> int:
    """Write the time words needed to move the stream's time to ``t`` (us)."""
    if state[_E_STARTED] == 0:
        out[k] = (TIME_HIGH << 12) | ((t >> 12) & 0xFFF)
        out[k + 1] = (TIME_LOW << 12) | (t & 0xFFF)
        state[_E_STARTED] = 1
        state[_E_T] = t
        return k + 2
    last = state[_E_T]
    if t == last:
        return k
    # Long gaps get intermediate TIME_HIGH words, so that no two are more than
    # 2^22 us apart and a decoder tells a wrap from a jump (a sensor writes one per 4096 us).
    jumped = False
    while t - last > MAX_ENCODER_STEP_US:
        last += MAX_ENCODER_STEP_US
        out[k] = (TIME_HIGH << 12) | ((last >> 12) & 0xFFF)
        k += 1
        jumped = True
    if jumped or (t >> 12) != (state[_E_T] >> 12):
        out[k] = (TIME_HIGH << 12) | ((t >> 12) & 0xFFF)
        k += 1
    if (t & 0xFFF) != (state[_E_T] & 0xFFF):
        out[k] = (TIME_LOW << 12) | (t & 0xFFF)
        k += 1
    state[_E_T] = t
    return k


@numba.njit(cache=True)
def _encode_kernel(
    xs: np.ndarray, ys: np.ndarray, ps: np.ndarray, ts: np.ndarray,
    trig_t: np.ndarray, trig_c: np.ndarray, trig_e: np.ndarray,
    state: np.ndarray, out: np.ndarray,
) -> int:  # fmt: skip
    """Encode events sorted by (t, y, p, x) and triggers sorted by t into ``out``.

    Returns the number of words written.
    """
    k = 0
    n = xs.size
    i = 0
    j_trig = 0
    while i < n or j_trig < trig_t.size:
        # Triggers go first among things at the same time.
        if j_trig < trig_t.size and (i >= n or trig_t[j_trig] <= ts[i]):
            k = _emit_time(out, k, state, trig_t[j_trig])
            out[k] = (EXT_TRIGGER << 12) | ((trig_c[j_trig] & 0xF) << 8) | (trig_e[j_trig] & 1)
            k += 1
            j_trig += 1
            continue
        t = ts[i]
        y = ys[i]
        p = ps[i]
        k = _emit_time(out, k, state, t)
        if state[_E_Y] != y:
            out[k] = (ADDR_Y << 12) | y
            k += 1
            state[_E_Y] = y
        # One group: same t, y, p; x ascending.
        g_end = i
        while g_end < n and ts[g_end] == t and ys[g_end] == y and ps[g_end] == p:
            g_end += 1
        while i < g_end:
            x = xs[i]
            # Events within the 12 pixels from x: two or more make a vector.
            j = i + 1
            while j < g_end and xs[j] < x + 12 and xs[j] != xs[j - 1]:
                j += 1
            if j - i == 1:
                out[k] = (ADDR_X << 12) | (p << 11) | x
                k += 1
                i += 1
                continue
            if state[_E_BASE] != x or state[_E_POL] != p:
                out[k] = (VECT_BASE_X << 12) | (p << 11) | x
                k += 1
            base = x
            # Vector words while the next event falls in the next word's reach.
            while i < g_end and xs[i] < base + 12:
                mask = 0
                last_x = -1
                while i < g_end and xs[i] < base + 12 and xs[i] != last_x:
                    mask |= 1 << (xs[i] - base)
                    last_x = xs[i]
                    i += 1
                if mask < 256:
                    out[k] = (VECT_8 << 12) | mask
                    base += 8
                else:
                    out[k] = (VECT_12 << 12) | mask
                    base += 12
                k += 1
                if i < g_end and xs[i] == last_x:
                    break  # the same pixel twice: it starts again (ADDR_X or a new base)
            state[_E_BASE] = base
            state[_E_POL] = p
    return k


class Evt3Encoder:
    """Stateful EVT3 encoder for one stream, writing what a Prophesee sensor would.

    - the first payload starts with TIME_HIGH + TIME_LOW; later, TIME_HIGH / TIME_LOW
      only when that part of the time changes (and intermediate TIME_HIGH words in gaps
      longer than 2^22 us, so wraps stay decodable);
    - ADDR_Y only when y changes;
    - rows of events (same t, y, polarity) within 12 pixels of each other become
      VECT_BASE_X + VECT_12 / VECT_8 words (VECT_BASE_X omitted when the base already
      matches); isolated events become ADDR_X words;
    - trigger events become EXT_TRIGGER words at their time.

    Within one microsecond a decoder returns events grouped by y, then polarity
    (OFF first), then x ascending; the encoder sorts them so.
    """

    def __init__(self) -> None:
        self._state = np.zeros(5, dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        """Start a new stream: the next payload begins with TIME_HIGH + TIME_LOW."""
        self._state[:] = 0
        self._state[_E_Y] = -1
        self._state[_E_BASE] = -1

    def encode(self, events: np.ndarray, triggers: np.ndarray | None = None) -> bytes:
        """Encode CD events (EVENT_DTYPE, sorted by t) and optional triggers (TRIGGER_DTYPE).

        Times are us of sensor time; they must not go back from one call to the next.

        Raises:
            ValueError: events not sorted by t, a time before the stream's time or
                negative, x or y above 2047, a trigger channel above 15.
        """
        events = np.asarray(events)
        if events.dtype != EVENT_DTYPE:
            raise ValueError(f'events must have EVENT_DTYPE, got {events.dtype}')
        if triggers is None:
            triggers = np.empty(0, dtype=TRIGGER_DTYPE)
        triggers = np.asarray(triggers)
        if triggers.dtype != TRIGGER_DTYPE:
            raise ValueError(f'triggers must have TRIGGER_DTYPE, got {triggers.dtype}')
        t = events['t']
        tt = triggers['t']
        for name, times in (('events', t), ('triggers', tt)):
            if times.size and np.any(np.diff(times) < 0):
                bad = int(np.argmax(np.diff(times) < 0)) + 1
                raise ValueError(f'{name} are not sorted by t (at index {bad}, t={times[bad]})')
        if t.size or tt.size:
            first = min(int(t[0]) if t.size else 1 << 62, int(tt[0]) if tt.size else 1 << 62)
            floor = int(self._state[_E_T]) if self._state[_E_STARTED] else 0
            if first < floor:
                raise ValueError(f'time {first} us is before the stream time {floor} us')
        if events.size and (events['x'].max() > 2047 or events['y'].max() > 2047):
            raise ValueError(
                f'x or y above 2047 (max x {events["x"].max()}, max y {events["y"].max()})'
            )
        if triggers.size and triggers['channel'].max() > 15:
            raise ValueError(f'trigger channel {triggers["channel"].max()} above 15')
        order = np.lexsort((events['x'], events['p'], events['y'], t))
        ev = events[order]
        xs = ev['x'].astype(np.int64)
        ys = ev['y'].astype(np.int64)
        ps = (ev['p'] != 0).astype(np.int64)
        ts = ev['t'].astype(np.int64)
        span = 0
        if ts.size or tt.size:
            all_t = np.concatenate([ts, tt.astype(np.int64)])
            floor = int(self._state[_E_T]) if self._state[_E_STARTED] else int(all_t.min())
            span = (int(all_t.max()) - floor) // MAX_ENCODER_STEP_US
        cap = 5 * xs.size + 4 * tt.size + span + 4
        out = np.empty(cap, dtype='<u2')
        k = _encode_kernel(
            xs, ys, ps, ts,
            tt.astype(np.int64), triggers['channel'].astype(np.int64),
            triggers['edge'].astype(np.int64), self._state, out,
        )  # fmt: skip
        return out[:k].tobytes()


def encode_evt3(events: np.ndarray, triggers: np.ndarray | None = None) -> bytes:
    """Encode one self-contained EVT3 stream (a fresh encoder); see Evt3Encoder."""
    return Evt3Encoder().encode(events, triggers)
