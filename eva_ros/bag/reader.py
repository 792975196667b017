"""The one way eva_ros opens a ROS 2 bag: :class:`Bag`, over rosbags.

:class:`Bag` opens a bag folder (mcap or sqlite3, any metadata version rosbags reads; a
bag whose metadata lacks ``storage_identifier`` or leaves it empty, as the ROS event
camera tools' recordings do, gets it inferred from its file extensions) or a single
``.mcap`` / ``.db3`` file. It yields :class:`Record` tuples (topic, type, playback QoS
from the recorded offers, receive time in ns, the serialized CDR bytes untouched) or
:class:`Message` tuples (the same, deserialised with the shared typestore). Every
command (inspect, dataset, render, demo, the replayer) opens bags through it, so each
opens what the replayer plays and reports what none can open in the same one-line
:class:`~eva_ros.errors.BagError`.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import os
import tempfile
from collections.abc import Generator, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from eva_ros.errors import BagError, ConfigError

if TYPE_CHECKING:
    from rosbags.interfaces import Qos

STORAGE_BY_SUFFIX = {'.mcap': 'mcap', '.db3': 'sqlite3'}


@dataclass(frozen=True)
class TopicQos:
    """The QoS a topic was offered with when recorded (strings as rclpy names them)."""

    reliability: str = 'reliable'  # 'reliable' | 'best_effort'
    durability: str = 'volatile'  # 'volatile' | 'transient_local'
    depth: int = 10
    note: str = ''  # why the recorded offers were not used as they are, if so

    @property
    def best_effort(self) -> bool:
        return self.reliability == 'best_effort'


DEFAULT_QOS = TopicQos()


def playback_qos(offers: Sequence[Qos]) -> TopicQos:
    """Return the QoS to publish with, from a topic's recorded offered profiles.

    Follows ``ros2 bag play``: when every recorded publisher offered the same
    reliability and durability, play with them (best_effort stays best_effort);
    with no record or conflicting offers, fall back to reliable + volatile and say so.
    History is always keep_last (a player must not queue without bound), depth the
    recorded one if it was keep_last, else 10.
    """
    if not offers:
        return TopicQos(note='no recorded QoS; using reliable, volatile')
    rel = {_enum_name(o.reliability) for o in offers}
    dur = {_enum_name(o.durability) for o in offers}
    depth = 10
    first = offers[0]
    if _enum_name(first.history) == 'keep_last' and first.depth > 0:
        depth = int(first.depth)
    if len(rel) != 1 or len(dur) != 1:
        return TopicQos(depth=depth, note=f'publishers offered different QoS ({sorted(rel)}, '
                        f'{sorted(dur)}); using reliable, volatile')
    reliability, durability = rel.pop(), dur.pop()
    note = ''
    if reliability not in ('reliable', 'best_effort'):
        note = f'recorded reliability {reliability!r}; using reliable'
        reliability = 'reliable'
    if durability not in ('volatile', 'transient_local'):
        note = (note + '; ' if note else '') + f'recorded durability {durability!r}; using volatile'
        durability = 'volatile'
    return TopicQos(reliability, durability, depth, note)


def _enum_name(value: object) -> str:
    return getattr(value, 'name', str(value)).lower()


@dataclass(frozen=True)
class TopicInfo:
    """A topic of the bag: name, type (``pkg/msg/Name``), message count, playback QoS."""

    name: str
    msgtype: str
    count: int
    qos: TopicQos


class Record(NamedTuple):
    """One recorded message: topic, type, playback QoS, receive time (ns), CDR bytes."""

    topic: str
    msgtype: str
    qos: TopicQos
    timestamp: int
    data: bytes


class Message(NamedTuple):
    """One recorded message, deserialised: topic, type, receive time (ns), message.

    ``msg`` is the rosbags dataclass of the type (fields as in the ``.msg`` file).
    """

    topic: str
    msgtype: str
    timestamp: int
    msg: Any


def select_topics(names: Sequence[str], include: Sequence[str] = (),
                  exclude: Sequence[str] = ()) -> list[str]:
    """Return the topics of ``names`` to play, in order.

    ``include`` and ``exclude`` hold exact names or shell-style patterns
    (``/vicon/*``); an empty ``include`` means every topic. Raises ConfigError for an
    include entry that matches no topic of the bag (a typo must not play nothing).
    """
    chosen = list(names)
    if include:
        unmatched = [p for p in include if not any(fnmatch.fnmatchcase(n, p) for n in names)]
        if unmatched:
            raise ConfigError(f'topics {unmatched!r} are not in the bag (it has {list(names)!r})')
        chosen = [n for n in names if any(fnmatch.fnmatchcase(n, p) for p in include)]
    return [n for n in chosen if not any(fnmatch.fnmatchcase(n, p) for p in exclude)]


class Bag:
    """A ROS 2 bag opened for reading (a context manager).

    Accepts a bag folder (metadata.yaml + storage files) or a single ``.mcap`` /
    ``.db3`` file. Raises BagError, naming the path, for anything rosbags cannot read.
    """

    def __init__(self, path: str | os.PathLike[str]):
        from rosbags.rosbag2 import Reader, ReaderError

        self.path = Path(path)
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self.storage = ''
        if not self.path.exists():
            raise BagError(f'bag {str(self.path)!r} does not exist')
        target = self.path
        if self.path.is_dir():
            if not (self.path / 'metadata.yaml').exists():
                raise BagError(f'bag {str(self.path)!r} has no metadata.yaml')
            target = self._with_storage_identifier(self.path)
        elif self.path.suffix in STORAGE_BY_SUFFIX:
            self.storage = STORAGE_BY_SUFFIX[self.path.suffix]
        else:
            raise BagError(f'bag {str(self.path)!r} is neither a bag folder nor a .mcap/.db3 file')
        try:
            self._reader = Reader(target)
            self._reader.open()
        except ReaderError as exc:
            self._cleanup()
            raise BagError(f'cannot read bag {str(self.path)!r}: {_one_line(exc)}') from None
        except Exception as exc:  # a corrupt file fails in many ways inside rosbags
            self._cleanup()
            raise BagError(f'cannot read bag {str(self.path)!r}: {type(exc).__name__}: '
                           f'{_one_line(exc)}') from None
        self.topics: dict[str, TopicInfo] = {}
        for conn in self._reader.connections:
            offers = getattr(conn.ext, 'offered_qos_profiles', []) or []
            known = self.topics.get(conn.topic)
            if known is not None:
                # Several connections on one topic (e.g. after a split): one entry.
                self.topics[conn.topic] = dataclasses.replace(
                    known, count=known.count + conn.msgcount)
                continue
            self.topics[conn.topic] = TopicInfo(conn.topic, conn.msgtype, conn.msgcount,
                                                playback_qos(offers))

    def _with_storage_identifier(self, path: Path) -> Path:
        """Return ``path``, or a temporary view of it with the storage identifier filled in.

        Old or hand-written metadata sometimes lacks ``storage_identifier``; the
        extension of the storage files says which plugin wrote them.
        """
        from ruamel.yaml import YAML
        from ruamel.yaml.error import YAMLError

        yaml = YAML(typ='safe')
        raw = b''
        try:
            raw = (path / 'metadata.yaml').read_bytes()
            meta = yaml.load(raw.decode('utf-8'))
            info = meta['rosbag2_bagfile_information']
            files = [str(f) for f in info.get('relative_file_paths', [])]
        except UnicodeDecodeError as exc:
            raise BagError(f'cannot read bag {str(path)!r}: metadata.yaml is not UTF-8 text '
                           f'(byte 0x{raw[exc.start]:02x} at offset {exc.start})') from None
        except (OSError, YAMLError, KeyError, TypeError, AttributeError, ValueError) as exc:
            raise BagError(f'cannot read bag {str(path)!r}: metadata.yaml is not rosbag2 '
                           f'metadata ({type(exc).__name__}: {_one_line(exc)})') from None
        storage = info.get('storage_identifier')
        if storage:
            self.storage = str(storage)
            return path
        if not files:
            files = [p.name for p in sorted(path.iterdir()) if _storage_of(p.name)]
        kinds = {_storage_of(f) for f in files}
        kind = kinds.pop() if len(kinds) == 1 else None
        if kind is None:
            raise BagError(f'bag {str(path)!r} metadata has no storage_identifier and its files '
                           f'{files!r} do not say it (.mcap or .db3 expected)')
        self.storage = kind
        info['storage_identifier'] = self.storage
        info['relative_file_paths'] = files
        self._tmp = tempfile.TemporaryDirectory(prefix='eva_replay_')
        view = Path(self._tmp.name)
        for name in files:
            os.symlink((path / Path(name).name).resolve(), view / Path(name).name)
        with (view / 'metadata.yaml').open('w') as out:
            yaml.dump(meta, out)
        return view

    @property
    def start_ns(self) -> int:
        """Receive time (ns) of the first message."""
        return self._reader.start_time

    @property
    def end_ns(self) -> int:
        """Receive time (ns) of the last message."""
        return max(self._reader.end_time - 1, self.start_ns)

    @property
    def duration_ns(self) -> int:
        """Receive time span (ns) as rosbags reports it (0 for an empty bag)."""
        return int(self._reader.duration)

    @property
    def message_count(self) -> int:
        return int(self._reader.message_count)

    def records(self, topics: Sequence[str] | None = None,
                start_ns: int | None = None) -> Generator[Record, None, None]:
        """Yield the records of ``topics`` (default all) from ``start_ns`` on, in time order.

        Raises:
            BagError: the storage turns out to be corrupt while reading, naming the bag
                and the index (0-based, in this read) of the message it could not read:
                anything rosbags raises (ReaderError, but also OverflowError, zstd or
                sqlite3 errors from a damaged file), a message stamped outside the bag's
                time range, or, for a read from the start, fewer or more messages of a
                topic than the bag's index counts (a damaged record rosbags skipped).
        """
        wanted = set(self.topics if topics is None else topics)
        conns = [c for c in self._reader.connections if c.topic in wanted]
        if not conns:
            return
        whole = start_ns is None or start_ns <= self.start_ns
        expected = sum(c.msgcount for c in conns) if whole else None
        t0, t1 = self._reader.start_time, self._reader.end_time
        counts = dict.fromkeys((c.id for c in conns), 0)
        index = 0
        source = self._reader.messages(conns, start=start_ns)
        try:
            while True:
                try:
                    item = next(source, None)
                except Exception as exc:  # a corrupt file fails in many ways inside rosbags
                    raise self._read_error(index, expected, f'{type(exc).__name__}: '
                                           f'{_one_line(exc)}') from None
                if item is None:
                    break
                conn, stamp, data = item
                if not t0 <= stamp <= t1:
                    raise self._read_error(index, expected, f'its time {stamp} ns is outside '
                                           f'the bag ({t0} to {t1})')
                counts[conn.id] = counts.get(conn.id, 0) + 1
                info = self.topics[conn.topic]
                yield Record(conn.topic, conn.msgtype, info.qos, stamp, bytes(data))
                index += 1
        finally:
            source.close()  # also when the caller stops early
        if expected is not None and any(counts[c.id] != c.msgcount for c in conns):
            per_topic: dict[str, list[int]] = {}
            for c in conns:
                got_want = per_topic.setdefault(c.topic, [0, 0])
                got_want[0] += counts[c.id]
                got_want[1] += c.msgcount
            short = ', '.join(f'{t}: {got} of {want}' for t, (got, want) in per_topic.items()
                              if got != want)
            raise BagError(f'cannot read bag {str(self.path)!r}: it holds {index} messages '
                           f'where its index counts {expected} ({short})')

    def _read_error(self, index: int, expected: int | None, why: str) -> BagError:
        of = f' (of {expected})' if expected is not None else ''
        return BagError(f'cannot read bag {str(self.path)!r} at message index {index}{of}: {why}')

    def deserialize(self, record: Record) -> Any:
        """The message of ``record``, deserialised with the shared typestore.

        Raises BagError (naming the bag, topic and type) for bytes that are not a valid
        CDR message of the recorded type, or a type the typestore does not know.
        """
        from rosbags.serde import SerdeError

        from eva_ros.bag.types import typestore

        try:
            return typestore().deserialize_cdr(record.data, record.msgtype)
        except (SerdeError, KeyError) as exc:
            raise BagError(f'cannot read bag {str(self.path)!r}: bad {record.msgtype} message on '
                           f'{record.topic}: {exc}') from None

    def messages(self, topics: Sequence[str] | None = None,
                 start_ns: int | None = None) -> Iterator[Message]:
        """Yield the messages of ``topics`` (default all), deserialised, in time order.

        Raises BagError as :meth:`records` and :meth:`deserialize` do.
        """
        for r in self.records(topics, start_ns):
            yield Message(r.topic, r.msgtype, r.timestamp, self.deserialize(r))

    def close(self) -> None:
        try:
            self._reader.close()
        finally:
            self._cleanup()

    def _cleanup(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (some library errors span several)."""
    return ' '.join(str(exc).split())


def _storage_of(name: str) -> str | None:
    base = name[:-5] if name.endswith('.zstd') else name
    return STORAGE_BY_SUFFIX.get(Path(base).suffix)

