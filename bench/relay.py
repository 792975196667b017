"""The floor of bench_latency: a bare rclpy relay of the predictor's traffic.

    .venv/bin/python bench/relay.py [--every 20]

A node named ``predictor`` subscribes to the event packets as the predictor does (raw
CDR bytes, the sensor QoS) and, for every ``--every``-th packet, publishes a small
``sensor_msgs/TimeReference`` on ``~/time_to_collision`` stamped with the packet's header
stamp (read from its first bytes): what the predictor does with no decoding, no windows,
no model. bench_latency runs it in place of the predictor, on the same stream, so every
figure prints beside the cost of two DDS hops and rclpy alone.
"""

from __future__ import annotations

import argparse
import struct
import sys


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--every', type=int, default=20, help='answer every N-th packet')
    args = p.parse_args(argv)

    import rclpy
    from event_camera_msgs.msg import EventPacket
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import TimeReference

    from eva_ros.topics import EVENTS

    rclpy.init()
    node = rclpy.create_node('predictor')
    out = node.create_publisher(TimeReference, '~/time_to_collision',
                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    count = 0

    def on_packet(raw: bytes) -> None:
        nonlocal count
        count += 1
        if count % args.every:
            return
        sec, nanosec = struct.unpack_from('<iI', raw, 4)  # header.stamp after the CDR header
        msg = TimeReference()
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.source = 'relay'
        out.publish(msg)

    node.create_subscription(EventPacket, EVENTS.name, on_packet, qos_profile_sensor_data,
                             raw=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
