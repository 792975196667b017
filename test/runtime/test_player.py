"""The replayer's schedule without ROS: configuration, the playback clock, the player."""

from __future__ import annotations

import threading
import time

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


def test_player_pause_holds_the_clock_and_resume_continues(tmp_path):
    with Bag(sensor_bag(tmp_path / 'b', seconds=0.1)) as bag:
        config = ReplayConfig(bag='x', start_paused=True, clock_hz=100).validate()
        got, clock = [], []
        player = Player(bag, config, list(bag.topics), got.append, clock.append)
        thread = threading.Thread(target=player.run)
        thread.start()
        time.sleep(0.05)
        assert got == [] and set(clock) == {T0}  # paused: /clock ticks at the start time
        assert player.resume() and not player.resume()
        thread.join(timeout=5)
    assert len(got) == sum(i.count for i in bag.topics.values())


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
