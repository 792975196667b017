"""ROS 2 bags: the typestore, the one bag opener every command uses, poses, inspection."""

from eva_ros._exports import lazy_exports

__all__, __getattr__ = lazy_exports(__name__, {
    'typestore': 'types', 'EVENT_PACKET': 'types',
    'Bag': 'reader', 'Message': 'reader', 'Record': 'reader', 'TopicInfo': 'reader',
    'TopicQos': 'reader', 'select_topics': 'reader',
    'Poses': 'poses', 'PoseSeries': 'poses', 'read_poses': 'poses',
    'read_pose_series': 'poses',
    'summarise': 'inspect',
})
