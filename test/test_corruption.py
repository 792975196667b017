"""The corruption campaign: damaged copies of a bundled bag against every command that
opens bags.

Copies of ``bags/throw_000`` (its mcap, and a sqlite3 copy rewritten with rosbags) are
truncated at several points, overwritten with 16 random bytes at many seeded offsets,
and given broken metadata. ``eva_ros inspect``, ``replayer`` (rate 50, on the session's
own ROS domain) and ``eva_ros dataset`` each run on every copy, as their console
scripts, and must either succeed with the content of the intact bag or exit non-zero
with one line on stderr (``command: message``): never a traceback, never a crash or a
hang, never a success that did less than the intact bag without saying so.

Each copy's outcome per command is one of:

- ``ok``: exit 0, the same content as the intact bag (inspect's report, the replayer's
  message count, the dataset's arrays);
- ``error``: non-zero exit, one line on stderr besides ROS log lines;
- ``reported``: the replayer played fewer messages but its summary names the topics
  it skipped (an unknown message type in the metadata);
- ``differs``: exit 0, every message accounted for, but other content: corrupt bytes
  decoded as data. The bundled bags' mcap chunks carry no CRC (rosbags writes 0), so no
  reader can tell; these are printed, not failed;
- dirty (fails the test): ``traceback``, ``crash`` (killed by a signal), ``hang``,
  ``lines`` (an error that is not one line), ``partial`` (exit 0 with fewer messages).

The commands run in children forked from one driver process (test/corruption_driver.py):
64 copies x 3 commands in ~40 s on two shared cores. The tally is printed (``pytest -s``).
Marked slow, as the suite's other long tests; ``make test`` and CI run them all.
"""

from __future__ import annotations

import collections
import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ruamel.yaml import YAML

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = ROOT / 'bags' / 'throw_000'
COMMANDS = ('inspect', 'replayer', 'dataset')
PREFIX = {'inspect': 'eva_ros inspect: ', 'replayer': 'replayer: error: ',
          'dataset': 'eva_ros dataset: '}
ROS_LOG = re.compile(r'^\[(DEBUG|INFO|WARN|ERROR|FATAL)\] \[\d+\.\d+\] ')

MCAP_TRUNCATIONS = (0, 8, 0.02, 0.25, 0.5, 0.75, 0.98, -20)
SQLITE_TRUNCATIONS = (0, 0.1, 0.5, 0.9)
MCAP_OVERWRITES = 24
SQLITE_OVERWRITES = 12
SEED = 14


# -- the copies --------------------------------------------------------------------------------
def sqlite_copy(src: Path, dest: Path) -> Path:
    """``src`` rewritten as a sqlite3 bag with rosbags: same connections (type, definition,
    QoS), same serialized messages and receive times, same custom metadata."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    with Reader(src) as reader, Writer(dest, version=9,
                                       storage_plugin=StoragePlugin.SQLITE3) as writer:
        for key, value in (reader.storage.metadata.custom or {}).items():
            writer.set_custom_data(key, value)
        conns = {c.id: writer.add_connection(
            c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest,
            serialization_format=c.ext.serialization_format,
            offered_qos_profiles=c.ext.offered_qos_profiles) for c in reader.connections}
        for conn, stamp, data in reader.messages():
            writer.write(conns[conn.id], stamp, data)
    return dest


def storage_file(bag: Path) -> Path:
    (path,) = [p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3')]
    return path


def truncate(bag: Path, at: float) -> None:
    path = storage_file(bag)
    data = path.read_bytes()
    n = int(at) if isinstance(at, int) or at >= 1 else round(len(data) * at)
    path.write_bytes(data[:n] if n >= 0 else data[:len(data) + n])


def overwrite(bag: Path, offset: int, fill: bytes) -> None:
    path = storage_file(bag)
    data = bytearray(path.read_bytes())
    data[offset:offset + len(fill)] = fill
    path.write_bytes(bytes(data))


def edit_metadata(bag: Path, change) -> None:
    yaml = YAML(typ='safe')
    meta = yaml.load((bag / 'metadata.yaml').read_text())
    change(meta['rosbag2_bagfile_information'])
    with (bag / 'metadata.yaml').open('w') as out:
        yaml.dump(meta, out)


def _topic(info: dict, name: str) -> dict:
    return next(t for t in info['topics_with_message_count']
                if t['topic_metadata']['name'] == name)


def _count_off(info):
    _topic(info, '/event_camera/events')['message_count'] += 5
    info['message_count'] += 5


def _missing_file(info):
    info['relative_file_paths'] = ['elsewhere.mcap']
    for f in info.get('files', []):
        f['path'] = 'elsewhere.mcap'


METADATA = {
    'not_utf8': lambda bag: (bag / 'metadata.yaml').open('ab').write(b'# \xff\xfe\n'),
    'not_yaml': lambda bag: (bag / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information: [unclosed\n'),
    'empty': lambda bag: (bag / 'metadata.yaml').write_text(''),
    'cut_in_half': lambda bag: (bag / 'metadata.yaml').write_text(
        (bag / 'metadata.yaml').read_text()[:4000]),
    'missing': lambda bag: (bag / 'metadata.yaml').unlink(),
    'wrong_storage': lambda bag: edit_metadata(
        bag, lambda i: i.__setitem__('storage_identifier', 'sqlite3')),
    'missing_file': lambda bag: edit_metadata(bag, _missing_file),
    'count_off': lambda bag: edit_metadata(bag, _count_off),
    'unknown_type': lambda bag: edit_metadata(bag, lambda i: _topic(
        i, '/camera/camera_info')['topic_metadata'].__setitem__('type',
                                                                'nonexistent_msgs/msg/Thing')),
    'version_99': lambda bag: edit_metadata(bag, lambda i: i.__setitem__('version', 99)),
    'qos_garbage': lambda bag: edit_metadata(bag, lambda i: _topic(
        i, '/event_camera/events')['topic_metadata'].__setitem__('offered_qos_profiles',
                                                                 'garbage')),
    'duration_zero': lambda bag: edit_metadata(
        bag, lambda i: i['duration'].__setitem__('nanoseconds', 0)),
}


@pytest.fixture(scope='module')
def copies(tmp_path_factory) -> dict[str, Path]:
    """{case name: bag folder}; 'mcap/intact' and 'sqlite3/intact' are the references."""
    root = tmp_path_factory.mktemp('corrupt')
    intact = {'mcap': root / 'mcap' / 'intact', 'sqlite3': root / 'sqlite3' / 'intact'}
    shutil.copytree(BUNDLED, intact['mcap'])
    sqlite_copy(intact['mcap'], intact['sqlite3'])
    cases: dict[str, Path] = {f'{s}/intact': p for s, p in intact.items()}

    def copy(storage: str, name: str) -> Path:
        dest = root / storage / name
        shutil.copytree(intact[storage], dest)
        cases[f'{storage}/{name}'] = dest
        return dest

    copy('mcap', 'intact_again')  # each command gives the same content twice
    copy('sqlite3', 'intact_again')

    rng = np.random.default_rng(SEED)
    for storage, cuts, n in (('mcap', MCAP_TRUNCATIONS, MCAP_OVERWRITES),
                             ('sqlite3', SQLITE_TRUNCATIONS, SQLITE_OVERWRITES)):
        for at in cuts:
            truncate(copy(storage, f'truncated_{at}'), at)
        size = storage_file(intact[storage]).stat().st_size
        for offset in sorted(int(x) for x in rng.integers(0, size - 16, n)):
            overwrite(copy(storage, f'overwrite_{offset}'), offset, rng.bytes(16))
    for name, change in METADATA.items():
        change(copy('mcap', f'metadata_{name}'))
    return cases


# -- running and judging -----------------------------------------------------------------------
def argv(cmd: str, bag: Path, out: Path) -> list[str]:
    if cmd == 'inspect':
        return [str(bag), '--json']
    if cmd == 'replayer':
        return [str(bag), '--rate', '50', '--no-wait']
    return [str(bag), '--out', str(out), '--no-progress']


def run_all(copies: dict[str, Path], work: Path) -> dict[tuple[str, str], dict]:
    jobs, keys = [], []
    for case, bag in copies.items():
        for cmd in COMMANDS:
            stem = work / f'{case.replace("/", "__")}.{cmd}'
            jobs.append({'cmd': cmd, 'argv': argv(cmd, bag, Path(f'{stem}.cache')),
                         'stdout': f'{stem}.out', 'stderr': f'{stem}.err'})
            keys.append((case, cmd))
    warm = [['inspect', [str(copies['mcap/intact']), '--json']],
            ['dataset', argv('dataset', copies['mcap/intact'], work / 'warm.cache')]]
    spec, results = work / 'jobs.json', work / 'results.json'
    spec.write_text(json.dumps({'jobs': jobs, 'warm': warm}))
    subprocess.run([sys.executable, str(ROOT / 'test' / 'corruption_driver.py'), str(spec),
                    str(results)], check=True, timeout=600, cwd=ROOT)
    out = {}
    for key, job, result in zip(keys, jobs, json.loads(results.read_text())):
        out[key] = {**result, 'stdout': Path(job['stdout']).read_text(errors='replace'),
                    'stderr': Path(job['stderr']).read_text(errors='replace'),
                    'cache': job['argv'][2] if key[1] == 'dataset' else None}
    return out


def content(cmd: str, run: dict):
    """What a successful run produced, to compare with the intact bag's."""
    if cmd == 'inspect':
        report = json.loads(run['stdout'])
        report.pop('path')
        return report
    if cmd == 'replayer':
        summary = run['stdout'].strip().splitlines()[-1]
        n = int(re.match(r'replayed (\d+) messages', summary).group(1))
        skipped = re.search(r'skipped (\[.*?\])', summary)
        return n, skipped.group(1) if skipped else '[]'
    digest = hashlib.sha256()
    for path in sorted(Path(run['cache']).glob('*.npy')):
        digest.update(path.read_bytes())
    return digest.hexdigest()


def accounted(report: dict) -> int:
    """Messages an inspect report accounts for (good and bad alike)."""
    return (sum(e['packets'] + e['bad_packets'] for e in report['events'])
            + sum(i['frames'] + i['bad_frames'] for i in report['images'])
            + sum(p['samples'] + p.get('bad_samples', 0) for p in report['poses'])
            + sum(o['messages'] for o in report['other']))


def judge(cmd: str, run: dict, reference) -> str:
    err = run['stderr']
    if run['hang']:
        return 'hang'
    if 'Traceback (most recent call last)' in err:
        return 'traceback'
    if run['rc'] < 0:
        return 'crash'
    if run['rc'] != 0:
        lines = [line for line in err.splitlines() if not ROS_LOG.match(line)]
        ok = len(lines) == 1 and lines[0].startswith(PREFIX[cmd])
        return 'error' if ok else 'lines'
    got = content(cmd, run)
    if got == reference:
        return 'ok'
    if cmd == 'replayer':
        if got[0] < reference[0]:
            return 'reported' if got[1] != reference[1] else 'partial'
        return 'differs'
    if cmd == 'inspect' and accounted(got) < accounted(reference):
        return 'partial'
    return 'differs'


DIRTY = ('traceback', 'crash', 'hang', 'lines', 'partial')


@pytest.mark.slow
def test_corrupt_bags_are_refused_in_one_line_or_read_whole(copies, tmp_path):
    runs = run_all(copies, tmp_path)
    outcome: dict[tuple[str, str], str] = {}
    for storage in ('mcap', 'sqlite3'):
        for cmd in COMMANDS:
            ref = runs[(f'{storage}/intact', cmd)]
            assert ref['rc'] == 0, (storage, cmd, ref['stderr'])
    for (case, cmd), run in runs.items():
        reference = content(cmd, runs[(f'{case.split("/")[0]}/intact', cmd)])
        outcome[(case, cmd)] = judge(cmd, run, reference)
    tally = collections.Counter(outcome.values())
    per_cmd = {cmd: collections.Counter(v for (_, c), v in outcome.items() if c == cmd)
               for cmd in COMMANDS}
    dirty = {k: v for k, v in outcome.items() if v in DIRTY}
    seconds = sum(r['seconds'] for r in runs.values())
    print(f'\ncorruption campaign: {len(copies)} copies x {len(COMMANDS)} commands = '
          f'{len(outcome)} runs ({seconds:.0f} s of command time); '
          f'clean {len(outcome) - len(dirty)}, dirty {len(dirty)}')
    for cmd, counts in per_cmd.items():
        print(f'  {cmd:<9} ' + ', '.join(f'{k} {v}' for k, v in sorted(counts.items())))
    differs = sorted(k for k, v in outcome.items() if v == 'differs')
    if differs:
        print(f'  decoded without a word (no chunk CRC to tell): {differs}')
    for key in sorted(dirty):
        err = runs[key]['stderr'].strip().splitlines()
        print(f'  DIRTY {key}: {dirty[key]}: {err[-3:] if err else "(no stderr)"}')
    assert not dirty, f'{len(dirty)} dirty runs of {len(outcome)}: {sorted(dirty.items())}'
    for storage in ('mcap', 'sqlite3'):
        assert all(outcome[(f'{storage}/intact_again', cmd)] == 'ok' for cmd in COMMANDS)
    assert tally['error'] > 0 and tally['ok'] > 0  # the campaign tried both kinds
