"""tools/throw_distribution.py: its statistics on hand-made inputs with worked answers."""

import math

import numpy as np
import pytest
from script_helpers import loaded_script


@pytest.fixture(scope='module')
def tool():
    with loaded_script('tools/throw_distribution.py') as module:
        yield module


def test_summary_interpolates_between_order_statistics(tool):
    # 5 values: the q-quantile sits at rank q (n - 1) = 4q; 5 % -> rank 0.2 -> 1 + 0.2 * 1.
    s = tool.Summary.of([5.0, 1.0, 4.0, 2.0, 3.0, math.nan])  # order and NaN do not matter
    assert (s.lo, s.p5, s.median, s.p95, s.hi) == pytest.approx((1.0, 1.2, 3.0, 4.8, 5.0))
    s = tool.Summary.of(np.arange(101.0))  # 0..100: each percentile is its own value
    assert (s.p5, s.median, s.p95) == pytest.approx((5.0, 50.0, 95.0))
    assert all(math.isnan(v) for v in (tool.Summary.of([]).lo, tool.Summary.of([math.nan]).hi))


def test_outside_keeps_the_bounds_inside(tool):
    mask = tool.outside([-1.0, 0.0, 0.5, 1.0, 2.0], 0.0, 1.0)
    assert mask.tolist() == [True, False, False, False, True]
    assert tool.share(mask) == pytest.approx(0.4)
    assert math.isnan(tool.share([]))


def test_leaves_band_counts_each_side_and_skips_unknown_trajectories(tool):
    # band -0.75..1.5: the first dips below, the second rises above, the third stays
    # inside; the fourth has no known extent and is not counted.
    below, above, either = tool.leaves_band([-1.0, -0.5, -0.75, math.nan],
                                            [1.0, 2.0, 1.5, 0.0], (-0.75, 1.5))
    assert (below, above, either) == pytest.approx((1 / 3, 1 / 3, 2 / 3))
    assert all(math.isnan(v) for v in tool.leaves_band([], [], (-0.75, 1.5)))


def _straight_in(n: int, y: float = 0.1) -> np.ndarray:
    """A ball coming straight at the drone along -x, 10 mm per sample from x = 2 m."""
    x = (2000 - 10 * np.arange(n)) / 1000
    return np.stack([x, np.full(n, y), np.zeros(n)], axis=1)


def test_reference_cut_ends_at_the_first_pose_within_0_3_m(tool):
    # x = 0.30 at sample 170 is not closer than 0.3 m; sample 171 (x = 0.29) is, so the
    # poses end there, the closest one is that last one, and 45 up to it start at 127.
    assert tool.reference_cut(_straight_in(251)) == (171, 127)


def test_reference_cut_without_a_pose_within_0_3_m_takes_the_closest_of_all(tool):
    # down to x = 0.50 (sample 150): never within 0.3 m, closest at the end
    assert tool.reference_cut(_straight_in(151)) == (150, 106)


def test_reference_cut_refuses_a_throw_closest_at_its_start(tool):
    rel = np.stack([np.full(60, 0.5), 0.01 * np.arange(60), np.zeros(60)], axis=1)
    with pytest.raises(ValueError, match='1 poses up to the collision, 45 needed'):
        tool.reference_cut(rel)


def test_visible_share_counts_the_masked_windows(tool):
    visible = np.array([True, False, True, True])
    assert tool.visible_share(visible, np.array([True, True, False, True])) == \
        pytest.approx((2 / 3, 3))
    share, n = tool.visible_share(visible, np.zeros(4, bool))
    assert math.isnan(share) and n == 0


def test_window_midpoints_end_at_the_collision_and_start_after_the_first_instant(tool):
    assert tool.window_midpoints(0.0, 0.1, 0.02) == pytest.approx([0.09, 0.07, 0.05, 0.03, 0.01])
    # a window would start at 0.0, before 0.005: four are left
    assert tool.window_midpoints(0.005, 0.1, 0.02) == pytest.approx([0.09, 0.07, 0.05, 0.03])
    assert tool.window_midpoints(0.1, 0.1, 0.02).size == 0


def test_the_abcd_twin_needs_the_recording_s_room(tool):
    """Drawn again with the wrong room (index mod rooms), a scenario is not the recorded
    one, and no twin is made; with the right one it is, aimed at the sheet."""
    from eva_ros.sim.scenario import SimConfig, recording_seed, room_seed, sample_scenario

    config = SimConfig(rooms=2, rgb=False)
    scenario = sample_scenario(recording_seed(0, 3), 'inside', config, room_seed(0, 1))
    assert tool.abcd_twin(scenario, 0, 2) is None  # room 0
    twin = tool.abcd_twin(scenario, 0, 3)  # room 1, as drawn
    assert twin is not None
    # an inside throw of the twin stays inside the central square (0.3 m)
    assert abs(twin.collision_y) <= 0.3 and abs(twin.collision_z) <= 0.3
    views = twin.views
    assert views.ttc.size == views.visible.size > 0
    assert views.ttc == pytest.approx(0.02 * np.arange(views.ttc.size))


def test_a_folder_without_bags_is_a_one_line_user_error(tool, tmp_path, capsys):
    from eva_ros.errors import USER_ERROR, BagError

    with pytest.raises(BagError, match='no throw_\\* bag folders under'):
        tool.read_throws(tmp_path, print)
    assert tool.main(['--sim', str(tmp_path), '--cache', str(tmp_path)]) == USER_ERROR
    err = capsys.readouterr().err
    assert err.startswith('throw_distribution: no throw_* bag folders') and err.count('\n') == 1
