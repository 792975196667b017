"""Training tensors cached on disk: built once from bags, memory-mapped by training.

``eva_ros dataset BAG_OR_FOLDER... --out CACHE`` decodes each bag with the input
pipeline (:mod:`eva_ros.stream.input`: decode, 20 ms windows, pair with RGB frames),
labels every window from the recorded poses (:mod:`eva_ros.learn.labels`) and writes one
folder of ``.npy`` arrays, one row per window (all recordings concatenated):

====================  ======================  ========================================
``events.npy``        float16 (N, 80, 80)     event frame of the window, [-1, 1]
``rgb.npy``           uint8 (N, 3, 80, 80)    image paired with the window, stored as
                                              u = round((x + 1) * 127.5), x in [-1, 1]
``has_rgb.npy``       bool (N,)               False where no image was paired (read
                                              back as zeros, the input side's policy)
``targets.npy``       float32 (N, 3)          collision y, z (m, drone frame), TTC (s)
``distance.npy``      float32 (N,)            true ball-to-collision-point distance (m)
``recording.npy``     int32 (N,)              index into manifest ``recordings``
``window.npy``        int64 (N,)              window index on the sensor-time grid
``t_end_ns.npy``      int64 (N,)              window end, ROS time (ns)
``visible.npy``       bool (N,)               ball centre inside the event camera's view
                                              mid-window (True when the camera is unknown)
``ball_visible.npy``  bool (N,)               ball detector target: the ball centre is in
                                              front of the event camera and projects
                                              inside its image, mid-window
``ball_uv.npy``       float32 (N, 2)          its image position u (column), v (row) in
                                              full-resolution sensor px, sub-pixel; NaN
                                              where not ``ball_visible``
``ball_radius.npy``   float32 (N,)            its apparent radius f * 0.075 m / depth
                                              (px, f = (fx + fy) / 2); NaN where not
                                              ``ball_visible``
``in_flight.npy``     bool (N,)               the window starts after the ball left the
                                              hand (True where the release is unknown);
                                              False: the thrower's hold and wind-up
====================  ======================  ========================================

Training and evaluation take the windows in flight (:meth:`Cache.samples`): before the
release the collision is not yet decided. The windows before it (from version 3) are
there for the models that keep a state across windows: the tracker runs every window of a
recording, as the node does, so it meets the wind-up before the throw.

The ``ball_*`` arrays (:data:`BALL_ARRAYS`, from version 2; an older cache lacks them,
:attr:`Cache.has_ball_targets`) are computed by :func:`ball_targets` from the Vicon poses
at the window's mid time (ball and drone positions, the drone's orientation) and the
recording's camera, :meth:`eva_ros.track.camera.CameraModel.from_meta` of its metadata:
the scenario's event camera, or the default (simulated) camera where the bag has no
scenario (``visible`` is then all True while these use the default camera; each
recording's ``meta['ball_camera']`` in the manifest says 'scenario' or 'default').

Windows are stored singly; the 25 Hz variant stacks window i-1 and i of the same
recording at load time (:meth:`Cache.samples`), oldest first, as the input side does.

``manifest.json`` lists the recordings (name, split, windows), the builder
parameters, a fingerprint of every input file (size, mtime, SHA-256) and of the code
that makes the tensors and labels (:data:`CODE_MODULES`); its
``hash`` names the training data inside each checkpoint. Re-running with the same
inputs and parameters does nothing. The cache is built aside and renamed into place,
so an interrupted build never leaves a half-written cache.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from eva_ros.bag.poses import read_poses
from eva_ros.bag.reader import Bag
from eva_ros.errors import ConfigError, EvaError, user_error
from eva_ros.topics import COMPRESSED_IMAGES, EVENTS, IMAGES, SCENARIO

CACHE_FORMAT = 'eva_ros.cache'
CACHE_VERSION = 3
SIZE = 80
ARRAYS = {
    'events': (np.float16, (SIZE, SIZE)),
    'rgb': (np.uint8, (3, SIZE, SIZE)),
    'has_rgb': (np.bool_, ()),
    'targets': (np.float32, (3,)),
    'distance': (np.float32, ()),
    'recording': (np.int32, ()),
    'window': (np.int64, ()),
    't_end_ns': (np.int64, ()),
    'visible': (np.bool_, ()),
    'ball_visible': (np.bool_, ()),
    'ball_uv': (np.float32, (2,)),
    'ball_radius': (np.float32, ()),
    'in_flight': (np.bool_, ()),
}
BALL_ARRAYS = ('ball_visible', 'ball_uv', 'ball_radius')
"""The ball detector's targets, in caches from version 2 on."""
SPLITS = ('train', 'val', 'test1', 'test2')


def rgb_to_uint8(rgb: np.ndarray) -> np.ndarray:
    """Image tensor in [-1, 1] to the cache's uint8 (u = round((x + 1) * 127.5))."""
    return np.clip(np.rint((np.asarray(rgb, np.float32) + 1.0) * 127.5), 0, 255).astype(np.uint8)


def rgb_from_uint8(u: np.ndarray) -> np.ndarray:
    """The cache's uint8 back to float32 in [-1, 1]."""
    return u.astype(np.float32) * (1.0 / 127.5) - 1.0


@dataclass(frozen=True)
class BuildParams:
    """Parameters of the builder that change the cached tensors (part of the hash)."""

    window_us: int = 20_000
    full_scale: float = 16.0  # event count per bin mapped to +-1 (eva_ros.stream.windows)
    max_image_age_us: int = 20_000  # newest RGB frame not older than this is paired
    # 'wait': each window waits for the frame exposed inside it; 'latest': decided when it
    # closes, with the frames received by then (the bag's order: as the node receives
    # them), as the node pairs under that policy (eva_ros.stream.sync). Written into the
    # models trained on the cache (ModelConfig.rgb_pairing).
    image_pairing: str = 'wait'
    min_ttc_s: float = 0.0  # windows with TTC below (after the collision) are dropped
    max_ttc_s: float = 3.0  # windows further ahead (ball not thrown yet) are dropped


@dataclass
class Window:
    """One labelled window, as a source yields it (see :func:`bag_windows`)."""

    events: np.ndarray  # (80, 80) float in [-1, 1]
    rgb: np.ndarray | None  # (3, 80, 80) float in [-1, 1], or None if no image paired
    target: tuple[float, float, float]  # y m, z m, ttc s
    distance: float  # m
    window: int  # index on the sensor-time grid
    t_end_ns: int  # ROS time of the window end
    visible: bool = True  # ball centre in the event camera's view (True if unknown)
    # the ball detector's targets (see ball_targets): in view, centre (u, v) px, radius px
    ball_visible: bool = False
    ball_uv: tuple[float, float] = (math.nan, math.nan)
    ball_radius: float = math.nan
    in_flight: bool = True  # the window starts after the release (True if unknown)


@dataclass
class Recording:
    """A bag to cache: its name, split and files (for the fingerprint)."""

    name: str
    path: Path
    split: str = 'train'
    meta: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- reading


class Cache:
    """A built cache, memory-mapped (read only).

    Raises:
        ConfigError: the folder is not a cache, or from a newer format.
    """

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        path = self.folder / 'manifest.json'
        if not path.is_file():
            raise ConfigError(f'{str(self.folder)!r} is not a dataset cache (no manifest.json); '
                              "build it with 'eva_ros dataset'")
        manifest = json.loads(path.read_text())
        if manifest.get('format') != CACHE_FORMAT or manifest.get('version', 0) > CACHE_VERSION:
            raise ConfigError(f'{str(self.folder)!r} is not a dataset cache of version '
                              f'<= {CACHE_VERSION}')
        self.manifest = manifest
        self.hash: str = manifest['hash']
        self.recordings: list[dict] = manifest['recordings']
        self.has_ball_targets: bool = manifest.get('version', 0) >= 2
        """Whether the cache holds the ball detector's targets (:data:`BALL_ARRAYS`; a
        version 1 cache does not, those attributes are None)."""
        version = manifest.get('version', 0)
        for name in ARRAYS:
            if name in BALL_ARRAYS and not self.has_ball_targets:
                setattr(self, name, None)
                continue
            if name == 'in_flight' and version < 3:  # before version 3: flight windows only
                self.in_flight = np.ones(len(self.targets), bool)
                continue
            setattr(self, name, np.load(self.folder / f'{name}.npy', mmap_mode='r'))
        self.split_of = np.array([r['split'] for r in self.recordings] or [''], dtype=object)

    def __len__(self) -> int:
        return len(self.targets)

    @property
    def params(self) -> BuildParams:
        return BuildParams(**self.manifest['params'])

    def samples(self, splits: str | Iterable[str], windows_stacked: int = 1) -> np.ndarray:
        """int64 (M, k) row indices, oldest first, of the samples in ``splits``: windows
        in flight (``in_flight``; the hold and wind-up before the release are left out).

        With k = 2 a sample is two consecutive windows (grid index i - 1 and i) of one
        recording, both in flight; the target is the one of the newest window.
        """
        splits = {splits} if isinstance(splits, str) else set(splits)
        wanted = np.isin(self.split_of[np.asarray(self.recording)] if len(self) else [],
                         list(splits))
        flying = np.asarray(self.in_flight, bool)
        rows = np.flatnonzero(wanted & flying)
        if windows_stacked == 1:
            return rows[:, None]
        rec, win = np.asarray(self.recording), np.asarray(self.window)
        prev = rows - 1
        before = np.maximum(prev, 0)
        ok = (prev >= 0) & (rec[before] == rec[rows]) & (win[before] == win[rows] - 1) & \
            flying[before]
        return np.stack([prev[ok], rows[ok]], axis=1)

    def gather(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """Inputs and labels of samples ``idx`` (B, k): events (B, k, 80, 80) float32,
        rgb (B, 3k, 80, 80) float32 in [-1, 1], targets (B, 3), distance (B,), and where
        the cache has them the ball targets of the newest window: ball_visible (B,),
        ball_uv (B, 2), ball_radius (B,) (px)."""
        b, k = idx.shape
        flat = idx.reshape(-1)
        order = np.argsort(flat, kind='stable')  # sorted reads are kinder to the page cache
        inv = np.empty_like(order)
        inv[order] = np.arange(len(order))
        ev = np.asarray(self.events[flat[order]])[inv].astype(np.float32)
        rgb = rgb_from_uint8(np.asarray(self.rgb[flat[order]])[inv])
        rgb[~np.asarray(self.has_rgb[flat])] = 0.0  # no image: zeros, the input side's policy
        last = idx[:, -1]
        return {'events': ev.reshape(b, k, SIZE, SIZE),
                'rgb': rgb.reshape(b, 3 * k, SIZE, SIZE),
                'targets': np.asarray(self.targets[last], np.float32),
                'distance': np.asarray(self.distance[last], np.float32),
                'recording': np.asarray(self.recording[last]),
                't_end_ns': np.asarray(self.t_end_ns[last]),
                'visible': np.asarray(self.visible[last]),
                **({name: np.asarray(getattr(self, name)[last]) for name in BALL_ARRAYS}
                   if self.has_ball_targets else {})}


# ----------------------------------------------------------------------------- writing


def file_fingerprint(path: Path, previous: dict | None = None) -> dict:
    """{size, mtime_ns, sha256} of a file; reuses ``previous`` sha256 if size and mtime agree."""
    st = path.stat()
    if previous and previous.get('size') == st.st_size and previous.get('mtime_ns') == \
            st.st_mtime_ns:
        return dict(previous)
    h = hashlib.sha256()
    with path.open('rb') as f:
        for chunk in iter(lambda: f.read(1 << 20), b''):
            h.update(chunk)
    return {'size': st.st_size, 'mtime_ns': st.st_mtime_ns, 'sha256': h.hexdigest()}


def _files_of(rec: Recording) -> list[Path]:
    p = rec.path
    return sorted(f for f in p.rglob('*') if f.is_file()) if p.is_dir() else [p]


# The modules whose code shapes the cached tensors and labels: a change rebuilds the cache.
CODE_MODULES = ('learn/dataset', 'stream/input', 'stream/windows', 'stream/evt3',
                'stream/decode', 'stream/image', 'stream/sync', 'stream/cdr', 'learn/labels',
                'bag/poses', 'track/camera')


def code_fingerprint() -> str:
    """SHA-256 of the source of :data:`CODE_MODULES` (missing modules count as empty)."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parents[1]  # the eva_ros package
    for name in CODE_MODULES:
        src = here / f'{name}.py'
        h.update(name.encode() + b'\0' + (src.read_bytes() if src.is_file() else b''))
    return h.hexdigest()


def fingerprint(recordings: list[Recording], params: BuildParams, previous: dict | None,
                root: Path | None = None) -> tuple[dict, str]:
    """(per-recording file fingerprints, hash of inputs + parameters + format)."""
    old = {r['name']: r.get('files', {}) for r in (previous or {}).get('recordings', [])}
    prints = {}
    for rec in recordings:
        files = {}
        for f in _files_of(rec):
            rel = str(f.relative_to(rec.path)) if rec.path.is_dir() else f.name
            files[rel] = file_fingerprint(f, old.get(rec.name, {}).get(rel))
        prints[rec.name] = files
    content = {
        'format': CACHE_FORMAT, 'version': CACHE_VERSION, 'params': asdict(params),
        'code': code_fingerprint(),
        'recordings': [{'name': r.name, 'split': r.split,
                        'files': {k: v['sha256'] for k, v in sorted(prints[r.name].items())}}
                       for r in recordings],
    }
    digest = hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()
    return prints, digest


_HEADER_BYTES = 128  # fixed .npy header, rewritten with the final row count


def _npy_header(dtype, shape: tuple) -> bytes:
    """A version 1.0 .npy header padded to exactly :data:`_HEADER_BYTES`."""
    d = repr({'descr': np.lib.format.dtype_to_descr(np.dtype(dtype)), 'fortran_order': False,
              'shape': tuple(shape)}).encode('latin1')
    pad = _HEADER_BYTES - 10 - len(d) - 1
    if pad < 0:
        raise ConfigError(f'array shape {shape} does not fit the .npy header')
    return b'\x93NUMPY\x01\x00' + (_HEADER_BYTES - 10).to_bytes(2, 'little') + d + \
        b' ' * pad + b'\n'


class _Writer:
    """Streams windows into .npy files; the row count goes into the header at the end."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.files = {}
        for name, (dtype, shape) in ARRAYS.items():
            f = (folder / f'{name}.npy').open('wb')
            f.write(_npy_header(dtype, (0, *shape)))
            self.files[name] = f
        self.n = 0
        self.n_flight = 0

    def add(self, rec_index: int, windows: Iterable[Window]) -> tuple[int, int]:
        """Write ``windows``; (windows written, of them in flight)."""
        count = flight = 0
        for w in windows:
            ev = np.asarray(w.events, np.float32).reshape(SIZE, SIZE)
            has = w.rgb is not None
            rgb = rgb_to_uint8(w.rgb).reshape(3, SIZE, SIZE) if has else \
                np.zeros((3, SIZE, SIZE), np.uint8)
            row = {'events': ev, 'rgb': rgb, 'has_rgb': has, 'targets': w.target,
                   'distance': w.distance, 'recording': rec_index, 'window': w.window,
                   't_end_ns': w.t_end_ns, 'visible': w.visible,
                   'ball_visible': w.ball_visible, 'ball_uv': w.ball_uv,
                   'ball_radius': w.ball_radius, 'in_flight': w.in_flight}
            for name, (dtype, _) in ARRAYS.items():
                self.files[name].write(np.asarray(row[name], dtype).tobytes())
            count += 1
            flight += bool(w.in_flight)
        self.n += count
        self.n_flight += flight
        return count, flight

    def finish(self):
        for name, (dtype, shape) in ARRAYS.items():
            f = self.files[name]
            f.seek(0)
            f.write(_npy_header(dtype, (self.n, *shape)))
            f.flush()
            os.fsync(f.fileno())
            f.close()


def _collect(source, rec: Recording, params: BuildParams) -> tuple[list[Window], dict]:
    """All windows of one recording and the metadata the source found (worker side)."""
    windows = list(source(rec, params))
    return windows, rec.meta


WindowSource = Callable[[Recording, BuildParams], Iterator[Window]]


def build_cache(recordings: list[Recording], out: str | os.PathLike,
                params: BuildParams = BuildParams(), source: WindowSource | None = None,
                progress: bool = True, force: bool = False, jobs: int = 1) -> tuple[Path, bool]:
    """Build (or confirm up to date) the cache ``out`` from ``recordings``.

    ``source(recording, params)`` yields the labelled windows of one recording
    (default :func:`bag_windows`); with ``jobs`` > 1 recordings are read by that many
    processes (``source`` must then be picklable), written in order. Returns (folder,
    built): built is False when the existing cache already matches the inputs and
    parameters.

    Raises:
        ConfigError: duplicate recording names or an unknown split.
    """
    from tqdm import tqdm

    out = Path(out)
    names = [r.name for r in recordings]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ConfigError(f'recording names must be unique, {dup} appear twice')
    for r in recordings:
        if r.split not in SPLITS:
            raise ConfigError(f'recording {r.name!r} has unknown split {r.split!r}; expected '
                              f'one of {SPLITS}')
    previous = None
    if (out / 'manifest.json').is_file():
        previous = json.loads((out / 'manifest.json').read_text())
    prints, digest = fingerprint(recordings, params, previous)
    if previous and previous.get('hash') == digest and not force:
        return out, False
    source = source or bag_windows
    tmp = out.with_name(f'.{out.name}.building')
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    t0 = time.monotonic()
    writer = _Writer(tmp)
    entries = []
    bar = tqdm(total=len(recordings), desc='dataset', unit='bag', disable=not progress,
               dynamic_ncols=True)
    pool = None
    if jobs > 1 and len(recordings) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn: the workers must not inherit threads (tqdm, torch) of this process
        pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context('spawn'))
        results = pool.map(_collect, [source] * len(recordings), recordings,
                           [params] * len(recordings), chunksize=1)
    else:
        results = (_collect(source, rec, params) for rec in recordings)
    try:
        for i, (rec, (windows, meta)) in enumerate(zip(recordings, results)):
            rec.meta.update(meta)
            n, flight = writer.add(i, windows)
            entries.append({'name': rec.name, 'split': rec.split, 'path': str(rec.path),
                            'windows': flight, 'windows_before_release': n - flight,
                            'meta': rec.meta, 'files': prints[rec.name]})
            bar.update(1)
            bar.set_postfix(windows=writer.n_flight)
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        bar.close()
    writer.finish()
    manifest = {'format': CACHE_FORMAT, 'version': CACHE_VERSION, 'hash': digest,
                'params': asdict(params), 'windows': writer.n_flight,
                'windows_before_release': writer.n - writer.n_flight,
                'splits': {s: sum(e['windows'] for e in entries if e['split'] == s)
                           for s in SPLITS},
                'build_seconds': round(time.monotonic() - t0, 1), 'recordings': entries}
    (tmp / 'manifest.json').write_text(json.dumps(manifest, indent=1))
    old = out.with_name(f'.{out.name}.old')
    shutil.rmtree(old, ignore_errors=True)
    if out.exists():
        out.rename(old)
    tmp.rename(out)
    shutil.rmtree(old, ignore_errors=True)
    return out, True


# ----------------------------------------------------------------------------- bags


# Event and image topics are found by type: a bag from elsewhere may name them otherwise.
EVENT_TYPES = (EVENTS.msgtype,)
IMAGE_TYPE = IMAGES.msgtype
COMPRESSED_IMAGE_TYPE = COMPRESSED_IMAGES.msgtype


def scenario_meta(bag: Bag) -> dict:
    """What the dataset keeps of a simulated bag's /eva/scenario: the event camera
    (intrinsics, mounting pose), the release time (host ns) and throw category."""
    for m in bag.messages([SCENARIO.name]):
        doc = json.loads(m.msg.data)
        sc = doc.get('scenario', {})
        meta = {'seed': doc.get('seed')}
        cam = sc.get('event_camera')
        if cam:
            meta['event_camera'] = {k: cam[k] for k in ('width', 'height', 'fx', 'fy', 'cx',
                                                        'cy', 'position', 'rpy') if k in cam}
        throw = sc.get('throw') or {}
        if 't_hold' in throw and 'host_start_ns' in sc:
            t_release = throw['t_hold'] + throw.get('t_wind', 0.0)
            meta['release_ns'] = int(sc['host_start_ns'] + round(t_release * 1e9))
            meta['category'] = throw.get('category')
        return meta
    return {}


def bag_windows(rec: Recording, params: BuildParams) -> Iterator[Window]:
    """Labelled windows of one bag: the input pipeline (decode, window, pair) and the
    labels module (collision point and time from the Vicon poses).

    Kept: windows whose TTC is in (min_ttc_s, max_ttc_s]; for simulated bags (with
    /eva/scenario), ``in_flight`` says which start after the ball left the hand. The
    recording's sensor sizes and event camera go into ``rec.meta``.

    Raises:
        BagError: the bag cannot be read, lacks an event topic or the poses.
    """
    from eva_ros.errors import BagError
    from eva_ros.learn.labels import label_windows
    from eva_ros.stream.cdr import read_compressed_image, read_event_packet, read_image
    from eva_ros.stream.image import compressed_size
    from eva_ros.stream.input import EventInput, InputParams
    from eva_ros.stream.windows import EventTensorConfig

    with Bag(rec.path) as bag:
        ev_topics = [t for t, i in bag.topics.items() if i.msgtype in EVENT_TYPES]
        # raw frames where the bag has them, else image_transport's compressed ones
        im_topics = ([t for t, i in bag.topics.items() if i.msgtype == IMAGE_TYPE]
                     or [t for t, i in bag.topics.items() if i.msgtype == COMPRESSED_IMAGE_TYPE])
        compressed = bool(im_topics) and bag.topics[im_topics[0]].msgtype != IMAGE_TYPE
        if not ev_topics:
            raise BagError(f'bag {str(rec.path)!r} has no EventPacket topic')
        poses = read_poses(bag)
        rec.meta.update(scenario_meta(bag))
        cfg = EventTensorConfig(window_us=params.window_us, full_scale=params.full_scale)
        inp = EventInput(cfg, params=InputParams(
            use_images=bool(im_topics), max_image_age_ns=params.max_image_age_us * 1000,
            missing_image='zeros', image_pairing=params.image_pairing))
        windows = []
        topics = ev_topics[:1] + im_topics[:1]
        for r in bag.records(topics):
            if r.topic == ev_topics[0]:
                f = read_event_packet(r.data)
                rec.meta.setdefault('event_width', f.width)
                rec.meta.setdefault('event_height', f.height)
                windows += inp.push_packet(f.stamp_ns, f.seq, f.width, f.height, f.encoding,
                                           f.time_base, f.is_bigendian, f.events)
            elif compressed:
                c = read_compressed_image(r.data)
                if 'rgb_width' not in rec.meta:
                    _, rec.meta['rgb_width'], rec.meta['rgb_height'] = compressed_size(c.data)
                windows += inp.push_compressed_image(c.stamp_ns, c.format, c.data)
            else:
                f = read_image(r.data)
                rec.meta.setdefault('rgb_width', f.width)
                rec.meta.setdefault('rgb_height', f.height)
                windows += inp.push_image(f.stamp_ns, f.encoding, f.width, f.height, f.step,
                                          f.is_bigendian, f.data)
        windows += inp.flush()
    if not windows:
        return
    # the labels module wants one time base: the drone on the ball's clock (read_poses)
    t0 = poses.t0_ns
    stamps = np.array([w.stamp_ns for w in windows], np.int64)
    labels = label_windows(poses.t, poses.ball, poses.drone, (stamps - t0) * 1e-9,
                           drone_quat=poses.drone_quat)
    release = rec.meta.get('release_ns')
    b, d = poses.ball_samples, poses.drone_samples
    mid_ns = stamps - windows[0].duration_ns // 2
    visible = _ball_visible(rec.meta.get('event_camera'), mid_ns, b.stamp_ns, b.position,
                            d.stamp_ns, d.position)
    from eva_ros.track.camera import CameraModel

    rec.meta['ball_camera'] = 'scenario' if rec.meta.get('event_camera') else 'default'
    ball = ball_targets(CameraModel.from_meta(rec.meta), mid_ns, b.stamp_ns, b.position,
                        d.stamp_ns, d.position, d.orientation)
    for w, target, dist, vis, b_vis, b_uv, b_r in zip(windows, labels.targets, labels.distance,
                                                       visible, *ball):
        ttc = float(target[2])
        if not params.min_ttc_s < ttc <= params.max_ttc_s:
            continue
        yield Window(events=w.frame[-1], rgb=None if w.rgb_stamp_ns is None else w.rgb[-3:],
                     target=(float(target[0]), float(target[1]), ttc), distance=float(dist),
                     window=int(w.index), t_end_ns=int(w.stamp_ns), visible=bool(vis),
                     ball_visible=bool(b_vis), ball_uv=(float(b_uv[0]), float(b_uv[1])),
                     ball_radius=float(b_r),
                     in_flight=release is None or w.stamp_ns - w.duration_ns >= release)


def _ball_visible(camera: dict | None, t_ns, tb, ball, td, drone) -> np.ndarray:
    """Whether the ball centre projects inside the event sensor at times ``t_ns``
    (pinhole camera from the scenario metadata; all True when it is unknown)."""
    t_ns = np.asarray(t_ns)
    if not camera:
        return np.ones(len(t_ns), bool)
    from eva_ros.track.camera import CameraModel

    cam = CameraModel.from_meta({'event_camera': camera})
    return _project(cam, t_ns, tb, ball, td, drone)[0]


def _project(cam, t_ns, tb, ball, td, drone, rots=None) -> tuple[np.ndarray, ...]:
    """(in view, u px, v px, depth m) of the ball centre at times ``t_ns`` (ns), the
    positions interpolated: ball and drone (n, 3) in m at stamps ``tb``, ``td``;
    ``rots`` (len(t_ns), 3, 3) the drone's orientation (p_world = R p_body), None: the
    world's axes."""
    rel = np.stack([np.interp(t_ns, tb, ball[:, a]) - np.interp(t_ns, td, drone[:, a])
                    for a in range(3)], axis=1)
    if rots is not None:
        rel = np.einsum('nji,nj->ni', rots, rel)  # R^T (b - d): the drone frame
    p = (rel - np.asarray(cam.position)) @ cam.rotation()  # optical frame
    z = np.maximum(p[:, 2], 1e-9)
    u, v = cam.fx * p[:, 0] / z + cam.cx, cam.fy * p[:, 1] / z + cam.cy
    seen = (p[:, 2] > 0) & (u >= -0.5) & (u < cam.width - 0.5) & (v >= -0.5) & \
        (v < cam.height - 0.5)
    return seen, u, v, p[:, 2]


def ball_targets(cam, t_ns, tb, ball, td, drone,
                 drone_quat=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ball detector's targets at times ``t_ns`` (ns) for camera ``cam``
    (:class:`eva_ros.track.camera.CameraModel`), from ball and drone positions (n, 3) in
    m at stamps ``tb``, ``td`` (ns, linearly interpolated) and the drone's orientation
    ``drone_quat`` (len(td), 4) quaternions (x, y, z, w), the first sample at or after
    each time taken (None: the drone's axes are the world's):

    - visible (bool): the ball centre is in front of the camera (depth > 0) and projects
      inside the image, -0.5 <= u < width - 0.5 and -0.5 <= v < height - 0.5;
    - uv (float32 (n, 2)): pinhole projection u = fx x / z + cx, v = fy y / z + cy of
      the centre in the optical frame (px, full sensor resolution, sub-pixel);
    - radius (float32): apparent radius f R / z with f = (fx + fy) / 2 and R the ball's
      radius (:class:`eva_ros.learn.labels.LabelConfig`, 0.075 m), px.

    uv and radius are NaN where the ball is not visible.

    Raises:
        WindowError: a drone orientation that is no rotation (all zeros).
    """
    from eva_ros.learn.labels import LabelConfig, _quat_matrix

    t_ns = np.asarray(t_ns)
    rots = None
    if drone_quat is not None and len(drone_quat):
        q = np.asarray(drone_quat)[np.clip(np.searchsorted(td, t_ns), 0, len(td) - 1)]
        rots = np.stack([_quat_matrix(qi) for qi in q]) if len(q) else None
    seen, u, v, depth = _project(cam, t_ns, tb, ball, td, drone, rots)
    f = 0.5 * (cam.fx + cam.fy)
    uv = np.where(seen[:, None], np.stack([u, v], axis=1), np.nan).astype(np.float32)
    radius = np.where(seen, f * LabelConfig().ball_radius / np.maximum(depth, 1e-9), np.nan)
    return seen, uv, radius.astype(np.float32)


def find_recordings(paths: list[str], splits_file: str | None = None) -> list[Recording]:
    """Bags named on the command line (folders or single .mcap / .db3 files), or found
    (metadata.yaml) under given folders.

    The split of each bag comes from ``splits_file`` (JSON ``{name: split}`` or
    ``{split: [names]}``), else from a parent folder named like a split, else 'train'.
    A single-file bag is named by its file name without the extension.

    Raises:
        BagError: a path that is not a folder does not exist or is no bag file.
        ConfigError: a folder holds no bag.
    """
    found: list[Path] = []
    for p in map(Path, paths):
        if not p.is_dir():
            with Bag(p):  # a missing path or a file: the bag opener says what is wrong
                pass
            found.append(p)
            continue
        if (p / 'metadata.yaml').is_file():
            found.append(p)
            continue
        bags = sorted(m.parent for m in p.rglob('metadata.yaml'))
        if not bags:
            raise ConfigError(f'{str(p)!r} holds no bag (no metadata.yaml below it)')
        found += bags
    split_of: dict[str, str] = {}
    if splits_file:
        data = json.loads(Path(splits_file).read_text())
        for key, value in data.items():
            if isinstance(value, list):
                split_of.update({name: key for name in value})
            else:
                split_of[key] = value
    recs = []
    for bag in found:
        name = bag.name if bag.is_dir() else bag.stem
        split = split_of.get(name) or next((q.name for q in bag.parents if q.name in SPLITS),
                                           'train')
        recs.append(Recording(name=name, path=bag, split=split))
    return recs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='eva_ros dataset', description=__doc__.split('\n')[0])
    parser.add_argument('bags', nargs='+', help='bag folders or single .mcap / .db3 files, '
                        'or folders holding bags')
    parser.add_argument('--out', required=True, help='cache folder to write')
    parser.add_argument('--splits', help='JSON file: {bag name: split} or {split: [names]}')
    parser.add_argument('--window-us', type=int, default=BuildParams.window_us)
    parser.add_argument('--full-scale', type=float, default=BuildParams.full_scale,
                        help='event count per bin mapped to +-1 (default %(default)s)')
    parser.add_argument('--image-pairing', choices=('wait', 'latest'),
                        default=BuildParams.image_pairing,
                        help="how a window gets its RGB frame: wait for the one exposed inside "
                        "it, or the latest received when it closes (as the node's "
                        'image_pairing; default %(default)s)')
    parser.add_argument('--max-image-age-us', type=int, default=None,
                        help='oldest frame (window end - stamp) paired when none is inside '
                        '(default 20000 with wait, 40000 with latest: the previous frame)')
    parser.add_argument('--force', action='store_true', help='rebuild even if up to date')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                        help='processes reading bags (default: all cores, %(default)s)')
    parser.add_argument('--no-progress', action='store_true')
    args = parser.parse_args(argv)
    try:
        recs = find_recordings(args.bags, args.splits)
        age = args.max_image_age_us if args.max_image_age_us is not None else (
            40_000 if args.image_pairing == 'latest' else BuildParams.max_image_age_us)
        if not 0 <= age <= 1_000_000:
            raise ConfigError(f'--max-image-age-us {age} must be in [0, 1000000]')
        params = BuildParams(window_us=args.window_us, full_scale=args.full_scale,
                             max_image_age_us=age, image_pairing=args.image_pairing)
        out, built = build_cache(recs, args.out, params, progress=not args.no_progress,
                                 force=args.force, jobs=args.jobs)
        m = json.loads((out / 'manifest.json').read_text())
        state = 'built' if built else 'up to date, nothing to do:'
        print(f'{out} {state} {m["windows"]} windows from {len(m["recordings"])} recordings '
              f'({", ".join(f"{k} {v}" for k, v in m["splits"].items() if v)}), '
              f'and {m.get("windows_before_release", 0)} before the release; '
              f'hash {m["hash"][:12]}')
    except EvaError as exc:
        return user_error('eva_ros dataset', exc)
    return 0
