"""Lazy exports of a package (PEP 562): each name imports its module on first use.

Used by the packages whose ``__init__`` must stay light (``planner``, ``robot.session``)::

    __getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, homes: dict[str, str], namespace: dict[str, Any]) -> tuple[Callable, Callable]:
    """The module ``__getattr__`` and ``__dir__`` of ``package`` exporting ``homes``.

    Args:
        package: the package's ``__name__``.
        homes: exported name -> the module (relative to ``package``, e.g. ``".query"``) it lives in.
        namespace: the package's ``globals()``; a name, once imported, is stored there (no second lookup).

    Returns:
        ``(__getattr__, __dir__)``: the first raises ``AttributeError`` for a name not in ``homes``.
    """

    def __getattr__(name: str) -> Any:
        home = homes.get(name)
        if home is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(home, package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(namespace.get("__all__", ())))

    return __getattr__, __dir__
