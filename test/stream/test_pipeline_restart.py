"""A stream that starts again (a looping bag, a restarted camera), through EventInput's
outputs: after the restart each window is on the new pass's T0 + k * 20 ms grid, is
paired with its own frame again, and its stacked frames hold nothing of the pass
before (no ROS)."""

from __future__ import annotations

import numpy as np
import pytest
from ros_helpers import evt3_packets

from eva_ros.stream.input import EventInput, InputParams
from eva_ros.stream.windows import EventTensorConfig

T0 = 1_700_000_000 * 10**9
MS = 1_000_000
PASS_S = 0.3  # 15 windows of 20 ms
W, H = 16, 12  # the camera frames' size (converted to 80 x 80)


def one_pass(t0_ns: int, seq0: int = 0, seed: int = 0):
    """(kind, stamp ns, fields) of PASS_S s of a recording whose sensor time starts at
    0: EVT3 packets stamped t0 + sensor time of their first event, and rgb8 frames at
    50 fps stamped t0 + 10 ms + k * 20 ms (mid-window), value k + 1 (never 0), in stamp
    order."""
    msgs = [('packet', stamp, (seq0 + seq, payload))
            for stamp, seq, payload, _ in evt3_packets(PASS_S, 2e5, t0_ns, seed)]
    msgs += [('image', t0_ns + 10 * MS + k * 20 * MS, np.full(W * H * 3, k + 1, np.uint8))
             for k in range(round(PASS_S * 50))]
    msgs.sort(key=lambda m: m[1])
    return msgs


def feed(inp: EventInput, msgs) -> list:
    out = []
    for kind, stamp, fields in msgs:
        if kind == 'packet':
            seq, payload = fields
            out += inp.push_packet(stamp, seq, 320, 320, 'evt3', 0, False, payload)
        else:
            out += inp.push_image(stamp, 'rgb8', W, H, W * 3, False, fields.tobytes())
    return out


# How the second pass follows the first: its T0, the seq of its first packet.
LOOPS = {
    # a bag played again with its recorded stamps: stamps 5 s back, seq from 0 again
    'bag loop': (T0 - 5000 * MS, 0),
    # stamps 5 s back, seq going on (a publisher that numbers on)
    'stamps back, seq on': (T0 - 5000 * MS, 300),
    # a replayer that re-stamps: stamps go on, sensor time back to 0, seq going on
    'sensor time back': (T0 + round(PASS_S * 1000) * MS + 40 * MS, 300),
}


@pytest.mark.parametrize('loop', list(LOOPS))
def test_after_a_restart_windows_are_on_the_new_grid_and_paired_with_their_frames(loop):
    """The issue: without the Synchronizer reset on a restart, with stamps going 5 s
    back, the second pass paired 0 of its windows with an image (its frames were
    'off the event clock' of the first pass)."""
    t0, seq0 = LOOPS[loop]
    inp = EventInput(EventTensorConfig(stack=2), params=InputParams(use_images=True))
    first = feed(inp, one_pass(T0))
    assert len(first) >= 13  # the pass itself works
    second = feed(inp, one_pass(t0, seq0, seed=1)) + inp.flush()
    if loop == 'sensor time back':
        # the open window of the first pass is given out at the reset, then the new pass
        assert second[0].stamp_ns < t0
        second = second[1:]
        assert inp.window_stats.time_resets == 1 and inp.stats.restarts == 0
    else:
        assert inp.stats.restarts == 1
    assert len(second) == 15
    for w in second:
        k = (w.stamp_ns - t0) / (20 * MS)
        assert abs(k - round(k)) < 1e-3, (loop, w.stamp_ns - t0)  # within 20 us of the grid
    ks = [round((w.stamp_ns - t0) / (20 * MS)) for w in second]
    assert ks == list(range(1, 16))  # window k ends at t0 + k * 20 ms
    # each window got the frame stamped inside it (the frame of value k for window k)
    assert [w.rgb_stamp_ns for w in second] == [t0 + 10 * MS + (k - 1) * 20 * MS for k in ks]
    # the first window after the restart stacks nothing of the pass before: its older
    # slot (events, and the frame) is zeros, as at the start of a recording
    assert not second[0].frame[0].any() and second[0].frame[1].any()
    assert not second[0].rgb[:3].any()
    assert second[1].rgb[:3].any()  # ... then stacking goes on
    np.testing.assert_array_equal(second[1].frame[0], second[0].frame[1])


def test_a_window_waiting_for_its_frame_at_a_sensor_time_reset_is_given_out():
    """The first pass's last window closes at the reset while its frame (lost here)
    might still come: it is decided then, with the frame before it (30 ms old, within
    max_image_age), and not dropped with the Synchronizer's buffers."""
    t0, seq0 = LOOPS['sensor time back']
    inp = EventInput(params=InputParams(use_images=True, max_image_age_ns=40 * MS))
    last_frame = T0 + 290 * MS
    first = feed(inp, [m for m in one_pass(T0) if m[1] != last_frame or m[0] != 'image'])
    second = feed(inp, one_pass(t0, seq0, seed=1))
    assert [w.index for w in first][-1] == 13 and second[0].index == 14
    assert second[0].stamp_ns == T0 + 300 * MS and second[0].rgb_stamp_ns == T0 + 270 * MS
    assert [w.index for w in second[1:]] == list(range(14))
