"""Scenario sampling: ABCD ranges, stratified categories, JSON round trip, errors."""

import dataclasses
import json

import numpy as np
import pytest

from eva_ros.errors import ConfigError
from eva_ros.learn.labels import LabelConfig, find_collision
from eva_ros.sim import scenario as sim_scenario
from eva_ros.sim.recording import ball_trajectory, vicon


def test_same_seed_same_scenario():
    assert sim_scenario.sample_scenario(3, 'outside') == sim_scenario.sample_scenario(3, 'outside')
    assert sim_scenario.sample_scenario(3, 'outside') != sim_scenario.sample_scenario(4, 'outside')


def test_throws_span_the_abcd_ranges():
    throws = [
        sim_scenario.sample_scenario(i, cat).throw
        for i in range(40)
        for cat in sim_scenario.CATEGORIES
    ]
    speed = np.array([t.speed for t in throws])
    length = np.array([t.flight_length for t in throws])
    elevation = np.array([t.elevation for t in throws])
    assert speed.min() >= 0.33 and speed.max() <= 7.74
    assert length.min() >= 0.50 and length.max() <= 2.47
    assert elevation.min() >= 0.02 and elevation.max() <= 2.01
    # And they spread over them.
    assert speed.min() < 1.0 and speed.max() > 5.0
    assert length.min() < 0.8 and length.max() > 2.2
    assert elevation.min() < 0.05 and elevation.max() > 1.0


@pytest.mark.parametrize('category', sim_scenario.CATEGORIES)
def test_category_holds_for_the_plane_label(category):
    # No barrier (the default): every throw aimed at the drone's plane x = 0, the category
    # that of its 'plane' label from the noisy Vicon poses, hand included.
    for seed in range(4):
        sc = sim_scenario.sample_scenario(seed, category)
        assert sc.barrier is None and sc.config.label_rule == 'plane'
        traj, contact = ball_trajectory(sc)
        t, ball, drone = vicon(sc, traj)
        col = find_collision(t, ball, drone, config=LabelConfig(rule='plane'))
        assert col.case == 'crossing' and contact is None
        assert col.inside == (category == 'inside')
        near = max(abs(col.point[1]), abs(col.point[2])) <= sim_scenario.NEAR_HALF
        assert near == (category != 'miss')
        # It crosses where and when it was aimed (the label fits the drag flight).
        assert sc.throw.target[0] == 0.0
        assert col.yz == pytest.approx(sc.throw.target[1:], abs=3e-3)
        assert col.t == pytest.approx(sc.throw.t_collision, abs=1e-3)


@pytest.mark.parametrize('category', sim_scenario.CATEGORIES)
def test_category_holds_for_the_barrier_label(category):
    # The ABCD set-up (--barrier): hits aimed at the barrier, the paper's label.
    config = sim_scenario.SimConfig(barrier=True)
    for seed in range(4):
        sc = sim_scenario.sample_scenario(seed, category, config)
        assert sc.barrier is not None and sc.config.label_rule == 'barrier'
        traj, contact = ball_trajectory(sc)
        t, ball, drone = vicon(sc, traj)
        col = find_collision(t, ball, drone, config=LabelConfig(rule='barrier'))
        assert col.inside == (category == 'inside')
        assert (contact is None) == (category == 'miss')
        assert sc.throw.target[0] == (0.0 if category == 'miss' else 0.375)


def test_no_barrier_no_plexiglass():
    sc = sim_scenario.sample_scenario(2, 'inside')
    assert sc.barrier is None and sc.vibration is None
    assert sc.transmission == 1.0 and sc.reflections_event == () == sc.reflections_rgb
    bar = sim_scenario.sample_scenario(2, 'inside', sim_scenario.SimConfig(barrier=True))
    assert bar.barrier.x == 0.30 and bar.vibration is not None
    assert 0.88 <= bar.transmission <= 0.93 and bar.reflections_event and bar.reflections_rgb
    for one in (sc, bar):
        assert sim_scenario.from_json(sim_scenario.to_json(one)) == one


def test_scenario_records_the_barrier_and_the_label_rule():
    doc = sim_scenario.to_dict(sim_scenario.sample_scenario(2, 'inside'))
    assert doc['config']['barrier'] is False and doc['barrier'] is None
    assert sim_scenario.label_rule(doc) == 'plane'
    bar = sim_scenario.to_dict(
        sim_scenario.sample_scenario(2, 'inside', sim_scenario.SimConfig(barrier=True))
    )
    assert bar['config']['barrier'] is True and sim_scenario.label_rule(bar) == 'barrier'
    # Written before the option existed: every recording had a barrier.
    del bar['config']['barrier']
    assert sim_scenario.label_rule(bar) == 'barrier'
    assert sim_scenario.from_dict(bar).config.barrier is True


def test_stratified_categories():
    cats = sim_scenario.categories(100, 7, sim_scenario.SimConfig(inside_share=0.5, miss_share=0.1))
    assert cats.count('inside') == 50 and cats.count('miss') == 10
    assert cats == sim_scenario.categories(100, 7, sim_scenario.SimConfig())
    assert cats != sim_scenario.categories(100, 8, sim_scenario.SimConfig())


def test_recording_seeds_differ_between_runs():
    a = {sim_scenario.recording_seed(0, i) for i in range(100)}
    b = {sim_scenario.recording_seed(1, i) for i in range(100)}
    assert len(a) == 100 and not a & b
    assert all(0 <= s < 2**63 for s in a)


def test_json_round_trip():
    sc = sim_scenario.sample_scenario(
        9, 'miss', sim_scenario.SimConfig(max_duration=0.5, rgb_encoding='bayer_rggb8')
    )
    assert sim_scenario.from_json(sim_scenario.to_json(sc)) == sc
    assert sim_scenario.to_json(
        sim_scenario.from_json(sim_scenario.to_json(sc))
    ) == sim_scenario.to_json(sc)
    assert sc.duration == pytest.approx(0.5)


def test_scenario_errors():
    with pytest.raises(ConfigError, match="unknown throw category 'wide'"):
        sim_scenario.sample_scenario(0, 'wide')
    with pytest.raises(ConfigError, match=r'inside_share 1.5 is outside \[0, 1\]'):
        sim_scenario.sample_scenario(0, config=sim_scenario.SimConfig(inside_share=1.5))
    with pytest.raises(ConfigError, match=r'miss_share 0.6 is outside \[0, 1 - inside_share'):
        sim_scenario.sample_scenario(0, config=sim_scenario.SimConfig(miss_share=0.6))
    with pytest.raises(ConfigError, match='max_duration 0.1 s must exceed post_collision'):
        sim_scenario.SimConfig(max_duration=0.1).validate()
    with pytest.raises(ConfigError, match="unknown rgb encoding 'yuv422'"):
        sim_scenario.SimConfig(rgb_encoding='yuv422').validate()
    with pytest.raises(ConfigError, match='packet_us 0 is not positive'):
        sim_scenario.SimConfig(packet_us=0).validate()
    data = sim_scenario.to_dict(sim_scenario.sample_scenario(0))
    with pytest.raises(ConfigError, match='scenario version 99 is not 1'):
        sim_scenario.from_dict({**data, 'version': 99})
    with pytest.raises(ConfigError, match=r"unknown Scenario field\(s\) \['extra'\]"):
        sim_scenario.from_dict({**data, 'extra': 1})
    del data['seed']
    with pytest.raises(ConfigError, match=r"missing Scenario field\(s\) \['seed'\]"):
        sim_scenario.from_dict(data)
    with pytest.raises(ConfigError, match='scenario is not valid JSON'):
        sim_scenario.from_json('{')


def test_scenario_documents_every_random_quantity():
    # The brief's list: lighting, background, thresholds, noise, ball look, camera jitter,
    # drag coefficient - all in the JSON.
    doc = json.loads(sim_scenario.to_json(sim_scenario.sample_scenario(1)))
    assert doc['room']['lights'] and doc['room']['texture_seed'] >= 0
    assert 0.4 <= doc['ball']['drag_coefficient'] <= 0.55
    for key in ('threshold_on', 'threshold_sigma', 'shot_rate_hz', 'leak_rate_hz'):
        assert key in doc['event_sensor']
    assert doc['ball_look']['albedo_rgb'] and doc['event_camera']['rpy']
    fields = {f.name for f in dataclasses.fields(sim_scenario.Scenario)}
    assert set(doc) == fields


def test_shared_rooms_keep_room_drone_place_and_ball_and_vary_the_throw():
    import dataclasses

    from eva_ros.sim.scenario import (
        SimConfig,
        from_dict,
        room_seed,
        sample_scenario,
        to_dict,
    )

    cfg = SimConfig(rooms=2)
    a = sample_scenario(11, 'inside', cfg, room_seed(5, 0))
    b = sample_scenario(12, 'outside', cfg, room_seed(5, 0))
    c = sample_scenario(13, 'inside', cfg, room_seed(5, 1))
    assert a.room == b.room and a.drone_position == b.drone_position
    assert a.ball_look == b.ball_look  # one lab, one ball
    assert a.throw != b.throw and a.event_sensor != b.event_sensor
    assert c.room != a.room and c.drone_position != a.drone_position
    assert c.ball_look != a.ball_look
    assert from_dict(to_dict(a)) == a and to_dict(a)['config']['rooms'] == 2
    # without shared rooms the recording's own stream draws the room, as before
    own = sample_scenario(11, 'inside', SimConfig())
    assert own.room != a.room and 'rooms' not in to_dict(own)['config']
    assert from_dict(to_dict(own)) == own
    with pytest.raises(ConfigError, match='rooms -1 is negative'):
        sample_scenario(11, 'inside', dataclasses.replace(cfg, rooms=-1))
