# event_camera_msgs/msg/EventPacket: a packet of raw events as published by the
# ROS 2 event camera drivers (metavision_driver, libcaer_driver). The field order and
# types fix the CDR layout and the RIHS01 type hash; do not edit.
std_msgs/Header header # stamp: host time when the first event of the packet arrived
uint32 height          # sensor height in pixels
uint32 width           # sensor width in pixels
uint64 seq             # sequence number per publisher: gaps are lost packets
uint64 time_base       # encoding-specific time base (evt3: unused, 0)
string encoding        # evt3, mono, trigger, libcaer, libcaer_cmp
bool is_bigendian      # byte order of the payload
uint8[] events         # raw payload in that encoding
