"""Bag playback logic of the ``replayer`` node, without rclpy.

:class:`PlaybackClock` maps bag time to monotonic wall time at a rate, with pause and
jumps (a loop restarts bag time). :class:`Player` runs the schedule over a
:class:`eva_ros.bag.reader.Bag`: it publishes each record at its recorded receive time
divided by the rate, ticks ``/clock`` on a wall grid, loops, pauses and counts late
messages. The node only supplies the publish functions, so the whole schedule is
testable with a fake clock.

A bag that cannot be read to its end ends playback: :attr:`ReplayStats.error` says where
(the bag, the message index) and the summary how many messages of the pass were not
played. A playback that would play nothing (a start offset past the end, topics without
messages) is refused up front, naming the value.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from eva_ros.bag.reader import Bag, Record
from eva_ros.errors import BagError, ConfigError
from eva_ros.runtime.params import check_all, param
from eva_ros.topics import CLOCK, COMPRESSED_IMAGES, EVENTS, IMAGES

SENSOR_TOPICS = (EVENTS.name, IMAGES.name, COMPRESSED_IMAGES.name)
"""What the replayer waits for subscribers on unless told otherwise (``wait_for``)."""


class PlaybackClock:
    """Bag time <-> monotonic wall time, both in ns, at ``rate`` (bag s per wall s).

    Not thread-safe on its own; :class:`Player` guards it with its lock.
    """

    def __init__(self, rate: float, bag_ns: int, wall_ns: int, paused: bool = False):
        if not (rate > 0 and math.isfinite(rate)):
            raise ConfigError(f'rate must be > 0, got {rate!r}')
        self.rate = rate
        self._bag0 = bag_ns
        self._wall0 = wall_ns
        self.paused = paused

    def bag_time(self, wall_ns: int) -> int:
        """The bag time (ns) being played at wall time ``wall_ns``."""
        if self.paused:
            return self._bag0
        return self._bag0 + round((wall_ns - self._wall0) * self.rate)

    def deadline(self, bag_ns: int) -> int | None:
        """The wall time (ns) at which bag time ``bag_ns`` is due; None while paused."""
        if self.paused:
            return None
        return self._wall0 + math.ceil((bag_ns - self._bag0) / self.rate)

    def pause(self, wall_ns: int) -> None:
        if not self.paused:
            self._bag0 = self.bag_time(wall_ns)
            self._wall0 = wall_ns
            self.paused = True

    def resume(self, wall_ns: int) -> None:
        if self.paused:
            self._wall0 = wall_ns
            self.paused = False

    def jump(self, bag_ns: int, wall_ns: int) -> None:
        """Make bag time ``bag_ns`` due at ``wall_ns`` (start of a loop, a seek)."""
        self._bag0 = bag_ns
        self._wall0 = wall_ns


@dataclass(frozen=True)
class ReplayConfig:
    """Playback options (the replayer's parameters and options of the same names), each
    declared once: default, unit, range, description (see :mod:`eva_ros.runtime.params`;
    the node makes its descriptors and ``--help`` from them)."""

    bag: str = param('', 'bag folder, or a .mcap/.db3 file')
    rate: float = param(1.0, 'playback speed factor (bag s per wall s)', min=0.001,
                        max=1000.0)
    loop: bool = param(False, 'play again from the start when done; time jumps back')
    start_offset: float = param(0.0, 'bag time skipped at the start (and at each loop)',
                                unit='s', min=0.0)
    topics: tuple[str, ...] = param((), 'play only these topics (names or patterns like '
                                    '/vicon/*; not given: all)')
    exclude: tuple[str, ...] = param((), 'do not play these topics (names or patterns)')
    clock_hz: float = param(1000.0, '/clock publish rate in wall time', unit='Hz', min=0.0,
                            max=10_000.0, special=(0.0, 'no /clock'))
    start_paused: bool = param(False, 'start paused; call ~/resume to play')
    late_ms: float = param(1.0, 'a message published more than this after its due time '
                           'counts as late', unit='ms', min=0.001, max=1e6)
    wait: bool = param(True, 'before playing, wait up to wait_timeout for subscribers on the '
                       'wait_for topics, so that a short bag is not lost to discovery '
                       '(--no-wait: play at once, as ros2 bag play does)')
    wait_for: tuple[str, ...] = param((), 'the topics to wait for, each until it has wait_count '
                                      'subscribers (then a moment more, for them to match this '
                                      'publisher); not given: the sensor topics the bag plays, '
                                      + ' and '.join(SENSOR_TOPICS))
    wait_count: int = param(1, 'subscribers each wait_for topic needs (e.g. 2 when a monitor '
                            'subscribes besides the node under test)', min=1, max=1000)
    wait_timeout: float = param(10.0, 'give up waiting for subscribers after this long and '
                                'play (saying so)', unit='s', min=0.0, max=3600.0)
    spin_us: float = param(200.0, 'busy-wait this long before each due time instead of '
                           'sleeping (timer wake-up jitter)', unit='us', min=0.0, max=5000.0)

    def validate(self) -> ReplayConfig:
        """Return self, or raise ConfigError naming the first bad value."""
        if not self.bag:
            raise ConfigError('bag is empty: give the path of a bag folder')
        check_all(self)
        return self


@dataclass
class ReplayStats:
    """What a playback did; :meth:`summary` is the replayer's last line."""

    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    late: int = 0
    max_late_ns: int = 0
    loops: int = 0
    clock_ticks: int = 0
    bag_ns: int = 0  # bag time covered (sum over loops)
    wall_ns: int = 0  # wall time spent playing (pauses excluded)
    skipped: dict[str, str] = field(default_factory=dict)  # topic -> reason
    lateness_ns: list[int] = field(default_factory=list)  # kept up to a bound
    error: str = ''  # why playback ended early (a read error), naming the bag and message
    unplayed: int = 0  # messages of the failed pass not played (a bound when not exact)
    unplayed_exact: bool = True  # False after a start offset (messages before it unknown)
    pass_total: int = 0  # messages of the topics played, in the whole bag

    LATENESS_KEPT = 100_000

    def summary(self, rate: float, late_ms: float) -> str:
        bag_s = self.bag_ns / 1e9
        wall_s = self.wall_ns / 1e9
        achieved = bag_s / wall_s if wall_s > 0 else 0.0
        text = (f'replayed {self.messages} messages on {len(self.per_topic)} topics, '
                f'{bag_s:.3f} s of bag in {wall_s:.3f} s (rate {rate:g}, achieved {achieved:.3f}x)'
                f', {self.late} late (>{late_ms:g} ms, max {self.max_late_ns / 1e6:.2f} ms)')
        if self.loops:
            text += f', {self.loops} loops'
        if self.skipped:
            text += f', skipped {sorted(self.skipped)}'
        if self.error:
            if self.unplayed_exact:
                text += (f', then a read error: {self.unplayed} of the {self.pass_total} '
                         'messages not played')
            else:
                text += (f', then a read error: the rest of the pass (at most {self.unplayed} '
                         'messages) not played')
        return text


def wait_topics(config: ReplayConfig, played: Sequence[str]) -> tuple[list[str], list[str]]:
    """The topics to wait for subscribers on before playing, and those of ``wait_for``
    left out because they are not published (not in the bag, skipped, or /clock with
    clock_hz 0).

    Not ``wait``: none. ``wait_for`` empty: the :data:`SENSOR_TOPICS` among ``played``.
    """
    if not config.wait:
        return [], []
    if not config.wait_for:
        return [t for t in SENSOR_TOPICS if t in played], []
    published = set(played) | ({CLOCK.name} if config.clock_hz > 0 else set())
    return ([t for t in config.wait_for if t in published],
            [t for t in config.wait_for if t not in published])


class Player:
    """Publishes a bag's records on schedule; run :meth:`run` in its own thread.

    ``publish(record)`` and ``publish_clock(bag_ns)`` do the I/O (the node's publishers);
    ``monotonic_ns`` is the wall clock and ``wait(condition, seconds)`` the sleep (fake
    ones in tests). :meth:`pause`,
    :meth:`resume` and :meth:`stop` may be called from any thread.
    """

    def __init__(self, bag: Bag, config: ReplayConfig, topics: Sequence[str],
                 publish: Callable[[Record], None],
                 publish_clock: Callable[[int], None] | None = None,
                 monotonic_ns: Callable[[], int] = time.monotonic_ns,
                 wait: Callable[[threading.Condition, float], None] | None = None):
        self.bag = bag
        self.config = config
        self.topics = list(topics)
        self._publish = publish
        self._publish_clock = publish_clock if config.clock_hz > 0 else None
        self._now = monotonic_ns
        self._cond = threading.Condition()
        self._wait = wait or threading.Condition.wait
        self._stop = False
        self._start_bag = bag.start_ns + round(config.start_offset * 1e9)
        self.clock = PlaybackClock(config.rate, self._start_bag, self._now(), config.start_paused)
        self._period = round(1e9 / config.clock_hz) if config.clock_hz > 0 else 0
        self._spin_ns = round(config.spin_us * 1e3)
        self._next_tick = self._now()
        self._last_bag = self._start_bag
        self.stats = ReplayStats(per_topic={t: 0 for t in self.topics})
        self.stats.pass_total = sum(bag.topics[t].count for t in self.topics if t in bag.topics)
        self._active_since: int | None = None if config.start_paused else self._now()
        self._check_playable()

    def _check_playable(self) -> None:
        """Raise ConfigError, naming the value, when this playback would play nothing
        (a typo or an offset must not end in a silent success); BagError when even the
        first message to play cannot be read."""
        if not self.stats.pass_total:
            raise ConfigError(f'nothing to play: {self.topics!r} hold'
                              f'{"s" if len(self.topics) == 1 else ""} no messages')
        offset = self.config.start_offset
        if self._start_bag > self.bag.end_ns:
            raise ConfigError(f'start_offset {offset:g} s is past the end of the bag '
                              f'({(self.bag.end_ns - self.bag.start_ns) / 1e9:.3f} s long)')
        if offset > 0:
            records = self.bag.records(self.topics, self._start_bag)
            first = next(records, None)
            records.close()
            if first is None:
                raise ConfigError(f'nothing to play from start_offset {offset:g} s on: no '
                                  f'message of {self.topics!r} after it')

    # -- control, from any thread ---------------------------------------------------
    @property
    def paused(self) -> bool:
        with self._cond:
            return self.clock.paused

    def pause(self) -> bool:
        """Pause; return False if already paused."""
        with self._cond:
            if self.clock.paused:
                return False
            now = self._now()
            self.clock.pause(now)
            self._account(now)
            self._cond.notify_all()
            return True

    def resume(self) -> bool:
        """Resume; return False if not paused."""
        with self._cond:
            if not self.clock.paused:
                return False
            now = self._now()
            self.clock.resume(now)
            self._active_since = now
            self._cond.notify_all()
            return True

    def stop(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()

    # -- the schedule -----------------------------------------------------------------
    def run(self) -> ReplayStats:
        """Play until the bag ends (or forever when looping) or :meth:`stop`; return stats.

        The schedule starts when this is called (not at construction: the node may
        have waited for subscribers in between).
        """
        with self._cond:
            now = self._now()
            if self.clock.paused:
                self.clock.pause(now)
            else:
                self.clock.jump(self._start_bag, now)
                self._active_since = now
            self._next_tick = now
        try:
            while True:
                played = 0
                try:
                    for record in self.bag.records(self.topics, self._start_bag):
                        if not self._wait_until_due(record.timestamp):
                            return self.stats
                        self._emit(record)
                        played += 1
                except BagError as exc:
                    self._failed(exc, played)
                    return self.stats
                if not self.config.loop or not played:
                    return self.stats
                with self._cond:
                    if self._stop:
                        return self.stats
                    # The next pass starts where this one ended: bag time jumps back.
                    now = self._now()
                    due = self.clock.deadline(self._last_bag)
                    self.stats.bag_ns += self._last_bag - self._start_bag
                    self._last_bag = self._start_bag
                    self.clock.jump(self._start_bag, now if due is None else max(due, now))
                    self.stats.loops += 1
        finally:
            with self._cond:
                now = self._now()
                self.stats.bag_ns += self._last_bag - self._start_bag
                self._last_bag = self._start_bag
                self._account(now)

    def _failed(self, exc: BagError, played: int) -> None:
        """Note the read error that ended the pass after ``played`` messages."""
        stats = self.stats
        stats.error = str(exc)
        stats.unplayed = max(stats.pass_total - played, 0)
        stats.unplayed_exact = self.config.start_offset == 0

    def _account(self, now: int) -> None:
        if self._active_since is not None:
            self.stats.wall_ns += now - self._active_since
            self._active_since = None if self.clock.paused else now

    def _wait_until_due(self, bag_ns: int) -> bool:
        """Block until ``bag_ns`` is due, ticking /clock meanwhile; False when stopped."""
        while True:
            with self._cond:
                if self._stop:
                    return False
                now = self._now()
                due = self.clock.deadline(bag_ns)
                tick = self._next_tick if self._publish_clock else None
                if due is not None and due <= now and (tick is None or due <= tick):
                    late = now - due
                    return self._note_late(late)
                if tick is not None and tick <= now:
                    # never run /clock ahead of the message about to be published
                    clock_ns = min(self.clock.bag_time(now), bag_ns)
                    self._next_tick = max(tick + self._period, now - self._period)
                else:
                    clock_ns = None
                    wake = min(x for x in (due, tick, now + 10**9) if x is not None)
                    spin = wake == due and wake - now <= self._spin_ns
                    if not spin:
                        sleep_ns = wake - now - (self._spin_ns if wake == due else 0)
                        self._wait(self._cond, sleep_ns / 1e9)
            if clock_ns is None and spin:
                # Waking a sleeping thread costs 0.1-3 ms on a busy VM: the last
                # ``spin_us`` before a message is due are spent busy, without the lock
                # (/clock ticks need no such precision).
                while self._now() < wake:
                    pass
            if clock_ns is not None and self._publish_clock is not None:
                self._publish_clock(clock_ns)
                self.stats.clock_ticks += 1

    def _note_late(self, late_ns: int) -> bool:
        stats = self.stats
        if late_ns > self.config.late_ms * 1e6:
            stats.late += 1
        stats.max_late_ns = max(stats.max_late_ns, late_ns)
        if len(stats.lateness_ns) < stats.LATENESS_KEPT:
            stats.lateness_ns.append(late_ns)
        return True

    def _emit(self, record: Record) -> None:
        self._publish(record)
        self._last_bag = max(self._last_bag, record.timestamp)
        self.stats.messages += 1
        self.stats.per_topic[record.topic] = self.stats.per_topic.get(record.topic, 0) + 1
