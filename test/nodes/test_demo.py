"""``eva_ros demo`` end to end, as ``make demo`` runs it: the replayer and the predictor as
two processes over real DDS, a bundled bag, the default model, the summary scored against
the bag's poses."""

from __future__ import annotations

import os
import subprocess

from ros_helpers import PY, ROOT


def run_demo(*args: str) -> subprocess.CompletedProcess:
    # the session's own domain (conftest.py), not a random one: concurrent runs never mix
    env = dict(os.environ, EVA_DEMO_DOMAIN=os.environ['ROS_DOMAIN_ID'])
    return subprocess.run([PY, '-m', 'eva_ros.cli', 'demo', *args, '--timeout', '90'],
                          capture_output=True, text=True, timeout=150, cwd=ROOT, env=env)


def test_the_demo_of_the_default_model_on_a_bundled_bag():
    out = run_demo('bags/throw_000')
    assert out.returncode == 0, out.stdout + out.stderr
    text = out.stdout
    # the default predictor is the tracker: each prediction with its SDs, the windows
    # without one accounted for, the flight scored from the release on
    assert 'sd y mm sd z mm  sd ms' in text
    assert 'while the tracker had a free-flying track (' in text
    assert 'model evs-detect-50Hz+tracker' in text
    assert 'errors while the ball flies (from the release on' in text
    (row,) = [line.split() for line in text.splitlines() if line.strip().startswith('all ')]
    assert int(row[1]) >= 8  # of the 18 windows of the flight (13 when nothing is dropped)
    assert 'the truth within one of its predicted SDs' in text
    # the frames are JPEG on the compressed transport: counted here (34, best effort),
    # read by no one
    images = int(text.split(' event packets, ')[1].split(' images')[0])
    assert 20 <= images <= 34, text


def test_the_demo_of_an_rgb_model_reads_the_bags_compressed_frames():
    # at half rate: on a CPU without fast int8 (fusion-int8 ~10 ms a window) the predictor
    # falls behind a real-time replay, drops windows and its image queue's frames; this
    # test is about reading and pairing the compressed frames, not the machine's speed
    out = run_demo('bags/throw_001', '--model', 'fusion-int8', '--rate', '0.5')
    assert out.returncode == 0, out.stdout + out.stderr
    text = out.stdout
    assert 'one per 20 ms window' in text and 'sd y mm' not in text
    # every window paired with a camera frame: none missing but the first
    missing = int(text.split('missing images ')[1].split(';')[0])
    assert missing <= 2, text
