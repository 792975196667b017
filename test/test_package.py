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


def _installed_hash(package: str, msg: str) -> str:
    """The RIHS01 hash that rosidl wrote into share/<package>/msg/<msg>.json."""
    # ROS from apt sets AMENT_PREFIX_PATH; in the venv, the venv itself is the prefix.
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [sys.prefix]
    share = next(Path(p) / 'share' / package for p in prefixes
                 if p and (Path(p) / 'share' / package).is_dir())
    desc = json.loads((share / 'msg' / f'{msg}.json').read_text())
    hashes = {h['type_name']: h['hash_string'] for h in desc['type_hashes']}
    return hashes[f'{package}/msg/{msg}']


def _advertised_hash(msg_class: type, topic: str) -> str:
    """The type hash DDS carries for a live publisher of ``msg_class``."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('hash_probe', context=context)
        node.create_publisher(msg_class, topic, 1)
        infos = node.get_publishers_info_by_topic(topic)
        assert len(infos) == 1
        node.destroy_node()
        return str(infos[0].topic_type_hash)
    finally:
        rclpy.try_shutdown(context=context)


def test_installed_event_camera_msgs_has_the_real_drivers_hash():
    assert _installed_hash('event_camera_msgs', 'EventPacket') == bag.EVENT_PACKET_RIHS01


def test_dds_advertises_the_real_drivers_hash():
    """A live publisher carries the hash that real recordings carry."""
    from event_camera_msgs.msg import EventPacket

    assert _advertised_hash(EventPacket, '/hash_probe/events') == bag.EVENT_PACKET_RIHS01


def test_collision_estimate_doc_matches_the_typestore_definition():
    text = (ROOT / 'msg_docs' / 'CollisionEstimate.msg').read_text()
    assert _fields(text) == _fields(bag.COLLISION_ESTIMATE_MSG)


def test_rosbags_hash_of_collision_estimate_is_the_constant():
    assert bag.typestore().hash_rihs01(bag.COLLISION_ESTIMATE) == bag.COLLISION_ESTIMATE_RIHS01


def test_installed_eva_ros_msgs_has_the_collision_estimate_hash():
    """tools/build_msgs.sh built msg_docs/CollisionEstimate.msg into the prefix."""
    assert (_installed_hash('eva_ros_msgs', 'CollisionEstimate')
            == bag.COLLISION_ESTIMATE_RIHS01)


def test_dds_advertises_the_collision_estimate_hash():
    from eva_ros_msgs.msg import CollisionEstimate

    assert (_advertised_hash(CollisionEstimate, '/hash_probe/collision_estimate')
            == bag.COLLISION_ESTIMATE_RIHS01)


def test_collision_estimate_cdr_is_the_same_with_and_without_rclpy():
    """rosbags' bytes (bags, raw publishing) are what rclpy writes and reads."""
    import numpy as np
    from eva_ros_msgs.msg import CollisionEstimate
    from rclpy.serialization import deserialize_message, serialize_message

    store = bag.typestore()
    types = store.types
    cls = types[bag.COLLISION_ESTIMATE]
    ours = cls(
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=12, nanosec=340_000_000),
            frame_id='base_link'),
        state=cls.COASTING, kind=cls.CLOSEST_APPROACH,
        point=types['geometry_msgs/msg/Point'](x=0.6, y=-0.25, z=1.5),
        point_covariance=np.array([0.04, 0.01, 0.01, 0.09]),
        time_to_collision=0.18, time_to_collision_std=0.03,
        updates=7, windows_since_update=2)
    raw = store.serialize_cdr(ours, bag.COLLISION_ESTIMATE)
    theirs = deserialize_message(bytes(raw), CollisionEstimate)
    assert theirs.state == CollisionEstimate.COASTING == 2
    assert theirs.kind == CollisionEstimate.CLOSEST_APPROACH == 2
    assert (theirs.header.stamp.sec, theirs.header.stamp.nanosec) == (12, 340_000_000)
    assert theirs.header.frame_id == 'base_link'
    assert (theirs.point.x, theirs.point.y, theirs.point.z) == (0.6, -0.25, 1.5)
    assert list(theirs.point_covariance) == [0.04, 0.01, 0.01, 0.09]
    assert (theirs.time_to_collision, theirs.time_to_collision_std) == (0.18, 0.03)
    assert (theirs.updates, theirs.windows_since_update) == (7, 2)
    # rclpy leaves CDR padding bytes unzeroed (whatever the buffer held): compare the
    # layout (same length) and the fields read back, not the padding
    back_raw = serialize_message(theirs)
    assert len(back_raw) == len(raw)
    back = store.deserialize_cdr(back_raw, bag.COLLISION_ESTIMATE)
    assert (back.state, back.kind, back.header.frame_id, back.updates,
            back.windows_since_update) == (ours.state, ours.kind, ours.header.frame_id,
                                           ours.updates, ours.windows_since_update)
    assert (back.point.y, back.point.z, back.time_to_collision) == (-0.25, 1.5, 0.18)
    assert list(back.point_covariance) == [0.04, 0.01, 0.01, 0.09]


def test_collision_estimate_states_are_the_same_everywhere():
    """RIHS01 hashes fields only: a renumbered state or kind would go unnoticed by the hash."""
    from eva_ros_msgs.msg import CollisionEstimate

    ours = bag.typestore().types[bag.COLLISION_ESTIMATE]
    for name, value in (('NO_BALL', 0), ('TRACKING', 1), ('COASTING', 2), ('IN_HAND', 3),
                        ('NO_POINT', 0), ('CROSSING', 1), ('CLOSEST_APPROACH', 2)):
        assert getattr(ours, name) == getattr(CollisionEstimate, name) == value, name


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


# -- tf2_msgs/msg/TFMessage (/tf_static), built by tools/build_msgs.sh: no PyPI wheel -----
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
TF_MESSAGE_RIHS01 = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'
"""What ROS 2 Jazzy's tf2_msgs advertises (a tf2 static broadcaster, a real recording)."""


def test_tf_message_doc_is_jazzys_definition():
    """msg_docs/TFMessage.msg, the text built into the venv, has Jazzy's fields, and
    rosbags (its Jazzy typestore, independent of the build) gives it the Jazzy hash."""
    store = bag.typestore()
    text = (ROOT / 'msg_docs' / 'TFMessage.msg').read_text()
    jazzy = store.generate_msgdef(TF_MESSAGE)[0].split('\n====')[0]
    assert _fields(text) == _fields(jazzy) == [('geometry_msgs/TransformStamped[]',
                                                'transforms')]
    assert store.hash_rihs01(TF_MESSAGE) == TF_MESSAGE_RIHS01


def test_installed_tf2_msgs_has_the_hash_rosbags_computes():
    assert _installed_hash('tf2_msgs', 'TFMessage') == bag.typestore().hash_rihs01(TF_MESSAGE)


def test_dds_advertises_the_tf_message_hash():
    from tf2_msgs.msg import TFMessage

    assert _advertised_hash(TFMessage, '/hash_probe/tf_static') == TF_MESSAGE_RIHS01


def test_tf_message_cdr_is_the_same_with_and_without_rclpy():
    """A simulated bag's /tf_static bytes (rosbags) read by rclpy, and rclpy's back."""
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage

    store = bag.typestore()
    types = store.types
    tf = types['geometry_msgs/msg/TransformStamped'](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=3, nanosec=5), frame_id='base_link'),
        child_frame_id='event_camera_link',
        transform=types['geometry_msgs/msg/Transform'](
            translation=types['geometry_msgs/msg/Vector3'](0.06, 0.025, 0.12),
            rotation=types['geometry_msgs/msg/Quaternion'](-0.5, 0.5, -0.5, 0.5)))
    raw = bytes(store.serialize_cdr(types[TF_MESSAGE](transforms=[tf, tf]), TF_MESSAGE))
    theirs = deserialize_message(raw, TFMessage)
    assert len(theirs.transforms) == 2
    t = theirs.transforms[1]
    assert (t.header.frame_id, t.child_frame_id, t.header.stamp.nanosec) == (
        'base_link', 'event_camera_link', 5)
    assert (t.transform.translation.z, t.transform.rotation.w) == (0.12, 0.5)
    back = store.deserialize_cdr(serialize_message(theirs), TF_MESSAGE)
    assert back.transforms[0].transform.translation.y == 0.025
