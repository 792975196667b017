"""Bag access through rosbags, with the message types eva_ros needs registered.

The typestore knows ROS 2 Jazzy's standard messages plus ``event_camera_msgs/msg/
EventPacket`` (same fields, hence same RIHS01 hash, as the real drivers' type), the
predictor's ``eva_ros_msgs/msg/CollisionEstimate`` and the legacy ``dvs_msgs`` /
``prophesee_event_msgs`` event arrays, so bags from real cameras and from the simulator
are read the same way, and the predictor's outputs are recorded and (de)serialised
without rclpy. rosbags' errors are translated into :class:`eva_ros.errors.BagError`
here, at the module boundary.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

EVENT_PACKET = 'event_camera_msgs/msg/EventPacket'

# Field for field the real driver's definition (kept identical to msg_docs/EventPacket.msg;
# a test checks both and the type hash).
EVENT_PACKET_MSG = """\
std_msgs/Header header
uint32 height
uint32 width
uint64 seq
uint64 time_base
string encoding
bool is_bigendian
uint8[] events
"""

EVENT_PACKET_RIHS01 = 'RIHS01_d6fa176260b1f37e5a40845305315e150a0f18191241eb64f407442aa29844aa'

COLLISION_ESTIMATE = 'eva_ros_msgs/msg/CollisionEstimate'

# The tracker's state and uncertainty, ~/collision_estimate (kept identical to
# msg_docs/CollisionEstimate.msg, which says what each field means; a test checks both,
# the hash and the package built by tools/build_msgs.sh).
COLLISION_ESTIMATE_MSG = """\
std_msgs/Header header
uint8 NO_BALL=0
uint8 TRACKING=1
uint8 COASTING=2
uint8 IN_HAND=3
uint8 state
uint8 NO_POINT=0
uint8 CROSSING=1
uint8 CLOSEST_APPROACH=2
uint8 kind
geometry_msgs/Point point
float64[4] point_covariance
float64 time_to_collision
float64 time_to_collision_std
uint32 updates
uint32 windows_since_update
"""

COLLISION_ESTIMATE_RIHS01 = (
    'RIHS01_25a481e40a282d2e242a017d4ec074f75c553a094e6123d8b19a53d22750ac84')

_LEGACY_EVENT = """\
uint16 x
uint16 y
builtin_interfaces/Time ts
bool polarity
"""

_LEGACY_ARRAY = """\
std_msgs/Header header
uint32 height
uint32 width
{pkg}/Event[] events
"""

LEGACY_ARRAYS = ('dvs_msgs/msg/EventArray', 'prophesee_event_msgs/msg/EventArray')


def stamp_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/msg/Time`` (``header.stamp``) in ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@functools.cache
def typestore() -> Typestore:
    """Return the shared rosbags typestore (Jazzy + event camera and eva_ros types)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = get_types_from_msg(EVENT_PACKET_MSG, EVENT_PACKET)
    types.update(get_types_from_msg(COLLISION_ESTIMATE_MSG, COLLISION_ESTIMATE))
    for array in LEGACY_ARRAYS:
        pkg = array.split('/')[0]
        types.update(get_types_from_msg(_LEGACY_EVENT, f'{pkg}/msg/Event'))
        types.update(get_types_from_msg(_LEGACY_ARRAY.format(pkg=pkg), array))
    store.register(types)
    return store
