"""End-to-end latency of the predictor node, its CPU and memory, over real DDS.

    .venv/bin/python bench/bench_latency.py [--quick] [--rate-mev 10] [--threads 1]
                                            [--models evs fusion] [--long 60]

This process plays the sensors: EVT3 event packets (``--rate-mev`` million events per
second, default 10; one packet per 1.024 ms of sensor time, sensor time = wall time)
and, for image models, 640x480 rgb8 frames at 50 Hz (stamped mid-window, published
3 ms later as a camera would). The ``predictor`` runs in a second process. For every
window, the latency is the time from this process publishing the packet that closes
the window (the first one holding an event at or after the window's end) to this
process receiving the prediction (``~/time_to_collision``, the later of the two
outputs), on one monotonic clock: two DDS hops, decode, windowing, inference.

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

    def play(self, block, seconds: float, images: bool):
        """Publish ``seconds`` of stream in real time; return per packet (publish mono
        ns, last event t us) and the event count."""
        payloads, first, last, counts = block
        n = int(seconds * 1e6 / PACKET_US)
        sent = np.zeros(n, np.int64)
        last_t = np.zeros(n, np.int64)
        frame = bytes(640 * 480 * 3)
        start = time.monotonic_ns() + 20_000_000
        next_image = 0
        events = 0
        for i in range(n):
            j = i
            b, k = divmod(j, BLOCK_PACKETS)
            t_first = b * BLOCK_PACKETS * PACKET_US + int(first[k])
            raw = packet_cdr(T0 + t_first * 1000, j, shift_time(payloads[k], b * 1000))
            due = start + i * PACKET_US * 1000
            # images: stamped in the middle of their 20 ms window, sent 3 ms later
            if images:
                img_due = start + next_image * 20_000_000 + 13_000_000
                if img_due <= due:
                    stamp = T0 + next_image * 20_000_000
                    self._sleep_until(img_due)
                    self.img_pub.publish(image_cdr(stamp + 10_000_000, frame))
                    next_image += 1
            self._sleep_until(due)
            sent[i] = time.monotonic_ns()
            self.pub.publish(raw)
            last_t[i] = b * BLOCK_PACKETS * PACKET_US + int(last[k])
            events += int(counts[k])
        return sent, last_t, events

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


def latencies(received, sent, last_t) -> np.ndarray:
    """ms from publishing the closing packet of each window to receiving its prediction."""
    out = []
    for stamp, recv in received:
        t_end_us = (stamp - T0) // 1000
        j = int(np.searchsorted(last_t, t_end_us, side='left'))  # first packet reaching it
        if j < len(sent) and sent[j] > 0:
            out.append((recv - sent[j]) / 1e6)
    return np.array(out)


def run_model(bench: Bench, name: str, path: Path, block, seconds: float, threads: int,
              env: dict, logs: Path, sample: bool = False):
    from eva_ros.models.backend import load_backend

    with load_backend(path) as probe:
        images = probe.config.uses_rgb
    log = (logs / f'predictor_{name}.log').open('w')
    proc = subprocess.Popen([sys.executable, '-m', 'eva_ros.nodes.predictor', '--model',
                             str(path), '--threads', str(threads)], cwd=ROOT, env=env,
                            stdout=log, stderr=subprocess.STDOUT)
    sampler = None
    try:
        bench.wait_matched(proc, images=images)
        sampler = ProcSampler(proc.pid) if sample else None
        bench.received.clear()
        t0 = time.monotonic()
        sent, last_t, events = bench.play(block, seconds, images)
        wall = time.monotonic() - t0
        time.sleep(0.3)
        if sampler:
            sampler.stop()
        received = list(bench.received)
        lat = latencies(received, sent, last_t)
        inside = bench.diag.get('latency p50 ms', 'nan')
        windows = len(sent) * PACKET_US / 20_000
        return {'lat': lat, 'predictions': len(received), 'windows': windows,
                'events_per_s': events / wall, 'wall': wall, 'inside_p50': inside,
                'proc': sampler.summary() if sampler else None}
    finally:
        if proc.poll() is None:
            proc.send_signal(2)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.close()


def report_latency(name: str, r: dict, threads: int, targets: dict):
    lat = r['lat']
    p50, p90, p99 = (np.percentile(lat, q) for q in (50, 90, 99))
    t50, t99 = targets.get(name, (None, None))
    verdict = []
    if t50:
        verdict.append(f'p50 target < {t50} ms: {"met" if p50 < t50 else "NOT met"}')
    if t99:
        verdict.append(f'p99 target < {t99} ms: {"met" if p99 < t99 else "NOT met"}')
    print(f'{name:7s} threads={threads}: latency p50 {p50:.2f} ms, p90 {p90:.2f} ms, p99 '
          f'{p99:.2f} ms, max {lat.max():.1f} ms over {lat.size} windows; '
          f'{r["predictions"]} predictions for {r["windows"]:.0f} windows, '
          f'{r["events_per_s"] / 1e6:.2f} Mev/s sent; inside the node (callback to prediction, '
          f'its diagnostics) p50 {r["inside_p50"]} ms. ' + '; '.join(verdict), flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--quick', action='store_true', help='short runs (latency 5 s, long 15 s)')
    p.add_argument('--rate-mev', type=float, default=10.0, help='events per second, millions')
    p.add_argument('--threads', type=int, nargs='+', default=[1], help='inference threads')
    p.add_argument('--models', nargs='+', default=['evs', 'fusion'],
                   help='evs, evs-int8, rgb, fusion, fusion-int8 (shipped names) or paths')
    p.add_argument('--seconds', type=float, default=15.0, help='latency run per model')
    p.add_argument('--long', type=float, default=60.0, help='CPU / RSS run (s), 0 = none')
    p.add_argument('--long-model', default='fusion', help='model of the long run')
    p.add_argument('--rt', type=int, default=0, metavar='PRIO',
                   help='run this process and the predictor with SCHED_FIFO priority PRIO '
                   '(needs the right; shows what other work on the machine costs)')
    args = p.parse_args(argv)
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
    targets = {'evs': (2.1, 5.0), 'evs-int8': (2.1, 5.0), 'fusion': (4.0, None),
               'fusion-int8': (4.0, None)}
    bench = Bench()
    try:
        for name in args.models:
            for threads in args.threads:
                r = run_model(bench, name, paths[name], block, args.seconds, threads, env, logs)
                report_latency(name, r, threads, targets)
        if args.long:
            r = run_model(bench, args.long_model, paths[args.long_model], block, args.long,
                          args.threads[0], env, logs, sample=True)
            report_latency(args.long_model, r, args.threads[0], targets)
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
