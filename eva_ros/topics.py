"""Every topic eva_ros reads, writes or records: name, message type and QoS, written once.

The nodes, the simulator's bag writer, the dataset builder, the demo and the benchmarks
take names and QoS from here (the nodes turn :class:`Qos` into an rclpy profile). The
contract each topic follows is in ``msg_docs/README.md``. Output names starting with
``~/`` are relative to the predictor node (``/predictor/...`` by default).

Namespaces: a :class:`Topic`'s ``name`` is its full name at the root namespace, as bags
record it. The nodes use :attr:`Topic.node_name`: relative for the sensor inputs (and the
replayer's bag topics, :func:`in_namespace`), so that ``-r __ns:=/drone1`` moves them to
``/drone1/event_camera/events`` while at the root they stay ``/event_camera/events``;
``/diagnostics`` and ``/clock`` stay global, as ROS tools expect them.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Qos:
    """A QoS profile in plain terms (history is always keep_last)."""

    reliable: bool
    transient_local: bool = False
    depth: int = 10


@dataclass(frozen=True)
class Topic:
    """A topic: its default name, its message type and the QoS it is offered or read with."""

    name: str
    msgtype: str
    qos: Qos
    relative: bool = False
    """Used relative to the node's namespace (``name`` without its leading '/')."""

    @property
    def node_name(self) -> str:
        """The name a node subscribes or publishes with: ``event_camera/events`` for a
        relative topic (resolved in the node's namespace), else ``name``."""
        return self.name[1:] if self.relative else self.name


# -- sensors (as the drone's drivers publish them, and as bags record them) ------------
EVENTS = Topic('/event_camera/events', 'event_camera_msgs/msg/EventPacket',
               Qos(reliable=False, depth=1000), relative=True)  # best_effort, as metavision_driver
IMAGES = Topic('/camera/image_raw', 'sensor_msgs/msg/Image', Qos(reliable=False, depth=5),
               relative=True)
# image_transport's "compressed" transport of IMAGES: the base topic + '/compressed'
COMPRESSED_IMAGES = Topic(IMAGES.name + '/compressed', 'sensor_msgs/msg/CompressedImage',
                          Qos(reliable=False, depth=5), relative=True)
IMAGE_TRANSPORTS = {'raw': IMAGES, 'compressed': COMPRESSED_IMAGES}
"""The image input's topic for each transport (the predictor's ``image_transport``)."""
CAMERA_INFO = Topic('/camera/camera_info', 'sensor_msgs/msg/CameraInfo',
                    Qos(reliable=False, depth=5), relative=True)
# the event camera's intrinsics (the tracker's camera_geometry auto): a driver publishes
# them now and then (the simulator: with the first packet, then once a second), never
# with each of its ~1000 packets a second
EVENT_CAMERA_INFO = Topic('/event_camera/camera_info', 'sensor_msgs/msg/CameraInfo',
                          Qos(reliable=False, depth=5), relative=True)
# -- ground truth and metadata (recordings only) ------------------------------------------
BALL = Topic('/vicon/ball', 'geometry_msgs/msg/PoseStamped', Qos(reliable=True))
DRONE = Topic('/vicon/drone', 'geometry_msgs/msg/PoseStamped', Qos(reliable=True))
# the cameras' mounting (static_transform_broadcaster's QoS: reliable, transient_local,
# depth 1). Relative, as the sensor inputs and as multi-robot set-ups remap it
# (tf_static:=tf_static), so that two drones' trees in two namespaces never mix
TF_STATIC = Topic('/tf_static', 'tf2_msgs/msg/TFMessage',
                  Qos(reliable=True, transient_local=True, depth=1), relative=True)
TF_STATIC_DEPTH = 100
"""The depth a /tf_static subscriber keeps: each broadcaster latches its own message,
all of them are wanted (tf2's static listener keeps 100)."""
SCENARIO = Topic('/eva/scenario', 'std_msgs/msg/String',
                 Qos(reliable=True, transient_local=True, depth=1))
# -- the predictor's outputs ---------------------------------------------------------------
COLLISION_POINT = Topic('~/collision_point', 'geometry_msgs/msg/PointStamped',
                        Qos(reliable=True))
TIME_TO_COLLISION = Topic('~/time_to_collision', 'sensor_msgs/msg/TimeReference',
                          Qos(reliable=True))
MARKER = Topic('~/marker', 'visualization_msgs/msg/Marker', Qos(reliable=True))
# what the predictor saw (publish_debug_image): a picture for rqt_image_view, at most
# 10 Hz; depth 1, as a viewer wants the newest only
DEBUG_IMAGE = Topic('~/debug_image', 'sensor_msgs/msg/Image', Qos(reliable=True, depth=1))
# the tracker's state and uncertainty (msg_docs/CollisionEstimate.msg)
COLLISION_ESTIMATE = Topic('~/collision_estimate', 'eva_ros_msgs/msg/CollisionEstimate',
                           Qos(reliable=True))
DIAGNOSTICS = Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', Qos(reliable=True))
# -- the replayer's clock ------------------------------------------------------------------
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock', Qos(reliable=False, depth=1))

PREDICTOR_NODE = 'predictor'
REPLAYER_NODE = 'replayer'


def resolved(topic: Topic, node: str = PREDICTOR_NODE, namespace: str = '') -> str:
    """The full name of ``topic`` for a node named ``node`` in ``namespace`` (no remaps),
    e.g. ``/drone1/predictor/collision_point``, ``/drone1/event_camera/events``."""
    ns = namespace.rstrip('/')
    if topic.name.startswith('~/'):
        return f'{ns}/{node}/{topic.name[2:]}'
    if topic.relative:
        return f'{ns}{topic.name}'
    return topic.name


def in_namespace(recorded: str) -> str:
    """The name the replayer plays a bag's topic ``recorded`` (a full name) on: relative,
    so that the replayer's namespace applies as it does to the nodes' inputs (at the root
    it is the recorded name; ``-r`` remaps work on either). ``/clock`` stays global: a
    namespaced replay still drives the ``use_sim_time`` nodes."""
    return recorded if recorded == CLOCK.name else recorded.lstrip('/')
