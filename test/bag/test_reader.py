"""The one bag opener: folders of either storage and metadata version, single files, errors."""

from __future__ import annotations

import pytest
from corrupt_helpers import break_message, chunk_of, chunked_bag
from ros_helpers import BAG_T0, EVENTS, SCENARIO, sensor_bag
from ruamel.yaml import YAML

from eva_ros.bag.reader import Bag, playback_qos, select_topics
from eva_ros.errors import BagError, ConfigError

T0 = BAG_T0


# -- pure: reading ----------------------------------------------------------------------
@pytest.mark.parametrize(('storage', 'version'), [('mcap', 9), ('sqlite3', 9), ('sqlite3', 8)])
def test_bag_yields_recorded_bytes_in_time_order_with_recorded_qos(tmp_path, storage, version):
    from eva_ros.bag.types import typestore

    bag_path = sensor_bag(tmp_path / 'b', seconds=0.1, storage=storage, version=version)
    with Bag(bag_path) as bag:
        assert bag.storage == storage
        assert bag.topics[EVENTS].qos.reliability == 'best_effort'
        assert bag.topics[SCENARIO].qos.reliability == 'reliable'
        records = list(bag.records())
    assert len(records) == sum(info.count for info in bag.topics.values())
    stamps = [r.timestamp for r in records]
    assert stamps == sorted(stamps) and stamps[0] == T0
    first = next(r for r in records if r.topic == EVENTS)
    assert isinstance(first.data, bytes)
    msg = typestore().deserialize_cdr(first.data, first.msgtype)
    assert msg.encoding == 'evt3' and msg.seq == 0


def test_old_metadata_versions_are_read(tmp_path):
    """A version 4 metadata.yaml (no per-file info, no type hashes, QoS as a YAML
    string): what Foxy / Galactic wrote."""
    bag_path = sensor_bag(tmp_path / 'b', seconds=0.05, storage='sqlite3', version=8)
    meta_path = bag_path / 'metadata.yaml'
    yaml = YAML(typ='safe')
    meta = yaml.load(meta_path.read_text())
    info = meta['rosbag2_bagfile_information']
    info['version'] = 4
    for key in ('files', 'custom_data', 'ros_distro'):
        info.pop(key, None)
    for topic in info['topics_with_message_count']:
        topic['topic_metadata'].pop('type_description_hash', None)
    with meta_path.open('w') as out:
        yaml.dump(meta, out)
    with Bag(bag_path) as bag:
        assert bag.topics[EVENTS].qos.reliability == 'best_effort'
        assert len(list(bag.records())) == sum(i.count for i in bag.topics.values())


def test_bag_without_storage_identifier_is_inferred_from_file_extensions(tmp_path):
    bag_path = sensor_bag(tmp_path / 'b', seconds=0.05)
    meta_path = bag_path / 'metadata.yaml'
    yaml = YAML(typ='safe')
    meta = yaml.load(meta_path.read_text())
    del meta['rosbag2_bagfile_information']['storage_identifier']
    with meta_path.open('w') as out:
        yaml.dump(meta, out)
    with Bag(bag_path) as bag:
        assert bag.storage == 'mcap'
        assert len(list(bag.records([EVENTS]))) == bag.topics[EVENTS].count > 0


def test_bag_errors_name_the_path(tmp_path):
    with pytest.raises(BagError, match="'.*nowhere' does not exist"):
        Bag(tmp_path / 'nowhere')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='has no metadata.yaml'):
        Bag(tmp_path / 'empty')
    (tmp_path / 'x.txt').write_text('x')
    with pytest.raises(BagError, match=r'neither a bag folder nor a \.mcap/\.db3 file'):
        Bag(tmp_path / 'x.txt')
    bad = tmp_path / 'bad'
    bad.mkdir()
    (bad / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9}\n')
    with pytest.raises(BagError, match='no storage_identifier'):
        Bag(bad)


def test_messages_are_deserialised_and_bad_bytes_name_the_topic(tmp_path):
    from eva_ros.bag.reader import Record

    bag_path = sensor_bag(tmp_path / 'b', seconds=0.05)
    with Bag(bag_path) as bag:
        (m,) = list(bag.messages([SCENARIO]))
        assert (m.topic, m.msgtype, m.timestamp, m.msg.data) == (
            SCENARIO, 'std_msgs/msg/String', T0, 'test')
        assert list(bag.messages([])) == [] and list(bag.messages(['/absent'])) == []
        assert bag.duration_ns == bag.end_ns - bag.start_ns + 1 > 0
        bad = Record(SCENARIO, 'std_msgs/msg/String', bag.topics[SCENARIO].qos, T0, b'\0\1')
        with pytest.raises(BagError, match=r"cannot read bag '.*b': bad std_msgs/msg/String "
                                           r'message on /eva/scenario'):
            bag.deserialize(bad)


def test_empty_storage_identifier_and_single_files(tmp_path):
    """Recordings of the ROS event camera tools leave storage_identifier empty."""
    for storage, suffix in (('mcap', '.mcap'), ('sqlite3', '.db3')):
        bag_path = sensor_bag(tmp_path / storage, seconds=0.05, storage=storage)
        meta_path = bag_path / 'metadata.yaml'
        yaml = YAML(typ='safe')
        meta = yaml.load(meta_path.read_text())
        meta['rosbag2_bagfile_information']['storage_identifier'] = ''
        with meta_path.open('w') as out:
            yaml.dump(meta, out)
        with Bag(bag_path) as bag:
            assert bag.storage == storage
            n = len(list(bag.records()))
        (single,) = bag_path.glob(f'*{suffix}')
        with Bag(single) as bag:
            assert bag.storage == storage and len(list(bag.records())) == n > 0


def test_metadata_that_is_not_rosbag2(tmp_path):
    (tmp_path / 'm').mkdir()
    (tmp_path / 'm' / 'metadata.yaml').write_text('not: a bag\n')
    with pytest.raises(BagError, match=r"cannot read bag '.*m': metadata.yaml is not rosbag2 "
                                       r"metadata \(KeyError: 'rosbag2_bagfile_information'\)"):
        Bag(tmp_path / 'm')


def test_select_topics_include_exclude_patterns():
    names = ['/a', '/vicon/ball', '/vicon/drone', '/b']
    assert select_topics(names) == names
    assert select_topics(names, ['/vicon/*']) == ['/vicon/ball', '/vicon/drone']
    assert select_topics(names, (), ['/vicon/*', '/b']) == ['/a']
    with pytest.raises(ConfigError, match=r"topics \['/typo'\] are not in the bag"):
        select_topics(names, ['/typo'])


def test_playback_qos_follows_recorded_offers():
    from ros_helpers import qos

    assert playback_qos([qos('best_effort', 5)]).reliability == 'best_effort'
    assert playback_qos([qos('best_effort', 5)]).depth == 5
    mixed = playback_qos([qos('best_effort'), qos('reliable')])
    assert mixed.reliability == 'reliable' and 'different QoS' in mixed.note
    assert playback_qos([]).reliability == 'reliable'





# -- corrupt storage: every failure is one BagError naming the bag and the message index ----
def test_an_error_inside_the_storage_is_a_bag_error_naming_the_message_index(tmp_path):
    # Message 200 (in the second of three chunks) made an unknown record 2^64 - 16 bytes
    # long: rosbags yields the first chunk's 128 messages, then its seek past the record
    # overflows (OverflowError, not a ReaderError).
    bag_path = chunked_bag(tmp_path / 'b')
    mcap = next(bag_path.glob('*.mcap'))
    first = [chunk_of(mcap, k) for k in range(301)].count(0)
    assert first == 128 and chunk_of(mcap, 200) == 1
    break_message(mcap, 200, 'overflow')
    with Bag(bag_path) as bag:
        got = []
        with pytest.raises(BagError, match=r"cannot read bag '.*b' at message index 128 "
                                           r'\(of 301\): OverflowError: '):
            for record in bag.records():
                got.append(record)
    assert len(got) == 128


@pytest.mark.parametrize('how', ['vanish', 'stamp'])
def test_a_read_that_loses_messages_is_an_error(tmp_path, how):
    # A message record turned into an unknown record, or its log time moved past the
    # end of its chunk: rosbags skips it without a word.
    bag_path = chunked_bag(tmp_path / 'b')
    break_message(next(bag_path.glob('*.mcap')), 200, how)
    with Bag(bag_path) as bag:
        with pytest.raises(BagError, match=r"cannot read bag '.*b': it holds 300 messages "
                                           r'where its index counts 301 \(/event_camera/events'
                                           r': 299 of 300\)'):
            for _ in bag.records():
                pass
        # a read of some topics, or from a later start, is not counted (it cannot be)
        assert len(list(bag.records([SCENARIO]))) == 1
        assert len(list(bag.records(start_ns=T0 + 1))) == 299


def test_a_record_stamped_outside_the_bag_is_an_error(tmp_path):
    # sqlite3 has no chunk times to filter by: the corrupt stamp comes out, last, and a
    # player would wait 30 years for it.
    import sqlite3

    bag_path = sensor_bag(tmp_path / 'b', seconds=0.05, storage='sqlite3')
    (db,) = bag_path.glob('*.db3')
    with sqlite3.connect(db) as con:
        con.execute('UPDATE messages SET timestamp = timestamp + 1000000000000000000 '
                    'WHERE id = 5')
    with Bag(bag_path) as bag:
        n = bag.message_count
        with pytest.raises(BagError, match=rf"cannot read bag '.*b' at message index {n - 1} "
                                           rf'\(of {n}\): its time 2700000000\d+ ns is outside '
                                           r'the bag \(1700000000000000000 to 17000000000\d+\)'):
            list(bag.records())


def test_metadata_that_is_not_utf8_is_a_bag_error(tmp_path):
    bag_path = sensor_bag(tmp_path / 'b', seconds=0.05)
    size = (bag_path / 'metadata.yaml').stat().st_size
    with (bag_path / 'metadata.yaml').open('ab') as out:
        out.write(b'# \xff\xfe\n')
    with pytest.raises(BagError, match=rf"cannot read bag '.*b': metadata.yaml is not UTF-8 "
                                       rf'text \(byte 0xff at offset {size + 2}\)'):
        Bag(bag_path)

