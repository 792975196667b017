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

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from eva_ros.bag.reader import Bag, Record, TopicQos, select_topics
from eva_ros.errors import BagError, ConfigError, EvaError, user_error
from eva_ros.nodes.dds import use_large_shm_segments
from eva_ros.nodes.declare import declare_parameters, overrides, qos_profile
from eva_ros.runtime.params import Value, add_options, declarations, given_options
from eva_ros.runtime.player import Player, ReplayConfig
from eva_ros.topics import CLOCK, REPLAYER_NODE, Qos

PARAMS = declarations(ReplayConfig)
"""Every parameter: descriptor, option and validation come from these."""

SETTLE_S = 0.3
"""Seconds played late after ``--wait-for`` is satisfied (see main)."""


def build_parser() -> argparse.ArgumentParser:
    """The command line: the bag, then one option per parameter (``--clock-hz`` sets
    ``clock_hz``)."""
    p = argparse.ArgumentParser(
        prog='replayer',
        description='Play a ROS 2 bag (mcap or sqlite3) as recorded: serialized bytes, recorded '
        f'QoS, recorded timing scaled by --rate, {CLOCK.name} for use_sim_time. ROS parameters '
        'of the same names work too (--ros-args -p rate:=2.0); options given here win.',
        epilog='services: ~/pause, ~/resume (std_srvs/Trigger). Exit codes: 0 done or '
        'interrupted, 2 bad bag, parameter or usage.')
    add_options(p, PARAMS, positional=['bag'])
    return p


def message_class(msgtype: str) -> type:
    """Return the rclpy class of ``pkg/msg/Name``; raise ImportError/AttributeError if absent."""
    parts = msgtype.split('/')
    if len(parts) == 2:  # 'pkg/Name' as some old bags write it
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3:
        raise ImportError(f'malformed type name {msgtype!r}')
    module = importlib.import_module(f'{parts[0]}.{parts[1]}')
    return getattr(module, parts[2])


def playback_profile(q: TopicQos) -> QoSProfile:
    """The rclpy profile for a topic's playback QoS (always keep_last)."""
    return qos_profile(Qos(reliable=not q.best_effort,
                           transient_local=q.durability == 'transient_local', depth=q.depth))


class ReplayerNode(Node):
    """Plays one bag; the schedule runs in a thread, services on the executor."""

    def __init__(self, given: dict[str, Value]):
        super().__init__(REPLAYER_NODE, parameter_overrides=overrides(given))
        self.config = ReplayConfig(**declare_parameters(self, PARAMS)).validate()

        self.bag = Bag(self.config.bag)
        try:
            self._setup_playback()
        except BaseException:
            self.bag.close()
            raise

    def _setup_playback(self) -> None:
        """Publishers for the playable topics (the others reported), /clock, services."""
        exclude = list(self.config.exclude)
        if self.config.clock_hz > 0 and CLOCK.name in self.bag.topics:
            exclude.append(CLOCK.name)  # we publish our own /clock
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
            self._pubs[name] = self.create_publisher(cls, name, playback_profile(info.qos))
        if not self._pubs:
            raise ConfigError(f'nothing to play from {self.config.bag!r}: topics '
                              f'{wanted!r}, skipped {sorted(skipped)!r}')
        self._clock_pub = None
        self._clock_msg = Clock()
        if self.config.clock_hz > 0:
            self._clock_pub = self.create_publisher(Clock, CLOCK.name, qos_profile(CLOCK.qos))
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

    def _publish(self, record: Record) -> None:
        self._pubs[record.topic].publish(record.data)

    def _publish_clock(self, bag_ns: int) -> None:
        msg = self._clock_msg
        msg.clock.sec, msg.clock.nanosec = divmod(bag_ns, 1_000_000_000)
        assert self._clock_pub is not None  # the player ticks only when there is one
        self._clock_pub.publish(msg)

    def _on_pause(self, _request: Trigger.Request,
                  response: Trigger.Response) -> Trigger.Response:
        response.success = self.player.pause()
        response.message = 'paused' if response.success else 'already paused'
        return response

    def _on_resume(self, _request: Trigger.Request,
                   response: Trigger.Response) -> Trigger.Response:
        response.success = self.player.resume()
        response.message = 'resumed' if response.success else 'not paused'
        return response

    def missing_subscribers(self) -> list[str]:
        """The ``wait_for`` topics that have fewer than ``wait_count`` subscribers yet."""
        out = []
        for topic in self.config.wait_for:
            pub = self._pubs.get(topic) or (self._clock_pub if topic == CLOCK.name else None)
            if pub is None or pub.get_subscription_count() < self.config.wait_count:
                out.append(topic)
        return out

    def destroy_node(self) -> None:
        if hasattr(self, 'player'):
            self.player.stop()
        if hasattr(self, 'bag'):
            self.bag.close()
        return super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """Console script ``replayer``; returns the exit code."""
    argv = sys.argv if argv is None else ['replayer', *argv]
    ns = build_parser().parse_args(remove_ros_args(argv)[1:])

    use_large_shm_segments()  # camera frames through shared memory, not UDP fragments
    rclpy.init(args=argv)
    node = None
    thread = None
    code = 0
    try:
        node = ReplayerNode(given_options(ns, PARAMS))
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
