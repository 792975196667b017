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


def correlated(rng, n, stated_rho, true_rho):
    """n windows stating unit SDs of y and z with correlation ``stated_rho``, whose errors
    have unit SDs and correlation ``true_rho``."""
    c_true = np.array([[1.0, true_rho], [true_rho, 1.0]])
    err = np.zeros((n, 3))
    err[:, :2] = rng.multivariate_normal([0.0, 0.0], c_true, n)
    err[:, 2] = rng.normal(0.0, 1.0, n)
    cov = np.tile(np.array([[1.0, stated_rho], [stated_rho, 1.0]]), (n, 1, 1))
    return err, cov, np.ones(n)


def test_the_correlation_factor_undoes_a_correlation_the_errors_do_not_have(tool, rng):
    err, cov, std = correlated(rng, 20_000, 0.9, 0.0)
    # the stated thin ellipse holds too few of the round errors; with c = 0, 68 %
    assert tool.shares(err, cov, std, (1, 1, 1))['yz_68'] < 0.55
    c = tool.fit_correlation(err, cov, std, (1.0, 1.0, 1.0))
    assert c <= 0.1
    assert tool.shares(err, cov, std, (1, 1, 1), c)['yz_68'] == pytest.approx(0.683, abs=0.02)
    # errors correlated as stated: keep the filter's correlation (about, in steps of 0.05)
    err, cov, std = correlated(rng, 20_000, 0.6, 0.6)
    assert tool.fit_correlation(err, cov, std, (1.0, 1.0, 1.0)) >= 0.85
