"""``eva_ros simulate``: write N synthetic ball-throw recordings as ROS 2 bags.

Recording ``i`` of a run with ``--seed S`` uses the seed
:func:`eva_ros.sim.scenario.recording_seed` (S, i) and a category (inside / outside /
miss) from a stratified, seeded shuffle, so ``--first I -n 1`` regenerates one recording
of a run byte for byte. Bags that already exist are kept (an interrupted run resumes),
if they have this run's seed, category and config (else that recording fails, naming
the difference).
The folder also gets ``manifest.json`` (the recordings of this invocation: seed,
category, label, split; the config, ``barrier`` included, and the ``label_rule`` of the
labels) and, with ``--split``, ``splits.json`` (``{split: [names]}``, what ``eva_ros
dataset --splits`` reads); both are rewritten by each invocation.

By default the recordings have no barrier (a drone in the field) and their labels follow
rule 'plane' (the output contract's); ``--barrier`` writes the ABCD set-up (the
plexiglass sheet in front of the drone), labelled by the paper's rule 'barrier'
(:mod:`eva_ros.sim.scenario`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
from pathlib import Path

from eva_ros.errors import ConfigError, EvaError, user_error

SPLITS = ('train', 'val', 'test1', 'test2')
SPLIT_SHARES = (0.7, 0.1, 0.1, 0.1)
MANIFEST_FORMAT = 'eva_ros.sim.manifest'
MANIFEST_VERSION = 2
"""2: ``label_rule`` and ``collision.case`` added, ``config.barrier`` (recordings without a
barrier, labelled by rule 'plane', by default)."""


def bag_name(index: int, width: int = 3) -> str:
    """Folder name of recording ``index``: throw_000, throw_001, ..."""
    return f'throw_{index:0{width}d}'


def _one(job):
    """Worker: simulate and write one recording (or read back an existing one)."""
    index, seed, category, config, out, name, storage, compress, room = job
    from eva_ros.sim.bagio import read_poses, write_bag
    from eva_ros.sim.recording import simulate
    from eva_ros.sim.scenario import sample_scenario

    path = Path(out) / name
    if not (path / 'metadata.yaml').is_file():
        scenario = sample_scenario(seed, category, config, room)
        rec = simulate(scenario)
        write_bag(rec, path, storage=storage, compress=compress)
    else:
        _check_existing(path, seed, category, config)
    poses = read_poses(path)
    return index, name, seed, category, poses, config.label_rule


def _check_existing(path: Path, seed: int, category: str, config) -> None:
    """An existing bag is kept only if this run would have written it: same seed,
    category and config (a barrier recording of an earlier run would otherwise join a
    run without).

    Raises ConfigError naming the first difference; BagError if it cannot be read.
    """
    from eva_ros.sim.bagio import read_scenario_json
    from eva_ros.sim.scenario import from_dict

    old = from_dict(read_scenario_json(path)['scenario'])
    if old.seed != seed:
        raise ConfigError(f'bag {str(path)!r} exists with seed {old.seed}, not {seed}: '
                          'remove it or write elsewhere')  # fmt: skip
    if old.throw.category != category:
        raise ConfigError(f'bag {str(path)!r} exists with category {old.throw.category!r}, '
                          f'not {category!r}: remove it or write elsewhere')  # fmt: skip
    for f in dataclasses.fields(config):
        was, now = getattr(old.config, f.name), getattr(config, f.name)
        if was != now:
            raise ConfigError(f'bag {str(path)!r} exists with {f.name} {was!r}, not {now!r}: '
                              'remove it or write elsewhere')  # fmt: skip


def summary(index, name, seed, category, poses, rule: str = 'plane') -> dict:
    """Manifest entry of a recording, its label (by label ``rule``) computed from its
    Vicon poses."""
    from eva_ros.learn.labels import LabelConfig, find_collision

    col = find_collision(poses.t, poses.ball, poses.drone, poses.drone_quat,
                         LabelConfig(rule=rule))  # fmt: skip
    return {
        'name': name,
        'index': index,
        'seed': seed,
        'category': category,
        'split': None,
        'inside': col.inside,
        'collision': {
            'y': col.point[1],
            'z': col.point[2],
            'point': list(col.point),
            't_ns': int(round(col.t * 1e9)) + poses.t0_ns,
            'distance': col.distance,
            'at_barrier': col.at_barrier,
            'case': col.case,
        },
        'duration': float(poses.t[-1] - poses.t[0]),
    }


def assign_splits(entries: list[dict], seed: int, shares=SPLIT_SHARES) -> None:
    """Set ``split`` of each entry: train / val / test1 / test2 in ``shares``, each
    split balanced between inside and outside the central square (in place)."""
    import numpy as np

    for inside in (True, False):
        group = sorted((e for e in entries if e['inside'] == inside), key=lambda e: e['index'])
        order = np.random.default_rng(np.random.SeedSequence([seed, 0x5B1, inside])).permutation(
            len(group)
        )
        bounds = np.round(np.cumsum((0,) + tuple(shares)) * len(group)).astype(int)
        for split, a, b in zip(SPLITS, bounds[:-1], bounds[1:]):
            for k in order[a:b]:
                group[k]['split'] = split


def write_json(path: Path, data) -> None:
    """Write JSON aside, then rename into place."""
    tmp = path.with_name(f'.{path.name}.tmp')
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + '\n')
    tmp.replace(path)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='eva_ros simulate', description='write synthetic ball-throw recordings as ROS 2 bags'
    )
    p.add_argument('--out', required=True, help='output folder (created)')
    p.add_argument('-n', type=int, default=10, help='number of recordings (default 10)')
    p.add_argument('--seed', type=int, default=0, help='master seed (default 0)')
    p.add_argument('--first', type=int, default=0, help='index of the first recording')
    p.add_argument('--total', type=int, default=None,
                   help='size of the whole run the categories are stratified over '
                        '(default: first + n)')  # fmt: skip
    p.add_argument('--jobs', type=int, default=os.cpu_count() or 1, help='worker processes')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    p.add_argument('--no-compress', action='store_true', help='no zstd chunk compression (mcap)')
    p.add_argument('--split', action='store_true',
                   help='assign train/val/test1/test2, balanced inside/outside the square')
    p.add_argument('--inside-share', type=float, default=0.5)
    p.add_argument('--miss-share', type=float, default=0.1)
    p.add_argument('--max-duration', type=float, default=None,
                   help='trim each recording to its last S seconds')
    p.add_argument('--rooms', type=int, default=0,
                   help='recordings share this many rooms (recording i in room i mod N); '
                        '0: a room of its own each (default)')
    p.add_argument('--post-collision', type=float, default=0.15,
                   help='seconds recorded after the collision (default 0.15)')
    p.add_argument('--rgb-encoding', choices=('rgb8', 'bayer_rggb8'), default='rgb8')
    p.add_argument('--image-transport', choices=('raw', 'compressed'), default='raw',
                   help='RGB frames as sensor_msgs/Image on /camera/image_raw (raw, default) or '
                        'as JPEG sensor_msgs/CompressedImage on /camera/image_raw/compressed '
                        '(compressed: about 40 KB a frame; needs --rgb-encoding rgb8)')
    p.add_argument('--barrier', action='store_true',
                   help='the ABCD set-up: a plexiglass barrier in front of the drone, throws '
                        'aimed and labelled by the paper\'s rule (label rule barrier); '
                        'default: no barrier, label rule plane')  # fmt: skip
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (2 for a user error)."""
    args = _parser().parse_args(argv)
    try:
        return _run(args)
    except EvaError as exc:
        return user_error('eva_ros simulate', exc)


def _run(args) -> int:
    from eva_ros.sim.scenario import SimConfig, categories, recording_seed, room_seed

    if args.n < 1:
        raise ConfigError(f'-n {args.n} must be at least 1')
    if args.jobs < 1:
        raise ConfigError(f'--jobs {args.jobs} must be at least 1')
    if args.first < 0:
        raise ConfigError(f'--first {args.first} must not be negative')
    total = args.first + args.n if args.total is None else args.total
    if total < args.first + args.n:
        raise ConfigError(f'--total {total} is smaller than --first + -n = {args.first + args.n}')
    config = SimConfig(
        inside_share=args.inside_share,
        miss_share=args.miss_share,
        max_duration=args.max_duration,
        post_collision=args.post_collision,
        rooms=args.rooms,
        rgb_encoding=args.rgb_encoding,
        image_transport=args.image_transport,
        barrier=args.barrier,
    )
    config.validate()
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f'--out {str(out)!r} is a file')
    out.mkdir(parents=True, exist_ok=True)

    cats = categories(total, args.seed, config)
    width = max(3, len(str(total - 1)))
    jobs = [
        (i, recording_seed(args.seed, i), cats[i], config, str(out), bag_name(i, width),
         args.storage, not args.no_compress,
         room_seed(args.seed, i % config.rooms) if config.rooms else None)
        for i in range(args.first, args.first + args.n)
    ]  # fmt: skip
    from tqdm import tqdm

    results = []
    failures = []
    progress = tqdm(total=len(jobs), unit='bag', disable=args.no_progress, desc='simulate')
    n_proc = min(args.jobs, len(jobs))
    if n_proc == 1:
        iterator = map(_guarded, jobs)
        pool = None
    else:
        pool = multiprocessing.get_context('fork').Pool(
            n_proc, initializer=_die_with_parent, initargs=(os.getpid(),))
        iterator = pool.imap_unordered(_guarded, jobs)
    try:
        for ok, value in iterator:
            (results if ok else failures).append(value)
            progress.update()
    finally:
        progress.close()
        if pool is not None:
            pool.terminate()
            pool.join()
    for name, message in failures:
        print(f'eva_ros simulate: {name}: {message}', file=sys.stderr)
    entries = sorted((summary(*r) for r in results), key=lambda e: e['index'])
    if args.split:
        assign_splits(entries, args.seed)
    manifest = {
        'format': MANIFEST_FORMAT,
        'version': MANIFEST_VERSION,
        'seed': args.seed,
        'total': total,
        'config': dataclasses.asdict(config),
        'label_rule': config.label_rule,
        'storage': args.storage,
        'recordings': entries,
    }
    write_json(out / 'manifest.json', manifest)
    splits = {s: [e['name'] for e in entries if e['split'] == s] for s in SPLITS}
    if args.split:
        write_json(out / 'splits.json', splits)
    n_in = sum(e['inside'] for e in entries)
    print(f'wrote {len(entries)} recordings to {out} ({n_in} inside the central square)')
    return 1 if failures else 0


def _die_with_parent(parent: int) -> None:
    """Pool initializer: end this worker when the process that started it dies.

    A parent killed with SIGKILL runs no clean-up, and its workers, blocked on the task
    queue that they themselves hold open, would otherwise live on (and finish their
    bags for a manifest nobody writes). On Linux the kernel sends SIGTERM when the
    parent goes (``prctl(PR_SET_PDEATHSIG)``); elsewhere a daemon thread polls the
    parent pid twice a second.
    """
    if sys.platform.startswith('linux'):
        import ctypes

        pr_set_pdeathsig = 1
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0) == 0:
            if os.getppid() != parent:  # it died before prctl: no signal will come
                os._exit(1)
            return

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name='parent-watch', daemon=True).start()


def _guarded(job):
    try:
        return True, _one(job)
    except EvaError as exc:
        return False, (job[5], str(exc))


if __name__ == '__main__':
    sys.exit(main())
