"""The replayer node over real DDS: help, bad bags, recorded bytes, timing and QoS."""

from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest
from ros_helpers import BAG_T0, EVENTS, IMAGES, PY, ROOT, probe, sensor_bag, spawn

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
    to three 2 s attempts; each attempt's figures are printed. When the machine itself
    could not sleep 1 ms within 1 ms (p99 of a process sleeping beside each attempt)
    and every attempt failed, the test is skipped, saying so, rather than failed.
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
    for attempt in range(3):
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
        pytest.skip(f'machine too busy for a 2 ms timing test: 1 ms sleeps overshot by {busy} '
                    f'ms p99 meanwhile (interval error p99 per attempt: {figures} ms)')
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
        probe.wait(lambda: probe.subs[EVENTS].get_publisher_count() == 0, 10, 'replayer gone')
    assert waited[2] > 2.0 and waited[1] < 20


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
        t0 = time.monotonic()
        assert node.stop() == 0, node.stderr()
        assert time.monotonic() - t0 < 5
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
    t0 = time.monotonic()
    out = run_replayer(str(bag_path), '--no-wait')
    assert out.returncode == 0 and 'subscriber' not in out.stderr
    assert waited > 1.5 and time.monotonic() - t0 < waited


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
