"""Install eva_ros as an ament_python package (colcon) or into a plain venv (pip)."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'eva_ros'


def tree(folder: str) -> list[tuple[str, list[str]]]:
    """data_files entries that install ``folder`` under share/eva_ros, keeping its layout."""
    entries = []
    for here, _, files in os.walk(folder):
        if files:
            entries.append((f'share/{PACKAGE}/{here}', [os.path.join(here, f) for f in files]))
    return entries


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    package_data={PACKAGE: ['models/shipped/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/msg_docs', sorted(glob('msg_docs/*'))),
        # ros2 launch eva_ros predictor.launch.py, and the parameters file it loads
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.launch.py'))),
        (f'share/{PACKAGE}/config', sorted(glob('config/*.yaml'))),
        *tree('bags'),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='eva_ros maintainers',
    maintainer_email='maintainers@eva-ros.dev',
    description='RGB-event fusion collision prediction for drones, as ROS 2 Jazzy nodes',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'predictor = eva_ros.nodes.predictor:main',
            'replayer = eva_ros.nodes.replayer:main',
            'eva_ros = eva_ros.cli:main',
        ],
    },
)
