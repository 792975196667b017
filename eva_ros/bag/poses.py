"""The Vicon poses of a bag (``/vicon/ball``, ``/vicon/drone``) as arrays, read once.

The dataset builder (labels), the simulator's read-back and contact sheet, and the demo
(ground truth) all read the poses here: header stamps (ns) sorted, positions in the
world frame (m), orientations as quaternions (x, y, z, w), and the drone put on the
ball's clock. No rclpy: it reads a :class:`~eva_ros.bag.reader.Bag`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from eva_ros.bag.reader import Bag
from eva_ros.bag.types import stamp_ns
from eva_ros.errors import BagError
from eva_ros.topics import BALL, DRONE

MIN_BALL_POSES = 5
"""Fewest ball samples a bag must hold to be labelled (a trajectory, not a point)."""


@dataclass(frozen=True, eq=False)
class PoseSeries:
    """The samples of one PoseStamped topic, sorted by header stamp (stable for ties).

    ``stamp_ns`` (n,) int64 header stamps in ns; ``position`` (n, 3) float64 in m;
    ``orientation`` (n, 4) float64 quaternions (x, y, z, w).
    """

    stamp_ns: np.ndarray
    position: np.ndarray
    orientation: np.ndarray

    def __len__(self) -> int:
        return int(self.stamp_ns.size)


def read_pose_series(bag: Bag, topics: Sequence[str]) -> dict[str, PoseSeries]:
    """The PoseStamped samples of each of ``topics`` found in ``bag``, in one pass.

    A topic the bag lacks gets an empty series. Raises BagError for an unreadable bag
    or a message that does not deserialise.
    """
    raw: dict[str, tuple[list[int], list[tuple[float, float, float]],
                         list[tuple[float, float, float, float]]]] = {
        t: ([], [], []) for t in topics}
    present = [t for t in topics if t in bag.topics]
    for m in bag.messages(present):
        stamps, xyz, quat = raw[m.topic]
        p, o = m.msg.pose.position, m.msg.pose.orientation
        stamps.append(stamp_ns(m.msg.header.stamp))
        xyz.append((p.x, p.y, p.z))
        quat.append((o.x, o.y, o.z, o.w))
    out = {}
    for topic, (stamps, xyz, quat) in raw.items():
        t = np.asarray(stamps, np.int64)
        order = np.argsort(t, kind='stable')
        out[topic] = PoseSeries(t[order], np.asarray(xyz, np.float64).reshape(-1, 3)[order],
                                np.asarray(quat, np.float64).reshape(-1, 4)[order])
    return out


@dataclass(frozen=True, eq=False)
class Poses:
    """The ball and the drone of a bag on the ball's clock.

    ``t0_ns``: header stamp (ns) of the first ball sample; ``t`` (n,) s since then, one
    per ball sample; ``ball`` (n, 3) and ``drone`` (n, 3) positions in the world frame
    (m), the drone linearly interpolated at the ball's stamps; ``drone_quat`` (n, 4) the
    drone orientation (x, y, z, w) of its first sample at or after each ball stamp (the
    last one past its end). ``ball_samples`` / ``drone_samples``: the samples as recorded.
    """

    t0_ns: int
    t: np.ndarray
    ball: np.ndarray
    drone: np.ndarray
    drone_quat: np.ndarray
    ball_samples: PoseSeries
    drone_samples: PoseSeries


def read_poses(bag: Bag) -> Poses:
    """The /vicon/ball and /vicon/drone poses of ``bag``, the drone on the ball's clock.

    Raises:
        BagError: the bag cannot be read, or it holds fewer than :data:`MIN_BALL_POSES`
            ball poses or no drone pose.
    """
    series = read_pose_series(bag, (BALL.name, DRONE.name))
    b, d = series[BALL.name], series[DRONE.name]
    if len(b) < MIN_BALL_POSES or not len(d):
        raise BagError(f'bag {str(bag.path)!r} has too few {BALL.name} / {DRONE.name} poses '
                       f'({len(b)} and {len(d)}; at least {MIN_BALL_POSES} and 1 needed)')
    t0 = int(b.stamp_ns[0])
    t = (b.stamp_ns - t0) * 1e-9
    # Interpolated in s from t0: absolute ns as float64 would round to 256 ns.
    t_drone = (d.stamp_ns - t0) * 1e-9
    drone = np.stack([np.interp(t, t_drone, d.position[:, a]) for a in range(3)], axis=1)
    quat = d.orientation[np.clip(np.searchsorted(d.stamp_ns, b.stamp_ns), 0, len(d) - 1)]
    return Poses(t0, t, b.position, drone, quat, b, d)
