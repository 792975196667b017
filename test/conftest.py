"""Test session set-up: every session gets its own ROS domain, discovery on localhost."""

import os
import random

import pytest


def pytest_configure(config):
    # A distinct domain per test session isolates concurrent runs on one machine;
    # LOCALHOST keeps discovery on loopback.
    if 'EVA_TEST_DOMAIN' not in os.environ:
        os.environ['EVA_TEST_DOMAIN'] = str(random.SystemRandom().randrange(1, 230))
    os.environ['ROS_DOMAIN_ID'] = os.environ['EVA_TEST_DOMAIN']
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


@pytest.fixture
def rng():
    """A seeded numpy generator (tests use seeded randomness only)."""
    import numpy as np

    return np.random.default_rng(1234)


@pytest.fixture(scope='session')
def models(tmp_path_factory):
    """Tiny untrained EVS and Fusion checkpoints (``{'evs': path, 'fusion': path}``), the
    real networks' inputs and outputs at a fraction of their size: written once a session."""
    from ros_helpers import tiny_model

    folder = tmp_path_factory.mktemp('models')
    return {m: tiny_model(folder, m) for m in ('evs', 'fusion')}
