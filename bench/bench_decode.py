"""EVT3 decode + 80x80 binning speed, one core, on a realistic stream.

    .venv/bin/python bench/bench_decode.py [--quick]

The stream: balls (radius 40 px) crossing a 320x320 sensor at 8 px/ms one after the
other, their edges firing in a 3 px band (dense rows: long VECT_12 / VECT_8 runs, as a
real sensor reads a row out at one time stamp), plus 1 Mev/s of uniform background
noise (sparse: ADDR_X words); encoded with eva_ros's encoder into 1 ms packets as
metavision_driver flushes them. It is decoded one 20 ms window at a time, as the node
does. A second, worst-case stream has background noise only (3 Mev/s, every event
its own ADDR_Y + ADDR_X + TIME_LOW).

A third stream is like a real Prophesee recording (640x480, ~660 events per 1 ms
packet, EXT_TRIGGER and OTHERS words, no vector word; see :func:`sparse_packets` for
its word layout): each packet is a serialized EventPacket, and the node's input path
is timed exactly as the engine runs it (``EventInput.push_packet`` on the fields
``read_event_packet`` gives, the payload a view into the message), beside the fused
kernel alone on the same words, an empty packet, and ``evt3`` on the same payloads.

Figures (from CPU time, best of the repeats and median; the machine may be shared):

- Mev/s of decode + binning for every technique tried, on the same bytes;
- the `evt3` PyPI package (Rust) side by side when installed (never a dependency:
  ``pip install evt3`` only for a benchmark run), with a check that it decodes the
  same events as eva_ros;
- on the real-like sparse stream: Mev/s and us per packet of the node path and of
  ``evt3``, their ratio, and the node path's overhead per packet (node path minus the
  kernel alone, and the cost of an empty packet); checks that eva_ros decodes the
  events and triggers written, that ``evt3`` decodes the same events, and that the
  node path's windows hold every event and equal the binning of their events;
- the latency of a 20 ms window of 200k events (a close, fast ball): all its bytes
  decoded, binned and scaled in one go, and per 1 ms packet as the node does.
"""

from __future__ import annotations

import argparse
import os
import statistics
import struct
import sys
import time

os.environ.setdefault('NUMBA_NUM_THREADS', '1')

import numba
import numpy as np

from eva_ros.events import EVENT_DTYPE, TRIGGER_DTYPE
from eva_ros.stream import evt3 as evt3_module
from eva_ros.stream.cdr import read_event_packet
from eva_ros.stream.decode import StreamDecoder
from eva_ros.stream.evt3 import OTHERS, Evt3Decoder, Evt3Encoder, payload_words
from eva_ros.stream.input import EventInput
from eva_ros.stream.windows import (
    EventTensorConfig,
    WindowBuilder,
    bin_events,
    binning,
    scale_counts,
)

NOTES = """
notes:
- numba kernels are compiled once and cached (cache=True); the fused kernel keeps the
  EVT3 state in an int64 array shared with Evt3Decoder, so the node path never builds an
  event array.
- fused kernel steps, each measured here (kernel alone, same stream): per-bit loop
  ~100 Mev/s; a popcount per bin (LLVM ctpop) ~160; state in locals + a 'ready' flag
  recomputed only by time/address words ~180; plain type chain with the rare cases after
  it, fewer live values, 4x4 bins unrolled, numpy error model ~200.
- a C port of the same kernel (gcc 12 -O3 -march=native, ctypes) was measured at ~13%
  faster than the numba kernel alone: not enough to ship a compiled helper and its build.
- evt3 (Rust) runs at 90-190 Mev/s on this machine depending on load, not the 55-62
  Mev/s quoted for the 640x480 recording; compare within one run only.
- second round (per 1 ms packet through WindowBuilder.push_evt3, medians of 11-21
  interleaved CPU-time runs on the loaded 2-core machine; 'before' is the kernel above):
  - inner fast loop once time, row and base are valid (ADDR_Y, ADDR_X, VECT_BASE_X,
    VECT_12/8, TIME_LOW with no readiness tests; anything else, or leaving the crop or
    the window's time span, drops back to the general loop): 180 -> 197 Mev/s (+9%);
  - kept: boundscheck off, ON count as (n + sum of signs) / 2 in the fast loop (no gain
    measured, no loss);
  - one int32 binning table (xlut, ylut, per-x shift (x - x0) % factor, geometry) instead
    of three arrays: numba's dispatch 1.9 -> 0.9 us per kernel call (~0.15 us per array
    argument; a call per 1 ms packet of ~30 us of work);
  - payload_words on bytes without a memoryview: 1.4 -> 0.6 us per packet;
  - scale_counts as one numba pass (same float32 arithmetic, same bits): 5.7 -> 2.5 us
    per window; EventInput skips its window bookkeeping for packets that close none;
  - together, node input path (EventInput.push_packet) 147-169 -> 188-199 Mev/s while
    evt3 decoded 117-126 Mev/s in the same runs: 1.24-1.41x -> 1.53-1.63x;
  - a C prototype of the fast loop alone (simplified edge handling, gcc 12 -O3
    -march=native, whole stream in one call): switch 264, computed-goto dispatch 278 Mev/s
    vs the full numba kernel 241 in the same run: +9-15%, again not enough for a
    compiled helper, its build and a second implementation to keep equal;
  - tried and dropped (slower with this numba's code generation): a branch-free fast
    loop (selects for every word type, every word adding zeros to 4 bins) 91 Mev/s vs
    180; a run loop that keeps consecutive VECT words in the vector branch 192 vs 223;
    separate VECT_12 / VECT_8 branches 172 vs 199; a branch-free VECT_12/VECT_8 mask
    (0xFFF >> 4 * (type & 1)) 195 vs 223 (LLVM lays the jump table out worse);
  - the node path is bounded by one call per 1 ms packet (~2 us of Python per packet
    on top of the kernel; batching a window's packets into one call would hold windows
    back until the next packet, changing when they close).
- third round, sparse streams (issue 16: a real 640x480 recording, one address per
  event, decoded at 0.52x evt3; here, real-like stream, kernel alone per packet,
  interleaved runs; numba 0.68):
  - the fast loop needed a vector base (VECT_BASE_X), which an address-per-event
    stream never writes: every word went through the general loop (~10 us per 660-event
    packet). An address loop for such streams, entered once time and row are valid,
    taking ``[TIME_LOW] ADDR_Y ADDR_X`` as one step (the TIME_LOW by a select, not a
    branch): 10.0 -> 5.3 us;
  - events outside the crop (a quarter of a 640x480 sensor's) into a scratch element
    by ``min(row + column, scratch)`` instead of leaving the loop: in that; one
    scratch element made every such event wait on the last one's store (a chain
    through memory): 16 rotating ones, -20%;
  - unsigned array indices in the hot loops (numba wraps every signed index for
    negative values): 4.1 -> 2.9 us (sparse), +10% (dense);
  - each inner loop a function of its own (the kernel's ~40 live values spilled to
    the stack in the loops): +12-16% sparse, +12% dense;
  - tried and dropped (no gain or slower): a branch-free loop over every word (x1.8
    slower: a hist add per word), two groups per step, loading the next three words
    before knowing where the group starts (-10%), telling TIME_LOW from ADDR_Y by bit
    14 alone, one combined type test for ADDR_Y + ADDR_X, an unsigned time test, the
    counts packed in one register, a cheaper row recovery at the loop's end;
  - around the kernel, per packet (empty packet 2.6 -> 1.6-1.8 us): the payload
    passed to the kernel as the CDR reader's memoryview, viewed as words in the kernel
    (np.frombuffer ~0.3-0.5 us per packet, the kernel's dispatch of a memoryview ~0.15
    more than of an array); bounds in ``info`` (3 arguments less); INFO_FIRST_T reset by
    the kernel; push_evt3 calls the kernel on the decoder's state (two Python calls
    less); the seq test and the packet check without a call of their own on the
    common path; per window, the histogram's buffer handed to the window (no copy +
    clear), one copy less in FrameStack.push, the scale passed as a float (a numpy
    scalar argument costs ~0.2 us in numba's dispatch);
  - measured, not kept: calling the compiled overload's entry point directly (no
    dispatch: -0.35-0.4 us per packet, +7%) relies on numba internals and passes no
    type check: a wrong argument type would crash;
  - the CDR read in front (read_event_packet, eva_ros/stream/cdr.py) costs ~6 us per
    packet, more than the whole input path.
"""

WINDOW_US = 20_000
PACKET_US = 1_000


def ball_stream(rng, duration_us, radius=40.0, speed_px_ms=8.0, band_px=3.0, fire_p=0.4,
                step_us=100, bg_rate=1_000_000, size=320):  # fmt: skip
    """Events of a ball's edges (dense rows) plus uniform background noise."""
    yy, xx = np.mgrid[0:size, 0:size]
    parts = []
    for t0 in range(0, duration_us, step_us):
        s = t0 / 1000.0
        travel = speed_px_ms * s % (size + 2 * radius)  # a new ball when one has left
        cx = -radius + travel
        cy = size / 2 + 0.2 * travel - 0.1 * size
        d = np.hypot(xx - cx, yy - cy) - radius
        fire = (np.abs(d) < band_px) & (rng.random(d.shape) < fire_p)
        ys, xs = np.nonzero(fire)
        e = np.zeros(ys.size, EVENT_DTYPE)
        e['x'], e['y'] = xs, ys
        e['p'] = (xx[ys, xs] > cx).astype(np.int8)  # leading edge ON, trailing OFF
        e['t'] = t0 + (ys * step_us) // size  # rows read out in order within a step
        parts.append(e)
    n = int(bg_rate * duration_us / 1e6)
    e = np.zeros(n, EVENT_DTYPE)
    e['x'], e['y'] = rng.integers(0, size, n), rng.integers(0, size, n)
    e['p'], e['t'] = rng.integers(0, 2, n), rng.integers(0, duration_us, n)
    parts.append(e)
    ev = np.concatenate(parts)
    return ev[np.lexsort((ev['x'], ev['p'], ev['y'], ev['t']))]


def encode_packets(events, duration_us):
    """1 ms EVT3 packets, as bytes, in stream order."""
    enc = Evt3Encoder()
    t = events['t']
    return [
        enc.encode(events[np.searchsorted(t, a) : np.searchsorted(t, a + PACKET_US)])
        for a in range(0, duration_us, PACKET_US)
    ]



# ------------------------------------------------------------------ a real-like sparse stream

SPARSE_SIZE = (640, 480)
SPARSE_PACKET_EVENTS = 660
TRIGGER_PERIOD_US = 1_000
"""One EXT_TRIGGER pair (rising, then falling edge half a period later) per period."""
OTHERS_PER_PACKET = 8


def sparse_packets(rng, n_packets, t0_us=1_234_000, width=640, height=480,
                   per_packet=SPARSE_PACKET_EVENTS):  # fmt: skip
    """A real-like sparse stream as metavision_driver publishes it, in 1 ms packets.

    Every CD event is its own address: no two events of one microsecond, row and
    polarity lie within 12 px of each other (those are dropped), so the encoder writes
    no vector word. The words of one packet, in the EVT3 layout (events.md):

    - ``0x8hhh`` TIME_HIGH (bits 23-12 of the 24-bit us counter) when that part of the
      time changes (about once per 4 packets), ``0x6lll`` TIME_LOW (bits 11-0) before
      most events (about 0.7 per event: the times are uniform in the packet's ms);
    - ``0x0yyy`` ADDR_Y then ``0x2pxx`` ADDR_X (polarity bit 11, x bits 10-0) per
      event: uniform over the whole 640x480 sensor, so a quarter of them fall outside
      the central 480x480 that is binned (counted, not binned);
    - ``0xA00e`` EXT_TRIGGER, channel 0, edge e: a rising edge at 250 us and a falling
      edge at 750 us into every packet's ms (written by the encoder at their time);
    - ``0xE000`` OTHERS: OTHERS_PER_PACKET per packet at random word positions (they
      carry no state, so any position is valid).

    Returns (payloads as bytes, CD events in stream order, triggers, OTHERS words).
    """
    enc = Evt3Encoder()
    payloads, parts, trigs = [], [], []
    for k in range(n_packets):
        a = t0_us + k * PACKET_US
        n = rng.poisson(per_packet)
        e = np.zeros(n, EVENT_DTYPE)
        e['t'] = rng.integers(a, a + PACKET_US, n)
        e['x'], e['y'] = rng.integers(0, width, n), rng.integers(0, height, n)
        e['p'] = rng.integers(0, 2, n)
        e = e[np.lexsort((e['x'], e['p'], e['y'], e['t']))]  # the decoder's order
        near = ((e['t'][1:] == e['t'][:-1]) & (e['y'][1:] == e['y'][:-1])
                & (e['p'][1:] == e['p'][:-1]) & (np.diff(e['x'].astype(np.int64)) < 12))
        e = e[np.concatenate([[True], ~near])]  # (a second near one, if any, stays apart)
        tr = np.zeros(2, TRIGGER_DTYPE)
        tr['t'] = (a + TRIGGER_PERIOD_US // 4, a + 3 * TRIGGER_PERIOD_US // 4)
        tr['edge'] = (1, 0)
        words = np.frombuffer(enc.encode(e, tr), dtype='<u2')
        at = np.sort(rng.integers(0, words.size + 1, OTHERS_PER_PACKET))
        words = np.insert(words, at, np.uint16(OTHERS << 12))
        payloads.append(words.tobytes())
        parts.append(e)
        trigs.append(tr)
    return payloads, np.concatenate(parts), np.concatenate(trigs), OTHERS_PER_PACKET * n_packets


def cdr_event_packets(payloads, width, height, t0_us):
    """Each payload as a serialized EventPacket (CDR), stamped 0.3 ms after its first
    microsecond as the driver's host clock would: the bytes the node's subscription gets."""
    from eva_ros.bag.types import typestore

    store = typestore()
    types = store.types
    out = []
    for seq, payload in enumerate(payloads):
        stamp = 5_000_000_000 + (t0_us + seq * PACKET_US) * 1000 + 300_000
        msg = types['event_camera_msgs/msg/EventPacket'](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=stamp // 10**9,
                                                           nanosec=stamp % 10**9),
                frame_id='event_camera'),
            height=height, width=width, seq=seq, time_base=0, encoding='evt3',
            is_bigendian=False, events=np.frombuffer(payload, dtype=np.uint8),
        )  # fmt: skip
        out.append(bytes(store.serialize_cdr(msg, 'event_camera_msgs/msg/EventPacket')))
    return out


# ------------------------------------------------------------------ alternatives tried


@numba.njit(cache=True, nogil=True)
def _bin_per_bit(words, state, xlut, ylut, hist):
    """First numba version: fused, but one test and one LUT lookup per mask bit."""
    y, base, pol, hi, lo, epoch = state[0], state[1], state[2], state[3], state[4], state[5]
    row = ylut[y]
    n = 0
    for i in range(words.size):
        w = np.int64(words[i])
        typ = w >> 12
        if typ == 0:
            y = w & 0x7FF
            row = ylut[y]
        elif typ == 2:
            c = xlut[w & 0x7FF]
            if row >= 0 and c >= 0:
                hist[row + c] += 1 if (w >> 11) & 1 else -1
                n += 1
        elif typ == 3:
            base = w & 0x7FF
            pol = (w >> 11) & 1
        elif typ == 4 or typ == 5:
            nb = 12 if typ == 4 else 8
            s = 1 if pol else -1
            for b in range(nb):
                if (w >> b) & 1:
                    c = xlut[base + b]
                    if row >= 0 and c >= 0:
                        hist[row + c] += s
                        n += 1
            base += nb
        elif typ == 6:
            lo = w & 0xFFF
        elif typ == 8:
            h = w & 0xFFF
            if h < hi and hi - h >= 2048:
                epoch += 1
            hi = h
    state[0], state[1], state[2], state[3], state[4], state[5] = y, base, pol, hi, lo, epoch
    return n


def numpy_decode(words, width, height):
    """Vectorised numpy EVT3 decoding (no per-word Python loop): x, y, p arrays."""
    w = words.astype(np.int64)
    typ = w >> 12
    pay = w & 0xFFF
    idx = np.arange(w.size)

    def ffill(mask, values):
        last = np.where(mask, idx, -1)
        np.maximum.accumulate(last, out=last)
        return values[np.maximum(last, 0)], last >= 0

    is_hi = typ == 8
    hi = pay[is_hi]
    epoch = np.cumsum(np.diff(hi, prepend=hi[:1]) <= -2048)
    hi_full = np.zeros(w.size, np.int64)
    hi_full[is_hi] = (epoch << 24) + (hi << 12)
    _, has_h = ffill(is_hi, hi_full)
    _, has_l = ffill(typ == 6, pay)
    y, has_y = ffill(typ == 0, pay & 0x7FF)
    inc = np.where(typ == 4, 12, np.where(typ == 5, 8, 0))
    before = np.cumsum(inc) - inc
    is_b = typ == 3
    b0, has_b = ffill(is_b, (pay & 0x7FF) - before)
    pol, _ = ffill(is_b, pay >> 11)
    valid = has_h & has_l & has_y
    ax = (typ == 2) & valid
    vm = ((typ == 4) | (typ == 5)) & valid & has_b
    masks = np.where(typ[vm] == 4, pay[vm], pay[vm] & 0xFF)
    r, c = np.nonzero((masks[:, None] >> np.arange(12)) & 1)
    x = np.concatenate([pay[ax] & 0x7FF, (b0 + before)[vm][r] + c])
    yy = np.concatenate([y[ax], y[vm][r]])
    p = np.concatenate([pay[ax] >> 11, pol[vm][r]])
    keep = (x < width) & (yy < height)
    return x[keep], yy[keep], p[keep]


def numpy_bin(x, y, p, grid):
    """ON - OFF counts per bin with np.bincount (the numpy way)."""
    f, size = grid.factor, grid.size
    cx = (x - grid.x0) // f
    cy = (y - grid.y0) // f
    k = (cx >= 0) & (cx < size) & (cy >= 0) & (cy < size)
    flat = (cy[k] * size + cx[k]).astype(np.int64)
    sign = np.where(p[k] != 0, 1, -1)
    return np.bincount(flat, weights=sign, minlength=size * size).astype(np.int32)


# ------------------------------------------------------------------ measurement


def timed(fn, repeats):
    """(best, median) CPU seconds of ``fn()`` over ``repeats`` runs.

    CPU time of this process, pinned to one core: on a shared machine wall time also
    counts the other processes that run on that core meanwhile.
    """
    return timed_all([fn], repeats)[0]


def timed_all(fns, repeats):
    """[(best, median) CPU seconds] of each of ``fns``, run in turn ``repeats`` times:
    interleaved, so that a change of load on the shared machine hits them all alike."""
    times = [[] for _ in fns]
    for _ in range(repeats):
        for fn, ts in zip(fns, times, strict=True):
            t0 = time.process_time()
            fn()
            ts.append(time.process_time() - t0)
    return [(min(ts), statistics.median(ts)) for ts in times]


def evt3_stream(width=320, height=320):
    """A StreamDecoder started on an EVT3 stream (as its first packet would)."""
    dec = StreamDecoder()
    dec.check('evt3', width, height, b'')
    return dec


def windows_of(packets):
    """Consecutive 20 packets = one 20 ms window's bytes."""
    k = WINDOW_US // PACKET_US
    return [packets[i : i + k] for i in range(0, len(packets), k)]


def sparse_section(n_packets, repeats, evt3):
    """The real-like sparse stream: the node's input path per packet, its kernel alone,
    the cost of an empty packet and ``evt3`` on the same bytes, timed interleaved."""
    width, height = SPARSE_SIZE
    t0 = 1_234_000
    payloads, events, triggers, n_others = sparse_packets(np.random.default_rng(11), n_packets,
                                                          t0, width, height)  # fmt: skip
    raws = cdr_event_packets(payloads, width, height, t0)
    fields = [read_event_packet(r) for r in raws]  # .events: a view into the message
    n = events.size
    data = b''.join(payloads)
    typ = payload_words(data) >> 12
    mix = ', '.join(f'{np.count_nonzero(typ == code) / typ.size:.1%} {name}' for name, code in (
        ('ADDR_Y', 0x0), ('ADDR_X', 0x2), ('TIME_LOW', 0x6), ('TIME_HIGH', 0x8),
        ('EXT_TRIGGER', 0xA), ('OTHERS', 0xE), ('VECT_*', 0x4)))  # fmt: skip
    print(f'\nreal-like sparse stream: {width}x{height}, {n_packets} packets of 1 ms, '
          f'{n / n_packets:.0f} events each ({n} events, {len(data) / n:.2f} bytes/event); '
          f'words: {mix}')  # fmt: skip

    cfg = EventTensorConfig()

    def node(packets=fields):
        inp = EventInput(config=cfg)
        push = inp.push_packet
        out = []
        for f in packets:  # as the engine, after read_event_packet
            out += push(f.stamp_ns, f.seq, f.width, f.height, f.encoding, f.time_base,
                        f.is_bigendian, f.events)  # fmt: skip
        return inp, out

    def node_from_cdr():
        inp = EventInput(config=cfg)
        push = inp.push_packet
        for r in raws:
            f = read_event_packet(r)
            push(f.stamp_ns, f.seq, f.width, f.height, f.encoding, f.time_base,
                 f.is_bigendian, f.events)  # fmt: skip

    empty = fields[:1] + [f._replace(events=memoryview(b'')) for f in fields[1:]]
    # The kernel's input as the node's path hands it on (StreamDecoder.check's words).
    check = evt3_stream(width, height).check
    kernel_input = [check('evt3', width, height, f.events) for f in fields]
    table = binning(width, height, cfg.size).table

    def kernel_only():  # one call per packet, the stream in one histogram: no window
        state = np.zeros(evt3_module._STATE_SIZE, dtype=np.int64)
        hist = np.zeros(cfg.size * cfg.size + evt3_module.HIST_PAD, dtype=np.int32)
        info = np.zeros(evt3_module.INFO_SIZE, dtype=np.int64)
        info[evt3_module.INFO_FIRST_T] = -1
        big = 1 << 62
        info[evt3_module.INFO_T_END : evt3_module.INFO_T_RESET + 1] = (big, -big, -big)
        kernel = evt3_module.bin_kernel
        for w in kernel_input:
            kernel(w, 0, state, table, hist, info)

    fns = [
        ('EventInput.push_packet per packet, payload a view into the CDR message (node)',
         node),
        ('read_event_packet + EventInput.push_packet (the engine\'s intake from CDR bytes)',
         node_from_cdr),
        ('numba fused kernel alone, one call per packet (no windows)', kernel_only),
        ('EventInput.push_packet on empty payloads (the fixed cost of a packet)',
         lambda: node(empty)),
    ]  # fmt: skip
    if evt3 is not None:
        def rust():
            d = evt3.Decoder(sensor_width=width, sensor_height=height)
            for p in payloads:
                d.feed(p)

        fns.append((f'evt3 {evt3.__version__} (PyPI, Rust) streaming decode only, per packet',
                    rust))  # fmt: skip
    for _, fn in fns:
        fn()  # JIT / cache load and warm-up
    times = timed_all([fn for _, fn in fns], 3 * repeats)
    print(f'  {"(Mev/s from CPU time, best and median; us per packet from the best)":<88} '
          f'{"best":>8} {"median":>8}  us/packet')  # fmt: skip
    for (name, _), (best, med) in zip(fns, times, strict=True):
        rate = '' if name.endswith('(the fixed cost of a packet)') else (
            f'{n / best / 1e6:8.1f} {n / med / 1e6:8.1f}')
        print(f'  {name:<88} {rate:>17}  {best / n_packets * 1e6:8.2f}')
    (node_b, node_m), _, (kern_b, kern_m), (empty_b, _) = times[:4]
    print(f'node path overhead per packet (node path - kernel alone): '
          f'{(node_b - kern_b) / n_packets * 1e6:.2f} us best, '
          f'{(node_m - kern_m) / n_packets * 1e6:.2f} us median; an empty packet costs '
          f'{empty_b / n_packets * 1e6:.2f} us (target <= 5 us)')  # fmt: skip
    if evt3 is not None:
        rust_b, rust_m = times[-1]
        print(f'node input path vs evt3 decode only on the sparse stream, same run: '
              f'{rust_b / node_b:.2f}x best/best, {rust_m / node_m:.2f}x median/median '
              '(target >= 1.5x)')  # fmt: skip

    # Checks: our decoder, evt3 and the node path see the same events.
    dec = Evt3Decoder(width, height)
    ours, trig = dec.decode(data)
    exact = all(np.array_equal(ours[k], events[k]) for k in ('x', 'y', 'p', 't'))
    print(f'eva_ros decodes the {n} events (x, y, p, t) written: {exact}; the {triggers.size} '
          f'triggers: {np.array_equal(trig, triggers)}; {dec.counters.other_words} OTHERS '
          f'words counted of {n_others}')  # fmt: skip
    inp, windows = node()
    windows += inp.flush()
    counted = sum(w.n_events for w in windows)
    same_frames = all(
        np.array_equal(w.frame[-1], scale_counts(bin_events(
            events[(events['t'] >= w.t_start_us) & (events['t'] < w.t_end_us)],
            binning(width, height, cfg.size)), cfg))
        for w in windows
    )  # fmt: skip
    c = inp.decoder.counters
    print(f'node path: {len(windows)} windows hold {counted} of {n} events, every frame '
          f'equal to the binning of its events: {same_frames}; {inp.stats.packets} '
          f'packets, {c.other_words} OTHERS words, {c.dropped_events} events dropped')  # fmt: skip
    if evt3 is not None:
        e = evt3.Decoder(sensor_width=width, sensor_height=height).feed(data)
        same = (len(e.x) == n and all(np.array_equal(np.asarray(a).astype(np.int64), events[k])
                                      for a, k in ((e.x, 'x'), (e.y, 'y'), (e.p, 'p'),
                                                   (e.t, 't'))))  # fmt: skip
        print(f'evt3 and eva_ros decode the same {n} events (x, y, p, t): {same}')


def pin_one_core():
    try:
        cpu = sorted(os.sched_getaffinity(0))[0]
        os.sched_setaffinity(0, {cpu})
        return f'pinned to CPU {cpu}'
    except (AttributeError, OSError):
        return 'not pinned (no sched_setaffinity)'


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--quick', action='store_true', help='fewer repeats, shorter stream')
    args = parser.parse_args(argv)
    repeats = 3 if args.quick else 7
    duration = 200_000 if args.quick else 1_000_000
    print('== eva_ros EVT3 decode + 80x80 binning benchmark')
    print(f'one core: {pin_one_core()}; numba {numba.__version__}, numpy {np.__version__}, '
          f'NUMBA_NUM_THREADS={os.environ["NUMBA_NUM_THREADS"]}')  # fmt: skip

    rng = np.random.default_rng(2024)
    events = ball_stream(rng, duration)
    packets = encode_packets(events, duration)
    data = b''.join(packets)
    words = payload_words(data)
    typ = words >> 12
    n = events.size
    vect = np.count_nonzero((typ == 4) | (typ == 5))
    print(f'stream: {duration / 1e6:.1f} s of sensor time, {n} events ({n / duration:.2f} '
          f'Mev/s), {len(data) / n:.2f} bytes/event, {len(packets)} packets of 1 ms; words: '
          f'{vect / words.size:.0%} VECT_12/VECT_8, {np.count_nonzero(typ == 2) / words.size:.0%}'
          f' ADDR_X, {np.count_nonzero(typ == 0) / words.size:.0%} ADDR_Y')  # fmt: skip

    grid = binning(320, 320)
    xlut, ylut = grid.luts
    cfg = EventTensorConfig()
    packets_by_window = windows_of(packets)
    per_window = [[payload_words(p) for p in win] for win in packets_by_window]
    joined = [payload_words(b''.join(win)) for win in windows_of(packets)]

    def event_input():
        inp = EventInput(config=cfg)
        seq = 0
        for win in packets_by_window:
            for p in win:
                inp.push_packet(seq * 1_000_000, seq, 320, 320, 'evt3', 0, False, p)
                seq += 1

    def fused_per_packet():
        dec, wb = evt3_stream(), WindowBuilder(cfg, 320, 320)
        for win in per_window:
            for w in win:
                for raw in wb.push_evt3(dec, w):
                    scale_counts(raw.counts, cfg)

    def fused_per_window():
        dec, wb = evt3_stream(), WindowBuilder(cfg, 320, 320)
        for w in joined:
            for raw in wb.push_evt3(dec, w):
                scale_counts(raw.counts, cfg)

    def decode_then_bin():
        dec = Evt3Decoder(320, 320)
        for w in joined:
            ev, _ = dec.decode(w)
            bin_events(ev, grid)

    def per_bit():
        state = np.zeros(8, np.int64)
        for w in joined:
            hist = np.zeros(80 * 80, np.int32)
            _bin_per_bit(w, state, xlut, ylut, hist)

    def vectorised_numpy():
        for w in joined:  # (numpy has no state across calls: each window self-contained)
            numpy_bin(*numpy_decode(w, 320, 320), grid)

    node_name = ('EventInput.push_packet per 1 ms packet (the node input path: checks, offset, '
                 'scaling)')  # fmt: skip
    fused_name = 'numba fused decode->histogram, fast inner loop, per 1 ms packet'
    techniques = [
        (node_name, event_input),
        (fused_name, fused_per_packet),
        ('numba fused decode->histogram, fast inner loop, per 20 ms window', fused_per_window),
        ('numba fused, one test + LUT lookup per mask bit (first version)', per_bit),
        ('numba decode -> structured event array, then numba binning', decode_then_bin),
        ('vectorised numpy decode + np.bincount binning', vectorised_numpy),
    ]  # fmt: skip
    vectorised_ok = True
    for w in joined[:1]:  # state-less numpy decode is exact only from a stream start
        a = numpy_bin(*numpy_decode(w, 320, 320), grid)
        b = bin_events(Evt3Decoder(320, 320).decode(w)[0], grid).ravel()
        vectorised_ok = bool(np.array_equal(a, b))

    try:
        import evt3  # optional: only installed for a benchmark run
    except ImportError:
        evt3 = None
    rust = []  # (name, fn, decode only)
    agree = ''
    if evt3 is not None:
        def rust_decode_only():
            d = evt3.Decoder(sensor_width=320, sensor_height=320)
            for p in packets:
                d.feed(p)

        def rust_decode_per_window():
            d = evt3.Decoder(sensor_width=320, sensor_height=320)
            for w in joined:
                d.feed(w.tobytes())

        def rust_decode_bin():
            d = evt3.Decoder(sensor_width=320, sensor_height=320)
            for w in joined:
                e = d.feed(w.tobytes())
                numpy_bin(np.asarray(e.x), np.asarray(e.y), np.asarray(e.p), grid)

        rust = [
            (f'evt3 {evt3.__version__} (PyPI, Rust) streaming decode only, per 1 ms packet',
             rust_decode_only, True),
            (f'evt3 {evt3.__version__} (PyPI, Rust) streaming decode only, per 20 ms window',
             rust_decode_per_window, True),
            (f'evt3 {evt3.__version__} decode + np.bincount binning, per 20 ms window',
             rust_decode_bin, False),
        ]  # fmt: skip
        e = evt3.Decoder(sensor_width=320, sensor_height=320).feed(data)
        ours, _ = Evt3Decoder(320, 320).decode(data)
        same = (
            len(e.x) == ours.size
            and np.array_equal(np.asarray(e.x), ours['x'])
            and np.array_equal(np.asarray(e.y), ours['y'])
            and np.array_equal(np.asarray(e.p), ours['p'])
            and np.array_equal(np.asarray(e.t).astype(np.int64), ours['t'])
        )
        agree = f'evt3 and eva_ros decode the same {ours.size} events (x, y, p, t): {same}'
        if not same:
            agree += f' (evt3 {len(e.x)} events, eva_ros {ours.size})'

    # The fast ones (ours and evt3) are timed interleaved, 3x the repeats, so that the
    # ratio compares runs under the same load; the slow alternatives one after another.
    fast = techniques[:3] + [(name, fn) for name, fn, _ in rust]
    slow = techniques[3:]
    for _, fn in fast + slow:
        fn()  # JIT / cache load and warm-up
    rates = {}
    for (name, _), (best, med) in zip(fast, timed_all([fn for _, fn in fast], 3 * repeats),
                                      strict=True):  # fmt: skip
        rates[name] = (n / best / 1e6, n / med / 1e6)
    for name, fn in slow:
        best, med = timed(fn, repeats)
        rates[name] = (n / best / 1e6, n / med / 1e6)
    rows = [(name, *rates[name]) for name, _ in techniques + [(r[0], r[1]) for r in rust]]
    if evt3 is None:
        rows.append(('evt3 (PyPI, Rust): not installed, skipped (pip install evt3)', None, None))

    print('\ntechniques tried (decode + binning of the same bytes, one 20 ms window at a time;'
          '\nMev/s from CPU time, best and median of the repeats):')  # fmt: skip
    print(f'  {"technique":<88} {"best":>8} {"median":>8}  Mev/s')
    for name, best, med in rows:
        if best is None:
            print(f'  {name}')
        else:
            print(f'  {name:<88} {best:8.1f} {med:8.1f}')
    if not vectorised_ok:
        print('  (vectorised numpy result did not match: figure for speed only)')
    node_best, node_med = rates[node_name]
    print(f'\nnode input path: {node_best:.0f} Mev/s best, {node_med:.0f} median (target >= 100)')
    if rust:
        decoders = [rates[name] for name, _, decode_only in rust if decode_only]
        rust_best = max(r[0] for r in decoders)
        rust_med = max(r[1] for r in decoders)
        for label, (best, med) in (('node input path (decode + bin)', rates[node_name]),
                                   ('fused kernel per 1 ms packet', rates[fused_name])):
            print(f'{label} vs the faster evt3 decode only, same run: '
                  f'{best / rust_best:.2f}x best/best, {med / rust_med:.2f}x median/median '
                  '(target >= 1.5x)')  # fmt: skip
        print(agree)

    # ---- worst case: background noise only (no vectors)
    sparse = ball_stream(np.random.default_rng(3), duration // 2, fire_p=0.0, bg_rate=3_000_000)
    spk = encode_packets(sparse, duration // 2)
    ns = sparse.size
    print(f'\nworst case, noise only: {ns} events, {len(b"".join(spk)) / ns:.2f} bytes/event')

    def sparse_input():
        inp = EventInput(config=cfg)
        for seq, p in enumerate(spk):
            inp.push_packet(seq * 1_000_000, seq, 320, 320, 'evt3', 0, False, p)

    sparse_fns = [('EventInput.push_packet per 1 ms packet', sparse_input)]
    if evt3 is not None:
        def sparse_rust():
            d = evt3.Decoder(sensor_width=320, sensor_height=320)
            for p in spk:
                d.feed(p)

        sparse_fns.append((f'evt3 {evt3.__version__} decode only, per 1 ms packet', sparse_rust))
    for _, fn in sparse_fns:
        fn()
    for (name, _), (best, med) in zip(sparse_fns, timed_all([f for _, f in sparse_fns], repeats),
                                      strict=True):  # fmt: skip
        print(f'  {name:<88} {ns / best / 1e6:8.1f} {ns / med / 1e6:8.1f}')

    # ---- real-like sparse stream (a Prophesee 640x480 recording's kind)
    sparse_section(200 if args.quick else 600, repeats, evt3)

    # ---- a 200k-event window: close, fast ball
    rng = np.random.default_rng(7)
    dense = ball_stream(rng, 3 * WINDOW_US, radius=100.0, speed_px_ms=12.0, band_px=5.0,
                        fire_p=0.42, step_us=200, bg_rate=500_000)  # fmt: skip
    dpk = encode_packets(dense, 3 * WINDOW_US)
    win = windows_of(dpk)[1]  # the middle window (state set up by the first)
    nwin = int(np.count_nonzero((dense['t'] >= WINDOW_US) & (dense['t'] < 2 * WINDOW_US)))
    win_words = [payload_words(p) for p in win]
    head = payload_words(b''.join(windows_of(dpk)[0]))
    closer = payload_words(dpk[2 * WINDOW_US // PACKET_US])
    whole = payload_words(b''.join(win))

    def one_window(pieces):
        dec, wb = evt3_stream(), WindowBuilder(cfg, 320, 320)
        wb.push_evt3(dec, head)
        t0 = time.perf_counter()
        for w in pieces:
            wb.push_evt3(dec, w)
        t1 = time.perf_counter()
        (raw,) = wb.push_evt3(dec, closer)  # the next window's first packet closes it
        scale_counts(raw.counts, cfg)
        t2 = time.perf_counter()
        assert raw.n_events == nwin, (raw.n_events, nwin)
        return t2 - t0, t2 - t1

    results = [one_window([whole]) for _ in range(repeats * 3)]
    lat_whole = min(r[0] for r in results)
    results = [one_window(win_words) for _ in range(repeats * 3)]
    lat_packets = min(r[0] for r in results)
    lat_close = min(r[1] for r in results)
    print(f'\n200k-event window ({nwin} events, {len(whole) * 2 / nwin:.2f} bytes/event):')
    print(f'  all its bytes at once, decode + bin + scale: {lat_whole * 1e3:.3f} ms '
          f'({nwin / lat_whole / 1e6:.0f} Mev/s)')
    print(f'  as the node, 20 packets of 1 ms: {lat_packets * 1e3:.3f} ms of work in all; '
          f'closing packet (1 ms of the next window) decoded + frame scaled: '
          f'{lat_close * 1e3:.3f} ms')
    cdr_read()
    print(NOTES)
    return 0


def cdr_read(repeats: int = 5, n: int = 5000) -> None:
    """The engine's first step per packet: the EventPacket's fields from its CDR bytes
    (a 20 kB packet, as at 10 M events/s), fast path and full reader side by side."""
    from eva_ros.stream.cdr import read_event_packet

    payload = bytes(20_000)
    frame = b'event_camera_optical_frame\x00'
    head = b'\x00\x01\x00\x00' + struct.pack('<iII', 1_800_000_000, 5, len(frame)) + frame
    head += b'\x00' * (-(len(head) - 4) % 4) + struct.pack('<II', 320, 320)
    head += b'\x00' * (-(len(head) - 4) % 8) + struct.pack('<QQI', 7, 0, 5) + b'evt3\x00\x00'
    head += b'\x00' * (-(len(head) - 4) % 4) + struct.pack('<I', len(payload))
    raw = head + payload
    assert bytes(read_event_packet(raw).events) == payload
    as_view = memoryview(bytearray(raw))  # not bytes: the full reader
    out = {}
    for name, buf in (('fast path (bytes, as DDS hands them over)', raw),
                      ('full reader', as_view)):
        times = []
        for _ in range(repeats):
            t = time.process_time()
            for _ in range(n):
                read_event_packet(buf)
            times.append((time.process_time() - t) / n * 1e6)
        out[name] = min(times)
    print('\nEventPacket fields from CDR, per packet: ' + '; '.join(
        f'{k} {v:.2f} us' for k, v in out.items()))


if __name__ == '__main__':
    sys.exit(main())
