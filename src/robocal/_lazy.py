"""Lazy re-exports for package ``__init__`` files (PEP 562): a command imports only what it uses.

A package's ``__init__`` lists its public names and the submodule each lives in; the submodule is
imported on the first access of one of its names (``from robocal.calibrate import GeometricCalibrator``
imports :mod:`robocal.calibrate.geometric` and what it needs, not the learned stages' torch stack),
and the value is then cached in the package, so later lookups cost nothing. ``dir(package)`` and
``from package import *`` see every name. Measured in ``bench/startup.py`` (issue 27).

Imports nothing heavy: it runs while ``robocal`` starts, before NumPy.
"""

from __future__ import annotations

import importlib
from typing import Callable, Mapping


def lazy_exports(package: str, exports: Mapping[str, object], namespace: dict) -> tuple[Callable, Callable]:
    """The ``__getattr__`` and ``__dir__`` of a package whose public names load on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    exports : mapping
        Submodule (relative to the package, without the dot) -> its exported names; a name given
        as ``"public:attr"`` exports the submodule's ``attr`` as ``public``; the name ``"*"``
        exports the submodule itself under its own name.
    namespace : dict
        The package's ``globals()``: each resolved name is stored there.
    """
    where: dict[str, tuple[str, str | None]] = {}
    for module, names in exports.items():
        for entry in names:
            if entry == "*":
                where[module.rpartition(".")[2]] = (module, None)
                continue
            public, _, attr = entry.partition(":")
            where[public] = (module, attr or public)

    def __getattr__(name: str):
        try:
            module, attr = where[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        mod = importlib.import_module(f"{package}.{module}")
        value = mod if attr is None else getattr(mod, attr)
        namespace[name] = value
        return value

    def __dir__():
        return sorted(set(namespace) | set(where))

    return __getattr__, __dir__
