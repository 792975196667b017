"""The RGB pairing policies: 'wait' (a window waits for the frame exposed inside it) and
'latest' (decided when it closes, with the frames received by then), from the
Synchronizer to the model's record of how it was trained and the node's choice."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ros_helpers import tiny_model

from eva_ros.errors import ConfigError
from eva_ros.learn.train import rgb_pairing
from eva_ros.models.config import ModelConfig
from eva_ros.stream.sync import Synchronizer
from eva_ros.stream.windows import Window

MS = 1_000_000


def window(index: int) -> Window:
    """Window ``index``: ROS time [20 index, 20 (index + 1)) ms."""
    return Window(index=index, t_start_us=index * 20_000, t_end_us=(index + 1) * 20_000,
                  stamp_ns=(index + 1) * 20 * MS, frame=np.zeros((1, 80, 80), np.float32),
                  n_events=0)


def camera_stream(sync: Synchronizer, n: int, delay_ms: float):
    """Frames exposed at 20 k + 5 ms, received ``delay_ms`` later; window k closes at its
    end. Everything in receipt order; returns {window index: paired frame stamp ms}."""
    events = [((k + 1) * 20.0, 'window', k) for k in range(n)]
    events += [(20.0 * k + 5 + delay_ms, 'frame', k) for k in range(n)]
    paired = {}
    for _, kind, k in sorted(events, key=lambda e: (e[0], e[1] == 'window')):
        pairs = (sync.push_window(window(k)) if kind == 'window'
                 else sync.push_image((20 * k + 5) * MS, np.full((3, 80, 80), k, np.float32)))
        for p in pairs:
            paired[p.window.index] = None if p.image_stamp_ns is None else p.image_stamp_ns / MS
    return paired


@pytest.mark.parametrize('delay_ms', [16.0, 35.0, 55.0])
def test_wait_gets_the_frame_inside_latest_the_one_received(delay_ms):
    wait = camera_stream(Synchronizer(max_image_age_ns=20 * MS, max_wait_ns=10**9), 10,
                         delay_ms)
    latest = camera_stream(Synchronizer(max_image_age_ns=60 * MS, pairing='latest'), 10,
                           delay_ms)
    # wait: window k gets frame k (exposed inside it), whenever it arrives
    assert wait == {k: 20 * k + 5 for k in range(10)}
    # latest: decided as it closes (20 k + 20 ms), with the newest frame received by then
    # (frame j at 20 j + 5 + delay): frame k-1 at 16 and 35 ms, frame k-2 at 55 ms
    back = math.ceil((delay_ms - 15) / 20)
    assert latest == {k: (20 * (k - back) + 5 if k >= back else None) for k in range(10)}


def test_latest_never_waits_and_never_takes_a_frame_from_after_the_end():
    sync = Synchronizer(max_image_age_ns=40 * MS, pairing='latest')
    sync.push_image(25 * MS, np.ones((3, 80, 80), np.float32))  # inside window 1
    sync.push_image(45 * MS, np.ones((3, 80, 80), np.float32))  # after window 1's end
    (pair,) = sync.push_window(window(1))
    assert pair.image_stamp_ns == 25 * MS and sync.waiting == 0
    (pair,) = sync.push_window(window(4))  # 100 ms: the newest frame is 55 ms old
    assert pair.image_stamp_ns is None  # older than max_image_age: zeros
    assert sync.stats.inside == 1 and sync.stats.zeros == 1


def test_a_pairing_policy_is_checked():
    with pytest.raises(ConfigError, match="image pairing 'soon' is not one of"):
        Synchronizer(pairing='soon')


def test_the_model_records_how_it_was_paired():
    assert ModelConfig(modality='fusion').rgb_pairing_policy() == ('wait', 20_000)
    cfg = ModelConfig(modality='fusion', rgb_pairing=rgb_pairing('latest', 40_000))
    assert cfg.rgb_pairing_policy() == ('latest', 40_000)
    assert cfg.to_dict()['rgb_pairing'] == 'latest:40000'
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    # a model of before the policy: no key, paired by waiting
    old = ModelConfig(modality='fusion').to_dict()
    assert 'rgb_pairing' not in old and ModelConfig.from_dict(old).rgb_pairing == ''
    with pytest.raises(ConfigError, match="rgb_pairing 'latest:soon' is neither"):
        ModelConfig(modality='fusion', rgb_pairing='latest:soon')
    with pytest.raises(ConfigError, match='max_image_age_us 40000'):
        rgb_pairing('wait', 40_000)


@pytest.mark.parametrize(('param', 'trained', 'expect'), [
    ('model', '', ('wait', 20.0)),
    ('model', 'latest:40000', ('latest', 40.0)),
    ('wait', 'latest:40000', ('wait', 20.0)),
    ('latest', '', ('latest', 40.0)),
])
def test_the_node_pairs_as_the_model_was_trained_unless_told(tmp_path, param, trained,
                                                              expect):
    import dataclasses

    from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint
    from eva_ros.runtime.diagnostics import statuses
    from eva_ros.runtime.engine import Engine, PredictorConfig, load_model

    path = tiny_model(tmp_path, 'fusion')
    if trained:  # the same net, recorded as trained with the latest frame
        from eva_ros.models.build import build_model

        ck = load_checkpoint(path)
        config = dataclasses.replace(ck.config, rgb_pairing=trained)
        net = build_model(config)
        net.load_state_dict(ck.state_dict)
        path = tmp_path / 'latest.pt'
        save_checkpoint(path, net, config, ck.norm)
    cfg = PredictorConfig(model=str(path), backend='torch', image_pairing=param).validate()
    engine = Engine(cfg, load_model(cfg), lambda _p: None, lambda: 0, log=lambda _m: None)
    assert (engine.image_pairing, engine.max_image_age_ms) == expect
    assert engine.input.sync.pairing == expect[0]
    assert engine.input.sync.max_image_age_ns == expect[1] * MS
    image = next(s for s in statuses(None, engine.snapshot()) if s.concern == 'image input')
    assert dict(image.values)['image pairing'] == f'{expect[0]}, frames up to {expect[1]:g} ms old'


# -- the event camera a model was trained on (recorded like its pairing) -------------------
def test_the_training_camera_is_recorded_when_the_recordings_share_one():
    from eva_ros.learn.train import training_camera

    cam = {'fx': 228.5, 'fy': 228.5, 'cx': 159.5, 'cy': 159.5, 'width': 320}
    recs = [{'split': 'train', 'meta': {'event_camera': dict(cam)}} for _ in range(3)]
    recs.append({'split': 'val', 'meta': {'event_camera': {**cam, 'fx': 300.0}}})
    got = training_camera(recs)
    cfg = ModelConfig(task='detect', event_camera=got)
    assert cfg.trained_intrinsics() == (228.5, 228.5, 159.5, 159.5)  # val does not count
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert 'event_camera' not in ModelConfig().to_dict()  # unknown: the dict of before
    recs[0]['meta']['event_camera']['fx'] = 230.0  # two cameras in training: unknown
    assert training_camera(recs) == ''
    assert training_camera([{'split': 'train', 'meta': {}}]) == ''  # a set that does not say
    with pytest.raises(ConfigError, match='event_camera .* is not'):
        ModelConfig(event_camera='{"fx": 1}')
    with pytest.raises(ConfigError, match='focal lengths must be > 0'):
        ModelConfig(event_camera='{"fx": 0, "fy": 1, "cx": 0, "cy": 0}')


def test_the_shipped_detectors_say_their_training_camera():
    from eva_ros.models.backend import load_backend
    from eva_ros.runtime.engine import resolve_model

    for name in ('track-evs', 'track-fusion'):
        with load_backend(resolve_model(name)) as det:
            fx, fy, cx, cy = det.config.trained_intrinsics()
            assert (round(fx, 2), round(fy, 2), cx, cy) == (228.5, 228.5, 159.5, 159.5)
