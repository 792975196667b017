"""tools/calibrate_tracker.py: the fit and the shares on made-up errors with known spread."""

import numpy as np
import pytest
from script_helpers import loaded_script


@pytest.fixture(scope='module')
def tool():
    with loaded_script('tools/calibrate_tracker.py') as module:
        yield module


def made_up(rng, n, stated, true):
    """n windows whose stated SDs are ``stated`` (y, z, TTC) and whose errors have SDs
    ``true``; each group of 10 windows one 'recording'."""
    err = rng.normal(0.0, 1.0, (n, 3)) * np.asarray(true)
    cov = np.zeros((n, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = stated[0] ** 2, stated[1] ** 2
    std = np.full(n, stated[2])
    return err, cov, std, np.arange(n) // 10


def test_the_fitted_factor_is_the_ratio_of_true_to_stated_spread(tool, rng):
    err, cov, std, _ = made_up(rng, 20_000, (0.1, 0.2, 0.05), (0.2, 0.1, 0.05))
    # |N(0, 1)| has its 68.27 % quantile at 1: the factor is true SD / stated SD
    assert tool.fit_scale(err, cov, std) == pytest.approx((2.0, 0.5, 1.0), rel=0.03)
    s = tool.shares(err, cov, std, (1.0, 1.0, 1.0))
    # stated too small for y (1 sigma holds 38 %), too large for z (95 %), right for TTC
    assert (s['y_1sd'], s['z_1sd'], s['ttc_1sd']) == pytest.approx((0.383, 0.954, 0.683),
                                                                    abs=0.015)
    s = tool.shares(err, cov, std, tool.fit_scale(err, cov, std))
    assert (s['y_1sd'], s['z_1sd'], s['ttc_1sd']) == pytest.approx((0.683,) * 3, abs=0.002)
    assert s['yz_68'] == pytest.approx(0.683, abs=0.015)  # independent y, z: a 2-D Gaussian


def test_bootstrap_over_recordings_shrinks_with_more_of_them(tool, rng):
    few = made_up(rng, 300, (1, 1, 1), (1, 1, 1))  # 30 recordings
    many = made_up(rng, 3000, (1, 1, 1), (1, 1, 1))  # 300
    sd_few = tool.bootstrap_sd(*few, (1, 1, 1), draws=200)
    sd_many = tool.bootstrap_sd(*many, (1, 1, 1), draws=200)
    # a share of 300 windows (p = 0.68) has an SD of ~2.7 points; 3000: ~0.85
    assert 0.015 < sd_few['y_1sd'] < 0.045 and 0.004 < sd_many['y_1sd'] < 0.014
