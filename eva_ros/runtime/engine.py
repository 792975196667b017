"""The predictor's run-time core, without rclpy: queues, the worker, statistics.

:class:`Engine` is what the ``predictor`` node wraps. Subscription callbacks hand it
the serialized messages (:meth:`Engine.offer_packet`, :meth:`Engine.offer_image`),
which only append to bounded queues (the oldest item is dropped and counted when a
queue is full). One worker thread (:meth:`Engine.run`) reads the fields it needs from
the CDR bytes (:mod:`eva_ros.stream.cdr`), feeds :class:`eva_ros.stream.input.EventInput`, ticks
it with the ROS clock (so a quiet scene still closes windows), and runs the model on
every closed window, in order. If inference falls behind, the oldest pending windows
are dropped (counted) so that the newest are predicted; nothing grows without bound.
Each prediction goes to the ``publish`` callback (the node's publishers).

Two kinds of model:

- a collision predictor (the paper's networks, ``task='regress'``): its output is the
  :class:`Prediction` of the window;
- a ball detector (``task='detect'``: ``track-evs``, ``track-fusion`` or a detector
  file) followed by a :class:`~eva_ros.track.tracker.BallTracker`. Each window's
  detection (when its visibility probability is at least ``detect_threshold``), measured
  again on the window's own events at full resolution (``refine_events``, default on:
  :func:`eva_ros.track.refine.refine`; none when the refinement finds no ball there),
  its standard deviations times ``detect_sigma_scale``, is fed to the tracker
  in window order, at the window's middle in sensor time, TTC counted from its end (the
  stamp, as the labels). Every window gives an :class:`Estimate` (the tracker's state,
  ``publish_estimate``), and a :class:`Prediction` while a track exists (state
  tracking or coasting). The tracker is reset when the input side reports a stream
  restart (:attr:`EventInput.stats.restarts <eva_ros.stream.input.InputStats.restarts>`:
  seq or stamps went back, the sensor changed) and when sensor time goes back (a
  loop: the window grid starts again). The camera (intrinsics, mounting in the drone
  frame) comes from the ``camera_*`` parameters, by default the simulator's, replaced by
  the published CameraInfo and /tf_static where there are some (``camera_geometry``
  auto: :mod:`eva_ros.runtime.geometry`; a change starts the track again).

:meth:`Engine.snapshot` is what :mod:`eva_ros.runtime.diagnostics` turns into the
``/diagnostics`` statuses.

Units: times in ns (ROS time unless named ``mono``: monotonic), collision point in
metres in the drone frame (REP 103: y left, z up), time to collision in seconds.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from eva_ros.errors import ConfigError, DecodeError, ModelLoadError, WindowError
from eva_ros.models import backend as _backend
from eva_ros.runtime.geometry import GEOMETRY_SOURCES, CameraGeometry
from eva_ros.runtime.params import check_all, param
from eva_ros.stream.image import MAX_PIXELS
from eva_ros.stream.sync import MISSING_POLICIES, PAIRINGS
from eva_ros.topics import EVENT_CAMERA_INFO, EVENTS, IMAGE_TRANSPORTS, IMAGES, TF_STATIC
from eva_ros.track.camera import CameraModel

if TYPE_CHECKING:
    from eva_ros.models.backend import Predictor
    from eva_ros.models.config import ModelConfig
    from eva_ros.runtime.debug_image import DebugView
    from eva_ros.runtime.geometry import CameraInfoFields, GeometryStatus
    from eva_ros.stream.image import ImageConfig
    from eva_ros.stream.windows import EventTensorConfig, Window
    from eva_ros.track.frames import StaticTransform
    from eva_ros.track.tracker import BallDetection, BallTracker, TrackerStats

STAGES = ('queue', 'input', 'waiting', 'model', 'publish')
"""Where a published window's latency goes (``/diagnostics`` ``stages p50 ms``), from the
receipt of its releasing message: queued for the worker; decoded and windowed (the input
side, image conversion included); waiting behind the windows before it in the same
step; its model (and the tracker); its publication (after the latency's end, which is
the prediction ready to publish)."""
TRACKERS = ('track-evs', 'track-fusion')
"""Shipped tracker models: the ball tracker over the events-only or the events + RGB
ball detector."""
SHIPPED = ('evs', 'evs-int8', 'rgb', 'fusion', 'fusion-int8', *TRACKERS)
# the integer ONNX graphs of the EVS and fusion models
_SHIPPED_STEM = {'evs-int8': 'evs.int8', 'fusion-int8': 'fusion.int8'}
BACKENDS = _backend.BACKENDS  # written once, in eva_ros.models.backend
PAIRING_CHOICES = ('model', *PAIRINGS)
TRACKER_SUFFIX = '+tracker'
"""Appended to a detector's name for the outputs' ``source`` and the diagnostics, e.g.
``evs-detect-50Hz+tracker``: what is published comes from the tracker."""
_CAMERA = CameraModel()  # the simulator's event camera: the camera_* defaults


@dataclasses.dataclass(frozen=True)
class PredictorConfig:
    """The predictor's parameters (ROS parameters and options of the same names), each
    declared once: default, unit, range or choices, description (see
    :mod:`eva_ros.runtime.params`; the node makes its descriptors and ``--help`` from them).
    """

    model: str = param('track-evs', 'checkpoint (.pt) or ONNX file, or a shipped model: '
                       + ', '.join(SHIPPED))
    backend: str = param('auto', 'inference backend (auto: the fastest on a start-up probe '
                         'of ONNX Runtime and OpenVINO, those installed, a lower precision (bf16) '
                         f'only within {_backend.PRECISION_TOL:.0%} of f32; torch if neither is. '
                         "openvino: at the CPU's default precision, bf16 with AMX or AVX-512 "
                         'BF16; openvino-f32: at f32)', choices=BACKENDS)
    threads: int = param(1, 'inference threads', min=1, max=64)
    window_ms: float = param(0.0, "window length; other values must equal the model's",
                             unit='ms', min=1.0, max=1000.0, special=(0.0, "the model's"))
    windows_stacked: int = param(0, 'windows per sample (1: 50 Hz model, 2: 25 Hz); other '
                                 "values must equal the model's", min=1, max=2,
                                 special=(0, "the model's"))
    max_image_age_ms: float = param(0.0, 'oldest RGB frame (before the window end) paired '
                                    'with a window that has none inside (as the dataset)',
                                    unit='ms', min=0.001, max=10_000.0,
                                    special=(0.0, "the model's: 20 with wait, as trained with "
                                             'latest'))
    # A camera clock far off, or one glitched stamp, must not fill the frame buffer with
    # frames no window will use (eva_ros.stream.sync): 1 s is ~50 frames, far more than
    # any pairing looks back (max_image_age_ms) or any latency between the two sensors.
    max_image_skew_ms: float = param(1000.0, 'RGB frames stamped further than this from the '
                                     'newest window end (ahead or behind) are dropped '
                                     '(counted); at least max_image_age_ms', unit='ms',
                                     min=20.0, max=3_600_000.0)
    image_pairing: str = param('model', 'how a window gets its RGB frame: wait = the frame '
                               'exposed inside it, waiting up to image_wait_ms past its end '
                               'for it (adds the camera delay); latest = at once when it '
                               'closes, the newest frame received (normally the previous one); '
                               'model = as the model was trained', choices=PAIRING_CHOICES)
    image_wait_ms: float = param(30.0, 'how long past its end a window waits for its frame '
                                 '(image_pairing wait)', unit='ms', min=0.0, max=10_000.0)
    missing_image_policy: str = param('zeros', 'no frame for a window: zeros = predict with a '
                                      'zero image, skip = no prediction',
                                      choices=MISSING_POLICIES)
    image_transport: str = param('raw', 'RGB frames as sensor_msgs/Image on camera/image_raw '
                                 '(raw) or as sensor_msgs/CompressedImage, JPEG or PNG, on '
                                 'camera/image_raw/compressed (compressed, as image_transport '
                                 'publishes them); image models only',
                                 choices=tuple(IMAGE_TRANSPORTS))
    max_image_pixels: int = param(MAX_PIXELS, 'larger RGB frames (width x height; compressed: '
                                  'by their header) are dropped before any conversion '
                                  '(counted); default 2^23, a little above the IMX219 '
                                  '(3280 x 2464)', unit='px', min=1, max=2**31)
    max_window_wait_ms: float = param(10.0, 'a window with no later event closes this long '
                                      'after its end (ROS clock; a quiet scene)', unit='ms',
                                      min=0.0, max=10_000.0)
    # Kept below max_window_wait_ms + 100 ms (the input's max_backstep_us) so that packets
    # after a stall are late, not a time reset: checked in validate().
    stream_timeout_ms: float = param(50.0, 'no event packet for this long: the stream stopped '
                                     '(unplugged, bag ended), no more windows until packets '
                                     'come back; less than max_window_wait_ms + 100',
                                     unit='ms', min=0.0, max=10_000.0)
    drone_frame: str = param('base_link', 'frame_id of the outputs (REP 103: x forward, y '
                             'left, z up)')
    publish_marker: bool = param(False, 'publish ~/marker for RViz')
    publish_debug_image: bool = param(False, 'publish ~/debug_image (sensor_msgs/Image, rgb8, '
                                      'at most 10 Hz) for rqt_image_view: the event frame, '
                                      'the RGB frame (image models), the detected ball and '
                                      'the prediction of the latest window')
    event_queue: int = param(1000, 'event packets buffered (DDS queue and worker queue, each; '
                             '~1 s); oldest dropped when full', min=1, max=100_000)
    image_queue: int = param(4, 'frames buffered for the worker; oldest dropped when full',
                             min=1, max=1000)
    prewarm_ms: float = param(0.0, 'run the model once before each window closes, its output '
                              "unused, so that the window's own inference finds its weights and "
                              'code in the caches (on a machine idle between windows the first '
                              'call after ~20 ms takes 2-4x as long): it starts this long plus '
                              'the longest recent pre-warm before the end, in sensor time; costs '
                              'one more inference per window; 0 = never (e.g. 1)', unit='ms',
                              min=0.0, max=20.0)
    pending_windows: int = param(8, 'closed windows waiting for inference (8: 160 ms); older '
                                 'ones dropped (counted)', min=1, max=1000)
    # -- tracker models only (a ball detector: track-evs, track-fusion, a detector file) --
    detect_threshold: float = param(0.5, "a window's detection goes to the tracker when the "
                                    "detector's visibility probability is at least this "
                                    '(tracker models)', min=0.0, max=1.0)
    detect_sigma_scale: float = param(1.0, "factor on the detector's standard deviations of "
                                      'the ball centre and radius (tracker models; > 1 '
                                      'trusts it less; with refine_events, on those of the '
                                      'refinement)', min=0.01, max=100.0)
    refine_events: bool = param(True, "measure each detection again on the window's events "
                                'at full sensor resolution (eva_ros.track.refine; tracker '
                                "models): the detector's 80 x 80 view gives a radius 15-19 % "
                                "off, the refinement's circle through the ball's edge 2 % "
                                '(median)')
    # The tracker's own default (0.2 s) would end most tracks before the collision: with
    # no barrier, the ball leaves the camera's view a median 346 ms before it crosses the
    # drone's plane, so a track must coast for up to ~0.8 s.
    max_coast_s: float = param(1.0, 'longest time a track goes on without a detection '
                               '(tracker models)', unit='s', min=0.02, max=10.0)
    hand_prior: float = param(0.8, "probability that a new track's ball is still in the "
                              "thrower's hand (tracker models): during the wind-up the "
                              "track's state is in_hand, with no prediction, until free "
                              'flight is the likelier; 0: every track is free flight from '
                              'its first detection', min=0.0, max=0.99)
    aim_std_m: float = param(0.75, "the thrower's aim (tracker models): once per track, at "
                             'the first detection with free flight the likelier and the '
                             "flight approaching, its crossing of the drone's plane is "
                             'taken as measured at the drone origin with this standard '
                             'deviation in y and z (a thrown object is aimed at the '
                             'drone); 0: off', unit='m', min=0.0, max=100.0)
    camera_width: int = param(_CAMERA.width, 'event sensor width (tracker models; must '
                              "equal the detector's)", unit='px', min=1, max=2048)
    camera_height: int = param(_CAMERA.height, 'event sensor height (tracker models; must '
                               "equal the detector's)", unit='px', min=1, max=2048)
    camera_fx: float = param(_CAMERA.fx, 'event camera focal length along u (tracker models; '
                             'default: the simulated camera, 70 deg)', unit='px', min=1.0,
                             max=100_000.0)
    camera_fy: float = param(_CAMERA.fy, 'event camera focal length along v (tracker models)',
                             unit='px', min=1.0, max=100_000.0)
    camera_cx: float = param(_CAMERA.cx, 'event camera principal point u, pixel centres at '
                             'integers (tracker models)', unit='px', min=-0.5, max=2047.5)
    camera_cy: float = param(_CAMERA.cy, 'event camera principal point v (tracker models)',
                             unit='px', min=-0.5, max=2047.5)
    camera_x: float = param(_CAMERA.position[0], 'event camera position in drone_frame, x '
                            '(forward; tracker models; optical axis along x)', unit='m',
                            min=-10.0, max=10.0)
    camera_y: float = param(_CAMERA.position[1], 'event camera position in drone_frame, y '
                            '(left; tracker models)', unit='m', min=-10.0, max=10.0)
    camera_z: float = param(_CAMERA.position[2], 'event camera position in drone_frame, z '
                            '(up; tracker models)', unit='m', min=-10.0, max=10.0)
    camera_geometry: str = param('auto', "where the tracker's event camera comes from: auto = "
                                 'the intrinsics of event_camera/camera_info '
                                 '(sensor_msgs/CameraInfo) and the mounting of tf_static '
                                 '(drone_frame to its optical frame) once published, the '
                                 'camera_* parameters until then and for what is not; '
                                 'parameters = the camera_* parameters only (tracker models)',
                                 choices=GEOMETRY_SOURCES)

    def validate(self) -> PredictorConfig:
        """Return self, or raise ConfigError naming the first bad value: a value outside
        its declaration (type, range, choices), then what no single range can say."""
        if not self.model:
            raise ConfigError(f'model is empty: give a path or one of {SHIPPED}')
        check_all(self)
        if self.stream_timeout_ms - self.max_window_wait_ms >= 100.0:
            raise ConfigError(f'stream_timeout_ms {self.stream_timeout_ms:g} must be less than '
                              f'max_window_wait_ms + 100 = {self.max_window_wait_ms + 100:g} '
                              '(else packets after a stall would restart the stream)')
        if self.max_image_skew_ms < self.max_image_age_ms:
            raise ConfigError(f'max_image_skew_ms {self.max_image_skew_ms:g} must be at least '
                              f'max_image_age_ms {self.max_image_age_ms:g} (else frames old '
                              'enough to pair would be dropped)')
        if not self.drone_frame or self.drone_frame.startswith('/') or ' ' in self.drone_frame:
            raise ConfigError(f'drone_frame {self.drone_frame!r} is not a frame id (no leading '
                              "'/', no spaces)")
        for name, size in (('camera_cx', self.camera_width), ('camera_cy', self.camera_height)):
            value = getattr(self, name)
            if not -0.5 <= value <= size - 0.5:
                raise ConfigError(f'{name} {value:g} px is outside the sensor [-0.5, '
                                  f'{size - 0.5:g}] (camera_width x camera_height '
                                  f'{self.camera_width}x{self.camera_height})')
        return self

    def camera(self) -> CameraModel:
        """The event camera of the ``camera_*`` parameters (mounted without rotation: the
        optical axis along the drone frame's x)."""
        return CameraModel(width=self.camera_width, height=self.camera_height,
                           fx=self.camera_fx, fy=self.camera_fy, cx=self.camera_cx,
                           cy=self.camera_cy,
                           position=(self.camera_x, self.camera_y, self.camera_z))


def _shipped_files(model: str) -> tuple[str, ...]:
    """The files that may hold shipped ``model``, in order of preference: a tracker's
    detector as its integer ONNX graph, its float graph, its checkpoint (the ONNX ones
    load without torch); a collision predictor's checkpoint, then its graph."""
    if model in TRACKERS:
        stem = model.removeprefix('track-') + '_det'
        return (f'{stem}.int8.onnx', f'{stem}.onnx', f'{stem}.pt')
    stem = _SHIPPED_STEM.get(model, model)
    return (f'{stem}.pt', f'{stem}.onnx')


def resolve_model(model: str) -> Path:
    """The file of ``model``: a shipped name (evs / evs-int8 / rgb / fusion / fusion-int8,
    track-evs / track-fusion: the tracker over the events-only / events + RGB ball
    detector, files ``evs_det.int8.onnx``, else ``evs_det.onnx`` or ``evs_det.pt``, and
    ``fusion_det.*`` likewise) or a path.

    Raises:
        ModelLoadError: the file does not exist (naming it, and the shipped names).
    """
    if model in SHIPPED:
        shipped = Path(__file__).resolve().parents[1] / 'models' / 'shipped'
        files = _shipped_files(model)
        for name in files:
            path = shipped / name
            if path.is_file():
                return path
        raise ModelLoadError(f'shipped model {model!r} is not installed (none of '
                             f'{", ".join(files)} in {str(shipped)!r})')
    path = Path(model).expanduser()
    if not path.is_file():
        raise ModelLoadError(f'model {model!r} does not exist (give a .pt / .onnx path or one '
                             f'of {SHIPPED})')
    return path


def input_configs(model_config: ModelConfig) -> tuple[EventTensorConfig, ImageConfig]:
    """(EventTensorConfig, ImageConfig) the model was trained on, from its config.

    The checkpoint records both contracts as JSON (``event_scaling``, ``rgb_scaling``);
    a checkpoint without them (or with a free-text ``rgb_scaling``, as early ones) gets
    the defaults for its window length, stacking and input size.

    Raises:
        ModelLoadError: a contract is not the JSON of its config class, or disagrees
            with the model's window length / stacking.
    """
    from eva_ros.stream.image import ImageConfig
    from eva_ros.stream.windows import EventTensorConfig

    text = model_config.event_scaling
    if text:
        event = _contract(EventTensorConfig, text, model_config.name)
    else:
        event = EventTensorConfig(window_us=model_config.window_us,
                                  size=model_config.in_size,
                                  stack=model_config.windows_stacked)
    if event.window_us != model_config.window_us or event.stack != model_config.windows_stacked:
        raise ModelLoadError(f'model {model_config.name}: event tensor contract {text!r} '
                             f'disagrees with window_us={model_config.window_us}, '
                             f'windows_stacked={model_config.windows_stacked}')
    rgb_text = model_config.rgb_scaling
    if rgb_text.lstrip().startswith('{'):
        image = _contract(ImageConfig, rgb_text, model_config.name)
    else:
        image = ImageConfig(size=event.size)
    return event, image


_ContractT = TypeVar('_ContractT', 'EventTensorConfig', 'ImageConfig')


def _contract(cls: type[_ContractT], text: str, name: str) -> _ContractT:
    """``cls`` rebuilt from the JSON ``text`` of model ``name``'s config."""
    try:
        return cls.from_dict(json.loads(text))
    except (ValueError, TypeError, ConfigError) as exc:
        raise ModelLoadError(f'model {name} has an unreadable input contract {text!r}: '
                             f'{exc}') from None


def _oldest_first(ring: np.ndarray, written: int) -> np.ndarray:
    """A copy of the values kept in ``ring`` after ``written`` writes at index
    ``written % len(ring)``, oldest first."""
    n = min(written, len(ring))
    start = written % len(ring) if written > n else 0
    return np.roll(ring, -start)[:n].copy()


def load_model(config: PredictorConfig, log: Callable[[str], None] | None = None) -> Predictor:
    """Load the model named by ``config`` and check window_ms / windows_stacked (and that
    a shipped tracker name holds a ball detector of its modality); ``log`` is given the
    backend 'auto' chose and why (one line, also the model's ``chosen``).

    Raises:
        ModelLoadError: missing or bad file, or its windows differ from the parameters.
        ConfigError: bad backend or threads.
    """
    expect: dict[str, object] = {}
    if config.window_ms:
        expect['window_us'] = round(config.window_ms * 1000)
    if config.windows_stacked:
        expect['windows_stacked'] = config.windows_stacked
    if config.model in TRACKERS:
        expect['task'] = 'detect'
        expect['modality'] = config.model.removeprefix('track-')
    return _backend.load_backend(resolve_model(config.model), config.backend, config.threads,
                                 expect, log)


def make_tracker(config: PredictorConfig, model_config: ModelConfig) -> BallTracker:
    """The ball tracker of a detector ``model_config``: the camera of the ``camera_*``
    parameters, ``max_coast_s``, ``hand_prior`` and ``aim_std_m`` from them, the other
    TrackerConfig values at their defaults.

    The camera is checked against what the detector records of the geometry it was
    trained for: the event sensor's width and height (``event_width``,
    ``event_height``: its outputs are pixels of that sensor). A checkpoint records
    neither intrinsics nor mounting, so those are taken from the parameters unchecked.

    Raises:
        ModelLoadError: the camera's sensor size differs from the detector's.
    """
    from eva_ros.track.tracker import BallTracker, TrackerConfig

    cam = config.camera()
    trained = (model_config.event_width, model_config.event_height)
    if (cam.width, cam.height) != trained:
        raise ModelLoadError(f'model {model_config.name} detects the ball on a '
                             f'{trained[0]}x{trained[1]} event sensor, camera_width x '
                             f'camera_height is {cam.width}x{cam.height}')
    return BallTracker(TrackerConfig(max_coast_s=config.max_coast_s,
                                     hand_prior=config.hand_prior,
                                     aim_std_m=config.aim_std_m), cam)


@dataclasses.dataclass(frozen=True)
class Prediction:
    """One prediction: collision point (m, drone frame) and time to collision (s).

    ``stamp_ns`` is the ROS time of the window's end; ``latency_ns`` the monotonic time
    from the receipt of the message that released the window to the prediction being
    ready (None when the ROS clock released it: a quiet scene).
    """

    stamp_ns: int
    y: float
    z: float
    ttc: float
    window_index: int
    t_end_us: int
    n_events: int
    image_stamp_ns: int | None
    latency_ns: int | None


@dataclasses.dataclass(frozen=True)
class Estimate:
    """The tracker's state after one window (tracker models), as ``~/collision_estimate``
    carries it (msg_docs/README.md): published for every window, no ball included.

    ``state`` is one of :data:`eva_ros.track.tracker.TRACK_STATES` (``'no_ball'``,
    ``'tracking'``, ``'coasting'``, ``'in_hand'``); ``case`` what the point is,
    ``'crossing'`` (of the drone's plane, ``x`` 0) or ``'closest'`` (the closest approach
    to the drone origin, ``x`` its distance in front), ``''`` without a point; ``x``,
    ``y``, ``z`` (m, drone frame),
    ``cov_yz`` (m^2, row-major (yy, yz, zy, zz)), ``ttc`` and ``ttc_std`` (s, from
    ``stamp_ns``, the window's end) are NaN when there is no ball or it is in the hand.
    ``updates``: detections taken in by the track (0 without one);
    ``windows_since_update``: 0 when tracking. ``visible_p``: the detector's probability
    that the ball is in view in this window (a detection when at least
    ``detect_threshold``).
    """

    stamp_ns: int
    state: str
    y: float
    z: float
    cov_yz: tuple[float, float, float, float]
    ttc: float
    ttc_std: float
    updates: int
    windows_since_update: int
    window_index: int
    t_end_us: int
    visible_p: float
    case: str = ''
    x: float = math.nan


@dataclasses.dataclass
class EngineCounters:
    """Counts since start (what /diagnostics reports as totals and rates)."""

    packets_in: int = 0  # event packets received
    images_in: int = 0  # frames received
    dropped_packets: int = 0  # event queue full: oldest dropped
    dropped_images: int = 0  # image queue full: oldest dropped
    garbage: int = 0  # messages whose bytes are not a whole message
    windows: int = 0  # closed windows out of the input side
    dropped_windows: int = 0  # pending windows dropped because inference was behind
    predictions: int = 0
    inference_errors: int = 0  # the model raised or gave a non-finite value
    publish_errors: int = 0
    events: int = 0  # CD events in closed windows
    estimates: int = 0  # tracker models: collision estimates published (one per window)
    coasting_windows: int = 0  # tracker models: estimates in state coasting
    in_hand_windows: int = 0  # tracker models: estimates in state in_hand (no prediction)
    unrefined: int = 0  # tracker models: detections the refinement found no ball for
    prewarms: int = 0  # model runs before a window's end to warm the caches (prewarm_ms)
    prewarm_ns: int = 0  # their total time


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """The engine's state at one monotonic time, for :mod:`eva_ros.runtime.diagnostics`."""

    mono_ns: int
    counters: EngineCounters
    input: dict  # EventInput.stats as a dict
    missing_images: int  # windows paired with zeros or skipped, no frame
    latency_ms: np.ndarray  # recent latencies (ms), newest last
    last_packet_mono_ns: int | None
    last_image_mono_ns: int | None
    last_prediction: Prediction | None
    model: str
    backend: str
    clock_source: str
    uses_images: bool
    windows_per_s: float  # the model's nominal rate (1000 / window_ms)
    tracker: TrackerStats | None = None  # tracker models: its counters
    images_off_clock: int = 0  # frames dropped, stamped > max_image_skew_ms off the windows
    event_sensor: str = ''  # the event camera: packets' frame_id and sensor size ('' before)
    image_sensor: str = ''  # the RGB camera: the frames' frame_id ('' before)
    image_pairing: str = ''  # image models: 'wait' or 'latest', with the frames' max age
    age_ms: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    # recent ms from window end (stamp) to the outputs, by the ROS clock; newest last
    stages_ms: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 5)))
    # recent published windows' ms in each of STAGES (rows in no particular order)
    geometry: GeometryStatus | None = None  # tracker models: the camera and its sources


class Engine:
    """The predictor's worker; see the module doc.

    Args:
        config: validated parameters.
        model: a loaded backend (``predict(events, rgb)`` -> its outputs, ``config``,
            ``name``, ``backend``): a collision predictor or a ball detector.
        publish: called with each :class:`Prediction`, from the worker thread.
        now_ros_ns: the ROS clock (sim time when use_sim_time), ns.
        log: called with one warning line (already rate limited by the input side).
        publish_estimate: tracker models: called with the :class:`Estimate` of every
            window, after ``publish`` of its prediction (if any), from the worker thread.
        camera_info_topic, tf_topic: the geometry topics as subscribed (for messages).

    Attributes:
        tracker: the :class:`~eva_ros.track.tracker.BallTracker` of a detector, else None.
        geometry: its camera's :class:`~eva_ros.runtime.geometry.CameraGeometry` (None
            without a tracker).
        model_name: the model's name, ``+tracker`` for a detector (:data:`TRACKER_SUFFIX`).

    Raises:
        ModelLoadError: a detector trained for another sensor size than the camera's
            (:func:`make_tracker`), or a bad input contract (:func:`input_configs`).
    """

    LATENCY_KEPT = 1000
    CLOCK_MISMATCH_NS = 1_000_000_000  # ROS clock this far from the stamps: not their clock

    def __init__(self, config: PredictorConfig, model: Predictor,
                 publish: Callable[[Prediction], None], now_ros_ns: Callable[[], int],
                 log: Callable[[str], None] | None = None, events_topic: str = EVENTS.name,
                 images_topic: str = IMAGES.name,
                 publish_estimate: Callable[[Estimate], None] | None = None,
                 camera_info_topic: str = EVENT_CAMERA_INFO.name,
                 tf_topic: str = TF_STATIC.name):
        from eva_ros.stream.input import EventInput, InputParams

        self.config = config
        self.model = model
        self._publish = publish
        self._publish_estimate = publish_estimate
        self._now_ros = now_ros_ns
        self._log = log or (lambda _line: None)
        mcfg = model.config
        self.tracker = make_tracker(config, mcfg) if mcfg.task == 'detect' else None
        # the tracker's camera: the parameters', replaced by a published one (auto)
        self.geometry = None if self.tracker is None else CameraGeometry(
            self.tracker.camera, config.drone_frame, config.camera_geometry == 'auto',
            camera_info_topic, tf_topic, log=self._log, trained=mcfg.trained_intrinsics())
        self.model_name = mcfg.name + (TRACKER_SUFFIX if self.tracker is not None else '')
        self._tracker_stats = None if self.tracker is None else self.tracker.stats
        self._restarts_seen = 0  # EventInput.stats.restarts already acted on
        self._restart_pending = False  # a restart whose first window has not come yet
        self._last_track_index: int | None = None  # grid index of the last tracked window
        self._sensor_warned: tuple[int, int] | None = None
        self.uses_images = bool(mcfg.uses_rgb)
        event_cfg, image_cfg = input_configs(mcfg)
        self.window_us = event_cfg.window_us
        # the RGB pairing: the parameters', else the model's (as it was trained)
        trained, trained_age_us = mcfg.rgb_pairing_policy()
        self.image_pairing = trained if config.image_pairing == 'model' else config.image_pairing
        max_age_ms = config.max_image_age_ms or (
            trained_age_us / 1000 if self.image_pairing == trained
            else 40.0 if self.image_pairing == 'latest' else 20.0)
        self.max_image_age_ms = max_age_ms
        params = InputParams(
            max_wait_ns=round(config.max_window_wait_ms * 1e6),
            use_images=self.uses_images,
            max_image_age_ns=round(max_age_ms * 1e6),
            image_wait_ns=round(config.image_wait_ms * 1e6),
            image_pairing=self.image_pairing,
            missing_image=config.missing_image_policy,
            max_image_skew_ns=round(config.max_image_skew_ms * 1e6),
            max_image_pixels=config.max_image_pixels,
            keep_events=self.tracker is not None and config.refine_events)
        self.refine_config = None
        if params.keep_events:
            from eva_ros.track.refine import RefineConfig

            self.refine_config = RefineConfig()
        self.input = EventInput(event_cfg, image_cfg, params, events_topic, images_topic,
                                log=self._log)
        self._input_args = (event_cfg, image_cfg, params)
        self.counters = EngineCounters()
        # (arrival number, receipt mono ns, serialized message)
        self._packets: collections.deque[tuple[int, int, bytes]] = collections.deque()
        self._images: collections.deque[tuple[int, int, bytes]] = collections.deque()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()  # guards counters/latencies read by snapshot()
        self._latency = np.zeros(self.LATENCY_KEPT, dtype=np.float64)
        self._latency_n = 0
        # ms from each window's end (its stamp) to its outputs, by the ROS clock (only
        # while it agrees with the stamps: not in a bag replayed without use_sim_time)
        self._age = np.zeros(self.LATENCY_KEPT, dtype=np.float64)
        self._age_n = 0
        # per published window released by a message, ns in each of STAGES (worker only;
        # read as a whole by snapshot, a row being written at most off by one window)
        self._stages = np.zeros((self.LATENCY_KEPT, len(STAGES)), dtype=np.float64)
        self._stages_n = 0
        self._emit_ns = 0
        self._arrivals = 0
        self._last_packet_mono: int | None = None
        self._last_image_mono: int | None = None
        self._last_prediction: Prediction | None = None
        self._last_stamp: tuple[int, int] | None = None  # (header stamp ns, receipt mono ns)
        self._debug_view: DebugView | None = None  # publish_debug_image: the latest window's
        self._event_frame_id = ''  # the packets' frame_id (diagnostics, debug image)
        self._image_frame_id = ''  # the frames' frame_id (diagnostics)
        self.clock_source = 'ROS clock'
        self._tick_s = min(0.005, self.window_us / 4e6)
        self._prewarm_us = round(config.prewarm_ms * 1000)
        self._warmed_index: int | None = None  # the open window already pre-warmed for
        # durations (us) of the recent pre-warms
        self._prewarm_took_us: collections.deque[int] = collections.deque([2000], maxlen=8)
        self._prewarm_failed = False

    def warm_up(self) -> float:
        """Run every stage once on synthetic input; return the seconds it took.

        The first call of a numba kernel loads or compiles it while holding the GIL, and
        ONNX Runtime's first runs are slow: done on live data, that stalls the callbacks
        long enough for the DDS queue to overflow (packets lost at start).
        """
        from eva_ros.events import EVENT_DTYPE
        from eva_ros.stream.evt3 import encode_evt3
        from eva_ros.stream.input import EventInput

        start = time.monotonic()
        events = np.zeros(64, dtype=EVENT_DTYPE)
        events['t'] = np.linspace(0, 3 * self.window_us, events.size).astype(np.int64)
        events['x'] = np.arange(events.size) * 5
        events['y'] = np.arange(events.size) * 3
        events['p'] = np.arange(events.size) % 2
        payload = encode_evt3(events)
        scratch = EventInput(*self._input_args, log=None)
        half = len(payload) // 4 * 2
        scratch.push_packet(1000, 0, 320, 320, 'evt3', 0, False, payload[:half])
        if self.uses_images:
            scratch.push_image(1000, 'rgb8', 8, 6, 24, False, bytes(8 * 6 * 3))
            if self.config.image_transport == 'compressed':  # the decoder's first call
                import cv2

                jpeg = cv2.imencode('.jpg', np.zeros((6, 8, 3), np.uint8))[1]
                scratch.push_compressed_image(1000, 'jpeg', jpeg)
        scratch.push_packet(2000, 1, 320, 320, 'evt3', 0, False, payload[half:])
        scratch.tick(10**10)
        scratch.flush()
        # 'mono' packets go through another kernel (event arrays): the same 64 events
        mono = (events['x'].astype(np.uint64) << np.uint64(32)) | (
            events['y'].astype(np.uint64) << np.uint64(48)) | events['t'].astype(np.uint64) * 1000
        scratch = EventInput(*self._input_args, log=None)
        scratch.push_packet(1000, 0, 320, 320, 'mono', 0, False, mono.astype('<u8').tobytes())
        scratch.flush()
        frame = np.zeros(self.model.config.input_shape(self.model.config.input_names[0]),
                         dtype=np.float32)
        rgb = (np.zeros(self.model.config.input_shape('rgb'), dtype=np.float32)
               if self.uses_images else None)
        for _ in range(5):
            self.model.predict(events=frame if self.model.config.uses_events else None, rgb=rgb)
        if self.tracker is not None:  # a track's start, update and collision, on a copy
            from eva_ros.track.tracker import BallDetection, BallTracker

            cam = self.tracker.camera
            scratch_tracker = BallTracker(self.tracker.config, cam)
            for k in range(3):
                scratch_tracker.step(0.02 * k, BallDetection(cam.cx, cam.cy, 10.0 + k))
            if self.refine_config is not None:  # its numba kernel, compiled or loaded now
                from eva_ros.track.refine import refine

                ring = np.zeros(64, dtype=EVENT_DTYPE)
                angle = np.linspace(0.0, 2.0 * np.pi, ring.size, endpoint=False)
                ring['x'] = np.round(cam.cx + 10.0 * np.cos(angle)).astype(ring['x'].dtype)
                ring['y'] = np.round(cam.cy + 10.0 * np.sin(angle)).astype(ring['y'].dtype)
                ring['p'] = np.arange(ring.size) % 2
                ring['t'] = np.arange(ring.size) * 300  # over the window: the motion fit too
                refine(ring, BallDetection(cam.cx, cam.cy, 10.0), cam.width, cam.height,
                       self.refine_config)
        return time.monotonic() - start

    # -- callbacks (executor thread): append only ------------------------------------
    def offer_packet(self, raw: bytes, recv_mono_ns: int | None = None) -> None:
        """Queue one serialized EventPacket (a raw subscription's bytes)."""
        now = time.monotonic_ns() if recv_mono_ns is None else recv_mono_ns
        with self._lock:
            self.counters.packets_in += 1
            self._last_packet_mono = now
            if len(self._packets) >= self.config.event_queue:
                self._packets.popleft()
                self.counters.dropped_packets += 1
            self._arrivals += 1
            self._packets.append((self._arrivals, now, raw))
        self._wake.set()

    def offer_image(self, raw: bytes, recv_mono_ns: int | None = None) -> None:
        """Queue one serialized sensor_msgs/Image (sensor_msgs/CompressedImage with
        ``image_transport`` compressed); ignored by an events-only model."""
        now = time.monotonic_ns() if recv_mono_ns is None else recv_mono_ns
        with self._lock:
            self.counters.images_in += 1
            self._last_image_mono = now
            if not self.uses_images:
                return
            if len(self._images) >= self.config.image_queue:
                self._images.popleft()
                self.counters.dropped_images += 1
            self._arrivals += 1
            self._images.append((self._arrivals, now, raw))
        self._wake.set()

    def offer_camera_info(self, info: CameraInfoFields) -> None:
        """The event camera's CameraInfo (tracker models with ``camera_geometry`` auto;
        ignored otherwise): its intrinsics replace the parameters' before the next
        window (:class:`~eva_ros.runtime.geometry.CameraGeometry`; any thread)."""
        if self.geometry is not None:
            self.geometry.offer_camera_info(info)

    def offer_transforms(self, transforms: list[StaticTransform]) -> None:
        """The transforms of one /tf_static message (tracker models, ``camera_geometry``
        auto; ignored otherwise): the camera's mounting when they join ``drone_frame`` to
        its optical frame (any thread)."""
        if self.geometry is not None:
            self.geometry.offer_transforms(transforms)

    # -- the worker ----------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    def run(self) -> None:
        """Worker loop: until :meth:`stop`. Never raises on bad input."""
        while not self._stop.is_set():
            self._wake.wait(self._tick_s)
            self._wake.clear()
            self.step()

    def step(self) -> list[Prediction]:
        """Process what is queued, tick the input with the ROS clock, predict; return
        the predictions published (also used directly by tests and the benchmark)."""
        # (window, release mono ns or None, first window after a stream restart, mono ns
        # when its releasing message was taken from the queue and when it was pushed)
        pending: list[tuple[Window, int | None, bool, int, int]] = []
        while True:
            item = self._next_item()
            if item is None:
                break
            kind, recv, raw = item
            taken = time.monotonic_ns()
            windows = self._push(kind, raw, recv)
            pushed = time.monotonic_ns()
            self._note_restart()
            for window in windows:
                pending.append((window, recv, self._take_restart(), taken, pushed))
        for window in self.input.tick(self._tick_clock()):
            pending.append((window, None, self._take_restart(), 0, 0))
        if not pending:
            self._prewarm()
            return []
        excess = len(pending) - self.config.pending_windows
        with self._lock:
            self.counters.windows += len(pending)
            if excess > 0:
                self.counters.dropped_windows += excess
        if excess > 0:
            restarted = any(r for _, _, r, _, _ in pending[:excess])
            pending = pending[excess:]
            if restarted:  # the restart is still to be acted on, at the first kept window
                pending[0] = (*pending[0][:2], True, *pending[0][3:])
        out = []
        for w, released, restart, taken, pushed in pending:
            start = time.monotonic_ns()
            self._emit_ns = 0
            p = self._predict(w, released, restart)
            if p is not None:
                out.append(p)
                if released is not None:
                    self._keep_stages(released, taken, pushed, start, time.monotonic_ns())
        return out

    def _prewarm(self) -> None:
        """Once per window: when the stream is within ``prewarm_ms`` plus the longest of
        the recent pre-warms of the open window's end, run the model on its last inputs
        (output unused), so that it is done ``prewarm_ms`` before the window closes."""
        builder = self.input.builder
        if not self._prewarm_us or builder is None:
            return
        lead_us = self._prewarm_us + max(self._prewarm_took_us)
        index = builder.open_index
        if index is None or index == self._warmed_index:
            return
        left = builder.us_to_close()
        if left is None or left > lead_us:
            return
        self._warmed_index = index
        t0 = time.monotonic_ns()
        try:
            self.model.warm()
        except Exception as exc:  # the window's own inference will say it, counted
            self._log_prewarm_failure(exc)
            return
        took = time.monotonic_ns() - t0
        # the lead covers the slowest of the recent pre-warms: one still running when
        # the window closes would delay its inference
        self._prewarm_took_us.append(min(took // 1000, 10_000))
        with self._lock:
            self.counters.prewarms += 1
            self.counters.prewarm_ns += took

    def _log_prewarm_failure(self, exc: Exception) -> None:
        if not self._prewarm_failed:
            self._prewarm_failed = True
            self._log(f'pre-warming the model failed: {type(exc).__name__}: {exc}')

    def _keep_stages(self, released: int, taken: int, pushed: int, start: int,
                     done: int) -> None:
        """Where one published window's time went (mono ns): its releasing message
        queued for the worker, taken and pushed through the input side, then waiting
        behind the windows before it, its model (and tracker), its publication."""
        row = self._stages[self._stages_n % self.LATENCY_KEPT]
        row[:] = (taken - released, pushed - taken, start - pushed,
                  done - start - self._emit_ns, self._emit_ns)
        self._stages_n += 1

    def _note_restart(self) -> None:
        """After a push: did the input side restart the stream (seq or stamps went back,
        the sensor changed)? Then every window it gives from now on is of the new
        stream (the old stream's open and waiting windows were dropped)."""
        restarts = self.input.stats.restarts
        if restarts != self._restarts_seen:
            self._restarts_seen = restarts
            self._restart_pending = True

    def _take_restart(self) -> bool:
        """True for the first window after a restart (once)."""
        restart, self._restart_pending = self._restart_pending, False
        return restart

    def _tick_clock(self) -> int:
        """The ROS time (ns) that closes quiet windows: the ROS clock, unless it is far
        from the packets' stamps (a bag replayed without use_sim_time: the stamps are
        from the recording); then the last stamp plus the monotonic time since. Never
        more than ``stream_timeout_ms`` past the last packet's stamp: a stream that
        stopped (camera unplugged, bag ended) yields no more windows."""
        ros = self._now_ros()
        if self._last_stamp is None:
            return ros
        stamp_ns, mono = self._last_stamp
        cap = stamp_ns + round(self.config.stream_timeout_ms * 1e6)
        estimate = stamp_ns + (time.monotonic_ns() - mono)
        off = ros - estimate
        if abs(off) <= self.CLOCK_MISMATCH_NS:
            self.clock_source = 'ROS clock'
            return min(ros, cap)
        if not self.clock_source.startswith('packet'):
            self._log(f'the ROS clock is {off / 1e9:+.1f} s from the packet stamps (a bag '
                      'replayed without use_sim_time?): quiet windows close by the stamps')
        self.clock_source = f'packet stamps (ROS clock {off / 1e9:+.1f} s off)'
        return min(estimate, cap)

    def _next_item(self) -> tuple[str, int, bytes] | None:
        """The oldest queued message of either kind (arrival order): (kind, receipt mono
        ns, bytes), or None."""
        with self._lock:
            p = self._packets[0] if self._packets else None
            i = self._images[0] if self._images else None
            if p is not None and (i is None or p[0] < i[0]):
                self._packets.popleft()
                return 'packet', p[1], p[2]
            if i is None:
                return None
            self._images.popleft()
            return 'image', i[1], i[2]

    def _push(self, kind: str, raw: bytes, recv: int) -> list[Window]:
        from eva_ros.stream.cdr import read_compressed_image, read_event_packet, read_image

        try:
            if kind == 'packet':
                p = read_event_packet(raw)
                self._event_frame_id = p.frame_id
                self._last_stamp = (p.stamp_ns, recv)
                if self.geometry is not None:  # the optical frame, until a CameraInfo names it
                    self.geometry.note_packet_frame(p.frame_id)
                return self.input.push_packet(p.stamp_ns, p.seq, p.width, p.height, p.encoding,
                                              p.time_base, p.is_bigendian, p.events)
            if self.config.image_transport == 'compressed':
                c = read_compressed_image(raw)
                self._image_frame_id = c.frame_id
                return self.input.push_compressed_image(c.stamp_ns, c.format, c.data)
            f = read_image(raw)
            self._image_frame_id = f.frame_id
            return self.input.push_image(f.stamp_ns, f.encoding, f.width, f.height, f.step,
                                         f.is_bigendian, f.data)
        except DecodeError as exc:
            with self._lock:
                self.counters.garbage += 1
                first = self.counters.garbage == 1
            if kind == 'packet':  # a bad packet (one of 'bad packets'), not also a lost one
                self.input.drop_unreadable(str(exc))
            elif first or self.counters.garbage % 1000 == 0:
                self._log(f'dropped unreadable {kind} ({self.counters.garbage} so far): {exc}')
            return []

    def _predict(self, window: Window, recv_mono: int | None,
                 restart: bool = False) -> Prediction | None:
        """Run the model on ``window`` and publish; the published prediction or None.
        A detector's window goes through the tracker (:meth:`_track`)."""
        if self.tracker is not None:
            return self._track(window, recv_mono, restart)
        out = self._infer(window)
        if out is None:
            return None
        y, z, ttc = out[:3]
        pred = Prediction(window.stamp_ns, y, z, ttc, window.index, window.t_end_us,
                          window.n_events, window.rgb_stamp_ns, self._latency_of(recv_mono))
        if not self._emit(pred, None):
            return None
        self._count(window, pred, pred.latency_ns)
        if self.config.publish_debug_image:
            self._keep_view(window, pred, None)
        return pred

    def _infer(self, window: Window) -> tuple[float, ...] | None:
        """The model's outputs for ``window``, or None (counted, logged) when it raised
        or gave a non-finite value."""
        try:
            out = self.model.predict(events=window.frame, rgb=window.rgb)
        except Exception as exc:  # a model failure must not kill the node; counted
            self._inference_error('inference failed', f': {type(exc).__name__}: {exc}')
            return None
        if not all(math.isfinite(v) for v in out):
            self._inference_error(f'model gave a non-finite prediction {out}',
                                  ': not published')
            return None
        return out

    def _inference_error(self, what: str, detail: str) -> None:
        """Count one window the model could not serve; log ``what (N so far)detail`` for
        the first and every 100th (a broken model fails every window: 50 lines a second)."""
        with self._lock:
            self.counters.inference_errors += 1
            n = self.counters.inference_errors
        if n == 1 or n % 100 == 0:
            self._log(f'{what} ({n} so far){detail}')

    def _track(self, window: Window, recv_mono: int | None,
               restart: bool) -> Prediction | None:
        """A detector's window: its detection into the tracker (at the window's middle in
        sensor time, TTC from its end), the estimate published, and a prediction while
        there is a track. Reset first on a stream restart or when the window grid went
        back (sensor time went back: a looping bag, a restarted camera)."""
        from eva_ros.track.tracker import COASTING, IN_HAND, PREDICTING, BallDetection

        tracker = self.tracker
        assert tracker is not None and self.geometry is not None
        camera = self.geometry.take_change()
        if camera is not None:  # a published geometry (counted and logged by it)
            tracker.set_camera(camera)
        last = self._last_track_index
        if restart or (last is not None and window.index <= last):
            tracker.reset()
        self._last_track_index = window.index
        self._check_sensor()
        out = self._infer(window)
        if out is None:
            return None
        p_visible, u, v, r, sigma_u, sigma_v, sigma_r = out[:7]
        det: BallDetection | None = None
        if p_visible >= self.config.detect_threshold:
            det = BallDetection(u, v, r, sigma_u, sigma_v, sigma_r)
            if self.refine_config is not None and window.events is not None \
                    and math.isfinite(u + v + r):
                from eva_ros.track.refine import refine

                cam = tracker.camera
                det = refine(window.events, det, cam.width, cam.height, self.refine_config)
                if det is None:
                    with self._lock:
                        self.counters.unrefined += 1
            k = self.config.detect_sigma_scale
            if det is not None and k != 1.0:
                det = dataclasses.replace(det, sigma_u=(det.sigma_u or 0) * k,
                                          sigma_v=(det.sigma_v or 0) * k,
                                          sigma_r=(det.sigma_r or 0) * k)
        try:
            track = tracker.step((window.t_start_us + window.t_end_us) * 5e-7, det,
                                 window.t_end_us * 1e-6)
        except WindowError as exc:  # e.g. a radius or sigma of 0 out of an int8 graph
            self._inference_error('detection not usable', f': {exc}')
            return None
        latency = self._latency_of(recv_mono)
        cov = track.cov_yz
        est = Estimate(window.stamp_ns, track.state, track.y_m, track.z_m,
                       (float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 0]), float(cov[1, 1])),
                       track.ttc_s, track.ttc_std_s, track.n_updates,
                       track.windows_since_update, window.index, window.t_end_us, p_visible,
                       track.case, track.x_m)
        pred = None
        if track.state in PREDICTING:  # not without a track, nor in the hand
            pred = Prediction(window.stamp_ns, track.y_m, track.z_m, track.ttc_s, window.index,
                              window.t_end_us, window.n_events, window.rgb_stamp_ns, latency)
        if not self._emit(pred, est):
            return None
        self._count(window, pred, latency, coasting=track.state == COASTING,
                    in_hand=track.state == IN_HAND)
        if self.config.publish_debug_image:
            self._keep_view(window, pred, det)
        return pred

    def _keep_view(self, window: Window, pred: Prediction | None,
                   det: BallDetection | None) -> None:
        """Keep what the debug picture of ``window`` needs (publish_debug_image): copies
        of its event frame and RGB input (zeros when none was paired), the detection
        given to the tracker, the prediction. Drawing is left to :meth:`take_debug_view`'s
        caller, at its own rate."""
        from eva_ros.runtime.debug_image import DebugView

        rgb = None
        if self.uses_images:
            rgb = (window.rgb[-3:].copy() if window.rgb is not None
                   else np.zeros((3, *window.frame.shape[-2:]), np.float32))
        ball = sensor = None
        if det is not None and self.tracker is not None:
            ball = (det.u, det.v, det.r)
            sensor = (self.tracker.camera.width, self.tracker.camera.height)
        view = DebugView(window.stamp_ns, self._event_frame_id, window.frame[-1].copy(), rgb,
                         ball, sensor, None if pred is None else (pred.y, pred.z, pred.ttc))
        with self._lock:
            self._debug_view = view

    def take_debug_view(self) -> DebugView | None:
        """The view of the latest window not taken yet (publish_debug_image), or None:
        at most one per window (any thread)."""
        with self._lock:
            view, self._debug_view = self._debug_view, None
        return view

    def _check_sensor(self) -> None:
        """Warn once per sensor size that differs from the tracker's camera: the
        detector's pixels would not be the camera's."""
        builder = self.input.builder
        assert self.tracker is not None
        if builder is None:
            return
        size = (builder.grid.width, builder.grid.height)
        cam = self.tracker.camera
        if size != (cam.width, cam.height) and size != self._sensor_warned:
            self._sensor_warned = size
            self._log(f'event sensor is {size[0]}x{size[1]}, the tracker\'s camera and '
                      f'detector {cam.width}x{cam.height}: its detections are meaningless')

    def _latency_of(self, recv_mono: int | None) -> int | None:
        return None if recv_mono is None else time.monotonic_ns() - recv_mono

    def _emit(self, pred: Prediction | None, est: Estimate | None) -> bool:
        """Publish ``pred`` and ``est`` (those given); False when publishing raised
        (counted; logged once unless stopping)."""
        t0 = time.monotonic_ns()
        try:
            if pred is not None:
                self._publish(pred)
            if est is not None and self._publish_estimate is not None:
                self._publish_estimate(est)
        except Exception as exc:  # e.g. the context is shutting down; counted, not fatal
            with self._lock:
                self.counters.publish_errors += 1
                n = self.counters.publish_errors
            if n == 1 and not self._stop.is_set():
                self._log(f'publishing failed: {type(exc).__name__}: {exc}')
            return False
        self._emit_ns = time.monotonic_ns() - t0
        return True

    def _count(self, window: Window, pred: Prediction | None, latency: int | None,
               coasting: bool = False, in_hand: bool = False) -> None:
        """Count one window's published outputs (its prediction if any; a tracker
        model's estimate); keep the window's latency (ns, None: released by the clock)."""
        tracker = self.tracker
        with self._lock:
            c = self.counters
            c.events += window.n_events
            if pred is not None:
                c.predictions += 1
                self._last_prediction = pred
            if tracker is not None:
                c.estimates += 1
                c.coasting_windows += int(coasting)
                c.in_hand_windows += int(in_hand)
                self._tracker_stats = tracker.stats
            if latency is not None:
                self._latency[self._latency_n % self.LATENCY_KEPT] = latency / 1e6
                self._latency_n += 1
        if self.clock_source == 'ROS clock':
            age = (self._now_ros() - window.stamp_ns) / 1e6
            with self._lock:
                self._age[self._age_n % self.LATENCY_KEPT] = age
                self._age_n += 1

    # -- statistics ------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """A consistent copy of the counters (any thread)."""
        with self._lock:
            lat = _oldest_first(self._latency, self._latency_n)
            age = _oldest_first(self._age, self._age_n)
            stages = self._stages[:min(self._stages_n, self.LATENCY_KEPT)].copy() / 1e6
            counters = dataclasses.replace(self.counters)
            last_packet, last_image = self._last_packet_mono, self._last_image_mono
            last_pred = self._last_prediction
            tracker = self._tracker_stats  # a copy, taken by the worker after each step
        stats = dataclasses.asdict(self.input.stats)
        sync = self.input.sync
        missing = 0 if sync is None else sync.stats.zeros + sync.stats.skipped
        off_clock = 0 if sync is None else sync.stats.frames_off_clock
        return Snapshot(time.monotonic_ns(), counters, stats, missing, lat, last_packet,
                        last_image, last_pred, self.model_name, self.model.backend,
                        self.clock_source, self.uses_images, 1e6 / self.window_us, tracker,
                        images_off_clock=off_clock,
                        geometry=None if self.geometry is None else self.geometry.status(),
                        event_sensor=self._event_sensor(), image_sensor=self._image_frame_id,
                        image_pairing=(f'{self.image_pairing}, frames up to '
                                       f'{self.max_image_age_ms:g} ms old'
                                       if self.uses_images else ''),
                        age_ms=age, stages_ms=stages)

    def _event_sensor(self) -> str:
        """'frame_id (WxH encoding)' of the event stream, '' before its first packet."""
        d = self.input.decoder
        if not self._event_frame_id and d.encoding is None:
            return ''
        size = f' ({d.width}x{d.height} {d.encoding})' if d.encoding is not None else ''
        return f'{self._event_frame_id or "event camera"}{size}'

