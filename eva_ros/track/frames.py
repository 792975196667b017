"""Static transforms (as /tf_static carries them) composed into a camera's mounting.

A transform ``parent -> child`` (tf2's convention: ``header.frame_id`` the parent,
``child_frame_id`` the child) places the child frame in its parent: a point p given in
the child frame is ``R p + t`` in the parent frame, R the rotation of the quaternion
(x, y, z, w) and t the translation (m). Frames form trees (each child has one parent);
the pose of one frame in another composes the transforms along the path between them,
through their common root: ``T_a_b = inv(T_root_a) T_root_b``.

:func:`camera_mounting` turns the pose of a camera's optical frame (x right, y down,
z forward, REP 103) in the drone frame into the ``position`` and ``rpy`` of
:class:`~eva_ros.track.camera.CameraModel`, whose ``rotation()`` gives that pose back.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from eva_ros.errors import ConfigError
from eva_ros.track.camera import CameraModel

QUATERNION_TOLERANCE = 0.01
"""Largest |q.q - 1| accepted (then normalised): tf2's own tolerance (BufferCore refuses
a transform whose quaternion is further from unit length)."""

# CameraModel's rotation at rpy (0, 0, 0): the optical axes in the camera body frame
# (x forward, y left, z up); a mounting's body rotation is R_optical times its inverse.
_BODY_FROM_OPTICAL = CameraModel(rpy=(0.0, 0.0, 0.0)).rotation()


@dataclass(frozen=True)
class StaticTransform:
    """One ``geometry_msgs/TransformStamped``: ``child`` placed in ``parent``.

    ``translation`` (m) and ``rotation`` (quaternion x, y, z, w) as the message has
    them; :meth:`checked` validates them.
    """

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]

    def checked(self) -> StaticTransform:
        """Self with the quaternion normalised and a leading '/' of the frame ids
        dropped (as tf2 does: ``/base_link`` is ``base_link``).

        Raises:
            ConfigError: an empty frame, a frame its own parent, a non-finite value, or a
                quaternion further than :data:`QUATERNION_TOLERANCE` from unit length.
        """
        parent, child = self.parent.removeprefix('/'), self.child.removeprefix('/')
        if not parent or not child:
            raise ConfigError(f'transform {self.parent!r} -> {self.child!r} has an empty '
                              'frame id')
        if parent == child:
            raise ConfigError(f'transform {self.parent!r} -> {self.child!r} places a frame '
                              'in itself')
        values = (*self.translation, *self.rotation)
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f'transform {self.parent!r} -> {self.child!r} has a non-finite '
                              f'value: translation {self.translation}, rotation '
                              f'{self.rotation}')
        norm2 = sum(q * q for q in self.rotation)
        if abs(norm2 - 1.0) > QUATERNION_TOLERANCE:
            raise ConfigError(f'transform {self.parent!r} -> {self.child!r} has rotation '
                              f'{self.rotation}, not a unit quaternion (|q|^2 = {norm2:g})')
        n = math.sqrt(norm2)
        x, y, z, w = (q / n for q in self.rotation)
        return StaticTransform(parent, child, self.translation, (x, y, z, w))


def rotation_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """The 3x3 rotation of the unit quaternion ``q`` = (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rpy_from_matrix(r: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad with ``r`` = Rz(yaw) Ry(pitch) Rx(roll) (REP 103 fixed
    axes), pitch in [-pi/2, pi/2]; at pitch +-pi/2 (gimbal lock) roll is 0."""
    m = np.asarray(r, dtype=np.float64)
    pitch = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    if abs(m[2, 0]) < 1.0 - 1e-12:
        roll = math.atan2(m[2, 1], m[2, 2])
        yaw = math.atan2(m[1, 0], m[0, 0])
    else:  # cos(pitch) = 0: only yaw - roll (or yaw + roll) is defined
        roll = 0.0
        yaw = math.atan2(-m[0, 1], m[1, 1])
    return roll + 0.0, pitch + 0.0, yaw + 0.0  # no -0.0 (it would print as -0.00)


class TransformTree:
    """The static transforms received so far, one per child frame (a later transform of
    the same child replaces the earlier one, as in tf2)."""

    def __init__(self) -> None:
        self._by_child: dict[str, StaticTransform] = {}

    def add(self, transforms: Iterable[StaticTransform]) -> list[str]:
        """Take ``transforms`` in; return one line per transform refused (naming it and
        why: see :meth:`StaticTransform.checked`, or a loop of frames it would close).
        The others are kept."""
        refused = []
        for tf in transforms:
            try:
                tf = tf.checked()
                if tf.child in self._ancestors(tf.parent):
                    raise ConfigError(f'transform {tf.parent!r} -> {tf.child!r} would close '
                                      f'a loop of frames ({tf.child!r} is above '
                                      f'{tf.parent!r})')
            except ConfigError as exc:
                refused.append(str(exc))
                continue
            self._by_child[tf.child] = tf
        return refused

    @property
    def transforms(self) -> Mapping[str, StaticTransform]:
        """{child frame: its transform}."""
        return dict(self._by_child)

    def _ancestors(self, frame: str) -> list[str]:
        """``frame`` and every frame above it, up to its root (no loop: :meth:`add`
        refuses the transform that would close one)."""
        out = [frame]
        while out[-1] in self._by_child:
            out.append(self._by_child[out[-1]].parent)
        return out

    def _from_root(self, frame: str) -> tuple[str, np.ndarray, np.ndarray]:
        """(root, R, t) of ``frame`` in the root of its tree."""
        rot, trans = np.eye(3), np.zeros(3)
        while frame in self._by_child:
            tf = self._by_child[frame]
            r = rotation_matrix(tf.rotation)
            # T_parent_frame composed with what is below: p_parent = r (rot p + trans) + t
            rot, trans = r @ rot, r @ trans + np.asarray(tf.translation, dtype=np.float64)
            frame = tf.parent
        return frame, rot, trans

    def pose(self, target: str, source: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(R, t) with ``p_target = R p_source + t``: the pose of frame ``source`` in frame
        ``target``; None when no chain of transforms joins them (different trees, or a
        frame never heard of). A frame's pose in itself is the identity."""
        if target == source:
            return np.eye(3), np.zeros(3)
        root_t, rot_t, trans_t = self._from_root(target)
        root_s, rot_s, trans_s = self._from_root(source)
        if root_t != root_s:
            return None
        # inv(T_root_target) T_root_source
        return rot_t.T @ rot_s, rot_t.T @ (trans_s - trans_t)


def camera_mounting(rotation: np.ndarray, translation: np.ndarray
                    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(position m, rpy rad) of :class:`CameraModel` for an optical frame at pose
    (``rotation``, ``translation``) in the drone frame (``p_drone = R p_optical + t``)."""
    body = np.asarray(rotation, dtype=np.float64) @ _BODY_FROM_OPTICAL.T
    x, y, z = (float(v) for v in translation)
    return (x, y, z), rpy_from_matrix(body)
