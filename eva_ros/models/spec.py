"""What a compressed model is: :class:`CompressionSpec` and its string form.

Pure Python (no torch), so that :class:`eva_ros.models.config.ModelConfig` can
validate its ``compression`` field without importing torch.

String forms (``--quant`` / ``--binary`` on the command line, ``compression`` in a
checkpoint's config):

==================  ===========================================================
``lsq+:4``          LSQ+ quantization, 4-bit weights and activations
``dorefa:4``        DoReFa-Net, 4 bits
``binary:irnet``    1-bit weights and activations; methods ``dorefa``, ``irnet``,
                    ``irnet*`` (IR-Net without the divide-by-std), ``reactnet``
``...:all``         suffix: the first convolution and the output layer are
                    compressed too (default: they stay at :data:`FIRST_LAST_BITS`)
==================  ===========================================================
"""

from __future__ import annotations

from dataclasses import dataclass

from eva_ros.errors import ConfigError

MULTIBIT_METHODS = ('lsq+', 'dorefa')
BINARY_METHODS = ('dorefa', 'irnet', 'irnet*', 'reactnet')
METHODS = ('lsq+', 'dorefa', 'irnet', 'irnet*', 'reactnet')
MIN_BITS, MAX_BITS = 2, 8
FIRST_LAST_BITS = 8
"""Bit width (LSQ+, weights and activations) of the first convolution and of the
output layer when :attr:`CompressionSpec.keep_first_last` is set."""


@dataclass(frozen=True)
class CompressionSpec:
    """One compression variant: method, bit width, first/last layer precision.

    ``bits`` is the width of both weights and activations (1: binary).
    ``keep_first_last``: the first convolution and the output Linear stay at
    :data:`FIRST_LAST_BITS` bits (LSQ+), as is usual for low-bit networks.

    Raises:
        ConfigError: unknown method, or a bit width the method does not support.
    """

    method: str
    bits: int
    keep_first_last: bool = True

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f'unknown compression method {self.method!r}; expected one of '
                              f'{METHODS}')
        if not isinstance(self.bits, int) or isinstance(self.bits, bool):
            raise ConfigError(f'bits must be an int, got {self.bits!r}')
        if self.bits == 1:
            if self.method not in BINARY_METHODS:
                raise ConfigError(f'{self.method!r} has no binary form; binary methods are '
                                  f'{BINARY_METHODS}')
        elif self.method not in MULTIBIT_METHODS:
            raise ConfigError(f'{self.method!r} is a binary method (bits=1), got bits={self.bits}')
        elif not MIN_BITS <= self.bits <= MAX_BITS:
            raise ConfigError(f'bits must be 1 or {MIN_BITS} to {MAX_BITS}, got {self.bits}')

    @property
    def binary(self) -> bool:
        return self.bits == 1

    def layer_bits(self, first_or_last: bool) -> int:
        """Bit width of weights and activations of a layer (first/last or not)."""
        if first_or_last and self.keep_first_last:
            return max(self.bits, FIRST_LAST_BITS)
        return self.bits

    def __str__(self) -> str:
        text = f'binary:{self.method}' if self.binary else f'{self.method}:{self.bits}'
        return text if self.keep_first_last else text + ':all'

    @classmethod
    def parse(cls, text: str) -> CompressionSpec:
        """The spec of ``'lsq+:4'``, ``'binary:irnet'``, ``'dorefa:2:all'``...

        Raises:
            ConfigError: on a malformed string or an unsupported method or bit width.
        """
        parts = str(text).strip().lower().split(':')
        keep = True
        if len(parts) == 3 and parts[2] == 'all':
            keep = False
            parts = parts[:2]
        if len(parts) != 2 or not all(parts):
            raise ConfigError(f'compression {text!r} is not METHOD:BITS or binary:METHOD '
                              "(e.g. 'lsq+:4', 'binary:irnet', optional ':all' suffix)")
        if parts[0] == 'binary':
            return cls(parts[1], 1, keep)
        try:
            bits = int(parts[1])
        except ValueError:
            raise ConfigError(f'compression {text!r}: bits {parts[1]!r} is not an '
                              'integer') from None
        return cls(parts[0], bits, keep)

    @classmethod
    def from_flags(cls, quant: str | None = None,
                   binary: str | None = None) -> CompressionSpec | None:
        """The spec of ``--quant lsq+:4`` or ``--binary irnet`` (None when neither is given).

        Raises:
            ConfigError: both flags given, or an invalid value.
        """
        if quant and binary:
            raise ConfigError(f'give --quant or --binary, not both (got {quant!r} and {binary!r})')
        if binary:
            return cls.parse(binary if binary.startswith('binary:') else f'binary:{binary}')
        if quant:
            return cls.parse(quant)
        return None


def parse_compression(text: str) -> CompressionSpec | None:
    """None for ``''`` (a float model), else :meth:`CompressionSpec.parse`.

    Raises:
        ConfigError: see :meth:`CompressionSpec.parse`.
    """
    return CompressionSpec.parse(text) if text else None
