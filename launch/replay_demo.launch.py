"""Replay a bag into the predictor, as ``eva_ros demo`` runs them (without its scoring):

    ros2 launch eva_ros replay_demo.launch.py [bag:=path/to/bag] [model:=fusion] [rate:=0.5]
        [image_transport:=raw]

The replayer plays ``bag`` (by default the bundled throw_000) with ``/clock``, once the
predictor (``predictor.launch.py``, with sim time) has subscribed to the events; when the
bag is over, everything stops. The bundled bags' camera frames are JPEG on the compressed
transport, hence ``image_transport`` compressed by default here (``raw`` for a bag with
sensor_msgs/Image frames; events-only models read no frames). Watch
``/predictor/collision_point`` and ``/predictor/time_to_collision`` meanwhile
(``ros2 topic echo``).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, Shutdown
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from eva_ros.topics import EVENTS, REPLAYER_NODE

ARGUMENTS = [
    DeclareLaunchArgument('bag',
                          default_value=PathJoinSubstitution(
                              [FindPackageShare('eva_ros'), 'bags', 'throw_000']),
                          description='bag folder, or a .mcap / .db3 file'),
    DeclareLaunchArgument('model', default_value='',
                          description='the predictor\'s model (see predictor.launch.py); '
                          "default: the params file's (track-evs)"),
    DeclareLaunchArgument('image_transport', default_value='compressed',
                          choices=['raw', 'compressed'],
                          description="the camera frames' transport in the bag (RGB models): "
                          'compressed, as in the bundled bags, or raw'),
    DeclareLaunchArgument('rate', default_value='1.0',
                          description='replay speed factor (bag seconds per wall second)'),
]


def generate_launch_description() -> LaunchDescription:
    predictor = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(
            PathJoinSubstitution([FindPackageShare('eva_ros'), 'launch', 'predictor.launch.py'])),
        launch_arguments={'model': LaunchConfiguration('model'),
                          'image_transport': LaunchConfiguration('image_transport'),
                          'use_sim_time': 'true'}.items())
    # Options, as eva_ros demo gives them (argparse types the rate). It waits for the
    # predictor's events subscription only: an events-only model subscribes to no images.
    replayer = Node(
        package='eva_ros', executable='replayer', name=REPLAYER_NODE,
        arguments=[LaunchConfiguration('bag'), '--rate', LaunchConfiguration('rate'),
                   '--wait-for', EVENTS.name],
        output='screen', emulate_tty=True,
        on_exit=Shutdown(reason='the bag is played'))
    return LaunchDescription([*ARGUMENTS, predictor, replayer])
