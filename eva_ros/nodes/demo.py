"""``eva_ros demo BAG``: replay a recording into the predictor and score it live

Starts two processes, as on a robot: the ``predictor`` node and the ``replayer``
playing BAG (with ``/clock``; the predictor uses sim time), on a ROS domain of their
own with discovery kept on this host. This process subscribes to the predictions and
prints each one next to the ground truth of its window (from the bag's Vicon poses,
:mod:`eva_ros.learn.labels`): collision point error in mm and TTC error in ms. Then a summary
table: prediction rate in sensor time, errors by true distance range, latency.

If the model is not available, it still replays the bag and shows what the sensors
publish (rates per topic), and says so.

Exit codes: 0 predictions received (or replay-only mode completed), 1 failure
(nothing received, a node died), 2 bad argument or input (a one-line message).
"""

from __future__ import annotations

import argparse
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from eva_ros.bag.reader import Bag
from eva_ros.errors import BagError, EvaError, user_error
from eva_ros.models.backend import BACKENDS
from eva_ros.topics import (
    BALL,
    COLLISION_ESTIMATE,
    COLLISION_POINT,
    COMPRESSED_IMAGES,
    DIAGNOSTICS,
    EVENTS,
    IMAGE_TRANSPORTS,
    IMAGES,
    PREDICTOR_NODE,
    REPLAYER_NODE,
    TIME_TO_COLLISION,
    resolved,
)

RANGES = ((0.0, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, 2.0), (2.0, math.inf))
WINDOW_NS = 20_000_000
"""A window's length (the shipped models'): it started before the release if its end, the
prediction's stamp, is less than this after it."""
FLIGHT_TTC_S = 3.0
"""Windows whose true TTC is in (0, this] are the flight's (scored), as the dataset keeps
them (its max_ttc_s)."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='eva_ros demo', description=__doc__.split('\n')[0]
                                + '. Two processes over DDS (replayer, predictor); predictions '
                                'shown against the Vicon ground truth.')
    p.add_argument('bag', help='bag folder (e.g. bags/throw_000), or a single .mcap / .db3 file')
    p.add_argument('--model', default='track-evs', help='track-evs, track-fusion, evs, rgb, '
                   'fusion (shipped) or a path (default track-evs, as the predictor); a '
                   'tracker model predicts while it has a free-flying track')
    p.add_argument('--backend', default='auto', choices=BACKENDS,
                   help="as the predictor's backend parameter (default %(default)s)")
    p.add_argument('--rate', type=float, default=1.0, help='replay rate (default 1.0)')
    p.add_argument('--every', type=int, default=1, metavar='N',
                   help='print every N-th prediction of the flight (default 1: all)')
    p.add_argument('--timeout', type=float, default=120.0, help='give up after S seconds')
    return p


class Truth:
    """Ground truth of a bag from its Vicon poses: target (y, z, TTC) of a window end;
    ``release_ns``: when the ball left the thrower's hand (host ns, from /eva/scenario;
    None for a bag without one)."""

    def __init__(self, bag: Bag):
        """Raises BagError when the bag's poses cannot be read or are too few."""
        from eva_ros.bag.poses import read_poses
        from eva_ros.learn.dataset import scenario_meta
        from eva_ros.learn.labels import find_collision

        self.release_ns: int | None = scenario_meta(bag).get('release_ns')
        poses = read_poses(bag)
        self.t0 = poses.t0_ns
        self.t = poses.t
        self.ball = poses.ball
        self.collision = find_collision(poses.t, poses.ball, poses.drone, poses.drone_quat)

    def at(self, stamp_ns: int) -> tuple[float, float, float, float]:
        """(y m, z m, TTC s, true ball distance m) for a window ending at stamp_ns."""
        from eva_ros.learn.labels import ball_distance, window_targets

        t_end = (stamp_ns - self.t0) * 1e-9
        y, z, ttc = window_targets(self.collision, np.array([t_end]))[0]
        dist = float(ball_distance(self.collision, self.t, self.ball, t_end)[0])
        return float(y), float(z), float(ttc), dist


def merged_status(array, node: str = PREDICTOR_NODE) -> dict | None:
    """The statuses of ``node`` (its name as published, namespace included without the
    leading '/') in one diagnostic_msgs/DiagnosticArray, as one dict: ``level`` the
    worst, ``message`` those not OK joined worst first (else the output rate's), and
    every key's value; None when the array has none of them."""
    from eva_ros.runtime.diagnostics import merge

    prefix = f'{node}: '
    mine = [s for s in array.status if s.name.startswith(prefix)]
    if not mine:
        return None
    level, message, values = merge(
        (s.level[0], s.name[len(prefix):], s.message, ((kv.key, kv.value) for kv in s.values))
        for s in mine)
    return {'level': level, 'message': message, **dict(values)}


class Listener:
    """The demo's own node: predictions (paired by stamp), diagnostics, topic counts."""

    def __init__(self, node_name: str = PREDICTOR_NODE, images_topic: str = IMAGES.name,
                 estimates: bool = False):
        """``images_topic``: the camera topic counted (the bag's transport); ``estimates``:
        also read the tracker's ~/collision_estimate, a prediction then paired with its
        uncertainty (a tracker model publishes one every window)."""
        self.node_name = node_name.lstrip('/')
        self.with_estimates = estimates
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import TimeReference

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('eva_demo', context=self.context)
        reliable = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.points: dict[int, tuple] = {}
        self.ttcs: dict[int, float] = {}
        self.estimates: dict[int, tuple[float, float, float, float]] = {}
        self.ready: list[int] = []
        self.diag: dict = {}
        self.counts = {EVENTS.name: 0, images_topic: 0}
        self.subs = [
            self.node.create_subscription(PointStamped, resolved(COLLISION_POINT, node_name),
                                          self._on_point, reliable),
            self.node.create_subscription(TimeReference, resolved(TIME_TO_COLLISION, node_name),
                                          self._on_ttc, reliable),
            self.node.create_subscription(DiagnosticArray, DIAGNOSTICS.name, self._on_diag,
                                          reliable),
        ]
        if estimates:
            from eva_ros_msgs.msg import CollisionEstimate

            self.subs.append(self.node.create_subscription(
                CollisionEstimate, resolved(COLLISION_ESTIMATE, node_name), self._on_estimate,
                reliable))
        self._sensor_subs = len(self.subs)
        from rclpy.qos import qos_profile_sensor_data

        for topic in self.counts:
            self.subs.append(self.node.create_subscription(
                _msg_class(topic), topic, lambda _m, t=topic: self._count(t),
                qos_profile_sensor_data, raw=True))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._closing = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException

        try:
            while self.context.ok() and not self._closing:
                self.executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass

    @staticmethod
    def _ns(stamp) -> int:
        return stamp.sec * 10**9 + stamp.nanosec

    def _on_point(self, msg):
        with self.lock:
            s = self._ns(msg.header.stamp)
            self.points[s] = (msg.point.y, msg.point.z)
            self._pair(s)

    def _on_ttc(self, msg):
        with self.lock:
            s = self._ns(msg.header.stamp)
            self.ttcs[s] = (self._ns(msg.time_ref) - s) * 1e-9
            self._pair(s)

    def _on_estimate(self, msg):
        with self.lock:
            s = self._ns(msg.header.stamp)
            c = msg.point_covariance
            self.estimates[s] = (math.sqrt(max(c[0], 0.0)), math.sqrt(max(c[3], 0.0)),
                                 float(msg.time_to_collision_std),
                                 larger_axis_sd(np.reshape(c, (2, 2))), int(msg.kind))
            self._pair(s)

    def _pair(self, s):
        if s in self.points and s in self.ttcs and (
                not self.with_estimates or s in self.estimates):
            self.ready.append(s)

    def _on_diag(self, msg):
        merged = merged_status(msg, self.node_name)
        if merged is not None:
            with self.lock:
                self.diag = merged

    def _count(self, topic):
        with self.lock:
            self.counts[topic] += 1

    def take(self) -> list[tuple]:
        """Newly paired predictions: (stamp ns, y, z, ttc), and with estimates their
        standard deviations (sd y m, sd z m, sd TTC s, sd of the point's larger axis m) and
        what the point is (CollisionEstimate's kind)."""
        with self.lock:
            out = [(s, *self.points[s], self.ttcs[s],
                    *(self.estimates[s] if self.with_estimates else ())) for s in self.ready]
            self.ready.clear()
        return out

    def publisher_count(self) -> int:
        return self.subs[0].get_publisher_count()

    def resume_when_matched(self, replayer: subprocess.Popen, deadline: float) -> bool:
        """Wait until the sensor topics have a publisher here, then call the replayer's
        ~/resume; False if it died (before the call, or with an error) or the deadline
        passed."""
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, f'/{REPLAYER_NODE}/resume')
        while not (all(s.get_publisher_count() for s in self.subs[self._sensor_subs:])
                   and client.service_is_ready()):
            if replayer.poll() is not None or time.monotonic() > deadline:
                return False
            time.sleep(0.02)
        future = client.call_async(Trigger.Request())
        while not future.done():
            if replayer.poll() is not None:
                # started paused, it plays only once resumed: a clean exit before the
                # answer reached here (a short bag on a loaded machine) is a resume too
                return replayer.returncode == 0
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def close(self):
        import rclpy

        # the spin thread first, then the executor (its guard conditions need the
        # context: destroyed after it, they raise from __del__ at exit), node, context
        self._closing = True
        self._thread.join(timeout=5)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _msg_class(topic: str):
    if topic == EVENTS.name:
        from event_camera_msgs.msg import EventPacket

        return EventPacket
    if topic == COMPRESSED_IMAGES.name:
        from sensor_msgs.msg import CompressedImage

        return CompressedImage
    from sensor_msgs.msg import Image

    return Image


def image_transport_of(bag: Bag) -> str:
    """The image transport a predictor needs for ``bag``'s RGB frames: 'compressed' when
    the bag has them on the compressed transport's topic only, else 'raw'."""
    names = set(bag.topics)
    return 'compressed' if COMPRESSED_IMAGES.name in names and IMAGES.name not in names \
        else 'raw'


def model_facts(model: str, backend: str = 'auto') -> tuple[bool, bool]:
    """(uses RGB, is a tracker) of the predictor's ``model`` (a shipped name or path),
    from the model itself."""
    from eva_ros.runtime.engine import PredictorConfig, load_model

    loaded = load_model(PredictorConfig(model=model, backend=backend).validate())
    try:
        return loaded.config.uses_rgb, loaded.config.task == 'detect'
    finally:
        loaded.close()


def sensor_topics(model: str | None, backend: str = 'auto',
                  images_topic: str = IMAGES.name, uses_rgb: bool | None = None) -> list[str]:
    """The sensor topics the predictor of ``model`` subscribes to (the events; the images,
    on ``images_topic``, too when the model uses RGB: ``uses_rgb``, or read from the
    model), for the replayer's ``--wait-for``: a topic the predictor does not read would
    never reach the subscriber count. None: no predictor, both."""
    if model is None:
        return [EVENTS.name, images_topic]
    if uses_rgb is None:
        uses_rgb = model_facts(model, backend)[0]
    return [EVENTS.name, images_topic] if uses_rgb else [EVENTS.name]


def _start(module: str, args: list[str], env: dict, log: Path) -> subprocess.Popen:
    out = log.open('w')
    return subprocess.Popen([sys.executable, '-m', module, *args], env=env, stdout=out,
                            stderr=subprocess.STDOUT)


def _stop(proc: subprocess.Popen | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)


def _tail(path: Path, n: int = 5) -> str:
    try:
        return '\n'.join(path.read_text().strip().splitlines()[-n:])
    except OSError:
        return ''


def run(args) -> int:
    import tempfile

    from eva_ros.runtime.engine import resolve_model

    bag = Path(args.bag)
    # Opened here as the replayer will open it: what it cannot play fails now, in one line.
    no_truth = ''
    with Bag(bag) as opened:
        transport = image_transport_of(opened)
        try:
            truth: Truth | None = Truth(opened)
        except BagError as exc:
            truth, no_truth = None, str(exc)
    try:
        model = str(resolve_model(args.model))
    except EvaError as exc:
        model = None
        print(f'demo: {exc}\ndemo: no model, so replay only: showing what the sensors publish, '
              'no predictions', flush=True)
    if truth is None:
        print(f'demo: {no_truth}: no ground truth', flush=True)
    else:
        c = truth.collision
        print(f'demo: ground truth from {BALL.name}: collision at y={c.point[1]:+.3f} m '
              f'z={c.point[2]:+.3f} m, t={c.t:.3f} s after the first pose'
              + (' (at the barrier)' if c.at_barrier else ''), flush=True)

    # A domain of its own (the user's other nodes are not disturbed), discovery on
    # this host only.
    domain = os.environ.get('EVA_DEMO_DOMAIN') or str(random.SystemRandom().randrange(100, 200))
    os.environ['ROS_DOMAIN_ID'] = domain
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    from eva_ros.nodes.dds import use_large_shm_segments

    use_large_shm_segments()  # here and in the two nodes: camera frames fit in shared memory
    env = dict(os.environ)
    logs = Path(tempfile.mkdtemp(prefix='eva_demo_'))
    print(f'demo: ROS_DOMAIN_ID={domain}, logs in {logs}', flush=True)
    images = IMAGE_TRANSPORTS[transport].name
    uses_rgb, tracker = model_facts(model, args.backend) if model is not None else (True, False)
    listener = Listener(images_topic=images, estimates=tracker)
    predictor = replayer = None
    deadline = time.monotonic() + args.timeout
    try:
        if model is not None:
            predictor = _start('eva_ros.nodes.predictor',
                               ['--model', model, '--backend', args.backend,
                                '--image-transport', transport,
                                '--ros-args', '-p', 'use_sim_time:=true'],
                               env, logs / 'predictor.log')
            while listener.publisher_count() == 0:
                if predictor.poll() is not None:
                    print(f'demo: the predictor exited ({predictor.returncode}):\n'
                          f'{_tail(logs / "predictor.log")}', file=sys.stderr)
                    return 1
                if time.monotonic() > deadline:
                    print('demo: the predictor did not come up', file=sys.stderr)
                    return 1
                time.sleep(0.05)
        # Paused until this process sees the replayer's sensor topics (so it counts them
        # all), and playing only once the predictor subscribed too (--wait-for; this
        # process subscribes to the sensor topics as well, so a single subscriber could be
        # this one, and the predictor would miss the start of the throw).
        replayer = _start('eva_ros.nodes.replayer',
                          [str(bag), '--rate', str(args.rate), '--start-paused',
                           '--wait-for', *sensor_topics(model, args.backend, images, uses_rgb),
                           '--wait-count', '2' if model is not None else '1'],
                          env, logs / 'replayer.log')
        if not listener.resume_when_matched(replayer, deadline):
            print(f'demo: the replayer did not come up:\n{_tail(logs / "replayer.log")}',
                  file=sys.stderr)
            return 1
        rows = []
        shown = 0
        if model is not None:
            # a tracker's own uncertainty too (~/collision_estimate): the SDs of y, z, TTC
            print(f'\n{"t_end s":>8} {"y pred":>7} {"z pred":>7} {"y true":>7} {"z true":>7} '
                  f'{"err mm":>7} {"TTC pred":>8} {"TTC true":>8} {"err ms":>7} {"dist m":>6}'
                  + (f' {"sd y mm":>7} {"sd z mm":>7} {"sd ms":>6} {"point":>7}' if tracker
                     else ''))
        end_wait = None
        while True:
            for stamp, y, z, ttc, *sds in listener.take():
                row = (stamp, y, z, ttc, *(truth.at(stamp) if truth else (math.nan,) * 4),
                       *sds)
                rows.append(row)
                shown += _print_row(row, truth, args.every, shown)
            if replayer.poll() is not None and end_wait is None:
                end_wait = time.monotonic() + 1.0  # the last windows are still on their way
            if end_wait is not None and time.monotonic() > end_wait:
                break
            if time.monotonic() > deadline:
                print('demo: timed out', file=sys.stderr)
                break
            if predictor is not None and predictor.poll() is not None:
                print(f'demo: the predictor died ({predictor.returncode}):\n'
                      f'{_tail(logs / "predictor.log")}', file=sys.stderr)
                return 1
            time.sleep(0.02)
        replay_line = _tail(logs / 'replayer.log', 1)
        _summary(rows, truth, listener, replay_line, model)
        if model is not None and not rows:
            print(f'demo: no predictions arrived; predictor log:\n{_tail(logs / "predictor.log")}',
                  file=sys.stderr)
            return 1
        return 0
    finally:
        _stop(replayer)
        _stop(predictor)
        listener.close()


def _print_row(row, truth, every: int, shown: int) -> int:
    """Print one prediction (a tracker's: with its SDs); 1 if it counts as shown."""
    stamp, y, z, ttc, ty, tz, tttc, dist, *sds = row
    in_flight = truth is None or 0.0 < tttc <= FLIGHT_TTC_S
    if not in_flight or (every > 1 and shown % every):
        return int(in_flight)
    t_end = (stamp - truth.t0) * 1e-9 if truth else stamp * 1e-9
    err = math.hypot(y - ty, z - tz) * 1e3
    extra = ''
    if sds:
        sd_y, sd_z, sd_t = sds[:3]
        extra = f' {sd_y * 1e3:7.0f} {sd_z * 1e3:7.0f} {sd_t * 1e3:6.0f}'
        if len(sds) > 4:
            extra += f' {POINT_KINDS.get(int(sds[4]), "?"):>7}'
    print(f'{t_end:8.3f} {y:+7.3f} {z:+7.3f} {ty:+7.3f} {tz:+7.3f} {err:7.0f} '
          f'{ttc * 1e3:8.0f} {tttc * 1e3:8.0f} {abs(ttc - tttc) * 1e3:7.0f} {dist:6.2f}{extra}',
          flush=True)
    return 1


POINT_KINDS = {1: 'plane', 2: 'closest'}
"""The demo's column "point": CollisionEstimate's CROSSING (the drone's plane is crossed
there) and CLOSEST_APPROACH (it is not, within the horizon: the ball passes nearest there)."""

TRUST_SD_M = (0.05, 0.1, 0.2, 0.5, 1.0)
"""The thresholds of :func:`trust_table`: the largest SD (m) of the collision point."""


def larger_axis_sd(cov: np.ndarray) -> float:
    """The SD (m) along the larger axis of a collision point's 2x2 covariance (m^2): the
    square root of its larger eigenvalue; NaN when it is not finite (no ball)."""
    cov = np.asarray(cov, np.float64)
    if not np.isfinite(cov).all():
        return math.nan
    return math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 0.0))


def trust_table(covered: np.ndarray, sd_m: np.ndarray, pos_mm: np.ndarray,
                ttc_ms: np.ndarray) -> str:
    """What a planner gets that acts only on the predictions whose collision point has
    an SD (the larger axis of its covariance) of at most each of :data:`TRUST_SD_M`:
    how many of the predicted windows (``covered``) are left and their mean errors."""
    n = int(covered.sum())
    lines = ['a planner acting only on predictions whose collision point has an SD (larger '
             'axis) of at most:']
    for limit in TRUST_SD_M:
        keep = covered & (sd_m <= limit)
        k = int(keep.sum())
        errors = (f'{pos_mm[keep].mean():4.0f} mm / {ttc_ms[keep].mean():3.0f} ms' if k
                  else '   - mm /   - ms')
        lines.append(f'  {limit * 1e3:5.0f} mm: {k:4d} of {n} ({k / max(n, 1):.0%}), {errors}')
    return '\n'.join(lines)


def _summary(rows, truth, listener, replay_line: str, model) -> None:
    print(f'\nreplayer: {replay_line}')
    with listener.lock:
        counts = dict(listener.counts)
        diag = dict(listener.diag)
    images = next((n for t, n in counts.items() if t != EVENTS.name), 0)
    print(f'received here: {counts[EVENTS.name]} event packets, {images} images')
    if model is None:
        print('(replay only: no model, no predictions)')
        return
    if not rows:
        return
    stamps = np.array([r[0] for r in rows], np.int64)
    span = (stamps.max() - stamps.min()) * 1e-9 + 0.02
    if 'tracks' in diag:  # a tracker: a prediction while it has a free-flying track
        print(f'predictions: {len(rows)} over {span:.2f} s of sensor time, while the tracker '
              f'had a free-flying track ({diag.get("in-hand windows")} windows in the hand, '
              f'{diag.get("coasting windows")} coasting; collision_estimate every window)')
    else:
        print(f'predictions: {len(rows)} over {span:.2f} s of sensor time = '
              f'{len(rows) / span:.1f} Hz (one per 20 ms window)')
    if diag:
        # the one definition of latency (msg_docs): receipt of the message that released the
        # window to the prediction ready; and the second figure, from the window's end
        print(f'predictor diagnostics: latency (from receipt of the message that released '
              f'the window to the prediction) p50 {diag.get("latency p50 ms")} ms, p99 '
              f'{diag.get("latency p99 ms")} ms; from the window\'s end p50 '
              f'{diag.get("latency from window end p50 ms")} ms, p99 '
              f'{diag.get("latency from window end p99 ms")} ms; dropped '
              f'windows {diag.get("dropped windows")}, lost packets {diag.get("lost packets")}, '
              f'missing images {diag.get("missing images")}; model {diag.get("model")} '
              f'({diag.get("backend")})')
    if truth is None:
        return
    a = np.array([r[1:] for r in rows], np.float64)
    flight = (a[:, 5] > 0) & (a[:, 5] <= FLIGHT_TTC_S)
    pos = np.hypot(a[:, 0] - a[:, 3], a[:, 1] - a[:, 4]) * 1e3
    ttc = np.abs(a[:, 2] - a[:, 5]) * 1e3
    held = ''
    if truth.release_ns is not None:
        # the flight's windows (as eva_ros evaluate and the planner bench score them): those
        # that start after the release; the hold and wind-up before it shown apart
        before = stamps - WINDOW_NS < truth.release_ns
        if before.any():
            held = (f'; before the release (the hold and wind-up, not scored): '
                    f'{int(before.sum())} predictions, {pos[before].mean():.0f} mm / '
                    f'{ttc[before].mean():.0f} ms off the collision that followed')
        flight &= ~before
    print(f'\nerrors while the ball flies (from the release on, true TTC in (0, 3] s): '
          f'{int(flight.sum())} windows{held}')
    print(f'{"true distance":>14} {"n":>4} {"pos mean mm":>11} {"median":>7} {"max":>6} '
          f'{"TTC mean ms":>11} {"median":>7} {"max":>6}')
    for lo, hi in ((0.0, math.inf), *RANGES):
        sel = flight & (a[:, 6] >= lo) & (a[:, 6] < hi)
        label = 'all' if lo == 0.0 and math.isinf(hi) else (
            f'{lo:.1f}+ m' if math.isinf(hi) else f'{lo:.1f}-{hi:.1f} m')
        if not sel.any():
            print(f'{label:>14} {0:4d}')
            continue
        p, t = pos[sel], ttc[sel]
        print(f'{label:>14} {int(sel.sum()):4d} {p.mean():11.0f} {np.median(p):7.0f} '
              f'{p.max():6.0f} {t.mean():11.0f} {np.median(t):7.0f} {t.max():6.0f}')
    if a.shape[1] >= 11 and flight.any():  # a tracker's SDs: how often the truth is within
        f = a[flight]
        inside = [np.abs(f[:, i] - f[:, i + 3]) <= f[:, 7 + i] for i in range(3)]
        print('the truth within one of its predicted SDs (68 % if calibrated), those '
              f'windows: y {inside[0].mean():.0%}, z {inside[1].mean():.0%}, '
              f'TTC {inside[2].mean():.0%}')
        print(trust_table(flight, a[:, 10], pos, ttc))
        if a.shape[1] > 11:  # what its points were (CollisionEstimate's kind)
            kinds = a[flight, 11]
            print(f'points: {int((kinds == 1).sum())} crossings of the drone\'s plane, '
                  f'{int((kinds == 2).sum())} closest approaches (the plane not crossed '
                  f'within the horizon)')


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except EvaError as exc:
        return user_error('demo: error', exc)
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
