"""eva_ros simulate and eva_ros render: outputs, manifest, splits, user errors."""

import json

import pytest

from eva_ros import cli
from eva_ros.sim.bagio import read_scenario_json
from eva_ros.sim.cli import assign_splits


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp('sim')
    code = cli.main(['simulate', '--out', str(out), '-n', '2', '--seed', '4', '--jobs', '2',
                     '--split', '--max-duration', '0.2', '--no-progress'])  # fmt: skip
    return code, out


def test_simulate_writes_bags_and_manifest(run):
    code, out = run
    assert code == 0
    manifest = json.loads((out / 'manifest.json').read_text())
    names = [r['name'] for r in manifest['recordings']]
    assert names == ['throw_000', 'throw_001']
    for r in manifest['recordings']:
        assert (out / r['name'] / 'metadata.yaml').is_file()
        assert r['split'] in ('train', 'val', 'test1', 'test2')
        assert r['duration'] == pytest.approx(0.2, abs=0.01)
    splits = json.loads((out / 'splits.json').read_text())
    assert sorted(sum(splits.values(), [])) == names
    # No barrier by default: labels by the output contract's rule.
    assert manifest['config']['barrier'] is False and manifest['label_rule'] == 'plane'
    assert {r['collision']['case'] for r in manifest['recordings']} == {'crossing'}
    assert not any(r['collision']['at_barrier'] for r in manifest['recordings'])


def test_simulate_with_the_barrier(tmp_path, capsys):
    # The ABCD set-up: the same throw categories, labelled by the paper's rule.
    args = ['simulate', '--out', str(tmp_path), '-n', '1', '--seed', '4', '--barrier',
            '--inside-share', '1', '--miss-share', '0',
            '--max-duration', '0.2', '--no-progress']  # fmt: skip
    assert cli.main(args) == 0
    manifest = json.loads((tmp_path / 'manifest.json').read_text())
    assert manifest['config']['barrier'] is True and manifest['label_rule'] == 'barrier'
    (entry,) = manifest['recordings']
    assert entry['category'] == 'inside' and entry['inside']
    assert entry['collision']['case'] == 'barrier' and entry['collision']['at_barrier']
    assert entry['collision']['point'][0] == pytest.approx(0.375, abs=1e-3)
    doc = read_scenario_json(tmp_path / 'throw_000')
    assert doc['scenario']['config']['barrier'] is True
    assert doc['derived']['label_rule'] == 'barrier' and doc['derived']['contact']
    # A run without the barrier does not adopt it (an existing bag must be its own).
    before = (tmp_path / 'throw_000' / 'throw_000.mcap').read_bytes()
    args.remove('--barrier')
    assert cli.main(args) == 1
    err = capsys.readouterr().err
    assert 'throw_000: bag ' in err and 'exists with barrier True, not False' in err
    assert (tmp_path / 'throw_000' / 'throw_000.mcap').read_bytes() == before


def test_simulate_resumes_and_regenerates_one(run, tmp_path):
    code, out = run
    before = (out / 'throw_001' / 'throw_001.mcap').stat().st_mtime_ns
    assert cli.main(['simulate', '--out', str(out), '-n', '2', '--seed', '4', '--jobs', '1',
                     '--max-duration', '0.2', '--no-progress']) == 0  # fmt: skip
    assert (out / 'throw_001' / 'throw_001.mcap').stat().st_mtime_ns == before
    # Recording 1 of the run alone, elsewhere: the same bytes.
    args = ['--out', str(tmp_path), '--first', '1', '-n', '1', '--total', '2', '--seed', '4',
            '--max-duration', '0.2', '--no-progress']  # fmt: skip
    assert cli.main(['simulate', *args]) == 0
    one = tmp_path / 'throw_001' / 'throw_001.mcap'
    assert one.read_bytes() == (out / 'throw_001' / 'throw_001.mcap').read_bytes()


def test_render_contact_sheet(run, tmp_path, capsys):
    _, out = run
    png = tmp_path / 'sheet.png'
    assert cli.main(['render', str(out / 'throw_000'), '--out', str(png), '--columns', '3']) == 0
    data = png.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 50_000
    other = tmp_path / 'barrier_rule.png'
    assert cli.main(['render', str(out / 'throw_000'), '--out', str(other), '--columns', '3',
                     '--label-rule', 'barrier']) == 0  # fmt: skip
    assert other.read_bytes() != data
    with pytest.raises(SystemExit):
        cli.main(['render', str(out / 'throw_000'), '--out', str(other), '--label-rule', 'x'])
    assert "invalid choice: 'x'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['-n', '0'], '-n 0 must be at least 1'),
        (['--jobs', '0'], '--jobs 0 must be at least 1'),
        (['--first', '-1'], '--first -1 must not be negative'),
        (['--total', '1', '-n', '2'], '--total 1 is smaller than --first'),
        (['--miss-share', '0.9'], 'miss_share 0.9 is outside'),
        (['--max-duration', '0.1'], 'max_duration 0.1 s must exceed'),
    ],
)
def test_simulate_user_errors(args, message, tmp_path, capsys):
    assert cli.main(['simulate', '--out', str(tmp_path / 'o'), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count('\n') == 1


def test_simulate_out_is_a_file(tmp_path, capsys):
    f = tmp_path / 'f'
    f.write_text('')
    assert cli.main(['simulate', '--out', str(f)]) == 2
    assert 'is a file' in capsys.readouterr().err


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['missing_bag', '--out', 'x.png'], "bag 'missing_bag' does not exist"),
        (['b', '--out', 'x.jpg'], "--out 'x.jpg' must end in .png"),
        (['b', '--out', 'x.png', '--columns', '1'], '--columns 1 must be at least 2'),
        (['b', '--out', 'x.png', '--span', '0'], '--span 0.0 must be positive'),
    ],
)
def test_render_user_errors(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(['render', *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count('\n') == 1


def test_splits_are_balanced():
    entries = [{'index': i, 'inside': i % 2 == 0, 'split': None} for i in range(40)]
    assign_splits(entries, seed=1)
    for split, share in zip(('train', 'val', 'test1', 'test2'), (0.7, 0.1, 0.1, 0.1)):
        group = [e for e in entries if e['split'] == split]
        assert len(group) == round(40 * share)
        assert sum(e['inside'] for e in group) == len(group) / 2
