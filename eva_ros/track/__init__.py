"""The ball across windows: camera geometry, a drag-aware state estimator, collision prediction."""

from eva_ros._exports import lazy_exports

__all__, __getattr__ = lazy_exports(__name__, {
    'CameraModel': 'camera',
})
