"""Lazy package attributes: a package lists its public names and the modules defining them, and
each module is imported on first access (so ``import crossdomain`` imports no heavy library)."""

from __future__ import annotations

import importlib
import sys
from typing import Any, Callable, Mapping


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``, whose name ``n`` lives in module ``exports[n]``.

    Examples
    --------
    >>> getattr_, dir_ = lazy_exports("crossdomain", {"PointCloud": "crossdomain.core"})
    >>> getattr_("PointCloud").__name__, dir_()
    ('PointCloud', ['PointCloud'])
    """

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(exports)

    return __getattr__, __dir__
