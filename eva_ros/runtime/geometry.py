"""The tracker's event camera: from the parameters, or as the drone publishes it.

A tracker model projects the ball through a :class:`~eva_ros.track.camera.CameraModel`:
intrinsics (sensor size, fx, fy, cx, cy) and mounting (the optical frame's position and
orientation in the drone frame). :class:`CameraGeometry` holds the one in use. It starts
as the ``camera_*`` parameters; with ``camera_geometry`` ``auto`` (the default):

- the intrinsics come from the event camera's ``sensor_msgs/CameraInfo`` (K, width,
  height) once one is accepted. Refused, by name, counted, the parameters' (or the last
  accepted) intrinsics kept: a size other than the detector's sensor (its pixels are
  that sensor's), a focal length not positive or not finite, a principal point outside
  the sensor or not finite, binning or a region of interest (the detector sees whole
  sensor pixels). A non-zero distortion is said in one warning line (once per distinct
  distortion) and ignored: the tracker is a pinhole, like the simulator's camera and the
  detector's training, and K alone is the better guess than the parameters;
- the mounting comes from ``/tf_static``: the pose of the camera's optical frame in the
  drone frame (``drone_frame``), composed along the chain of static transforms that joins
  them (:class:`~eva_ros.track.frames.TransformTree`). The optical frame is the
  CameraInfo's ``header.frame_id``, or, before any CameraInfo, the event packets'.
  Transforms that are not finite, not unit quaternions or that would close a loop are
  refused, by name, counted.

The detector records the intrinsics of the camera it was trained on
(:meth:`~eva_ros.models.config.ModelConfig.trained_intrinsics`). A camera in use whose
focal length is more than :data:`TRAINED_FOCAL_TOL` from it, or whose principal point is
more than :data:`TRAINED_CENTRE_TOL_PX` away, is said by name: one warning line per
distinct camera, and a WARN in ``/diagnostics`` while it is in use (the detector then
sees the ball at other sizes and places than in training; the tracker still projects
through the camera in use).

Each change of the camera (or of where it comes from) is logged in one line and counted;
the engine takes it (:meth:`CameraGeometry.take_change`) before the next window and
starts the track again, since a track's state was estimated through the old camera.

Thread-safety: the ``offer_*`` methods may be called from any thread (the node's
executor); :meth:`take_change` from the worker.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable, Iterable

from eva_ros.topics import EVENT_CAMERA_INFO, TF_STATIC
from eva_ros.track.camera import CameraModel
from eva_ros.track.frames import StaticTransform, TransformTree, camera_mounting

GEOMETRY_SOURCES = ('auto', 'parameters')
"""``camera_geometry``: ``auto`` (published geometry where there is one, else the
parameters) or ``parameters`` (the ``camera_*`` parameters only)."""

PARAMETERS = 'parameters'
TRAINED_FOCAL_TOL = 0.02
"""Relative difference of fx or fy from the detector's training camera that is said."""
TRAINED_CENTRE_TOL_PX = 2.0
"""Distance (px) of cx or cy from the training camera's that is said."""


@dataclasses.dataclass(frozen=True)
class CameraInfoFields:
    """The fields of one ``sensor_msgs/CameraInfo`` that the geometry reads.

    ``k``: the 3x3 camera matrix, row-major (9 values, px); ``d``: the distortion
    coefficients of ``distortion_model``; ``roi``: (x_offset, y_offset, height, width),
    all 0 for the full sensor.
    """

    frame_id: str
    width: int
    height: int
    k: tuple[float, ...]
    d: tuple[float, ...] = ()
    distortion_model: str = ''
    binning_x: int = 0
    binning_y: int = 0
    roi: tuple[int, int, int, int] = (0, 0, 0, 0)


@dataclasses.dataclass(frozen=True)
class GeometryStatus:
    """What ``/diagnostics`` shows of the camera: where each half comes from, with its
    values, and the counts."""

    intrinsics: str
    mounting: str
    changes: int
    refused_camera_infos: int
    refused_transforms: int
    trained: str = ''  # the detector's training intrinsics ('' when it does not say)
    off_training: str = ''  # how the camera in use differs from them ('' within tolerance)


def describe_intrinsics(cam: CameraModel) -> str:
    """``320x320, fx 228.50, fy 228.50, cx 159.50, cy 159.50 px``."""
    return (f'{cam.width}x{cam.height}, fx {cam.fx:.2f}, fy {cam.fy:.2f}, cx {cam.cx:.2f}, '
            f'cy {cam.cy:.2f} px')


def describe_mounting(cam: CameraModel) -> str:
    """``at (0.060, 0.025, 0.020) m, rpy (0.00, 0.00, 0.00) deg`` (the optical frame's
    position in the drone frame; roll, pitch, yaw of the camera body, REP 103)."""
    x, y, z = cam.position
    r, p, w = (math.degrees(a) for a in cam.rpy)
    return f'at ({x:.3f}, {y:.3f}, {z:.3f}) m, rpy ({r:.2f}, {p:.2f}, {w:.2f}) deg'


class CameraGeometry:
    """The event camera the tracker uses (module doc).

    Args:
        parameters: the camera of the ``camera_*`` parameters (its size is the detector's
            sensor, checked by :func:`eva_ros.runtime.engine.make_tracker`).
        drone_frame: the frame the mounting is wanted in (``drone_frame``).
        use_topics: False for ``camera_geometry`` ``parameters``: every offer is ignored.
        camera_info_topic, tf_topic: the topics' names as subscribed, for messages.
        log: called with one warning line.
        trained: (fx, fy, cx, cy) px of the camera the detector was trained on, or None.
    """

    def __init__(self, parameters: CameraModel, drone_frame: str, use_topics: bool = True,
                 camera_info_topic: str = EVENT_CAMERA_INFO.name,
                 tf_topic: str = TF_STATIC.name,
                 log: Callable[[str], None] | None = None,
                 trained: tuple[float, float, float, float] | None = None) -> None:
        self.parameters = parameters
        self.trained = trained
        self.drone_frame = drone_frame
        self.use_topics = use_topics
        self._info_topic = camera_info_topic
        self._tf_topic = tf_topic
        self._log = log or (lambda _line: None)
        self._lock = threading.Lock()
        self._tree = TransformTree()
        self._info: CameraInfoFields | None = None  # the last accepted
        self._packet_frame = ''
        self._said: set[str] = set()  # refusals and distortions already logged
        self._camera = parameters
        self._sources = (PARAMETERS, PARAMETERS)
        self._pending: CameraModel | None = None
        self.changes = 0
        self.refused_camera_infos = 0
        self.refused_transforms = 0
        self._say_off_training(parameters)

    # -- inputs (any thread) ------------------------------------------------------------
    def offer_camera_info(self, info: CameraInfoFields) -> bool:
        """Take one CameraInfo; True when accepted (its intrinsics and frame are used),
        False when refused (counted, logged once per reason) or ignored (``parameters``)."""
        if not self.use_topics:
            return False
        reason = self._refusal(info)
        with self._lock:
            if reason is not None:
                self.refused_camera_infos += 1
                self._say(reason, f'camera info on {self._info_topic} refused '
                          f'({self.refused_camera_infos} so far): {reason}')
                return False
            if any(v != 0.0 for v in info.d):
                self._say(f'distortion {info.distortion_model} {info.d}',
                          f'camera info on {self._info_topic} has distortion '
                          f'{info.distortion_model!r} {list(info.d)}: ignored (the tracker '
                          'projects through K as a pinhole)')
            self._info = info
            self._update()
        return True

    def offer_transforms(self, transforms: Iterable[StaticTransform]) -> None:
        """Take the transforms of one ``/tf_static`` message (refused ones counted and
        logged once per reason)."""
        if not self.use_topics:
            return
        with self._lock:
            for line in self._tree.add(transforms):
                self.refused_transforms += 1
                self._say(line, f'transform on {self._tf_topic} refused '
                          f'({self.refused_transforms} so far): {line}')
            self._update()

    def note_packet_frame(self, frame_id: str) -> None:
        """The ``header.frame_id`` of an event packet: the optical frame to look up in the
        transforms while no CameraInfo has named one (cheap when unchanged)."""
        if frame_id == self._packet_frame or not self.use_topics:
            return
        with self._lock:
            self._packet_frame = frame_id
            self._update()

    # -- the worker -----------------------------------------------------------------------
    def take_change(self) -> CameraModel | None:
        """The new camera if it changed since the last call, else None."""
        if self._pending is None:  # the common case, without the lock
            return None
        with self._lock:
            cam, self._pending = self._pending, None
        return cam

    @property
    def camera(self) -> CameraModel:
        """The camera in use now."""
        with self._lock:
            return self._camera

    def status(self) -> GeometryStatus:
        """The sources and values of the camera in use, and the counts."""
        with self._lock:
            cam, (intr, mount) = self._camera, self._sources
            return GeometryStatus(f'{intr}: {describe_intrinsics(cam)}',
                                  f'{mount}: {describe_mounting(cam)}', self.changes,
                                  self.refused_camera_infos, self.refused_transforms,
                                  '' if self.trained is None else
                                  'fx {:.2f}, fy {:.2f}, cx {:.2f}, cy {:.2f} px'.format(
                                      *self.trained),
                                  self.off_training(cam))

    def off_training(self, cam: CameraModel) -> str:
        """How ``cam``'s intrinsics differ from the detector's training camera, naming
        each value beyond the tolerances ('' when within them or unknown)."""
        if self.trained is None:
            return ''
        out = []
        for name, now, then in zip(('fx', 'fy', 'cx', 'cy'), (cam.fx, cam.fy, cam.cx, cam.cy),
                                   self.trained):
            if name[0] == 'f' and abs(now - then) > TRAINED_FOCAL_TOL * then:
                out.append(f'{name} {now:.2f} px, trained {then:.2f} ({now / then - 1:+.0%})')
            elif name[0] == 'c' and abs(now - then) > TRAINED_CENTRE_TOL_PX:
                out.append(f'{name} {now:.2f} px, trained {then:.2f}')
        return '; '.join(out)

    def _say_off_training(self, cam: CameraModel) -> None:
        off = self.off_training(cam)
        if off:
            self._say(f'off training {off}', f'the event camera differs from the one the '
                      f'detector was trained on: {off} (detections may be worse)')

    # -- inside ---------------------------------------------------------------------------
    def _refusal(self, info: CameraInfoFields) -> str | None:
        """Why ``info`` cannot be used, naming the value; None when it can."""
        size = (self.parameters.width, self.parameters.height)
        if (info.width, info.height) != size:
            return (f'{info.width}x{info.height} is not the detector\'s {size[0]}x{size[1]} '
                    'event sensor')
        if len(info.k) != 9:
            return f'K has {len(info.k)} values, not 9'
        fx, fy, cx, cy = info.k[0], info.k[4], info.k[2], info.k[5]
        if not (math.isfinite(fx) and math.isfinite(fy) and fx > 0 and fy > 0):
            return (f'focal lengths fx {fx:g}, fy {fy:g} px must be positive and finite '
                    '(all zeros: an uncalibrated camera)')
        for name, value, limit in (('cx', cx, info.width), ('cy', cy, info.height)):
            if not (math.isfinite(value) and -0.5 <= value <= limit - 0.5):
                return (f'principal point {name} {value:g} px is outside the sensor [-0.5, '
                        f'{limit - 0.5:g}]')
        if info.binning_x > 1 or info.binning_y > 1:
            return (f'binning {info.binning_x}x{info.binning_y}: the detector sees whole '
                    'sensor pixels')
        x0, y0, h, w = info.roi
        if (x0, y0) != (0, 0) or (h, w) not in ((0, 0), (info.height, info.width)):
            return (f'region of interest {w}x{h} at ({x0}, {y0}): the detector sees the whole '
                    'sensor')
        return None

    def _say(self, key: str, line: str) -> None:
        """Log ``line`` the first time ``key`` (its reason) comes: a driver repeating one
        bad CameraInfo at 1 Hz gives one line, not one a second (the count goes on)."""
        if key not in self._said:
            self._said.add(key)
            self._log(line)

    def _update(self) -> None:
        """Recompute the camera from what has come (lock held); a change of its values is
        counted, logged and left for :meth:`take_change` (the tracker restarts on it); a
        new source of the same values is only logged."""
        p = self.parameters
        cam, intr, mount = p, PARAMETERS, PARAMETERS
        info = self._info
        if info is not None:
            k = info.k
            cam = dataclasses.replace(cam, fx=float(k[0]), fy=float(k[4]), cx=float(k[2]),
                                      cy=float(k[5]))
            intr = f'camera_info {self._info_topic}'
        frame = (info.frame_id if info is not None and info.frame_id
                 else self._packet_frame).removeprefix('/')
        pose = self._tree.pose(self.drone_frame, frame) if frame else None
        if pose is not None:
            position, rpy = camera_mounting(*pose)
            cam = dataclasses.replace(cam, position=position, rpy=rpy)
            mount = f'tf_static {self.drone_frame} -> {frame}'
        if cam == self._camera:
            if (intr, mount) != self._sources:  # e.g. a CameraInfo saying what the
                # parameters said: the projection is the same, the track goes on
                self._sources = (intr, mount)
                self._log(f'camera geometry: intrinsics from {intr}, mounting from {mount}, '
                          'the same values as before; the track goes on')
            return
        self._camera, self._sources, self._pending = cam, (intr, mount), cam
        self.changes += 1
        self._log(f'camera geometry {self.changes}: intrinsics from {intr} '
                  f'({describe_intrinsics(cam)}), mounting from {mount} '
                  f'({describe_mounting(cam)}); the track starts again')
        self._say_off_training(cam)
