"""Install eva_ros as an ament_python package (colcon) or into a plain venv (pip)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'eva_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    package_data={PACKAGE: ['models/shipped/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/msg_docs', glob('msg_docs/*.md') + glob('msg_docs/*.msg')),
        (f'share/{PACKAGE}/bags', glob('bags/**/*', recursive=True) and []),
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
