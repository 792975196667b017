"""Record in a checkpoint the event camera it was trained on, from its training cache.

    .venv/bin/python tools/record_training_camera.py CKPT [CKPT ...] --data data/cache

For checkpoints trained before ``ModelConfig.event_camera`` existed (``eva_ros train``
now records it): the cache must be the one the checkpoint names (its ``data_manifest``
is the cache's hash), and the camera is taken as training does
(:func:`eva_ros.learn.train.training_camera`). The weights, normalisation, metrics and
info are kept; the file is rewritten atomically. Export the ``.onnx`` (and int8) again
afterwards: their metadata carries the config.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from eva_ros.errors import ConfigError, EvaError, user_error


def record(path: str, data: str) -> str:
    """Rewrite ``path`` with its training camera; return what was recorded."""
    from eva_ros.learn.dataset import Cache
    from eva_ros.learn.train import training_camera
    from eva_ros.models.checkpoint import load_checkpoint, save_checkpoint

    ckpt = load_checkpoint(path)
    cache = Cache(data)
    if ckpt.data_manifest != cache.hash:
        raise ConfigError(f'{path!r} was trained on data {ckpt.data_manifest[:12]}, not on '
                          f'{data!r} ({cache.hash[:12]})')
    camera = training_camera(cache.recordings, ckpt.info.get('train_split', 'train'))
    if not camera:
        raise ConfigError(f'the training recordings of {data!r} do not share one camera')
    config = dataclasses.replace(ckpt.config, event_camera=camera)
    net = ckpt.build()
    save_checkpoint(path, net, config, ckpt.norm, data_manifest=ckpt.data_manifest,
                    metrics=ckpt.metrics, info=ckpt.info)
    again = load_checkpoint(path)
    if again.weights_sha256 != ckpt.weights_sha256:
        raise ConfigError(f'{path!r}: the weights changed on rewriting')
    return camera


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('checkpoints', nargs='+')
    p.add_argument('--data', required=True, help='the cache the checkpoints were trained on')
    args = p.parse_args(argv)
    try:
        for path in args.checkpoints:
            print(f'{path}: event_camera {record(path, args.data)}')
    except EvaError as exc:
        return user_error('record_training_camera', exc)
    return 0


if __name__ == '__main__':
    sys.exit(main())
