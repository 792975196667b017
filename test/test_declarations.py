"""Every third-party module eva_ros imports is a declared dependency, on both sides.

A module imported anywhere under eva_ros/ (at the top of a file or where needed) must
have its rosdep key in package.xml (exec_depend or depend) and its distribution in
requirements/requirements.in, the plain venv's direct requirements. ROS packages (rclpy,
the message packages) are declared under their own names in package.xml and come into
the plain venv through the ros-jazzy-* wheels of requirements.in, or are built by
tools/build_msgs.sh. The apt-side recipe of the README installs each key once: from apt
through rosdep, or from requirements/ros-apt.txt into a venv.
"""

from __future__ import annotations

import ast
import functools
import importlib.metadata as md
import os
import re
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = 'eva_ros'

ROSDEP_NAMES = {'opencv-python-headless': 'python3-opencv', 'torch': 'python3-pytorch-pip'}
"""rosdep keys that are not ``python3-<distribution>`` or ``python3-<distribution>-pip``:
rosdep names these after the project (OpenCV, PyTorch), PyPI after the wheel."""
OPTIONAL = {'openvino': 'openvino'}
"""{module: distribution} that eva_ros uses when installed and runs without (each behind
an availability check, with a test that it does): in requirements/requirements.in, so
that the plain venv has them, but without a rosdep key, as package.xml lists what eva_ros
needs; the distribution is named here for a venv that lacks it."""


# -- what the code imports ---------------------------------------------------------------
def third_party_imports(root: Path) -> dict[str, list[str]]:
    """{top-level module: files under ``root``/eva_ros that import it}, for every module
    that is neither the standard library nor eva_ros (absolute imports anywhere in a
    file: a heavy dependency imported where needed is a dependency all the same)."""
    found: dict[str, list[str]] = {}
    for path in sorted((root / PACKAGE).rglob('*.py')):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top in sys.stdlib_module_names or top == PACKAGE:
                    continue
                files = found.setdefault(top, [])
                rel = path.relative_to(root).as_posix()
                if rel not in files:
                    files.append(rel)
    return found


# -- what is declared ------------------------------------------------------------------
def package_xml_keys(path: Path) -> set[str]:
    """The run-time dependencies of a package.xml (format 3): exec_depend and depend."""
    root = ET.parse(path).getroot()
    return {el.text.strip() for tag in ('exec_depend', 'depend') for el in root.iter(tag)
            if el.text}


def requirements(path: Path) -> dict[str, Requirement]:
    """{canonical name: requirement} of a pip requirements file (comments dropped)."""
    out = {}
    for line in path.read_text().splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            req = Requirement(line)
            out[canonicalize_name(req.name)] = req
    return out


def built_msg_packages(root: Path) -> set[str]:
    """The interface packages tools/build_msgs.sh builds (its ``all=(...)`` list)."""
    text = (root / 'tools' / 'build_msgs.sh').read_text()
    match = re.search(r'^all=\(([^)]*)\)', text, re.MULTILINE)
    assert match, 'tools/build_msgs.sh has no all=(...) list'
    return set(match.group(1).split())


# -- what the environment says ---------------------------------------------------------
@functools.cache
def _module_distributions() -> dict[str, list[str]]:
    return md.packages_distributions()


def distributions(module: str) -> list[str]:
    """The installed distributions that provide the top-level ``module`` (canonical)."""
    return sorted({canonicalize_name(d) for d in _module_distributions().get(module, [])})


def is_ros_package(module: str) -> bool:
    """True when ``module`` is a ROS package: in the ament index of a prefix (ROS from
    apt sets AMENT_PREFIX_PATH; in the venv, the venv itself is the prefix)."""
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [sys.prefix]
    return any((Path(p) / 'share' / 'ament_index' / 'resource_index' / 'packages'
                / module).is_file() for p in prefixes if p)


@functools.cache
def _requires(dist: str) -> tuple[str, ...]:
    """The distributions ``dist`` requires (no extras), canonical."""
    try:
        reqs = md.requires(dist) or []
    except md.PackageNotFoundError:
        return ()
    out = []
    for text in reqs:
        req = Requirement(text)
        if req.marker is None or req.marker.evaluate({'extra': ''}):
            out.append(canonicalize_name(req.name))
    return tuple(out)


def ros_wheel_closure(reqs: dict[str, Requirement]) -> set[str]:
    """Every distribution the ros-jazzy-* requirements bring in (they are meta wheels:
    ros-jazzy-common-interfaces brings ros-sensor-msgs, ros-geometry-msgs, ...)."""
    todo = [name for name in reqs if name.startswith('ros-jazzy-')]
    seen: set[str] = set()
    while todo:
        dist = todo.pop()
        if dist not in seen:
            seen.add(dist)
            todo.extend(_requires(dist))
    return seen


def rosdep_keys(dist: str) -> set[str]:
    """The rosdep keys that may name the distribution ``dist`` (canonical)."""
    if dist in ROSDEP_NAMES:
        return {ROSDEP_NAMES[dist]}
    name = md.metadata(dist)['Name'].lower()  # ruamel.yaml, as rosdep writes it
    return {f'python3-{name}', f'python3-{name}-pip'}


# -- the check -------------------------------------------------------------------------
def undeclared(root: Path) -> list[str]:
    """One line per imported module that lacks a declaration, naming the module, the
    files that import it and what is missing ([] when everything is declared)."""
    keys = package_xml_keys(root / 'package.xml')
    reqs = requirements(root / 'requirements' / 'requirements.in')
    ros_dists = ros_wheel_closure(reqs)
    built = built_msg_packages(root)
    problems = []
    for module, files in sorted(third_party_imports(root).items()):
        where = f'{module} (imported by {", ".join(files)})'
        dists = distributions(module) or ([OPTIONAL[module]] if module in OPTIONAL else [])
        if is_ros_package(module) or module in built:
            if module not in keys:
                problems.append(f'{where}: package.xml has no <exec_depend>{module}<')
            if module not in built and not ros_dists & set(dists):
                problems.append(f'{where}: no ros-jazzy-* wheel of '
                                'requirements/requirements.in brings it, nor does '
                                'tools/build_msgs.sh build it')
            continue
        if not dists:
            problems.append(f'{where}: no installed distribution provides it; install it '
                            'and declare it in package.xml and requirements/requirements.in')
            continue
        wanted = (set() if module in OPTIONAL
                  else set().union(*(rosdep_keys(d) for d in dists)))
        if module not in OPTIONAL and not wanted & keys:
            problems.append(f'{where}: package.xml has no rosdep key for {", ".join(dists)} '
                            f'(looked for {", ".join(sorted(wanted))}; a key named '
                            'otherwise goes into ROSDEP_NAMES of test/test_declarations.py)')
        if not set(dists) & set(reqs):
            problems.append(f'{where}: requirements/requirements.in does not list '
                            f'{" or ".join(dists)}')
    return problems


def test_every_imported_module_is_declared_in_package_xml_and_requirements():
    assert undeclared(ROOT) == []


def test_the_imports_found_are_the_ones_the_issue_named():
    """The walk sees lazy imports too: numba (kernels), ruamel (bag metadata), llvmlite
    (XNOR popcount), torch (imported only where needed)."""
    found = third_party_imports(ROOT)
    for module in ('numba', 'ruamel', 'llvmlite', 'torch', 'rclpy', 'event_camera_msgs'):
        assert module in found, module
    assert 'eva_ros' not in found and 'os' not in found and '__future__' not in found


def _copy(tmp_path: Path) -> Path:
    """A copy of what the check reads: the package, package.xml, requirements/, tools/."""
    shutil.copytree(ROOT / PACKAGE, tmp_path / PACKAGE,
                    ignore=shutil.ignore_patterns('__pycache__', 'shipped', '*.so'))
    shutil.copytree(ROOT / 'requirements', tmp_path / 'requirements')
    (tmp_path / 'tools').mkdir()
    shutil.copy(ROOT / 'tools' / 'build_msgs.sh', tmp_path / 'tools')
    shutil.copy(ROOT / 'package.xml', tmp_path)
    return tmp_path


def test_a_new_undeclared_import_is_reported_by_name(tmp_path):
    """The check is not vacuous: PyYAML (installed here, as rclpy's dependency) imported
    by a copy of the package is named, with the file and both missing declarations."""
    root = _copy(tmp_path)
    assert undeclared(root) == []
    target = root / PACKAGE / 'stream' / 'windows.py'
    target.write_text(target.read_text() + '\n\ndef _added():\n    import yaml\n')
    problems = undeclared(root)
    assert len(problems) == 2, problems
    assert all(p.startswith('yaml (imported by eva_ros/stream/windows.py)') for p in problems)
    assert 'python3-pyyaml' in problems[0] and 'package.xml' in problems[0]
    assert 'requirements/requirements.in does not list pyyaml' in problems[1]


@pytest.mark.parametrize(('file', 'line', 'module'), [
    ('package.xml', '<exec_depend>python3-numba</exec_depend>', 'numba'),
    ('package.xml', '<exec_depend>rcl_interfaces</exec_depend>', 'rcl_interfaces'),
    ('requirements/requirements.in', 'ruamel.yaml', 'ruamel'),
    ('requirements/requirements.in', 'openvino', 'openvino'),  # optional, still required here
])
def test_a_dropped_declaration_is_reported_by_name(tmp_path, file, line, module):
    root = _copy(tmp_path)
    path = root / file
    text = path.read_text()
    kept = [ln for ln in text.splitlines() if ln.split('#', 1)[0].strip() != line]
    assert len(kept) == len(text.splitlines()) - 1, f'{line!r} is not a line of {file}'
    path.write_text('\n'.join(kept) + '\n')
    problems = undeclared(root)
    assert len(problems) == 1, problems
    assert problems[0].startswith(f'{module} (imported by ')


def test_a_module_that_nothing_installed_provides_is_reported(tmp_path):
    root = _copy(tmp_path)
    target = root / PACKAGE / 'bag' / 'inspect.py'
    target.write_text(target.read_text() + '\n\ndef _added():\n    import no_such_module_xyz\n')
    (problem,) = undeclared(root)
    assert problem.startswith('no_such_module_xyz (imported by eva_ros/bag/inspect.py)')
    assert 'no installed distribution' in problem


# -- requirements/ agrees with itself ---------------------------------------------------
def _pins() -> dict[str, str]:
    """{canonical name: version} of requirements/constraints.txt."""
    return {name: str(req.specifier).removeprefix('==')
            for name, req in requirements(ROOT / 'requirements' / 'constraints.txt').items()}


def test_every_direct_requirement_is_pinned_in_constraints():
    pins = _pins()
    reqs = requirements(ROOT / 'requirements' / 'requirements.in')
    assert sorted(set(reqs) - set(pins)) == []
    for name, req in reqs.items():
        assert req.specifier.contains(pins[name]), f'{name}: {req.specifier} vs {pins[name]}'


def _apt_side() -> dict[str, Requirement]:
    return requirements(ROOT / 'requirements' / 'ros-apt.txt')


def _installed_by_the_venv() -> dict[str, str]:
    """{distribution: version} that requirements/ros-apt.txt installs (its == pins; the
    other lines only keep apt's numpy and setuptools)."""
    out = {}
    for name, req in _apt_side().items():
        (spec,) = req.specifier
        if spec.operator == '==':
            out[name] = spec.version
    return out


def test_the_apt_side_venv_installs_the_versions_of_the_plain_venv():
    pins = _pins()
    for name, version in _installed_by_the_venv().items():
        assert pins.get(name) == version, name
    # what the venv must not replace: apt's rclpy and OpenCV are built against numpy 1.x
    keep = {name: str(req.specifier) for name, req in _apt_side().items()
            if name not in _installed_by_the_venv()}
    assert keep == {'numpy': '<2', 'setuptools': '<80'}


def _readme_skip_keys() -> set[str]:
    text = (ROOT / 'README.md').read_text()
    commands = re.findall(r'^rosdep install .*--skip-keys "([^"]*)"', text, re.MULTILINE)
    assert len(commands) == 1, 'the README has no (or more than one) rosdep install command'
    return set(commands[0].split())


def test_the_readme_rosdep_command_skips_exactly_what_the_venv_installs():
    """Each key is installed once: by apt through rosdep, or by pip into the venv. A pip
    key left to rosdep would run pip on the system Python, which PEP 668 refuses on
    Ubuntu 24.04 (and would bring a CUDA torch)."""
    keys = package_xml_keys(ROOT / 'package.xml')
    from_venv = set().union(*(rosdep_keys(d) for d in _installed_by_the_venv())) & keys
    assert _readme_skip_keys() == from_venv
    left_to_rosdep = {k for k in keys - from_venv if k.startswith('python3-')}
    assert sorted(k for k in left_to_rosdep if k.endswith('-pip')) == []
    assert left_to_rosdep == {'python3-matplotlib', 'python3-numpy', 'python3-opencv',
                              'python3-ruamel.yaml', 'python3-tqdm'}
