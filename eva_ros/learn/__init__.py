"""Learning from recordings: labels, the window cache, training, evaluation, the baseline."""

from eva_ros._exports import lazy_exports

__all__, __getattr__ = lazy_exports(__name__, {
    'find_collision': 'labels', 'label_windows': 'labels',
    'Cache': 'dataset', 'build_cache': 'dataset',
    'TrainConfig': 'train', 'train': 'train',
    'evaluate': 'evaluate', 'visibility_bound': 'evaluate',
    'predict_cache': 'baseline',
})
