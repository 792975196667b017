"""Integer (int8) ONNX graphs of the models (EVS, RGB, fusion), run by ONNX Runtime's
integer kernels.

:func:`quantize_int8` makes an ONNX file that the predictor loads like any exported
model (``load_backend('OUT.onnx')``): same inputs and output, same ``eva_ros.*``
metadata, plus ``eva_ros.quantization`` saying how it was made. The command
``eva_ros int8 CKPT -o OUT.onnx [--calib CACHE_OR_NPY]`` and the calibration on a
dataset cache are in :mod:`eva_ros.learn.int8` (the cache is the learning stage's).

How (static post-training quantization, :func:`onnxruntime.quantization.quantize_static`):

1. The float graph of the checkpoint (:func:`eva_ros.models.export.export_bytes`; batch
   norm folded into the convolutions). An LSQ+ checkpoint is first baked: each weight
   replaced by its LSQ+-quantized value, the activation quantizers dropped.
2. Every AveragePool(2) is rewritten as the equivalent depthwise 2x2 stride-2
   convolution with weights 1/4 (exact in float): ONNX Runtime's QLinearAveragePool is
   a slow reference loop, its depthwise QLinearConv is not (106 us -> 14 us for the
   64x35x35 pool on this machine).
3. Static QDQ quantization: int8 weights per output channel, uint8 activations
   (u8 x s8 is what VNNI's vpdpbusd and AMX take), ranges calibrated (min-max) on
   the model's inputs (a dataset cache's training split; for the EVS model also an
   ``.npy`` file of event frames (:func:`calibration_frames`) or synthetic frames of a
   moving ball (:func:`synthetic_event_frames`)).
4. By default each branch's first block (the 1- or 3-channel convolution, its
   LeakyReLU and pool), the fusion model's self-attention over its two 16-d tokens and
   the output layer with the de-normalisation stay in float: a 9-deep int8 GEMM is
   slower than the float one (271 us vs 116 us here), the attention is a few hundred
   multiply-adds, and the output keeps full resolution in metres and seconds.
   ``first_last_float=False`` quantizes them too.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.models.checkpoint import Checkpoint, weights_digest
from eva_ros.models.config import ModelConfig
from eva_ros.models.spec import parse_compression

if TYPE_CHECKING:
    import onnx

Frames = np.ndarray | Mapping[str, np.ndarray]
"""Calibration or comparison inputs: event frames (N, k, s, s) of an events-only model,
or {input name: (N, C, s, s) float32} for any model."""

FORMATS = ('qdq', 'qoperator')
QUANT_META_KEY = 'eva_ros.quantization'


# ----------------------------------------------------------------------- calibration data
def synthetic_event_frames(n: int, channels: int = 1, size: int = 80, seed: int = 0,
                           full_scale: float = 16.0) -> np.ndarray:
    """``n`` event frames (n, channels, size, size) float32 in [-1, 1] that look like the
    sensor's: a ball (a disc of 3 to 20 bins radius) moving 1 to 6 bins in the window
    gives ON counts on its leading edge and OFF on its trailing edge (or the reverse),
    4 to 24 events per bin; plus sparse +-1..3 noise. Scaled like
    :func:`eva_ros.stream.windows.scale_counts`: clip(count / full_scale, -1, 1).
    """
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    out = np.zeros((n, channels, size, size), np.float32)
    for i in range(n):
        c = rng.uniform(0, size, 2)
        v = rng.uniform(-1, 1, 2)
        v *= rng.uniform(1, 6) / max(float(np.linalg.norm(v)), 1e-6)
        r = rng.uniform(3, 20)
        gain = rng.integers(4, 25) * rng.choice((-1, 1))
        for ch in range(channels):  # stacked windows: the ball moves on
            a = c + ch * v
            b = a + v
            old = (yy - a[0]) ** 2 + (xx - a[1]) ** 2 < r * r
            new = (yy - b[0]) ** 2 + (xx - b[1]) ** 2 < r * r
            counts = gain * (new & ~old).astype(np.int32) - gain * (old & ~new).astype(np.int32)
            noise = (rng.random((size, size)) < 0.02) * rng.integers(-3, 4, (size, size))
            out[i, ch] = np.clip((counts + noise) / full_scale, -1.0, 1.0)
    return out


def calibration_frames(source: str | os.PathLike | None, cfg: ModelConfig, n: int = 256,
                       seed: int = 0) -> tuple[np.ndarray, str]:
    """(event frames (m, k, s, s) float32, description) for calibration, m <= n.

    ``source``: an ``.npy`` file of frames (N, k, s, s) or (N, s, s), or None for
    :func:`synthetic_event_frames`. (Windows of a dataset cache:
    :func:`eva_ros.learn.int8.calibration_inputs`.)

    Raises:
        ConfigError: unreadable file or wrong shape.
    """
    k, s = cfg.windows_stacked, cfg.in_size
    if source is None:
        return synthetic_event_frames(n, k, s, seed), f'{n} synthetic ball frames'
    path = Path(source)
    try:
        frames = np.load(path, mmap_mode='r')
    except (OSError, ValueError) as exc:
        raise ConfigError(f'cannot read calibration frames {str(path)!r}: {exc}') from None
    if frames.ndim == 3:
        frames = frames[:, None]
    if frames.ndim != 4 or frames.shape[1:] != (k, s, s):
        raise ConfigError(f'calibration frames {str(path)!r} have shape {tuple(frames.shape)}; '
                          f'expected (N, {k}, {s}, {s})')
    frames = np.asarray(frames[:n], np.float32)
    return frames, f'{len(frames)} frames of {path.name}'


# ------------------------------------------------------------------------------ graph
def float_checkpoint(ckpt: Checkpoint) -> Checkpoint:
    """``ckpt`` itself if it is a float model; an LSQ+ checkpoint baked to a float one
    (weights replaced by their quantized values, activation quantizers dropped).

    Raises:
        ConfigError: a binary or DoReFa checkpoint (no int8 form).
    """
    import torch

    from eva_ros.models.build import build_model
    from eva_ros.models.compress.layers import QuantConv2d, QuantLinear
    from eva_ros.models.compress.quantizers import LsqPlusQuantizer

    spec = parse_compression(ckpt.config.compression)
    if spec is None:
        return ckpt
    if spec.method != 'lsq+':
        raise ConfigError(f'an int8 graph needs a float or LSQ+ checkpoint, got {spec}')
    model = ckpt.build()
    float_cfg = dataclasses.replace(ckpt.config, compression='')
    plain = build_model(float_cfg)
    state = {}
    with torch.no_grad():
        for name, module in model.named_modules():
            if isinstance(module, QuantConv2d | QuantLinear):
                assert isinstance(module.weight_quant, LsqPlusQuantizer)
                state[f'{name}.weight'] = module.weight_quant(module.weight).detach().clone()
        for key, value in model.state_dict().items():
            if '.weight_quant.' not in key and '.act_quant.' not in key:
                state.setdefault(key, value)
    plain.load_state_dict(state, strict=True)
    return Checkpoint(config=float_cfg, norm=ckpt.norm, state_dict=state,
                      weights_sha256=weights_digest(state), data_manifest=ckpt.data_manifest,
                      metrics=ckpt.metrics, info=ckpt.info, path=ckpt.path)


def pools_to_depthwise(model: onnx.ModelProto) -> onnx.ModelProto:
    """Rewrite every AveragePool (2x2, stride 2, no padding) of an ONNX model in place
    as a depthwise Conv with weights 1/4 (the same function, exactly)."""
    from onnx import helper, numpy_helper, shape_inference

    inferred = shape_inference.infer_shapes(model)
    channels = {vi.name: vi.type.tensor_type.shape.dim[1].dim_value
                for vi in [*inferred.graph.value_info, *inferred.graph.input]
                if len(vi.type.tensor_type.shape.dim) == 4}
    nodes = []
    for node in model.graph.node:
        attrs = {a.name: helper.get_attribute_value(a) for a in node.attribute}
        if (node.op_type != 'AveragePool' or list(attrs.get('kernel_shape', [])) != [2, 2]
                or list(attrs.get('strides', [])) != [2, 2] or any(attrs.get('pads', [0]))
                or not channels.get(node.input[0])):
            nodes.append(node)
            continue
        c = channels[node.input[0]]
        weight = numpy_helper.from_array(np.full((c, 1, 2, 2), 0.25, np.float32),
                                         f'{node.name}_depthwise_weight')
        model.graph.initializer.append(weight)
        nodes.append(helper.make_node('Conv', [node.input[0], weight.name], list(node.output),
                                      name=node.name, group=c, kernel_shape=[2, 2],
                                      strides=[2, 2]))
    del model.graph.node[:]
    model.graph.node.extend(nodes)
    return model


def _float_nodes(model: onnx.ModelProto) -> list[str]:
    """Names of the nodes kept in float: each input's first block (its convolution, then
    everything up to the next real convolution of that branch) and, from the output
    layer (the last Gemm) or the attention (the first MatMul: 2 tokens of 16, no gain
    in int8), whichever comes first, to the end."""
    nodes = list(model.graph.node)
    consumers: dict[str, list[int]] = {}
    for i, n in enumerate(nodes):
        for name in n.input:
            consumers.setdefault(name, []).append(i)
    keep: list[int] = []
    for graph_input in model.graph.input:
        first = [i for i in consumers.get(graph_input.name, []) if nodes[i].op_type == 'Conv']
        if not first:
            continue
        i = first[0]
        keep.append(i)
        while True:  # follow the branch while it is a chain of non-conv (or pool) nodes
            nxt = consumers.get(nodes[i].output[0], [])
            if len(nxt) != 1 or (nodes[nxt[0]].op_type == 'Conv' and not _is_pool(nodes[nxt[0]])):
                break
            i = nxt[0]
            keep.append(i)
    gemms = [i for i, n in enumerate(nodes) if n.op_type == 'Gemm']
    matmuls = [i for i, n in enumerate(nodes) if n.op_type == 'MatMul']
    tail = min([*gemms[-1:], *matmuls[:1]], default=len(nodes))
    keep += range(tail, len(nodes))
    return [nodes[i].name for i in sorted(set(keep))]


def _is_pool(node: onnx.NodeProto) -> bool:
    """A pool rewritten by :func:`pools_to_depthwise`."""
    return node.op_type == 'Conv' and node.input[1].endswith('_depthwise_weight')


def quantize_int8(ckpt: Checkpoint, frames: Frames, *, fmt: str = 'qdq',
                  first_last_float: bool = True,
                  per_channel: bool = True, depthwise_pools: bool = True,
                  description: str = '') -> bytes:
    """The int8 ONNX model of ``ckpt`` as bytes, calibrated on ``frames``: event frames
    (N, k, s, s) for an events-only model, or {input name: (N, C, s, s)} for any model
    (EVS, RGB, fusion; see :func:`eva_ros.learn.int8.calibration_inputs`).

    ``first_last_float``, ``depthwise_pools``: steps 4 and 2 of the module docstring.

    Raises:
        ConfigError: unknown format, missing inputs, no frames, or a binary checkpoint.
        ModelLoadError: onnxruntime or onnx is missing.
    """
    if fmt not in FORMATS:
        raise ConfigError(f'unknown int8 format {fmt!r}; expected one of {FORMATS}')
    inputs = _as_inputs(ckpt.config, frames)
    if min(len(v) for v in inputs.values()) == 0:
        raise ConfigError('int8 calibration needs at least one frame, got none')
    try:
        import onnx
        from onnxruntime.quantization import (
            CalibrationDataReader,
            CalibrationMethod,
            QuantFormat,
            QuantType,
            quantize_static,
        )
        from onnxruntime.quantization.shape_inference import quant_pre_process
    except ImportError:
        raise ModelLoadError('int8 export needs onnx and onnxruntime '
                             '(pip install onnx onnxruntime)') from None
    from eva_ros.models.export import export_bytes

    base = float_checkpoint(ckpt)
    model = onnx.load_from_string(export_bytes(base))
    if depthwise_pools:
        pools_to_depthwise(model)
    meta = {p.key: p.value for p in model.metadata_props}
    exclude = _float_nodes(model) if first_last_float else []

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._i = 0

        def get_next(self) -> dict[str, np.ndarray] | None:
            i, self._i = self._i, self._i + 1
            if i >= len(inputs[ckpt.config.input_names[0]]):
                return None
            return {name: np.asarray(v[i:i + 1], np.float32) for name, v in inputs.items()}

    with tempfile.TemporaryDirectory(prefix='eva_int8_') as tmp:
        raw, src, dst = (Path(tmp, f'{n}.onnx') for n in ('float', 'shaped', 'int8'))
        onnx.save(model, raw)
        # shapes only: the graph optimisation would rename the nodes kept in float
        quant_pre_process(str(raw), str(src), skip_optimization=True)
        quantize_static(str(src), str(dst), Reader(),
                        quant_format=QuantFormat.QDQ if fmt == 'qdq' else QuantFormat.QOperator,
                        per_channel=per_channel, activation_type=QuantType.QUInt8,
                        weight_type=QuantType.QInt8, calibrate_method=CalibrationMethod.MinMax,
                        nodes_to_exclude=exclude)
        qmodel = onnx.load(dst)
    del qmodel.metadata_props[:]
    meta[QUANT_META_KEY] = (
        f'int8 static {fmt.upper()} (onnxruntime), s8 weights per '
        f'{"channel" if per_channel else "tensor"}, u8 activations, min-max calibration on '
        f'{description or f"{len(next(iter(inputs.values())))} frames"}; '
        f'{"first block and output layer float" if first_last_float else "all layers int8"}'
        + (f'; from {ckpt.config.compression}' if base is not ckpt else ''))
    for key, value in meta.items():
        entry = qmodel.metadata_props.add()
        entry.key, entry.value = key, value
    return qmodel.SerializeToString()


def _input_dict(frames: Frames) -> Mapping[str, np.ndarray]:
    """{input name: array} from an events array (an events-only model) or a dict."""
    return {'events': frames} if isinstance(frames, np.ndarray) else frames


def _as_inputs(cfg: ModelConfig, frames: Frames) -> dict[str, np.ndarray]:
    """:func:`_input_dict` of ``frames``, checked to hold every input of the model."""
    inputs = _input_dict(frames)
    missing = [n for n in cfg.input_names if n not in inputs]
    if missing:
        raise ConfigError(f'int8 calibration of {cfg.name} needs inputs {list(cfg.input_names)}'
                          f', got {sorted(inputs)}')
    return {n: inputs[n] for n in cfg.input_names}


def compare_outputs(float_model: bytes | str | os.PathLike, int8_model: bytes | str | os.PathLike,
                    frames: Frames) -> dict[str, float]:
    """Max and mean |int8 - float| of the outputs over ``frames`` (y, z m; ttc s): event
    frames, or {input name: array} as for :func:`quantize_int8`."""
    import onnxruntime as ort

    feed = {n: np.asarray(v, np.float32) for n, v in _input_dict(frames).items()}

    def run(model: bytes | str | os.PathLike) -> np.ndarray:
        src = model if isinstance(model, bytes) else str(model)
        sess = ort.InferenceSession(src, providers=['CPUExecutionProvider'])
        names = {i.name for i in sess.get_inputs()}
        out: np.ndarray = sess.run(['prediction'],
                                   {n: v for n, v in feed.items() if n in names})[0]
        return out

    diff = np.abs(run(float_model) - run(int8_model))
    return {'max_yz_m': float(diff[:, :2].max()), 'mean_yz_m': float(diff[:, :2].mean()),
            'max_ttc_s': float(diff[:, 2].max()), 'mean_ttc_s': float(diff[:, 2].mean()),
            **{f'max_{i}': float(diff[:, i].max()) for i in range(diff.shape[1])}}
