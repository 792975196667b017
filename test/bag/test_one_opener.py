"""Every command opens what the replayer opens, and refuses what none can open alike.

The same inputs for inspect, the dataset builder, render, the demo's bag reading and the
:class:`Bag` the replayer plays: a bag folder whose metadata leaves ``storage_identifier``
empty (as recordings made by the ROS event camera tools do), a single ``.mcap`` file,
and paths no command can open (a text file, a missing folder), which each command
reports in the same one line.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from ruamel.yaml import YAML

from eva_ros.bag.reader import Bag
from eva_ros.errors import BagError

BUNDLED = Path(__file__).resolve().parents[2] / 'bags'
NAME = 'throw_000'


@pytest.fixture(scope='module')
def inputs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp('inputs')
    folder = root / 'no_storage_id'
    shutil.copytree(BUNDLED / NAME, folder)
    yaml = YAML(typ='safe')
    meta = yaml.load((folder / 'metadata.yaml').read_text())
    meta['rosbag2_bagfile_information']['storage_identifier'] = ''
    with (folder / 'metadata.yaml').open('w') as out:
        yaml.dump(meta, out)
    assert "storage_identifier: ''" in (folder / 'metadata.yaml').read_text()
    single = root / f'{NAME}.mcap'
    shutil.copyfile(BUNDLED / NAME / f'{NAME}.mcap', single)
    text = root / 'notes.txt'
    text.write_text('not a bag\n')
    return {'folder': folder, 'mcap': single, 'text': text, 'missing': root / 'missing'}


@pytest.fixture(scope='module')
def manifest() -> dict:
    entries = json.loads((BUNDLED / 'manifest.json').read_text())['recordings']
    return next(r for r in entries if r['name'] == NAME)


READABLE = ('folder', 'mcap')
UNREADABLE = ('text', 'missing')


def bag_error(path: Path) -> str:
    """What the bag opener says of ``path``."""
    with pytest.raises(BagError) as info:
        Bag(path)
    return str(info.value)


# -- the replayer's Bag ------------------------------------------------------------------------
@pytest.mark.parametrize('kind', READABLE)
def test_replayer_bag_reads(inputs, kind):
    with Bag(inputs[kind]) as bag:
        assert bag.storage == 'mcap'
        assert len(list(bag.records())) == bag.message_count == 1027  # with the event CameraInfo


def test_unreadable_errors_name_the_path(inputs):
    assert bag_error(inputs['text']) == (f"bag {str(inputs['text'])!r} is neither a bag "
                                         'folder nor a .mcap/.db3 file')
    assert bag_error(inputs['missing']) == f"bag {str(inputs['missing'])!r} does not exist"


# -- eva_ros inspect -----------------------------------------------------------------------------
@pytest.mark.parametrize('kind', READABLE)
def test_inspect_reads(inputs, kind, capsys):
    from eva_ros.bag.inspect import main

    assert main([str(inputs[kind])]) == 0
    out = capsys.readouterr().out
    assert 'messages: 1027' in out and 'packets: 682, lost: 0, bad: 0' in out


@pytest.mark.parametrize('kind', UNREADABLE)
def test_inspect_refuses_in_one_line(inputs, kind, capsys):
    from eva_ros.bag.inspect import main

    assert main([str(inputs[kind])]) == 2
    assert capsys.readouterr().err == f'eva_ros inspect: {bag_error(inputs[kind])}\n'


# -- eva_ros dataset -----------------------------------------------------------------------------
@pytest.mark.parametrize('kind', READABLE)
def test_dataset_builds(inputs, kind, tmp_path, capsys):
    from eva_ros.learn.dataset import Cache, main

    out = tmp_path / 'cache'
    assert main([str(inputs[kind]), '--out', str(out), '--jobs', '1', '--no-progress']) == 0
    assert 'built 18 windows from 1 recordings (train 18), and 14 before the release' in \
        capsys.readouterr().out
    cache = Cache(out)
    assert len(cache) == 32  # 18 in flight, 14 before the release
    expected = NAME if kind == 'mcap' else 'no_storage_id'
    assert [r['name'] for r in cache.manifest['recordings']] == [expected]


@pytest.mark.parametrize('kind', UNREADABLE)
def test_dataset_refuses_in_one_line(inputs, kind, tmp_path, capsys):
    from eva_ros.learn.dataset import main

    assert main([str(inputs[kind]), '--out', str(tmp_path / 'c'), '--no-progress']) == 2
    assert capsys.readouterr().err == f'eva_ros dataset: {bag_error(inputs[kind])}\n'
    assert not (tmp_path / 'c').exists()


# -- eva_ros render ------------------------------------------------------------------------------
@pytest.mark.parametrize('kind', READABLE)
def test_render_loads(inputs, kind, manifest):
    from eva_ros.sim.render import load

    data = load(inputs[kind])
    assert data['size'] == (320, 320) and len(data['images']) == 34
    assert data['scenario']['seed'] == manifest['seed']
    assert data['poses'].t.size == 137


def test_render_writes_a_sheet_from_a_single_file(inputs, tmp_path):
    from eva_ros.sim.render import main

    png = tmp_path / 'sheet.png'
    assert main([str(inputs['mcap']), '--out', str(png), '--columns', '3']) == 0
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('kind', UNREADABLE)
def test_render_refuses_in_one_line(inputs, kind, tmp_path, capsys):
    from eva_ros.sim.render import main

    assert main([str(inputs[kind]), '--out', str(tmp_path / 'x.png')]) == 2
    assert capsys.readouterr().err == f'eva_ros render: {bag_error(inputs[kind])}\n'


# -- eva_ros demo (its bag reading: the ground truth; the rest needs ROS) -------------------------
@pytest.mark.parametrize('kind', READABLE)
def test_demo_ground_truth(inputs, kind, manifest):
    from eva_ros.nodes.demo import Truth

    with Bag(inputs[kind]) as bag:
        truth = Truth(bag)
    assert truth.collision.point[1] == pytest.approx(manifest['collision']['y'], abs=1e-9)
    assert truth.collision.point[2] == pytest.approx(manifest['collision']['z'], abs=1e-9)


@pytest.mark.parametrize('kind', UNREADABLE)
def test_demo_refuses_in_one_line(inputs, kind, capsys):
    from eva_ros.nodes.demo import main

    assert main([str(inputs[kind])]) == 2  # before any process starts
    assert capsys.readouterr().err == f'demo: error: {bag_error(inputs[kind])}\n'
