"""Model configuration: one frozen dataclass, saved inside every checkpoint.

Inference rebuilds the network from the config stored in the checkpoint, never from
command-line defaults. The config also records the input contract the model was
trained on (window length and count, sensor geometry, how event frames and images
were scaled), so that a consumer can refuse a model that does not match its input.

Targets are normalised for training with :class:`TargetNorm` (min-max to [-1, 1] per
output, ranges stored in the checkpoint) and de-normalised to metres and seconds on
the way out.

A ball detector (``task='detect'``) is the same network with a wider output layer: per
window, whether the event camera sees the ball, where its centre is on the sensor and
its apparent radius, with a standard deviation for each of the three. Its raw outputs
(:data:`DETECT_RAW`) are decoded to sensor pixels (:data:`DETECT_OUTPUTS`) by
:class:`DetectionCoding`, inside the checkpoint's wrapper and the ONNX graph as the
regression models' de-normalisation is.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar, overload

from eva_ros.errors import ConfigError
from eva_ros.models.spec import CompressionSpec

if TYPE_CHECKING:
    import numpy as np
    import torch
    from numpy.typing import ArrayLike

_ArrayT = TypeVar('_ArrayT', 'np.ndarray', 'torch.Tensor')

MODALITIES = ('evs', 'rgb', 'fusion')
TASKS = ('regress', 'detect')
"""``'regress'``: the paper's collision predictor (:data:`OUTPUTS`); ``'detect'``: the
per-window ball detector (:data:`DETECT_OUTPUTS`)."""
OUTPUTS = ('y', 'z', 'ttc')
"""Model outputs, in order: collision point y, z (m, drone frame), time to collision (s)."""
DETECT_RAW = ('visible_logit', 'u_norm', 'v_norm', 'log_r', 'log_sigma_u', 'log_sigma_v',
              'log_sigma_log_r')
"""A detector's network outputs, in order (what its loss sees, :class:`DetectionCoding`):
visibility logit; ball centre u, v normalised to [-1, 1] over the sensor; natural log of
the apparent radius in sensor px; natural logs of the standard deviations of u_norm,
v_norm and log_r."""
DETECT_OUTPUTS = ('visible_p', 'u_px', 'v_px', 'r_px', 'sigma_u_px', 'sigma_v_px',
                  'sigma_r_px')
"""A detector's decoded outputs, in order (checkpoint wrapper, ONNX ``prediction``):
probability that the ball centre is in the event camera's view; centre u (column), v
(row) in full-resolution sensor px (pixel centres at integers, sub-pixel); apparent
radius (px); standard deviations of u, v and r (px). Position and radius mean nothing
where visible_p is low."""
SMALL_CHANNELS = (24, 28, 32, 36, 42, 48)
"""Conv channels of the smaller variant (half the paper's): the events + RGB detector's
default, whose int8 graph runs in under 1 ms at batch 1 on one core (the paper's
fusion encoders take about 1.5 ms there, its EVS encoder about 0.65 ms)."""
LOG_SIGMA_RANGE = (-8.0, 3.0)
"""Bounds of a detector's predicted log standard deviations (normalised units), the same
in the loss and in the decoding: e^-8 of half the sensor width is 0.05 px at 320 px."""
SIZE_BOUNDS = {'window_us': (1, 1_000_000), 'in_size': (1, 1024), 'event_width': (1, 8192),
               'event_height': (1, 8192), 'rgb_width': (1, 8192), 'rgb_height': (1, 8192),
               'hidden': (1, 65536), 'embed': (1, 4096)}
"""(lowest, highest) of each integer size of a :class:`ModelConfig` (a window up to 1 s,
inputs up to 1024 px, sensors up to 8192 px): a config read from a file is checked
against them before anything is built (a crafted ``hidden`` of 2**40 asked torch for
petabytes). The paper's values are far inside."""
MAX_CHANNELS = 4096
"""Most channels of one conv block."""
MAX_BLOCKS = 16
"""Most conv blocks of one encoder."""
MAX_PARAMETERS = 100_000_000
"""Most parameters of a model (400 MB of float32; the paper's fusion model has about 0.4 M)."""
MAX_FEATURE_VALUES = 64_000_000
"""Most values of one feature map of one sample (256 MB of float32; the paper's largest,
48 x 78 x 78, has 0.3 M)."""
_INT_FIELDS = ('windows_stacked', *SIZE_BOUNDS)
_STR_FIELDS = ('modality', 'task', 'event_scaling', 'rgb_scaling', 'compression', 'rgb_pairing',
               'event_camera')


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and input contract of one model (units in the field comments).

    Raises:
        ConfigError: on construction, when a value is out of range or inconsistent.
    """

    modality: str = 'evs'  # 'evs' (events only), 'rgb' (image only) or 'fusion'
    # 'regress' (collision point and time, OUTPUTS) or 'detect' (ball detector,
    # DETECT_OUTPUTS; absent from regression models' dicts)
    task: str = 'regress'
    windows_stacked: int = 1  # 1: one 20 ms window (50 Hz); 2: two stacked (25 Hz)
    window_us: int = 20_000  # length of one event window (us)
    in_size: int = 80  # input tensors are in_size x in_size
    event_width: int = 320  # event sensor geometry (px) the model was trained on
    event_height: int = 320
    rgb_width: int = 640  # RGB camera geometry (px) the model was trained on
    rgb_height: int = 480
    # How the input side made the tensors, as JSON: event_scaling holds the fields of
    # eva_ros.stream.windows.EventTensorConfig (window_us, size, full_scale, stack), rgb_scaling
    # those of eva_ros.stream.image.ImageConfig; '' when unknown. Consumers rebuild their input
    # side from these, so that a model always sees tensors made as in training.
    event_scaling: str = ''
    rgb_scaling: str = ''
    channels: tuple[int, ...] = (48, 56, 64, 72, 84, 96)  # conv blocks (3x3, no padding)
    pool_after: tuple[int, ...] = (1, 3, 5, 6)  # AvgPool2d(2) after these blocks (1-based)
    hidden: int = 128  # width of the first fully connected layer
    embed: int = 16  # embedding per branch (= attention token width)
    dropout: float = 0.5  # after every block and the hidden layer
    negative_slope: float = 0.1015625  # LeakyReLU slope of the FPGA DPU (13/128)
    # '' (a float model) or a compression of eva_ros.models.spec, e.g. 'lsq+:4',
    # 'binary:irnet' (stored canonical; absent from float models' dicts)
    compression: str = ''
    # How each window got its RGB frame in training (image models): '' the frame exposed
    # inside the window, waited for (else the newest up to 20 ms older): eva_ros.stream.sync
    # 'wait'; or 'latest:<max_age_us>': at once when the window closed, the newest frame
    # received by then, not older than max_age_us ('latest'). The node pairs the same way
    # by default (rgb_pairing_policy). Absent from the dicts of '' (those of before).
    rgb_pairing: str = ''
    # The event camera's intrinsics in training, JSON {"fx", "fy", "cx", "cy"} (px, full
    # sensor resolution), when every training recording had the same; '' when unknown or
    # mixed. A detector's image positions and radii are that camera's: the node says when
    # the camera in use differs (eva_ros.runtime.geometry). Absent from the dicts of ''.
    event_camera: str = ''

    def __post_init__(self) -> None:
        self._check_types()
        if self.modality not in MODALITIES:
            raise ConfigError(f'unknown modality {self.modality!r}; expected one of {MODALITIES}')
        if self.task not in TASKS:
            raise ConfigError(f'unknown task {self.task!r}; expected one of {TASKS}')
        if self.windows_stacked not in (1, 2):
            raise ConfigError(f'windows_stacked must be 1 or 2, got {self.windows_stacked!r}')
        for name, (lo, hi) in SIZE_BOUNDS.items():
            if not lo <= getattr(self, name) <= hi:
                raise ConfigError(f'{name} {getattr(self, name)!r} is out of range [{lo}, {hi}]')
        if not self.channels or len(self.channels) > MAX_BLOCKS:
            raise ConfigError(f'channels has {len(self.channels)} blocks, at most {MAX_BLOCKS} '
                              '(and at least 1)')
        if any(not 1 <= c <= MAX_CHANNELS for c in self.channels):
            raise ConfigError(f'channels {self.channels!r} must each be in [1, {MAX_CHANNELS}]')
        if any(not 1 <= b <= len(self.channels) for b in self.pool_after):
            raise ConfigError(f'pool_after {self.pool_after!r} names a block that does not exist')
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f'dropout must be in [0, 1), got {self.dropout!r}')
        if not -1e6 < self.negative_slope < 1e6:  # NaN and inf fail too
            raise ConfigError(f'negative_slope must be finite, got {self.negative_slope!r}')
        if self.compression:
            if self.task != 'regress':
                raise ConfigError(f'compression is implemented for the collision predictors, '
                                  f'got task {self.task!r} (its int8 graph: eva_ros int8)')
            if self.modality == 'fusion':
                raise ConfigError('compression is implemented for the single-branch models '
                                  "(evs, rgb), got modality 'fusion'")
            object.__setattr__(self, 'compression', str(CompressionSpec.parse(self.compression)))
        self.rgb_pairing_policy()  # raises on a malformed value
        self.trained_intrinsics()
        if self.feature_size() < 1:
            raise ConfigError(f'in_size {self.in_size!r} is too small for {len(self.channels)} '
                              'unpadded 3x3 convolutions and the pooling')
        params = self.parameter_estimate()
        if params > MAX_PARAMETERS:
            raise ConfigError(f'{self.modality} model of about {params:.1e} parameters, more '
                              f'than {MAX_PARAMETERS:.1e} (channels {self.channels}, hidden '
                              f'{self.hidden}, in_size {self.in_size})')
        largest = self.largest_feature_map()
        if largest > MAX_FEATURE_VALUES:
            raise ConfigError(f'{self.modality} model with a feature map of {largest:.1e} '
                              f'values per sample, more than {MAX_FEATURE_VALUES:.1e} '
                              f'(channels {self.channels}, in_size {self.in_size})')

    def _check_types(self) -> None:
        """Raise ConfigError unless every field has its type (a config read from a file
        may hold anything JSON or a pickle of plain data can)."""
        def is_int(v: object) -> bool:  # numpy integers too, not bool (nor 8.0)
            return isinstance(v, numbers.Integral) and not isinstance(v, bool)

        for name in _INT_FIELDS:
            v = getattr(self, name)
            if not is_int(v):
                raise ConfigError(f'{name} must be an int, got {v!r}')
            object.__setattr__(self, name, int(v))
        for name in _STR_FIELDS:
            v = getattr(self, name)
            if not isinstance(v, str):
                raise ConfigError(f'{name} must be a str, got {v!r}')
        for name in ('dropout', 'negative_slope'):
            v = getattr(self, name)
            if not isinstance(v, numbers.Real) or isinstance(v, bool):
                raise ConfigError(f'{name} must be a number, got {v!r}')
            object.__setattr__(self, name, float(v))
        for name in ('channels', 'pool_after'):
            v = getattr(self, name)
            if not isinstance(v, (tuple, list)) or not all(is_int(c) for c in v):
                raise ConfigError(f'{name} must be ints, got {v!r}')
            object.__setattr__(self, name, tuple(int(c) for c in v))

    @property
    def uses_events(self) -> bool:
        return self.modality in ('evs', 'fusion')

    @property
    def uses_rgb(self) -> bool:
        return self.modality in ('rgb', 'fusion')

    @property
    def event_channels(self) -> int:
        """Channels of the event input (one per stacked window), 0 if unused."""
        return self.windows_stacked if self.uses_events else 0

    @property
    def rgb_channels(self) -> int:
        """Channels of the RGB input (three per stacked window), 0 if unused."""
        return 3 * self.windows_stacked if self.uses_rgb else 0

    @property
    def outputs(self) -> tuple[str, ...]:
        """Names (and order) of the outputs of the wrapped network (checkpoint, ONNX):
        :data:`OUTPUTS` or, for a detector, :data:`DETECT_OUTPUTS`."""
        return DETECT_OUTPUTS if self.task == 'detect' else OUTPUTS

    @property
    def outputs_text(self) -> str:
        """The outputs with their units, as the ONNX metadata ``eva_ros.outputs`` says."""
        if self.task == 'detect':
            return ('visible_p, u_px, v_px, r_px, sigma_u_px, sigma_v_px, sigma_r_px '
                    '(probability; event sensor px)')
        return 'y m, z m, ttc s'

    @property
    def detection(self) -> DetectionCoding:
        """How a detector's outputs map to sensor pixels (the event sensor's geometry)."""
        return DetectionCoding(self.event_width, self.event_height)

    @property
    def input_names(self) -> tuple[str, ...]:
        """Names (and order) of the network inputs, also used in the ONNX graph."""
        return {'evs': ('events',), 'rgb': ('rgb',), 'fusion': ('events', 'rgb')}[self.modality]

    def input_shape(self, name: str) -> tuple[int, int, int]:
        """Shape (C, H, W) of one input sample, ``name`` in :attr:`input_names`."""
        ch = {'events': self.event_channels, 'rgb': self.rgb_channels}[name]
        return (ch, self.in_size, self.in_size)

    def parameter_estimate(self) -> int:
        """Parameters of the float network of this config (a compressed one adds its
        quantizers' few): the convolutions, batch norms, fully connected layers and, for
        fusion, the attention. Computed from the sizes, before building anything."""
        def encoder(c: int) -> int:
            n = 0
            for out in self.channels:
                n += 9 * c * out + out + 2 * out  # conv weight and bias, batch norm
                c = out
            flat = c * self.feature_size() ** 2
            return n + (flat + 1) * self.hidden + (self.hidden + 1) * self.embed

        n_out = len(self.outputs)
        if self.modality != 'fusion':
            return encoder(self.event_channels or self.rgb_channels) + (self.embed + 1) * n_out
        return (encoder(self.event_channels) + encoder(self.rgb_channels)
                + 3 * (self.embed + 1) * self.embed + (2 * self.embed + 1) * n_out)

    def largest_feature_map(self) -> int:
        """Values of the largest conv feature map of one sample (channels x height x
        width, before pooling)."""
        s, largest = self.in_size, 0
        for block, c in enumerate(self.channels, start=1):
            s -= 2
            largest = max(largest, c * max(s, 0) ** 2)
            if block in self.pool_after:
                s //= 2
        return largest

    def feature_size(self) -> int:
        """Spatial size of the last feature map (2 for the paper's 80 x 80 input)."""
        s = self.in_size
        for block in range(1, len(self.channels) + 1):
            s -= 2
            if block in self.pool_after:
                s //= 2
        return s

    @property
    def name(self) -> str:
        """Short human name, e.g. ``evs-50Hz``, ``fusion-detect-50Hz``."""
        hz = round(1e6 / (self.window_us * self.windows_stacked))
        task = '-detect' if self.task == 'detect' else ''
        return f'{self.modality}{task}-{hz}Hz' + (f'-{self.compression}' if self.compression
                                                  else '')

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (str, int, float, list) for checkpoints and ONNX metadata."""
        d = {k: list(v) if isinstance(v, tuple) else v
             for k, v in dataclasses.asdict(self).items()}
        if not d['compression']:  # float models keep the dict of before compression existed
            del d['compression']
        if d['task'] == 'regress':  # and collision predictors that of before detectors
            del d['task']
        if not d['rgb_pairing']:  # and models paired by waiting that of before the policy
            del d['rgb_pairing']
        if not d['event_camera']:  # and those of unknown camera that of before it was kept
            del d['event_camera']
        return d

    def trained_intrinsics(self) -> tuple[float, float, float, float] | None:
        """(fx, fy, cx, cy) px of :attr:`event_camera`, None when ''.

        Raises:
            ConfigError: not a JSON object of four finite numbers, focal lengths > 0.
        """
        if not self.event_camera:
            return None
        try:
            d = json.loads(self.event_camera)
            out = tuple(float(d[k]) for k in ('fx', 'fy', 'cx', 'cy'))
        except (ValueError, TypeError, KeyError) as exc:
            raise ConfigError(f'event_camera {self.event_camera!r} is not '
                              '{"fx", "fy", "cx", "cy"} in px') from exc
        if not all(math.isfinite(v) for v in out) or min(out[:2]) <= 0:
            raise ConfigError(f'event_camera {self.event_camera!r}: focal lengths must be > 0 '
                              'and every value finite')
        return out  # type: ignore[return-value]

    def rgb_pairing_policy(self) -> tuple[str, int]:
        """(pairing, max_image_age_us) of :attr:`rgb_pairing`: ('wait', 20000) for ''.

        Raises:
            ConfigError: neither '' nor 'latest:<max_age_us>' with 0 <= max_age_us <= 1 s.
        """
        if not self.rgb_pairing:
            return 'wait', 20_000
        policy, _, age = self.rgb_pairing.partition(':')
        if policy != 'latest' or not age.isdigit() or not 0 <= int(age) <= 1_000_000:
            raise ConfigError(f"rgb_pairing {self.rgb_pairing!r} is neither '' nor "
                              "'latest:<max_age_us>' (0 to 1000000)")
        return 'latest', int(age)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        """Rebuild from :meth:`to_dict`; unknown or missing keys are an error.

        Raises:
            ConfigError: on unknown or missing keys or invalid values.
        """
        if isinstance(d, dict):  # see to_dict
            d = {'compression': '', 'task': 'regress', 'rgb_pairing': '', 'event_camera': '',
                 **d}
        return _strict_from_dict(cls, d)


@dataclass(frozen=True)
class TargetNorm:
    """Min-max normalisation of the targets (y m, z m, ttc s) to [-1, 1].

    ``low`` and ``high`` are the physical values mapped to -1 and +1, per output in
    :data:`OUTPUTS` order.
    """

    low: tuple[float, float, float] = (-1.5, -1.5, 0.0)
    high: tuple[float, float, float] = (1.5, 1.5, 2.0)

    def __post_init__(self) -> None:
        if len(self.low) != len(OUTPUTS) or len(self.high) != len(OUTPUTS):
            raise ConfigError(f'normalisation needs {len(OUTPUTS)} values per bound, got '
                              f'low={self.low!r} high={self.high!r}')
        for name, lo, hi in zip(OUTPUTS, self.low, self.high):
            if not hi > lo:
                raise ConfigError(f'normalisation range of {name!r} is empty: [{lo}, {hi}]')

    @classmethod
    def from_targets(cls, targets: ArrayLike, margin: float = 0.05) -> TargetNorm:
        """Ranges covering ``targets`` (N, 3), widened by ``margin`` of the span each side."""
        import numpy as np

        t = np.asarray(targets, dtype=np.float64)
        lo, hi = t.min(axis=0), t.max(axis=0)
        span = np.maximum(hi - lo, 1e-3)
        low, high = lo - margin * span, hi + margin * span
        return cls((float(low[0]), float(low[1]), float(low[2])),
                   (float(high[0]), float(high[1]), float(high[2])))

    def scale_offset(self) -> tuple[list[float], list[float]]:
        """(scale, offset) with physical = normalised * scale + offset, as float lists."""
        scale = [(h - lo) / 2.0 for lo, h in zip(self.low, self.high)]
        offset = [(h + lo) / 2.0 for lo, h in zip(self.low, self.high)]
        return scale, offset

    def normalise(self, x: _ArrayT) -> _ArrayT:
        """Physical (..., 3) array or tensor to normalised units."""
        scale, offset = self.scale_offset()
        return (x - _like(x, offset)) / _like(x, scale)

    def denormalise(self, x: _ArrayT) -> _ArrayT:
        """Normalised (..., 3) array or tensor to metres and seconds."""
        scale, offset = self.scale_offset()
        return x * _like(x, scale) + _like(x, offset)

    def to_dict(self) -> dict[str, list[float]]:
        return {'low': list(self.low), 'high': list(self.high)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TargetNorm:
        return _strict_from_dict(cls, d)


@dataclass(frozen=True)
class DetectionCoding:
    """A ball detector's targets and outputs against sensor pixels, for the ``width`` x
    ``height`` event sensor (px) of its config (pixel centres at integers, the image
    spanning -0.5 to width - 0.5).

    - position: u_norm = (2 u + 1) / width - 1, so that the sensor's left edge (u = -0.5)
      is -1 and its right edge (u = width - 0.5) is +1; v_norm likewise over height;
    - radius: log_r = ln(r / 1 px);
    - standard deviations: sigma_u = exp(log_sigma_u) * width / 2 px, sigma_v likewise,
      sigma_r = r * exp(log_sigma_log_r) px (to first order, the sd of ln r times r); the
      log sigmas clamped to :data:`LOG_SIGMA_RANGE`;
    - visibility: visible_p = sigmoid(visible_logit).

    Works on numpy arrays and torch tensors alike (the ONNX graph holds :meth:`decode`).
    """

    width: int
    height: int

    def encode(self, uv: _ArrayT, radius: _ArrayT) -> _ArrayT:
        """Targets (..., 3) u_norm, v_norm, log_r of centres ``uv`` (..., 2) and radii
        ``radius`` (...), px; NaN (a ball out of view) stays NaN."""
        xp = _namespace(uv)
        u = (2.0 * uv[..., 0] + 1.0) / self.width - 1.0
        v = (2.0 * uv[..., 1] + 1.0) / self.height - 1.0
        out: _ArrayT = xp.stack([u, v, xp.log(radius)], -1)
        return out

    def decode(self, raw: _ArrayT) -> _ArrayT:
        """Raw network outputs (..., 7) in :data:`DETECT_RAW` order to (..., 7) in
        :data:`DETECT_OUTPUTS` order: probability, u, v, r and their sds in px."""
        xp = _namespace(raw)
        lo, hi = LOG_SIGMA_RANGE
        half_w, half_h = self.width / 2.0, self.height / 2.0
        r = xp.exp(raw[..., 3])
        out: _ArrayT = xp.stack([
            0.5 + 0.5 * xp.tanh(0.5 * raw[..., 0]),  # sigmoid, without overflow in numpy
            (raw[..., 1] + 1.0) * half_w - 0.5,
            (raw[..., 2] + 1.0) * half_h - 0.5,
            r,
            xp.exp(xp.clip(raw[..., 4], lo, hi)) * half_w,
            xp.exp(xp.clip(raw[..., 5], lo, hi)) * half_h,
            r * xp.exp(xp.clip(raw[..., 6], lo, hi)),
        ], -1)
        return out


def _namespace(x: np.ndarray | torch.Tensor) -> Any:
    """numpy for an array, torch for a tensor (the functions used here exist in both)."""
    import numpy as np

    if isinstance(x, np.ndarray):
        return np
    import torch  # x is a tensor: torch is imported already

    return torch


@overload
def _like(x: np.ndarray, values: list[float]) -> np.ndarray: ...


@overload
def _like(x: torch.Tensor, values: list[float]) -> torch.Tensor: ...


def _like(x: np.ndarray | torch.Tensor, values: list[float]) -> np.ndarray | torch.Tensor:
    """``values`` as an array or tensor matching ``x``'s type, float dtype and device."""
    import numpy as np

    if isinstance(x, np.ndarray):
        return np.asarray(values, dtype=x.dtype if x.dtype.kind == 'f' else np.float64)
    if type(x).__module__.startswith('torch'):
        import torch  # x is a tensor: torch is imported already

        return torch.tensor(values, dtype=x.dtype, device=x.device)
    return np.asarray(values, dtype=np.float64)  # a number or a list


_ConfigT = TypeVar('_ConfigT', ModelConfig, TargetNorm)


def _strict_from_dict(cls: type[_ConfigT], d: dict[str, Any]) -> _ConfigT:
    if not isinstance(d, dict):
        raise ConfigError(f'{cls.__name__} must be a dict, got {type(d).__name__}')
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    missing = sorted(names - set(d))
    if unknown:
        raise ConfigError(f'{cls.__name__} has unknown fields {unknown}')
    if missing:
        raise ConfigError(f'{cls.__name__} lacks fields {missing}')
    values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return cls(**values)
