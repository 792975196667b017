"""Static transforms composed into a camera's mounting, against answers worked by hand.

Conventions (tf2's): a transform parent -> child with rotation q and translation t puts a
point p of the child frame at R(q) p + t in the parent frame. The camera optical frame
(x right, y down, z forward) sits in its body frame (x forward, y left, z up) with
R_opt = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]] (columns: the optical x, y, z axes in the
body frame), quaternion (-0.5, 0.5, -0.5, 0.5), as every ROS camera's
``*_optical_frame`` joint.
"""

import math

import numpy as np
import pytest

from eva_ros.errors import ConfigError
from eva_ros.track.camera import CameraModel
from eva_ros.track.frames import (
    StaticTransform,
    TransformTree,
    camera_mounting,
    rotation_matrix,
    rpy_from_matrix,
)

OPTICAL_Q = (-0.5, 0.5, -0.5, 0.5)
OPTICAL_R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
H = math.sqrt(0.5)


def test_quaternions_are_the_rotations_worked_by_hand():
    np.testing.assert_allclose(rotation_matrix(OPTICAL_Q), OPTICAL_R, atol=1e-15)
    # 90 deg about z: x -> y, y -> -x
    np.testing.assert_allclose(rotation_matrix((0.0, 0.0, H, H)),
                               [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    # 180 deg about z
    np.testing.assert_allclose(rotation_matrix((0.0, 0.0, 1.0, 0.0)),
                               [[-1, 0, 0], [0, -1, 0], [0, 0, 1]], atol=1e-15)


def test_a_chain_of_two_transforms():
    """base_link -> cam_link: 90 deg yaw (looking left), at (0.06, 0.025, 0.12);
    cam_link -> cam_optical: the optical rotation, 1 cm forward of the body origin.

    By hand: R = Rz(90) R_opt = [[1, 0, 0], [0, 0, 1], [0, -1, 0]] (the optical axis z
    maps to +y of base_link: the camera looks left; its right, x, is forward; its down,
    y, is down); t = Rz(90) (0.01, 0, 0) + (0.06, 0.025, 0.12) = (0.06, 0.035, 0.12).
    """
    tree = TransformTree()
    assert tree.add([
        StaticTransform('cam_link', 'cam_optical', (0.01, 0.0, 0.0), OPTICAL_Q),
        StaticTransform('base_link', 'cam_link', (0.06, 0.025, 0.12), (0.0, 0.0, H, H)),
    ]) == []
    rot, trans = tree.pose('base_link', 'cam_optical')
    np.testing.assert_allclose(rot, [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-15)
    np.testing.assert_allclose(trans, (0.06, 0.035, 0.12), atol=1e-15)
    # the other way round: the inverse, p_opt = R^T (p_base - t)
    rot_back, trans_back = tree.pose('cam_optical', 'base_link')
    np.testing.assert_allclose(rot_back, rot.T, atol=1e-15)
    np.testing.assert_allclose(trans_back, -rot.T @ trans, atol=1e-15)
    # as a CameraModel: the body frame yawed 90 deg, and its rotation() gives R back
    position, rpy = camera_mounting(rot, trans)
    assert position == pytest.approx((0.06, 0.035, 0.12), abs=1e-15)
    assert rpy == pytest.approx((0.0, 0.0, math.pi / 2), abs=1e-12)
    np.testing.assert_allclose(CameraModel(position=position, rpy=rpy).rotation(), rot,
                               atol=1e-12)


def test_frames_joined_through_a_common_root():
    """world -> base_link: yaw 180 deg at (1, 2, 0); world -> cam_link: yaw 180 deg at
    (0.94, 2.0, 0.5); cam_link -> cam_optical: the optical rotation.

    By hand: T_base_opt = inv(T_world_base) T_world_opt: R = Rz(180)^T Rz(180) R_opt =
    R_opt, t = Rz(180)^T ((0.94, 2.0, 0.5) - (1, 2, 0)) = diag(-1, -1, 1) (-0.06, 0, 0.5)
    = (0.06, 0, 0.5): a level camera 6 cm in front of the drone centre, 50 cm up.
    """
    tree = TransformTree()
    tree.add([StaticTransform('world', 'base_link', (1.0, 2.0, 0.0), (0.0, 0.0, 1.0, 0.0)),
              StaticTransform('world', 'cam_link', (0.94, 2.0, 0.5), (0.0, 0.0, 1.0, 0.0)),
              StaticTransform('cam_link', 'cam_optical', (0.0, 0.0, 0.0), OPTICAL_Q)])
    rot, trans = tree.pose('base_link', 'cam_optical')
    np.testing.assert_allclose(rot, OPTICAL_R, atol=1e-15)
    np.testing.assert_allclose(trans, (0.06, 0.0, 0.5), atol=1e-15)
    position, rpy = camera_mounting(rot, trans)
    assert rpy == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert position == pytest.approx((0.06, 0.0, 0.5), abs=1e-15)


def test_a_camera_pitched_down():
    """Pitch 30 deg (REP 103: positive pitch about y tips x down): quaternion (0, sin 15,
    0, cos 15). The optical axis (R's third column) is then (cos 30, 0, -sin 30) in
    base_link: forward and down."""
    s, c = math.sin(math.radians(15)), math.cos(math.radians(15))
    tree = TransformTree()
    tree.add([StaticTransform('base_link', 'cam_link', (0.1, 0.0, 0.0), (0.0, s, 0.0, c)),
              StaticTransform('cam_link', 'cam_optical', (0.0, 0.0, 0.0), OPTICAL_Q)])
    rot, _ = tree.pose('base_link', 'cam_optical')
    np.testing.assert_allclose(rot[:, 2], (math.sqrt(3) / 2, 0.0, -0.5), atol=1e-15)
    _, rpy = camera_mounting(rot, np.zeros(3))
    assert rpy == pytest.approx((0.0, math.radians(30), 0.0), abs=1e-12)


def test_no_chain_and_a_later_transform_replacing_one():
    tree = TransformTree()
    tree.add([StaticTransform('base_link', 'a', (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
              StaticTransform('odom', 'b', (0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))])
    assert tree.pose('base_link', 'b') is None  # two trees
    assert tree.pose('base_link', 'nowhere') is None
    rot, trans = tree.pose('a', 'a')
    assert (rot == np.eye(3)).all() and (trans == 0).all()
    # a second broadcaster's message: b joins base_link (tf2 keeps one parent per child)
    tree.add([StaticTransform('base_link', 'b', (0.0, 0.0, 2.0), (0.0, 0.0, 0.0, 1.0))])
    _, trans = tree.pose('a', 'b')
    np.testing.assert_allclose(trans, (-1.0, 0.0, 2.0))


def test_bad_transforms_are_refused_by_name_and_the_rest_kept():
    tree = TransformTree()
    refused = tree.add([
        StaticTransform('base_link', 'a', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0)),
        StaticTransform('base_link', 'b', (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
        StaticTransform('base_link', 'base_link', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
        StaticTransform('', 'c', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
        StaticTransform('/base_link', '/d', (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.001)),
        StaticTransform('d', 'e', (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
        StaticTransform('e', 'base_link', (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
    ])
    assert refused == [
        "transform 'base_link' -> 'a' has rotation (0.0, 0.0, 0.0, 2.0), not a unit "
        'quaternion (|q|^2 = 4)',
        "transform 'base_link' -> 'b' has a non-finite value: translation (nan, 0.0, 0.0), "
        'rotation (0.0, 0.0, 0.0, 1.0)',
        "transform 'base_link' -> 'base_link' places a frame in itself",
        "transform '' -> 'c' has an empty frame id",
        "transform 'e' -> 'base_link' would close a loop of frames ('base_link' is above "
        "'e')",
    ]
    # '/base_link' is base_link (tf2 drops the slash); 1.001 is within tf2's tolerance
    # and normalised
    assert set(tree.transforms) == {'d', 'e'}
    assert tree.transforms['d'].parent == 'base_link'
    assert tree.transforms['d'].rotation == (0.0, 0.0, 0.0, 1.0)
    _, trans = tree.pose('base_link', 'e')
    np.testing.assert_allclose(trans, (2.0, 0.0, 0.0))


@pytest.mark.parametrize('rpy', [(0.1, -0.2, 0.3), (-3.0, 1.2, 2.9), (0.0, 0.0, -math.pi / 2),
                                 (0.004, 0.0087, -0.0031)])
def test_rpy_round_trip(rpy):
    r = CameraModel(rpy=rpy).rotation() @ CameraModel(rpy=(0, 0, 0)).rotation().T
    assert rpy_from_matrix(r) == pytest.approx(rpy, abs=1e-12)


def test_rpy_at_gimbal_lock_gives_the_same_rotation():
    r = CameraModel(rpy=(0.3, math.pi / 2, 0.5)).rotation()
    position, rpy = camera_mounting(r, np.zeros(3))
    assert rpy[0] == 0.0 and rpy[1] == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(CameraModel(rpy=rpy).rotation(), r, atol=1e-9)


def test_a_bad_transform_raises_a_config_error_naming_it():
    with pytest.raises(ConfigError, match=r"transform 'a' -> 'b' has rotation \(0, 0, 0, 0\), "
                                          r'not a unit quaternion \(\|q\|\^2 = 0\)'):
        StaticTransform('a', 'b', (0.0, 0.0, 0.0), (0, 0, 0, 0)).checked()
