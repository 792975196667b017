"""Reclaiming the shared-memory segments of Fast DDS processes that died (kill -9).

Fast DDS 2.14 names each segment ``fastrtps_<16 hex digits>`` in /dev/shm and holds an
exclusive flock on ``fastrtps_<id>_el`` from before the segment exists until the
process ends (the kernel drops it when the process dies, SIGKILL included). A lock
file nobody holds is the mark of a dead owner; ``fastdds shm clean`` uses the same test.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from eva_ros.nodes import dds

ID = '0123456789abcdef'
OLD = time.time() - 3600


def segment(shm: Path, seg_id: str, size: int = 4096, lock: bool = True, age: float = OLD,
            prefix: str = 'fastrtps') -> tuple[Path, Path]:
    seg = shm / f'{prefix}_{seg_id}'
    seg.write_bytes(b'\0' * size)
    el = shm / f'{prefix}_{seg_id}_el'
    if lock:
        el.write_bytes(b'')
        os.utime(el, (age, age))
    return seg, el


class Holder:
    """A process holding the flock of a lock file, as a live Fast DDS owner does."""

    CODE = ('import fcntl, os, sys\n'
            'fd = os.open(sys.argv[1], os.O_RDONLY)\n'
            'fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)\n'
            'print("locked", flush=True)\n'
            'sys.stdin.read()\n')

    def __init__(self, lock: Path):
        self.proc = subprocess.Popen([sys.executable, '-c', self.CODE, str(lock)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout.readline().strip() == 'locked'

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)


def test_only_segments_whose_owner_is_gone_are_removed(tmp_path):
    alive = segment(tmp_path, 'a' * 16)
    dead = segment(tmp_path, 'b' * 16, size=1 << 20)
    young = segment(tmp_path, 'c' * 16, age=time.time())  # may be between open and flock
    unlocked_v3 = segment(tmp_path, 'd' * 16, prefix='fastdds')  # Fast DDS 3 names
    no_lock, _ = segment(tmp_path, 'e' * 16, lock=False)  # not ours to judge
    odd = segment(tmp_path, 'f' * 15)  # not a segment name
    others = [tmp_path / n for n in ('fastrtps_port7411', 'fastrtps_port7411_el',
                                     'sem.fastrtps_port7411_mutex', 'notes')]
    for p in others:
        p.write_bytes(b'x')
        os.utime(p, (OLD, OLD))
    holder, owner = Holder(alive[1]), Holder(dead[1])
    try:
        owner.kill()  # kill -9: the kernel drops its lock, the files stay
        removed = dds.reclaim_stale_segments(tmp_path)
    finally:
        holder.kill()
    assert removed == [(f'fastdds_{"d" * 16}', 4096), (f'fastrtps_{"b" * 16}', 1 << 20)]
    assert not any(p.exists() for p in (*dead, *unlocked_v3))
    assert all(p.exists() for p in (*alive, *young, no_lock, *odd, *others))
    # the holder is gone now: its segment goes at the next start
    assert dds.reclaim_stale_segments(tmp_path) == [(f'fastrtps_{"a" * 16}', 4096)]


def test_a_missing_shm_folder_is_nothing_to_reclaim(tmp_path):
    assert dds.reclaim_stale_segments(tmp_path / 'none') == []


def test_the_profile_setup_reclaims_first(tmp_path, monkeypatch):
    monkeypatch.setattr(dds, 'SHM_DIR', tmp_path)
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', '/mine.xml')  # theirs: still reclaimed
    seg, el = segment(tmp_path, ID)
    assert dds.use_large_shm_segments() is None
    assert not seg.exists() and not el.exists()
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')  # not Fast DDS: untouched
    seg, el = segment(tmp_path, ID)
    dds.use_large_shm_segments()
    assert seg.exists() and el.exists()


DDS_PROCESS = ('import sys, rclpy\n'
               'from std_msgs.msg import String\n'
               'rclpy.init()\n'
               'node = rclpy.create_node("shm_owner")\n'
               'node.create_publisher(String, "/shm_test", 10)\n'
               'print("up", flush=True)\n'
               'sys.stdin.read()\n')


@pytest.mark.skipif(not Path('/dev/shm').is_dir(), reason='no /dev/shm')
def test_a_killed_node_leaves_segments_that_the_next_start_reclaims():
    """Real Fast DDS processes with the eva_ros profile: one killed with SIGKILL, one
    alive. Their lock files are back-dated (the age guard is tested above); only the
    dead one's segments go."""
    env = dict(os.environ)
    dds.use_large_shm_segments()
    env.update({k: os.environ[k] for k in ('FASTRTPS_DEFAULT_PROFILES_FILE',)
                if k in os.environ})
    procs = [subprocess.Popen([sys.executable, '-c', DDS_PROCESS], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    try:
        for p in procs:
            assert p.stdout.readline().strip() == 'up'
        segs = [_mapped_segments(p.pid) for p in procs]
        assert all(segs), segs
        for names in segs:
            for name in names:
                os.utime(f'/dev/shm/{name}_el', (OLD, OLD))
        procs[0].send_signal(signal.SIGKILL)
        procs[0].wait(timeout=10)
        assert all(Path('/dev/shm', n).exists() for n in segs[0])  # left behind
        removed = {name for name, _ in dds.reclaim_stale_segments()}
        assert set(segs[0]) <= removed
        assert not any(Path('/dev/shm', n).exists() for n in segs[0])
        assert all(Path('/dev/shm', n).exists() for n in segs[1])
        assert all(Path('/dev/shm', f'{n}_el').exists() for n in segs[1])
    finally:
        for p in procs:
            if p.poll() is None:
                p.communicate('', timeout=30)


def _mapped_segments(pid: int) -> list[str]:
    """The Fast DDS segments process ``pid`` created (it holds their lock files open)."""
    names = set()
    for fd in Path(f'/proc/{pid}/fd').iterdir():
        target = os.readlink(fd)
        name = Path(target).name
        if target.startswith('/dev/shm/') and name.endswith('_el') and \
                dds.SEGMENT_NAME.fullmatch(name[:-3]):
            names.add(name[:-3])
    return sorted(names)
