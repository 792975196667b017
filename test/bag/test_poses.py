"""The one pose reader: /vicon/ball and /vicon/drone as arrays, worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest
from ros_helpers import header, write_bag

from eva_ros.bag.poses import read_pose_series, read_poses
from eva_ros.bag.reader import Bag
from eva_ros.bag.types import typestore
from eva_ros.errors import BagError
from eva_ros.topics import BALL, DRONE

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
POSE_TOPICS = {BALL.name: (BALL.msgtype, 'reliable'), DRONE.name: (DRONE.msgtype, 'reliable')}


def pose(stamp_ns: int, xyz, quat=(0.0, 0.0, 0.0, 1.0)):
    types = typestore().types
    return types['geometry_msgs/msg/PoseStamped'](
        header=header(stamp_ns, 'world'),
        pose=types['geometry_msgs/msg/Pose'](
            position=types['geometry_msgs/msg/Point'](*map(float, xyz)),
            orientation=types['geometry_msgs/msg/Quaternion'](*map(float, quat))))


def pose_bag(path, ball_ms, drone_ms):
    """Ball at x = ms / 10 (m), drone at y = ms, quaternion z = ms (not unit: a marker).
    Ball samples are received in list order, 5 ms apart, whatever their stamps."""
    msgs = [(BALL.name, T0 + (5 * i + 1) * MS, pose(T0 + ms * MS, (ms / 10, 0, 0)))
            for i, ms in enumerate(ball_ms)]
    msgs += [(DRONE.name, T0 + (ms + 1) * MS, pose(T0 + ms * MS, (0, ms, 0), (0, 0, ms, 1)))
             for ms in drone_ms]
    msgs.sort(key=lambda m: m[1])
    return write_bag(path, POSE_TOPICS, msgs)


def test_series_sorted_by_header_stamp(tmp_path):
    # The ball's 10 ms sample is received before its 5 ms one (its receive time is earlier).
    path = pose_bag(tmp_path / 'b', [0, 10, 5, 15, 20], [0, 20])
    with Bag(path) as bag:
        received = [m.msg.pose.position.x for m in bag.messages([BALL.name])]
        assert received == [0.0, 1.0, 0.5, 1.5, 2.0]
        series = read_pose_series(bag, (BALL.name, DRONE.name, '/vicon/absent'))
    ball = series[BALL.name]
    assert ball.stamp_ns.tolist() == [T0 + k * MS for k in (0, 5, 10, 15, 20)]
    assert ball.position[:, 0].tolist() == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert ball.orientation.tolist() == [[0.0, 0.0, 0.0, 1.0]] * 5
    assert len(series['/vicon/absent']) == 0
    assert series['/vicon/absent'].position.shape == (0, 3)


def test_drone_on_the_ball_clock(tmp_path):
    # Drone samples at 0 and 20 ms: y interpolates linearly (y = ms); the orientation is
    # the drone's first sample at or after each ball stamp (the last one past its end).
    path = pose_bag(tmp_path / 'b', [0, 5, 10, 15, 20, 25], [0, 20])
    with Bag(path) as bag:
        poses = read_poses(bag)
    assert poses.t0_ns == T0
    assert poses.t == pytest.approx([0.0, 0.005, 0.010, 0.015, 0.020, 0.025], abs=1e-12)
    assert poses.ball[:, 0] == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    assert poses.drone[:, 1] == pytest.approx([0.0, 5.0, 10.0, 15.0, 20.0, 20.0])
    assert poses.drone_quat[:, 2].tolist() == [0.0, 20.0, 20.0, 20.0, 20.0, 20.0]
    assert poses.drone_samples.stamp_ns.tolist() == [T0, T0 + 20 * MS]


def test_too_few_poses(tmp_path):
    path = pose_bag(tmp_path / 'few', [0, 5, 10, 15], [0])
    with Bag(path) as bag, pytest.raises(
            BagError, match=r"'.*few' has too few /vicon/ball / /vicon/drone poses \(4 and 1;"):
        read_poses(bag)
    path = write_bag(tmp_path / 'none', {}, [])
    with Bag(path) as bag, pytest.raises(BagError, match=r'\(0 and 0; at least 5 and 1'):
        read_poses(bag)


def test_same_as_the_simulator_wrote(tmp_path):
    """Through the simulator's bag: its positions back as it wrote them."""
    from eva_ros.sim import bagio
    from eva_ros.sim.recording import simulate
    from eva_ros.sim.scenario import SimConfig, sample_scenario

    rec = simulate(sample_scenario(6, 'miss', SimConfig(max_duration=0.16, rgb=False)))
    path = bagio.write_bag(rec, tmp_path / 'throw')
    with Bag(path) as bag:
        poses = read_poses(bag)
    np.testing.assert_array_equal(poses.ball, rec.ball_world)
    np.testing.assert_allclose(poses.drone, rec.drone_world, atol=1e-12)
