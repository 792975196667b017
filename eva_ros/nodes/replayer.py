"""The ``replayer`` node: plays a ROS 2 bag the way ``ros2 bag play`` does.

Each recorded message goes out as its recorded serialized bytes, on its recorded
topic, with the recorded QoS (best_effort stays best_effort), at its recorded receive
time divided by ``rate``; ``/clock`` is ticked at ``clock_hz`` for ``use_sim_time``
nodes. The schedule itself lives in :mod:`eva_ros.runtime.player` (no rclpy there).

    replayer BAG [--rate R] [--loop] [--start-offset S] [--topics T ...] [--exclude T ...]
                 [--clock-hz HZ] [--start-paused] [--wait-for T ...] [--ros-args ...]

Command-line options set the ROS parameters of the same names (and win over
``--ros-args -p``). Services ``~/pause`` and ``~/resume`` (std_srvs/Trigger) control
playback. On exit it prints one summary line on stdout.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import threading
import time
from dataclasses import fields

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from eva_ros.bag.reader import Bag, Record, TopicQos, select_topics
from eva_ros.errors import BagError, ConfigError, EvaError, user_error
from eva_ros.nodes.dds import use_large_shm_segments
from eva_ros.runtime.player import Player, ReplayConfig

CLOCK_TOPIC = '/clock'

SETTLE_S = 0.3
"""Seconds played late after ``--wait-for`` is satisfied (see main)."""


def build_parser() -> argparse.ArgumentParser:
    """The command line; every option maps to the ROS parameter named in its help."""
    p = argparse.ArgumentParser(
        prog='replayer',
        description='Play a ROS 2 bag (mcap or sqlite3) as recorded: serialized bytes, recorded '
        'QoS, recorded timing scaled by --rate, /clock for use_sim_time. ROS parameters of the '
        'same names work too (--ros-args -p rate:=2.0); options given here win.',
        epilog='services: ~/pause, ~/resume (std_srvs/Trigger). Exit codes: 0 done or '
        'interrupted, 2 bad bag, parameter or usage.')
    p.add_argument('bag', nargs='?', default=None, help='bag folder, or a .mcap/.db3 file '
                   '(parameter bag)')
    p.add_argument('--rate', type=float, default=None, help='playback speed factor, '
                   '0.001-1000 (default 1.0)')
    p.add_argument('--loop', action='store_true', default=None,
                   help='play again from the start when done; time jumps back')
    p.add_argument('--start-offset', type=float, default=None, metavar='S',
                   help='skip the first S seconds of the bag (default 0)')
    p.add_argument('--topics', nargs='+', default=None, metavar='T',
                   help='play only these topics (names or patterns like /vicon/*)')
    p.add_argument('--exclude', nargs='+', default=None, metavar='T',
                   help='do not play these topics (names or patterns)')
    p.add_argument('--clock-hz', type=float, default=None, metavar='HZ',
                   help='publish /clock at HZ (wall time); 0 = no /clock (default 1000)')
    p.add_argument('--start-paused', action='store_true', default=None,
                   help='start paused; call ~/resume to play')
    p.add_argument('--late-ms', type=float, default=None, metavar='MS',
                   help='count a message as late when published MS after its due time '
                   '(default 1)')
    p.add_argument('--wait-for', nargs='+', default=None, metavar='T',
                   help='before playing, wait until each of these topics has a subscriber '
                   f'(then {SETTLE_S:g} s more, for the subscriber to match this publisher)')
    p.add_argument('--wait-count', type=int, default=None, metavar='N',
                   help='subscribers each --wait-for topic needs (default 1; e.g. 2 when a '
                   'monitor subscribes besides the node under test)')
    p.add_argument('--wait-timeout', type=float, default=None, metavar='S',
                   help='give up waiting for subscribers after S seconds and play (default 10)')
    p.add_argument('--spin-us', type=float, default=None, metavar='US',
                   help='busy-wait the last US microseconds before each message instead of '
                   'sleeping (timer wake-up jitter), 0-5000 (default 200)')
    return p


# argparse dest -> parameter name (the same, with dashes as underscores)
_PARAMS = [f.name for f in fields(ReplayConfig)]


def overrides_from_args(ns: argparse.Namespace) -> dict:
    """The parameters the command line sets (only those given)."""
    out = {}
    for name in _PARAMS:
        value = getattr(ns, name, None)
        if value is None:
            continue
        out[name] = list(value) if isinstance(value, list) else value
    return out


def message_class(msgtype: str):
    """Return the rclpy class of ``pkg/msg/Name``; raise ImportError/AttributeError if absent."""
    parts = msgtype.split('/')
    if len(parts) == 2:  # 'pkg/Name' as some old bags write it
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3:
        raise ImportError(f'malformed type name {msgtype!r}')
    module = importlib.import_module(f'{parts[0]}.{parts[1]}')
    return getattr(module, parts[2])


def qos_profile(q: TopicQos) -> QoSProfile:
    """The rclpy profile for a topic's playback QoS (always keep_last)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=q.depth,
        reliability=(ReliabilityPolicy.BEST_EFFORT if q.best_effort
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if q.durability == 'transient_local'
                    else DurabilityPolicy.VOLATILE))


def frange(lo, hi):
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


class ReplayerNode(Node):
    """Plays one bag; the schedule runs in a thread, services on the executor."""

    def __init__(self, overrides: dict):
        super().__init__('replayer', parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        d = ParameterDescriptor
        self.declare_parameter('bag', '', d(description='bag folder or .mcap/.db3 file',
                                            read_only=True))
        self.declare_parameter('rate', 1.0, d(description='playback speed factor',
                                              floating_point_range=frange(0.001, 1000),
                                              read_only=True))
        self.declare_parameter('loop', False, d(description='play again when done',
                                                read_only=True))
        self.declare_parameter('start_offset', 0.0, d(
            description='bag seconds skipped at the start', read_only=True,
            floating_point_range=frange(0, 1e9)))
        self.declare_parameter('topics', Parameter.Type.STRING_ARRAY, d(
            description='topics to play (names or patterns); empty = all', read_only=True))
        self.declare_parameter('exclude', Parameter.Type.STRING_ARRAY, d(
            description='topics not to play (names or patterns)', read_only=True))
        self.declare_parameter('clock_hz', 1000.0, d(
            description='/clock publish rate in wall Hz; 0 = off', read_only=True,
            floating_point_range=frange(0, 10000)))
        self.declare_parameter('start_paused', False, d(
            description='start paused (call ~/resume)', read_only=True))
        self.declare_parameter('late_ms', 1.0, d(
            description='lateness (ms) above which a message counts as late',
            read_only=True, floating_point_range=frange(0.001, 1e6)))
        self.declare_parameter('wait_for', Parameter.Type.STRING_ARRAY, d(
            description='topics that need a subscriber before playing', read_only=True))
        self.declare_parameter('wait_count', 1, d(
            description='subscribers each wait_for topic needs', read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=1000, step=1)]))
        self.declare_parameter('wait_timeout', 10.0, d(
            description='seconds to wait for those subscribers', read_only=True,
            floating_point_range=frange(0, 3600)))
        self.declare_parameter('spin_us', 200.0, d(
            description='busy-wait (us) before each message instead of sleeping',
            read_only=True, floating_point_range=frange(0, 5000)))
        value = self._param
        self.config = ReplayConfig(
            bag=value('bag'), rate=value('rate'), loop=value('loop'),
            start_offset=value('start_offset'), topics=tuple(value('topics') or ()),
            exclude=tuple(value('exclude') or ()), clock_hz=value('clock_hz'),
            start_paused=value('start_paused'), late_ms=value('late_ms'),
            wait_for=tuple(value('wait_for') or ()), wait_count=value('wait_count'),
            wait_timeout=value('wait_timeout'),
            spin_us=value('spin_us'),
        ).validate()

        self.bag = Bag(self.config.bag)
        try:
            self._setup_playback()
        except BaseException:
            self.bag.close()
            raise

    def _setup_playback(self) -> None:
        """Publishers for the playable topics (the others reported), /clock, services."""
        exclude = list(self.config.exclude)
        if self.config.clock_hz > 0 and CLOCK_TOPIC in self.bag.topics:
            exclude.append(CLOCK_TOPIC)  # we publish our own /clock
        wanted = select_topics(list(self.bag.topics), self.config.topics, exclude)
        self._pubs = {}
        skipped = {}
        for name in wanted:
            info = self.bag.topics[name]
            try:
                cls = message_class(info.msgtype)
            except (ImportError, AttributeError) as exc:
                skipped[name] = f'message type {info.msgtype!r} not installed ({exc})'
                self.get_logger().warning(f'skipping {name}: {skipped[name]}')
                continue
            if info.qos.note:
                self.get_logger().info(f'{name}: {info.qos.note}')
            self._pubs[name] = self.create_publisher(cls, name, qos_profile(info.qos))
        if not self._pubs:
            raise ConfigError(f'nothing to play from {self.config.bag!r}: topics '
                              f'{wanted!r}, skipped {sorted(skipped)!r}')
        self._clock_pub = None
        self._clock_msg = Clock()
        if self.config.clock_hz > 0:
            self._clock_pub = self.create_publisher(
                Clock, CLOCK_TOPIC, QoSProfile(depth=1,
                                               reliability=ReliabilityPolicy.BEST_EFFORT))
        self.player = Player(self.bag, self.config, list(self._pubs), self._publish,
                             self._publish_clock if self._clock_pub else None)
        self.player.stats.skipped.update(skipped)
        self.create_service(Trigger, '~/pause', self._on_pause)
        self.create_service(Trigger, '~/resume', self._on_resume)
        listing = ', '.join(f'{n} ({self.bag.topics[n].qos.reliability})'
                            for n in self._pubs)
        self.get_logger().info(
            f'playing {self.config.bag} ({self.bag.storage}, '
            f'{(self.bag.end_ns - self.bag.start_ns) / 1e9:.3f} s) at rate '
            f'{self.config.rate:g}: {listing}')

    def _param(self, name):
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:  # an array parameter left unset
            return None

    def _publish(self, record: Record) -> None:
        self._pubs[record.topic].publish(record.data)

    def _publish_clock(self, bag_ns: int) -> None:
        msg = self._clock_msg
        msg.clock.sec, msg.clock.nanosec = divmod(bag_ns, 1_000_000_000)
        self._clock_pub.publish(msg)

    def _on_pause(self, _request, response):
        response.success = self.player.pause()
        response.message = 'paused' if response.success else 'already paused'
        return response

    def _on_resume(self, _request, response):
        response.success = self.player.resume()
        response.message = 'resumed' if response.success else 'not paused'
        return response

    def missing_subscribers(self) -> list[str]:
        """The ``wait_for`` topics that have fewer than ``wait_count`` subscribers yet."""
        out = []
        for topic in self.config.wait_for:
            pub = self._pubs.get(topic) or (self._clock_pub if topic == CLOCK_TOPIC else None)
            if pub is None or pub.get_subscription_count() < self.config.wait_count:
                out.append(topic)
        return out

    def destroy_node(self):
        if hasattr(self, 'player'):
            self.player.stop()
        if hasattr(self, 'bag'):
            self.bag.close()
        return super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """Console script ``replayer``; returns the exit code."""
    argv = sys.argv if argv is None else ['replayer', *argv]
    ns = build_parser().parse_args(remove_ros_args(argv)[1:])
    overrides = overrides_from_args(ns)

    use_large_shm_segments()  # camera frames through shared memory, not UDP fragments
    rclpy.init(args=argv)
    node = None
    thread = None
    code = 0
    try:
        node = ReplayerNode(overrides)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + node.config.wait_timeout
        while (missing := node.missing_subscribers()) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        if missing:
            node.get_logger().warning(f'fewer than {node.config.wait_count} subscriber(s) on '
                                      f'{missing} after {node.config.wait_timeout:g} s; '
                                      'playing anyway')
        elif node.config.wait_for:
            # Discovery is two-sided: this writer seeing the reader does not mean the
            # reader has matched this writer yet, and a best_effort reader drops what
            # comes before that (the bag's first packets). Give it a moment.
            settle = time.monotonic() + SETTLE_S
            while time.monotonic() < settle:
                executor.spin_once(timeout_sec=0.02)
        thread = threading.Thread(target=node.player.run, name='replayer-player', daemon=True)
        thread.start()
        while thread.is_alive():
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # Ctrl-C / SIGTERM: rclpy's handler shut the context down while the executor
        # was building its wait set; anything else is a real error
        if rclpy.ok():
            raise
    except (BagError, ConfigError, EvaError, ParameterException) as exc:
        code = user_error('replayer: error', exc)
    finally:
        if node is not None:
            if hasattr(node, 'player'):
                node.player.stop()
                if thread is not None:
                    thread.join(timeout=2.0)
                print(node.player.stats.summary(node.config.rate, node.config.late_ms),
                      flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
