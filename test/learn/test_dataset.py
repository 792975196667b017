"""The dataset cache: layout, memory mapping, stacking, and 'nothing to do' re-runs."""

import json
from pathlib import Path

import numpy as np
import pytest
from cache_helpers import make_cache, synthetic_windows

from eva_ros.errors import BagError, ConfigError
from eva_ros.learn.dataset import (
    BuildParams,
    Cache,
    Recording,
    build_cache,
    find_recordings,
    rgb_from_uint8,
    rgb_to_uint8,
)


def test_layout_and_values(tmp_path):
    folder, recs, _ = make_cache(tmp_path / 'cache')
    cache = Cache(folder)
    assert len(cache) == 6 * 12
    assert cache.events.dtype == np.float16 and cache.events.shape == (72, 80, 80)
    assert cache.rgb.dtype == np.uint8 and cache.rgb.shape == (72, 3, 80, 80)
    assert isinstance(cache.events, np.memmap)
    first = list(synthetic_windows(0))
    np.testing.assert_allclose(cache.events[5], first[5].events, atol=1e-3)
    np.testing.assert_allclose(cache.targets[5], first[5].target, rtol=1e-6)
    assert cache.window[5] == 105 and cache.t_end_ns[5] == 106 * 20_000_000
    assert not cache.has_rgb[3] and cache.has_rgb[4]
    assert cache.visible.dtype == np.bool_ and not cache.visible[1] and cache.visible[2]
    m = cache.manifest
    assert m['splits'] == {'train': 36, 'val': 12, 'test1': 12, 'test2': 12}
    assert len(cache.hash) == 64


def test_gather_and_stacking(tmp_path):
    cache = Cache(make_cache(tmp_path / 'cache')[0])
    one = cache.samples('train')
    assert one.shape == (36, 1)
    two = cache.samples('train', 2)
    assert two.shape == (33, 2)  # the first window of each recording has no predecessor
    assert np.all(two[:, 1] - two[:, 0] == 1)
    d = cache.gather(two[[0, 5]])
    assert d['events'].shape == (2, 2, 80, 80) and d['rgb'].shape == (2, 6, 80, 80)
    np.testing.assert_allclose(d['events'][0, 0], cache.events[two[0, 0]], atol=1e-6)
    np.testing.assert_array_equal(d['targets'][1], cache.targets[two[5, 1]])
    # window 3 has no image: zeros (the input side's policy), not uint8 0 = -1
    d = cache.gather(np.array([[3], [4]]))
    assert np.all(d['rgb'][0] == 0.0) and np.any(d['rgb'][1] != 0.0)
    assert cache.samples(['val', 'test1']).shape == (24, 1)


def test_rgb_uint8_round_trip():
    x = np.linspace(-1, 1, 511, dtype=np.float32)
    assert np.abs(rgb_from_uint8(rgb_to_uint8(x)) - x).max() <= 1 / 255 + 1e-6
    assert rgb_to_uint8(np.array([-1.0, 1.0])).tolist() == [0, 255]


def test_rerun_does_nothing_and_changes_rebuild(tmp_path):
    folder, recs, source = make_cache(tmp_path / 'cache')
    calls = []

    def counting(rec, params):
        calls.append(rec.name)
        return source(rec, params)

    before = (folder / 'events.npy').stat().st_mtime_ns
    _, built = build_cache(recs, folder, source=counting, progress=False)
    assert not built and calls == [] and (folder / 'events.npy').stat().st_mtime_ns == before
    h = Cache(folder).hash
    (recs[0].path / 'metadata.yaml').write_text('seed: changed\n')
    _, built = build_cache(recs, folder, source=counting, progress=False)
    assert built and len(calls) == 6 and Cache(folder).hash != h
    _, built = build_cache(recs, folder, BuildParams(full_scale=8.0), source=counting,
                           progress=False)
    assert built  # other parameters, other tensors
    assert not any(p.name.startswith('.cache') for p in tmp_path.iterdir())


def test_errors(tmp_path):
    with pytest.raises(ConfigError, match="is not a dataset cache \\(no manifest.json\\)"):
        Cache(tmp_path)
    recs = [Recording('a', tmp_path), Recording('a', tmp_path)]
    with pytest.raises(ConfigError, match=r"names must be unique, \['a'\] appear twice"):
        build_cache(recs, tmp_path / 'c', source=lambda r, p: iter(()))
    with pytest.raises(ConfigError, match="recording 'a' has unknown split 'dev'"):
        build_cache([Recording('a', tmp_path, split='dev')], tmp_path / 'c')
    with pytest.raises(BagError, match="bag '.*nope' does not exist"):
        find_recordings([str(tmp_path / 'nope')])
    (tmp_path / 'notes.txt').write_text('x')
    with pytest.raises(BagError, match=r'neither a bag folder nor a \.mcap/\.db3 file'):
        find_recordings([str(tmp_path / 'notes.txt')])
    with pytest.raises(ConfigError, match='holds no bag'):
        find_recordings([str(tmp_path)])


def test_find_recordings_splits(tmp_path):
    for split, name in (('train', 'a'), ('val', 'b'), ('other', 'c')):
        (tmp_path / split / name).mkdir(parents=True)
        (tmp_path / split / name / 'metadata.yaml').write_text('x')
    recs = {r.name: r.split for r in find_recordings([str(tmp_path)])}
    assert recs == {'a': 'train', 'b': 'val', 'c': 'train'}
    splits = tmp_path / 'splits.json'
    splits.write_text(json.dumps({'test1': ['c'], 'a': 'test2'}))
    recs = {r.name: r.split for r in find_recordings([str(tmp_path)], str(splits))}
    assert recs == {'a': 'test2', 'b': 'val', 'c': 'test1'}


BUNDLED = sorted(p.parent for p in Path(__file__).resolve().parents[2].glob('bags/*/metadata.yaml'))


@pytest.mark.skipif(not BUNDLED, reason='no bundled bags in bags/')
def test_bundled_bag_through_pipeline_and_labels(tmp_path):
    rec = Recording(BUNDLED[0].name, BUNDLED[0])
    folder, built = build_cache([rec], tmp_path / 'c', progress=False)
    cache = Cache(folder)
    assert built and len(cache) > 5
    ttc = np.asarray(cache.targets[:, 2])
    assert np.all(ttc > 0) and np.all(np.diff(ttc) < 0)  # counts down, window by window
    assert np.all(np.diff(np.asarray(cache.window)) == 1)
    assert np.all(np.abs(np.asarray(cache.events, np.float32)) <= 1)
    assert np.asarray(cache.has_rgb)[1:].all()  # the first window may close before a frame
    assert cache.recordings[0]['meta']['event_width'] == 320
    assert 0.0 < np.asarray(cache.visible).mean() <= 1.0  # from the scenario's camera
