"""tools/fit_refine_radius.py: the robust fit and the radius errors on made-up clouds."""

import numpy as np
import pytest
from script_helpers import loaded_script


@pytest.fixture(scope='module')
def tool():
    with loaded_script('tools/fit_refine_radius.py') as module:
        yield module


def test_the_fit_finds_the_line_through_outliers(tool, rng):
    q = rng.uniform(0.5, 1.0, 2000)
    ratio = 1.4 + 0.7 * (1.0 - q) + rng.normal(0.0, 0.02, q.size)
    ratio[:200] -= rng.uniform(0.2, 0.5, 200)  # a tenth far low (a cloud cut, a hand)
    a, b = tool.fit_lad(q, ratio)
    assert (a, b) == pytest.approx((1.4, 0.7), abs=0.02)
    ls = np.polyfit(1.0 - q, ratio, 1)  # least squares is pulled down by them
    assert ls[1] < 1.37


def test_radius_errors_of_the_rule(tool):
    # true radius 10; across 10 / 1.6 with roundness 0.6 (along 10 / 0.96); ring: SD 10/sqrt(2)
    spreads = np.array([[10.0, 10.0 / 1.6, 10.0 / 1.6 / 0.6],
                        [10.0, 10.0 / np.sqrt(2.0), 10.0 / np.sqrt(2.0)]])
    exact = tool.radius_errors(spreads, np.sqrt(2.0), (1.6 - np.sqrt(2.0)) / 0.4)
    np.testing.assert_allclose(exact, [0.0, 0.0], atol=1e-12)
    constant = tool.radius_errors(spreads, 1.6, 0.0)
    np.testing.assert_allclose(constant, [0.0, 1.6 / np.sqrt(2.0) - 1.0])


def test_the_circle_plot_bins_by_distance_from_the_border(tool, rng, tmp_path):
    # made-up windows: true radius 10, the circle 5 % large, the cloud's centre worse
    # near the border; every bin with >= 5 windows drawn
    n = 300
    border = rng.uniform(0.0, 8.0, n)
    circles = np.stack([np.full(n, 10.0), np.full(n, 10.5), border,
                        np.where(border < 1.5, 8.0, 1.0), np.full(n, 0.5),
                        np.full(n, 10.2)], axis=1)
    path = tmp_path / 'circle.png'
    tool.plot_circle(circles, 'made-up', str(path))
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
