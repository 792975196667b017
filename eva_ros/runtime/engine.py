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

:func:`diagnostics` turns two :meth:`Engine.snapshot` calls into the key/value list
and level of the ``/diagnostics`` status.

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

from eva_ros.errors import ConfigError, DecodeError, ModelLoadError
from eva_ros.models import backend as _backend
from eva_ros.runtime.params import check_all, param
from eva_ros.stream.sync import MISSING_POLICIES
from eva_ros.topics import EVENTS, IMAGES

if TYPE_CHECKING:
    from eva_ros.models.backend import Predictor
    from eva_ros.models.config import ModelConfig
    from eva_ros.stream.image import ImageConfig
    from eva_ros.stream.windows import EventTensorConfig, Window

SHIPPED = ('evs', 'evs-int8', 'rgb', 'fusion', 'fusion-int8')
# the integer ONNX graphs of the EVS and fusion models
_SHIPPED_STEM = {'evs-int8': 'evs.int8', 'fusion-int8': 'fusion.int8'}
BACKENDS = _backend.BACKENDS  # written once, in eva_ros.models.backend


@dataclasses.dataclass(frozen=True)
class PredictorConfig:
    """The predictor's parameters (ROS parameters and options of the same names), each
    declared once: default, unit, range or choices, description (see
    :mod:`eva_ros.runtime.params`; the node makes its descriptors and ``--help`` from them).
    """

    model: str = param('fusion', 'checkpoint (.pt) or ONNX file, or a shipped model: '
                       + ', '.join(SHIPPED))
    backend: str = param('auto', 'inference backend (auto: ONNX Runtime if installed, else '
                         'torch)', choices=BACKENDS)
    threads: int = param(1, 'inference threads', min=1, max=64)
    window_ms: float = param(0.0, "window length; other values must equal the model's",
                             unit='ms', min=1.0, max=1000.0, special=(0.0, "the model's"))
    windows_stacked: int = param(0, 'windows per sample (1: 50 Hz model, 2: 25 Hz); other '
                                 "values must equal the model's", min=1, max=2,
                                 special=(0, "the model's"))
    max_image_age_ms: float = param(20.0, 'oldest RGB frame (before the window end) paired '
                                    'with a window that has none inside (as the dataset)',
                                    unit='ms', min=0.0, max=10_000.0)
    image_wait_ms: float = param(30.0, 'how long past its end a window waits for its frame',
                                 unit='ms', min=0.0, max=10_000.0)
    missing_image_policy: str = param('zeros', 'no frame for a window: zeros = predict with a '
                                      'zero image, skip = no prediction',
                                      choices=MISSING_POLICIES)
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
    event_queue: int = param(1000, 'event packets buffered (DDS queue and worker queue, each; '
                             '~1 s); oldest dropped when full', min=1, max=100_000)
    image_queue: int = param(4, 'frames buffered for the worker; oldest dropped when full',
                             min=1, max=1000)
    pending_windows: int = param(8, 'closed windows waiting for inference (8: 160 ms); older '
                                 'ones dropped (counted)', min=1, max=1000)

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
        if not self.drone_frame or self.drone_frame.startswith('/') or ' ' in self.drone_frame:
            raise ConfigError(f'drone_frame {self.drone_frame!r} is not a frame id (no leading '
                              "'/', no spaces)")
        return self


def resolve_model(model: str) -> Path:
    """The file of ``model``: a shipped name (evs / evs-int8 / rgb / fusion / fusion-int8)
    or a path.

    Raises:
        ModelLoadError: the file does not exist (naming it, and the shipped names).
    """
    if model in SHIPPED:
        shipped = Path(__file__).resolve().parents[1] / 'models' / 'shipped'
        stem = _SHIPPED_STEM.get(model, model)
        for suffix in ('.pt', '.onnx'):
            path = shipped / f'{stem}{suffix}'
            if path.is_file():
                return path
        raise ModelLoadError(f'shipped model {model!r} is not installed (no {stem}.pt or '
                             f'{stem}.onnx in {str(shipped)!r})')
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


def load_model(config: PredictorConfig) -> Predictor:
    """Load the model named by ``config`` and check window_ms / windows_stacked.

    Raises:
        ModelLoadError: missing or bad file, or its windows differ from the parameters.
        ConfigError: bad backend or threads.
    """
    expect: dict[str, int] = {}
    if config.window_ms:
        expect['window_us'] = round(config.window_ms * 1000)
    if config.windows_stacked:
        expect['windows_stacked'] = config.windows_stacked
    return _backend.load_backend(resolve_model(config.model), config.backend, config.threads,
                                 expect)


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


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """The engine's state at one monotonic time, for :func:`diagnostics`."""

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


class Engine:
    """The predictor's worker; see the module doc.

    Args:
        config: validated parameters.
        model: a loaded backend (``predict(events, rgb) -> (y, z, ttc)``, ``config``,
            ``name``, ``backend``).
        publish: called with each :class:`Prediction`, from the worker thread.
        now_ros_ns: the ROS clock (sim time when use_sim_time), ns.
        log: called with one warning line (already rate limited by the input side).
    """

    LATENCY_KEPT = 1000
    CLOCK_MISMATCH_NS = 1_000_000_000  # ROS clock this far from the stamps: not their clock

    def __init__(self, config: PredictorConfig, model: Predictor,
                 publish: Callable[[Prediction], None], now_ros_ns: Callable[[], int],
                 log: Callable[[str], None] | None = None, events_topic: str = EVENTS.name,
                 images_topic: str = IMAGES.name):
        from eva_ros.stream.input import EventInput, InputParams

        self.config = config
        self.model = model
        self._publish = publish
        self._now_ros = now_ros_ns
        self._log = log or (lambda _line: None)
        mcfg = model.config
        self.uses_images = bool(mcfg.uses_rgb)
        event_cfg, image_cfg = input_configs(mcfg)
        self.window_us = event_cfg.window_us
        params = InputParams(
            max_wait_ns=round(config.max_window_wait_ms * 1e6),
            use_images=self.uses_images,
            max_image_age_ns=round(config.max_image_age_ms * 1e6),
            image_wait_ns=round(config.image_wait_ms * 1e6),
            missing_image=config.missing_image_policy)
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
        self._arrivals = 0
        self._last_packet_mono: int | None = None
        self._last_image_mono: int | None = None
        self._last_prediction: Prediction | None = None
        self._last_stamp: tuple[int, int] | None = None  # (header stamp ns, receipt mono ns)
        self.clock_source = 'ROS clock'
        self._tick_s = min(0.005, self.window_us / 4e6)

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
        """Queue one serialized sensor_msgs/Image (ignored by an events-only model)."""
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
        pending: list[tuple[Window, int | None]] = []  # (window, release mono ns or None)
        while True:
            item = self._next_item()
            if item is None:
                break
            kind, recv, raw = item
            for window in self._push(kind, raw, recv):
                pending.append((window, recv))
        for window in self.input.tick(self._tick_clock()):
            pending.append((window, None))
        if not pending:
            return []
        excess = len(pending) - self.config.pending_windows
        with self._lock:
            self.counters.windows += len(pending)
            if excess > 0:
                self.counters.dropped_windows += excess
        if excess > 0:
            pending = pending[excess:]
        return [p for w, recv in pending if (p := self._predict(w, recv)) is not None]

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
        from eva_ros.stream.cdr import read_event_packet, read_image

        try:
            if kind == 'packet':
                p = read_event_packet(raw)
                self._last_stamp = (p.stamp_ns, recv)
                return self.input.push_packet(p.stamp_ns, p.seq, p.width, p.height, p.encoding,
                                              p.time_base, p.is_bigendian, p.events)
            f = read_image(raw)
            return self.input.push_image(f.stamp_ns, f.encoding, f.width, f.height, f.step,
                                         f.is_bigendian, f.data)
        except DecodeError as exc:
            with self._lock:
                self.counters.garbage += 1
                first = self.counters.garbage == 1
            if first or self.counters.garbage % 1000 == 0:
                self._log(f'dropped unreadable {kind} ({self.counters.garbage} so far): {exc}')
            return []

    def _predict(self, window: Window, recv_mono: int | None) -> Prediction | None:
        try:
            y, z, ttc = self.model.predict(events=window.frame, rgb=window.rgb)
        except Exception as exc:  # a model failure must not kill the node; counted
            with self._lock:
                self.counters.inference_errors += 1
                n = self.counters.inference_errors
            if n == 1 or n % 100 == 0:
                self._log(f'inference failed ({n} so far): {type(exc).__name__}: {exc}')
            return None
        if not (math.isfinite(y) and math.isfinite(z) and math.isfinite(ttc)):
            with self._lock:
                self.counters.inference_errors += 1
            self._log(f'model gave a non-finite prediction ({y}, {z}, {ttc}): not published')
            return None
        latency = None if recv_mono is None else time.monotonic_ns() - recv_mono
        pred = Prediction(window.stamp_ns, y, z, ttc, window.index, window.t_end_us,
                          window.n_events, window.rgb_stamp_ns, latency)
        try:
            self._publish(pred)
        except Exception as exc:  # e.g. the context is shutting down; counted, not fatal
            with self._lock:
                self.counters.publish_errors += 1
                n = self.counters.publish_errors
            if n == 1 and not self._stop.is_set():
                self._log(f'publishing failed: {type(exc).__name__}: {exc}')
            return None
        with self._lock:
            c = self.counters
            c.predictions += 1
            c.events += window.n_events
            self._last_prediction = pred
            if latency is not None:
                self._latency[self._latency_n % self.LATENCY_KEPT] = latency / 1e6
                self._latency_n += 1
        return pred

    # -- statistics ------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """A consistent copy of the counters (any thread)."""
        with self._lock:
            n = min(self._latency_n, self.LATENCY_KEPT)
            start = self._latency_n % self.LATENCY_KEPT if self._latency_n > n else 0
            lat = np.roll(self._latency, -start)[:n].copy()
            counters = dataclasses.replace(self.counters)
            last_packet, last_image = self._last_packet_mono, self._last_image_mono
            last_pred = self._last_prediction
        stats = dataclasses.asdict(self.input.stats)
        sync = self.input.sync
        missing = 0 if sync is None else sync.stats.zeros + sync.stats.skipped
        return Snapshot(time.monotonic_ns(), counters, stats, missing, lat, last_packet,
                        last_image, last_pred, self.model.name, self.model.backend,
                        self.clock_source, self.uses_images, 1e6 / self.window_us)


def diagnostics(prev: Snapshot | None, cur: Snapshot, images_topic: str = IMAGES.name,
                events_topic: str = EVENTS.name) -> tuple[int, str, list[tuple[str, str]]]:
    """(level, message, [(key, value str)]) for the status of the period prev -> cur.

    level: 0 OK, 1 WARN (input missing or lost, windows dropped, predictions below the
    nominal rate, missing images for an image model), 2 ERROR (inference failing).
    Rates are per second over the period; totals since start.
    """
    c, inp = cur.counters, cur.input
    if prev is None:
        dt, pc, pinp, pmiss = 0.0, EngineCounters(), {}, 0
    else:
        dt = (cur.mono_ns - prev.mono_ns) / 1e9
        pc, pinp, pmiss = prev.counters, prev.input, prev.missing_images

    def rate(now: int, before: int) -> float:
        return (now - before) / dt if dt > 0 else 0.0

    lat = cur.latency_ms
    p50 = float(np.percentile(lat, 50)) if lat.size else float('nan')
    p99 = float(np.percentile(lat, 99)) if lat.size else float('nan')
    values = [
        ('model', cur.model), ('backend', cur.backend), ('window clock', cur.clock_source),
        ('event packets/s', f'{rate(c.packets_in, pc.packets_in):.1f}'),
        ('events/s', f'{rate(c.events, pc.events):.0f}'),
        ('images/s', f'{rate(c.images_in, pc.images_in):.1f}'),
        ('windows/s', f'{rate(c.windows, pc.windows):.1f}'),
        ('predictions/s', f'{rate(c.predictions, pc.predictions):.1f}'),
        ('latency p50 ms', f'{p50:.3f}'), ('latency p99 ms', f'{p99:.3f}'),
        ('lost packets', str(inp.get('lost_packets', 0))),
        ('dropped packets (queue)', str(c.dropped_packets)),
        ('dropped images (queue)', str(c.dropped_images)),
        ('bad packets', str(inp.get('bad_packets', _bad(inp)))),
        ('unreadable messages', str(c.garbage)),
        ('unknown encoding packets', str(inp.get('unknown_encoding', 0))),
        ('bad images', str(inp.get('bad_images', 0))),
        ('dropped windows', str(c.dropped_windows)),
        ('missing images', str(cur.missing_images)),
        ('stream restarts', str(inp.get('restarts', 0))),
        ('last restart', inp.get('last_restart_reason', '') or '-'),
        ('inference errors', str(c.inference_errors)),
        ('predictions', str(c.predictions)),
    ]
    problems, level = [], 0
    now = cur.mono_ns
    if cur.last_packet_mono_ns is None or now - cur.last_packet_mono_ns > 1e9:
        problems.append(f'no event packets on {events_topic}')
    if dt > 0:
        if rate(c.predictions, pc.predictions) < 0.9 * cur.windows_per_s and not problems:
            problems.append(f'{rate(c.predictions, pc.predictions):.1f} predictions/s, below '
                            f'{cur.windows_per_s:.0f}')
        for key, label in (('lost_packets', 'lost packets'), ('restarts', 'stream restarted'),
                           ('unknown_encoding', 'unknown encodings'),
                           ('bad_images', 'bad images')):
            if inp.get(key, 0) > pinp.get(key, 0):
                problems.append(f'{label} (+{inp[key] - pinp.get(key, 0)})')
        if c.dropped_windows > pc.dropped_windows:
            problems.append(f'dropped windows (+{c.dropped_windows - pc.dropped_windows}): '
                            'inference behind')
        if c.dropped_packets > pc.dropped_packets:
            problems.append(f'dropped packets (+{c.dropped_packets - pc.dropped_packets}): '
                            'worker behind')
        if c.garbage > pc.garbage:
            problems.append(f'unreadable messages (+{c.garbage - pc.garbage})')
        if _bad(inp) > _bad(pinp):
            problems.append(f'bad packets (+{_bad(inp) - _bad(pinp)})')
        if cur.missing_images > pmiss:
            problems.append(f'missing images (+{cur.missing_images - pmiss})')
    if cur.uses_images and (cur.last_image_mono_ns is None
                            or now - cur.last_image_mono_ns > 1e9):
        problems.append(f'no images on {images_topic}')
    if problems:
        level = 1
    if dt > 0 and c.inference_errors > pc.inference_errors:
        level = 2
        problems.insert(0, f'inference failing (+{c.inference_errors - pc.inference_errors})')
    message = '; '.join(problems) if problems else (
        f'{rate(c.predictions, pc.predictions):.1f} predictions/s, latency p50 {p50:.2f} ms')
    return level, message, values


def _bad(inp: dict) -> int:
    keys = ('out_of_order', 'truncated', 'unknown_encoding', 'bad_geometry', 'geometry_changes',
            'stamp_backwards', 'internal_errors')
    return sum(int(inp.get(k, 0)) for k in keys)
