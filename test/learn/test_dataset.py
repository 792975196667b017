"""The dataset cache: layout, memory mapping, stacking, and 'nothing to do' re-runs."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from cache_helpers import make_cache, synthetic_windows

from eva_ros.errors import BagError, ConfigError
from eva_ros.learn.dataset import (
    BALL_ARRAYS,
    BuildParams,
    Cache,
    Recording,
    ball_targets,
    build_cache,
    find_recordings,
    rgb_from_uint8,
    rgb_to_uint8,
)
from eva_ros.track.camera import CameraModel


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
    # in flight: the windows that start after the scenario's release (these bags hold the
    # hold and wind-up too)
    release = cache.recordings[0]['meta']['release_ns']
    np.testing.assert_array_equal(cache.in_flight,
                                  np.asarray(cache.t_end_ns) - 20_000_000 >= release)
    ttc = np.asarray(cache.targets[:, 2])
    assert np.all(ttc > 0) and np.all(np.diff(ttc) < 0)  # counts down, window by window
    assert np.all(np.diff(np.asarray(cache.window)) == 1)
    assert np.all(np.abs(np.asarray(cache.events, np.float32)) <= 1)
    assert np.asarray(cache.has_rgb)[1:].all()  # the first window may close before a frame
    assert cache.recordings[0]['meta']['event_width'] == 320
    assert 0 < np.asarray(cache.in_flight).sum() < len(cache)
    assert 0.0 < np.asarray(cache.visible).mean() <= 1.0  # from the scenario's camera
    # the ball targets use the same camera (and the simulated drone is not rotated):
    # visible where `visible` says, inside the image
    assert cache.recordings[0]['meta']['ball_camera'] == 'scenario'
    seen = np.asarray(cache.ball_visible)
    np.testing.assert_array_equal(seen, np.asarray(cache.visible))
    uv, r = np.asarray(cache.ball_uv), np.asarray(cache.ball_radius)
    assert np.isfinite(uv[seen]).all() and np.isnan(uv[~seen]).all()
    assert np.all((uv[seen] >= -0.5) & (uv[seen] < 319.5))
    assert np.all((r[seen] > 1.0) & (r[seen] < 200.0))


def test_compressed_frames_build_as_the_raw_ones(tmp_path):
    """A bag with its frames on the compressed transport (JPEG) gives the cache of the same
    recording with raw frames: the same windows, events and labels, each window paired with
    the same frame, the pixels within JPEG's error."""
    import dataclasses

    from eva_ros.sim import bagio
    from eva_ros.sim.recording import simulate
    from eva_ros.sim.scenario import SimConfig, sample_scenario

    sc = sample_scenario(9, 'inside', SimConfig(max_duration=0.3))
    jpeg = dataclasses.replace(sc, config=dataclasses.replace(sc.config,
                                                              image_transport='compressed'))
    caches = []
    for name, scenario in (('raw', sc), ('jpeg', jpeg)):
        path = bagio.write_bag(simulate(scenario), tmp_path / name / 'throw')
        folder, _ = build_cache([Recording('throw', path)], tmp_path / f'c_{name}', progress=False)
        caches.append(Cache(folder))
    raw, jpg = caches
    assert len(raw) == len(jpg) > 5
    for field in ('events', 'targets', 't_end_ns', 'has_rgb', 'in_flight', 'ball_uv'):
        np.testing.assert_array_equal(np.asarray(getattr(raw, field)),
                                      np.asarray(getattr(jpg, field)), err_msg=field)
    assert np.asarray(raw.has_rgb).sum() > 5
    diff = np.asarray(raw.rgb, np.float32) - np.asarray(jpg.rgb, np.float32)
    assert np.abs(diff).mean() < 1.5  # uint8 levels, after the 80 x 80 resize
    meta = jpg.recordings[0]['meta']
    assert (meta['rgb_width'], meta['rgb_height']) == (640, 480)


# ----------------------------------------------------------------------------- ball targets

F_DEFAULT = 160.0 / math.tan(math.radians(35.0))  # the default camera's focal length, px


def _targets(ball_body, cam=None, quat=None, drone=(0.0, 0.0, 0.0)):
    """ball_targets of one ball position (m, world frame), the drone still at ``drone``."""
    ball = np.asarray(ball_body, float).reshape(1, 3).repeat(2, 0)
    dr = np.asarray(drone, float).reshape(1, 3).repeat(2, 0)
    stamps = np.array([0, 1_000_000_000])
    q = None if quat is None else np.asarray(quat, float).reshape(1, 4).repeat(2, 0)
    vis, uv, r = ball_targets(cam or CameraModel(), [500_000_000], stamps, ball, stamps, dr, q)
    return bool(vis[0]), uv[0], float(r[0])


def test_ball_straight_ahead_projects_to_the_principal_point():
    # default camera: 6 cm forward, 2.5 cm left, 2 cm up of base_link, looking along +x;
    # the ball 2 m in front of it is on the optical axis at depth 2 m
    vis, uv, r = _targets((0.06 + 2.0, 0.025, 0.02))
    assert vis
    np.testing.assert_allclose(uv, (159.5, 159.5), atol=1e-4)
    assert r == pytest.approx(F_DEFAULT * 0.075 / 2.0, rel=1e-6)  # 8.569 px
    assert r == pytest.approx(8.5694, abs=1e-3)


def test_ball_left_and_up_known_position():
    # 0.5 m left (optical -x: u falls) and 0.25 m up (optical -y: v falls), depth 2 m
    vis, uv, r = _targets((2.06, 0.025 + 0.5, 0.02 + 0.25))
    assert vis
    np.testing.assert_allclose(uv, (159.5 - F_DEFAULT * 0.25, 159.5 - F_DEFAULT * 0.125),
                               atol=1e-3)  # (102.37, 130.94)
    assert r == pytest.approx(F_DEFAULT * 0.075 / 2.0, rel=1e-6)  # depth, not distance


def test_ball_behind_or_outside_the_image_is_not_visible():
    for ball in ((0.06 - 1.0, 0.025, 0.02),  # 1 m behind the camera
                 (2.06, 0.025 + 3.0, 0.02),  # far left: u = 159.5 - 1.5 f < -0.5
                 (2.06, 0.025, 0.02 - 3.0)):  # far below
        vis, uv, r = _targets(ball)
        assert not vis and np.isnan(uv).all() and math.isnan(r)


def test_image_edges_and_intrinsics_from_metadata():
    # a 100 x 50 camera with fx 100, fy 200, principal point (49.5, 24.5), 1 m ahead:
    # u = 100 * x + 49.5, v = 200 * y + 24.5 (x right = -body y, y down = -body z)
    cam = CameraModel.from_meta({'event_camera': {
        'width': 100, 'height': 50, 'fx': 100.0, 'fy': 200.0, 'cx': 49.5, 'cy': 24.5,
        'position': [0.0, 0.0, 0.0], 'rpy': [0.0, 0.0, 0.0]}})
    vis, uv, r = _targets((1.0, 0.5, 0.0), cam)  # u = -0.5: the left edge is inside
    assert vis and uv[0] == pytest.approx(-0.5, abs=1e-4)
    assert r == pytest.approx(150.0 * 0.075, rel=1e-6)  # f = (fx + fy) / 2
    vis, _, _ = _targets((1.0, -0.5, 0.0), cam)  # u = 99.5 = width - 0.5: outside
    assert not vis
    vis, uv, _ = _targets((1.0, 0.0, -0.1249), cam)  # v = 24.5 + 24.98 = 49.48
    assert vis and uv[1] == pytest.approx(49.48, abs=1e-3)


def test_drone_orientation_and_mid_window_interpolation():
    # the drone yawed 90 degrees left: its x axis is the world's y; a ball 2 m in front of
    # its camera is at world (-0.025, 2.06, 0.02)
    q = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    vis, uv, r = _targets((-0.025, 2.06, 0.02), quat=q)
    assert vis
    np.testing.assert_allclose(uv, (159.5, 159.5), atol=1e-4)
    # the same world point seen without the rotation is far to the left, out of view
    assert not _targets((-0.025, 2.06, 0.02))[0]
    # the ball moves from 3 m to 1 m depth in 1 s; at 0.5 s it is at 2 m
    stamps = np.array([0, 1_000_000_000])
    ball = np.array([[3.06, 0.025, 0.02], [1.06, 0.025, 0.02]])
    vis, uv, r = ball_targets(CameraModel(), [500_000_000], stamps, ball, stamps,
                              np.zeros((2, 3)))
    assert vis[0] and r[0] == pytest.approx(F_DEFAULT * 0.075 / 2.0, rel=1e-6)
    assert uv.dtype == np.float32 and r.dtype == np.float32


def test_ball_arrays_in_the_cache(tmp_path):
    cache = Cache(make_cache(tmp_path / 'cache')[0])
    assert cache.has_ball_targets and cache.manifest['version'] == 3
    assert cache.ball_visible.dtype == np.bool_ and cache.ball_visible.shape == (72,)
    assert cache.ball_uv.dtype == np.float32 and cache.ball_uv.shape == (72, 2)
    assert cache.ball_radius.dtype == np.float32 and cache.ball_radius.shape == (72,)
    first = list(synthetic_windows(0))
    np.testing.assert_array_equal(cache.ball_visible[:12], [w.ball_visible for w in first])
    np.testing.assert_allclose(cache.ball_uv[5], first[5].ball_uv, rtol=1e-6)
    assert cache.ball_radius[5] == pytest.approx(first[5].ball_radius, rel=1e-6)
    assert np.isnan(cache.ball_uv[1]).all() and np.isnan(cache.ball_radius[1])  # not seen
    d = cache.gather(np.array([[1], [5]]))
    assert d['ball_visible'].tolist() == [False, True] and d['ball_uv'].shape == (2, 2)


def test_version_1_cache_reads_without_ball_targets(tmp_path):
    folder = make_cache(tmp_path / 'cache')[0]
    manifest = json.loads((folder / 'manifest.json').read_text())
    (folder / 'manifest.json').write_text(json.dumps({**manifest, 'version': 1}))
    for name in BALL_ARRAYS:
        (folder / f'{name}.npy').unlink()
    cache = Cache(folder)
    assert not cache.has_ball_targets and cache.ball_uv is None
    assert 'ball_uv' not in cache.gather(np.array([[0]]))
    assert len(cache.samples('train')) == 36


def _with_wind_up(windows, held: int):
    """The first ``held`` windows before the release (in_flight False)."""
    for i, w in enumerate(windows):
        w.in_flight = i >= held
        yield w


def test_windows_before_the_release_are_kept_but_not_sampled(tmp_path):
    recs = [Recording(name=f'throw_{i:03d}', path=tmp_path / f'bag_{i}', split=s)
            for i, s in enumerate(('train', 'val'))]
    for r in recs:
        r.path.mkdir()
        (r.path / 'metadata.yaml').write_text('x: 1\n')

    def source(rec, _params):
        return _with_wind_up(synthetic_windows(int(rec.name[-1])), 4)

    cache = Cache(build_cache(recs, tmp_path / 'c', source=source, progress=False)[0])
    assert len(cache) == 24 and cache.in_flight.dtype == np.bool_
    np.testing.assert_array_equal(cache.in_flight[:12], [False] * 4 + [True] * 8)
    # training and evaluation: the windows in flight only; a pair needs both in flight
    np.testing.assert_array_equal(cache.samples('train')[:, 0], np.arange(4, 12))
    np.testing.assert_array_equal(cache.samples('val', 2), np.c_[16:23, 17:24])  # not (15, 16)
    m = cache.manifest
    assert m['windows'] == 16 and m['windows_before_release'] == 8
    assert m['splits']['train'] == 8 and m['recordings'][0]['windows_before_release'] == 4


def test_version_2_cache_reads_as_all_in_flight(tmp_path):
    folder = make_cache(tmp_path / 'cache')[0]
    manifest = json.loads((folder / 'manifest.json').read_text())
    (folder / 'manifest.json').write_text(json.dumps({**manifest, 'version': 2}))
    (folder / 'in_flight.npy').unlink()
    cache = Cache(folder)
    assert cache.in_flight.all() and len(cache.in_flight) == len(cache) == 72
    assert len(cache.samples('train')) == 36 and len(cache.samples('train', 2)) == 33
