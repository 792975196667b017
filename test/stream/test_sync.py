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
    assert len(out) == 96 and sync.stats.forced == 96
    for i in range(50):
        sync.push_image(10_000 * MS + i, image(0))
    assert len(sync._stamps) == 3


def test_out_of_order_frames_kept_sorted():
    sync = Synchronizer()
    sync.push_image(115 * MS, image(0.5))
    sync.push_image(105 * MS, image(0.1))
    assert sync.stats.frames_out_of_order == 1
    (pair,) = sync.push_window(window(0, 120))
    assert pair.image_stamp_ns == 115 * MS


def test_config_errors():
    with pytest.raises(ConfigError, match="missing image policy 'drop' is not one of"):
        Synchronizer(missing='drop')
    with pytest.raises(ConfigError, match='max_image_age_ns -1 and max_wait_ns'):
        Synchronizer(max_image_age_ns=-1)
    with pytest.raises(ConfigError, match='buffer sizes 0, 8 must be >= 1'):
        Synchronizer(max_windows=0)
