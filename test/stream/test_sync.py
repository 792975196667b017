"""Pairing windows with frames."""

import numpy as np
import pytest

from eva_ros.errors import ConfigError
from eva_ros.stream.sync import Synchronizer
from eva_ros.stream.windows import Window

MS = 1_000_000


def window(index, end_ms):
    """A 20 ms window whose ROS end is ``end_ms``."""
    return Window(
        index=index, t_start_us=index * 20_000, t_end_us=(index + 1) * 20_000,
        stamp_ns=end_ms * MS, frame=np.zeros((1, 80, 80), np.float32), n_events=0,
    )  # fmt: skip


def image(value):
    return np.full((3, 80, 80), value, np.float32)


def test_frame_inside_window_pairs_when_it_arrives():
    sync = Synchronizer()
    assert sync.push_window(window(0, 120)) == []  # [100, 120) ms: no frame yet
    pairs = sync.push_image(110 * MS, image(0.5))
    assert len(pairs) == 1
    assert pairs[0].window.index == 0 and pairs[0].image_stamp_ns == 110 * MS
    assert sync.stats.inside == 1


def test_frame_before_window_closes_pairs_at_once():
    sync = Synchronizer()
    sync.push_image(101 * MS, image(0.1))
    sync.push_image(119 * MS, image(0.9))  # both inside: the newest wins
    pairs = sync.push_window(window(0, 120))
    assert [p.image_stamp_ns for p in pairs] == [119 * MS]
    assert pairs[0].image[0, 0, 0] == pytest.approx(0.9)


def test_recent_frame_used_once_a_later_frame_shows_none_inside():
    sync = Synchronizer(max_image_age_ns=40 * MS)
    sync.push_image(90 * MS, image(0.2))  # 30 ms before the end: recent enough
    assert sync.push_window(window(0, 120)) == []  # a frame inside might still come
    pairs = sync.push_image(125 * MS, image(0.3))  # past the end: none inside will come
    assert [p.image_stamp_ns for p in pairs] == [90 * MS]
    assert sync.stats.recent == 1


def test_too_old_or_future_frames_not_used():
    sync = Synchronizer(max_image_age_ns=20 * MS, missing='zeros')
    sync.push_image(50 * MS, image(0.2))  # 70 ms old at the end
    sync.push_image(130 * MS, image(0.3))  # after the end: the future
    (pair,) = sync.push_window(window(0, 120))
    assert pair.image_stamp_ns is None and not pair.image.any()
    assert sync.stats.zeros == 1


def test_timeout_with_zeros_and_skip():
    for missing in ('zeros', 'skip'):
        sync = Synchronizer(max_wait_ns=30 * MS, missing=missing)
        sync.push_window(window(0, 120))
        assert sync.tick(149 * MS) == []
        pairs = sync.tick(150 * MS)
        if missing == 'zeros':
            assert len(pairs) == 1 and pairs[0].image.shape == (3, 80, 80)
        else:
            assert pairs == [] and sync.stats.skipped == 1
        assert sync.waiting == 0


def test_buffers_are_bounded():
    sync = Synchronizer(max_windows=4, max_frames=3)
    out = []
    for i in range(100):
        out += sync.push_window(window(i, 20 * (i + 1)))
    assert sync.waiting == 4
    assert [p.window.index for p in out] == list(range(96)) and sync.stats.forced == 96


def test_frames_beyond_the_bound_go_farthest_from_the_event_clock_first():
    """Ten frames ahead of the newest window, three kept: the three nearest its end
    (120 ms), seen in which frames the next windows get."""
    sync = Synchronizer(max_image_age_ns=20 * MS, max_frames=3)
    sync.push_window(window(0, 120))  # no frame: zeros
    for t in range(130, 180, 5):  # 130, 135, ..., 175 ms
        sync.push_image(t * MS, image(t / 1000))
    got = {}
    for k, end in ((1, 140), (2, 160), (3, 180)):
        got.update({p.window.index: p.image_stamp_ns for p in sync.push_window(window(k, end))})
    got.update({p.window.index: p.image_stamp_ns for p in sync.tick(1 << 62)})
    # kept: 130, 135, 140 ([120, 140) has 130 and 135; [140, 160) has 140; [160, 180) none,
    # 140 is 40 ms old); unbounded, window 3 would have had 175
    assert got == {1: 135 * MS, 2: 140 * MS, 3: None}



@pytest.mark.parametrize(('arrivals', 'kept'), [
    ((105, 125, 145, 165, 185), (145, 165, 185)),  # in stamp order: the oldest go
    ((185, 165, 145, 125, 105), (145, 125, 105)),  # reversed: still the first to arrive
])
def test_before_the_first_window_the_first_frames_to_arrive_go(arrivals, kept):
    """No event clock yet to judge frames by: beyond the bound, the first to arrive goes
    (seen in which windows then get a frame: the others get zeros)."""
    sync = Synchronizer(max_image_age_ns=10 * MS, max_frames=3)
    for t in arrivals:
        sync.push_image(t * MS, image(t / 1000))
    got = {}
    for k in range(5):  # [100, 120), [120, 140), ... [180, 200) ms
        pairs = sync.push_window(window(k, 120 + 20 * k))
        got.update({p.window.index: p.image_stamp_ns for p in pairs})
    got.update({p.window.index: p.image_stamp_ns for p in sync.tick(1 << 62)})
    assert got == {k: (105 + 20 * k) * MS if 105 + 20 * k in kept else None for k in range(5)}


def test_of_two_frames_equally_far_from_the_event_clock_the_older_goes():
    sync = Synchronizer(max_image_age_ns=40 * MS, max_frames=2)
    sync.push_image(115 * MS, image(0.1))
    got = {p.window.index: p.image_stamp_ns for p in sync.push_window(window(0, 120))}
    sync.push_image(140 * MS, image(0.2))  # 20 ms after the event clock (120 ms)...
    sync.push_image(100 * MS, image(0.3))  # ... and 20 ms before it: this one goes
    for k, end in ((1, 140), (2, 160)):
        got.update({p.window.index: p.image_stamp_ns for p in sync.push_window(window(k, end))})
    got.update({p.window.index: p.image_stamp_ns for p in sync.tick(1 << 62)})
    # [120, 140): nothing inside, 115 is recent; [140, 160): 140 inside (kept)
    assert got == {0: 115 * MS, 1: 115 * MS, 2: 140 * MS}

# -- frames stamped far from the event clock (a camera clock off, a glitch) --------------
HOUR = 3600 * 1000 * MS


def stream(sync, n, extra=None, window_first=False):
    """n windows of 20 ms ending at 1020, 1040, ... ms, each with its frame stamped 10 ms
    before its end; ``extra(k)`` gives more frame stamps (ns) pushed beside window k's.
    Returns {window index: stamp of the frame it got} (None: zeros)."""
    got = {}

    def take(pairs):
        for p in pairs:
            assert p.window.index not in got
            got[p.window.index] = p.image_stamp_ns

    for k in range(n):
        end = 1000 + 20 * (k + 1)
        if window_first:
            take(sync.push_window(window(k, end)))
        take(sync.push_image((end - 10) * MS, image(k)))
        for stamp in (extra(k) if extra else ()):
            take(sync.push_image(stamp, image(-1)))
        if not window_first:
            take(sync.push_window(window(k, end)))
    take(sync.tick(1 << 62))
    return got


def own_frames(n):
    return {k: (1000 + 20 * k + 10) * MS for k in range(n)}


@pytest.mark.parametrize('window_first', [False, True])
def test_frames_an_hour_ahead_are_refused_and_later_windows_get_their_own(window_first):
    """0.2 s of frames stamped one hour ahead, beside the good ones (the issue: every
    later window got a zero image, until a restart)."""
    sync = Synchronizer()

    def future(k):
        return [(1000 + 20 * k + 10) * MS + HOUR] if 10 <= k < 20 else []

    assert stream(sync, 40, future, window_first) == own_frames(40)
    assert sync.stats.frames_off_clock == 10 and sync.stats.frames_out_of_order == 0


def test_frames_an_hour_behind_are_refused_and_counted():
    sync = Synchronizer()

    def past(k):
        return [(1000 + 20 * k + 10) * MS - HOUR] if 10 <= k < 20 else []

    assert stream(sync, 40, past) == own_frames(40)
    assert sync.stats.frames_off_clock == 10


def test_frames_within_the_skew_but_ahead_do_not_push_out_the_good_ones():
    """Ten frames 0.5 s ahead (within the default 1 s skew, so kept for now): at the
    bound, they go before the frames near the windows (the oldest went before)."""
    sync = Synchronizer()

    def ahead(k):
        return [(1000 + 20 * k + 10) * MS + 500 * MS] if 10 <= k < 20 else []

    got = stream(sync, 40, ahead)
    assert got == own_frames(40)
    assert sync.stats.frames_off_clock == 0


def test_frames_an_hour_ahead_before_the_first_window_go_when_it_comes():
    """Before any window there is no event clock to judge a frame by: the first window
    sets it, and the frames then an hour off go (counted)."""
    sync = Synchronizer()
    for i in range(6):
        assert sync.push_image(HOUR + i * 20 * MS, image(-1)) == []
    assert stream(sync, 20) == own_frames(20)
    assert sync.stats.frames_off_clock == 6
    # the first good frame came after (and before the stamps of) the hour-ahead ones; the
    # later ones are judged against the frames kept
    assert sync.stats.frames_out_of_order == 1
    assert sync.clock_ns == 1400 * MS  # the newest window's end


def test_after_the_far_frames_go_out_of_order_is_judged_against_the_newest_kept():
    sync = Synchronizer()
    for t in (105 * MS, HOUR, 115 * MS):  # 115 after the hour-ahead one: out of order
        sync.push_image(t, image(0.1))
    assert sync.stats.frames_out_of_order == 1
    (pair,) = sync.push_window(window(0, 120))  # the hour-ahead frame goes
    assert pair.image_stamp_ns == 115 * MS and sync.stats.frames_off_clock == 1
    sync.push_image(110 * MS, image(0.2))  # before 115, the newest kept: out of order
    sync.push_image(125 * MS, image(0.3))  # after it: in order
    assert sync.stats.frames_out_of_order == 2

def test_a_frame_exactly_max_skew_from_the_event_clock_is_kept():
    """'More than max_skew_ns' from the clock is refused: at the limit it is kept, both
    when the clock is set and for the frames that came before the first window."""
    skew = 100 * MS
    sync = Synchronizer(max_skew_ns=skew)
    for t in (120 * MS - skew, 120 * MS + skew, 120 * MS + skew + 1):  # before any window
        sync.push_image(t, image(0.1))
    sync.push_window(window(0, 120))
    assert sync.stats.frames_off_clock == 1  # + skew + 1 ns went
    for t in (120 * MS - skew, 120 * MS + skew, 120 * MS - skew - 1):  # clock 120 ms
        sync.push_image(t, image(0.1))
    assert sync.stats.frames_off_clock == 2  # - skew - 1 ns went


def test_the_event_clock_is_the_latest_window_end_seen():
    sync = Synchronizer()
    sync.push_window(window(0, 120))
    sync.push_window(window(1, 110))  # a window ending earlier (a stamp estimate moved)
    assert sync.clock_ns == 120 * MS

def test_the_skew_is_a_parameter():
    sync = Synchronizer(max_skew_ns=100 * MS)

    def ahead(k):
        return [(1000 + 20 * k + 10) * MS + 200 * MS] if 10 <= k < 12 else []

    assert stream(sync, 20, ahead) == own_frames(20)
    assert sync.stats.frames_off_clock == 2
    with pytest.raises(ConfigError, match='max_skew_ns 10000000 must be at least '
                                          'max_image_age_ns 40000000'):
        Synchronizer(max_image_age_ns=40 * MS, max_skew_ns=10 * MS)


def test_reset_forgets_the_event_clock():
    """A restart (time went back 5 s): the frames of the new pass are on the new clock."""
    sync = Synchronizer()
    assert stream(sync, 10) == own_frames(10)
    sync.reset()
    assert sync.clock_ns is None
    got = {}
    for k in range(5):  # 5 s earlier than the windows before the reset... and no refusal
        end = 1000 + 20 * (k + 1) - 5000
        sync.push_image((end - 10) * MS, image(k))
        got.update({p.window.index: p.image_stamp_ns for p in sync.push_window(window(k, end))})
    assert got == {k: (1000 + 20 * k + 10 - 5000) * MS for k in range(5)}
    assert sync.stats.frames_off_clock == 0


def test_out_of_order_frames_kept_sorted():
    sync = Synchronizer()
    sync.push_image(115 * MS, image(0.5))
    sync.push_image(105 * MS, image(0.1))
    assert sync.stats.frames_out_of_order == 1
    sync.push_image(110 * MS, image(0.3))  # still before the newest stamp (115): late too
    assert sync.stats.frames_out_of_order == 2 and sync.stats.frames == 3
    (pair,) = sync.push_window(window(0, 120))
    assert pair.image_stamp_ns == 115 * MS
    # judged against the newest stamp so far, not the last pushed; a repeat is not late
    sync = Synchronizer()
    for t in (105, 115, 110, 115, 118):
        sync.push_image(t * MS, image(t / 1000))
    assert sync.stats.frames_out_of_order == 1  # 110 only


def test_a_frame_at_the_window_start_is_inside_one_at_its_end_is_not():
    """A window covers [end - 20 ms, end): a frame stamped at its start is inside it (and
    preferred to an earlier recent one); one at its end belongs to the next."""
    sync = Synchronizer(max_image_age_ns=40 * MS)
    sync.push_image(90 * MS, image(0.1))
    sync.push_image(100 * MS, image(0.2))  # the start of [100, 120)
    sync.push_image(120 * MS, image(0.3))  # the end of [100, 120): the start of the next
    (pair,) = sync.push_window(window(0, 120))
    assert pair.image_stamp_ns == 100 * MS and sync.stats.inside == 1
    (pair,) = sync.push_window(window(1, 140))
    assert pair.image_stamp_ns == 120 * MS and sync.stats.inside == 2


def test_a_frame_at_the_window_end_decides_it_at_once():
    """Frames come in stamp order: once one at (or past) a window's end is there, none
    inside it can follow, so the window is decided without waiting."""
    sync = Synchronizer(max_image_age_ns=40 * MS)
    sync.push_image(90 * MS, image(0.1))
    assert sync.push_window(window(0, 120)) == []  # a frame inside might still come
    (pair,) = sync.push_image(120 * MS, image(0.2))
    assert pair.window.index == 0 and pair.image_stamp_ns == 90 * MS


def test_a_frame_exactly_max_image_age_old_is_still_used():
    sync = Synchronizer(max_image_age_ns=40 * MS)
    sync.push_image(80 * MS, image(0.1))  # 40 ms before the end of [100, 120)
    (pair,) = sync.push_window(window(0, 120)) + sync.tick(1 << 62)
    assert pair.image_stamp_ns == 80 * MS and sync.stats.recent == 1
    sync = Synchronizer(max_image_age_ns=40 * MS - 1)
    sync.push_image(80 * MS, image(0.1))
    (pair,) = sync.push_window(window(0, 120)) + sync.tick(1 << 62)
    assert pair.image_stamp_ns is None and sync.stats.zeros == 1


def test_the_zero_image_cannot_be_written_through_a_pair():
    """All 'zeros' pairs share one array: a consumer writing into one must not give the
    next window a non-zero 'zero' image."""
    sync = Synchronizer(missing='zeros')
    (pair,) = sync.push_window(window(0, 120)) + sync.tick(1 << 62)
    assert pair.image_stamp_ns is None and not pair.image.any()
    with pytest.raises(ValueError, match='read-only'):
        pair.image[0, 0, 0] = 1.0


def test_config_errors():
    with pytest.raises(ConfigError, match="missing image policy 'drop' is not one of"):
        Synchronizer(missing='drop')
    with pytest.raises(ConfigError, match='max_image_age_ns -1 and max_wait_ns'):
        Synchronizer(max_image_age_ns=-1)
    with pytest.raises(ConfigError, match='max_image_age_ns 40000000 and max_wait_ns -1 must be'):
        Synchronizer(max_wait_ns=-1)
    with pytest.raises(ConfigError, match='buffer sizes 0, 8 must be >= 1'):
        Synchronizer(max_windows=0)
    with pytest.raises(ConfigError, match='buffer sizes 16, 0 must be >= 1'):
        Synchronizer(max_frames=0)
    # the bounds themselves are fine: no wait, one window, one frame
    sync = Synchronizer(max_image_age_ns=0, max_wait_ns=0, max_windows=1, max_frames=1)
    assert sync.push_window(window(0, 120)) == [] and len(sync.tick(120 * MS)) == 1
    assert Synchronizer(max_image_age_ns=50 * MS, max_skew_ns=50 * MS).max_skew_ns == 50 * MS
