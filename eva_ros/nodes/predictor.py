"""The ``predictor`` node: collision point and time to collision at 50 Hz.

Subscribes to ``event_camera/events`` (event_camera_msgs/EventPacket) and, for a model
that uses RGB only, to ``camera/image_raw`` (sensor_msgs/Image) or, with
``image_transport`` compressed, ``camera/image_raw/compressed``
(sensor_msgs/CompressedImage, JPEG or PNG), with sensor-data QoS (best_effort, matches
metavision_driver). The input names are relative: at the root namespace they are
``/event_camera/events``..., under ``-r __ns:=/drone1`` ``/drone1/event_camera/events``...;
rename them by remapping. A tracker model with ``camera_geometry`` auto (the default) also
reads its event camera's geometry where the drone publishes it: ``event_camera/camera_info``
(sensor_msgs/CameraInfo: the intrinsics; sensor-data QoS) and ``tf_static``
(tf2_msgs/TFMessage: the mounting; reliable, transient_local), both relative as well
(:mod:`eva_ros.runtime.geometry`). It publishes, one per closed 20 ms window:

- ``~/collision_point`` geometry_msgs/PointStamped: stamp = window end (ROS time),
  frame_id = ``drone_frame``, point = (0, y, z) m;
- ``~/time_to_collision`` sensor_msgs/TimeReference: same stamp, time_ref = stamp + TTC,
  source = the model's name;
- ``~/collision_estimate`` eva_ros_msgs/CollisionEstimate, tracker models only
  (``track-evs``, ``track-fusion``, a ball detector file): the tracker's state (no ball,
  in the thrower's hand, tracking, coasting) and uncertainty, one per window, stamped as
  the two above. A tracker model publishes ``collision_point`` and ``time_to_collision``
  only while it has a free-flying track (tracking or coasting), with source
  ``<detector>+tracker``; a collision predictor (the paper's models) has no
  ``collision_estimate`` publisher at all (the topic does not exist rather than stays
  silent);
- ``~/marker`` visualization_msgs/Marker (``publish_marker``, off by default);
- ``~/debug_image`` sensor_msgs/Image rgb8 (``publish_debug_image``, off by default): the
  latest window's event frame, RGB frame (image models), ball and prediction, drawn by
  :mod:`eva_ros.runtime.debug_image` on a 10 Hz wall timer (never in the worker), at
  most one per window, stamped as the window, frame_id the event camera's;
- ``/diagnostics`` diagnostic_msgs/DiagnosticArray at 1 Hz (wall time): one status per
  concern (``<node>: event input``, ``image input``, ``model``, ``output rate``,
  ``camera geometry``), hardware_id the sensor (:mod:`eva_ros.runtime.diagnostics`).

All the work is in :mod:`eva_ros.runtime.engine` (queues, worker, statistics); callbacks here
only hand the serialized bytes over. Contract: msg_docs/README.md.

    predictor [--model evs|rgb|fusion|track-evs|track-fusion|PATH] [--backend ...] [...]
              [--ros-args ...]

Command-line options set the ROS parameters of the same names and win over
``--ros-args -p``.
"""

from __future__ import annotations

import argparse
import os
import struct
import sys
import threading

import rclpy
from builtin_interfaces.msg import Duration as DurationMsg
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from eva_ros_msgs.msg import CollisionEstimate
from event_camera_msgs.msg import EventPacket
from geometry_msgs.msg import PointStamped
from rclpy._rclpy_pybind11 import RCLError, RCLInvalidROSArgsError
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, TimeReference
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker

from eva_ros.errors import ConfigError, EvaError, user_error
from eva_ros.nodes.dds import use_large_shm_segments
from eva_ros.nodes.declare import declare_parameters, overrides, qos_profile
from eva_ros.nodes.intake import IntakeGroup, SensorIntake
from eva_ros.runtime.diagnostics import Status, statuses
from eva_ros.runtime.engine import (
    Engine,
    Estimate,
    Prediction,
    PredictorConfig,
    Snapshot,
    load_model,
)
from eva_ros.runtime.geometry import CameraInfoFields
from eva_ros.runtime.params import Value, add_options, declarations, given_options
from eva_ros.stream.cdr import OutputWriter
from eva_ros.topics import (
    COLLISION_ESTIMATE,
    COLLISION_POINT,
    DEBUG_IMAGE,
    DIAGNOSTICS,
    EVENT_CAMERA_INFO,
    EVENTS,
    IMAGE_TRANSPORTS,
    MARKER,
    PREDICTOR_NODE,
    TF_STATIC,
    TF_STATIC_DEPTH,
    TIME_TO_COLLISION,
)
from eva_ros.track.frames import StaticTransform
from eva_ros.track.tracker import CLOSEST, COASTING, CROSSING, IN_HAND, NO_BALL, TRACKING

PARAMS = declarations(PredictorConfig)
DEBUG_IMAGE_PERIOD_S = 0.1
"""``~/debug_image`` at most 10 Hz: drawing costs the executor, never the 50 Hz worker."""
"""Every parameter: descriptor, option and validation come from these."""


def build_parser() -> argparse.ArgumentParser:
    """The command line: one option per parameter (``--window-ms`` sets ``window_ms``)."""
    p = argparse.ArgumentParser(
        prog='predictor',
        description='Predict where and when a thrown ball hits the drone, from an event camera '
        'and an RGB camera, one prediction per 20 ms window. Topics (relative to the '
        f'namespace): in {EVENTS.node_name}, {IMAGE_TRANSPORTS["raw"].node_name} or '
        f'{IMAGE_TRANSPORTS["compressed"].node_name} (RGB models; best_effort), '
        f'{EVENT_CAMERA_INFO.node_name} and {TF_STATIC.node_name} (tracker models, '
        'camera_geometry auto); out '
        f'{COLLISION_POINT.name}, '
        f'{TIME_TO_COLLISION.name}, {COLLISION_ESTIMATE.name} (tracker models), '
        f'{MARKER.name}, {DEBUG_IMAGE.name}, {DIAGNOSTICS.name}. Options set the ROS '
        'parameters of the same names (--ros-args -p model:=evs works too; options given '
        'here win).',
        epilog='Exit codes: 0 stopped, 2 bad parameter, model or usage.')
    add_options(p, PARAMS)
    return p


def _time_msg(ns: int) -> TimeMsg:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return TimeMsg(sec=sec, nanosec=nanosec)


def diagnostic_array(parts: list[Status], node: str) -> DiagnosticArray:
    """The statuses as one diagnostic_msgs/DiagnosticArray, each named '<node>: <concern>'
    (header not set)."""
    return DiagnosticArray(status=[
        DiagnosticStatus(level=bytes([s.level]), name=f'{node}: {s.concern}',
                         message=s.message, hardware_id=s.hardware_id,
                         values=[KeyValue(key=k, value=v) for k, v in s.values])
        for s in parts])


class EstimateWriter:
    """``eva_ros_msgs/msg/CollisionEstimate`` as little-endian CDR bytes, for
    ``publish(bytes)``, as :class:`eva_ros.stream.cdr.OutputWriter` writes the other two
    outputs (building and converting a Python message costs ~50 us a window, these
    bytes ~2 us). Layout (XCDR1, msg_docs/CollisionEstimate.msg): header (stamp int32
    sec + uint32 nanosec, frame_id string), state and kind uint8, padding to 8, point (3
    float64), point_covariance (4 float64, a fixed array: no length), time_to_collision,
    time_to_collision_std (float64), updates, windows_since_update (uint32); alignment
    counts from the end of the 4-byte encapsulation header.
    """

    STATES = {NO_BALL: CollisionEstimate.NO_BALL, TRACKING: CollisionEstimate.TRACKING,
              COASTING: CollisionEstimate.COASTING, IN_HAND: CollisionEstimate.IN_HAND}
    """The tracker's states (eva_ros.track.tracker) as the message's constants."""
    KINDS = {'': CollisionEstimate.NO_POINT, CROSSING: CollisionEstimate.CROSSING,
             CLOSEST: CollisionEstimate.CLOSEST_APPROACH}
    """The tracker's cases of the point (TrackEstimate.case) as the message's constants."""

    _BODY = struct.Struct('<3d4d2d2I')

    def __init__(self, frame_id: str):
        text = frame_id.encode() + b'\x00'
        self._frame = struct.pack('<I', len(text)) + text
        end_of_state = 8 + len(self._frame) + 2  # stamp, frame_id, state, kind
        self._pad = b'\x00' * (-end_of_state % 8)  # point.x (float64) aligned to 8

    def estimate(self, est: Estimate) -> bytes:
        sec, nanosec = divmod(int(est.stamp_ns), 1_000_000_000)
        return (b'\x00\x01\x00\x00' + struct.pack('<iI', sec, nanosec) + self._frame
                + bytes((self.STATES[est.state], self.KINDS[est.case])) + self._pad
                + self._BODY.pack(est.x, est.y, est.z, *est.cov_yz, est.ttc, est.ttc_std,
                                  est.updates, est.windows_since_update))


class PredictorNode(Node):
    """Wires topics, parameters, clock and diagnostics around :class:`~eva_ros.runtime.Engine`."""

    def __init__(self, given: dict[str, Value]):
        super().__init__(PREDICTOR_NODE, parameter_overrides=overrides(given))
        self.config = PredictorConfig(**declare_parameters(self, PARAMS)).validate()
        self.model = load_model(self.config, log=self.get_logger().info)  # auto: its choice
        images = IMAGE_TRANSPORTS[self.config.image_transport]
        # the names as subscribed (namespace and remaps applied), for logs and diagnostics
        self._events_topic = self.resolve_topic_name(EVENTS.node_name)
        self._images_topic = self.resolve_topic_name(images.node_name)
        info_topic = self.resolve_topic_name(EVENT_CAMERA_INFO.node_name)
        tf_topic = self.resolve_topic_name(TF_STATIC.node_name)
        self.engine = Engine(self.config, self.model, self._publish, self._now_ns,
                             log=self._warn, events_topic=self._events_topic,
                             images_topic=self._images_topic,
                             publish_estimate=self._publish_estimate,
                             camera_info_topic=info_topic, tf_topic=tf_topic)
        warm = self.engine.warm_up()  # before subscribing: see Engine.warm_up
        geometry = self.engine.geometry
        self._geometry_topics = []
        if geometry is not None and geometry.use_topics:
            # Few messages (a latched /tf_static, a CameraInfo now and then): the
            # executor serves them. Subscribed before the sensor topics, so that they are
            # matched by the time a replayer sees its events subscriber.
            self.create_subscription(CameraInfo, EVENT_CAMERA_INFO.node_name,
                                     self._on_camera_info, qos_profile(EVENT_CAMERA_INFO.qos))
            self.create_subscription(TFMessage, TF_STATIC.node_name, self._on_tf_static,
                                     qos_profile(TF_STATIC.qos, depth=TF_STATIC_DEPTH))
            self._geometry_topics = [info_topic, tf_topic]

        overridable = QoSOverridingOptions.with_default_policies()
        # best_effort like the drivers (a reliable subscriber would not match them). The
        # DDS queue is deep (event_queue packets, ~1 s): a burst after a publisher stall
        # arrives faster than the executor takes it, and a lost packet costs more than
        # its events (EVT3 times stay wrong until the next TIME_HIGH)
        sensor = qos_profile(EVENTS.qos, depth=self.config.event_queue)
        # served by the intake thread, not the executor (eva_ros.nodes.intake)
        group = IntakeGroup()
        subs = [self.create_subscription(EventPacket, EVENTS.node_name, self._on_packet, sensor,
                                         raw=True, qos_overriding_options=overridable,
                                         callback_group=group)]
        if self.engine.uses_images:  # an events-only model does not subscribe to frames
            cls = CompressedImage if self.config.image_transport == 'compressed' else Image
            subs.append(self.create_subscription(cls, images.node_name, self._on_image,
                                                 qos_profile(images.qos), raw=True,
                                                 qos_overriding_options=overridable,
                                                 callback_group=group))
        self._intake = SensorIntake(self, group, subs, self._warn)
        # predictions are few and matter: reliable, so a planner misses none
        self._point_pub = self.create_publisher(PointStamped, COLLISION_POINT.name,
                                                qos_profile(COLLISION_POINT.qos),
                                                qos_overriding_options=overridable)
        self._ttc_pub = self.create_publisher(TimeReference, TIME_TO_COLLISION.name,
                                              qos_profile(TIME_TO_COLLISION.qos),
                                              qos_overriding_options=overridable)
        # only a tracker has a state and an uncertainty to tell
        self._estimate_pub = (self.create_publisher(CollisionEstimate, COLLISION_ESTIMATE.name,
                                                    qos_profile(COLLISION_ESTIMATE.qos),
                                                    qos_overriding_options=overridable)
                              if self.engine.tracker is not None else None)
        self._marker_pub = (self.create_publisher(Marker, MARKER.name, qos_profile(MARKER.qos))
                            if self.config.publish_marker else None)
        self._debug_pub = None
        if self.config.publish_debug_image:  # off: no publisher, no timer, no drawing
            self._debug_pub = self.create_publisher(Image, DEBUG_IMAGE.name,
                                                    qos_profile(DEBUG_IMAGE.qos))
            self.create_timer(DEBUG_IMAGE_PERIOD_S, self._publish_debug_image,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                               qos_profile(DIAGNOSTICS.qos))
        # the outputs go out as CDR bytes written directly: building and converting two
        # Python messages per prediction cost more than the int8 model's inference
        self._out = OutputWriter(self.config.drone_frame, self.engine.model_name)
        self._estimates = EstimateWriter(self.config.drone_frame)
        self._marker = self._marker_template()
        # one /diagnostics for all: the namespace tells two drones' predictors apart
        # ('drone1/predictor: model'; at the root 'predictor: model')
        self._diag_name = self.get_fully_qualified_name().lstrip('/')
        self._prev: Snapshot | None = None
        # 1 Hz in wall time: diagnostics must go on when sim time stops
        self.create_timer(1.0, self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._worker = threading.Thread(target=self.engine.run, name='predictor-worker',
                                        daemon=True)
        self._worker.start()
        self._intake.start()
        outputs = [self._point_pub.topic_name, self._ttc_pub.topic_name]
        if self._estimate_pub is not None:
            outputs.append(self._estimate_pub.topic_name)
        self.get_logger().info(
            f'model {self.engine.model_name} ({self.model.backend}, {self.config.threads} '
            f'thread(s)) from {self.model.source}; {self._events_topic}'
            + (f' + {self._images_topic}' if self.engine.uses_images else '')
            + ''.join(f' + {name}' for name in self._geometry_topics)
            + f' -> {", ".join(outputs)} (warm-up {warm * 1e3:.0f} ms)')

    # -- callbacks (intake thread): hand the bytes over, nothing else ------------------
    def _on_packet(self, raw: bytes) -> None:
        self.engine.offer_packet(raw)

    def _on_image(self, raw: bytes) -> None:
        self.engine.offer_image(raw)

    # -- callbacks (executor thread): the camera's geometry, unpacked ----------------------
    def _on_camera_info(self, msg: CameraInfo) -> None:
        roi = msg.roi
        self.engine.offer_camera_info(CameraInfoFields(
            msg.header.frame_id, int(msg.width), int(msg.height),
            tuple(float(v) for v in msg.k), tuple(float(v) for v in msg.d),
            msg.distortion_model, int(msg.binning_x), int(msg.binning_y),
            (int(roi.x_offset), int(roi.y_offset), int(roi.height), int(roi.width))))

    def _on_tf_static(self, msg: TFMessage) -> None:
        self.engine.offer_transforms([
            StaticTransform(t.header.frame_id, t.child_frame_id,
                            (t.transform.translation.x, t.transform.translation.y,
                             t.transform.translation.z),
                            (t.transform.rotation.x, t.transform.rotation.y,
                             t.transform.rotation.z, t.transform.rotation.w))
            for t in msg.transforms])

    # -- worker thread -------------------------------------------------------------------
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _warn(self, line: str) -> None:
        self.get_logger().warning(line)

    def _publish(self, pred: Prediction) -> None:
        if not self.context.ok():  # Ctrl-C: rclpy shut the context down before our finally
            return
        self._point_pub.publish(self._out.point_stamped(pred.stamp_ns, 0.0, pred.y, pred.z))
        self._ttc_pub.publish(self._out.time_reference(
            pred.stamp_ns, pred.stamp_ns + round(pred.ttc * 1e9)))
        if self._marker_pub is not None:
            self._marker.header.stamp = _time_msg(pred.stamp_ns)
            self._marker.pose.position.y = pred.y
            self._marker.pose.position.z = pred.z
            self._marker.text = f'TTC {pred.ttc * 1e3:.0f} ms'
            self._marker_pub.publish(self._marker)

    def _publish_estimate(self, est: Estimate) -> None:
        if self._estimate_pub is None or not self.context.ok():
            return
        self._estimate_pub.publish(self._estimates.estimate(est))

    def _marker_template(self) -> Marker:
        m = Marker()
        m.header.frame_id = self.config.drone_frame
        m.ns = 'collision_point'
        m.id = 0
        m.type = Marker.SPHERE
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = 0.15  # the ball's diameter (m)
        m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.3, 0.1, 0.8
        m.lifetime = DurationMsg(sec=0, nanosec=100_000_000)  # gone 0.1 s after the last
        return m

    # -- debug image (executor, 10 Hz wall time) ------------------------------------------
    def _publish_debug_image(self) -> None:
        view = self.engine.take_debug_view()
        if view is None or self._debug_pub is None or not self.context.ok():
            return
        picture = view.render()
        msg = Image(height=picture.shape[0], width=picture.shape[1], encoding='rgb8',
                    is_bigendian=0, step=picture.shape[1] * 3)
        msg.header.stamp = _time_msg(view.stamp_ns)
        msg.header.frame_id = view.frame_id
        msg.data = picture.tobytes()
        self._debug_pub.publish(msg)

    # -- diagnostics (executor, 1 Hz wall time) --------------------------------------------
    def _publish_diagnostics(self) -> None:
        """One DiagnosticStatus per concern, named '<node>: <concern>' as diagnostic_updater
        names its tasks (:mod:`eva_ros.runtime.diagnostics`)."""
        cur = self.engine.snapshot()
        parts = statuses(self._prev, cur, self._images_topic, self._events_topic)
        self._prev = cur
        array = diagnostic_array(parts, self._diag_name)
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)

    def destroy_node(self) -> None:
        intake = getattr(self, '_intake', None)
        if intake is not None:
            intake.stop()
        engine = getattr(self, 'engine', None)
        if engine is not None:
            engine.stop()
            self._worker.join(timeout=5.0)
        return super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """Console script ``predictor``; returns the exit code."""
    argv = sys.argv if argv is None else ['predictor', *argv]
    try:
        ns = build_parser().parse_args(remove_ros_args(argv)[1:])
    except RCLInvalidROSArgsError as exc:  # e.g. a --params-file missing or not YAML
        # one line: rcl's message without the C source locations it appends
        return user_error('predictor: error', ConfigError(str(exc).split(', at /')[0]))
    use_large_shm_segments()  # camera frames through shared memory, not UDP fragments
    # The worker waits for the GIL while the intake and executor threads run Python; by
    # default a waiting thread gets it only after 5 ms. 0.2 ms bounds that wait for the
    # window that just closed.
    sys.setswitchinterval(float(os.environ.get('EVA_GIL_SWITCH_S', '0.0002')))
    rclpy.init(args=argv)
    node = None
    code = 0
    try:
        node = PredictorNode(given_options(ns, PARAMS))
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # Ctrl-C / SIGTERM: rclpy's handler shut the context down while the executor
        # was building its wait set; anything else is a real error
        if rclpy.ok():
            raise
    except (EvaError, ParameterException) as exc:
        code = user_error('predictor: error', exc)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
