"""The foundation: message definitions, type hash, console scripts, package layout."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from eva_ros import cli
from eva_ros.bag import types as bag

ROOT = Path(__file__).resolve().parents[1]


def _fields(msg_text: str) -> list[tuple[str, str]]:
    rows = []
    for line in msg_text.splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            kind, name = line.split()[:2]
            rows.append((kind, name))
    return rows


def test_msg_doc_matches_the_typestore_definition():
    text = (ROOT / 'msg_docs' / 'EventPacket.msg').read_text()
    assert _fields(text) == _fields(bag.EVENT_PACKET_MSG)


def test_rosbags_hash_is_the_real_drivers_hash():
    assert bag.typestore().hash_rihs01(bag.EVENT_PACKET) == bag.EVENT_PACKET_RIHS01


def test_installed_event_camera_msgs_has_the_real_drivers_hash():
    import os

    # ROS from apt sets AMENT_PREFIX_PATH; in the venv, the venv itself is the prefix.
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [sys.prefix]
    share = next(Path(p) / 'share' / 'event_camera_msgs' for p in prefixes
                 if p and (Path(p) / 'share' / 'event_camera_msgs').is_dir())
    desc = json.loads((share / 'msg' / 'EventPacket.json').read_text())
    hashes = {h['type_name']: h['hash_string'] for h in desc['type_hashes']}
    assert hashes[bag.EVENT_PACKET] == bag.EVENT_PACKET_RIHS01


def test_dds_advertises_the_real_drivers_hash():
    """A live publisher carries the hash that real recordings carry."""
    import rclpy
    from event_camera_msgs.msg import EventPacket

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('hash_probe', context=context)
        node.create_publisher(EventPacket, '/hash_probe/events', 1)
        infos = node.get_publishers_info_by_topic('/hash_probe/events')
        assert len(infos) == 1
        assert str(infos[0].topic_type_hash) == bag.EVENT_PACKET_RIHS01
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_package_xml_declares_the_runtime_dependencies():
    text = (ROOT / 'package.xml').read_text()
    assert '<package format="3">' in text
    for key in ('rclpy', 'sensor_msgs', 'geometry_msgs', 'std_msgs', 'visualization_msgs',
                'diagnostic_msgs', 'event_camera_msgs', 'python3-numpy', 'python3-opencv',
                'python3-pytorch-pip', 'python3-rosbags-pip'):
        assert re.search(rf'<(exec_|build_|test_)?depend>{re.escape(key)}<', text), key


def test_core_modules_never_import_rclpy():
    offenders = []
    for path in (ROOT / 'eva_ros').rglob('*.py'):
        if 'nodes' in path.relative_to(ROOT / 'eva_ros').parts or path.name == 'demo.py':
            continue
        if re.search(r'^\s*(import|from)\s+rclpy', path.read_text(), re.MULTILINE):
            offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []


def test_cli_lists_commands_and_rejects_unknown(capsys):
    assert cli.main(['--help']) == 0
    assert 'inspect' in capsys.readouterr().out
    assert cli.main(['frobnicate']) == 2
    assert "unknown command 'frobnicate'" in capsys.readouterr().err


@pytest.mark.slow
def test_colcon_build_installs_the_ros2_run_executables(tmp_path):
    """`ros2 run eva_ros predictor` executes install/eva_ros/lib/eva_ros/predictor."""
    venv_bin = Path(sys.executable).parent
    colcon = venv_bin / 'colcon'
    base = tmp_path / 'ws'
    subprocess.run(
        [str(colcon), 'build', '--base-paths', str(ROOT), '--build-base', str(base / 'build'),
         '--install-base', str(base / 'install'), '--packages-select', 'eva_ros'],
        cwd=tmp_path, check=True, capture_output=True, timeout=300,
    )
    install = base / 'install' / 'eva_ros'
    site = next(install.glob('lib/python3*/site-packages'))
    env = {'PATH': f'{venv_bin}:/usr/bin:/bin', 'PYTHONPATH': str(site)}
    located = subprocess.run(
        [sys.executable, '-c', 'import eva_ros; print(eva_ros.__file__)'],
        env=env, capture_output=True, text=True, check=True, cwd=tmp_path,
    )
    assert located.stdout.strip().startswith(str(install))
    assert (install / 'share' / 'eva_ros' / 'package.xml').exists()
    for exe in ('predictor', 'replayer'):
        script = install / 'lib' / 'eva_ros' / exe
        assert script.exists(), exe
        out = subprocess.run([str(script), '--help'], env=env, capture_output=True, text=True,
                             timeout=60, cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        assert 'usage' in out.stdout.lower()
