"""A test scored like a planner: simulated throws with seeds no model saw, replayed
through the predictor node, the predictions scored in a separate process.

For each model and each throw, three processes on a ROS domain of their own with
discovery on this host only (as ``eva_ros demo``): the ``predictor`` (sim time), the
``replayer`` playing the bag (paused until the predictor and this process subscribe),
and this process, which subscribes to ``~/collision_point`` and ``~/time_to_collision``
(paired by stamp) and, for tracker models, ``~/collision_estimate``, and scores every
window against the bag's Vicon poses by the label rule of the output contract (rule
'plane': where the free flight crosses the drone's plane, ``eva_ros.learn.labels``).

Scored windows: those of the flight, true TTC in (0, 3] s, that reached this process (a
prediction, or for a tracker the ``collision_estimate`` every window gets) and start after
the ball left the thrower's hand (the release, from the bag's /eva/scenario; a bag without
one: every window), as ``eva_ros evaluate`` scores. The windows before the release (the
hold and the wind-up: the throw not yet decided) are shown apart, with what was predicted
there, scored against the collision that followed. Per window: collision point error (mm,
in the y-z plane) and TTC error (ms). A tracker publishes a prediction only while it
tracks or coasts: the errors are over the predicted windows, and ``pred/win`` says how
many of the flight's windows those are. For trackers, also the 1-sigma coverage of
``collision_estimate``'s uncertainty: the share of predicted windows with the true point
inside the 1-sigma ellipse (Mahalanobis d^2 <= 2.30, 2 degrees of freedom: 68.3 % if the
covariance is right), with y, z and TTC each within one standard deviation (68.3 % each),
and what a planner gets that acts only on the predictions whose collision point's SD is at
most 50 mm to 1 m (``eva_ros.nodes.demo.trust_table``: whether the uncertainty tells the
good predictions from the guesses). Means and medians are over the windows of all throws
together (as ``eva_ros evaluate``), by true ball distance, beyond 0.5 m, and by throw
class (the simulator's category, from the bag's /eva/scenario).

Throws: ``--throws N`` recordings of ``eva_ros simulate --seed S --rooms R`` (default
seed 7001, 10 rooms of that seed; the shipped models were trained on seed 0, recordings
0-299 in the 10 rooms of seed 0: other throws, other rooms), simulated as the training
set was (``--max-duration 1.3``, the default 0.15 s after the collision), with the
drone's raw Bayer frames, once, into ``data/planner_bench/`` (reused on later runs);
or the bags of ``--bags DIR`` (a bag folder, or a folder of them).

    .venv/bin/python bench/bench_planner.py [--model M ...] [--throws N] [--seed S]
        [--rooms R] [--bags DIR] [--rate R] [--jobs J] [--backend B] [--timeout S]

Target (README): on 30 throws with unseen seeds, 200 mm / 100 ms or better (mean over
the flight's windows). Exit codes: 0 every run scored, 1 a run failed (a node died,
nothing arrived), 2 a bad option or input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eva_ros.bag.reader import Bag
from eva_ros.errors import BagError, ConfigError, EvaError, user_error
from eva_ros.models.backend import BACKENDS
from eva_ros.nodes.demo import (
    FLIGHT_TTC_S,
    RANGES,
    WINDOW_NS,
    Listener,
    Truth,
    _start,
    _stop,
    _tail,
    larger_axis_sd,
    sensor_topics,
    trust_table,
)
from eva_ros.topics import COLLISION_ESTIMATE, resolved

PROG = 'bench_planner'
ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MODELS = ('track-evs', 'fusion')
DEFAULT_THROWS = 30
DEFAULT_SEED = 7001
"""A master seed the shipped models never saw (they were trained on seed 0)."""
DEFAULT_ROOMS = 10
MAX_DURATION_S = 1.3  # as the training set (tools/train_shipped.sh)
FAR_M = 0.5
CHI2_2DOF_1SIGMA = 2.30  # 68.3 % quantile of chi-square with 2 degrees of freedom
TARGET_MM, TARGET_MS = 200.0, 100.0
END_WAIT_S = 1.0  # after the replayer ends, the last windows are still on their way


class RunError(Exception):
    """One run (model, throw) failed: a node died or nothing arrived."""


@dataclass
class Throw:
    """The scored windows of one run: every window of the flight that reached the
    scorer, ``pred`` those with a prediction; errors NaN where there is none."""

    name: str
    category: str
    model: str
    tracker: bool = False
    stamps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # window ends, ns
    dist: np.ndarray = field(default_factory=lambda: np.zeros(0))  # true ball distance, m
    pred: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    pos_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ttc_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # trackers: the predicted windows' coverage (False where no estimate)
    in_ellipse: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    in_y: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    in_z: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    in_ttc: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    covered: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # has a covariance
    sd_m: np.ndarray = field(default_factory=lambda: np.zeros(0))  # its largest SD, m (or NaN)
    closest: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # kind CLOSEST_APPROACH
    # before the release (the hold and wind-up): predicted windows of them, and errors
    held: int = 0
    held_pred: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    held_pos_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    held_ttc_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    all_windows: int = 0  # every window that reached the scorer, flight or not
    diag: dict = field(default_factory=dict)
    wall_s: float = 0.0
    error: str = ''


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n\n')[0])
    p.add_argument('--model', action='append', default=None, metavar='M',
                   help='a shipped model (evs, evs-int8, rgb, fusion, fusion-int8, track-evs, '
                        'track-fusion) or a .pt / .onnx path; repeatable (default: '
                        f'{" and ".join(DEFAULT_MODELS)})')
    p.add_argument('--throws', type=int, default=None, metavar='N',
                   help=f'throws to simulate (default {DEFAULT_THROWS}); with --bags, the '
                        'first N bags (default: all)')
    p.add_argument('--seed', type=int, default=DEFAULT_SEED,
                   help=f'master seed of the simulated throws (default {DEFAULT_SEED}; the '
                        'training set is seed 0)')
    p.add_argument('--rooms', type=int, default=DEFAULT_ROOMS,
                   help=f'the throws share this many rooms of their seed (default '
                        f'{DEFAULT_ROOMS}; 0: a room each)')
    p.add_argument('--bags', type=Path, default=None, metavar='DIR',
                   help='score these bags instead of simulating: a bag folder, or a folder '
                        'of bag folders')
    p.add_argument('--cache', type=Path, default=None, metavar='DIR',
                   help='folder of the simulated throws (default data/planner_bench/'
                        'seed<S>_rooms<R>_n<N>)')
    p.add_argument('--rate', type=float, default=1.0, help='replay rate (default 1.0)')
    p.add_argument('--jobs', type=int, default=2, help='simulation processes (default 2)')
    p.add_argument('--backend', default='auto', choices=BACKENDS,
                   help="as the predictor's backend parameter (default %(default)s)")
    p.add_argument('--timeout', type=float, default=120.0,
                   help='give up on one run after S seconds (default 120)')
    return p


def check_args(args) -> None:
    """Raises ConfigError naming the bad option."""
    if args.throws is not None and args.throws < 1:
        raise ConfigError(f'--throws {args.throws} must be at least 1')
    if not (math.isfinite(args.rate) and 0.01 <= args.rate <= 100.0):
        raise ConfigError(f'--rate {args.rate:g} must be in [0.01, 100]')
    if args.jobs < 1:
        raise ConfigError(f'--jobs {args.jobs} must be at least 1')
    if args.rooms < 0:
        raise ConfigError(f'--rooms {args.rooms} must not be negative')
    if not args.timeout > 0:
        raise ConfigError(f'--timeout {args.timeout:g} must be positive')
    if args.seed < 0:
        raise ConfigError(f'--seed {args.seed} must not be negative')
    if args.bags is not None and args.cache is not None:
        raise ConfigError('--bags and --cache exclude each other')


# -- the throws ------------------------------------------------------------------------


def list_bags(folder: Path, limit: int | None) -> list[Path]:
    """The bag folders of ``folder`` (itself if it is one), sorted. Raises ConfigError."""
    if not folder.exists():
        raise ConfigError(f'--bags {str(folder)!r} does not exist')
    if folder.is_file() or (folder / 'metadata.yaml').is_file():
        bags = [folder]
    else:
        bags = sorted(p for p in folder.iterdir() if (p / 'metadata.yaml').is_file())
        if not bags:
            raise ConfigError(f'--bags {str(folder)!r} is no bag folder and holds none')
    return bags[:limit] if limit else bags


def simulated_bags(args) -> list[Path]:
    """The ``--throws`` throws of ``--seed`` / ``--rooms``: simulated once into the cache
    folder (``eva_ros simulate`` keeps bags that exist, so an interrupted run resumes).

    Raises RunError when the simulator fails."""
    from eva_ros.sim.cli import bag_name

    n = args.throws or DEFAULT_THROWS
    cache = args.cache or (ROOT / 'data' / 'planner_bench'
                           / f'seed{args.seed}_rooms{args.rooms}_n{n}')
    width = max(3, len(str(n - 1)))
    bags = [cache / bag_name(i, width) for i in range(n)]
    if not (_manifest_matches(cache / 'manifest.json', args.seed, n, args.rooms)
            and all((b / 'metadata.yaml').is_file() for b in bags)):
        # as tools/train_shipped.sh writes the training set, with another seed (and so
        # other rooms); the drone's raw Bayer frames, as the bundled bags
        cmd = [sys.executable, '-m', 'eva_ros.cli', 'simulate', '--out', str(cache),
               '--seed', str(args.seed), '--first', '0', '-n', str(n), '--total', str(n),
               '--rooms', str(args.rooms), '--max-duration', str(MAX_DURATION_S),
               '--rgb-encoding', 'bayer_rggb8', '--jobs', str(args.jobs), '--no-progress']
        print(f'simulating {n} throws: {shlex.join(cmd)}', flush=True)
        t0 = time.monotonic()
        done = subprocess.run(cmd, cwd=ROOT)
        if done.returncode:
            raise RunError(f'eva_ros simulate failed (exit {done.returncode})')
        print(f'simulated in {time.monotonic() - t0:.0f} s', flush=True)
    else:
        print(f'throws: {n} simulated before, in {cache}', flush=True)
    return bags


def _manifest_matches(path: Path, seed: int, n: int, rooms: int) -> bool:
    try:
        m = json.loads(path.read_text())
        return (m['seed'] == seed and m['total'] == n and m['config']['rooms'] == rooms
                and m['config']['max_duration'] == MAX_DURATION_S and len(m['recordings']) == n)
    except (OSError, ValueError, KeyError, TypeError):
        return False


def throw_class(bag: Path) -> str:
    """The simulator's category of a bag (inside / outside / miss), '-' for a bag
    without /eva/scenario (a real recording)."""
    from eva_ros.sim.bagio import read_scenario_json

    try:
        return str(read_scenario_json(bag)['scenario']['throw']['category'])
    except (BagError, KeyError, TypeError):
        return '-'


# -- one run -------------------------------------------------------------------------


class Estimates:
    """``~/collision_estimate`` on the demo Listener's node, by stamp (ns): (state, y, z,
    2x2 covariance, TTC s, TTC std s, whether the point is a closest approach)."""

    def __init__(self, listener: Listener):
        from eva_ros_msgs.msg import CollisionEstimate
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.listener = listener
        self.closest_approach = CollisionEstimate.CLOSEST_APPROACH
        self.by_stamp: dict[int, tuple] = {}
        self.sub = listener.node.create_subscription(
            CollisionEstimate, resolved(COLLISION_ESTIMATE), self._on_estimate,
            QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE))

    def _on_estimate(self, msg):
        s = Listener._ns(msg.header.stamp)
        cov = np.asarray(msg.point_covariance, np.float64).reshape(2, 2)
        with self.listener.lock:
            self.by_stamp[s] = (int(msg.state), msg.point.y, msg.point.z, cov,
                                msg.time_to_collision, msg.time_to_collision_std,
                                msg.kind == self.closest_approach)


def truths(bags: list[Path]) -> dict[Path, tuple[Truth, str]]:
    """Each bag's ground truth and class, read before any run.

    Raises BagError: a bag that cannot be opened or has no poses to score against."""
    out = {}
    for bag in bags:
        with Bag(bag) as opened:
            out[bag] = Truth(opened), throw_class(bag)
    return out


def run_one(bag: Path, truth: Truth, category: str, model: str, args, env: dict,
            logs: Path, topics: list[str]) -> Throw:
    """Predictor + replayer for one bag; this process scores; the replayer waits for the
    predictor on ``topics`` (:func:`eva_ros.nodes.demo.sensor_topics`). Raises RunError."""
    result = Throw(bag.name, category, model)
    log_p, log_r = logs / f'{model.replace("/", "_")}_{bag.name}_predictor.log', \
        logs / f'{model.replace("/", "_")}_{bag.name}_replayer.log'
    listener = Listener()
    estimates = Estimates(listener)
    predictor = replayer = None
    t_start = time.monotonic()
    deadline = t_start + args.timeout
    try:
        predictor = _start('eva_ros.nodes.predictor',
                           ['--model', model, '--backend', args.backend,
                            '--ros-args', '-p', 'use_sim_time:=true'], env, log_p)
        while listener.publisher_count() == 0:
            if predictor.poll() is not None:
                raise RunError(f'the predictor exited ({predictor.returncode}): '
                               f'{_tail(log_p, 1)}')
            if time.monotonic() > deadline:
                raise RunError('the predictor did not come up')
            time.sleep(0.05)
        # a tracker's estimate publisher is made with the point publisher: give its
        # discovery a moment, so the first windows' estimates are not lost
        grace = time.monotonic() + 0.5
        while estimates.sub.get_publisher_count() == 0 and time.monotonic() < grace:
            time.sleep(0.02)
        replayer = _start('eva_ros.nodes.replayer',
                          [str(bag), '--rate', str(args.rate), '--start-paused',
                           '--wait-for', *topics, '--wait-count', '2'],
                          env, log_r)
        if not listener.resume_when_matched(replayer, deadline):
            raise RunError(f'the replayer did not come up: {_tail(log_r, 1)}')
        end_wait = None
        while end_wait is None or time.monotonic() < end_wait:
            if replayer.poll() is not None and end_wait is None:
                end_wait = time.monotonic() + END_WAIT_S
            if predictor.poll() is not None:
                raise RunError(f'the predictor died ({predictor.returncode}): {_tail(log_p, 1)}')
            if time.monotonic() > deadline:
                raise RunError(f'timed out after {args.timeout:g} s')
            time.sleep(0.05)
        if replayer.returncode:
            raise RunError(f'the replayer failed ({replayer.returncode}): {_tail(log_r, 1)}')
        result.tracker = bool(estimates.by_stamp) or estimates.sub.get_publisher_count() > 0
        with listener.lock:
            points, ttcs = dict(listener.points), dict(listener.ttcs)
            est = dict(estimates.by_stamp)
            result.diag = dict(listener.diag)
    finally:
        _stop(replayer)
        _stop(predictor)
        listener.close()
    result.wall_s = time.monotonic() - t_start
    score(result, truth, points, ttcs, est)
    if not result.all_windows:
        raise RunError(f'no window reached the scorer; predictor log: {_tail(log_p, 1)}')
    return result


def score(result: Throw, truth: Truth, points: dict, ttcs: dict, est: dict) -> None:
    """Fill ``result`` from the received messages (stamp ns -> values) and the truth."""
    stamps = sorted((points.keys() & ttcs.keys()) | est.keys())
    result.all_windows = len(stamps)
    release = truth.release_ns
    rows, held = [], []
    for s in stamps:
        ty, tz, tttc, dist = truth.at(s)
        if not 0.0 < tttc <= FLIGHT_TTC_S:
            continue
        if release is not None and s - WINDOW_NS < release:  # the window starts in the hand
            if s in points and s in ttcs:
                y, z = points[s]
                held.append((1.0, math.hypot(y - ty, z - tz) * 1e3, abs(ttcs[s] - tttc) * 1e3))
            else:
                held.append((0.0, math.nan, math.nan))
            continue
        row = [dist, False, math.nan, math.nan, False, False, False, False, False, math.nan,
               False]
        result.stamps = np.append(result.stamps, np.int64(s))
        if s in points and s in ttcs:
            y, z = points[s]
            row[1:4] = True, math.hypot(y - ty, z - tz) * 1e3, abs(ttcs[s] - tttc) * 1e3
            e = est.get(s)
            if e is not None and e[0] != 0 and np.all(np.isfinite(e[3])):  # not NO_BALL
                _, ey, ez, cov, ettc, sd, closest = e
                d = np.array([ey - ty, ez - tz])
                try:
                    d2 = float(d @ np.linalg.solve(cov, d))
                except np.linalg.LinAlgError:
                    d2 = math.inf
                row[4:10] = (d2 <= CHI2_2DOF_1SIGMA, abs(d[0]) <= math.sqrt(cov[0, 0]),
                             abs(d[1]) <= math.sqrt(cov[1, 1]), abs(ettc - tttc) <= sd, True,
                             larger_axis_sd(cov))
                row[10] = closest
        rows.append(row)
    h = np.array(held, dtype=np.float64).reshape(-1, 3)
    result.held, result.held_pred = len(h), h[:, 0] > 0
    result.held_pos_mm, result.held_ttc_ms = h[:, 1], h[:, 2]
    a = np.array(rows, dtype=np.float64).reshape(-1, 11)
    result.dist, result.pred = a[:, 0], a[:, 1] > 0
    result.pos_mm, result.ttc_ms = a[:, 2], a[:, 3]
    result.in_ellipse, result.in_y, result.in_z, result.in_ttc, result.covered = \
        (a[:, k] > 0 for k in range(4, 9))
    result.sd_m = a[:, 9]
    result.closest = a[:, 10] > 0


# -- printing --------------------------------------------------------------------------


def _mean(x: np.ndarray) -> str:
    return f'{np.mean(x):.0f}' if x.size else '-'


def _pct(sel: np.ndarray, of: np.ndarray) -> str:
    return f'{100.0 * sel.sum() / of.sum():.0f}' if of.sum() else '-'


THROW_HEADER = (f'{"throw":<12} {"class":<8} {"pred/win":>9} {"pos mm":>7} {"TTC ms":>7} '
                f'{">0.5m pos":>9} {"TTC":>5} {"cov2d %":>7} {"held":>7} {"lat p50":>7} '
                f'{"drops":>5} {"wall s":>6}')


def throw_line(r: Throw) -> str:
    if r.error:
        return f'{r.name:<12} {r.category:<8} FAILED: {r.error}'
    p = r.pred
    far = p & (r.dist >= FAR_M)
    cov = _pct(r.in_ellipse & r.covered, r.covered) if r.tracker else ''
    return (f'{r.name:<12} {r.category:<8} {f"{p.sum()}/{p.size}":>9} '
            f'{_mean(r.pos_mm[p]):>7} {_mean(r.ttc_ms[p]):>7} {_mean(r.pos_mm[far]):>9} '
            f'{_mean(r.ttc_ms[far]):>5} {cov:>7} {f"{r.held_pred.sum()}/{r.held}":>7} '
            f'{r.diag.get("latency p50 ms", "-"):>7} '
            f'{r.diag.get("dropped windows", "-"):>5} {r.wall_s:6.1f}')


def summary(model: str, runs: list[Throw]) -> None:
    ok = [r for r in runs if not r.error]
    print(f'\n== {model}: {len(ok)} of {len(runs)} throws scored'
          + ('' if not ok or not ok[0].tracker else ' (tracker: predicts while it tracks '
             'or coasts)'))
    if not ok:
        return
    cat = np.concatenate([np.full(r.pred.size, r.category, object) for r in ok])
    dist = np.concatenate([r.dist for r in ok])
    pred = np.concatenate([r.pred for r in ok])
    pos = np.concatenate([r.pos_mm for r in ok])
    ttc = np.concatenate([r.ttc_ms for r in ok])
    print('windows of the flight (true TTC in (0, 3] s, from the release on), errors over '
          'the predicted ones, all throws pooled:')
    print(f'{"windows":>16} {"pred/win":>11} {"pos mean mm":>11} {"median":>7} '
          f'{"TTC mean ms":>11} {"median":>7}')
    rows = [('all', np.ones_like(pred))]
    rows += [(f'{lo:.1f}+ m' if math.isinf(hi) else f'{lo:.1f}-{hi:.1f} m',
              (dist >= lo) & (dist < hi)) for lo, hi in RANGES]
    rows.append((f'beyond {FAR_M:.1f} m', dist >= FAR_M))
    classes = sorted(set(cat) - {'-'})
    rows += [(f'class {c}', cat == c) for c in classes]
    rows += [(f'{c} >{FAR_M:.1f} m', (cat == c) & (dist >= FAR_M)) for c in classes]
    for label, sel in rows:
        p = sel & pred
        if not p.any():
            print(f'{label:>16} {f"0/{sel.sum()}":>11}')
            continue
        print(f'{label:>16} {f"{p.sum()}/{sel.sum()}":>11} {pos[p].mean():11.0f} '
              f'{np.median(pos[p]):7.0f} {ttc[p].mean():11.0f} {np.median(ttc[p]):7.0f}')
    if ok[0].tracker:
        covered = np.concatenate([r.covered for r in ok])
        parts = [(name, np.concatenate([getattr(r, key) for r in ok]))
                 for name, key in (('2-D ellipse (d^2 <= 2.30)', 'in_ellipse'),
                                   ('y within 1 std', 'in_y'), ('z within 1 std', 'in_z'),
                                   ('TTC within 1 std', 'in_ttc'))]
        print(f'1-sigma coverage of collision_estimate on {covered.sum()} predicted windows '
              '(68 % if the uncertainty is right): '
              + ', '.join(f'{name} {_pct(x & covered, covered)} %' for name, x in parts))
        far = covered & (dist >= FAR_M)
        print(f'  beyond {FAR_M:.1f} m ({far.sum()} windows; the windows the calibration, '
              'TrackerConfig.output_sigma_scale, was fitted on): '
              + ', '.join(f'{name} {_pct(x & far, far)} %' for name, x in parts))
        sd = np.concatenate([r.sd_m for r in ok])
        print(trust_table(pred & covered, sd, pos, ttc))
        closest = np.concatenate([r.closest for r in ok]) & covered
        crossing = covered & ~closest
        print(f'what the predicted points were (collision_estimate kind): '
              f'{crossing.sum()} crossings of the drone\'s plane'
              + (f' ({pos[crossing].mean():.0f} mm / {ttc[crossing].mean():.0f} ms)'
                 if crossing.any() else '')
              + f', {closest.sum()} closest approaches'
              + (f' ({pos[closest].mean():.0f} mm / {ttc[closest].mean():.0f} ms)'
                 if closest.any() else ''))
    held = sum(r.held for r in ok)
    if held:
        h_pred = np.concatenate([r.held_pred for r in ok])
        h_pos = np.concatenate([r.held_pos_mm for r in ok])[h_pred]
        h_ttc = np.concatenate([r.held_ttc_ms for r in ok])[h_pred]
        print(f'before the release (the hold and wind-up, not scored above): '
              f'{h_pred.sum()} of {held} windows predicted'
              + (f', {h_pos.mean():.0f} mm / {h_ttc.mean():.0f} ms off the collision that '
                 'followed' if h_pred.any() else ''))
    drops = [r.diag.get('dropped windows') for r in ok]
    lat = [r.diag.get('latency p50 ms') for r in ok]
    print(f'predictor diagnostics (last per throw): dropped windows '
          f'{sum(int(d) for d in drops if str(d).isdigit())}, latency p50 ms per throw '
          f'{_range(lat)}')
    if pred.any():
        m_pos, m_ttc = pos[pred].mean(), ttc[pred].mean()
        met = m_pos <= TARGET_MM and m_ttc <= TARGET_MS
        print(f'target {TARGET_MM:.0f} mm / {TARGET_MS:.0f} ms (mean, the flight\'s windows): '
              f'{m_pos:.0f} mm / {m_ttc:.0f} ms on {pred.sum()} of {pred.size} windows, '
              f'{"met" if met else "NOT met"}')


def side_by_side(results: dict[str, list[Throw]]) -> None:
    """Each pair of models on the flight's windows beyond FAR_M that both predicted (a
    tracker predicts only while it tracks, the paper's models every window)."""
    names = list(results)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            pos_a, ttc_a, pos_b, ttc_b = [], [], [], []
            for ra, rb in zip(results[a], results[b], strict=True):
                if ra.error or rb.error:
                    continue
                fa = {int(s): k for k, s in enumerate(ra.stamps)
                      if ra.pred[k] and ra.dist[k] >= FAR_M}
                for k, s in enumerate(rb.stamps):
                    j = fa.get(int(s))
                    if j is not None and rb.pred[k]:
                        pos_a.append(ra.pos_mm[j])
                        ttc_a.append(ra.ttc_ms[j])
                        pos_b.append(rb.pos_mm[k])
                        ttc_b.append(rb.ttc_ms[k])
            if pos_a:
                print(f'\nside by side, beyond {FAR_M:.1f} m, the {len(pos_a)} windows both '
                      f'predicted: {a} {np.mean(pos_a):.0f} mm / {np.mean(ttc_a):.0f} ms, '
                      f'{b} {np.mean(pos_b):.0f} mm / {np.mean(ttc_b):.0f} ms')


def _range(values) -> str:
    x = [float(v) for v in values if _is_number(v)]
    return f'{min(x):.2f}-{max(x):.2f}' if x else '-'


def _is_number(v) -> bool:
    try:
        float(v)
    except (TypeError, ValueError):
        return False
    return True


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f'load average {one:.2f} / {five:.2f} / {fifteen:.2f} (1 / 5 / 15 min)'


# -- main ------------------------------------------------------------------------------


def run(args) -> int:
    from eva_ros.nodes.dds import use_large_shm_segments
    from eva_ros.runtime.engine import resolve_model

    check_args(args)
    models = args.model or list(DEFAULT_MODELS)
    for m in models:
        resolve_model(m)  # ModelLoadError: a missing model is named before any work
    bags = list_bags(args.bags, args.throws) if args.bags is not None else []
    print(f'command: {shlex.join([sys.executable, *sys.argv])}')
    print(f'machine: {os.cpu_count()} cores, {_load()}', flush=True)
    if args.bags is not None:
        print(f'throws: {len(bags)} bag(s) from {args.bags}')
    else:
        bags = simulated_bags(args)
        print(f'throws: seed {args.seed}, ' + (f'{args.rooms} rooms' if args.rooms else
                                               'a room each')
              + ' (the shipped models: seed 0, recordings 0-299, 10 rooms)')
    truth = truths(bags)
    # A domain of its own, discovery on this host only (as the demo and the tests).
    domain = os.environ.get('EVA_BENCH_DOMAIN') or str(random.SystemRandom().randrange(100, 200))
    os.environ['ROS_DOMAIN_ID'] = domain
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    use_large_shm_segments()  # here and in the two nodes, as the demo
    env = dict(os.environ)
    logs = Path(tempfile.mkdtemp(prefix='eva_planner_bench_'))
    print(f'ROS_DOMAIN_ID={domain}, replay rate {args.rate:g}, logs in {logs}', flush=True)
    failed = 0
    results: dict[str, list[Throw]] = {}
    topics = {model: sensor_topics(model, args.backend) for model in models}
    for model in models:
        print(f'\n-- {model}\n{THROW_HEADER}', flush=True)
        runs = results.setdefault(model, [])
        for bag in bags:
            try:
                r = run_one(bag, *truth[bag], model, args, env, logs, topics[model])
            except RunError as exc:
                r = Throw(bag.name, truth[bag][1], model, error=str(exc))
                failed += 1
            runs.append(r)
            print(throw_line(r), flush=True)
            if r.error.startswith('the predictor exited'):
                print(f'{model}: the predictor does not start; the other throws skipped',
                      flush=True)
                break
    for model, runs in results.items():
        summary(model, runs)
    side_by_side(results)
    print(f'\nmachine at the end: {_load()}')
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except EvaError as exc:
        return user_error(PROG, exc)
    except RunError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
