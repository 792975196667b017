"""End-to-end latency of the predictor node beside its floor, its CPU and memory, over real DDS.

    .venv/bin/python bench/bench_latency.py [--quick] [--rate-mev 10] [--threads 1]
                                            [--models evs-int8 fusion-int8]
                                            [--camera-delay-ms 16 35] [--pairing wait latest]
                                            [--prewarm-ms 0 1] [--long 60]

This process plays the sensors: EVT3 event packets (``--rate-mev`` million events per
second, default 10; one packet per 1.024 ms of sensor time, sensor time = wall time,
each published when its time span ends)
and, for image models, 640x480 rgb8 frames at 50 Hz with a camera's timing: each frame
stamped at its exposure start (5 ms into its window) and published ``--camera-delay-ms``
later (16 ms: the simulator's IMX219, exposure + 8 ms read-out + the driver; 35 ms: a
slower USB pipeline). The ``predictor`` runs in a second process, each image model once
per RGB pairing policy (``image_pairing``: wait for the window's own frame, or pair at
once with the latest received) and camera delay.

Two figures per window, on one monotonic clock, to this process receiving the
prediction (``~/time_to_collision``, the later of the two outputs):

- **from release**: from publishing the message that released the window to
  publication: the packet that closed it (the first holding an event at or after its
  end) or, for a window that waited for its frame, that frame (or the end of the wait,
  ``image_wait_ms``, when the frame came later). The node's ``/diagnostics`` latency is
  the part of this inside the predictor (receipt of that message to the prediction
  ready), without the two DDS hops;
- **from window end**: from the wall time of the window's end (sensor time = wall time
  here), what a planner waits for the window's answer: packetisation (1 ms) included.

``--prewarm-ms`` runs each model once per value of the predictor's ``prewarm_ms`` (the
model run once before each window closes, so that the window's own inference finds its
weights in the caches; the pre-warm's CPU is printed), side by side in the same run.

The floor: a bare rclpy relay (``bench/relay.py``) of the same stream in place of the
predictor, answering every 20th packet with a small message, run first in the same
run; every model's figure prints as a ratio to the relay's p50.

Then a long run (``--long`` s, default 60) at the same event rate with the fusion
model (``--long-model``): the predictor's CPU (user + system, % of one core) and RSS
sampled every second from /proc, to show it keeps up (predictions per second of sensor
time) and that its memory stays flat (slope of RSS over the run).

The stream: a ball-like disc (radius 20 px) crossing the sensor, its edge firing in
dense rows (EVT3 vector words, as a real sensor reads rows out), plus uniform noise,
30 % of the events. It is encoded once for 4.096 s and replayed with its TIME_HIGH words
shifted (4.096 s is a whole number of TIME_HIGH steps), so a long run costs this
process no encoding. Models: the shipped ones when installed, else untrained networks
of the same architecture (same speed; said in the output).

Figures depend on the machine: this one has 2 cores shared with other work, so the run
prints the load average next to the figures.
"""

from __future__ import annotations

import argparse
import itertools
import os
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from eva_ros.topics import (
    COLLISION_POINT,
    DIAGNOSTICS,
    EVENTS,
    IMAGES,
    TIME_TO_COLLISION,
    resolved,
)

ROOT = Path(__file__).resolve().parents[1]
BACKEND = ['auto']  # the predictor's backend parameter (--backend)
PACKET_US = 1024  # 4 packets per TIME_HIGH step: blocks of whole steps repeat exactly
BLOCK_PACKETS = 4000  # 4.096 s of sensor time, encoded once
T0 = 1_800_000_000 * 10**9  # header stamps: T0 + sensor time


# -- the stream ---------------------------------------------------------------------------
def encode_block(rate_mev: float, seed: int = 0, width: int = 320, height: int = 320):
    """BLOCK_PACKETS EVT3 payloads (uint16 words) with sensor times from 0, and per packet
    the first and last event time (us) and the event count."""
    from eva_ros.events import EVENT_DTYPE
    from eva_ros.stream.evt3 import Evt3Encoder

    rng = np.random.default_rng(seed)
    enc = Evt3Encoder()
    per_packet = rate_mev * 1e6 * PACKET_US / 1e6
    payloads, first, last, counts = [], [], [], []
    for j in range(BLOCK_PACKETS):
        n = int(rng.poisson(per_packet))
        n_edge = int(0.7 * n)
        t_lo = j * PACKET_US
        # the disc's edge: rows of 6-14 px at one time stamp (vector words)
        cx = 40 + (t_lo / 1e6 * 300) % (width - 80)
        cy = height / 2 + 60 * np.sin(t_lo / 1e6 * 3)
        rows = max(1, n_edge // 10)
        ang = rng.uniform(0, 2 * np.pi, rows)
        y = np.clip(cy + 20 * np.sin(ang), 0, height - 1).astype(np.int64)
        x0 = np.clip(cx + 20 * np.cos(ang) - 5, 0, width - 14).astype(np.int64)
        t_rows = rng.integers(t_lo, t_lo + PACKET_US, rows)
        ex = (x0[:, None] + np.arange(10)[None, :]).ravel()
        ey = np.repeat(y, 10)
        et = np.repeat(t_rows, 10)
        ep = np.repeat(rng.integers(0, 2, rows), 10)
        k = n - ex.size
        ev = np.empty(ex.size + max(k, 0), dtype=EVENT_DTYPE)
        ev['x'][:ex.size], ev['y'][:ex.size], ev['t'][:ex.size], ev['p'][:ex.size] = ex, ey, et, ep
        if k > 0:
            ev['x'][ex.size:] = rng.integers(0, width, k)
            ev['y'][ex.size:] = rng.integers(0, height, k)
            ev['t'][ex.size:] = rng.integers(t_lo, t_lo + PACKET_US, k)
            ev['p'][ex.size:] = rng.integers(0, 2, k)
        ev = ev[np.argsort(ev['t'], kind='stable')]
        payloads.append(np.frombuffer(enc.encode(ev), dtype='<u2').copy())
        first.append(int(ev['t'][0]))
        last.append(int(ev['t'][-1]))
        counts.append(ev.size)
    return payloads, np.array(first), np.array(last), np.array(counts)


def shift_time(words: np.ndarray, steps: int) -> bytes:
    """The payload with every TIME_HIGH word moved on by ``steps`` 4096 us steps."""
    out = words.copy()
    high = (out >> 12) == 0x8
    out[high] = 0x8000 | ((out[high] & 0xFFF) + steps % 4096) & 0xFFF  # 12 bits: wraps
    return out.tobytes()


def packet_cdr(stamp_ns: int, seq: int, payload: bytes, width=320, height=320) -> bytes:
    """A serialized EventPacket (plain CDR, little-endian), as the driver sends it."""
    frame = b'event_camera\x00'
    head = struct.pack('<4siI', b'\x00\x01\x00\x00', stamp_ns // 10**9, stamp_ns % 10**9)
    head += struct.pack('<I', len(frame)) + frame
    head += b'\x00' * (-(len(head) - 4) % 4) + struct.pack('<II', height, width)
    head += b'\x00' * (-(len(head) - 4) % 8) + struct.pack('<QQ', seq, 0)
    head += struct.pack('<I', 5) + b'evt3\x00' + b'\x00'  # encoding, is_bigendian
    head += b'\x00' * (-(len(head) - 4) % 4) + struct.pack('<I', len(payload))
    return head + payload


def image_cdr(stamp_ns: int, data: bytes, width=640, height=480) -> bytes:
    """A serialized sensor_msgs/Image, rgb8."""
    frame = b'rgb_camera\x00'
    head = struct.pack('<4siI', b'\x00\x01\x00\x00', stamp_ns // 10**9, stamp_ns % 10**9)
    head += struct.pack('<I', len(frame)) + frame
    head += b'\x00' * (-(len(head) - 4) % 4) + struct.pack('<II', height, width)
    head += struct.pack('<I', 5) + b'rgb8\x00' + b'\x00'
    head += b'\x00' * (-(len(head) - 4) % 4) + struct.pack('<II', width * 3, len(data))
    return head + data


# -- the models ---------------------------------------------------------------------------
def model_paths(names, folder: Path) -> tuple[dict, bool]:
    """{name: path}; shipped models when installed, else untrained ones (same nets)."""
    from eva_ros.errors import ModelLoadError
    from eva_ros.runtime.engine import resolve_model

    out, untrained = {}, False
    for name in names:
        try:
            out[name] = resolve_model(name)
            continue
        except ModelLoadError:
            if name not in ('evs', 'rgb', 'fusion', 'evs-int8'):
                raise
        if name == 'evs-int8':  # made from the EVS model (eva_ros int8)
            base, was_untrained = model_paths(['evs'], folder)
            untrained |= was_untrained
            path = folder / 'evs.int8.onnx'
            subprocess.run([sys.executable, '-m', 'eva_ros.learn.int8', str(base['evs']),
                            '-o', str(path)], check=True, cwd=ROOT, capture_output=True)
            out[name] = path
            continue
        import torch

        from eva_ros.learn.train import event_scaling, rgb_scaling
        from eva_ros.models.build import build_model
        from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
        from eva_ros.models.config import ModelConfig, TargetNorm
        from eva_ros.models.export import export_onnx

        torch.manual_seed(0)
        cfg = ModelConfig(modality=name, event_scaling=event_scaling(16.0, 20_000, 1),
                          rgb_scaling=rgb_scaling())
        path = folder / f'{name}.pt'
        save_checkpoint(path, build_model(cfg).eval(), cfg, TargetNorm())
        export_onnx(load_checkpoint(path), path.with_suffix('.onnx'))
        out[name], untrained = path, True
    return out, untrained


# -- /proc sampling -----------------------------------------------------------------------
class ProcSampler:
    """CPU (% of one core, user + system) and RSS (MB) of a process, every ``period``."""

    def __init__(self, pid: int, period: float = 1.0):
        self.pid, self.period = pid, period
        self.samples: list[tuple[float, float, float]] = []  # (t s, cpu s, rss MB)
        self._stop = threading.Event()
        self._tick = os.sysconf('SC_CLK_TCK')
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _read(self):
        with open(f'/proc/{self.pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        cpu = (int(fields[11]) + int(fields[12])) / self._tick
        with open(f'/proc/{self.pid}/status') as f:
            rss = next(int(line.split()[1]) for line in f if line.startswith('VmRSS:')) / 1024
        return cpu, rss

    def _run(self):
        while not self._stop.is_set():
            try:
                cpu, rss = self._read()
            except (OSError, StopIteration):
                return
            self.samples.append((time.monotonic(), cpu, rss))
            self._stop.wait(self.period)

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=5)

    def summary(self, skip_s: float = 5.0) -> dict:
        s = np.array(self.samples)
        s = s[s[:, 0] >= s[0, 0] + skip_s]  # start-up (model load, warm-up) left out
        t, cpu, rss = s[:, 0] - s[0, 0], s[:, 1], s[:, 2]
        half = t >= t[-1] / 2  # DDS history pools fill up first: judge the second half
        slope = np.polyfit(t[half], rss[half], 1)[0] * 60 if half.sum() > 2 else float('nan')
        dcpu = np.diff(cpu) / np.diff(t)
        return {'cpu_mean': 100 * (cpu[-1] - cpu[0]) / (t[-1] - t[0]),
                'cpu_max_1s': 100 * float(dcpu.max()), 'rss_start': rss[0], 'rss_end': rss[-1],
                'rss_mid': float(rss[half][0]), 'rss_max': rss.max(),
                'rss_slope_mb_min': slope, 'seconds': t[-1]}


# -- one run ------------------------------------------------------------------------------
class Bench:
    """This process's node: publishes the sensors, receives the predictions."""

    def __init__(self):
        import rclpy
        from event_camera_msgs.msg import EventPacket
        from geometry_msgs.msg import PointStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import Image, TimeReference

        rclpy.init()
        self.node = rclpy.create_node('eva_bench')
        sensor = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.pub = self.node.create_publisher(EventPacket, EVENTS.name, sensor)
        self.img_pub = self.node.create_publisher(Image, IMAGES.name, QoSProfile(
            depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.received: list[tuple[int, int]] = []  # (stamp ns, receipt mono ns)
        # raw: the receipt time is taken before any Python message is built (the stamp is
        # read from the CDR bytes), so this process's deserialisation is not counted
        self.sub = self.node.create_subscription(TimeReference, resolved(TIME_TO_COLLISION),
                                                 self._on_ttc, reliable, raw=True)
        self.node.create_subscription(PointStamped, resolved(COLLISION_POINT),
                                      lambda _m: None, reliable, raw=True)
        from diagnostic_msgs.msg import DiagnosticArray

        self.diag: dict = {}
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS.name, self._on_diag, reliable)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._running = True
        self._spin = threading.Thread(target=self._spin_loop, daemon=True)
        self._spin.start()

    def _spin_loop(self):
        import rclpy

        while self._running and rclpy.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shutdown race at the end of the run
                return

    def _on_ttc(self, raw: bytes):
        now = time.monotonic_ns()
        sec, nanosec = struct.unpack_from('<iI', raw, 4)  # header.stamp after the CDR header
        self.received.append((sec * 10**9 + nanosec, now))

    def _on_diag(self, msg):
        from eva_ros.nodes.demo import merged_status

        merged = merged_status(msg)
        if merged is not None:
            self.diag = merged

    def wait_matched(self, pid_proc, timeout=60.0, images=False):
        end = time.monotonic() + timeout
        while (self.pub.get_subscription_count() == 0 or self.sub.get_publisher_count() == 0
               or (images and self.img_pub.get_subscription_count() == 0)):
            if pid_proc.poll() is not None or time.monotonic() > end:
                raise RuntimeError('the predictor did not come up')
            time.sleep(0.02)

    def play(self, block, seconds: float, images: bool, camera_delay_ms: float = 16.0):
        """Publish ``seconds`` of stream in real time. Returns per packet (publish mono
        ns, last event t us), per frame k its publish mono ns, the start (mono ns of
        sensor time 0) and the event count."""
        payloads, first, last, counts = block
        n = int(seconds * 1e6 / PACKET_US)
        sent = np.zeros(n, np.int64)
        last_t = np.zeros(n, np.int64)
        frame = bytes(640 * 480 * 3)
        start = time.monotonic_ns() + 20_000_000
        n_frames = int(seconds * 50)
        img_sent = np.zeros(n_frames, np.int64)
        next_image = 0
        events = 0
        delay_ns = int(camera_delay_ms * 1e6)
        for i in range(n):
            j = i
            b, k = divmod(j, BLOCK_PACKETS)
            t_first = b * BLOCK_PACKETS * PACKET_US + int(first[k])
            raw = packet_cdr(T0 + t_first * 1000, j, shift_time(payloads[k], b * 1000))
            due = start + (i + 1) * PACKET_US * 1000  # when its span ends, as a driver sends
            # frame k: exposed from 20 k + 5 ms (its stamp), published camera_delay_ms later
            while images and next_image < n_frames:
                exposed = next_image * 20_000_000 + 5_000_000
                img_due = start + exposed + delay_ns
                if img_due > due:
                    break
                self._sleep_until(img_due)
                img_sent[next_image] = time.monotonic_ns()
                self.img_pub.publish(image_cdr(T0 + exposed, frame))
                next_image += 1
            self._sleep_until(due)
            sent[i] = time.monotonic_ns()
            self.pub.publish(raw)
            last_t[i] = b * BLOCK_PACKETS * PACKET_US + int(last[k])
            events += int(counts[k])
        return sent, last_t, img_sent, start, events

    @staticmethod
    def _sleep_until(due_ns: int):
        # sleeps release the GIL, so the spin thread can take a prediction the moment it
        # arrives (a busy wait here would hold it and add to the measured latency)
        while True:
            left = due_ns - time.monotonic_ns()
            if left <= 0:
                return
            time.sleep(max(left - 60_000, 0) / 1e9)  # the kernel's timer slack: ~50 us

    def close(self):
        import rclpy

        # the spin thread ends before the node and the context go: a C++ thread of the
        # middleware still running at interpreter exit aborted with 'terminate called
        # without an active exception'
        self._running = False
        self._spin.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


def latencies(received, sent, last_t, img_sent=None, start=0, wait_ms=None) -> dict:
    """ms to receiving each window's prediction: {'release': from publishing the message
    that released the window, 'end': from the window's end (wall)}. ``wait_ms``: the
    window waited up to this for its own frame (pairing wait; None: it did not)."""
    release, end = [], []
    for stamp, recv in received:
        t_end_us = (stamp - T0) // 1000
        j = int(np.searchsorted(last_t, t_end_us, side='left'))  # first packet reaching it
        if j >= len(sent) or sent[j] == 0:
            continue
        released = sent[j]
        k = int(t_end_us // 20_000) - 1  # the window's own frame (exposed inside it)
        end_wall = start + t_end_us * 1000
        if wait_ms is not None and img_sent is not None and 0 <= k < len(img_sent):
            came = img_sent[k] if img_sent[k] > 0 else end_wall + 10**12
            released = max(released, min(came, end_wall + int(wait_ms * 1e6)))
        release.append((recv - released) / 1e6)
        end.append((recv - end_wall) / 1e6)
    return {'release': np.array(release), 'end': np.array(end)}


def run_model(bench: Bench, name: str, path: Path | None, block, seconds: float, threads: int,
              env: dict, logs: Path, sample: bool = False, pairing: str = 'wait',
              camera_delay_ms: float = 16.0, prewarm_ms: float | None = None):
    """One predictor (``path`` None: the bare relay) on ``seconds`` of stream."""
    if path is None:
        images, cmd = False, [sys.executable, str(ROOT / 'bench' / 'relay.py')]
    else:
        from eva_ros.models.backend import load_backend

        with load_backend(path) as probe:
            images = probe.config.uses_rgb
        cmd = [sys.executable, '-m', 'eva_ros.nodes.predictor', '--model', str(path),
               '--threads', str(threads), '--backend', BACKEND[0]] + (
                   ['--image-pairing', pairing] if images else []) + (
                   [] if prewarm_ms is None else ['--prewarm-ms', f'{prewarm_ms:g}'])
    log = (logs / f'predictor_{name}_{pairing}_{camera_delay_ms:g}_{prewarm_ms}.log').open('w')
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    sampler = None
    try:
        bench.wait_matched(proc, images=images)
        sampler = ProcSampler(proc.pid) if sample else None
        bench.received.clear()
        bench.diag = {}
        t0 = time.monotonic()
        sent, last_t, img_sent, start, events = bench.play(block, seconds, images,
                                                           camera_delay_ms)
        wall = time.monotonic() - t0
        time.sleep(1.2)  # a /diagnostics of the whole run
        if sampler:
            sampler.stop()
        received = list(bench.received)
        if path is None:  # the relay answers packets: from publishing that packet
            lat = relay_latencies(received, sent, block)
        else:
            lat = latencies(received, sent, last_t, img_sent, start,
                            wait_ms=30.0 if images and pairing == 'wait' else None)
        windows = len(sent) * PACKET_US / 20_000
        return {'lat': lat, 'predictions': len(received), 'windows': windows,
                'events_per_s': events / wall, 'wall': wall,
                'inside_p50': bench.diag.get('latency p50 ms', 'nan'),
                'inside_p99': bench.diag.get('latency p99 ms', 'nan'),
                'stages': bench.diag.get('stages p50 ms', '-'),
                'backend': bench.diag.get('backend', '-'),
                'prewarm': bench.diag.get('pre-warm mean ms', '-'),
                'proc': sampler.summary() if sampler else None}
    finally:
        if proc.poll() is None:
            proc.send_signal(2)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.close()


def relay_latencies(received, sent, block) -> dict:
    """The relay's answers are stamped as the packet they answer: ms from its publication."""
    _, first, _, _ = block
    n = len(sent)
    stamps = {}
    for i in range(n):
        b, k = divmod(i, BLOCK_PACKETS)
        stamps[T0 + (b * BLOCK_PACKETS * PACKET_US + int(first[k])) * 1000] = i
    out = [(recv - sent[stamps[s]]) / 1e6 for s, recv in received if s in stamps]
    return {'release': np.array(out), 'end': np.array(out)}


def report_latency(label: str, r: dict, floor_p50: float | None, targets: dict) -> float:
    """Print one run's figures; return its p50 from release (ms)."""
    rel, end = r['lat']['release'], r['lat']['end']
    if rel.size == 0:
        print(f'{label}: no predictions received', flush=True)
        return float('nan')
    p50, p99 = np.percentile(rel, 50), np.percentile(rel, 99)
    e50, e99 = np.percentile(end, 50), np.percentile(end, 99)
    ratio = f' = {p50 / floor_p50:.2f}x the relay' if floor_p50 else ''
    verdict = []
    name = label.split()[0]
    if name in targets and floor_p50:
        k_floor, k_tail = targets[name]
        met = p50 <= k_floor * floor_p50
        verdict.append(f'p50 <= {k_floor}x relay: {"met" if met else "NOT met"}')
        if k_tail:
            met = p99 <= k_tail * p50
            verdict.append(f'p99 <= {k_tail}x own p50: {"met" if met else "NOT met"}')
    inside = (f'; inside the node (its /diagnostics, {r["backend"]}) p50 {r["inside_p50"]} / '
              f'p99 {r["inside_p99"]} ms, stages p50 ({r["stages"]}) ms'
              if r['inside_p50'] != 'nan' else '')
    if r.get('prewarm', '-') != '-':  # one more inference a window: its CPU at 50 Hz
        ms = float(r['prewarm'])
        inside += f', pre-warm {ms:.3f} ms a window ({ms * 5:.0f} % of a core)'
    print(f'{label}: from release p50 {p50:.2f} ms{ratio}, p99 {p99:.2f} ms; from window end '
          f'p50 {e50:.2f} ms, p99 {e99:.2f} ms; {rel.size} answers, {r["predictions"]} for '
          f'{r["windows"]:.0f} windows, {r["events_per_s"] / 1e6:.2f} Mev/s sent{inside}'
          + ('. ' + '; '.join(verdict) if verdict else ''), flush=True)
    return float(p50)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--quick', action='store_true', help='short runs (latency 5 s, long 15 s)')
    p.add_argument('--rate-mev', type=float, default=10.0, help='events per second, millions')
    p.add_argument('--threads', type=int, nargs='+', default=[1], help='inference threads')
    p.add_argument('--models', nargs='+', default=['evs-int8', 'fusion-int8'],
                   help='evs, evs-int8, rgb, fusion, fusion-int8 (shipped names) or paths')
    p.add_argument('--camera-delay-ms', type=float, nargs='+', default=[16.0, 35.0],
                   help='frame exposure start to publication (image models)')
    p.add_argument('--pairing', nargs='+', default=['wait', 'latest'],
                   choices=('wait', 'latest'), help='image_pairing policies (image models)')
    p.add_argument('--prewarm-ms', type=float, nargs='+', default=[None],
                   help="the predictor's prewarm_ms, each value a run (default: its default)")
    p.add_argument('--seconds', type=float, default=15.0, help='latency run per model')
    p.add_argument('--backend', default='auto', help="the predictor's backend (default auto)")
    p.add_argument('--long', type=float, default=60.0, help='CPU / RSS run (s), 0 = none')
    p.add_argument('--long-model', default='fusion-int8', help='model of the long run')
    p.add_argument('--rt', type=int, default=0, metavar='PRIO',
                   help='run this process and the predictor with SCHED_FIFO priority PRIO '
                   '(needs the right; shows what other work on the machine costs)')
    args = p.parse_args(argv)
    BACKEND[0] = args.backend
    if args.quick:
        args.seconds, args.long = 5.0, 15.0
    if args.rt:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt))  # children inherit

    # as in the predictor: a thread waiting for the GIL gets it within 0.2 ms, not 5 ms
    sys.setswitchinterval(0.0002)
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from eva_ros.nodes.dds import use_large_shm_segments

    use_large_shm_segments()
    env = dict(os.environ)
    logs = Path(tempfile.mkdtemp(prefix='eva_bench_'))
    names = list(dict.fromkeys(args.models + ([args.long_model] if args.long else [])))
    paths, untrained = model_paths(names, logs)
    print(f'bench_latency: {args.rate_mev:g} Mev/s, packets of {PACKET_US} us, '
          + (f'SCHED_FIFO {args.rt}, ' if args.rt else '')
          + f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, {os.cpu_count()} CPUs, load average '
          f'{" ".join(f"{x:.1f}" for x in os.getloadavg())}; models: '
          + ', '.join(f'{k}={v.name}' for k, v in paths.items())
          + (' (untrained: no shipped model; same networks, same speed)' if untrained else ''),
          flush=True)
    t = time.monotonic()
    block = encode_block(args.rate_mev)
    mb = sum(w.nbytes for w in block[0]) / 1e6 / (BLOCK_PACKETS * PACKET_US / 1e6)
    print(f'stream encoded in {time.monotonic() - t:.1f} s: {mb:.1f} MB/s of EVT3, '
          f'{block[3].mean() / PACKET_US:.2f} Mev per ms', flush=True)
    # the targets, as ratios in this run: p50 at most k x the relay's p50, and
    # (EVS) p99 at most k x its own p50
    targets = {'evs-int8': (2.0, 2.0), 'fusion-int8': (3.0, None)}
    from eva_ros.models.backend import load_backend

    bench = Bench()
    try:
        r = run_model(bench, 'relay', None, block, args.seconds, 1, env, logs)
        floor = report_latency('relay (floor: rclpy, two DDS hops, no work)', r, None, {})
        for name in args.models:
            with load_backend(paths[name]) as probe:
                images = probe.config.uses_rgb
            runs = ([(pairing, delay) for pairing in args.pairing
                     for delay in args.camera_delay_ms] if images else [('-', 0.0)])
            for threads in args.threads:
                for (pairing, delay), warm in itertools.product(runs, args.prewarm_ms):
                    r = run_model(bench, name, paths[name], block, args.seconds, threads,
                                  env, logs, pairing=pairing if images else 'wait',
                                  camera_delay_ms=delay, prewarm_ms=warm)
                    label = (f'{name} threads={threads}' + (
                        f' pairing={pairing} camera +{delay:g} ms' if images else '')
                        + ('' if warm is None else f' prewarm {warm:g} ms'))
                    report_latency(label, r, floor, targets)
        if args.long:
            r = run_model(bench, args.long_model, paths[args.long_model], block, args.long,
                          args.threads[0], env, logs, sample=True)
            report_latency(f'{args.long_model} long run', r, floor, {})
            s = r['proc']
            rate = r['predictions'] / (r['windows'] * 0.02)
            print(f'long run, {args.long_model}, {r["wall"]:.0f} s at '
                  f'{r["events_per_s"] / 1e6:.2f} Mev/s: '
                  f'{r["predictions"]} predictions = {rate:.1f} per s of sensor time (50 '
                  f'expected); predictor CPU {s["cpu_mean"]:.0f} % of one core (max 1 s '
                  f'{s["cpu_max_1s"]:.0f} %), RSS {s["rss_start"]:.0f} -> {s["rss_mid"]:.0f} (half '
                  f'way) -> {s["rss_end"]:.0f} MB (max {s["rss_max"]:.0f}; slope over the second '
                  f'half {s["rss_slope_mb_min"]:+.2f} MB/min; {s["seconds"]:.0f} s sampled after '
                  'start-up)', flush=True)
    finally:
        bench.close()
    print(f'load average at the end: {" ".join(f"{x:.1f}" for x in os.getloadavg())}; logs '
          f'in {logs}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
