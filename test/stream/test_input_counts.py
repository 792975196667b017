"""EventInput's counts on impossible sequence numbers and fields (issue 14, defect 8).

Each message lands in one counter, the right one: a seq jump no gap explains is a
restart (not billions of lost packets), a size no sensor has is bad geometry (not
decoded), seq going back is a restart the log and the counts say, and a packet that
could not be read is a bad packet, not also a lost one.
"""

import pytest
from test_input import make_events, make_input, packets, push

from eva_ros.stream.input import MAX_SEQ_GAP

U32_MAX = 2**32 - 1


@pytest.fixture
def log():
    return []


@pytest.fixture
def pkts(rng):
    """60 packets of 1 ms, seq 0..59."""
    return packets(make_events(rng, 0, 60_000, 6000))


def n_events(windows):
    return sum(w.n_events for w in windows)


def test_a_huge_seq_jump_is_a_restart_not_lost_packets(pkts, log):
    inp = make_input(log)
    push(inp, pkts[:10])
    jumped = [(s, q + 2**31, p) for s, q, p in pkts[10:]]
    push(inp, jumped)
    assert inp.stats.lost_packets == 0
    assert inp.stats.restarts == 1
    assert inp.stats.last_restart_reason == (
        f'seq jumped from 9 to {10 + 2**31} (more than max_seq_gap {MAX_SEQ_GAP} packets ahead)')
    assert log == [f'/cam/events: stream restarted: {inp.stats.last_restart_reason}']
    assert inp.stats.packets == len(pkts)  # the jumped packet starts the new stream
    assert inp.stats.bad_packets == 0


def test_a_seq_jump_to_near_2_64_is_one_restart(pkts, log):
    inp = make_input(log)
    push(inp, pkts[:10])
    push(inp, [(s, 2**64 - 60 + q, p) for s, q, p in pkts[10:]])
    assert (inp.stats.lost_packets, inp.stats.restarts) == (0, 1)
    assert len(log) == 1 and 'seq jumped from 9 to 18446744073709551566' in log[0]


def test_a_gap_up_to_max_seq_gap_is_lost_packets_beyond_a_restart(pkts, log):
    inp = make_input(log, max_seq_gap=20)
    push(inp, pkts[:10])
    push(inp, [(s, q + 20, p) for s, q, p in pkts[10:11]])  # seq 9 -> 30: 20 missing
    assert (inp.stats.lost_packets, inp.stats.restarts) == (20, 0)
    assert log[-1] == '/cam/events: 20 packets lost before seq 30'
    push(inp, [(s, q + 41, p) for s, q, p in pkts[11:12]])  # seq 30 -> 52: 21 missing
    assert (inp.stats.lost_packets, inp.stats.restarts) == (20, 1)
    assert 'seq jumped from 30 to 52 (more than max_seq_gap 20 packets ahead)' in log[-1]


@pytest.mark.parametrize('width, height', [(320, U32_MAX), (U32_MAX, 320), (U32_MAX, U32_MAX)])
def test_an_impossible_size_is_bad_geometry_and_not_decoded(pkts, log, width, height):
    inp = make_input(log)
    windows = push(inp, pkts[:20])
    stamp, seq, payload = pkts[20]
    windows += inp.push_packet(stamp, seq, width, height, 'evt3', 0, False, payload)
    windows += push(inp, pkts[21:]) + inp.flush()
    assert inp.stats.bad_geometry == 1 and inp.stats.bad_packets == 1
    assert inp.stats.packets == len(pkts) - 1
    assert inp.stats.lost_packets == 0  # dropped, so not also lost
    assert inp.stats.restarts == 0 and inp.stats.geometry_changes == 0
    assert (inp.decoder.width, inp.decoder.height) == (320, 320)
    assert log == [f'/cam/events: dropped packet: seq 20: sensor size {width}x{height} is '
                   'out of 1..2048']
    # Not decoded: the windows are those of a run in which that packet never came.
    other = make_input([])
    without = push(other, pkts[:20] + pkts[21:]) + other.flush()
    assert other.stats.lost_packets == 1
    assert [w.index for w in windows] == [w.index for w in without]
    assert n_events(windows) == n_events(without)


def test_an_impossible_first_packet_starts_no_stream(pkts, log):
    inp = make_input(log)
    stamp, seq, payload = pkts[0]
    assert inp.push_packet(stamp, seq, 320, U32_MAX, 'evt3', 0, False, payload) == []
    assert inp.stats.bad_geometry == 1 and inp.stats.packets == 0
    assert inp.decoder.encoding is None and inp.builder is None


def test_a_corrupt_packet_s_seq_is_not_trusted(pkts, log):
    # Impossible fields and a wild seq: one bad packet, no restart, no packet lost.
    inp = make_input(log)
    push(inp, pkts[:20])
    stamp, _, payload = pkts[20]
    inp.push_packet(stamp, 2**63 + 7, U32_MAX, 320, 'evt3', 0, False, payload)
    inp.push_packet(stamp, 2**63 + 8, 320, 320, 'evt\xff', 0, False, payload)
    push(inp, pkts[22:])
    assert (inp.stats.bad_geometry, inp.stats.unknown_encoding) == (1, 1)
    assert inp.stats.restarts == 0 and inp.stats.lost_packets == 0
    assert inp.stats.packets == len(pkts) - 2


def test_seq_back_beyond_the_reorder_window_restarts_and_says_so(rng, log):
    pkts = packets(make_events(rng, 0, 300_000, 30_000))
    inp = make_input(log)
    push(inp, pkts[:250])
    # The driver restarted: seq from 3 again, stamps going on.
    push(inp, [(s + 250_000_000, q - 247, p) for s, q, p in pkts[250:]])
    assert inp.stats.restarts == 1 and inp.stats.out_of_order == 0
    assert inp.stats.last_restart_reason == 'seq went back from 249 to 3'
    assert log == ['/cam/events: stream restarted: seq went back from 249 to 3']
    assert inp.stats.packets == len(pkts) and inp.stats.lost_packets == 0


def test_seq_back_inside_the_reorder_window_with_a_later_stamp_restarts(pkts, log):
    # A driver restarted after 25 packets: seq 0 again, its stamps later than any
    # before. A late packet has an earlier stamp; this is a new publisher, not 25
    # packets to drop as late.
    inp = make_input(log)
    push(inp, pkts[:25])
    push(inp, [(s + 25_000_000, q - 25, p) for s, q, p in pkts[25:]])
    assert inp.stats.out_of_order == 0 and inp.stats.restarts == 1
    assert inp.stats.last_restart_reason == 'seq went back from 24 to 0 with a later stamp'
    assert log == [f'/cam/events: stream restarted: {inp.stats.last_restart_reason}']
    assert inp.stats.packets == len(pkts)


def test_seq_back_inside_the_reorder_window_with_a_far_older_stamp_restarts(pkts, log):
    # A 25-packet bag replayed in a loop: seq and stamps start again.
    inp = make_input(log)
    push(inp, pkts[:25])
    push(inp, [(s - 5_000_000_000, q, p) for s, q, p in pkts[:25]])
    assert inp.stats.out_of_order == 0 and inp.stats.restarts == 1
    assert inp.stats.last_restart_reason == (
        'seq went back from 24 to 0 and the stamp by 5.024 s')
    assert inp.stats.packets == 50


def test_late_and_duplicate_packets_are_still_out_of_order(pkts, log):
    inp = make_input(log)
    order = pkts[:5] + [pkts[6], pkts[5]] + pkts[7:10] + [pkts[9]] + pkts[10:]
    push(inp, order)
    assert inp.stats.out_of_order == 2 and inp.stats.restarts == 0
    assert inp.stats.lost_packets == 1  # seq 5, when 6 came first


def test_an_unreadable_packet_is_bad_not_also_lost(pkts, log):
    inp = make_input(log)
    push(inp, pkts[:10])
    inp.drop_unreadable('EventPacket: truncated (40 bytes, field at 36 needs 8)')
    push(inp, pkts[11:])
    assert inp.stats.unreadable == 1 and inp.stats.bad_packets == 1
    assert inp.stats.lost_packets == 0
    assert inp.stats.packets == len(pkts) - 1
    assert log == ['/cam/events: dropped unreadable packet: EventPacket: truncated '
                   '(40 bytes, field at 36 needs 8)']


def test_unreadable_packets_inside_a_gap_are_not_lost_the_others_are(pkts, log):
    inp = make_input(log)
    push(inp, pkts[:10])
    inp.drop_unreadable('garbage')
    push(inp, pkts[13:])  # seq 10, 11, 12 missing: one of them was the unreadable one
    assert (inp.stats.unreadable, inp.stats.lost_packets) == (1, 2)
    assert '2 packets lost before seq 13' in log[-1]
    # An unreadable message with no gap after it (not one of the stream's) is bad only.
    inp.drop_unreadable('garbage')
    inp.drop_unreadable('garbage')
    extra = [(s + 100_000_000, q + 60, p) for s, q, p in pkts[:1]]
    push(inp, extra)
    assert (inp.stats.unreadable, inp.stats.lost_packets) == (3, 2)


def test_an_unreadable_packet_stays_out_of_its_gap_past_a_late_one(pkts, log):
    inp = make_input(log)
    push(inp, pkts[:10])
    inp.drop_unreadable('garbage')  # seq 10, unreadable
    push(inp, [pkts[8]] + pkts[11:])  # a duplicate of seq 8, then seq 11 on
    assert (inp.stats.unreadable, inp.stats.out_of_order, inp.stats.lost_packets) == (1, 1, 0)


def test_an_unreadable_message_before_the_stream_excuses_no_later_gap(pkts, log):
    inp = make_input(log)
    inp.drop_unreadable('garbage')
    push(inp, pkts[:10] + pkts[11:])  # seq 10 lost
    assert (inp.stats.unreadable, inp.stats.lost_packets) == (1, 1)


def test_a_packet_that_fails_to_decode_is_counted_once(pkts, log):
    inp = make_input(log)
    push(inp, pkts[:10])

    def broken(*args, **kwargs):
        raise ValueError('kernel failed')

    inp.builder.push_evt3 = broken
    push(inp, pkts[10:11])
    assert inp.stats.internal_errors == 1 and inp.stats.packets == 10
    assert 'seq 10: ValueError: kernel failed' in log[-1]


def test_max_seq_gap_validated():
    from eva_ros.errors import ConfigError
    from eva_ros.stream.input import InputParams

    with pytest.raises(ConfigError, match='max_seq_gap 0 must be >= 1'):
        InputParams(max_seq_gap=0)

