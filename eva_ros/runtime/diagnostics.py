"""The predictor's ``/diagnostics``, as diagnostic_updater would publish them.

:func:`statuses` turns two :meth:`Engine.snapshot <eva_ros.runtime.engine.Engine.snapshot>`
calls into one :class:`Status` per concern, each with its own level and one-line
message, named ``<node>: <concern>`` by the node (diagnostic_updater's task names):

- ``event input``: packets and events per second, lost, dropped, bad and unreadable
  packets, stream restarts. ERROR when no packet came for a second (the predictor is
  blind), WARN while any of the loss counters rises;
- ``image input`` (image models only): images per second, dropped, bad, oversized and
  off-clock frames, windows that had no frame. WARN when no image came for a second or
  while those rise (the model then sees a zero image);
- ``model``: the model, its backend, the window clock, latency, dropped windows,
  inference errors and, for a tracker, its counters. ERROR while inference fails, WARN
  while windows are dropped;
- ``output rate``: a frequency check of what is published once per window (the
  predictions; a tracker's estimates), with diagnostic_updater FrequencyStatus's keys.
  Bands around the model's nominal rate (50 Hz): OK within :data:`RATE_TOLERANCE`,
  WARN within :data:`RATE_ERROR_FRACTION` below it (or above the OK band), ERROR below
  that, none at all included;
- ``camera geometry`` (tracker models): where the intrinsics and the mounting come
  from, changes, refused CameraInfos and transforms (WARN while those rise), the
  intrinsics the detector was trained on (WARN while the camera in use differs from
  them: :mod:`eva_ros.runtime.geometry`).

``hardware_id`` names the sensor a status is about (:attr:`Status.hardware_id`): the
event camera (the packets' frame_id and sensor size) for all but the image input, which
names the RGB camera (the frames' frame_id). Before the first message, the topic.

:func:`diagnostics` is the summary of all statuses in one (worst level, the messages of
those not OK, every key), as the demo and the benchmarks print it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

import numpy as np

from eva_ros.runtime.engine import STAGES, EngineCounters, Snapshot
from eva_ros.topics import EVENTS, IMAGES

OK, WARN, ERROR, STALE = 0, 1, 2, 3
"""diagnostic_msgs/DiagnosticStatus levels."""

RATE_TOLERANCE = 0.1
"""The output rate is OK within this fraction of the nominal rate, either side
(diagnostic_updater FrequencyStatus's default tolerance)."""
RATE_ERROR_FRACTION = 0.5
"""Below this fraction of the nominal rate the output rate is an ERROR: a planner gets
less than every other window."""
SILENCE_S = 1.0
"""No message on an input for this long is reported (no event packets: ERROR; no
images for an image model: WARN)."""

CONCERNS = ('event input', 'image input', 'model', 'output rate', 'camera geometry')


@dataclasses.dataclass(frozen=True)
class Status:
    """One concern's diagnostic status: a DiagnosticStatus without the node's name."""

    concern: str  # one of CONCERNS
    level: int  # OK, WARN, ERROR (STALE: not used)
    message: str
    hardware_id: str
    values: list[tuple[str, str]]


def statuses(prev: Snapshot | None, cur: Snapshot, images_topic: str = IMAGES.name,
             events_topic: str = EVENTS.name) -> list[Status]:
    """One :class:`Status` per concern for the period prev -> cur (rates per second
    over the period, totals since start; with no ``prev`` only what needs no rate)."""
    p = _Period(prev, cur)
    event_camera = cur.event_sensor or events_topic
    out = [_event_input(p, event_camera, events_topic)]
    if cur.uses_images:
        out.append(_image_input(p, cur.image_sensor or images_topic, images_topic))
    out += [_model(p, event_camera), _output_rate(p, event_camera)]
    if cur.geometry is not None:
        out.append(_geometry(p, event_camera))
    return out


def diagnostics(prev: Snapshot | None, cur: Snapshot, images_topic: str = IMAGES.name,
                events_topic: str = EVENTS.name) -> tuple[int, str, list[tuple[str, str]]]:
    """(level, message, [(key, value str)]): all :func:`statuses` in one (:func:`merge`)."""
    return merge((s.level, s.concern, s.message, s.values)
                 for s in statuses(prev, cur, images_topic, events_topic))


def merge(parts: Iterable[tuple[int, str, str, Iterable[tuple[str, str]]]]
          ) -> tuple[int, str, list[tuple[str, str]]]:
    """Statuses (level, concern, message, values) in one: the worst level; the messages
    of those not OK joined worst first, else the output rate's; every value, in order.
    The node's summary and a listener's view of its /diagnostics (the demo) both use it.

    Raises:
        ValueError: no status.
    """
    parts = [(level, concern, message, list(values))
             for level, concern, message, values in parts]
    if not parts:
        raise ValueError('no status to merge')
    level = max(p[0] for p in parts)
    bad = sorted((p for p in parts if p[0] != OK), key=lambda p: -p[0])
    rate = [p[2] for p in parts if p[1] == 'output rate']
    message = '; '.join(p[2] for p in bad) if bad else (rate or [''])[0]
    return level, message, [kv for p in parts for kv in p[3]]


class _Period:
    """The two snapshots of a period, their time apart and the rate of a counter."""

    def __init__(self, prev: Snapshot | None, cur: Snapshot):
        self.prev, self.cur = prev, cur
        self.dt = 0.0 if prev is None else (cur.mono_ns - prev.mono_ns) / 1e9
        self.pc = EngineCounters() if prev is None else prev.counters
        self.pinp: dict = {} if prev is None else prev.input

    def rate(self, now: int, before: int) -> float:
        return (now - before) / self.dt if self.dt > 0 else 0.0

    def rose(self, now: int, before: int) -> int:
        """How much a total rose over the period (0 on the first snapshot: no period)."""
        return now - before if self.dt > 0 and now > before else 0

    def silent(self, last_mono_ns: int | None) -> bool:
        return last_mono_ns is None or self.cur.mono_ns - last_mono_ns > SILENCE_S * 1e9


def _status(concern: str, hardware_id: str, values: list[tuple[str, str]],
            errors: list[str], warnings: list[str], ok: str) -> Status:
    level = ERROR if errors else WARN if warnings else OK
    message = '; '.join(errors + warnings) if level != OK else ok
    return Status(concern, level, message, hardware_id, values)


def _event_input(p: _Period, hardware_id: str, topic: str) -> Status:
    c, pc, inp, pinp = p.cur.counters, p.pc, p.cur.input, p.pinp
    values = [
        ('event packets/s', f'{p.rate(c.packets_in, pc.packets_in):.1f}'),
        ('events/s', f'{p.rate(c.events, pc.events):.0f}'),
        ('lost packets', str(inp.get('lost_packets', 0))),
        ('dropped packets (queue)', str(c.dropped_packets)),
        ('bad packets', str(inp.get('bad_packets', _bad(inp)))),
        ('unreadable messages', str(c.garbage)),
        ('unknown encoding packets', str(inp.get('unknown_encoding', 0))),
        ('stream restarts', str(inp.get('restarts', 0))),
        ('last restart', inp.get('last_restart_reason', '') or '-'),
    ]
    errors = [f'no event packets on {topic}'] if p.silent(p.cur.last_packet_mono_ns) else []
    warnings = []
    for key, label in (('lost_packets', 'lost packets'), ('restarts', 'stream restarted'),
                       ('unknown_encoding', 'unknown encodings')):
        if n := p.rose(inp.get(key, 0), pinp.get(key, 0)):
            warnings.append(f'{label} (+{n})')
    if n := p.rose(c.dropped_packets, pc.dropped_packets):
        warnings.append(f'dropped packets (+{n}): worker behind')
    if n := p.rose(c.garbage, pc.garbage):
        warnings.append(f'unreadable messages (+{n})')
    if n := p.rose(_bad(inp), _bad(pinp)):
        warnings.append(f'bad packets (+{n})')
    ok = (f'{p.rate(c.packets_in, pc.packets_in):.0f} packets/s, '
          f'{p.rate(c.events, pc.events):.0f} events/s')
    return _status('event input', hardware_id, values, errors, warnings, ok)


def _image_input(p: _Period, hardware_id: str, topic: str) -> Status:
    c, pc, inp, pinp, cur = p.cur.counters, p.pc, p.cur.input, p.pinp, p.cur
    prev_missing = 0 if p.prev is None else p.prev.missing_images
    prev_off = 0 if p.prev is None else p.prev.images_off_clock
    values = [
        ('image pairing', cur.image_pairing),
        ('images/s', f'{p.rate(c.images_in, pc.images_in):.1f}'),
        ('dropped images (queue)', str(c.dropped_images)),
        ('bad images', str(inp.get('bad_images', 0))),
        ('oversized images', str(inp.get('oversized_images', 0))),
        ('missing images', str(cur.missing_images)),
        ('images off the event clock', str(cur.images_off_clock)),
    ]
    warnings = []
    for key, label in (('bad_images', 'bad images'), ('oversized_images', 'oversized images')):
        if n := p.rose(inp.get(key, 0), pinp.get(key, 0)):
            warnings.append(f'{label} (+{n})')
    if n := p.rose(cur.missing_images, prev_missing):
        warnings.append(f'missing images (+{n})')
    if n := p.rose(cur.images_off_clock, prev_off):
        warnings.append(f'images off the event clock (+{n})')
    if p.silent(cur.last_image_mono_ns):
        warnings.append(f'no images on {topic}')
    ok = f'{p.rate(c.images_in, pc.images_in):.1f} images/s'
    return _status('image input', hardware_id, values, [], warnings, ok)


def _model(p: _Period, hardware_id: str) -> Status:
    c, pc, cur = p.cur.counters, p.pc, p.cur
    p50, p99 = _percentile(cur.latency_ms, 50), _percentile(cur.latency_ms, 99)
    values = [
        ('model', cur.model), ('backend', cur.backend), ('window clock', cur.clock_source),
        ('windows/s', f'{p.rate(c.windows, pc.windows):.1f}'),
        ('latency p50 ms', f'{p50:.3f}'), ('latency p99 ms', f'{p99:.3f}'),
        ('latency from window end p50 ms', _ms(cur.age_ms, 50)),
        ('latency from window end p99 ms', _ms(cur.age_ms, 99)),
        ('stages p50 ms', ', '.join(
            f'{name} {float(np.percentile(cur.stages_ms[:, i], 50)):.3f}'
            for i, name in enumerate(STAGES)) if len(cur.stages_ms) else '-'),
        ('dropped windows', str(c.dropped_windows)),
        ('inference errors', str(c.inference_errors)),
        ('pre-warms', str(c.prewarms)),
        ('pre-warm mean ms', f'{c.prewarm_ns / c.prewarms / 1e6:.3f}' if c.prewarms else '-'),
    ]
    t = cur.tracker
    if t is not None:
        values += [
            ('detections', str(t.detections)), ('tracks', str(t.tracks)),
            ('track updates', str(t.updates)), ('rejected detections', str(t.rejected)),
            ('coasting windows', str(c.coasting_windows)),
            ('in-hand windows', str(c.in_hand_windows)),
            ('track resets', str(t.resets + t.restarts)),
            ('detections not refined', str(c.unrefined)),
        ]
    errors = []
    if n := p.rose(c.inference_errors, pc.inference_errors):
        errors.append(f'inference failing (+{n})')
    warnings = []
    if n := p.rose(c.dropped_windows, pc.dropped_windows):
        warnings.append(f'dropped windows (+{n}): inference behind')
    ok = f'{cur.model} on {cur.backend}, latency p50 {p50:.2f} ms, p99 {p99:.2f} ms'
    return _status('model', hardware_id, values, errors, warnings, ok)


def _output_rate(p: _Period, hardware_id: str) -> Status:
    """diagnostic_updater FrequencyStatus over the period, in bands (module doc)."""
    c, pc, cur = p.cur.counters, p.pc, p.cur
    # what is published once per window: a tracker's estimates, else the predictions
    now, before, what = ((c.estimates, pc.estimates, 'estimates') if cur.tracker is not None
                         else (c.predictions, pc.predictions, 'predictions'))
    target = cur.windows_per_s
    low, high = target * (1 - RATE_TOLERANCE), target * (1 + RATE_TOLERANCE)
    hz = p.rate(now, before)
    p50 = _percentile(cur.latency_ms, 50)
    values = [
        ('predictions/s', f'{p.rate(c.predictions, pc.predictions):.1f}'),
        ('predictions', str(c.predictions)),
        ('Events in window', str(now - before)),
        ('Events since startup', str(now)),
        ('Duration of window (s)', f'{p.dt:.3f}'),
        ('Actual frequency (Hz)', f'{hz:.1f}'),
        ('Target frequency (Hz)', f'{target:.1f}'),
        ('Minimum acceptable frequency (Hz)', f'{low:.1f}'),
        ('Maximum acceptable frequency (Hz)', f'{high:.1f}'),
    ]
    if what == 'estimates':
        values.insert(1, ('estimates/s', f'{hz:.1f}'))
    errors, warnings = [], []
    if p.dt <= 0:
        ok = f'first period: {what} counted from the next status on'
    else:
        ok = f'{hz:.1f} {what}/s, latency p50 {p50:.2f} ms'
        if hz < target * RATE_ERROR_FRACTION:
            errors.append(f'{hz:.1f} {what}/s, below {target:.0f}')
        elif hz < low:
            warnings.append(f'{hz:.1f} {what}/s, below {target:.0f}')
        elif hz > high:
            warnings.append(f'{hz:.1f} {what}/s, above {target:.0f}')
    return _status('output rate', hardware_id, values, errors, warnings, ok)


def _geometry(p: _Period, hardware_id: str) -> Status:
    g, pg = p.cur.geometry, None if p.prev is None else p.prev.geometry
    assert g is not None
    values = [('camera intrinsics', g.intrinsics), ('camera mounting', g.mounting),
              ('camera geometry changes', str(g.changes)),
              ('refused camera infos', str(g.refused_camera_infos)),
              ('refused transforms', str(g.refused_transforms)),
              ('detector trained on', g.trained or '-')]
    warnings = [f'camera differs from the detector\'s training: {g.off_training}'] \
        if g.off_training else []
    for now, before, label in (
            (g.refused_camera_infos, 0 if pg is None else pg.refused_camera_infos,
             'refused camera infos'),
            (g.refused_transforms, 0 if pg is None else pg.refused_transforms,
             'refused transforms')):
        if n := p.rose(now, before):
            warnings.append(f'{label} (+{n})')
    ok = f'intrinsics: {g.intrinsics}; mounting: {g.mounting}'
    return _status('camera geometry', hardware_id, values, [], warnings, ok)


def _percentile(ms: np.ndarray, q: float) -> float:
    """The q-th percentile, NaN when there is nothing to take it of."""
    return float(np.percentile(ms, q)) if ms.size else float('nan')


def _ms(ms: np.ndarray, q: float) -> str:
    """'%.3f' of the q-th percentile, '-' when there is nothing to take it of."""
    return f'{_percentile(ms, q):.3f}' if ms.size else '-'


def _bad(inp: dict) -> int:
    keys = ('out_of_order', 'truncated', 'unknown_encoding', 'bad_geometry', 'geometry_changes',
            'stamp_backwards', 'internal_errors', 'unreadable')
    return sum(int(inp.get(k, 0)) for k in keys)
