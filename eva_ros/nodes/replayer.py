"""The ``replayer`` node: plays a ROS 2 bag the way ``ros2 bag play`` does.

Each recorded message goes out as its recorded serialized bytes, on its recorded
topic, with the recorded QoS (best_effort stays best_effort), at its recorded receive
time divided by ``rate``; ``/clock`` is ticked at ``clock_hz`` for ``use_sim_time``
nodes. The schedule itself lives in :mod:`eva_ros.runtime.player` (no rclpy there).

The recorded topics are played relative to the node's namespace
(:func:`eva_ros.topics.in_namespace`): at the root they are the recorded names, and
``--ros-args -r __ns:=/drone1`` plays ``/event_camera/events`` on
``/drone1/event_camera/events``, so two replayers can feed two namespaced predictors;
``-r /event_camera/events:=/x`` remaps one topic. ``/clock`` stays global. The
``topics``, ``exclude`` and ``wait_for`` parameters name the recorded topics.

    replayer BAG [--rate R] [--loop] [--start-offset S] [--topics T ...] [--exclude T ...]
                 [--clock-hz HZ] [--start-paused] [--wait-for T ...] [--ros-args ...]

Command-line options set the ROS parameters of the same names (and win over
``--ros-args -p``). Services ``~/pause`` and ``~/resume`` (std_srvs/Trigger) control
playback. On exit it prints one summary line on stdout.

Before playing it waits, up to ``wait_timeout`` (10 s), for subscribers on the sensor
topics it plays (or the ``wait_for`` topics), so that a short bag is not over before a
subscriber has matched; ``--no-wait`` plays at once, as ``ros2 bag play`` does.

Ctrl-C (SIGINT) and SIGTERM only set a flag here (rclpy's own handlers, which shut the
context down at once, are not installed): the main loop then stops the player thread
and joins it before the node and the context go, so the thread never publishes on a
dead context. A bag that turns out unreadable while playing ends playback with one line
on stderr naming the bag and the message index, and exit code 1; so does any other error
raised in the player thread (one line naming it, exit code 1).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import rclpy
from rclpy._rclpy_pybind11 import RCLInvalidROSArgsError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from eva_ros.bag.reader import Bag, Record, TopicQos, select_topics
from eva_ros.errors import BagError, ConfigError, EvaError, user_error
from eva_ros.nodes.dds import use_large_shm_segments
from eva_ros.nodes.declare import declare_parameters, overrides, qos_profile
from eva_ros.runtime.params import Value, add_options, declarations, given_options
from eva_ros.runtime.player import Player, ReplayConfig, wait_topics
from eva_ros.topics import CLOCK, REPLAYER_NODE, Qos, in_namespace

PARAMS = declarations(ReplayConfig)
"""Every parameter: descriptor, option and validation come from these."""

SETTLE_S = 0.3
"""Seconds played late after the wait for subscribers is satisfied (see main)."""

JOIN_S = 5.0
"""How long the end of main waits for the player thread to stop."""


def build_parser() -> argparse.ArgumentParser:
    """The command line: the bag, then one option per parameter (``--clock-hz`` sets
    ``clock_hz``)."""
    p = argparse.ArgumentParser(
        prog='replayer',
        description='Play a ROS 2 bag (mcap or sqlite3) as recorded: serialized bytes, recorded '
        f'QoS, recorded timing scaled by --rate, {CLOCK.name} for use_sim_time. Before '
        'playing, it waits up to --wait-timeout for subscribers on the sensor topics it plays '
        '(or the --wait-for topics), so that a short bag is not lost to discovery; --no-wait '
        'plays at once, as ros2 bag play does. The recorded topics are played relative to '
        'the namespace (--ros-args -r __ns:=/drone1 plays /drone1/event_camera/events; '
        f'{CLOCK.name} stays global; -r remaps work). ROS parameters of the same names work '
        'too (--ros-args -p rate:=2.0); options given here win.',
        epilog='services: ~/pause, ~/resume (std_srvs/Trigger). Exit codes: 0 done or '
        'interrupted, 1 the bag could not be read to its end (one line naming the bag and the '
        'message index; the summary says how many messages were not played) or playback '
        'failed otherwise (one line), 2 bad bag, parameter or usage.')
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
        self.thread_error: BaseException | None = None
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
            self._pubs[name] = self.create_publisher(cls, in_namespace(name),
                                                     playback_profile(info.qos))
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
        listing = ', '.join(f'{pub.topic_name} ({self.bag.topics[n].qos.reliability})'
                            for n, pub in self._pubs.items())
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

    def missing_subscribers(self, topics: list[str]) -> list[str]:
        """The ``topics`` that have fewer than ``wait_count`` subscribers yet."""
        out = []
        for topic in topics:
            pub = self._pubs.get(topic) or (self._clock_pub if topic == CLOCK.name else None)
            if pub is None or pub.get_subscription_count() < self.config.wait_count:
                out.append(topic)
        return out

    def play(self) -> None:
        """The player thread: plays the bag; an exception is kept for main's exit code."""
        try:
            self.player.run()
        except BaseException as exc:  # exit 1 in main, one line: a bug must not exit 0
            self.thread_error = exc

    def destroy_node(self) -> None:
        if hasattr(self, 'player'):
            self.player.stop()
        if hasattr(self, 'bag'):
            self.bag.close()
        return super().destroy_node()


@contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT or SIGTERM while in the block (the previous handlers are
    restored after it). Only the main thread can take signals; elsewhere it is never set."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: list[str] | None = None) -> int:
    """Console script ``replayer``; returns the exit code."""
    argv = sys.argv if argv is None else ['replayer', *argv]
    try:
        ns = build_parser().parse_args(remove_ros_args(argv)[1:])
    except RCLInvalidROSArgsError as exc:  # e.g. a --params-file missing or not YAML
        # one line: rcl's message without the C source locations it appends
        return user_error('replayer: error', ConfigError(str(exc).split(', at /')[0]))

    use_large_shm_segments()  # camera frames through shared memory, not UDP fragments
    with stop_on_signals() as stop:
        # no rclpy signal handlers: they would shut the context down under the player
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        return _run(given_options(ns, PARAMS), stop)


def _run(given: dict, stop: threading.Event) -> int:
    node = None
    thread = None
    code = 0
    try:
        node = ReplayerNode(given)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        _wait_for_subscribers(node, executor, stop)
        if not stop.is_set():
            thread = threading.Thread(target=node.play, name='replayer-player', daemon=True)
            thread.start()
        while thread is not None and thread.is_alive() and not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (BagError, ConfigError, EvaError, ParameterException) as exc:
        code = user_error('replayer: error', exc)
    finally:
        if node is not None:
            if hasattr(node, 'player'):
                # stop and join the player before the publishers and the context go
                node.player.stop()
                if thread is not None:
                    thread.join(timeout=JOIN_S)
                stats = node.player.stats
                print(stats.summary(node.config.rate, node.config.late_ms), flush=True)
                if stats.error:
                    print(f'replayer: error: {stats.error}', file=sys.stderr, flush=True)
                    code = 1
            node.destroy_node()
        rclpy.try_shutdown()
    if node is not None and node.thread_error is not None:
        # a bug, not a user error: still one line (the summary above says how far it got)
        exc = node.thread_error
        print(f'replayer: error: playback failed: {type(exc).__name__}: {exc}',
              file=sys.stderr, flush=True)
        return 1
    return code


def _wait_for_subscribers(node: ReplayerNode, executor: SingleThreadedExecutor,
                          stop: threading.Event) -> None:
    """Serve the executor until the topics to wait for have their subscribers (then a
    moment more), ``wait_timeout`` passes, or a signal comes."""
    config = node.config
    topics, unpublished = wait_topics(config, list(node.player.topics))
    log = node.get_logger()
    if unpublished:
        log.warning(f'not waiting for subscribers on {unpublished}: this bag plays no such '
                    'topic')
    start = time.monotonic()
    deadline = start + config.wait_timeout
    missing = node.missing_subscribers(topics)
    while missing and time.monotonic() < deadline and not stop.is_set():
        executor.spin_once(timeout_sec=0.02)
        missing = node.missing_subscribers(topics)
    if stop.is_set():
        return
    if missing:
        log.warning(f'fewer than {config.wait_count} subscriber(s) on {missing} after '
                    f'{config.wait_timeout:g} s; playing anyway'
                    + ('' if config.wait_for else ' (--no-wait plays at once)'))
    elif topics:
        log.info(f'{topics} matched {config.wait_count} subscriber(s) after '
                 f'{time.monotonic() - start:.2f} s')
        # Discovery is two-sided: this writer seeing the reader does not mean the
        # reader has matched this writer yet, and a best_effort reader drops what
        # comes before that (the bag's first packets). Give it a moment.
        settle = time.monotonic() + SETTLE_S
        while time.monotonic() < settle and not stop.is_set():
            executor.spin_once(timeout_sec=0.02)


if __name__ == '__main__':
    sys.exit(main())
