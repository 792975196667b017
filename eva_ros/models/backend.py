"""Inference backends behind one small interface: ONNX Runtime when available, else torch.

>>> with load_backend('evs.pt') as model:              # doctest: +SKIP
...     y, z, ttc = model.predict(events=frame)          # frame: (1, 80, 80) float32

``predict`` takes one sample (batch 1): ``events`` (k, 80, 80) and/or ``rgb``
(3k, 80, 80), float32 (or float16/float64, converted) in [-1, 1], and returns the
model's outputs (``config.outputs``) as floats: for a collision predictor the
collision point y, z (m, drone frame) and the time to collision (s); for a ball
detector (``task='detect'``) the seven values of
:data:`eva_ros.models.config.DETECT_OUTPUTS` (visibility probability, centre, radius
and their standard deviations in sensor px). Inputs a model does not use are
ignored. Input and output buffers are allocated once (the output sized from the
config, checked against the ONNX graph); a call copies the arrays in and runs the
graph, nothing else.

Backends:
- ``'onnxruntime'``: an ``.onnx`` file from ``eva_ros export``, or a ``.pt``
  checkpoint (its sibling ``.onnx`` when that was exported from the same weights, as
  its metadata states and as its outputs on the export's probe input show, else
  exported in memory at load time, ~1 s).
- ``'torch'``: a ``.pt`` checkpoint run eagerly (``torch.set_num_threads`` is set
  process-wide to ``threads``).
- ``'auto'``: ONNX Runtime if it is installed, else torch.

An ``.onnx`` file is loaded without importing torch (the checkpoint and export
modules import it only in the functions that handle tensors): the int8 models start
in a fraction of the time and memory. A ``.pt`` checkpoint needs torch to be read.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Literal

import numpy as np

from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.models.config import ModelConfig, TargetNorm

if TYPE_CHECKING:
    import onnxruntime
    import torch

    from eva_ros.models.checkpoint import Checkpoint

BACKENDS = ('auto', 'onnxruntime', 'torch')
"""Backend names (``load_backend``'s ``backend``, the predictor's ``backend`` parameter)."""


class Predictor:
    """Common part of the backends: input checking and the pre-allocated buffers."""

    backend = ''
    weights_sha256 = ''

    def __init__(self, config: ModelConfig, norm: TargetNorm, source: str) -> None:
        self.config = config
        self.norm = norm
        self.source = source
        self._inputs = {n: np.zeros((1, *config.input_shape(n)), np.float32)
                        for n in config.input_names}
        self._output = np.zeros((1, len(config.outputs)), np.float32)

    @property
    def name(self) -> str:
        """e.g. ``fusion-50Hz``."""
        return self.config.name

    def predict(self, events: np.ndarray | None = None,
                rgb: np.ndarray | None = None) -> tuple[float, ...]:
        """The outputs (``config.outputs``: y m, z m, ttc s for a collision predictor,
        the seven detection values for a detector) for one sample; see the module
        docstring for shapes.

        Raises:
            ConfigError: a needed input is missing or has the wrong shape.
        """
        self._fill('events', events)
        self._fill('rgb', rgb)
        self._run()
        return tuple(self._output[0].tolist())

    def predict_batch(self, events: np.ndarray | None = None,
                      rgb: np.ndarray | None = None) -> np.ndarray:
        """(B, n) float32 array of the n outputs (``config.outputs``: y, z (m), ttc (s)
        for a collision predictor) for a batch (B, C, 80, 80).

        Raises:
            ConfigError: a needed input is missing or has the wrong shape.
        """
        feeds: dict[str, np.ndarray] = {}
        for name, arr in (('events', events), ('rgb', rgb)):
            if name not in self._inputs:
                continue
            want = self._inputs[name].shape[1:]
            if arr is None or arr.ndim != 4 or arr.shape[1:] != want:
                got = None if arr is None else tuple(arr.shape)
                raise ConfigError(f'{self.name} model needs {name} of shape (B, '
                                  f'{", ".join(map(str, want))}), got {got}')
            feeds[name] = np.ascontiguousarray(arr, dtype=np.float32)
        return self._run_batch(feeds)

    def _fill(self, name: str, arr: np.ndarray | None) -> None:
        buf = self._inputs.get(name)
        if buf is None:
            return
        if arr is None:
            raise ConfigError(f'{self.name} model needs {name} of shape {buf.shape[1:]}, got None')
        if arr.shape != buf.shape[1:] and arr.shape != buf.shape:
            raise ConfigError(f'{self.name} model needs {name} of shape {buf.shape[1:]}, '
                              f'got {tuple(arr.shape)}')
        np.copyto(buf, arr.reshape(buf.shape), casting='same_kind')

    def _run(self) -> None:
        raise NotImplementedError

    def _run_batch(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
        raise NotImplementedError

    def close(self) -> None:
        """Release the session (the object is unusable afterwards)."""

    def __enter__(self) -> Predictor:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> Literal[False]:
        self.close()
        return False

    def __repr__(self) -> str:
        return f'<{type(self).__name__} {self.name} backend={self.backend} from {self.source!r}>'


class OrtPredictor(Predictor):
    """ONNX Runtime session; inputs and output bound once to the numpy buffers."""

    backend = 'onnxruntime'

    def __init__(self, session: onnxruntime.InferenceSession, config: ModelConfig,
                 norm: TargetNorm, source: str, weights_sha256: str = '') -> None:
        super().__init__(config, norm, source)
        self.weights_sha256 = weights_sha256
        self._session = session
        names = tuple(i.name for i in self._session.get_inputs())
        if sorted(names) != sorted(config.input_names):
            raise ModelLoadError(f'ONNX file {source!r} has inputs {names}, its config says '
                                 f'{config.input_names}')
        _check_inputs(self._session, config, source)
        _check_output(self._session, config, source)
        self._binding = self._session.io_binding()
        for name, buf in self._inputs.items():
            self._binding.bind_cpu_input(name, buf)
        self._binding.bind_output('prediction', 'cpu', 0, np.float32, self._output.shape,
                                  self._output.ctypes.data)

    def _run(self) -> None:
        self._session.run_with_iobinding(self._binding)

    def _run_batch(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
        out: np.ndarray = self._session.run(['prediction'], feeds)[0]
        return out

    def close(self) -> None:
        self._binding = None
        self._session = None


class TorchPredictor(Predictor):
    """Eager torch, eval mode, inference_mode; tensors share the numpy buffers."""

    backend = 'torch'

    def __init__(self, ckpt: Checkpoint, threads: int = 1) -> None:
        import torch

        from eva_ros.models.nets import Denormalised

        super().__init__(ckpt.config, ckpt.norm, ckpt.path)
        torch.set_num_threads(threads)
        self._torch = torch
        self._model: torch.nn.Module | None = Denormalised(ckpt.build(), ckpt.norm).eval()
        self._tensors = [torch.from_numpy(self._inputs[n]) for n in ckpt.config.input_names]
        self._out = torch.from_numpy(self._output)

    def _run(self) -> None:
        with self._torch.inference_mode():
            self._out.copy_(self._net()(*self._tensors))

    def _run_batch(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
        torch = self._torch
        with torch.inference_mode():
            args = [torch.from_numpy(feeds[n]) for n in self.config.input_names]
            out: np.ndarray = self._net()(*args).numpy().copy()
            return out

    def _net(self) -> torch.nn.Module:
        if self._model is None:  # as a closed file: a use after close is a bug of the caller
            raise ValueError(f'{self!r} is closed')
        return self._model

    def close(self) -> None:
        self._model = None


def _check_inputs(session: onnxruntime.InferenceSession, config: ModelConfig,
                  source: str) -> None:
    """Raise ModelLoadError unless each input of the graph is float32 of the shape its
    metadata says, (batch, C, H, W) (a symbolic size is taken on trust): metadata of
    another model on a graph would otherwise fail at the first run."""
    for i in session.get_inputs():
        want = config.input_shape(i.name)
        shape = list(i.shape)
        if len(shape) != 4 or any(isinstance(got, int) and got != w
                                  for got, w in zip(shape[1:], want)):
            raise ModelLoadError(f'ONNX file {source!r} has input {i.name} of shape {shape}, '
                                 f'its metadata ({config.name}) says (batch, '
                                 f'{", ".join(map(str, want))})')
        if i.type != 'tensor(float)':
            raise ModelLoadError(f'ONNX file {source!r} has input {i.name} of type {i.type}, '
                                 'eva_ros feeds tensor(float)')


def _check_output(session: onnxruntime.InferenceSession, config: ModelConfig,
                  source: str) -> None:
    """Raise ModelLoadError unless the graph's output ``prediction`` has one column per
    name of ``config.outputs`` (a symbolic width is taken on trust)."""
    outs = {o.name: o.shape for o in session.get_outputs()}
    if 'prediction' not in outs:
        raise ModelLoadError(f'ONNX file {source!r} has no output named prediction (it has '
                             f'{sorted(outs)})')
    shape = outs['prediction']
    width = shape[-1] if shape else None
    if len(shape) != 2 or (isinstance(width, int) and width != len(config.outputs)):
        raise ModelLoadError(f'ONNX file {source!r} has an output of shape {shape}, its '
                             f'config says (batch, {len(config.outputs)}): '
                             f'{", ".join(config.outputs)}')


def onnxruntime_available() -> bool:
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def load_backend(path: str | os.PathLike, backend: str = 'auto', threads: int = 1,
                 expect: Mapping[str, object] | None = None) -> Predictor:
    """A :class:`Predictor` for a checkpoint (.pt) or an exported model (.onnx).

    ``expect`` maps config fields to required values (e.g. ``{'windows_stacked': 1}``).

    Raises:
        ConfigError: unknown backend name or threads < 1.
        ModelLoadError: missing or mismatched file, or the backend is not installed.
    """
    if backend not in BACKENDS:
        raise ConfigError(f'unknown backend {backend!r}; expected one of {BACKENDS}')
    if threads < 1:
        raise ConfigError(f'threads must be >= 1, got {threads!r}')
    path = Path(path)
    have_ort = onnxruntime_available()
    if backend == 'onnxruntime' and not have_ort:
        raise ModelLoadError("backend 'onnxruntime' requested but onnxruntime is not installed "
                             "(pip install onnxruntime, or use backend 'torch')")
    use_ort = backend == 'onnxruntime' or (backend == 'auto' and have_ort)
    if path.suffix == '.onnx':
        if not use_ort:
            raise ModelLoadError(f'{str(path)!r} is an ONNX file: it needs onnxruntime, which is '
                                 'not installed; give the .pt checkpoint for the torch backend')
        return _load_onnx(path, threads, expect)

    from eva_ros.models.checkpoint import load_checkpoint

    ckpt = load_checkpoint(path, expect)
    if not use_ort:
        return TorchPredictor(ckpt, threads)
    sibling = path.with_suffix('.onnx')
    if sibling.exists():
        pred = _load_onnx(sibling, threads, expect)
        if pred.weights_sha256 != ckpt.weights_sha256:
            pred.close()
            raise ModelLoadError(f'{str(sibling)!r} was exported from other weights than '
                                 f'{str(path)!r}; re-export it with eva_ros export')
        _check_sibling(pred, ckpt, sibling, path)
        return pred
    from eva_ros.models.export import export_bytes

    session = _ort_session(export_bytes(ckpt), threads, str(path))
    return OrtPredictor(session, ckpt.config, ckpt.norm, str(path), ckpt.weights_sha256)


def _check_sibling(pred: OrtPredictor, ckpt: Checkpoint, sibling: Path, path: Path) -> None:
    """Raise ModelLoadError (closing ``pred``) unless the sibling graph gives the
    checkpoint's outputs on the export's probe: its stated digest is only metadata (a
    graph whose weights were edited keeps it)."""
    from eva_ros.models.export import CHECK_ATOL, probe_difference

    diff = probe_difference(ckpt, lambda feeds: pred.predict_batch(**feeds))
    if not diff < CHECK_ATOL:  # NaN (non-finite or other-shaped outputs) fails too
        pred.close()
        raise ModelLoadError(f'{str(sibling)!r} states the weights of {str(path)!r} but differs '
                             f'from them by {diff:.2e} on a probe input; re-export it with '
                             'eva_ros export (or remove it)')


def _ort_session(model: bytes | str, threads: int,
                 source: str) -> onnxruntime.InferenceSession:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    try:
        return ort.InferenceSession(model, sess_options=opts, providers=['CPUExecutionProvider'])
    except Exception as exc:  # ORT raises its own exception types, not importable by name
        raise ModelLoadError(f'ONNX file {source!r} is corrupt or not ONNX: '
                             f'{str(exc).splitlines()[0][:200]}') from None


def _load_onnx(path: Path, threads: int, expect: Mapping[str, object] | None) -> OrtPredictor:
    from eva_ros.models.export import read_metadata

    if not path.is_file():
        raise ModelLoadError(f'ONNX file {str(path)!r} does not exist')
    session = _ort_session(str(path), threads, str(path))
    cfg, norm, digest = read_metadata(session.get_modelmeta().custom_metadata_map, str(path))
    for key, want in (expect or {}).items():
        if getattr(cfg, key, object()) != want:
            raise ModelLoadError(f'ONNX file {str(path)!r} has {key}='
                                 f'{getattr(cfg, key, None)!r}, expected {want!r}')
    return OrtPredictor(session, cfg, norm, str(path), digest)
