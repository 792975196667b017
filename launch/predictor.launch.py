"""Start the eva_ros predictor from a workspace (after ``colcon build``):

    ros2 launch eva_ros predictor.launch.py [namespace:=drone1] [model:=evs-int8]
        [use_sim_time:=true] [params_file:=my_predictor.yaml]
        [events_topic:=/dvs/events] [images_topic:=/cam0/image_raw]
        [image_transport:=compressed]

``--show-args`` lists the arguments. The parameters come from ``params_file`` (by default
the shipped config/predictor.yaml, every parameter at its default); ``model``,
``image_transport`` and ``use_sim_time`` given here win over it. The topic arguments
remap the inputs (the compressed image topic follows ``images_topic``, as
image_transport names it); outputs are ``<namespace>/predictor/...``.
"""

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from eva_ros.topics import EVENTS, IMAGE_TRANSPORTS, PREDICTOR_NODE

ARGUMENTS = [
    DeclareLaunchArgument('namespace', default_value='',
                          description='namespace of the node and its inputs, e.g. drone1 '
                          '(default: none)'),
    DeclareLaunchArgument('model', default_value='',
                          description='shipped model (evs, evs-int8, rgb, fusion, fusion-int8, '
                          'track-evs, track-fusion) or a .pt / .onnx path; default: the '
                          "params file's (track-evs in the shipped one)"),
    DeclareLaunchArgument('use_sim_time', default_value='false', choices=['true', 'false'],
                          description='take time from /clock (a bag replay)'),
    DeclareLaunchArgument('params_file',
                          default_value=PathJoinSubstitution(
                              [FindPackageShare('eva_ros'), 'config', 'predictor.yaml']),
                          description='ROS 2 parameters file for the predictor'),
    DeclareLaunchArgument('events_topic', default_value=EVENTS.node_name,
                          description='event_camera_msgs/EventPacket input (relative names '
                          'are in the namespace)'),
    DeclareLaunchArgument('images_topic', default_value=IMAGE_TRANSPORTS['raw'].node_name,
                          description='sensor_msgs/Image input of RGB models; with '
                          'image_transport compressed, this + /compressed'),
    DeclareLaunchArgument('image_transport', default_value='',
                          description='raw or compressed (JPEG / PNG sensor_msgs/'
                          "CompressedImage); default: the params file's (raw in the shipped "
                          'one)'),
]


def predictor(context: LaunchContext) -> list[Node]:
    """The node, once the arguments are known: ``model`` and ``image_transport`` are
    passed only when given, so that the params file's hold otherwise."""
    overrides = {'use_sim_time': LaunchConfiguration('use_sim_time')}
    model = LaunchConfiguration('model').perform(context)
    if model:
        overrides['model'] = model
    transport = LaunchConfiguration('image_transport').perform(context)
    if transport:
        overrides['image_transport'] = transport
    images = LaunchConfiguration('images_topic')
    return [Node(
        package='eva_ros', executable='predictor', name=PREDICTOR_NODE,
        namespace=LaunchConfiguration('namespace'),
        parameters=[LaunchConfiguration('params_file'), overrides],
        remappings=[(EVENTS.node_name, LaunchConfiguration('events_topic')),
                    (IMAGE_TRANSPORTS['raw'].node_name, images),
                    # image_transport's name for the compressed frames: base + /compressed
                    (IMAGE_TRANSPORTS['compressed'].node_name, [images, '/compressed'])],
        output='screen', emulate_tty=True)]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([*ARGUMENTS, OpaqueFunction(function=predictor)])
