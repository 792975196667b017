"""Pairing closed event windows with RGB frames, in ROS time, with bounded buffers.

Rule, for a window covering ROS time [end - length, end) (ns):

1. the newest frame whose stamp falls inside the window, else
2. the newest earlier frame not older than ``max_image_age_ns`` (end - stamp), else
3. the missing policy: ``'zeros'`` (an all-zero image, as the paper's code did) or
   ``'skip'`` (the window is not given out; counted).

When, is the pairing policy (:data:`PAIRINGS`):

- ``'wait'`` (latency second): a window waits until its frame is known (below), so it
  gets the frame exposed inside it even when the camera delivers it after the window's
  end, and the camera's delay is added to the window's latency;
- ``'latest'`` (latency first): a window is decided the moment it closes, with the
  frames received by then (normally the previous one: the window's own frame is still
  being read out); no wait. A model is trained with the pairing it runs with
  (:class:`eva_ros.learn.dataset.BuildParams`), so that what it sees agrees.

Frames later than the window's end are never used (that would be the future). Under
``'wait'`` a window waits until its frame is known: a frame inside it arrived, or a frame at or
past its end is kept (frames come in stamp order, so none inside can follow), or the
ROS clock passed end + ``max_wait_ns`` (:meth:`Synchronizer.tick`), or more than
``max_windows`` windows wait (the oldest is decided with what is there).

Frames are judged by the event clock, the end of the newest window pushed
(:attr:`Synchronizer.clock_ns`): a frame stamped more than ``max_skew_ns`` from it,
ahead or behind (a camera clock far off, a stamp glitch), is refused and counted
(``SyncStats.frames_off_clock``); frames that came before the first window and are that
far from it go (counted) when it comes. At most ``max_frames`` frames are kept: beyond,
the one farthest from the event clock goes (normally the oldest; a frame from the far
future would otherwise never leave, and push out every good one). Nothing grows with
run time.
"""

from __future__ import annotations

import bisect
import collections
import dataclasses

import numpy as np

from eva_ros.errors import ConfigError
from eva_ros.stream.windows import Window

MISSING_POLICIES = ('skip', 'zeros')
PAIRINGS = ('wait', 'latest')


@dataclasses.dataclass(frozen=True)
class Pair:
    """A window and its frame: image float32 (3, s, s) or None (policy 'zeros' gives
    zeros, image_stamp_ns None)."""

    window: Window
    image: np.ndarray
    image_stamp_ns: int | None


@dataclasses.dataclass
class SyncStats:
    """Counts since construction."""

    inside: int = 0
    """Windows paired with a frame stamped inside them."""
    recent: int = 0
    """Windows paired with an earlier frame not older than max_image_age_ns."""
    zeros: int = 0
    """Windows given out with a zero image (no frame)."""
    skipped: int = 0
    """Windows not given out (policy 'skip', no frame)."""
    forced: int = 0
    """Windows decided early because more than max_windows waited."""
    frames: int = 0
    """Frames pushed."""
    frames_out_of_order: int = 0
    """Frames stamped before an earlier-pushed one (kept in stamp order)."""
    frames_off_clock: int = 0
    """Frames dropped for a stamp more than max_skew_ns from the event clock."""


class Synchronizer:
    """Pairs windows (in order) with frames (see the module doc for the rule).

    Args:
        max_image_age_ns: oldest frame (window end - stamp) used when none falls inside.
        missing: 'zeros' or 'skip'.
        max_wait_ns: how long past its end a window waits for a frame (ROS time).
        image_shape: shape of the zero image for 'zeros'.
        max_windows, max_frames: buffer bounds.
        max_skew_ns: farthest a frame's stamp may be from the event clock (the newest
            window's end), ahead or behind; at least ``max_image_age_ns``.
        pairing: 'wait' or 'latest' (module doc).

    Raises:
        ConfigError: unknown missing policy or pairing, negative durations, bounds < 1, a
            skew below the image age.
    """

    def __init__(
        self,
        max_image_age_ns: int = 40_000_000,
        missing: str = 'zeros',
        max_wait_ns: int = 30_000_000,
        image_shape: tuple[int, ...] = (3, 80, 80),
        max_windows: int = 16,
        max_frames: int = 8,
        max_skew_ns: int = 1_000_000_000,
        pairing: str = 'wait',
    ) -> None:
        if missing not in MISSING_POLICIES:
            raise ConfigError(f'missing image policy {missing!r} is not one of {MISSING_POLICIES}')
        if pairing not in PAIRINGS:
            raise ConfigError(f'image pairing {pairing!r} is not one of {PAIRINGS}')
        if max_image_age_ns < 0 or max_wait_ns < 0:
            raise ConfigError(
                f'max_image_age_ns {max_image_age_ns} and max_wait_ns {max_wait_ns} '
                'must be >= 0'
            )
        if max_windows < 1 or max_frames < 1:
            raise ConfigError(f'buffer sizes {max_windows}, {max_frames} must be >= 1')
        if max_skew_ns < max_image_age_ns:
            raise ConfigError(f'max_skew_ns {max_skew_ns} must be at least max_image_age_ns '
                              f'{max_image_age_ns} (else frames old enough to use are refused)')
        self.max_image_age_ns = int(max_image_age_ns)
        self.missing = missing
        self.max_wait_ns = int(max_wait_ns)
        self.max_windows = int(max_windows)
        self.max_frames = int(max_frames)
        self.max_skew_ns = int(max_skew_ns)
        self.pairing = pairing
        self._zeros = np.zeros(image_shape, dtype=np.float32)
        self._zeros.flags.writeable = False
        self._stamps: list[int] = []
        self._images: list[np.ndarray] = []
        self._arrivals: list[int] = []  # arrival number of each kept frame
        self._windows: collections.deque[Window] = collections.deque()
        self._latest_stamp: int | None = None  # of the frames pushed, for out-of-order
        self._clock_ns: int | None = None
        self.stats = SyncStats()

    def reset(self) -> None:
        """Drop waiting windows and kept frames (e.g. time went back)."""
        self._stamps.clear()
        self._images.clear()
        self._arrivals.clear()
        self._windows.clear()
        self._latest_stamp = None
        self._clock_ns = None

    @property
    def clock_ns(self) -> int | None:
        """The event clock: ROS stamp (ns) of the newest window's end since construction
        or :meth:`reset`; None before the first window."""
        return self._clock_ns

    @property
    def waiting(self) -> int:
        """Windows waiting for their frame."""
        return len(self._windows)

    def push_image(self, stamp_ns: int, image: np.ndarray) -> list[Pair]:
        """Add a frame (stamp in ROS ns); return the pairs this decided. A frame more
        than ``max_skew_ns`` from :attr:`clock_ns` is refused (counted, ``[]``)."""
        self.stats.frames += 1
        clock = self._clock_ns
        if clock is not None and abs(stamp_ns - clock) > self.max_skew_ns:
            self.stats.frames_off_clock += 1
            return []
        if self._latest_stamp is not None and stamp_ns < self._latest_stamp:
            self.stats.frames_out_of_order += 1
        k = bisect.bisect_right(self._stamps, stamp_ns)
        self._stamps.insert(k, stamp_ns)
        self._images.insert(k, image)
        self._arrivals.insert(k, self.stats.frames)
        if len(self._stamps) > self.max_frames:
            self._evict()
        if self._latest_stamp is None or stamp_ns > self._latest_stamp:
            self._latest_stamp = stamp_ns
        return self._release(now_ns=None)

    def push_window(self, window: Window) -> list[Pair]:
        """Add a closed window; return the pairs this decided (in window order)."""
        if self._clock_ns is None:
            # the first window: the frames that came before it are judged now
            far = [i for i, t in enumerate(self._stamps)
                   if abs(t - window.stamp_ns) > self.max_skew_ns]
            for i in reversed(far):
                self._drop(i)
            self.stats.frames_off_clock += len(far)
            if far:  # out of order is then judged against the frames kept
                self._latest_stamp = self._stamps[-1] if self._stamps else None
        if self._clock_ns is None or window.stamp_ns > self._clock_ns:
            self._clock_ns = window.stamp_ns
        self._windows.append(window)
        out: list[Pair] = []
        while len(self._windows) > self.max_windows:
            self.stats.forced += 1
            self._decide(self._windows.popleft(), out)
        return out + self._release(now_ns=None)

    def _evict(self) -> None:
        """Drop the frame farthest from the event clock (the oldest of equals); before
        the first window, with no clock to judge by, the first to arrive."""
        clock = self._clock_ns
        if clock is None:
            k = self._arrivals.index(min(self._arrivals))
        else:
            k = max(range(len(self._stamps)), key=lambda i: (abs(self._stamps[i] - clock), -i))
        self._drop(k)

    def _drop(self, k: int) -> None:
        del self._stamps[k]
        del self._images[k]
        del self._arrivals[k]

    def tick(self, now_ns: int) -> list[Pair]:
        """Decide the windows whose wait (end + max_wait_ns) the ROS clock has passed."""
        return self._release(now_ns)

    def _inside(self, window: Window) -> int | None:
        """Index of the newest frame inside the window, or None."""
        end = window.stamp_ns
        k = bisect.bisect_left(self._stamps, end) - 1
        if k >= 0 and self._stamps[k] >= end - window.duration_ns:
            return k
        return None

    def _decide(self, window: Window, out: list[Pair]) -> None:
        end = window.stamp_ns
        k = bisect.bisect_left(self._stamps, end) - 1  # newest frame before the end
        if k >= 0 and self._stamps[k] >= end - window.duration_ns:
            self.stats.inside += 1
            out.append(Pair(window, self._images[k], self._stamps[k]))
        elif k >= 0 and end - self._stamps[k] <= self.max_image_age_ns:
            self.stats.recent += 1
            out.append(Pair(window, self._images[k], self._stamps[k]))
        elif self.missing == 'zeros':
            self.stats.zeros += 1
            out.append(Pair(window, self._zeros, None))
        else:
            self.stats.skipped += 1

    def _release(self, now_ns: int | None) -> list[Pair]:
        out: list[Pair] = []
        while self._windows:
            w = self._windows[0]
            known = (
                self.pairing == 'latest'
                or self._inside(w) is not None
                or (bool(self._stamps) and self._stamps[-1] >= w.stamp_ns)
                or (now_ns is not None and now_ns >= w.stamp_ns + self.max_wait_ns)
            )
            if not known:
                break
            self._decide(self._windows.popleft(), out)
        return out
