"""The replayer node over real DDS: help, bad bags, recorded bytes, timing and QoS."""

from __future__ import annotations

import os
import subprocess
import time

import numpy as np
import pytest
from ros_helpers import (
    BAG_T0,
    BAG_TOPICS,
    EVENTS,
    IMAGES,
    PY,
    ROOT,
    probe,
    sensor_bag,
    spawn,
    write_bag,
)

from eva_ros.bag.reader import Bag

__all__ = ['probe', 'spawn']  # fixtures used by the tests below

T0 = BAG_T0


def test_help_is_fast_and_needs_no_ros_graph():
    start = time.monotonic()
    out = subprocess.run([PY, '-m', 'eva_ros.nodes.replayer', '--help'], capture_output=True,
                         text=True, timeout=30, cwd=ROOT)
    assert out.returncode == 0 and '--rate' in out.stdout and '--loop' in out.stdout
    assert time.monotonic() - start < 5


def test_bad_bag_is_a_one_line_error_exit_2(tmp_path):
    out = subprocess.run([PY, '-m', 'eva_ros.nodes.replayer', str(tmp_path / 'nope')],
                         capture_output=True, text=True, timeout=30, cwd=ROOT)
    assert out.returncode == 2
    assert 'replayer: error: bag' in out.stderr and 'does not exist' in out.stderr
    assert 'Traceback' not in out.stderr


def _sensor_qos():
    """best_effort like the driver, but deep: the probe must not be what drops."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)


def test_replays_recorded_bytes_with_recorded_timing_and_qos(tmp_path, spawn, probe):
    """Rate 1.0: inter-message intervals at the receiver match the recorded ones within
    2 ms p99; bytes are the recorded ones; best_effort stays best_effort.

    This VM is sometimes descheduled by its host for 10-100 ms (a bare busy loop sees
    such gaps; ``time.sleep(0.001)`` overshoots by > 2 ms in 1-2 % of calls at times):
    no user-space player can hide that. So the absolute error (receive minus recorded
    time, less the median) is printed, not asserted, and the interval criterion gets up
    to three 2 s attempts (six in CI); each attempt's figures are printed. When the machine itself
    could not sleep 1 ms within 1 ms (p99 of a process sleeping beside each attempt)
    and every attempt failed, the test is skipped, saying so, rather than failed; but not
    in CI (CI set, as .ci/run is run): there a figure that could not be checked fails.
    """
    from event_camera_msgs.msg import EventPacket
    from rclpy.qos import ReliabilityPolicy
    from sensor_msgs.msg import Image
    from std_srvs.srv import Trigger

    bag_path = sensor_bag(tmp_path / 'b', seconds=2.0)
    with Bag(bag_path) as bag:
        recorded = list(bag.records([EVENTS]))
    by_bytes = {r.data: r.timestamp for r in recorded}
    probe.subscribe(EVENTS, EventPacket, _sensor_qos(), raw=True)
    probe.subscribe(IMAGES, Image, _sensor_qos(), raw=True)
    figures, busy = [], []
    # in CI (CI set) a figure that could not be checked fails: there it has six tries
    for attempt in range(6 if os.environ.get('CI') else 3):
        jitter = JitterProbe()
        with probe.lock:
            probe.received[EVENTS].clear()
        node = spawn('eva_ros.nodes.replayer', str(bag_path), '--start-paused', '--wait-for',
                     EVENTS, IMAGES, name=f'replayer{attempt}')
        probe.wait_for_publisher(EVENTS)
        probe.wait_for_publisher(IMAGES)
        info = probe.node.get_publishers_info_by_topic(EVENTS)
        assert info[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert probe.call(Trigger, '/replayer/resume').success
        assert node.wait(timeout=30) == 0
        busy.append(jitter.stop())
        summary = node.stdout().strip().splitlines()[-1]
        assert summary.startswith(f'replayed {len(recorded) + 1 + 100} messages on 3 topics')
        got = probe.messages(EVENTS)
        assert len(got) >= 0.99 * len(recorded)  # best effort on loopback: (almost) all
        assert all(data in by_bytes for _, data in got)  # the recorded bytes, untouched
        recv = np.array([t for t, _ in got], dtype=np.float64)
        sent = np.array([by_bytes[data] for _, data in got], dtype=np.float64)
        interval_err = np.abs(np.diff(recv) - np.diff(sent)) / 1e6
        abs_err = np.abs(recv - sent - np.median(recv - sent)) / 1e6
        p99 = float(np.percentile(interval_err, 99))
        figures.append(p99)
        print(f'replay timing at rate 1.0, attempt {attempt + 1}, {len(got)} packets: interval '
              f'error p50 {np.median(interval_err):.3f} ms, p99 {p99:.3f} ms; absolute error '
              f'p50 {np.median(abs_err):.3f} ms, p99 {np.percentile(abs_err, 99):.3f} ms, max '
              f'{abs_err.max():.1f} ms; {summary}')
        probe.wait(lambda: probe.subs[EVENTS].get_publisher_count() == 0, 10, 'replayer gone')
        if p99 < 2.0:
            break
    if min(figures) >= 2.0 and min(busy) > 1.0:
        why = (f'machine too busy for a 2 ms timing test: 1 ms sleeps overshot by {busy} ms '
               f'p99 meanwhile (interval error p99 per attempt: {figures} ms)')
        if os.environ.get('CI'):  # CI must not go green on a figure it did not check
            pytest.fail(f'{why}; skipped outside CI only')
        pytest.skip(why)
    assert min(figures) < 2.0, (f'interval error p99 per attempt (ms): {figures}; machine sleep '
                                f'jitter p99 {busy} ms')


def test_wait_for_counts_subscribers(tmp_path, spawn, probe):
    # One subscriber (this probe) on the events topic: --wait-count 2 keeps the replayer
    # waiting (a monitor's subscription is not the node under test's), then it says so
    # and plays anyway; --wait-count 1 plays once it has matched (discovery can take
    # ~3.5 s here, hence the longer timeout of that run).
    from event_camera_msgs.msg import EventPacket

    bag_path = sensor_bag(tmp_path / 'b', seconds=0.2)
    probe.subscribe(EVENTS, EventPacket, _sensor_qos(), raw=True)
    waited = {}
    for count, timeout in ((2, 2), (1, 20)):
        t0 = time.monotonic()
        node = spawn('eva_ros.nodes.replayer', str(bag_path), '--wait-for', EVENTS,
                     '--wait-count', str(count), '--wait-timeout', str(timeout),
                     name=f'replayer{count}')
        assert node.wait(timeout=60) == 0
        waited[count] = time.monotonic() - t0
        warned = "fewer than 2 subscriber(s) on ['/event_camera/events'] after 2 s" in node.stderr()
        assert warned == (count == 2), node.stderr()
        matched = "['/event_camera/events'] matched 1 subscriber(s) after " in node.stderr()
        assert matched == (count == 1), node.stderr()
        probe.wait(lambda: probe.subs[EVENTS].get_publisher_count() == 0, 10, 'replayer gone')
    assert waited[2] > 2.0  # it did wait out its timeout (a bound a busy machine keeps)


class JitterProbe:
    """A process that sleeps 1 ms in a loop while a timing test runs; :meth:`stop` gives
    the p99 overshoot (ms): the floor of any user-space player's timing on this machine
    at that moment (other work, host steal)."""

    CODE = ('import select, sys, time\n'
            'over = []\n'
            'while not sys.stdin.closed and len(over) < 20000:\n'
            '    t = time.monotonic_ns(); time.sleep(0.001)\n'
            '    over.append((time.monotonic_ns() - t) / 1e6 - 1.0)\n'
            '    if len(over) % 100 == 0 and select.select([sys.stdin], [], [], 0)[0]:\n'
            '        break\n'
            'over.sort(); print(over[int(0.99 * (len(over) - 1))])\n')

    def __init__(self):
        self.proc = subprocess.Popen([PY, '-c', self.CODE], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)

    def stop(self) -> float:
        out, _ = self.proc.communicate('stop\n', timeout=30)
        return round(float(out.strip()), 3)


# -- failures and no-ops: one line, the right exit code ------------------------------------
def run_replayer(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([PY, '-m', 'eva_ros.nodes.replayer', *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def errors(stderr: str) -> list[str]:
    """The lines of stderr that are not ROS log lines."""
    return [line for line in stderr.splitlines() if not line.startswith(('[INFO]', '[WARN]'))]


def test_a_bag_that_breaks_while_playing_exits_1_saying_where_and_how_much(tmp_path):
    from corrupt_helpers import break_message, chunked_bag

    bag_path = chunked_bag(tmp_path / 'b')
    break_message(next(bag_path.glob('*.mcap')), 200, 'overflow')
    out = run_replayer(str(bag_path), '--rate', '50', '--no-wait')
    assert out.returncode == 1, out.stderr
    (line,) = errors(out.stderr)
    assert line.startswith(f"replayer: error: cannot read bag '{bag_path}' at message index 128 "
                           '(of 301): OverflowError: ')
    summary = out.stdout.strip().splitlines()[-1]
    assert summary.startswith('replayed 128 messages on 2 topics')
    assert summary.endswith('then a read error: 173 of the 301 messages not played')


def test_metadata_that_is_not_utf8_exits_2_in_one_line(tmp_path):
    bag_path = sensor_bag(tmp_path / 'b', seconds=0.05)
    with (bag_path / 'metadata.yaml').open('ab') as out:
        out.write(b'# \xff\n')
    out = run_replayer(str(bag_path))
    assert out.returncode == 2
    assert errors(out.stderr) == [f"replayer: error: cannot read bag '{bag_path}': "
                                  'metadata.yaml is not UTF-8 text '
                                  f'(byte 0xff at offset {out.stderr.split("offset ")[1][:-2]})']
    assert 'Traceback' not in out.stderr


@pytest.mark.parametrize(('args', 'message'), [
    (['--start-offset', '100'], 'start_offset 100 s is past the end of the bag (0.2'),
    (['--exclude', '*'], "nothing to play from '"),
    (['--topics', '/eva/scenario', '--start-offset', '0.1'],
     "nothing to play from start_offset 0.1 s on: no message of ['/eva/scenario'] after it"),
])
def test_options_that_play_nothing_exit_2_naming_the_value(tmp_path, args, message):
    bag_path = sensor_bag(tmp_path / 'b', seconds=0.2)
    out = run_replayer(str(bag_path), *args)
    assert out.returncode == 2, out.stderr
    (line,) = errors(out.stderr)
    assert line.startswith('replayer: error: ') and message in line, line


def test_ctrl_c_while_looping_or_waiting_is_a_clean_exit(tmp_path, spawn):
    """SIGINT at any moment: exit 0, a summary, no traceback (the player thread stops
    before the ROS context goes, so it never publishes on a dead context)."""
    bag_path = sensor_bag(tmp_path / 'b', seconds=0.2)
    rng = np.random.default_rng(9)
    for k, extra in enumerate([['--no-wait']] * 4 + [[]]):  # the last one while waiting
        node = spawn('eva_ros.nodes.replayer', str(bag_path), '--loop', '--rate', '50', *extra,
                     name=f'replayer{k}')
        end = time.monotonic() + 30
        while 'playing ' not in node.stderr():
            assert node.running() and time.monotonic() < end, node.stderr()
            time.sleep(0.02)
        time.sleep(float(rng.uniform(0.05, 0.6)))  # the moment is the point of the test
        assert node.stop(timeout=5) == 0, node.stderr()  # killed (-9) if not gone in 5 s
        assert 'Traceback' not in node.stderr() and 'RCLError' not in node.stderr()
        assert node.stdout().strip().splitlines()[-1].startswith('replayed ')


def test_a_short_bag_is_not_lost_to_discovery(tmp_path, spawn, probe):
    """By default the replayer waits (up to wait_timeout, 10 s) for a subscriber on each
    sensor topic, and a moment more for it to match, so a subscriber that was there
    first gets it all (discovery here takes up to ~3.5 s: a missed initial announcement
    waits for the next periodic one)."""
    from event_camera_msgs.msg import EventPacket
    from sensor_msgs.msg import Image

    bag_path = sensor_bag(tmp_path / 'b', seconds=0.2)
    with Bag(bag_path) as bag:
        n = {t: bag.topics[t].count for t in (EVENTS, IMAGES)}
    probe.subscribe(EVENTS, EventPacket, _sensor_qos(), raw=True)
    probe.subscribe(IMAGES, Image, _sensor_qos(), raw=True)
    node = spawn('eva_ros.nodes.replayer', str(bag_path), name='replayer')
    assert node.wait(timeout=30) == 0, node.stderr()
    for topic, count in n.items():
        probe.wait_for_count(topic, count, timeout=5)
    assert 'playing anyway' not in node.stderr()  # it waited, and they matched in time


def test_the_default_wait_gives_up_saying_so_and_no_wait_plays_at_once(tmp_path):
    bag_path = sensor_bag(tmp_path / 'b', seconds=0.05)
    t0 = time.monotonic()
    out = run_replayer(str(bag_path), '--wait-timeout', '1.5')
    waited = time.monotonic() - t0
    assert out.returncode == 0
    assert ("fewer than 1 subscriber(s) on ['/event_camera/events', '/camera/image_raw'] after "
            '1.5 s; playing anyway (--no-wait plays at once)') in out.stderr
    assert waited > 1.5  # it did wait (a bound a busy machine keeps)
    out = run_replayer(str(bag_path), '--no-wait')
    assert out.returncode == 0 and 'subscriber' not in out.stderr  # neither waited nor matched


@pytest.mark.parametrize('kind', ['single_file', 'empty_storage_identifier'])
def test_plays_a_single_mcap_and_a_bag_without_storage_identifier(tmp_path, kind):
    """What inspect, dataset and render open (test/bag/test_one_opener.py), the replayer
    plays: a lone .mcap file, and a folder whose metadata leaves storage_identifier empty
    (as the ROS event camera tools' recordings do)."""
    from ruamel.yaml import YAML

    bag_path = sensor_bag(tmp_path / 'b', seconds=0.05)
    with Bag(bag_path) as bag:
        n = bag.message_count
    if kind == 'single_file':
        target = next(bag_path.glob('*.mcap'))
    else:
        yaml = YAML(typ='safe')
        meta = yaml.load((bag_path / 'metadata.yaml').read_text())
        meta['rosbag2_bagfile_information']['storage_identifier'] = ''
        with (bag_path / 'metadata.yaml').open('w') as out:
            yaml.dump(meta, out)
        target = bag_path
    out = run_replayer(str(target), '--rate', '10', '--no-wait')
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1].startswith(f'replayed {n} messages on 3 topics')


def clock_ns(msg) -> int:
    return msg.clock.sec * 10**9 + msg.clock.nanosec


def test_plays_at_rate_5_skips_unknown_types_and_ticks_clock_at_1khz(tmp_path, spawn, probe):
    """Rate 5: the play takes 1/5 of the recorded time (achieved rate and the typical
    interval, both robust to a host stall); a topic whose type is not installed is
    reported and skipped; /clock ticks at 1 kHz of wall time (5 ms of bag time per
    tick at rate 5), in order, never past the bag's last message."""
    from event_camera_msgs.msg import EventPacket
    from rclpy.serialization import deserialize_message
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    from rosgraph_msgs.msg import Clock

    from eva_ros.bag.types import EVENT_PACKET, EVENT_PACKET_MSG

    store = get_typestore(Stores.ROS2_JAZZY)  # a private store: the shared one stays as is
    store.register(get_types_from_msg(EVENT_PACKET_MSG, EVENT_PACKET))
    store.register(get_types_from_msg('int32 value\n', 'eva_absent_msgs/msg/Thing'))
    thing = store.types['eva_absent_msgs/msg/Thing']
    with Bag(sensor_bag(tmp_path / 'base', seconds=1.0)) as bag:
        msgs = [(r.topic, r.timestamp, store.deserialize_cdr(r.data, r.msgtype))
                for r in bag.records()]
    topics = dict(BAG_TOPICS, **{'/thing': ('eva_absent_msgs/msg/Thing', 'reliable')})
    msgs.append(('/thing', T0 + 1000, thing(value=1)))
    msgs.sort(key=lambda m: m[1])
    bag_path = write_bag(tmp_path / 'b', topics, msgs, store=store)
    with Bag(bag_path) as bag:
        sent = {r.data: r.timestamp for r in bag.records([EVENTS])}
        end_ns = bag.end_ns
    probe.subscribe(EVENTS, EventPacket, _sensor_qos(), raw=True)
    probe.subscribe('/clock', Clock, _sensor_qos(), raw=True)  # (bytes: a light callback)
    node = spawn('eva_ros.nodes.replayer', str(bag_path), '--rate', '5', '--wait-for', EVENTS,
                 '/clock', name='replayer')
    assert node.wait(timeout=30) == 0, node.stderr()
    got = probe.messages(EVENTS)
    assert len(got) > 0.95 * len(sent)
    # the wall time of the whole play as received, and as the replayer measured it: 1/5
    # of the recorded time (the receive side only ever stretches it: a probe that falls
    # behind 6 kHz of messages takes the last ones late, in bursts)
    span = (got[-1][0] - got[0][0]) / (sent[got[-1][1]] - sent[got[0][1]])
    summary = node.stdout().strip().splitlines()[-1]
    achieved = float(summary.split('achieved ')[1].split('x')[0])
    print(f'rate 5: wall/bag span {span:.3f}; {summary}')
    assert 0.1 < span < 0.5 and 4.0 < achieved < 5.1
    assert "skipping /thing: message type 'eva_absent_msgs/msg/Thing' not installed" \
        in node.stderr()
    assert 'on 3 topics' in summary and "skipped ['/thing']" in summary and 'rate 5' in summary
    # /clock over the play
    clock = [clock_ns(deserialize_message(m, Clock)) for _, m in probe.messages('/clock')]
    values = np.array([c for c in clock if c > T0])  # from the start of the play on
    steps = np.diff(values)
    wall_ms = (values[-1] - values[0]) / 5e6  # the bag time it covered, in wall ms
    print(f'/clock: {len(values)} ticks over {wall_ms:.1f} ms of play, median step '
          f'{np.median(steps) / 1e6:.3f} ms of bag time')
    assert 0.5 * wall_ms < len(values) < 1.2 * wall_ms + 5  # ~1 per wall ms (best effort)
    assert 4e6 <= np.median(steps) <= 6e6  # 1 ms of wall at rate 5
    assert np.all(steps >= 0) and min(clock) >= T0
    assert max(clock) <= end_ns  # never ahead of the last message


def test_pause_service_holds_playback_and_the_clock(tmp_path, spawn, probe):
    """~/pause mid-play: no packet goes out while paused (seen over 100 /clock ticks,
    which go on, holding one bag time); a second ~/pause says so; ~/resume plays the
    rest."""
    from event_camera_msgs.msg import EventPacket
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger

    bag_path = sensor_bag(tmp_path / 'b', seconds=1.0)
    with Bag(bag_path) as bag:
        n_events = bag.topics[EVENTS].count
    probe.subscribe(EVENTS, EventPacket, _sensor_qos(), raw=True)
    probe.subscribe('/clock', Clock, _sensor_qos())
    node = spawn('eva_ros.nodes.replayer', str(bag_path), '--wait-for', EVENTS, '/clock',
                 name='replayer')
    probe.wait_for_count(EVENTS, 100, timeout=30)
    answer = probe.call(Trigger, '/replayer/pause')
    assert (answer.success, answer.message) == (True, 'paused')
    answer = probe.call(Trigger, '/replayer/pause')
    assert (answer.success, answer.message) == (False, 'already paused')

    def ticks_after(n):
        k = len(probe.messages('/clock'))
        probe.wait_for_count('/clock', k + n, timeout=10)
        return len(probe.messages('/clock')), len(probe.messages(EVENTS))

    mark, held = ticks_after(100)  # what was in flight at the pause has arrived
    end, after = ticks_after(100)
    assert after == held < n_events, (held, after)  # nothing played meanwhile
    values = {clock_ns(m) for _, m in probe.messages('/clock')[mark:end]}
    assert len(values) == 1 and T0 < values.pop() < T0 + 10**9  # /clock holds the pause
    assert node.running()
    assert probe.call(Trigger, '/replayer/resume').success
    assert node.wait(timeout=30) == 0, node.stderr()
    assert len(probe.wait_for_count(EVENTS, int(0.99 * n_events), timeout=5)) > held


def test_an_error_in_the_player_thread_exits_1_in_one_line(tmp_path):
    """Not a bag error: a bug raised while playing (here injected at the 20th message)
    must not end in exit 0 nor in a traceback."""
    code = ('import sys\n'
            'from eva_ros.runtime import player\n'
            'emit = player.Player._emit\n'
            'def broken(self, record):\n'
            '    if self.stats.messages == 20:\n'
            "        raise RuntimeError('injected at message 20')\n"
            '    emit(self, record)\n'
            'player.Player._emit = broken\n'
            'from eva_ros.nodes.replayer import main\n'
            'sys.exit(main(sys.argv[1:]))\n')
    bag_path = sensor_bag(tmp_path / 'b', seconds=0.2)
    out = subprocess.run([PY, '-c', code, str(bag_path), '--no-wait', '--rate', '10'],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 1, out.stderr
    assert errors(out.stderr) == ['replayer: error: playback failed: RuntimeError: injected at '
                                  'message 20']
    assert out.stdout.strip().splitlines()[-1].startswith('replayed 20 messages on 3 topics')
