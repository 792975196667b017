"""The foundation: message definitions, type hash, console scripts, package layout."""

import json
import os
import re
import shutil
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


def _lint_imports(root: Path) -> subprocess.CompletedProcess:
    """Run import-linter's contracts (.importlinter) over the eva_ros package under ``root``."""
    lint = Path(sys.executable).parent / 'lint-imports'
    return subprocess.run([str(lint), str(ROOT / '.importlinter'), '--no-cache'],
                          capture_output=True, text=True, timeout=120, cwd=root,
                          env={**os.environ, 'PYTHONPATH': str(root), 'COLUMNS': '300'})


def test_layer_contracts_hold():
    out = _lint_imports(ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'Contracts: 6 kept, 0 broken' in out.stdout


@pytest.mark.parametrize(('module', 'line', 'contract'), [
    # an arrow back up: the window builder reaching for the predictor engine
    ('stream/windows.py', 'from eva_ros.runtime.engine import Engine', 'Stages are layered'),
    # a loop inside one stage: the decoder importing the input path that imports it
    ('stream/decode.py', 'import eva_ros.stream.input', 'No import loop'),
    # rclpy below nodes/
    ('models/export.py', 'import rclpy', 'Only eva_ros.nodes imports rclpy'),
])
def test_layer_contracts_catch_an_arrow_back_up(tmp_path, module, line, contract):
    """The contracts are not vacuous: one bad import in a copy of the package breaks one."""
    shutil.copytree(ROOT / 'eva_ros', tmp_path / 'eva_ros',
                    ignore=shutil.ignore_patterns('__pycache__', 'shipped'))

    def verdict() -> str:
        lines = _lint_imports(tmp_path).stdout.splitlines()
        return next(ln.rsplit(' ', 1)[1] for ln in lines if ln.startswith(contract))

    assert verdict() == 'KEPT'
    target = tmp_path / 'eva_ros' / module
    target.write_text(target.read_text() + f'\n\ndef _added():\n    {line}\n')
    assert verdict() == 'BROKEN'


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
