"""Fast DDS transport settings for camera-sized messages on one host.

Fast DDS's default shared-memory segment is 0.5 MB: a message larger than that (a
640x480 rgb8 image is 0.92 MB) goes over UDP in fragments instead, and best_effort
loses a third of them here (measured: 66 of 100 frames arrived). A profile with 16 MB
segments (and UDP kept for discovery and other hosts) delivers all of them.

:func:`use_large_shm_segments` points ``FASTRTPS_DEFAULT_PROFILES_FILE`` at such a
profile unless the user set one (their profile wins) or another RMW is selected. It
must run before ``rclpy.init`` (the participant reads it then); child processes
inherit it. It does not import rclpy.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

SEGMENT_BYTES = 16 * 1024 * 1024

PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- eva_ros: shared-memory segments of {SEGMENT_BYTES // 2**20} MB so that camera frames
     fit (the default 0.5 MB sends them as UDP fragments, lossy under best_effort). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>eva_shm</transport_id>
      <type>SHM</type>
      <segment_size>{SEGMENT_BYTES}</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>eva_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="eva_ros_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>eva_shm</transport_id>
        <transport_id>eva_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""


def use_large_shm_segments() -> str | None:
    """Set ``FASTRTPS_DEFAULT_PROFILES_FILE`` to the eva_ros profile if unset; return
    the profile in use (None: not Fast DDS, or the user's own)."""
    if os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp':
        return None
    if os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE') or os.environ.get(
            'FASTDDS_DEFAULT_PROFILES_FILE'):
        return None
    digest = hashlib.sha256(PROFILE.encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f'eva_ros_fastdds_{digest}.xml'
    if not path.exists():
        # written aside and renamed: two nodes starting together never read half a file
        fd, tmp = tempfile.mkstemp(prefix='.eva_ros_fastdds_', dir=path.parent)
        with os.fdopen(fd, 'w') as out:
            out.write(PROFILE)
        os.replace(tmp, path)
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(path)
    return str(path)
