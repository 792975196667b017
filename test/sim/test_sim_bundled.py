"""The bundled bags: present, readable by rosbags and the replayer, labelled as documented."""

import json
import re
import shlex
from pathlib import Path

import pytest

from eva_ros.bag.reader import Bag
from eva_ros.learn.labels import find_collision
from eva_ros.sim import bagio
from eva_ros.topics import COMPRESSED_IMAGES, EVENTS, IMAGES

BAGS = Path(__file__).resolve().parents[2] / 'bags'
NAMES = ('throw_000', 'throw_001', 'throw_002')


def read_manifest() -> dict:
    return json.loads((BAGS / 'manifest.json').read_text())


@pytest.fixture(scope='module')
def manifest():
    return {r['name']: r for r in read_manifest()['recordings']}


@pytest.mark.parametrize('name', NAMES)
def test_bundled_bag(name, manifest):
    path = BAGS / name
    assert (path / f'{name}.mcap').stat().st_size < 4_000_000
    with Bag(path) as bag:
        assert bag.topics[EVENTS.name].qos.reliability == 'best_effort'
        # the whole throw (0.6-0.7 s, from the hand's start) at 50 fps, JPEG frames only
        assert 30 <= bag.topics[COMPRESSED_IMAGES.name].count <= 35
        assert IMAGES.name not in bag.topics
        assert bag.topics[COMPRESSED_IMAGES.name].qos.reliability == 'best_effort'
    poses = bagio.read_poses(path)
    col = find_collision(poses.t, poses.ball, poses.drone)
    entry = manifest[name]
    assert col.point[1] == pytest.approx(entry['collision']['y'], abs=1e-9)
    assert col.point[2] == pytest.approx(entry['collision']['z'], abs=1e-9)
    assert bagio.read_scenario_json(path)['seed'] == entry['seed']


def test_a_few_megabytes_in_all():
    total = sum(f.stat().st_size for f in BAGS.rglob('*') if f.is_file())
    assert total < 10_000_000, total


def test_one_of_each_kind(manifest):
    # A drone in the field (no barrier), labelled by the output contract's rule: every
    # throw crosses the drone's plane, inside the central square, near it, far beside it.
    run = read_manifest()
    assert run['config']['barrier'] is False and run['label_rule'] == 'plane'
    assert [manifest[n]['category'] for n in NAMES] == ['inside', 'outside', 'miss']
    assert [manifest[n]['inside'] for n in NAMES] == [True, False, False]
    assert [manifest[n]['collision']['case'] for n in NAMES] == ['crossing'] * 3
    reach = [max(map(abs, manifest[n]['collision']['point'][1:])) for n in NAMES]
    assert reach[0] <= 0.3 < reach[1] <= 0.75 < reach[2]


def readme_command() -> list[str]:
    """The arguments of the ``eva_ros simulate`` line of bags/README.md (the documented way
    to regenerate the bags), so the test checks what the README tells people to run."""
    text = (BAGS / 'README.md').read_text().replace('\\\n', ' ')
    (line,) = re.findall(r'eva_ros simulate (.*)', text)
    return shlex.split(line)


def test_bundled_bags_regenerate_byte_for_byte(tmp_path):
    from eva_ros import cli

    args = readme_command()
    args[args.index('--out') + 1] = str(tmp_path)
    assert cli.main(['simulate', *args, '--jobs', '2', '--no-progress']) == 0
    files = sorted(f.relative_to(BAGS) for f in BAGS.rglob('*') if f.name != 'README.md')
    assert sorted(f.relative_to(tmp_path) for f in tmp_path.rglob('*')) == files
    for f in files:
        if (BAGS / f).is_file():
            assert (tmp_path / f).read_bytes() == (BAGS / f).read_bytes(), f
