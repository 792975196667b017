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

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def _dds_profile():
    # as the nodes do for themselves: the probe in this process and every node
    # started from it use shared-memory segments that hold a camera frame
    from eva_ros.nodes.dds import use_large_shm_segments

    use_large_shm_segments()


_dds_profile()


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
    eva_ros.bag.types.typestore())."""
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
    from eva_ros.bag.types import typestore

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
        if not self._out.closed:
            self._out.flush()
        return self.out_path.read_text()

    def stderr(self) -> str:
        if not self._log.closed:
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
    it receives: (topic, receive monotonic ns, message or bytes).

    An exception in its executor thread (a callback that raised, the executor failing)
    stops the thread; it is kept and raised as an AssertionError by the next
    :meth:`messages`, wait or :meth:`call`, and at :meth:`close`: a probe that stopped
    receiving must fail the test, not leave it waiting for messages."""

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
        self.error: BaseException | None = None
        self._closing = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException

        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass  # the context went down (close)
        except Exception as exc:
            if not self._closing:  # not a teardown race: kept for the test to fail on
                self.error = exc

    def check(self) -> None:
        """Raise AssertionError if the executor thread died of an exception."""
        if self.error is not None:
            raise AssertionError(f'the probe stopped receiving: {type(self.error).__name__}: '
                                 f'{self.error}') from self.error

    def subscribe(self, topic: str, msg_cls, qos, raw: bool = False):
        self.received[topic] = []

        def on_msg(msg, topic=topic):
            now = time.monotonic_ns()
            with self.lock:
                self.received[topic].append((now, msg))

        self.subs[topic] = self.node.create_subscription(msg_cls, topic, on_msg, qos, raw=raw)
        return self.subs[topic]

    def messages(self, topic: str) -> list:
        self.check()
        with self.lock:
            return list(self.received[topic])

    def wait_for_publisher(self, topic: str, timeout: float = 15.0) -> None:
        self.wait(lambda: self.check() or self.subs[topic].get_publisher_count() > 0, timeout,
                  f'no publisher matched on {topic}')

    def wait_for_count(self, topic: str, n: int, timeout: float) -> list:
        self.wait(lambda: len(self.messages(topic)) >= n, timeout,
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
        self.wait(lambda: self.check() or future.done(), timeout, f'no answer from {name}')
        return future.result()

    def close(self):
        import rclpy

        self._closing = True
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=5)
        self.check()


@pytest.fixture
def probe():
    p = Probe()
    yield p
    p.close()


def node_subscriptions(probe, node: str = 'predictor', namespace: str = '/') -> dict:
    """The subscriptions (topic -> type names) of the remote ``node`` in ``namespace`` as
    the probe's graph shows them; {} while that node is not discovered."""
    from rclpy._rclpy_pybind11 import NodeNameNonExistentError

    try:
        subs = probe.node.get_subscriber_names_and_types_by_node(node, namespace)
    except NodeNameNonExistentError:
        return {}
    return dict(subs)


# -- synthetic sensor streams -----------------------------------------------------------
def evt3_packets(seconds: float, events_per_s: float, t0_ns: int, seed: int = 0,
                 packet_us: int = 1000, width: int = 320, height: int = 320):
    """EVT3 packets the way metavision_driver sends them: one per ``packet_us`` of sensor
    time, ``header.stamp`` = t0 + sensor time of its first event. Events are uniform
    noise plus a moving blob (a ball-like cluster). Yields (stamp_ns, seq, payload,
    n_events)."""
    import numpy as np

    from eva_ros.events import EVENT_DTYPE
    from eva_ros.stream.evt3 import Evt3Encoder

    rng = np.random.default_rng(seed)
    enc = Evt3Encoder()
    per_packet = events_per_s * packet_us / 1e6
    n_packets = int(seconds * 1e6 / packet_us)
    for seq in range(n_packets):
        n = int(rng.poisson(per_packet))
        t_lo = seq * packet_us
        ev = np.empty(n, dtype=EVENT_DTYPE)
        ev['t'] = np.sort(rng.integers(t_lo, t_lo + packet_us, n))
        k = n // 2  # half of them in a blob that moves across the sensor
        cx = (width * 0.2 + (seq * packet_us / 1e6) * width * 0.5) % width
        ev['x'][:k] = np.clip(rng.normal(cx, 6, k), 0, width - 1)
        ev['y'][:k] = np.clip(rng.normal(height / 2, 6, k), 0, height - 1)
        ev['x'][k:] = rng.integers(0, width, n - k)
        ev['y'][k:] = rng.integers(0, height, n - k)
        ev['p'] = rng.integers(0, 2, n)
        first = int(ev['t'][0]) if n else t_lo
        yield t0_ns + first * 1000, seq, enc.encode(ev), n


def sensor_messages(seconds: float, events_per_s: float, t0_ns: int, seed: int = 0,
                    image_hz: float = 50.0, image_size=(64, 48)):
    """(topic, receive time ns, message) of a synthetic recording: EVT3 packets on
    /event_camera/events, rgb8 frames on /camera/image_raw (received 3 ms after their
    stamp), in receive order. Receive time of a packet = its stamp + 0.5 ms."""
    msgs = []
    for stamp, seq, payload, _ in evt3_packets(seconds, events_per_s, t0_ns, seed):
        msgs.append(('/event_camera/events', stamp + 500_000, event_packet(stamp, seq, payload)))
    period = round(1e9 / image_hz)
    for k in range(int(seconds * image_hz)):
        stamp = t0_ns + k * period + period // 2
        msgs.append(('/camera/image_raw', stamp + 3_000_000,
                      image_msg(stamp, *image_size, value=(k * 5) % 256)))
    msgs.sort(key=lambda m: m[1])
    return msgs


SENSOR_TOPICS = {'/event_camera/events': ('event_camera_msgs/msg/EventPacket', 'best_effort'),
                 '/camera/image_raw': ('sensor_msgs/msg/Image', 'best_effort')}


def tiny_model(folder: Path, modality: str = 'evs', seed: int = 0) -> Path:
    """An untrained (seeded) checkpoint + its ONNX export, for node tests that need a
    model before (or without) the shipped ones; returns the .pt path."""
    import json

    import torch

    from eva_ros.models.build import build_model
    from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
    from eva_ros.models.config import ModelConfig, TargetNorm
    from eva_ros.models.export import export_onnx

    torch.manual_seed(seed)
    scaling = json.dumps({'full_scale': 16.0, 'size': 80, 'stack': 1, 'window_us': 20000},
                         sort_keys=True)
    cfg = ModelConfig(modality=modality, event_scaling=scaling)
    path = folder / f'{modality}.pt'
    save_checkpoint(path, build_model(cfg).eval(), cfg, TargetNorm())
    export_onnx(load_checkpoint(path), path.with_suffix('.onnx'))
    return path


# -- the predictor's outputs, as a planner subscribes to them ---------------------------
def output_qos():
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def subscribe_outputs(probe, node='predictor'):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import TimeReference

    probe.subscribe(f'/{node}/collision_point', PointStamped, output_qos())
    probe.subscribe(f'/{node}/time_to_collision', TimeReference, output_qos())
    probe.subscribe('/diagnostics', DiagnosticArray, output_qos())


def fresh_diag_values(probe) -> dict:
    """The diagnostics of a status published after this call (they come at 1 Hz: the
    last one seen may predate the end of a replay)."""
    n = len(probe.messages('/diagnostics'))
    probe.wait(lambda: len(probe.messages('/diagnostics')) >= n + 2, 5, 'fresh diagnostics')
    return diag_values(probe)


def diag_values(probe, node='predictor') -> dict:
    """The last /diagnostics of ``node``, its statuses in one dict (level, message,
    every key: :func:`eva_ros.nodes.demo.merged_status`)."""
    from eva_ros.nodes.demo import merged_status

    msgs = probe.messages('/diagnostics')
    assert msgs, 'no diagnostics'
    for _, array in reversed(msgs):
        merged = merged_status(array, node)
        if merged is not None:
            return merged
    raise AssertionError(f'no status of {node} in {len(msgs)} /diagnostics')


def diag_messages(probe, node='predictor') -> list[str]:
    """The merged message of every /diagnostics of ``node`` received so far."""
    from eva_ros.nodes.demo import merged_status

    merged = (merged_status(m, node) for _, m in probe.messages('/diagnostics'))
    return [m['message'] for m in merged if m is not None]


# -- a small sensor bag (events ~1 kHz, images 50 Hz, one String) for the replayer ------
BAG_T0 = 1_700_000_000_000_000_000  # a plausible epoch in ns, where sensor_bag starts
EVENTS = '/event_camera/events'
IMAGES = '/camera/image_raw'
SCENARIO = '/eva/scenario'
BAG_TOPICS = {EVENTS: ('event_camera_msgs/msg/EventPacket', 'best_effort'),
          IMAGES: ('sensor_msgs/msg/Image', 'best_effort'),
          SCENARIO: ('std_msgs/msg/String', 'reliable')}


def sensor_bag(path, seconds=1.0, storage='mcap', version=9, seed=7):
    """Event packets every ~1 ms (jittered), images at 50 Hz, one String at the start."""
    rng = np.random.default_rng(seed)
    msgs = [(SCENARIO, BAG_T0, string_msg('test'))]
    t, seq = BAG_T0, 0
    while t < BAG_T0 + seconds * 1e9:
        t += int(rng.uniform(0.5e6, 1.5e6))
        msgs.append((EVENTS, t, event_packet(t, seq, bytes(rng.integers(0, 255, 64,
                                                                         dtype=np.uint8)))))
        seq += 1
    msgs += [(IMAGES, BAG_T0 + k * 20_000_000 + 3, image_msg(BAG_T0 + k * 20_000_000))
             for k in range(int(seconds * 50))]
    msgs.sort(key=lambda m: m[1])
    return write_bag(path, BAG_TOPICS, msgs, storage=storage, version=version)


def stamp_ns(msg) -> int:
    """A stamped message's header stamp, in ns."""
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def push_record(inp, record, events_topic: str = '/event_camera/events') -> list:
    """One bag record through an EventInput as the predictor reads it (an EventPacket on
    ``events_topic``, a CompressedImage on a ``.../compressed`` topic, else an Image); the
    windows it closed."""
    from eva_ros.stream.cdr import read_compressed_image, read_event_packet, read_image

    if record.topic == events_topic:
        f = read_event_packet(record.data)
        return inp.push_packet(f.stamp_ns, f.seq, f.width, f.height, f.encoding, f.time_base,
                               f.is_bigendian, f.events)
    if record.topic.endswith('/compressed'):
        c = read_compressed_image(record.data)
        return inp.push_compressed_image(c.stamp_ns, c.format, c.data)
    i = read_image(record.data)
    return inp.push_image(i.stamp_ns, i.encoding, i.width, i.height, i.step, i.is_bigendian,
                          i.data)


def bag_windows(path, inp, events_topic: str = '/event_camera/events',
                images_topic: str = '/camera/image_raw') -> list:
    """Every window of the bag at ``path`` through ``inp`` (an EventInput): its event
    packets and frames (on ``images_topic`` or its compressed transport, as the bundled
    bags have them) in recorded order, flushed at the end (the offline path)."""
    from eva_ros.bag.reader import Bag

    windows = []
    with Bag(path) as bag:
        for r in bag.records([events_topic, images_topic, images_topic + '/compressed']):
            windows += push_record(inp, r, events_topic)
    return windows + inp.flush()
