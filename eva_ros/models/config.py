"""Model configuration: one frozen dataclass, saved inside every checkpoint.

Inference rebuilds the network from the config stored in the checkpoint, never from
command-line defaults. The config also records the input contract the model was
trained on (window length and count, sensor geometry, how event frames and images
were scaled), so that a consumer can refuse a model that does not match its input.

Targets are normalised for training with :class:`TargetNorm` (min-max to [-1, 1] per
output, ranges stored in the checkpoint) and de-normalised to metres and seconds on
the way out.
"""

from __future__ import annotations

import dataclasses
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
OUTPUTS = ('y', 'z', 'ttc')
"""Model outputs, in order: collision point y, z (m, drone frame), time to collision (s)."""


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and input contract of one model (units in the field comments).

    Raises:
        ConfigError: on construction, when a value is out of range or inconsistent.
    """

    modality: str = 'evs'  # 'evs' (events only), 'rgb' (image only) or 'fusion'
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

    def __post_init__(self) -> None:
        if self.modality not in MODALITIES:
            raise ConfigError(f'unknown modality {self.modality!r}; expected one of {MODALITIES}')
        if self.windows_stacked not in (1, 2):
            raise ConfigError(f'windows_stacked must be 1 or 2, got {self.windows_stacked!r}')
        if self.window_us <= 0:
            raise ConfigError(f'window_us must be positive, got {self.window_us!r}')
        if not self.channels or any(c <= 0 for c in self.channels):
            raise ConfigError(f'channels must be positive, got {self.channels!r}')
        if any(not 1 <= b <= len(self.channels) for b in self.pool_after):
            raise ConfigError(f'pool_after {self.pool_after!r} names a block that does not exist')
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f'dropout must be in [0, 1), got {self.dropout!r}')
        if self.hidden <= 0 or self.embed <= 0:
            raise ConfigError(f'hidden and embed must be positive, got {self.hidden}, {self.embed}')
        if self.compression:
            if self.modality == 'fusion':
                raise ConfigError('compression is implemented for the single-branch models '
                                  "(evs, rgb), got modality 'fusion'")
            object.__setattr__(self, 'compression', str(CompressionSpec.parse(self.compression)))
        if self.feature_size() < 1:
            raise ConfigError(f'in_size {self.in_size!r} is too small for {len(self.channels)} '
                              'unpadded 3x3 convolutions and the pooling')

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
    def input_names(self) -> tuple[str, ...]:
        """Names (and order) of the network inputs, also used in the ONNX graph."""
        return {'evs': ('events',), 'rgb': ('rgb',), 'fusion': ('events', 'rgb')}[self.modality]

    def input_shape(self, name: str) -> tuple[int, int, int]:
        """Shape (C, H, W) of one input sample, ``name`` in :attr:`input_names`."""
        ch = {'events': self.event_channels, 'rgb': self.rgb_channels}[name]
        return (ch, self.in_size, self.in_size)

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
        """Short human name, e.g. ``evs-50Hz``."""
        hz = round(1e6 / (self.window_us * self.windows_stacked))
        return f'{self.modality}-{hz}Hz' + (f'-{self.compression}' if self.compression else '')

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (str, int, float, list) for checkpoints and ONNX metadata."""
        d = {k: list(v) if isinstance(v, tuple) else v
             for k, v in dataclasses.asdict(self).items()}
        if not d['compression']:  # float models keep the dict of before compression existed
            del d['compression']
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        """Rebuild from :meth:`to_dict`; unknown or missing keys are an error.

        Raises:
            ConfigError: on unknown or missing keys or invalid values.
        """
        if isinstance(d, dict) and 'compression' not in d:
            d = {**d, 'compression': ''}  # float model (see to_dict)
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
