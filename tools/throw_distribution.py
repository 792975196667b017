#!/usr/bin/env python3
"""The simulated throws against what is known of the real ABCD set, as markdown tables.

Per throw it reads the bag's ``/eva/scenario`` (what was drawn: speed, flight length,
elevation, release, launch velocity) and its Vicon poses; it labels the poses the way the
dataset builder does (``eva_ros.learn.labels.find_collision``, rule 'plane'), flies the
scenario's throw again without noise (``eva_ros.sim.recording.ball_trajectory``: the
whole flight, also where a recording was trimmed to ``max_duration``) and applies the
reference code's cut to the poses (:func:`reference_cut`). It draws the scenario again
with the barrier, the throw's ABCD twin (:func:`abcd_twin`), for a geometric estimate of
the windows in view in the paper's set-up. Per window it reads the dataset cache: TTC and
whether the ball centre is in the event camera's view. It prints the
distributions (:class:`Summary`: min, 5 %, median, 95 %, max), the readings of "speed" and
"elevation" the real figures could stand for, the collision points against the real
labels' normalisation range, the trajectories against the real dataset plot's height
band, and the share of windows with the ball in view. docs/simulator.md ("Throw
distribution against the real set") discusses the figures:

    .venv/bin/python tools/throw_distribution.py --sim data/sim --cache data/cache

A progress line per 50 bags goes to stderr; the tables go to stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from eva_ros.bag.poses import read_poses
from eva_ros.bag.reader import Bag
from eva_ros.errors import BagError, EvaError, user_error
from eva_ros.learn.dataset import BuildParams, Cache, ball_targets
from eva_ros.learn.labels import LabelConfig, find_collision
from eva_ros.sim.physics import Trajectory
from eva_ros.sim.recording import ball_trajectory
from eva_ros.sim.scenario import Scenario, from_dict, room_seed, sample_scenario
from eva_ros.topics import SCENARIO
from eva_ros.track.camera import CameraModel

REAL_SPEED = (0.33, 7.74)
"""Ball speed of the ABCD throws (m/s), the paper's 0.329-7.739."""
REAL_LENGTH = (0.50, 2.47)
"""Flight length of the ABCD throws (m), the paper's 0.502-2.469."""
REAL_ELEVATION = (0.017, 2.009)
""""Elevation" of the ABCD throws (m), the paper's figure (its definition is not given)."""
# The reference code normalises its label, drone minus collision point in the Vicon
# world's axes (mm), to these bounds (y -459.5..593.4, z -553.5..581.6). Its ball comes
# from -X, ours from +x: with both worlds right-handed and z up, its axes are ours turned
# half a turn about z, so our label (collision minus drone, y and z of base_link) has
# y = its delta y and z = minus its delta z.
REAL_LABEL_Y = (-0.4595156, 0.5934048)
"""The real labels' y range in our label's axes (m), for a world turned about z."""
REAL_LABEL_Y_MIRRORED = (-0.5934048, 0.4595156)
"""The same for a mirrored world (its y along ours): the y convention is not known."""
REAL_LABEL_Z = (-0.5816352, 0.5535490)
"""The real labels' z range in our label's axes (m)."""
REAL_MAX_TTC = 0.5501083
"""Largest TTC (s) of the real labels' normalisation range: about the longest kept span."""
REAL_BAND = (-0.75, 1.5)
"""Ball heights (m, relative to the drone) between which the real dataset plot's
trajectories lie (read off the plot: approximate)."""
REFERENCE_SAMPLES = 45
"""The reference code keeps the last 45 pose samples up to the collision."""
REFERENCE_CUT_X = 0.30
"""The reference code cuts the poses after the first sample closer than this (m) to the
drone along x (its barrier, 300 mm in front)."""
PROTOCOL_TTC = 0.22
"""TTC (s) spanned by 45 samples at the simulator's 200 Hz: the paper's protocol here."""
TTC_RANGES = ((PROTOCOL_TTC, 'TTC <= 0.22 s'), (0.55, 'TTC <= 0.55 s'),
              (math.inf, 'all windows'))
"""Upper TTC bounds (s) of the visibility columns."""
ELEVATION_BINS = ((0.0, 0.1), (0.1, 0.5), (0.5, math.inf))
"""Elevation classes (m) of the visibility rows: flat, medium, lobs."""
WINDOW_S = BuildParams.window_us * 1e-6
"""Window length (s) of the geometric in-view estimate: the dataset builder's default."""
PROGRESS_EVERY = 50
FLIGHT_STEP = 1e-3
"""Sampling step (s) of the re-flown trajectory."""


# ----------------------------------------------------------------------------- statistics

@dataclasses.dataclass(frozen=True)
class Summary:
    """Min, 5th percentile, median, 95th percentile, max of a sample (its units);
    percentiles by linear interpolation between order statistics (numpy's default)."""

    lo: float
    p5: float
    median: float
    p95: float
    hi: float

    @classmethod
    def of(cls, x: Sequence[float] | np.ndarray) -> Summary:
        """The summary of the finite values of ``x`` (all NaN when none is finite)."""
        a = np.asarray(x, np.float64).ravel()
        a = a[np.isfinite(a)]
        if not a.size:
            return cls(*([math.nan] * 5))
        q = np.percentile(a, [0, 5, 50, 95, 100])
        return cls(*(float(v) for v in q))


def outside(x: Sequence[float] | np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Whether each value of ``x`` lies below ``lo`` or above ``hi`` (bool array)."""
    a = np.asarray(x, np.float64)
    return (a < lo) | (a > hi)


def share(mask: Sequence[bool] | np.ndarray) -> float:
    """Share of the set entries of ``mask`` (NaN for an empty one)."""
    m = np.asarray(mask, bool)
    return float(m.mean()) if m.size else math.nan


def leaves_band(lowest: Sequence[float] | np.ndarray, highest: Sequence[float] | np.ndarray,
                band: tuple[float, float]) -> tuple[float, float, float]:
    """Shares of trajectories whose lowest point lies below ``band[0]``, whose highest
    lies above ``band[1]``, and that do either, among those with both finite (NaN for
    none)."""
    lo, hi = np.asarray(lowest, np.float64), np.asarray(highest, np.float64)
    finite = np.isfinite(lo) & np.isfinite(hi)
    lo, hi = lo[finite], hi[finite]
    if not lo.size:
        return math.nan, math.nan, math.nan
    below, above = lo < band[0], hi > band[1]
    return float(below.mean()), float(above.mean()), float((below | above).mean())


def reference_cut(rel: np.ndarray, samples: int = REFERENCE_SAMPLES,
                  cut_x: float = REFERENCE_CUT_X) -> tuple[int, int]:
    """The reference code's label and cut (its flight.py) on ball positions relative to the
    drone (n, 3), m, in time order, x towards the thrower: the poses end at the first one
    closer than ``cut_x`` along x (all when none is); the collision is the sample with the
    smallest horizontal (x, y) distance to the drone among them; the last ``samples`` up to
    it are kept. Returns (index of the collision, index of the first kept sample).

    Raises ValueError with fewer than ``samples`` poses up to the collision (the
    reference code then fails too).
    """
    rel = np.asarray(rel, np.float64)
    close = np.flatnonzero(rel[:, 0] < cut_x)
    end = int(close[0]) + 1 if close.size else len(rel)
    collision = int(np.argmin(np.hypot(rel[:end, 0], rel[:end, 1])))
    if collision + 1 < samples:
        raise ValueError(f'{collision + 1} poses up to the collision, {samples} needed')
    return collision, collision - samples + 1


def visible_share(visible: np.ndarray, mask: np.ndarray) -> tuple[float, int]:
    """(share of the windows in ``mask`` whose ``visible`` is set, their number); the
    share is NaN for no window."""
    n = int(np.count_nonzero(mask))
    return (float(np.count_nonzero(visible & mask)) / n if n else math.nan), n


def window_midpoints(t_first: float, t_collision: float, window: float) -> np.ndarray:
    """Midpoints (s) of the windows of length ``window`` s that end at the collision and
    every ``window`` s before it, back to the last one starting at or after ``t_first``
    (s), newest first; their TTCs are ``t_collision - mid - window / 2``."""
    n = int(math.floor((t_collision - t_first) / window + 1e-9))
    return t_collision - window * (np.arange(max(n, 0)) + 0.5)


# ----------------------------------------------------------------------------- reading

@dataclasses.dataclass(frozen=True, eq=False)
class WindowViews:
    """Geometric windows of one throw (:func:`window_midpoints`): TTC (s) and whether the
    ball centre is in the event camera's view at the window's midpoint (the cache's rule,
    ``eva_ros.learn.dataset.ball_targets``, on the noise-free trajectory)."""

    ttc: np.ndarray
    visible: np.ndarray


def _views(scenario: Scenario, traj: Trajectory, t_first: float,
           t_collision: float) -> WindowViews:
    mid = window_midpoints(t_first, t_collision, WINDOW_S)
    if not mid.size:
        return WindowViews(np.zeros(0), np.zeros(0, bool))
    pos, _ = traj.sample(mid)
    cam = scenario.event_camera
    meta = {'event_camera': {k: getattr(cam, k) for k in
                             ('width', 'height', 'fx', 'fy', 'cx', 'cy', 'position', 'rpy')}}
    stamps = np.round(mid[::-1] * 1e9).astype(np.int64)  # increasing, as ball_targets wants
    seen = ball_targets(CameraModel.from_meta(meta), stamps, stamps, pos[::-1], stamps,
                        np.zeros_like(pos))[0][::-1]
    return WindowViews(t_collision - mid - WINDOW_S / 2, np.asarray(seen, bool))


@dataclasses.dataclass(frozen=True, eq=False)
class Twin:
    """A throw's ABCD twin (:func:`abcd_twin`): its label (m, base_link, collision minus
    drone) and its windows."""

    collision_y: float
    collision_z: float
    views: WindowViews


def abcd_twin(scenario: Scenario, run_seed: int, index: int) -> Twin | None:
    """The same throw in the ABCD set-up: the scenario of recording ``index`` of a run
    with master seed ``run_seed`` drawn again from its seed with ``barrier=True`` (the
    same draws, the aim point moved onto the sheet), labelled by rule 'barrier' from
    noise-free poses at the Vicon rate. None when drawing it again with the recorded
    config does not give the recorded scenario (another run seed or index: the barrier
    one would not be its twin)."""
    config = scenario.config
    room = room_seed(run_seed, index % config.rooms) if config.rooms else None
    if sample_scenario(scenario.seed, scenario.throw.category, config, room) != scenario:
        return None
    twin = sample_scenario(scenario.seed, scenario.throw.category,
                           dataclasses.replace(config, barrier=True), room)
    traj, _ = ball_trajectory(twin)
    hz = config.vicon_hz
    t = np.arange(math.ceil(twin.t_start * hz - 1e-9), math.floor(twin.t_end * hz) + 1) / hz
    pos, _ = traj.sample(t)
    barrier_x = twin.barrier.x if twin.barrier else None
    col = find_collision(t, pos, np.zeros(3),
                         config=LabelConfig(rule='barrier', barrier_x=barrier_x))
    return Twin(col.point[1], col.point[2],
                _views(twin, traj, max(twin.throw.t_release, twin.t_start), col.t))


@dataclasses.dataclass(frozen=True, eq=False)
class ThrowFacts:
    """One simulated throw (m, m/s, s; heights relative to the drone's origin, the label
    in base_link: collision minus drone)."""

    name: str
    category: str
    speed: float
    """Drawn: mean horizontal speed, flight length / drag-free flight time."""
    flight_length: float
    """Drawn: horizontal distance release -> aim point."""
    elevation: float
    """Drawn: drag-free apex above the higher of release and aim point."""
    launch_speed: float
    impact_speed: float
    """Ball speed at the label's collision."""
    release_x: float
    """Release distance in front of the drone (along x)."""
    release_z: float
    approach_deg: float
    """Angle (deg) between the x axis and the horizontal line from the release to the
    label's collision point (0: straight at the drone's face)."""
    collision_y: float
    collision_z: float
    flight_time: float
    """Release to the label's collision."""
    apex: float
    """Highest point of the flight (release to collision), re-flown without noise."""
    lowest: float
    last_055_lowest: float
    """Lowest point in the last 0.55 s before the collision (the flight only)."""
    last_055_highest: float
    reference_y: float
    """The reference code's collision point (:func:`reference_cut`) on the poses; this
    and the other reference fields are NaN (stamps None) where its cut fails."""
    reference_z: float
    reference_lowest: float
    """Lowest pose of the reference code's kept samples."""
    reference_highest: float
    reference_t_ns: int | None
    """Stamp of the reference code's collision sample (ns)."""
    reference_first_ns: int | None
    """Stamp of its first kept sample (ns)."""
    label_t_ns: int
    """The label's collision time (ns, ROS time)."""
    views: WindowViews
    """Geometric windows of the recording as it is (no barrier), for checking the
    estimate against the cache."""
    twin: Twin | None
    """Its ABCD twin (:func:`abcd_twin`)."""


def _scenario(bag: Bag) -> dict:
    for m in bag.messages([SCENARIO.name]):
        return json.loads(m.msg.data)['scenario']
    raise BagError(f'bag {str(bag.path)!r} has no {SCENARIO.name} message')


def throw_facts(path: Path, run_seed: int | None = None) -> ThrowFacts:
    """The facts of the simulated throw in bag folder ``path`` (``throw_<index>``) of a
    run with master seed ``run_seed`` (None: no ABCD twin).

    Raises BagError for a bag that cannot be read or has no scenario, ConfigError for a
    scenario that does not load, WindowError for poses that do not label.
    """
    with Bag(path) as bag:
        doc = _scenario(bag)
        poses = read_poses(bag)
    scenario = from_dict(doc)
    th = scenario.throw
    col = find_collision(poses.t, poses.ball, poses.drone, poses.drone_quat)
    label_t_ns = poses.t0_ns + round(col.t * 1e9)
    # the simulation clock: ROS time = host_start_ns + tau
    t_col = (label_t_ns - scenario.host_start_ns) * 1e-9
    traj, _ = ball_trajectory(scenario)
    tau = np.append(np.arange(th.t_release, t_col, FLIGHT_STEP), t_col)
    pos, vel = traj.sample(tau)
    z = pos[:, 2]
    last = tau >= t_col - 0.55
    rel = poses.ball - poses.drone
    stamps = poses.ball_samples.stamp_ns
    try:
        i_col, i_first = reference_cut(rel)
        kept = rel[i_first:i_col + 1]
        ref_t: int | None = int(stamps[i_col])
        ref_first: int | None = int(stamps[i_first])
    except ValueError:  # a throw that never comes closer than at its start (sideways)
        kept, ref_t, ref_first = np.full((1, 3), np.nan), None, None
    release = np.asarray(th.release)
    dx, dy = release[0] - col.point[0], release[1] - col.point[1]
    views = _views(scenario, traj, max(th.t_release, scenario.t_start), t_col)
    index = path.name.rpartition('_')[2]
    twin = (abcd_twin(scenario, run_seed, int(index))
            if run_seed is not None and index.isdigit() else None)
    return ThrowFacts(
        name=path.name, category=th.category, speed=th.speed,
        flight_length=th.flight_length, elevation=th.elevation,
        launch_speed=float(np.linalg.norm(th.launch_velocity)),
        impact_speed=float(np.linalg.norm(vel[-1])), release_x=th.release[0],
        release_z=th.release[2], approach_deg=math.degrees(math.atan2(abs(dy), dx)),
        collision_y=col.point[1], collision_z=col.point[2],
        flight_time=t_col - th.t_release, apex=float(z.max()), lowest=float(z.min()),
        last_055_lowest=float(z[last].min()), last_055_highest=float(z[last].max()),
        reference_y=float(kept[-1, 1]), reference_z=float(kept[-1, 2]),
        reference_lowest=float(kept[:, 2].min()), reference_highest=float(kept[:, 2].max()),
        reference_t_ns=ref_t, reference_first_ns=ref_first,
        label_t_ns=int(label_t_ns), views=views, twin=twin,
    )  # fmt: skip


def read_throws(sim: Path, progress: Callable[[str], None]) -> list[ThrowFacts]:
    """The facts of every bag folder ``throw_*`` under ``sim``, in name order.

    The run's master seed comes from ``sim/manifest.json`` (``seed``; without it, no
    ABCD twins). Raises BagError when there is none, else as :func:`throw_facts`.
    """
    folders = sorted(p for p in sim.glob('throw_*') if p.is_dir())
    if not folders:
        raise BagError(f'no throw_* bag folders under {str(sim)!r}')
    manifest = sim / 'manifest.json'
    run_seed = json.loads(manifest.read_text()).get('seed') if manifest.is_file() else None
    out = []
    for i, folder in enumerate(folders, 1):
        out.append(throw_facts(folder, run_seed))
        if i % PROGRESS_EVERY == 0 or i == len(folders):
            progress(f'read {i} / {len(folders)} bags')
    return out


# ----------------------------------------------------------------------------- tables

def _f(v: float, digits: int = 2) -> str:
    return 'n/a' if not math.isfinite(v) else f'{v:.{digits}f}'


def _pct(v: float) -> str:
    return 'n/a' if not math.isfinite(v) else f'{100 * v:.0f} %'


Row = tuple[str, np.ndarray, tuple[float, float] | None, str]
"""A summary row: name, values, the real set's range (None: not known), its note."""


def _range(r: tuple[float, float]) -> str:
    lo, hi = (f'{v:.3f}'.rstrip('0').rstrip('.') for v in r)
    if math.isinf(r[0]):
        return f'<= {hi}'
    return f'>= {lo}' if math.isinf(r[1]) else f'{lo} to {hi}'


def _summary_table(rows: Sequence[Row]) -> list[str]:
    out = ['| quantity | min | 5 % | median | 95 % | max | real set | outside it |',
           '|---|---:|---:|---:|---:|---:|---|---:|']
    for name, x, real, note in rows:
        s = Summary.of(x)
        finite = x[np.isfinite(x)]
        text = ' '.join(v for v in (_range(real) if real else '', note) if v)
        out_share = _pct(share(outside(finite, *real))) if real else ''
        out.append(f'| {name} | {_f(s.lo)} | {_f(s.p5)} | {_f(s.median)} | {_f(s.p95)} '
                   f'| {_f(s.hi)} | {text} | {out_share} |')
    return out


def distribution_tables(throws: Sequence[ThrowFacts]) -> list[str]:
    """The markdown lines of the per-throw tables."""
    def a(field: str) -> np.ndarray:
        return np.array([getattr(t, field) for t in throws], np.float64)

    def twin(field: str) -> np.ndarray:
        return np.array([getattr(t.twin, field) if t.twin else math.nan for t in throws])

    top, bottom = (-math.inf, REAL_BAND[1]), (REAL_BAND[0], math.inf)
    drawn_top = np.maximum(a('release_z'), a('collision_z'))
    kept_s = np.array([math.nan if t.reference_t_ns is None or t.reference_first_ns is None
                       else (t.reference_t_ns - t.reference_first_ns) * 1e-9 for t in throws])
    no_cut = [t.name for t in throws if t.reference_t_ns is None]
    out = [f'### Throws ({len(throws)} bags)', '',
           'm, m/s, s; heights relative to the drone origin; "flight": release to the '
           "label's collision (rule 'plane', x = 0), re-flown without noise; \"kept\": "
           "the reference code's last 45 poses up to its collision (cut 0.3 m in front); "
           "\"ABCD twin\": the same draws with the barrier, aimed at the sheet, rule "
           "'barrier'. \"outside it\": share of the throws outside the real range.", '']
    out += _summary_table([
        ('speed, mean horizontal (drawn)', a('speed'), REAL_SPEED, ''),
        ('flight length, horizontal (drawn)', a('flight_length'), REAL_LENGTH, ''),
        ('elevation (drawn: apex above the higher end)', a('elevation'), REAL_ELEVATION, ''),
        ('apex = highest point of the flight', a('apex'), top, '(plot band top)'),
        ('lowest point of the flight', a('lowest'), bottom, '(plot band bottom)'),
        ('highest point, kept', a('reference_highest'), top, '(plot band top)'),
        ('lowest point, kept', a('reference_lowest'), bottom, '(plot band bottom)'),
        ('collision y (label)', a('collision_y'), REAL_LABEL_Y, ''),
        ('collision z (label)', a('collision_z'), REAL_LABEL_Z, ''),
        ("collision y (reference code's rule)", a('reference_y'), REAL_LABEL_Y, ''),
        ("collision z (reference code's rule)", a('reference_z'), REAL_LABEL_Z, ''),
        ('collision y (ABCD twin)', twin('collision_y'), REAL_LABEL_Y, ''),
        ('collision z (ABCD twin)', twin('collision_z'), REAL_LABEL_Z, ''),
        ('release distance in front (x)', a('release_x'), None, 'not given'),
        ('horizontal approach angle from the x axis (deg)', a('approach_deg'), None,
         'not given'),
        ('flight duration', a('flight_time'), None, 'not given'),
        ('span of the kept poses', kept_s, (0.0, REAL_MAX_TTC), '(largest TTC)'),
    ])
    if no_cut:
        out += ['', f"The reference code's cut fails on {len(no_cut)} throw(s) (fewer than "
                f'{REFERENCE_SAMPLES} poses up to its collision: the ball is closest to the '
                f'drone horizontally near its start), left out of the "kept" and '
                f'"reference" rows: {", ".join(no_cut)}.']
    out += ['', '### Readings of "speed" and "elevation"', '']
    out += _summary_table([
        ('speed: mean horizontal (drawn)', a('speed'), REAL_SPEED, ''),
        ('speed: at launch', a('launch_speed'), REAL_SPEED, ''),
        ('speed: at the collision', a('impact_speed'), REAL_SPEED, ''),
        ('elevation: drawn (drag-free apex above the higher end)', a('elevation'),
         REAL_ELEVATION, ''),
        ('elevation: flown apex above the higher end', a('apex') - drawn_top,
         REAL_ELEVATION, ''),
        ('elevation: apex above the release', a('apex') - a('release_z'), REAL_ELEVATION,
         ''),
        ('elevation: apex above the collision point', a('apex') - a('collision_z'),
         REAL_ELEVATION, ''),
        ('elevation: apex above the drone', a('apex'), REAL_ELEVATION, ''),
        ('elevation: height range of the flight', a('apex') - a('lowest'), REAL_ELEVATION,
         ''),
        ('elevation: height range of the kept poses',
         a('reference_highest') - a('reference_lowest'), REAL_ELEVATION, ''),
    ])
    out += ['', "### Collision points outside the real labels' normalisation range", '',
            '| label | y outside | y outside (mirrored y) | z outside | either |',
            '|---|---:|---:|---:|---:|']
    for name, y, z in (("label (rule 'plane', x = 0)", a('collision_y'), a('collision_z')),
                       ("reference code's rule on the poses", a('reference_y'),
                        a('reference_z')),
                       ("ABCD twin (rule 'barrier')", twin('collision_y'),
                        twin('collision_z'))):
        finite = np.isfinite(y) & np.isfinite(z)
        y, z = y[finite], z[finite]
        out_y, out_z = outside(y, *REAL_LABEL_Y), outside(z, *REAL_LABEL_Z)
        out.append(f'| {name} | {_pct(share(out_y))} '
                   f'| {_pct(share(outside(y, *REAL_LABEL_Y_MIRRORED)))} '
                   f'| {_pct(share(out_z))} | {_pct(share(out_y | out_z))} |')
    out += ['', f'### Trajectories leaving the real plot\'s {REAL_BAND[0]:g} to '
            f'+{REAL_BAND[1]:g} m band', '',
            '| part of the trajectory | below | above | either |', '|---|---:|---:|---:|']
    for name, lo, hi in (('flight (release to collision)', a('lowest'), a('apex')),
                         ('flight, last 0.55 s', a('last_055_lowest'), a('last_055_highest')),
                         ("kept poses (the reference code's last 45)", a('reference_lowest'),
                          a('reference_highest'))):
        below, above, either = leaves_band(lo, hi, REAL_BAND)
        out.append(f'| {name} | {_pct(below)} | {_pct(above)} | {_pct(either)} |')
    return out


def visibility_tables(cache_dir: Path, throws: Sequence[ThrowFacts]) -> list[str]:
    """The markdown lines of the windows-in-view tables (cache windows of the throws).

    Raises ConfigError when ``cache_dir`` is no dataset cache.
    """
    cache = Cache(cache_dir)
    by_name = {t.name: t for t in throws}
    names = [r['name'] for r in cache.recordings]
    missing = sorted(set(names) - set(by_name))
    rec = np.asarray(cache.recording, np.int64)
    # windows in flight (the cache's samples): the hold and wind-up before the release left out
    known = np.array([n in by_name for n in names] or [False])[rec] & \
        np.asarray(cache.in_flight, bool)
    facts = [by_name.get(n) for n in names]
    ttc = np.asarray(cache.targets, np.float64)[:, 2]
    visible = np.asarray(cache.visible, bool)
    t_end = np.asarray(cache.t_end_ns, np.int64)

    def per_rec(f: Callable[[ThrowFacts], float]) -> np.ndarray:
        return np.array([f(t) if t else math.nan for t in facts] or [math.nan])[rec]

    category = np.array([t.category if t else '' for t in facts] or [''], object)[rec]
    elevation = per_rec(lambda t: t.elevation)

    def stamps(f: Callable[[ThrowFacts], int | None]) -> np.ndarray:  # -1: none
        return np.array([-1 if t is None or f(t) is None else f(t) for t in facts] or [-1],
                        np.int64)[rec]

    # the paper's protocol on these bags: windows ending within the reference's kept span
    first = stamps(lambda t: t.reference_first_ns)
    at = stamps(lambda t: t.reference_t_ns)
    in_kept = known & (at >= 0) & (t_end >= first) & (t_end <= at)
    groups = [(name, known & mask) for name, mask in _groups(category, elevation)]
    head = ' | '.join(label for _, label in TTC_RANGES)
    out = [f'### Windows with the ball centre in the event camera\'s view '
           f'({int(known.sum())} windows of {len(set(names) & set(by_name))} recordings)', '',
           "TTC by the label (rule 'plane'); share in view (windows).", '',
           f'| throws | {head} |', '|---|' + '---:|' * len(TTC_RANGES)]
    for name, mask in groups:
        cells = [visible_share(visible, mask & (ttc <= bound)) for bound, _ in TTC_RANGES]
        out.append(f'| {name} | ' + ' | '.join(f'{_pct(s)} ({n})' for s, n in cells) + ' |')
    s, n = visible_share(visible, in_kept)
    out += ['', f"The reference code's protocol on these bags (windows ending within its "
            f'kept poses, the last {REFERENCE_SAMPLES} up to its collision 0.3 m in front): '
            f'{_pct(s)} of {n} windows in view.']
    if missing:
        out += ['', f'{len(missing)} cache recordings have no bag here and are left out: '
                f'{", ".join(missing[:5])}{" ..." if len(missing) > 5 else ""}']
    return out + [''] + geometric_table(throws)


def _groups(category: np.ndarray, elevation: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """The rows of the in-view tables: all, each category, each elevation class."""
    groups = [('all throws', np.ones(len(category), bool))]
    groups += [(c, category == c) for c in ('inside', 'outside', 'miss')]
    groups += [(f'elevation {lo:g}-{hi:g} m' if math.isfinite(hi) else
                f'elevation >= {lo:g} m', (elevation >= lo) & (elevation < hi))
               for lo, hi in ELEVATION_BINS]
    return groups


def geometric_table(throws: Sequence[ThrowFacts]) -> list[str]:
    """The markdown lines of the geometric in-view estimate: the recordings as they are
    (to check it against the cache) and their ABCD twins (:func:`abcd_twin`)."""
    def rows(pick: Callable[[ThrowFacts], WindowViews | None], only_all: bool):
        chosen = [(t, v) for t in throws if (v := pick(t)) is not None]
        if not chosen:
            return []
        ttc = np.concatenate([v.ttc for _, v in chosen])
        seen = np.concatenate([v.visible for _, v in chosen])
        category = np.concatenate([np.full(v.ttc.size, t.category, object) for t, v in chosen])
        elevation = np.concatenate([np.full(v.ttc.size, t.elevation) for t, v in chosen])
        groups = _groups(category, elevation)
        return [(name, [visible_share(seen, mask & (ttc <= b)) for b, _ in TTC_RANGES],
                 len(chosen)) for name, mask in (groups[:1] if only_all else groups)]

    head = ' | '.join(label for _, label in TTC_RANGES)
    out = ['### Windows in view, geometric estimate', '',
           f'{WINDOW_S * 1e3:g} ms windows ending every {WINDOW_S * 1e3:g} ms before the '
           'collision, from the release; the ball centre at the midpoint projected into '
           'the recorded event camera; share in view (windows).', '',
           f'| set-up | throws | {head} |', '|---|---|' + '---:|' * len(TTC_RANGES)]
    for setup, pick, only_all in (
            ("no barrier, rule 'plane' (as recorded: the check)", lambda t: t.views, True),
            ("ABCD twin: barrier, rule 'barrier'",
             lambda t: t.twin.views if t.twin else None, False)):
        for name, cells, n in rows(pick, only_all):
            out.append(f'| {setup} ({n}) | {name} | '
                       + ' | '.join(f'{_pct(s)} ({k})' for s, k in cells) + ' |')
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--sim', default='data/sim', help='folder of simulated throw_* bags')
    ap.add_argument('--cache', default='data/cache', help='dataset cache of those bags')
    args = ap.parse_args(argv)
    try:
        throws = read_throws(Path(args.sim), lambda m: print(m, file=sys.stderr, flush=True))
        lines = distribution_tables(throws) + [''] + visibility_tables(Path(args.cache), throws)
    except EvaError as exc:
        return user_error('throw_distribution', exc)
    print('\n'.join(lines))
    return 0


if __name__ == '__main__':
    sys.exit(main())
