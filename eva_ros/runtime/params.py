"""Node parameters declared once: name, type, default, unit, range or choices, description.

A node's config dataclass declares each field with :func:`param`; :func:`declarations`
gives the :class:`Param` of every field, from which come the validation
(:meth:`Param.check`, :func:`check_all`), the ``--help`` text (:meth:`Param.help`,
:func:`add_options`) and, in :mod:`eva_ros.nodes.declare`, the ROS
``ParameterDescriptor``. So a range is written once and the three cannot disagree.

>>> @dataclasses.dataclass(frozen=True)
... class Config:
...     threads: int = param(1, 'inference threads', min=1, max=64)
>>> (threads,) = declarations(Config)
>>> threads.help()
'inference threads; in [1, 64] (default 1)'
>>> threads.check(0)
Traceback (most recent call last):
eva_ros.errors.ConfigError: threads must be in [1, 64], got 0
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Iterable
from typing import Any

from eva_ros.errors import ConfigError

Value = bool | int | float | str | tuple[str, ...]
"""What a parameter holds: the ROS types bool, integer, double, string, string array."""

_KEY = 'eva_ros.param'
_KINDS = {bool: 'true or false', int: 'an integer', float: 'a number', str: 'a string',
          tuple: 'a tuple of strings'}


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter: what the ROS descriptor, ``--help`` and validation are made from.

    Attributes:
        name: the ROS parameter and dataclass field (``--name-with-dashes`` on the
            command line).
        py_type: bool, int, float, str, or tuple (a tuple of str: a string array).
        default: the value when not given.
        description: what it does, for ``--help`` and the descriptor (unit apart).
        unit: of a number ('ms', 's', 'Hz', 'us'; '' for none), said in messages.
        min, max: the range (inclusive) of a number; None: unbounded on that side.
        special: (value, meaning) of one value with its own meaning, e.g.
            ``(0.0, "the model's")``; allowed even outside [min, max].
        choices: the only values a string may take (empty: any).
    """

    name: str
    py_type: type
    default: Value
    description: str
    unit: str = ''
    min: float | None = None
    max: float | None = None
    special: tuple[float, str] | None = None
    choices: tuple[str, ...] = ()

    @property
    def flag(self) -> str:
        """The command-line option: ``--window-ms`` for ``window_ms``."""
        return '--' + self.name.replace('_', '-')

    @property
    def bounds(self) -> tuple[float | None, float | None]:
        """(low, high) of every number :meth:`check` accepts: the range, widened to
        the special value (what the ROS descriptor's range says)."""
        lo = self.min
        if self.special is not None and lo is not None:
            lo = min(lo, self.special[0])
        hi = self.max
        if self.special is not None and hi is not None:
            hi = max(hi, self.special[0])
        return lo, hi

    @property
    def has_gap(self) -> bool:
        """True when the special value lies outside [min, max] (so :attr:`bounds`
        admits values that :meth:`check` refuses, e.g. window_ms 0.5)."""
        return self.special is not None and not self._in_range(self.special[0])

    def constraint(self, unit: bool = True) -> str:
        """The allowed values in words, e.g. ``in [1, 64]``, ``>= 0 s``,
        ``0 (the model's) or in [1, 1000] ms``, ``one of auto, onnxruntime, torch``;
        '' when any value of the type is allowed."""
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.min is None and self.max is None:
            return ''
        suffix = f' {self.unit}' if unit and self.unit else ''
        if self.max is None:
            text = f'>= {_num(self.min)}{suffix}'
        elif self.min is None:
            text = f'<= {_num(self.max)}{suffix}'
        else:
            text = f'in [{_num(self.min)}, {_num(self.max)}]{suffix}'
        if self.special is None:
            return text
        value, meaning = self.special
        if self.has_gap:
            return f'{_num(value)} ({meaning}) or {text}'
        return f'{text} ({_num(value)} = {meaning})'

    def summary(self) -> str:
        """The description with its unit: the ROS descriptor's description."""
        return f'{self.description} ({self.unit})' if self.unit else self.description

    def default_text(self) -> str:
        """The default as ``--help`` shows it: ``20.0 ms``, ``'fusion'``, ``none``."""
        if not self.default and isinstance(self.default, (str, tuple)):
            return 'none'
        if isinstance(self.default, tuple):
            return ' '.join(self.default)
        return f'{self.default!r} {self.unit}' if self.unit else repr(self.default)

    def help(self) -> str:
        """The ``--help`` text: description; allowed values (default)."""
        allowed = self.constraint()
        if not allowed:
            return f'{self.summary()} (default {self.default_text()})'
        return f'{self.description}; {allowed} (default {self.default_text()})'

    def check(self, value: object) -> None:
        """Raise ConfigError, naming the parameter and the value, unless ``value`` is a
        value of this parameter's type within its range / choices (numbers finite)."""
        if not _is_type(value, self.py_type):
            raise ConfigError(f'{self.name} must be {_KINDS[self.py_type]}, got {value!r}')
        if self.choices and value not in self.choices:
            raise ConfigError(f'unknown {self.name} {value!r}; expected one of {self.choices}')
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            ok = math.isfinite(value) and self._in_range(value)
            if not ok and not (self.special is not None and value == self.special[0]):
                raise ConfigError(f'{self.name} must be {self.constraint()}, got {value!r}')

    def _in_range(self, number: float) -> bool:
        return ((self.min is None or number >= self.min)
                and (self.max is None or number <= self.max))


def param(default: Value, description: str, *, unit: str = '', min: float | None = None,
          max: float | None = None, special: tuple[float, str] | None = None,
          choices: Iterable[str] = ()) -> Any:
    """A dataclass field with ``default`` that carries its :class:`Param` (type from
    the default; name from the field, filled in by :func:`declarations`).

    Raises:
        TypeError: the default is not a parameter type, or not a valid value itself.
    """
    kind = type(default)
    if kind not in _KINDS:
        raise TypeError(f'parameter default {default!r} is not a bool, int, float, str or tuple')
    decl = Param('', kind, default, description, unit, min, max, special, tuple(choices))
    try:
        dataclasses.replace(decl, name='default').check(default)
    except ConfigError as exc:
        raise TypeError(f'bad parameter default: {exc}') from None
    return dataclasses.field(default=default, metadata={_KEY: decl})


def declarations(config_cls: type) -> tuple[Param, ...]:
    """The :class:`Param` of every field of the dataclass ``config_cls``, in order.

    Raises:
        TypeError: a field was not declared with :func:`param`.
    """
    out = []
    for f in dataclasses.fields(config_cls):
        decl = f.metadata.get(_KEY)
        if decl is None:
            raise TypeError(f'{config_cls.__name__}.{f.name} is not declared with param()')
        out.append(dataclasses.replace(decl, name=f.name))
    return tuple(out)


def check_all(config: object) -> None:
    """Check every field of the config dataclass ``config`` against its declaration.

    Raises:
        ConfigError: the first field out of its type, range or choices.
    """
    for decl in declarations(type(config)):
        decl.check(getattr(config, decl.name))


def add_options(parser: argparse.ArgumentParser, params: Iterable[Param],
                positional: Iterable[str] = ()) -> None:
    """One option per parameter (``--window-ms MS``; ``--flag/--no-flag`` for a bool;
    ``--topics T [T ...]`` for a string array), each defaulting to None (= not given),
    with :meth:`Param.help` as its help; names in ``positional`` become an optional
    positional argument instead."""
    positional = set(positional)
    for p in params:
        text = p.help().replace('%', '%%')  # argparse formats help with %
        if p.name in positional:
            parser.add_argument(p.name, nargs='?', default=None, help=text)
        elif p.py_type is bool:
            parser.add_argument(p.flag, action=argparse.BooleanOptionalAction, default=None,
                                help=text)
        elif p.py_type is tuple:
            parser.add_argument(p.flag, nargs='+', default=None, metavar='T', help=text)
        else:
            parser.add_argument(p.flag, type=p.py_type, default=None,
                                metavar=(p.unit or p.name).upper(), help=text)


def given_options(ns: argparse.Namespace, params: Iterable[Param]) -> dict[str, Value]:
    """The parameters the command line of :func:`add_options` set (only those given);
    string arrays as tuples."""
    out: dict[str, Value] = {}
    for p in params:
        value = getattr(ns, p.name, None)
        if value is not None:
            out[p.name] = tuple(value) if isinstance(value, list) else value
    return out


def _is_type(value: object, kind: type) -> bool:
    if kind is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):  # a bool is an int in Python, never a number here
        return False
    if kind is float:
        return isinstance(value, (int, float))
    if kind is tuple:
        return isinstance(value, tuple) and all(isinstance(v, str) for v in value)
    return isinstance(value, kind)


def _num(x: float | None) -> str:
    """1000.0 -> '1000', 0.001 -> '0.001', 1e9 -> '1000000000' (for messages)."""
    assert x is not None
    if float(x).is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(float(x))
