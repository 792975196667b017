"""The ball across windows: camera geometry, a drag-aware state estimator, collision prediction."""

from eva_ros._exports import lazy_exports

__all__, __getattr__ = lazy_exports(__name__, {
    'CameraModel': 'camera',
    'BALL_RADIUS_M': 'flight',
    'DRAG_K': 'flight',
    'DRAG_K_STD': 'flight',
    'GRAVITY': 'flight',
    'closest': 'flight',
    'crossing': 'flight',
    'propagate': 'flight',
    'BallDetection': 'tracker',
    'BallTracker': 'tracker',
    'TRACK_STATES': 'tracker',
    'TrackEstimate': 'tracker',
    'TrackerConfig': 'tracker',
    'TrackerStats': 'tracker',
})
