"""Helpers of the node tests: small bags, node processes, an in-process probe node.

Node tests run every node under test in its own process (real DDS on loopback, the
session's ROS_DOMAIN_ID from conftest.py) and observe them from a probe node that
lives in the test process with its own rclpy context. Waits are on matching
(publisher / subscriber counts), never on fixed sleeps.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


# -- bags -------------------------------------------------------------------------------
def qos(reliability: str = 'reliable', depth: int = 10):
    """A rosbags offered-QoS profile (keep_last, volatile) with the given reliability."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    rel = QosReliability.BEST_EFFORT if reliability == 'best_effort' else QosReliability.RELIABLE
    zero = QosTime(0, 0)
    forever = QosTime(2147483647, 4294967295)
    return Qos(QosHistory.KEEP_LAST, depth, rel, QosDurability.VOLATILE, forever, forever,
               QosLiveliness.AUTOMATIC, forever if depth else zero, False)


def write_bag(path: Path, topics: dict, messages, storage: str = 'mcap', version: int = 9,
              store=None):
    """Write a bag: ``topics`` = {name: (msgtype, reliability)}, ``messages`` =
    iterable of (topic, receive time ns, message object of ``store``, default
    eva_ros.bag.typestore())."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = store or _store()
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=version, storage_plugin=plugin) as writer:
        conns = {name: writer.add_connection(name, msgtype, typestore=store,
                                             offered_qos_profiles=[qos(rel)])
                 for name, (msgtype, rel) in topics.items()}
        for topic, stamp, msg in messages:
            writer.write(conns[topic], stamp, store.serialize_cdr(msg, topics[topic][0]))
    return path


def header(stamp_ns: int, frame_id: str = 'camera'):
    store = _store()
    time_cls = store.types['builtin_interfaces/msg/Time']
    header_cls = store.types['std_msgs/msg/Header']
    return header_cls(stamp=time_cls(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
                      frame_id=frame_id)


def _store():
    from eva_ros.bag import typestore

    return typestore()


def string_msg(text: str):
    return _store().types['std_msgs/msg/String'](data=text)


def event_packet(stamp_ns: int, seq: int, payload: bytes, encoding: str = 'evt3',
                 width: int = 320, height: int = 320):
    import numpy as np

    cls = _store().types['event_camera_msgs/msg/EventPacket']
    return cls(header=header(stamp_ns, 'event_camera'), height=height, width=width, seq=seq,
               time_base=0, encoding=encoding, is_bigendian=False,
               events=np.frombuffer(payload, dtype=np.uint8).copy())


def image_msg(stamp_ns: int, width: int = 16, height: int = 12, value: int = 0):
    import numpy as np

    cls = _store().types['sensor_msgs/msg/Image']
    data = np.full(width * height * 3, value, dtype=np.uint8)
    return cls(header=header(stamp_ns, 'rgb_camera'), height=height, width=width,
               encoding='rgb8', is_bigendian=0, step=width * 3, data=data)


# -- processes --------------------------------------------------------------------------
class NodeProcess:
    """A node run as ``python -m MODULE ARGS`` (own process, output in a log file)."""

    def __init__(self, module: str, args: list[str], log_dir: Path, name: str, env=None):
        self.name = name
        self.log_path = log_dir / f'{name}.log'
        self.out_path = log_dir / f'{name}.out'
        self._log = self.log_path.open('w')
        self._out = self.out_path.open('w')
        self.proc = subprocess.Popen([PY, '-m', module, *args], cwd=ROOT, stdout=self._out,
                                     stderr=self._log, env=env or os.environ.copy())

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig=signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig`` (Ctrl-C by default), wait, kill if it hangs; return the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._log.close()
        self._out.close()
        return self.proc.returncode

    def stdout(self) -> str:
        self._out.flush()
        return self.out_path.read_text()

    def stderr(self) -> str:
        self._log.flush()
        return self.log_path.read_text()


@pytest.fixture
def spawn(tmp_path):
    """Start node processes; every one is stopped (and killed if needed) at teardown."""
    started: list[NodeProcess] = []

    def start(module: str, *args: str, name: str | None = None, env=None) -> NodeProcess:
        proc = NodeProcess(module, list(args), tmp_path, name or f'p{len(started)}', env)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.stop()


# -- probe ------------------------------------------------------------------------------
class Probe:
    """A node in the test process (own context, own executor thread) that records what
    it receives: (topic, receive monotonic ns, message or bytes)."""

    def __init__(self, name: str = 'probe'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.received: dict[str, list] = {}
        self.subs = {}
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException

        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except (ExternalShutdownException, Exception):  # teardown races only
            pass

    def subscribe(self, topic: str, msg_cls, qos, raw: bool = False):
        self.received[topic] = []

        def on_msg(msg, topic=topic):
            now = time.monotonic_ns()
            with self.lock:
                self.received[topic].append((now, msg))

        self.subs[topic] = self.node.create_subscription(msg_cls, topic, on_msg, qos, raw=raw)
        return self.subs[topic]

    def messages(self, topic: str) -> list:
        with self.lock:
            return list(self.received[topic])

    def wait_for_publisher(self, topic: str, timeout: float = 15.0) -> None:
        self.wait(lambda: self.subs[topic].get_publisher_count() > 0, timeout,
                  f'no publisher matched on {topic}')

    def wait_for_count(self, topic: str, n: int, timeout: float) -> list:
        self.wait(lambda: len(self.received[topic]) >= n, timeout,
                  f'fewer than {n} messages on {topic}')
        return self.messages(topic)

    @staticmethod
    def wait(cond, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise AssertionError(f'timed out after {timeout} s: {what}')
            time.sleep(0.01)

    def call(self, srv_cls, name: str, timeout: float = 15.0):
        client = self.node.create_client(srv_cls, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f'service {name} not available')
        future = client.call_async(srv_cls.Request())
        self.wait(future.done, timeout, f'no answer from {name}')
        return future.result()

    def close(self):
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=5)


@pytest.fixture
def probe():
    p = Probe()
    yield p
    p.close()
