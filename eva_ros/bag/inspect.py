"""``eva_ros inspect BAG``: what is inside a bag, by content (like ``ros2 bag info``).

Per event topic (``event_camera_msgs/msg/EventPacket``, legacy ``dvs_msgs`` /
``prophesee_event_msgs`` EventArray): message type, encodings, sensor size, packets,
lost packets (seq gaps), bad packets, ON and OFF CD events, rising and falling
trigger events, sensor-time span and event rate. Per image topic (raw or compressed
transport): frames, encodings (a compressed frame's format), sizes and rate (header
stamps). Per pose topic: samples and rate. Other topics: type and message count. Plain
text by default, ``--json`` for scripts.

Exit codes: 0 done, 2 user error (a one-line message, no traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from eva_ros.bag.reader import Bag
from eva_ros.bag.types import EVENT_PACKET, LEGACY_ARRAYS, stamp_ns
from eva_ros.errors import BagError, DecodeError, EvaError, user_error
from eva_ros.stream.cdr import EventPacketFields
from eva_ros.stream.decode import StreamDecoder, check_fields, decode_legacy_array
from eva_ros.stream.input import MAX_SEQ_GAP

IMAGE_TYPES = ('sensor_msgs/msg/Image', 'sensor_msgs/msg/CompressedImage')
POSE_TYPES = (
    'geometry_msgs/msg/PoseStamped',
    'geometry_msgs/msg/PoseWithCovarianceStamped',
    'geometry_msgs/msg/TransformStamped',
    'nav_msgs/msg/Odometry',
)


@dataclass
class EventTopic:
    """Summary of one event topic. Times in s of sensor time; rate in events/s."""

    topic: str
    type: str
    encodings: list[str] = field(default_factory=list)
    sensor: list[int] | None = None
    packets: int = 0
    lost_packets: int = 0
    bad_packets: int = 0
    seq_restarts: int = 0
    """Seq numbering started again: it went back, or jumped further ahead than a gap
    can be (``MAX_SEQ_GAP``, as the node counts it): not counted as lost."""
    on_events: int = 0
    off_events: int = 0
    rising_triggers: int = 0
    falling_triggers: int = 0
    dropped_events: int = 0
    t_first_s: float | None = None
    t_last_s: float | None = None
    span_s: float = 0.0
    event_rate: float = 0.0
    first_error: str = ''


@dataclass
class ImageTopic:
    """Summary of one image topic; rate in frames/s from header stamps."""

    topic: str
    type: str
    frames: int = 0
    encodings: list[str] = field(default_factory=list)
    sizes: list[list[int]] = field(default_factory=list)
    rate: float = 0.0
    bad_frames: int = 0


@dataclass
class PoseTopic:
    """Summary of one pose topic; rate in samples/s from header stamps (of the good
    samples); ``bad_samples`` could not be read (the first one's error kept)."""

    topic: str
    type: str
    samples: int = 0
    rate: float = 0.0
    bad_samples: int = 0
    first_error: str = ''


@dataclass
class BagSummary:
    """Everything ``eva_ros inspect`` reports about one bag."""

    path: str
    duration_s: float
    messages: int
    events: list[EventTopic] = field(default_factory=list)
    images: list[ImageTopic] = field(default_factory=list)
    poses: list[PoseTopic] = field(default_factory=list)
    other: list[dict[str, Any]] = field(default_factory=list)


def _rate(stamps: list[int]) -> float:
    """Messages per second from sorted-or-not ns stamps (0 with fewer than 2)."""
    if len(stamps) < 2:
        return 0.0
    span = (max(stamps) - min(stamps)) / 1e9
    return (len(stamps) - 1) / span if span > 0 else 0.0


class _EventAccumulator:
    def __init__(self, topic: str, msgtype: str) -> None:
        self.s = EventTopic(topic, msgtype)
        self.decoder = StreamDecoder()
        self.last_seq: int | None = None
        self.unsequenced = 0  # bad packets since the last good seq: not also lost
        self.t_min: int | None = None
        self.t_max: int | None = None

    def _events(self, events: np.ndarray, triggers: np.ndarray | None = None) -> None:
        s = self.s
        if events.size:
            on = int(np.count_nonzero(events['p']))
            s.on_events += on
            s.off_events += events.size - on
            t0, t1 = int(events['t'].min()), int(events['t'].max())
            self.t_min = t0 if self.t_min is None else min(self.t_min, t0)
            self.t_max = t1 if self.t_max is None else max(self.t_max, t1)
        if triggers is not None and triggers.size:
            rising = int(np.count_nonzero(triggers['edge']))
            s.rising_triggers += rising
            s.falling_triggers += triggers.size - rising

    def packet(self, f: EventPacketFields) -> None:
        # Counted as the node's input side counts them (eva_ros.stream.input): a packet
        # with impossible fields is bad and its seq not trusted; each packet once.
        s = self.s
        try:
            check_fields(f.encoding, f.width, f.height)
        except DecodeError as e:
            self.bad(e)
            return
        if f.encoding not in s.encodings:
            s.encodings.append(f.encoding)
        if s.sensor is None:
            s.sensor = [f.width, f.height]
        if self.last_seq is not None:
            gap = f.seq - self.last_seq - 1
            if gap > MAX_SEQ_GAP or f.seq < self.last_seq:
                s.seq_restarts += 1
            elif gap > 0:
                s.lost_packets += max(gap - self.unsequenced, 0)
        self.last_seq = f.seq
        self.unsequenced = 0
        try:
            events, triggers = self.decoder.decode(
                f.encoding, f.width, f.height, f.time_base, f.events
            )
        except DecodeError as e:
            s.bad_packets += 1
            s.first_error = s.first_error or str(e)
            return
        s.packets += 1
        self._events(events, triggers)

    def legacy(self, msg: Any) -> None:
        s = self.s
        if s.sensor is None:
            s.sensor = [msg.width, msg.height]
            s.encodings = ['event array']
        try:
            events = decode_legacy_array(msg)
        except DecodeError as e:
            self.bad(e)
            return
        s.packets += 1
        self._events(events)

    def bad(self, error: EvaError) -> None:
        """Count a packet that cannot be read or decoded (the first error kept); a packet
        whose seq is unknown is not also one of the next gap's lost packets."""
        self.unsequenced += 1
        self.s.bad_packets += 1
        self.s.first_error = self.s.first_error or str(error)

    def finish(self) -> EventTopic:
        s = self.s
        if self.decoder.encoding is not None:
            s.dropped_events = self.decoder.counters.dropped_events
        if self.t_min is not None and self.t_max is not None:
            s.t_first_s = self.t_min / 1e6
            s.t_last_s = self.t_max / 1e6
            s.span_s = (self.t_max - self.t_min) / 1e6
            n = s.on_events + s.off_events
            s.event_rate = n / s.span_s if s.span_s > 0 else 0.0
        return s


def summarise(path: str) -> BagSummary:
    """Read the bag at ``path`` (a bag folder or one .mcap / .db3 file) once and
    summarise it.

    Raises:
        BagError: the bag is missing or cannot be read.
    """
    from eva_ros.stream.cdr import read_compressed_image, read_event_packet, read_image
    from eva_ros.stream.image import compressed_size

    events: dict[str, _EventAccumulator] = {}
    images: dict[str, tuple[ImageTopic, list[int]]] = {}
    poses: dict[str, tuple[PoseTopic, list[int]]] = {}
    other: dict[str, dict[str, Any]] = {}
    with Bag(path) as bag:
        summary = BagSummary(str(bag.path), bag.duration_ns / 1e9, bag.message_count)
        try:
            for r in bag.records():
                topic, msgtype = r.topic, r.msgtype
                if msgtype == EVENT_PACKET:
                    acc = events.setdefault(topic, _EventAccumulator(topic, msgtype))
                    try:
                        acc.packet(read_event_packet(r.data))
                    except DecodeError as e:
                        acc.bad(e)
                elif msgtype in LEGACY_ARRAYS:
                    acc = events.setdefault(topic, _EventAccumulator(topic, msgtype))
                    try:
                        array = bag.deserialize(r)
                    except BagError as e:  # this message's bytes, not the storage
                        acc.bad(e)
                        continue
                    acc.legacy(array)
                elif msgtype in IMAGE_TYPES:
                    im, im_stamps = images.setdefault(topic, (ImageTopic(topic, msgtype), []))
                    try:
                        if msgtype == IMAGE_TYPES[0]:
                            f = read_image(r.data)
                            stamp, encoding, size = f.stamp_ns, f.encoding, [f.width, f.height]
                        else:  # the compressed transport: its format, the header's size
                            c = read_compressed_image(r.data)
                            _, width, height = compressed_size(c.data)
                            stamp, encoding, size = c.stamp_ns, c.format, [width, height]
                    except DecodeError:
                        im.bad_frames += 1
                        continue
                    im.frames += 1
                    im_stamps.append(stamp)
                    if encoding not in im.encodings:
                        im.encodings.append(encoding)
                    if size not in im.sizes:
                        im.sizes.append(size)
                elif msgtype in POSE_TYPES:
                    pose, stamps = poses.setdefault(topic, (PoseTopic(topic, msgtype), []))
                    try:
                        stamp = stamp_ns(bag.deserialize(r).header.stamp)
                    except BagError as e:  # this message's bytes, not the storage
                        pose.bad_samples += 1
                        pose.first_error = pose.first_error or str(e)
                        continue
                    pose.samples += 1
                    stamps.append(stamp)
                else:
                    entry = other.setdefault(topic, {'topic': topic, 'type': msgtype,
                                                     'messages': 0})  # fmt: skip
                    entry['messages'] += 1
        except EvaError:
            raise
        except Exception as e:  # a corrupt storage file fails in many ways inside rosbags
            raise BagError(f'cannot read bag {str(bag.path)!r}: {type(e).__name__}: {e}') from e
    summary.events = [acc.finish() for acc in events.values()]
    for im, im_stamps in images.values():
        im.rate = _rate(im_stamps)
        summary.images.append(im)
    for pose, stamps in poses.values():
        pose.rate = _rate(stamps)
        summary.poses.append(pose)
    summary.other = list(other.values())
    return summary


def format_text(s: BagSummary) -> str:
    """The plain-text report."""
    lines = [f'bag: {s.path}', f'duration: {s.duration_s:.3f} s, messages: {s.messages}']
    for e in s.events:
        n = e.on_events + e.off_events
        size = f'{e.sensor[0]}x{e.sensor[1]}' if e.sensor else '?'
        lines += [
            f'event topic {e.topic} ({e.type})',
            f'  encoding: {", ".join(e.encodings) or "-"}, sensor: {size}',
            f'  packets: {e.packets}, lost: {e.lost_packets}, bad: {e.bad_packets}'
            + (f', seq restarts: {e.seq_restarts}' if e.seq_restarts else ''),
            f'  CD events: {n} (ON {e.on_events}, OFF {e.off_events}), '
            f'dropped by decoder: {e.dropped_events}',
            f'  triggers: rising {e.rising_triggers}, falling {e.falling_triggers}',
        ]
        if e.t_first_s is not None:
            lines.append(
                f'  sensor time: {e.t_first_s:.6f} .. {e.t_last_s:.6f} s '
                f'(span {e.span_s:.3f} s), rate: {e.event_rate / 1e6:.3f} Mev/s'
            )
        if e.first_error:
            lines.append(f'  first bad packet: {e.first_error}')
    for i in s.images:
        sizes = ', '.join(f'{w}x{h}' for w, h in i.sizes) or '-'
        lines += [
            f'image topic {i.topic} ({i.type})',
            f'  frames: {i.frames}, encodings: {", ".join(i.encodings) or "-"}, '
            f'size: {sizes}, rate: {i.rate:.2f} Hz'
            + (f', bad: {i.bad_frames}' if i.bad_frames else ''),
        ]
    for p in s.poses:
        lines += [
            f'pose topic {p.topic} ({p.type})',
            f'  samples: {p.samples}, rate: {p.rate:.2f} Hz'
            + (f', bad: {p.bad_samples}' if p.bad_samples else ''),
        ]
        if p.first_error:
            lines.append(f'  first bad sample: {p.first_error}')
    for o in s.other:
        lines.append(f'other topic {o["topic"]} ({o["type"]}): {o["messages"]} messages')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``eva_ros inspect``; returns the exit code."""
    parser = argparse.ArgumentParser(prog='eva_ros inspect', description=__doc__.split('\n')[0])
    parser.add_argument('bag', help='ROS 2 bag folder, or a single .mcap / .db3 file')
    parser.add_argument('--json', action='store_true', help='print JSON instead of text')
    args = parser.parse_args(argv)
    try:
        summary = summarise(args.bag)
    except EvaError as e:
        return user_error('eva_ros inspect', e)
    if args.json:
        print(json.dumps(asdict(summary), indent=1))
    else:
        print(format_text(summary))
    return 0


if __name__ == '__main__':
    sys.exit(main())
