"""Lazy package exports (PEP 562), so that naming a package imports none of its stages.

A subpackage's ``__init__`` lists its public names and the module of each; a name is
imported on first use. ``from eva_ros.models import load_backend`` then loads the
backend module alone, never torch, and ``import eva_ros.stream`` compiles no kernel.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(package: str, names: dict[str, str]) -> tuple[list[str], Callable[[str], Any]]:
    """Return ``(__all__, __getattr__)`` for ``package`` exporting ``{name: module}``."""

    def getattr_(name: str) -> Any:
        module = names.get(name)
        if module is None:
            raise AttributeError(f'module {package!r} has no attribute {name!r}')
        return getattr(importlib.import_module(f'{package}.{module}'), name)

    return sorted(names), getattr_
