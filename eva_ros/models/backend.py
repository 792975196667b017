"""Inference backends behind one small interface: ONNX Runtime, OpenVINO, torch.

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

Backends (:data:`BACKENDS`):
- ``'onnxruntime'``: an ``.onnx`` file from ``eva_ros export``, or a ``.pt``
  checkpoint (its sibling ``.onnx`` when that was exported from the same weights, as
  its metadata states and as its outputs on the export's probe input show, else
  exported in memory at load time, ~1 s).
- ``'openvino'``: the same graphs with OpenVINO on the CPU at the CPU's default
  inference precision: bf16 where the CPU has it (AMX, AVX-512 BF16), f16 on ARM
  CPUs that have it, f32 otherwise; ``'openvino-f32'``: at f32. The predictor's
  ``backend`` then names the precision in effect (``openvino-bf16``). An int8 graph's
  integer layers stay integer; its float layers run at that precision. A sibling
  ``.onnx`` is checked as for ONNX Runtime, at f32.
- ``'torch'``: a ``.pt`` checkpoint run eagerly (``torch.set_num_threads`` is set
  process-wide to ``threads``).
- ``'auto'``: a short probe at load (:func:`choose`) picks among the installed graph
  runtimes, ONNX Runtime and OpenVINO, at f32 and at OpenVINO's default precision: a
  lower precision only within :data:`PRECISION_TOL` of f32 on a probe, the fastest on
  the warm-up input; torch when neither runtime is installed.

An ``.onnx`` file is loaded without importing torch (the checkpoint and export
modules import it only in the functions that handle tensors): the int8 models start
in a fraction of the time and memory. A ``.pt`` checkpoint needs torch to be read.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import ModuleType, TracebackType
from typing import TYPE_CHECKING, Literal

import numpy as np

from eva_ros.errors import ConfigError, ModelLoadError
from eva_ros.models.config import ModelConfig, TargetNorm

if TYPE_CHECKING:
    import onnxruntime
    import openvino
    import torch

    from eva_ros.models.checkpoint import Checkpoint

BACKENDS = ('auto', 'onnxruntime', 'openvino', 'openvino-f32', 'torch')
"""Backend names (``load_backend``'s ``backend``, the predictor's ``backend`` parameter)."""
PRECISION_TOL = 1e-2
"""The largest difference from f32 that 'auto' allows a lower precision on its probe, as
the export's check measures it: 1 % of an output above 1 (a detector's px), 0.01 below
(m, s). The shipped collision predictors differ by 1e-3 to 6e-3 under bf16 (their test1
errors by less than 0.2 %); the ball detectors by 1e-2 to 3e-2, which refuses most."""
SWITCH_GAIN = 0.1
"""'auto' leaves the runtime before it in :func:`choose`'s order (ONNX Runtime first)
only for one at least this much faster (a fraction of its time a call)..."""
SWITCH_MIN_S = 1e-4
"""... and at least this much (s a call): a smaller gain is within a short probe's noise."""
PROBE_ROUNDS = 5
PROBE_CALLS = 3
"""The timing of 'auto': PROBE_ROUNDS rounds of PROBE_CALLS calls of each candidate in
turn (interleaved, so load from other processes hits all alike), after the probe's two."""


class Predictor:
    """Common part of the backends: input checking and the pre-allocated buffers.

    Attributes:
        backend: the runtime, as :data:`BACKENDS` names it, with the precision in effect
            for OpenVINO (``openvino-bf16``).
        precision: the runtime's floating-point precision: f32, or OpenVINO's bf16 / f16.
        chosen: why 'auto' chose this backend (one line; '' when it was asked for).
    """

    backend = ''
    precision = 'f32'
    weights_sha256 = ''
    chosen = ''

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

    def warm(self) -> None:
        """Run the graph once on the inputs of the last :meth:`predict` (zeros before
        the first), its output unused: its weights and code come back into the caches
        (the predictor's ``prewarm_ms``)."""
        self._run()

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
        _check_ports([_Port(i.name, list(i.shape), i.type) for i in session.get_inputs()],
                     [_Port(o.name, list(o.shape), o.type) for o in session.get_outputs()],
                     config, source)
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


class OpenVinoPredictor(Predictor):
    """OpenVINO on the CPU: the graph made batch 1 and compiled for one stream of
    ``threads`` threads, at ``precision`` (None: the CPU's default); the request's input
    and output tensors are the numpy buffers (shared, not copied). ``predict_batch``
    runs the batch-1 graph sample by sample: what a batch gives is what the node gets."""

    backend = 'openvino'

    def __init__(self, model: openvino.Model, config: ModelConfig, norm: TargetNorm,
                 source: str, weights_sha256: str, threads: int,
                 precision: str | None) -> None:
        super().__init__(config, norm, source)
        self.weights_sha256 = weights_sha256
        _check_ports([_ov_port(p) for p in model.inputs], [_ov_port(p) for p in model.outputs],
                     config, source)
        ov = _openvino()
        props: dict[str, object] = {'INFERENCE_NUM_THREADS': threads, 'NUM_STREAMS': 1,
                                    'PERFORMANCE_HINT': 'LATENCY',
                                    # the node's threads are its own to place
                                    'ENABLE_CPU_PINNING': False}
        if precision:
            props['INFERENCE_PRECISION_HINT'] = precision
        try:
            model.reshape({name: list(buf.shape) for name, buf in self._inputs.items()})
            compiled = _ov_core().compile_model(model, 'CPU', props)
            self._request: openvino.InferRequest | None = compiled.create_infer_request()
            for name, buf in self._inputs.items():
                self._request.set_tensor(name, ov.Tensor(buf, shared_memory=True))
            self._request.set_tensor('prediction', ov.Tensor(self._output, shared_memory=True))
        except RuntimeError as exc:  # OpenVINO's errors are RuntimeErrors of its wording
            raise ModelLoadError(f'OpenVINO cannot run ONNX file {source!r}: '
                                 f'{_ov_reason(exc)}') from None
        self.precision = compiled.get_property('INFERENCE_PRECISION_HINT').get_type_name()
        self.backend = f'openvino-{self.precision}'

    def _run(self) -> None:
        self._live().infer()

    def _run_batch(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
        request = self._live()
        n = len(next(iter(feeds.values())))
        out = np.empty((n, self._output.shape[1]), np.float32)
        for i in range(n):
            for name, arr in feeds.items():
                self._inputs[name][0] = arr[i]
            request.infer()
            out[i] = self._output[0]
        return out

    def _live(self) -> openvino.InferRequest:
        if self._request is None:  # as a closed file: a use after close is a bug of the caller
            raise ValueError(f'{self!r} is closed')
        return self._request

    def close(self) -> None:
        self._request = None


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


@dataclasses.dataclass(frozen=True)
class _Port:
    """An input or output of a graph as a runtime states it: its name, its shape (an
    int per fixed size, a name for a symbolic one) and its type as ONNX names it
    (``tensor(float)``)."""

    name: str
    shape: list[int | str]
    type: str


def _check_ports(inputs: Sequence[_Port], outputs: Sequence[_Port], config: ModelConfig,
                 source: str) -> None:
    """Raise ModelLoadError unless the graph's inputs are the config's and
    :func:`_check_inputs` and :func:`_check_output` pass."""
    names = tuple(i.name for i in inputs)
    if sorted(names) != sorted(config.input_names):
        raise ModelLoadError(f'ONNX file {source!r} has inputs {names}, its config says '
                             f'{config.input_names}')
    _check_inputs(inputs, config, source)
    _check_output(outputs, config, source)


def _check_inputs(inputs: Sequence[_Port], config: ModelConfig, source: str) -> None:
    """Raise ModelLoadError unless each input of the graph is float32 of the shape its
    metadata says, (batch, C, H, W) (a symbolic size is taken on trust): metadata of
    another model on a graph would otherwise fail at the first run."""
    for i in inputs:
        want = config.input_shape(i.name)
        if len(i.shape) != 4 or any(isinstance(got, int) and got != w
                                    for got, w in zip(i.shape[1:], want)):
            raise ModelLoadError(f'ONNX file {source!r} has input {i.name} of shape {i.shape}, '
                                 f'its metadata ({config.name}) says (batch, '
                                 f'{", ".join(map(str, want))})')
        if i.type != 'tensor(float)':
            raise ModelLoadError(f'ONNX file {source!r} has input {i.name} of type {i.type}, '
                                 'eva_ros feeds tensor(float)')


def _check_output(outputs: Sequence[_Port], config: ModelConfig, source: str) -> None:
    """Raise ModelLoadError unless the graph's output ``prediction`` has one column per
    name of ``config.outputs`` (a symbolic width is taken on trust)."""
    outs = {o.name: o.shape for o in outputs}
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


def openvino_available() -> bool:
    try:
        _openvino()
    except ImportError:
        return False
    return True


def _openvino() -> ModuleType:
    """The openvino module, imported with its usage telemetry off unless the environment
    says otherwise: importing it sends an event to the vendor's analytics by default, and
    a robot's inference node has no business calling out."""
    os.environ.setdefault('OPENVINO_TELEMETRY_OPTOUT', '1')
    import openvino

    return openvino


@functools.cache
def _ov_core() -> openvino.Core:
    core: openvino.Core = _openvino().Core()
    return core


def load_backend(path: str | os.PathLike, backend: str = 'auto', threads: int = 1,
                 expect: Mapping[str, object] | None = None,
                 log: Callable[[str], None] | None = None) -> Predictor:
    """A :class:`Predictor` for a checkpoint (.pt) or an exported model (.onnx).

    ``expect`` maps config fields to required values (e.g. ``{'windows_stacked': 1}``);
    ``log`` is given 'auto''s one-line reason for its choice (also the predictor's
    ``chosen``).

    Raises:
        ConfigError: unknown backend name or threads < 1.
        ModelLoadError: missing or mismatched file, or the backend is not installed.
    """
    if backend not in BACKENDS:
        raise ConfigError(f'unknown backend {backend!r}; expected one of {BACKENDS}')
    if threads < 1:
        raise ConfigError(f'threads must be >= 1, got {threads!r}')
    path = Path(path)
    runtimes = _runtimes(backend)
    if not runtimes:
        if path.suffix == '.onnx':
            if backend == 'torch':
                raise ModelLoadError(f'{str(path)!r} is an ONNX file: the torch backend reads '
                                     'checkpoints (.pt); give one, or another backend')
            raise ModelLoadError(f'{str(path)!r} is an ONNX file: it needs onnxruntime or '
                                 'openvino, neither is installed; give the .pt checkpoint for '
                                 'the torch backend')
        from eva_ros.models.checkpoint import load_checkpoint

        return TorchPredictor(load_checkpoint(path, expect), threads)

    ckpt = None
    if path.suffix == '.onnx':
        if not path.is_file():
            raise ModelLoadError(f'ONNX file {str(path)!r} does not exist')
        graph: bytes | str = str(path)
    else:
        from eva_ros.models.checkpoint import load_checkpoint
        from eva_ros.models.export import export_bytes

        ckpt = load_checkpoint(path, expect)
        sibling = path.with_suffix('.onnx')
        graph = str(sibling) if sibling.exists() else export_bytes(ckpt)
    source = graph if isinstance(graph, str) else str(path)
    sibling_of = ckpt if isinstance(graph, str) else None  # a sibling is checked against it
    opened: list[Predictor] = []
    failed: list[tuple[str, ModelLoadError]] = []
    try:
        for runtime in runtimes:
            try:
                opened.append(_open(runtime, graph, source, threads, expect))
            except ModelLoadError as exc:  # 'auto' goes on with the others
                failed.append((runtime, exc))
        if failed and (backend != 'auto' or not opened):
            raise failed[0][1]
        skipped = [f'{runtime} could not load it: {exc}' for runtime, exc in failed]
        lower = [p for p in opened if p.precision != 'f32']
        if lower and (backend == 'auto' or sibling_of):  # f32 of the same graph to check with
            opened.append(_open('openvino-f32', graph, source, threads, expect))
        if sibling_of is not None:
            _check_sibling(next(p for p in opened if p.precision == 'f32'), sibling_of, path)
        pred = choose(opened, log, skipped) if backend == 'auto' else opened[0]
    except BaseException:
        for p in opened:
            p.close()
        raise
    for p in opened:
        if p is not pred:
            p.close()
    return pred


def _runtimes(backend: str) -> tuple[str, ...]:
    """The graph runtimes ``backend`` names (for 'auto': those installed; none: torch).

    Raises:
        ModelLoadError: the runtime named is not installed.
    """
    if backend == 'torch':
        return ()
    if backend == 'auto':
        return tuple(name for name, have in (('onnxruntime', onnxruntime_available()),
                                             ('openvino', openvino_available())) if have)
    if backend == 'onnxruntime' and not onnxruntime_available():
        raise ModelLoadError("backend 'onnxruntime' requested but onnxruntime is not installed "
                             "(pip install onnxruntime, or use backend 'torch')")
    if backend.startswith('openvino') and not openvino_available():
        raise ModelLoadError(f'backend {backend!r} requested but openvino is not installed '
                             "(pip install openvino, or use backend 'onnxruntime')")
    return (backend,)


def _open(runtime: str, graph: bytes | str, source: str, threads: int,
          expect: Mapping[str, object] | None) -> Predictor:
    """The ONNX model ``graph`` (a file or bytes) in ``runtime`` (a graph backend of
    :data:`BACKENDS`), its eva_ros metadata read and checked against ``expect``."""
    from eva_ros.models.export import read_metadata

    if runtime == 'onnxruntime':
        session = _ort_session(graph, threads, source)
        cfg, norm, digest = read_metadata(session.get_modelmeta().custom_metadata_map, source)
        _check_expect(cfg, expect, source)
        return OrtPredictor(session, cfg, norm, source, digest)
    model = _ov_model(graph, source)
    framework = model.get_rt_info()['framework'] if model.has_rt_info(['framework']) else {}
    meta = {key: value.astype(str) for key, value in framework.items()}
    cfg, norm, digest = read_metadata(meta, source)
    _check_expect(cfg, expect, source)
    return OpenVinoPredictor(model, cfg, norm, source, digest, threads,
                             None if runtime == 'openvino' else runtime.removeprefix('openvino-'))


def _check_expect(cfg: ModelConfig, expect: Mapping[str, object] | None, source: str) -> None:
    for key, want in (expect or {}).items():
        if getattr(cfg, key, object()) != want:
            raise ModelLoadError(f'ONNX file {source!r} has {key}='
                                 f'{getattr(cfg, key, None)!r}, expected {want!r}')


def _check_sibling(pred: Predictor, ckpt: Checkpoint, path: Path) -> None:
    """Raise ModelLoadError unless the sibling graph ``pred`` (run at f32) was exported
    from the checkpoint at ``path``, as its metadata states, and gives its outputs on
    the export's probe: the stated digest is only metadata (a graph whose weights were
    edited keeps it)."""
    from eva_ros.models.export import CHECK_ATOL, probe_difference

    if pred.weights_sha256 != ckpt.weights_sha256:
        raise ModelLoadError(f'{pred.source!r} was exported from other weights than '
                             f'{str(path)!r}; re-export it with eva_ros export')
    diff = probe_difference(ckpt, lambda feeds: pred.predict_batch(**feeds))
    if not diff < CHECK_ATOL:  # NaN (non-finite or other-shaped outputs) fails too
        raise ModelLoadError(f'{pred.source!r} states the weights of {str(path)!r} but differs '
                             f'from them by {diff:.2e} on a probe input; re-export it with '
                             'eva_ros export (or remove it)')


def choose(candidates: Sequence[Predictor], log: Callable[[str], None] | None = None,
           notes: Sequence[str] = ()) -> Predictor:
    """The candidate 'auto' runs (``chosen`` set to why, with ``notes``, also given to
    ``log``): of those at f32 and those at a lower precision within :data:`PRECISION_TOL`
    of the same runtime at f32 on the probe (the warm-up input and :func:`probe_window`),
    the fastest on the warm-up input, a candidate replacing one before it only when
    faster by :data:`SWITCH_GAIN` and :data:`SWITCH_MIN_S`. The candidates are of one
    graph."""
    from eva_ros.models.export import output_difference

    cfg = candidates[0].config
    warm = {n: np.zeros(cfg.input_shape(n), np.float32) for n in cfg.input_names}
    probe = [warm, probe_window(cfg)]
    outs = [np.array([p.predict(**x) for x in probe]) for p in candidates]
    accepted, notes = [], list(notes)
    for p, out in zip(candidates, outs):
        if p.precision == 'f32':
            accepted.append(p)
            continue
        ref = next((o for q, o in zip(candidates, outs)
                    if type(q) is type(p) and q.precision == 'f32'), None)
        diff = float('nan') if ref is None else output_difference(out, ref)
        ok = diff <= PRECISION_TOL  # NaN (non-finite outputs) fails
        notes.append(f'{p.precision} {"within" if ok else "refused:"} {diff:.1e} of f32 on '
                     f'the probe (limit {PRECISION_TOL:.0e})')
        if ok:
            accepted.append(p)
    # one left: nothing to time (the probe's calls were its warm-up)
    times = _median_call_s(accepted, warm) if len(accepted) > 1 else [float('nan')]
    best = 0
    for i in range(1, len(accepted)):
        if (times[i] <= (1 - SWITCH_GAIN) * times[best]
                and times[best] - times[i] >= SWITCH_MIN_S):
            best = i
    pred = accepted[best]
    others = ', '.join(f'{p.backend} {t * 1e3:.2f} ms' for i, (p, t)
                       in enumerate(zip(accepted, times)) if i != best)
    timing = (f'{times[best] * 1e3:.2f} ms a call on the warm-up input (vs {others})' if others
              else 'the only candidate')
    pred.chosen = f'backend auto: {pred.backend}, {timing}' + ''.join(f'; {n}' for n in notes)
    if log is not None:
        log(pred.chosen)
    return pred


def _median_call_s(preds: Sequence[Predictor], inputs: Mapping[str, np.ndarray]) -> list[float]:
    times: list[list[float]] = [[] for _ in preds]
    for _ in range(PROBE_ROUNDS):
        for p, ts in zip(preds, times):
            for _ in range(PROBE_CALLS):
                t0 = time.perf_counter()
                p.predict(**inputs)
                ts.append(time.perf_counter() - t0)
    return [float(np.median(ts)) for ts in times]


def probe_window(cfg: ModelConfig) -> dict[str, np.ndarray]:
    """A fixed sample like a real window, for 'auto''s precision check: each event
    channel a ball-sized disc at 0.5 on an empty background with seeded sparse noise
    (3 % of pixels at +-0.25), the RGB frame that disc at 0.6 on a -0.2 background."""
    rng = np.random.default_rng(0)
    out = {}
    for name in cfg.input_names:
        c, h, w = cfg.input_shape(name)
        yy, xx = np.mgrid[:h, :w]
        disc = (yy - 0.45 * h) ** 2 + (xx - 0.6 * w) ** 2 < (0.08 * w) ** 2
        if name == 'rgb':
            x = np.full((c, h, w), -0.2, np.float32)
            x[:, disc] = 0.6
        else:
            x = np.zeros((c, h, w), np.float32)
            x[:, disc] = 0.5
            noise = rng.random((c, h, w)) < 0.03
            x[noise] = rng.choice(np.array([-0.25, 0.25], np.float32), int(noise.sum()))
        out[name] = x
    return out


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


def _ov_model(graph: bytes | str, source: str) -> openvino.Model:
    """The ONNX model ``graph`` (a file or bytes) read by OpenVINO's ONNX front end
    (only that one: reading by file name tries every framework's)."""
    front = _openvino().frontend.FrontEndManager().load_by_framework('onnx')
    try:
        model: openvino.Model = front.convert(
            front.load(io.BytesIO(graph) if isinstance(graph, bytes) else graph))
    except Exception as exc:  # the front end raises its own GeneralFailure, and RuntimeError
        raise ModelLoadError(f'ONNX file {source!r} is corrupt or not ONNX: '
                             f'{_ov_reason(exc)}') from None
    return model


def _ov_reason(exc: Exception) -> str:
    """The line of an OpenVINO message that says what went wrong (its other lines name
    the source files it passed through)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    said = [ln for ln in lines if not ln.startswith(('Exception from ', 'Check ',
                                                     'FrontEnd API failed'))]
    return (said or lines or [type(exc).__name__])[-1][:200]


_OV_TYPES = {'f32': 'float', 'f16': 'float16', 'f64': 'double', 'bf16': 'bfloat16'}


def _ov_port(port: openvino.Output) -> _Port:
    shape = port.get_partial_shape()
    dims: list[int | str] = ([d.get_length() if d.is_static else '?' for d in shape]
                             if shape.rank.is_static else [])
    kind = port.get_element_type().get_type_name()
    return _Port(port.get_any_name(), dims, f'tensor({_OV_TYPES.get(kind, kind)})')
