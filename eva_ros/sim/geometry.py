"""Frames and pinhole cameras of the simulated drone.

Frames (REP 103 / REP 105):

- ``world``: the Vicon frame. z up, floor at z = 0; its x axis points from the drone
  towards the thrower (the drone is placed yaw-aligned with it).
- ``base_link``: the drone. Origin at the drone's centre, x forward (towards the
  thrower), y left, z up; axes parallel to ``world``. The plane x = 0 faces the
  thrower: collision points are given as (y, z) in it.
- camera body frames (``<camera>_link``: x along the optical axis, y left, z up) sit on
  the drone looking along +x, with a per-recording mounting jitter (roll, pitch, yaw, then
  offset); their *optical* frames (``<camera>_optical_frame``, REP 103's suffix: z
  forward, x right, y down; ``event_camera_optical_frame``, ``camera_optical_frame``)
  are the ones images and events are expressed in, at the body frame's origin. /tf_static
  has the chain ``base_link`` -> ``<camera>_link`` -> ``<camera>_optical_frame`` of each,
  as a URDF's fixed joints give it. Pixel (u, v) = (column, row), pixel centres at integers,
  ``u = fx X/Z + cx``, ``v = fy Y/Z + cy`` (no lens distortion: a rectified pinhole).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

# Columns: the optical axes (x right, y down, z forward) in the camera body frame
# (x forward, y left, z up).
BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""The optical frame's rotation in the camera body frame (the same for every camera)."""


def rotation_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (radians), the REP 103 fixed-axis convention."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def quaternion_from_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix, w >= 0."""
    m = np.asarray(r, float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x = 0.25 * s, (m[2, 1] - m[1, 2]) / s
        y, z = (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x = (m[2, 1] - m[1, 2]) / s, 0.25 * s
        y, z = (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s
        y, z = 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s
        y, z = (m[1, 2] + m[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return tuple(float(c) for c in q)


@dataclasses.dataclass(frozen=True)
class Camera:
    """A pinhole camera mounted on the drone.

    ``position`` (m) and ``rpy`` (rad) place the camera body frame in ``base_link``.
    Focal lengths and principal point in pixels.
    """

    name: str
    frame_id: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    position: tuple[float, float, float]
    rpy: tuple[float, float, float]

    @classmethod
    def from_fov(cls, name, frame_id, width, height, hfov_deg, position, rpy) -> Camera:
        """Square pixels, principal point at the image centre, horizontal FOV in degrees."""
        f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
        return cls(
            name, frame_id, int(width), int(height), f, f,
            (width - 1) / 2, (height - 1) / 2, tuple(position), tuple(rpy),
        )  # fmt: skip

    @property
    def rotation(self) -> np.ndarray:
        """R such that p_base = R p_optical + position (optical frame -> base_link)."""
        return rotation_rpy(*self.rpy) @ BODY_FROM_OPTICAL

    @property
    def body_rotation(self) -> np.ndarray:
        """Rotation of the camera body frame in base_link (for tf)."""
        return rotation_rpy(*self.rpy)

    @property
    def body_frame(self) -> str:
        """The camera body frame's id (REP 103 / 105): ``<name>_link``."""
        return f'{self.name}_link'

    def to_optical(self, p_base: np.ndarray) -> np.ndarray:
        """Points (..., 3) from base_link to the optical frame (m)."""
        return (np.asarray(p_base, float) - np.asarray(self.position)) @ self.rotation

    def project(self, p_opt: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) of optical-frame points (m); Z must be positive."""
        p = np.asarray(p_opt, float)
        return np.stack(
            [self.fx * p[..., 0] / p[..., 2] + self.cx, self.fy * p[..., 1] / p[..., 2] + self.cy],
            axis=-1,
        )

    def sphere_radius_px(self, p_opt: np.ndarray, radius: float) -> np.ndarray:
        """Apparent radius (px) of a sphere of ``radius`` m centred at p_opt (pinhole,
        near the axis: f tan(asin(r / d)))."""
        d = np.linalg.norm(np.asarray(p_opt, float), axis=-1)
        s = np.clip(radius / d, 0, 0.999)
        return self.fx * s / np.sqrt(1 - s * s)

    def rays(self) -> np.ndarray:
        """Unit ray directions (height, width, 3) of the pixel centres, optical frame."""
        u = (np.arange(self.width) - self.cx) / self.fx
        v = (np.arange(self.height) - self.cy) / self.fy
        uu, vv = np.meshgrid(u, v)
        d = np.stack([uu, vv, np.ones_like(uu)], axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def intrinsics(self) -> np.ndarray:
        """3x3 camera matrix K."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])
