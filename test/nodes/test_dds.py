"""The Fast DDS profile the nodes use unless the user has one."""

from pathlib import Path

from eva_ros.nodes import dds


def test_profile_is_set_unless_the_user_has_one(monkeypatch):
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE', raising=False)
    monkeypatch.delenv('FASTDDS_DEFAULT_PROFILES_FILE', raising=False)
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    path = dds.use_large_shm_segments()
    assert path and f'<segment_size>{16 * 2**20}</segment_size>' in Path(path).read_text()
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', '/mine.xml')
    assert dds.use_large_shm_segments() is None
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE')
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')
    assert dds.use_large_shm_segments() is None
