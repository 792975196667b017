"""ONNX export of a checkpoint, checked numerically against torch.

The exported graph includes the de-normalisation: its inputs are ``events``
(B, k, 80, 80) and/or ``rgb`` (B, 3k, 80, 80), float32 in [-1, 1]; its output
``prediction`` (B, 3) is y, z (m, drone frame) and ttc (s). The model's config,
normalisation and weights digest travel in the ONNX metadata (``eva_ros.*`` keys), so
an ONNX file is checked against its checkpoint like the checkpoint itself.

Reading the metadata (:func:`read_metadata`, what the ONNX backend calls) needs
neither torch nor onnx; exporting and checking import them when called.

Command: ``eva_ros export CKPT [-o OUT.onnx]`` (default: CKPT with suffix .onnx). The
graph is checked against torch (:func:`check_export`) before it is written: one that
differs by :data:`CHECK_ATOL` or more, or gives non-finite outputs, is not written, and
the command exits 1.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from eva_ros.errors import ConfigError, EvaError, ModelLoadError, user_error
from eva_ros.models.checkpoint import (
    FORMAT_VERSION,
    Checkpoint,
    atomic_write,
    check_finite,
    load_checkpoint,
)
from eva_ros.models.config import ModelConfig, TargetNorm

OUTPUT_NAME = 'prediction'
OPSET = 17
META_PREFIX = 'eva_ros.'
CHECK_ATOL = 1e-4


def export_bytes(ckpt: Checkpoint, opset: int = OPSET) -> bytes:
    """The ONNX model (with eva_ros metadata) for ``ckpt``, as bytes.

    Raises:
        ModelLoadError: the weights hold NaN or inf (checked here too: a checkpoint made
            in memory has not been through :func:`load_checkpoint`).
    """
    import onnx
    import torch

    from eva_ros.models.nets import Denormalised, example_inputs

    check_finite(ckpt.state_dict, ckpt.path or 'in memory')
    cfg = ckpt.config
    model = Denormalised(ckpt.build(), ckpt.norm).eval()
    buf = io.BytesIO()
    axes = {n: {0: 'batch'} for n in (*cfg.input_names, OUTPUT_NAME)}
    with warnings.catch_warnings():
        # the TorchScript exporter is deprecated but exact and needs no onnxscript
        warnings.simplefilter('ignore')
        # torch's annotation says a path, the TorchScript exporter also writes a file object
        torch.onnx.export(model, example_inputs(cfg), buf,  # type: ignore[arg-type]
                          input_names=list(cfg.input_names),
                          output_names=[OUTPUT_NAME], dynamic_axes=axes, opset_version=opset,
                          dynamo=False)
    proto = onnx.load_from_string(buf.getvalue())
    meta = {
        'format_version': str(FORMAT_VERSION),
        'config': json.dumps(cfg.to_dict(), sort_keys=True),
        'normalisation': json.dumps(ckpt.norm.to_dict()),
        'weights_sha256': ckpt.weights_sha256,
        'data_manifest': ckpt.data_manifest,
        'outputs': cfg.outputs_text,
    }
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = META_PREFIX + key, value
    proto.producer_name = 'eva_ros'
    proto.doc_string = f'eva_ros {cfg.name} collision predictor: y, z (m), ttc (s)'
    return proto.SerializeToString()


def export_onnx(ckpt: Checkpoint, path: str | os.PathLike, opset: int = OPSET) -> Path:
    """Write ``ckpt`` as ONNX to ``path`` atomically; returns the path."""
    return write_atomic(export_bytes(ckpt, opset), path)


def write_atomic(data: bytes, path: str | os.PathLike) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`eva_ros.models.checkpoint.atomic_write`)."""
    return atomic_write(path, lambda f: f.write(data))


def read_metadata(custom: Mapping[str, str],
                  where: str) -> tuple[ModelConfig, TargetNorm, str]:
    """(config, normalisation, weights digest) from an ONNX file's custom metadata.

    Raises:
        ModelLoadError: when the metadata is missing, from a newer format or invalid.
    """
    get = {k[len(META_PREFIX):]: v for k, v in custom.items() if k.startswith(META_PREFIX)}
    if 'config' not in get:
        raise ModelLoadError(f'ONNX file {where!r} has no eva_ros metadata; export it with '
                             "'eva_ros export'")
    version = int(get.get('format_version', '0') or 0)
    if not 1 <= version <= FORMAT_VERSION:
        raise ModelLoadError(f'ONNX file {where!r} has format version {version}; this eva_ros '
                             f'reads versions 1 to {FORMAT_VERSION}')
    try:
        cfg = ModelConfig.from_dict(json.loads(get['config']))
        norm = TargetNorm.from_dict(json.loads(get.get('normalisation', 'null')))
    except (ConfigError, ValueError, TypeError) as exc:
        raise ModelLoadError(f'ONNX file {where!r} has invalid eva_ros metadata: {exc}') from None
    return cfg, norm, get.get('weights_sha256', '')


def check_export(ckpt: Checkpoint, onnx_model: bytes | str | os.PathLike, batch: int = 4,
                 seed: int = 0) -> float:
    """Max difference between ONNX Runtime and torch on random inputs, in the outputs'
    units (m, s; px for a detector), relative to an output's magnitude where it is above 1
    (float32 carries ~7 digits: a centre at 300 px is good to ~3e-5 px, not to 1e-4 absolute).
    NaN when either gives a non-finite value.

    Raises:
        ModelLoadError: when onnxruntime is missing.
    """
    try:
        import onnxruntime as ort
    except ImportError:
        raise ModelLoadError('checking an ONNX export needs onnxruntime '
                             '(pip install onnxruntime)') from None
    src = onnx_model if isinstance(onnx_model, bytes) else str(onnx_model)
    session = ort.InferenceSession(src, providers=['CPUExecutionProvider'])
    return probe_difference(ckpt, lambda feeds: session.run([OUTPUT_NAME], feeds)[0], batch,
                            seed)


def probe_difference(ckpt: Checkpoint, run: Callable[[dict[str, np.ndarray]], np.ndarray],
                     batch: int = 4, seed: int = 0) -> float:
    """Max difference between ``run(feeds)`` (an ONNX graph: {input name: (batch, C, 80,
    80) float32} -> (batch, outputs)) and ``ckpt`` in torch on a fixed probe (seeded
    uniform inputs in [-1, 1]), measured as :func:`check_export` says; NaN when either
    gives a non-finite value (or ``run`` another shape). What the export gates on, and
    what the ONNX backend checks a checkpoint's sibling .onnx with."""
    import torch

    from eva_ros.models.nets import Denormalised

    cfg = ckpt.config
    rng = np.random.default_rng(seed)
    feeds = {n: rng.uniform(-1, 1, (batch, *cfg.input_shape(n))).astype(np.float32)
             for n in cfg.input_names}
    got = np.asarray(run(feeds))
    model = Denormalised(ckpt.build(), ckpt.norm).eval()
    with torch.no_grad():
        want = model(*(torch.from_numpy(feeds[n]) for n in cfg.input_names)).numpy()
    return output_difference(got, want)


def output_difference(got: np.ndarray, want: np.ndarray) -> float:
    """Max difference between two runs' outputs (batch, outputs), in the outputs' units
    (m, s; px for a detector), relative to ``want``'s magnitude where it is above 1; NaN
    when either holds a non-finite value or their shapes differ (what
    :func:`probe_difference` and the backends' start-up probe measure)."""
    got, want = np.asarray(got), np.asarray(want)
    if got.shape != want.shape or not (np.isfinite(got).all() and np.isfinite(want).all()):
        return float('nan')
    return float((np.abs(got - want) / np.maximum(1.0, np.abs(want))).max())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='eva_ros export', description=__doc__.split('\n')[0])
    parser.add_argument('checkpoint', help='checkpoint file (.pt)')
    parser.add_argument('-o', '--out', help='ONNX file to write (default: CHECKPOINT.onnx)')
    parser.add_argument('--opset', type=int, default=OPSET, help='ONNX opset (default %(default)s)')
    parser.add_argument('--no-check', action='store_true', help='skip the ONNX Runtime check')
    args = parser.parse_args(argv)
    try:
        ckpt = load_checkpoint(args.checkpoint)
        out = Path(args.out) if args.out else Path(args.checkpoint).with_suffix('.onnx')
        data = export_bytes(ckpt, args.opset)
        check = ''
        if not args.no_check:  # checked before it is written: a bad graph never lands
            diff = check_export(ckpt, data)
            if not diff < CHECK_ATOL:  # NaN (non-finite outputs) fails too
                print(f'eva_ros export: ONNX differs from torch by {diff:.2e} (limit '
                      f'{CHECK_ATOL:.0e}); {out} not written', file=sys.stderr)
                return 1
            check = f'; max abs diff vs torch {diff:.1e}'
        write_atomic(data, out)
        print(f'wrote {out} ({out.stat().st_size / 1e6:.2f} MB, {ckpt.config.name}){check}')
    except EvaError as exc:
        return user_error('eva_ros export', exc)
    return 0
