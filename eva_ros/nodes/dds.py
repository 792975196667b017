"""Fast DDS transport settings for camera-sized messages on one host.

Fast DDS's default shared-memory segment is 0.5 MB: a message larger than that (a
640x480 rgb8 image is 0.92 MB) goes over UDP in fragments instead, and best_effort
loses a third of them here (measured: 66 of 100 frames arrived). A profile with 16 MB
segments (and UDP kept for discovery and other hosts) delivers all of them.

:func:`use_large_shm_segments` points ``FASTRTPS_DEFAULT_PROFILES_FILE`` at such a
profile unless the user set one (their profile wins) or another RMW is selected. It
must run before ``rclpy.init`` (the participant reads it then); child processes
inherit it. It does not import rclpy.

A node killed with SIGKILL leaves its segments (16 MB each here) in /dev/shm, and Fast
DDS does not reclaim them: :func:`reclaim_stale_segments`, run by
:func:`use_large_shm_segments` at every node start, removes those whose owner is
provably gone. Fast DDS (2.14, Jazzy) names a segment ``fastrtps_<16 hex digits>`` and,
before creating it, takes an exclusive ``flock`` on ``fastrtps_<id>_el``, held until the
segment is closed or the process dies (the kernel drops the lock then); ``fastdds shm
clean`` removes the segments whose lock file it can lock. Here, in addition, a lock
file younger than :data:`MIN_AGE_S` is left alone (its owner may be between creating
and locking it), and the lock is held while its files are removed. Ports
(``fastrtps_port*``) are left to Fast DDS, which checks them when it opens them.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import re
import tempfile
import time
from pathlib import Path

SEGMENT_BYTES = 16 * 1024 * 1024

SHM_DIR = Path('/dev/shm')
"""Where Fast DDS keeps its shared-memory files on Linux (boost.interprocess's folder)."""

SEGMENT_NAME = re.compile(r'(fastrtps|fastdds)_[0-9a-f]{16}')
"""A Fast DDS segment (``fastdds_`` from Fast DDS 3 on); its lock file adds ``_el``."""

MIN_AGE_S = 10.0
"""Lock files younger than this are never judged (a process may be starting)."""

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


def reclaim_stale_segments(shm_dir: Path | None = None,
                           min_age_s: float = MIN_AGE_S) -> list[tuple[str, int]]:
    """Remove the Fast DDS segments in ``shm_dir`` (default :data:`SHM_DIR`) whose owner
    process is gone; return (name, bytes) of each removed, sorted by name.

    A segment is stale when its ``_el`` lock file, older than ``min_age_s`` seconds, can
    be locked here (no live process holds it). A segment without a lock file, a lock
    file held or too young, and files this user may not remove are left as they are.
    """
    shm_dir = SHM_DIR if shm_dir is None else shm_dir
    try:
        names = sorted(p.name for p in shm_dir.iterdir())
    except OSError:  # no such folder (not Linux), or not readable
        return []
    removed = []
    now = time.time()
    for name in names:
        seg = name[:-3]
        if not (name.endswith('_el') and SEGMENT_NAME.fullmatch(seg)):
            continue
        lock = shm_dir / name
        try:
            fd = os.open(lock, os.O_RDONLY)  # never O_CREAT: judge only what exists
        except OSError:
            continue
        try:
            st = os.fstat(fd)
            if now - st.st_mtime < min_age_s:  # created (open, then flock) just now
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:  # held: the owner lives
                continue
            if os.stat(lock).st_ino != st.st_ino:  # replaced since we opened it
                continue
            size = _remove(shm_dir / seg)
            gone = size is not None or not (shm_dir / seg).exists()
            if gone and _remove(lock) is not None:  # the lock last: it marks the segment
                removed.append((seg, size or 0))
        except OSError:
            continue
        finally:
            os.close(fd)  # drops our lock
    return removed


def _remove(path: Path) -> int | None:
    """Unlink ``path``; its size, or None if it could not be removed (or was absent)."""
    try:
        size = path.stat().st_size
        path.unlink()
    except OSError:
        return None
    return size


def use_large_shm_segments() -> str | None:
    """Set ``FASTRTPS_DEFAULT_PROFILES_FILE`` to the eva_ros profile if unset; return
    the profile in use (None: not Fast DDS, or the user's own). With Fast DDS, first
    reclaim the segments that killed processes left (:func:`reclaim_stale_segments`)."""
    if os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp':
        return None
    reclaim_stale_segments()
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
