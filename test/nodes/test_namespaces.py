"""Two drones on one DDS domain: predictors and replayers in two namespaces never mix.

Each drone's replayer plays a bundled throw of its own (recorded on different days, so
a stamp tells its bag); one replayer is namespaced (``-r __ns:=/drone1``), the other
remapped (``-r /event_camera/events:=/drone2/event_camera/events``). Each predictor reads
the inputs of its namespace only, subscribes to images only if its model uses RGB, and
publishes under its namespace.
"""

from __future__ import annotations

import numpy as np
from ros_helpers import (
    ROOT,
    diag_messages,
    diag_values,
    node_subscriptions,
    output_qos,
    probe,
    spawn,
)

from eva_ros.bag.reader import Bag

__all__ = ['probe', 'spawn']

BAGS = {'drone1': ROOT / 'bags' / 'throw_000', 'drone2': ROOT / 'bags' / 'throw_001'}
MODELS = {'drone1': 'fusion-int8', 'drone2': 'evs-int8'}  # shipped: RGB + events, events


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_two_drones_in_two_namespaces_never_mix(spawn, probe):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped

    spans = {}
    for drone, bag in BAGS.items():
        with Bag(bag) as b:
            spans[drone] = (b.start_ns, b.end_ns)
    for drone in (*BAGS, ''):  # '': the root namespace, which must stay silent
        probe.subscribe(f'{"/" + drone if drone else ""}/predictor/collision_point',
                        PointStamped, output_qos())
    probe.subscribe('/diagnostics', DiagnosticArray, output_qos())
    # the bundled bags' frames are JPEG, on the compressed transport
    predictors = {d: spawn('eva_ros.nodes.predictor', '--model', MODELS[d], '--image-transport',
                           'compressed', '--ros-args', '-r', f'__ns:=/{d}',
                           name=f'predictor_{d}') for d in BAGS}
    for d in BAGS:
        probe.wait_for_publisher(f'/{d}/predictor/collision_point', timeout=30)

    # inputs relative to the namespace; images only for the model that uses them (the
    # subscriptions were made together, before the publishers: all discovered by then)
    want = {'drone1': {'/drone1/event_camera/events': ['event_camera_msgs/msg/EventPacket'],
                       '/drone1/camera/image_raw/compressed': ['sensor_msgs/msg/CompressedImage']},
            'drone2': {'/drone2/event_camera/events': ['event_camera_msgs/msg/EventPacket']}}
    def subs(d):
        return node_subscriptions(probe, 'predictor', f'/{d}')

    probe.wait(lambda: all(subs(d).keys() >= want[d].keys() for d in want), 10,
               "the predictors' subscriptions discovered")
    for d in want:
        assert subs(d) == want[d]

    players = [
        spawn('eva_ros.nodes.replayer', str(BAGS['drone1']), '--ros-args', '-r',
              '__ns:=/drone1', name='replayer_drone1'),
        # remapped, at the root: its images stay on /camera/image_raw/compressed, read by
        # no one
        spawn('eva_ros.nodes.replayer', str(BAGS['drone2']), '--wait-for',
              '/event_camera/events', '--ros-args', '-r',
              '/event_camera/events:=/drone2/event_camera/events', name='replayer_drone2')]
    for player in players:
        assert player.wait(timeout=60) == 0, player.stderr()
    assert '/drone1/event_camera/events (best_effort)' in players[0].stderr()
    assert '/drone2/event_camera/events (best_effort)' in players[1].stderr()
    assert '/camera/image_raw/compressed (best_effort)' in players[1].stderr()

    for d in BAGS:
        # ~30 windows per bag; a loaded machine may drop a few (pending_windows): what
        # matters here is where they land, not how many
        points = probe.wait_for_count(f'/{d}/predictor/collision_point', 6, timeout=20)
        stamps = np.array([stamp_ns(m) for _, m in points])
        start, end = spans[d]
        # window ends of its own bag (the other was recorded months away)
        assert np.all((stamps > start) & (stamps <= end + 100_000_000)), (d, stamps, spans)
        print(f'{d}: {len(stamps)} predictions from {BAGS[d].name}')
    assert probe.messages('/predictor/collision_point') == []
    # one /diagnostics for both, told apart by the namespace in the status names
    names = {'drone1/predictor', 'drone2/predictor'}
    probe.wait(lambda: all(diag_messages(probe, n) for n in names), 5, 'both statuses')
    last = {n.split('/')[0]: diag_values(probe, n) for n in names}
    assert last['drone1']['model'] == 'fusion-50Hz' and last['drone2']['model'] == 'evs-50Hz'
    for d, node in predictors.items():
        assert node.stop() == 0 and 'Traceback' not in node.stderr(), d
