"""The launch files, read without the launch API (it has no PyPI wheel, so they cannot
be imported here): parsed with ``ast``, every argument they declare is used and every
one they use is declared, the executables they start are console scripts of setup.py,
the parameters and options they pass are declared by those nodes, the files they name
exist, and ``colcon build`` installs them with the parameters file to share/eva_ros."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAUNCH_FILES = sorted((ROOT / 'launch').glob('*.launch.py'))
ROS_OWN_PARAMETERS = {'use_sim_time'}
"""Parameters that rclpy declares on every node."""


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    """Every call of ``name`` (``name(...)`` or ``something.name(...)``)."""
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and ((isinstance(n.func, ast.Name) and n.func.id == name)
                 or (isinstance(n.func, ast.Attribute) and n.func.attr == name))]


def _keyword(call: ast.Call, name: str) -> ast.expr | None:
    return next((k.value for k in call.keywords if k.arg == name), None)


def _text(node: ast.expr | None) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _first_text(call: ast.Call) -> str:
    """The name a DeclareLaunchArgument / LaunchConfiguration call is given."""
    name = _text(call.args[0]) if call.args else _text(_keyword(call, 'name'))
    assert name, f'line {call.lineno}: the name is not a string literal'
    return name


def declared_arguments(tree: ast.AST) -> list[str]:
    return [_first_text(c) for c in _calls(tree, 'DeclareLaunchArgument')]


def used_arguments(tree: ast.AST) -> set[str]:
    return {_first_text(c) for c in _calls(tree, 'LaunchConfiguration')}


def _dict_keys(tree: ast.AST, node: ast.expr) -> set[str]:
    """The string keys of a dict display, or of the dict a variable is bound to in the
    file (its display's keys and the keys later set with ``var['key'] = ...``)."""
    if isinstance(node, ast.Dict):
        return {_text(k) for k in node.keys if _text(k)}
    if not isinstance(node, ast.Name):
        return set()
    keys: set[str] = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Assign):
            for target in n.targets:
                if isinstance(target, ast.Name) and target.id == node.id:
                    keys |= _dict_keys(tree, n.value)
                if (isinstance(target, ast.Subscript) and isinstance(target.value, ast.Name)
                        and target.value.id == node.id and _text(target.slice)):
                    keys.add(_text(target.slice))
    return keys


def passed_parameters(tree: ast.AST, node: ast.Call) -> set[str]:
    """The parameter names a Node(...) passes in ``parameters=`` (dicts, not files)."""
    value = _keyword(node, 'parameters')
    items = value.elts if isinstance(value, (ast.List, ast.Tuple)) else []
    return set().union(*(_dict_keys(tree, item) for item in items))


def passed_options(node: ast.Call) -> set[str]:
    """The ``--options`` a Node(...) passes in ``arguments=``."""
    value = _keyword(node, 'arguments')
    items = value.elts if isinstance(value, (ast.List, ast.Tuple)) else []
    return {t for t in map(_text, items) if t and t.startswith('--')}


def console_scripts() -> dict[str, str]:
    """{executable: 'module:function'} of setup.py's console_scripts."""
    tree = _tree(ROOT / 'setup.py')
    (setup,) = _calls(tree, 'setup')
    entry = _keyword(setup, 'entry_points')
    assert isinstance(entry, ast.Dict)
    scripts = next(v for k, v in zip(entry.keys, entry.values) if _text(k) == 'console_scripts')
    out = {}
    for item in scripts.elts:
        name, target = (s.strip() for s in _text(item).split('='))
        out[name] = target
    return out


def package_name() -> str:
    return ET.parse(ROOT / 'package.xml').getroot().findtext('name')


def _node_params(executable: str):
    """The declarations of the node an eva_ros executable starts (its module's PARAMS)."""
    module = importlib.import_module(console_scripts()[executable].split(':')[0])
    return module.PARAMS


def _nodes(tree: ast.AST) -> list[ast.Call]:
    return [c for c in _calls(tree, 'Node') if _keyword(c, 'executable') is not None]


def test_there_are_the_two_launch_files():
    assert [p.name for p in LAUNCH_FILES] == ['predictor.launch.py', 'replay_demo.launch.py']
    for path in LAUNCH_FILES:
        assert _calls(_tree(path), 'LaunchDescription'), path.name
        assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
                   for n in _tree(path).body), path.name


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_every_declared_argument_is_used_and_every_used_one_declared(path):
    tree = _tree(path)
    declared = declared_arguments(tree)
    assert len(declared) == len(set(declared)), declared
    assert set(declared) == used_arguments(tree)
    for call in _calls(tree, 'DeclareLaunchArgument'):  # --show-args says what each does
        assert _text(_keyword(call, 'description')), f'{_first_text(call)} has no description'


def test_the_predictor_launch_file_has_the_arguments_of_the_issue():
    declared = declared_arguments(_tree(ROOT / 'launch' / 'predictor.launch.py'))
    assert declared == ['namespace', 'model', 'use_sim_time', 'params_file', 'events_topic',
                        'images_topic', 'image_transport']


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_the_executables_and_their_parameters_exist(path):
    tree = _tree(path)
    scripts = console_scripts()
    for node in _nodes(tree):
        assert _text(_keyword(node, 'package')) == package_name()
        executable = _text(_keyword(node, 'executable'))
        assert executable in scripts, f'{executable!r} is not a console script of setup.py'
        params = _node_params(executable)
        names = {p.name for p in params} | ROS_OWN_PARAMETERS
        assert passed_parameters(tree, node) <= names, executable
        assert passed_options(node) <= {p.flag for p in params}, executable


def test_the_parameters_and_options_passed_are_found():
    """The checks above see what the files pass (else they would pass vacuously)."""
    predictor = _tree(ROOT / 'launch' / 'predictor.launch.py')
    (node,) = _nodes(predictor)
    assert passed_parameters(predictor, node) == {'use_sim_time', 'model', 'image_transport'}
    demo = _tree(ROOT / 'launch' / 'replay_demo.launch.py')
    (node,) = _nodes(demo)
    assert passed_options(node) == {'--rate', '--wait-for'}


def test_an_undeclared_parameter_would_be_caught():
    tree = ast.parse("Node(package='eva_ros', executable='predictor', "
                     "parameters=['f.yaml', {'window_ms': 20.0, 'windw_ms': 20.0}])")
    (node,) = _nodes(tree)
    names = {p.name for p in _node_params('predictor')}
    assert passed_parameters(tree, node) - names == {'windw_ms'}


def test_the_demo_includes_the_predictor_launch_file_with_its_arguments():
    demo = _tree(ROOT / 'launch' / 'replay_demo.launch.py')
    (include,) = _calls(demo, 'IncludeLaunchDescription')
    given = _keyword(include, 'launch_arguments')
    assert isinstance(given, ast.Call)  # {...}.items()
    keys = _dict_keys(demo, given.func.value)
    predictor_args = declared_arguments(_tree(ROOT / 'launch' / 'predictor.launch.py'))
    assert keys and keys <= set(predictor_args)
    assert 'use_sim_time' in keys  # the replayer's /clock drives the predictor


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_the_files_they_find_in_the_package_share_exist(path):
    """PathJoinSubstitution([FindPackageShare('eva_ros'), folder, name]): the source of
    what setup.py installs there."""
    found = 0
    for call in _calls(_tree(path), 'PathJoinSubstitution'):
        first, *rest = call.args[0].elts
        assert _calls(first, 'FindPackageShare')
        assert _text(_calls(first, 'FindPackageShare')[0].args[0]) == package_name()
        parts = [_text(p) for p in rest]
        assert all(parts), f'line {call.lineno}'
        assert (ROOT / Path(*parts)).exists(), parts
        found += 1
    assert found


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_the_eva_ros_names_they_import_exist(path):
    """Topic and node names come from eva_ros.topics (one source); each attribute read
    of them exists, and the input remaps name the inputs relative to the namespace (an
    absolute name would not match the node's topic under a namespace)."""
    tree = _tree(path)
    imported = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module.startswith('eva_ros'):
            module = importlib.import_module(node.module)
            for alias in node.names:
                imported[alias.asname or alias.name] = getattr(module, alias.name)
    assert imported
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in imported):
            assert hasattr(imported[node.value.id], node.attr), ast.unparse(node)
    for node in _nodes(tree):
        remaps = _keyword(node, 'remappings')
        for pair in remaps.elts if remaps is not None else []:
            name = eval(compile(ast.Expression(pair.elts[0]), path.name, 'eval'), imported)
            assert isinstance(name, str) and not name.startswith('/'), name


# -- the installed tree ------------------------------------------------------------------
@pytest.mark.slow
def test_colcon_build_installs_the_launch_files_and_the_parameters_file(tmp_path):
    """After `colcon build`, `ros2 launch eva_ros predictor.launch.py` finds the file in
    install/eva_ros/share/eva_ros/launch/, and its default params_file in config/."""
    colcon = Path(sys.executable).parent / 'colcon'
    base = tmp_path / 'ws'
    out = subprocess.run(
        [str(colcon), '--log-base', str(base / 'log'), 'build', '--base-paths', str(ROOT),
         '--build-base', str(base / 'build'), '--install-base', str(base / 'install'),
         '--packages-select', 'eva_ros'],
        cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    share = base / 'install' / 'eva_ros' / 'share' / 'eva_ros'
    installed = sorted(p.name for p in (share / 'launch').iterdir())
    assert installed == ['predictor.launch.py', 'replay_demo.launch.py']  # not ruff.toml
    for path in LAUNCH_FILES:
        assert (share / 'launch' / path.name).read_bytes() == path.read_bytes()
    assert (share / 'config' / 'predictor.yaml').read_bytes() == (
        ROOT / 'config' / 'predictor.yaml').read_bytes()
    assert (share / 'bags' / 'throw_000').is_dir()  # replay_demo's default bag
    for exe in console_scripts():
        assert (base / 'install' / 'eva_ros' / 'lib' / 'eva_ros' / exe).is_file(), exe
