"""The replayer's schedule without ROS: configuration, the playback clock, the player."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from ros_helpers import BAG_T0, sensor_bag

from eva_ros.bag.reader import Bag
from eva_ros.errors import ConfigError
from eva_ros.runtime.player import PlaybackClock, Player, ReplayConfig

T0 = BAG_T0


def test_config_validation_names_the_value():
    with pytest.raises(ConfigError, match=r'rate must be in \[0.001, 1000\], got 0.0'):
        ReplayConfig(bag='b', rate=0.0).validate()
    with pytest.raises(ConfigError, match='start_offset must be >= 0 s, got -1'):
        ReplayConfig(bag='b', start_offset=-1).validate()
    with pytest.raises(ConfigError, match='bag is empty'):
        ReplayConfig(bag='').validate()
    with pytest.raises(ConfigError, match=r'wait_count must be in \[1, 1000\], got 0'):
        ReplayConfig(bag='b', wait_count=0).validate()
    with pytest.raises(ConfigError, match=r'wait_timeout must be in \[0, 3600\] s, got -0.5'):
        ReplayConfig(bag='b', wait_timeout=-0.5).validate()


# -- pure: the schedule (fake clock) ----------------------------------------------------
def test_playback_clock_known_answers():
    c = PlaybackClock(2.0, bag_ns=1000, wall_ns=0)
    assert c.deadline(3000) == 1000  # 2000 ns of bag at 2x = 1000 ns of wall
    assert c.bag_time(500) == 2000
    c.pause(500)
    assert c.deadline(3000) is None and c.bag_time(10_000) == 2000
    c.resume(10_000)
    assert c.deadline(3000) == 10_500
    c.jump(1000, 20_000)
    assert c.bag_time(20_000) == 1000
    for rate in (0.0, -1.0, float('nan'), float('inf')):
        with pytest.raises(ConfigError, match='rate must be > 0, got'):
            PlaybackClock(rate, 0, 0)


class FakeTime:
    def __init__(self):
        self.now = 0

    def __call__(self):
        return self.now

    def wait(self, _cond, seconds):
        self.now += max(1, round(seconds * 1e9))


def play_fake(bag, **kw):
    fake = FakeTime()
    config = ReplayConfig(bag='x', spin_us=0, **kw).validate()
    out, clock = [], []
    player = Player(bag, config, list(bag.topics), lambda r: out.append((fake.now, r)),
                    clock.append, monotonic_ns=fake, wait=fake.wait)
    stats = player.run()
    return out, clock, stats


def test_player_publishes_at_recorded_times_scaled_by_rate(tmp_path):
    with Bag(sensor_bag(tmp_path / 'b', seconds=0.2)) as bag:
        out, clock, stats = play_fake(bag, rate=2.0, clock_hz=1000)
    due = [(r.timestamp - T0) / 2.0 for _, r in out]
    assert max(abs(w - d) for (w, _), d in zip(out, due)) <= 1
    assert stats.messages == len(out) and stats.late == 0
    assert stats.per_topic == {t: i.count for t, i in bag.topics.items()}
    # /clock: 1 kHz wall, never ahead of the next message, monotonic within a pass
    assert 0.09e9 < (clock[-1] - clock[0]) < 0.11e9 * 2
    assert clock == sorted(clock)
    assert 'achieved 2.000x' in stats.summary(2.0, 1.0)


def test_player_start_offset_and_loop_jump_back(tmp_path):
    with Bag(sensor_bag(tmp_path / 'b', seconds=0.1)) as bag:
        out, _, _ = play_fake(bag, start_offset=0.05, clock_hz=0)
        assert min(r.timestamp for _, r in out) >= T0 + 50_000_000
        fake = FakeTime()
        got = []
        config = ReplayConfig(bag='x', loop=True, clock_hz=0, spin_us=0).validate()

        def publish(record):
            got.append(record.timestamp)
            if len(got) == 2 * per_pass + 3:
                player.stop()

        per_pass = sum(i.count for i in bag.topics.values())
        player = Player(bag, config, list(bag.topics), publish, monotonic_ns=fake,
                        wait=fake.wait)
        stats = player.run()
    assert stats.loops == 2
    assert got[per_pass] == T0 and got[per_pass - 1] > T0  # time jumps back at the loop
    assert len(got) == stats.messages == 2 * per_pass + 3  # nothing goes out after stop()
    # bag time covered: two whole passes (to their last message) and the third's start
    assert stats.bag_ns == 2 * (got[per_pass - 1] - T0) + (got[-1] - T0)


def test_player_pause_holds_the_clock_and_resume_continues(tmp_path):
    with Bag(sensor_bag(tmp_path / 'b', seconds=0.1)) as bag:
        config = ReplayConfig(bag='x', start_paused=True, clock_hz=100).validate()
        got, clock = [], []
        player = Player(bag, config, list(bag.topics), got.append, clock.append)
        thread = threading.Thread(target=player.run, daemon=True)  # never hangs the run
        thread.start()
        try:
            wait_for(lambda: len(clock) >= 5, 'five /clock ticks while paused')
            assert got == [] and set(clock) == {T0}  # paused: /clock ticks at the start time
            assert not player.pause()  # already paused
            assert player.resume() and not player.resume()
            wait_for(lambda: not thread.is_alive(), 'the player to finish the bag')
        finally:
            player.stop()
            thread.join(timeout=5)
    assert len(got) == sum(i.count for i in bag.topics.values())
    assert max(clock) > T0


def wait_for(cond, what: str, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, f'timed out after {timeout} s: {what}'
        time.sleep(0.005)


class LateTime(FakeTime):
    """A fake clock whose waits overshoot by 3 ms every 7th time and by 0.7 ms every 5th
    (a busy machine): a /clock tick and a message are then both overdue at once."""

    def __init__(self):
        super().__init__()
        self.waits = 0

    def wait(self, _cond, seconds):
        self.waits += 1
        over = 3_000_000 if self.waits % 7 == 0 else 700_000 if self.waits % 5 == 0 else 0
        self.now += max(1, round(seconds * 1e9)) + over


@pytest.mark.parametrize('late', [False, True])
@pytest.mark.parametrize('rate', [1.0, 5.0])
def test_clock_ticks_at_1khz_of_wall_time_showing_the_bag_time_never_past_the_next_message(
        tmp_path, rate, late):
    """/clock at clock_hz (1 kHz) of wall time, whatever the rate; each tick shows the
    bag time being played at that moment (T0 + rate * wall time), but never a time
    past the next message to go out: a use_sim_time node must not see time run ahead
    of the data. A late player skips ticks rather than bursting them."""
    with Bag(sensor_bag(tmp_path / 'b', seconds=0.2)) as bag:
        fake = LateTime() if late else FakeTime()
        trace = []
        config = ReplayConfig(bag='x', rate=rate, spin_us=0,  # /clock at 1 kHz by default
                              late_ms=0.5).validate()
        player = Player(bag, config, list(bag.topics),
                        lambda r: trace.append(('msg', fake.now, r.timestamp)),
                        lambda c: trace.append(('clock', fake.now, c)),
                        monotonic_ns=fake, wait=fake.wait)
        stats = player.run()
    ticks = [(w, c) for kind, w, c in trace if kind == 'clock']
    msgs = [(w, t) for kind, w, t in trace if kind == 'msg']
    wall = msgs[-1][0] - msgs[0][0]
    assert stats.clock_ticks == len(ticks)
    if late:  # the ticks due while it overslept are not all made up
        assert 0.8 * wall / 1e6 <= len(ticks) <= wall / 1e6 + 2
    else:  # 1 kHz: one per wall ms
        assert abs(len(ticks) - wall / 1e6) <= 2
    intervals = np.diff([w for w, _ in ticks])
    assert np.median(intervals) == 1_000_000
    assert intervals.min() >= (0 if late else 1_000_000)
    checked = 0
    for i, (kind, w, c) in enumerate(trace):
        if kind != 'clock':
            continue
        following = [t for k, _, t in trace[i + 1:] if k == 'msg']
        assert following, 'a tick after the last message'
        assert c == min(T0 + round(rate * w), following[0]), (i, w, c)
        checked += c == following[0] < T0 + round(rate * w)  # held: the player was late
    assert checked > 0 if late else checked == 0  # lateness made the clamp matter
    # lateness: each message's publish time after its due time (bag time / rate)
    lateness = [w - math.ceil((t - T0) / rate) for w, t in msgs]
    assert stats.lateness_ns == lateness and stats.max_late_ns == max(lateness)
    assert stats.late == sum(x > 500_000 for x in lateness)  # late_ms 0.5
    assert (stats.late > 0) == late
    assert not late or 0 < sum(500_000 < x <= 1_000_000 for x in lateness) < stats.late
    assert stats.summary(rate, 0.5).endswith(
        f', {stats.late} late (>0.5 ms, max {max(lateness) / 1e6:.2f} ms)')


def test_the_wall_time_of_the_summary_leaves_out_the_pauses(tmp_path):
    """Started paused for 2 s, paused 3 s more mid-play: the summary's wall time is the
    playing time alone (the bag's 0.1 s at rate 1), so the achieved rate is 1x."""
    with Bag(sensor_bag(tmp_path / 'b', seconds=0.1)) as bag:
        fake = FakeTime()
        paused_since = [0]

        def wait(cond, seconds):  # resumes the player after 2 s (then 3 s) paused
            fake.wait(cond, seconds)
            if player.clock.paused and fake.now - paused_since[0] >= pause_s[0] * 1e9:
                pause_s.pop(0)
                player.resume()

        def publish(record):
            got.append(record)
            if len(got) == 40:
                paused_since[0] = fake.now
                player.pause()

        got, pause_s = [], [2, 3]
        config = ReplayConfig(bag='x', start_paused=True, clock_hz=0, spin_us=0).validate()
        player = Player(bag, config, list(bag.topics), publish, monotonic_ns=fake, wait=wait)
        stats = player.run()
    assert not pause_s and len(got) == stats.messages  # both pauses happened, all played
    assert stats.bag_ns <= stats.wall_ns <= stats.bag_ns + 2_000_000  # not 5 s more
    assert 0.1e9 < stats.bag_ns < 0.11e9


@pytest.mark.parametrize('when', ['never resumed', 'paused mid-play'])
def test_stopped_while_paused_the_pause_is_not_playing_time(tmp_path, when):
    with Bag(sensor_bag(tmp_path / 'b', seconds=0.1)) as bag:
        fake = FakeTime()
        got, played_ns = [], []

        def wait(cond, seconds):  # stop after 3 s paused
            fake.wait(cond, seconds)
            if player.clock.paused and fake.now - paused_at[0] >= 3e9:
                player.stop()

        def publish(record):
            got.append(record)
            if len(got) == 40:
                played_ns.append(fake.now)
                paused_at[0] = fake.now
                player.pause()

        paused_at = [0]
        config = ReplayConfig(bag='x', start_paused=when == 'never resumed', clock_hz=0,
                              spin_us=0).validate()
        player = Player(bag, config, list(bag.topics), publish, monotonic_ns=fake, wait=wait)
        stats = player.run()
    assert stats.wall_ns == (0 if when == 'never resumed' else played_ns[0])
    assert len(got) == (0 if when == 'never resumed' else 40)


class OversleepingTime(FakeTime):
    """Sleeps overshoot by 150 us (a timer wake-up); the clock moves 1 us per reading,
    so a busy wait ends."""

    def __call__(self):
        self.now += 1_000
        return self.now

    def wait(self, _cond, seconds):
        self.now += max(1, round(seconds * 1e9)) + 150_000


def test_the_last_spin_us_before_a_message_are_busy_so_a_late_wake_up_does_not_show(tmp_path):
    """spin_us 200: the player sleeps until 200 us before a message is due and spins the
    rest, so a sleep that overshoots by 150 us still publishes on time (within the
    clock's 1 us steps); without the spin every message would be 150 us late."""
    with Bag(sensor_bag(tmp_path / 'b', seconds=0.1)) as bag:
        fake = OversleepingTime()
        out = []
        config = ReplayConfig(bag='x', clock_hz=0, spin_us=200).validate()
        player = Player(bag, config, list(bag.topics), out.append, monotonic_ns=fake,
                        wait=fake.wait)
        stats = player.run()
    assert len(out) == stats.messages > 100
    assert max(stats.lateness_ns) <= 5_000


def test_a_looping_bag_gives_windows_on_the_grid_after_each_loop(tmp_path):
    """The player's loop into the predictor's input (as the node does, without DDS):
    after each loop (recorded stamps back to T0, seq back to 0) the windows end on the
    T0 + k * 20 ms grid again, each with the frame stamped inside it, and the first of a
    pass stacks nothing of the pass before."""
    from ros_helpers import SENSOR_TOPICS, push_record, sensor_messages, write_bag

    from eva_ros.stream.input import EventInput, InputParams
    from eva_ros.stream.windows import EventTensorConfig

    path = write_bag(tmp_path / 'b', SENSOR_TOPICS, sensor_messages(0.3, 2e5, T0))
    inp = EventInput(EventTensorConfig(stack=2), params=InputParams(use_images=True))
    windows = []

    def publish(record):
        windows.extend(push_record(inp, record))

    with Bag(path) as bag:
        fake = FakeTime()
        config = ReplayConfig(bag='x', loop=True, clock_hz=0, spin_us=0).validate()
        per_pass = sum(i.count for i in bag.topics.values())

        def count_and_publish(record):
            publish(record)
            played.append(record.timestamp)
            if len(played) == 3 * per_pass:
                player.stop()

        played = []
        player = Player(bag, config, list(bag.topics), count_and_publish, monotonic_ns=fake,
                        wait=fake.wait)
        stats = player.run()
    windows += inp.flush()
    assert stats.loops == 2 and inp.stats.restarts == 2
    stamps = np.array([w.stamp_ns for w in windows])
    starts = [0, *(np.flatnonzero(np.diff(stamps) < 0) + 1)]
    assert len(starts) == 3  # three passes
    for a, b in zip(starts, [*starts[1:], len(windows)]):
        ks = (stamps[a:b] - T0) / 20_000_000
        assert np.all(np.abs(ks - np.round(ks)) < 1e-3), ks  # within 20 us of the grid
        assert list(np.round(ks).astype(int)) == list(range(1, b - a + 1))
        assert b - a >= 14  # 15 windows a pass (the last one may close with the loop)
        assert [w.rgb_stamp_ns for w in windows[a:b]] == [s - 10_000_000 for s in stamps[a:b]]
        first = windows[a]
        assert not first.frame[0].any() and not first.rgb[:3].any()  # nothing stacked yet
        assert windows[a + 1].rgb[:3].any()


# -- the node, over DDS ------------------------------------------------------------------
def test_a_read_error_ends_playback_and_says_how_much_was_not_played(tmp_path):
    from corrupt_helpers import break_message, chunked_bag

    bag_path = chunked_bag(tmp_path / 'b')
    break_message(next(bag_path.glob('*.mcap')), 200, 'overflow')
    with Bag(bag_path) as bag:
        out, _, stats = play_fake(bag, rate=1.0, clock_hz=0)
    assert len(out) == stats.messages == 128
    assert stats.error.startswith(f"cannot read bag '{bag_path}' at message index 128 (of 301): "
                                  'OverflowError: ')
    assert stats.unplayed == 173
    assert stats.summary(1.0, 1.0).endswith(
        'then a read error: 173 of the 301 messages not played')


def test_a_read_error_after_a_start_offset_gives_a_bound(tmp_path):
    from corrupt_helpers import break_message, chunked_bag

    bag_path = chunked_bag(tmp_path / 'b')
    break_message(next(bag_path.glob('*.mcap')), 200, 'overflow')
    with Bag(bag_path) as bag:
        out, _, stats = play_fake(bag, rate=1.0, clock_hz=0, start_offset=0.05)
    assert len(out) == stats.messages == 128 - 50  # packets from 50 ms on, no String
    assert stats.summary(1.0, 1.0).endswith(
        'then a read error: the rest of the pass (at most 223 messages) not played')


def test_a_read_error_in_a_later_loop_counts_that_pass(tmp_path):
    from corrupt_helpers import break_message, chunked_bag

    bag_path = chunked_bag(tmp_path / 'b')
    mcap = next(bag_path.glob('*.mcap'))
    with Bag(bag_path) as bag:
        fake = FakeTime()
        config = ReplayConfig(bag='x', loop=True, clock_hz=0, spin_us=0).validate()
        got = []

        def publish(record):
            got.append(record.timestamp)
            if len(got) == 301:  # the first pass is done: the file breaks under the player
                break_message(mcap, 200, 'overflow')

        player = Player(bag, config, list(bag.topics), publish, monotonic_ns=fake,
                        wait=fake.wait)
        stats = player.run()
    assert stats.loops == 1 and stats.messages == 301 + 128
    assert stats.summary(1.0, 1.0).endswith(', 1 loops, then a read error: 173 of the 301 '
                                            'messages not played')


def test_a_start_offset_past_the_end_is_an_error(tmp_path):
    with Bag(sensor_bag(tmp_path / 'b', seconds=0.1)) as bag, pytest.raises(
            ConfigError, match=r'start_offset 100 s is past the end of the bag \(0\.1\d+ s long\)'):
        play_fake(bag, clock_hz=0, start_offset=100.0)


def test_a_start_offset_after_the_topics_played_is_an_error(tmp_path):
    from ros_helpers import SCENARIO

    with Bag(sensor_bag(tmp_path / 'b', seconds=0.1)) as bag:
        config = ReplayConfig(bag='x', clock_hz=0, start_offset=0.05).validate()
        with pytest.raises(ConfigError, match=r"nothing to play from start_offset 0.05 s on: "
                                              r"no message of \['/eva/scenario'\] after it"):
            Player(bag, config, [SCENARIO], lambda r: None)


def test_topics_without_messages_are_an_error(tmp_path):
    from ros_helpers import EVENTS, SCENARIO, string_msg, write_bag

    topics = {EVENTS: ('event_camera_msgs/msg/EventPacket', 'best_effort'),
              SCENARIO: ('std_msgs/msg/String', 'reliable')}
    path = write_bag(tmp_path / 'b', topics, [(SCENARIO, T0, string_msg('only'))])
    with Bag(path) as bag:
        config = ReplayConfig(bag='x', clock_hz=0).validate()
        with pytest.raises(ConfigError, match=r"nothing to play: \['/event_camera/events'\] "
                                              r'holds no messages'):
            Player(bag, config, [EVENTS], lambda r: None)


def test_wait_topics_default_to_the_sensor_topics_played():
    from eva_ros.runtime.player import wait_topics

    played = ['/camera/image_raw', '/eva/scenario', '/event_camera/events']
    assert wait_topics(ReplayConfig(bag='b'), played) == (
        ['/event_camera/events', '/camera/image_raw'], [])
    assert wait_topics(ReplayConfig(bag='b'), ['/eva/scenario']) == ([], [])
    assert wait_topics(ReplayConfig(bag='b', wait=False), played) == ([], [])
    given = ReplayConfig(bag='b', wait_for=('/eva/scenario', '/clock', '/typo'))
    assert wait_topics(given, played) == (['/eva/scenario', '/clock'], ['/typo'])
    assert wait_topics(ReplayConfig(bag='b', wait_for=('/clock',), clock_hz=0), played) == (
        [], ['/clock'])
