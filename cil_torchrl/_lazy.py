"""Lazy module attributes: a package's ``__getattr__`` that imports a name's module on first use.

Keeps ``import cil_torchrl.envs`` (or ``.interop``) cheap: the heavy modules behind the names
(highway-env, gymnasium, Minari) load only when a name is actually used.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_getattr"]


def lazy_getattr(package: str, names: Mapping[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` serving ``names`` (attribute -> the module defining it).

    Args:
        package: the package's dotted name, for the error message.
        names: each lazy attribute and the module to import it from.

    Examples:
        >>> getter = lazy_getattr("pkg", {"sqrt": "math"})
        >>> getter("sqrt")(4.0)
        2.0
        >>> getter("cbrt")
        Traceback (most recent call last):
        ...
        AttributeError: module 'pkg' has no attribute 'cbrt'
    """

    def __getattr__(name: str) -> Any:
        if name in names:
            return getattr(importlib.import_module(names[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
