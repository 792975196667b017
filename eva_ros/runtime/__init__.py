"""The nodes' engines without rclpy: the predictor's queues and worker, its diagnostics
(:mod:`eva_ros.runtime.diagnostics`), the bag player."""

from eva_ros._exports import lazy_exports

__all__, __getattr__ = lazy_exports(__name__, {
    'Engine': 'engine', 'PredictorConfig': 'engine', 'Prediction': 'engine',
    'load_model': 'engine',
    'Player': 'player', 'PlaybackClock': 'player', 'ReplayConfig': 'player',
})
