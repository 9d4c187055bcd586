"""Lazy re-exports for package faces (PEP 562 module ``__getattr__``).

A package's ``__init__`` lists its public names and the submodule each lives in; the
submodule is imported on first access. So ``import slam`` or ``import mapping`` costs
nothing until a name is used, and every package face is written the same way::

    __getattr__, __dir__, __all__ = lazy_exports(__name__, {"EKFSlam": "ekf", ...})
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping

__all__ = ["lazy_exports"]


def lazy_exports(
    package: str, exports: Mapping[str, str]
) -> tuple[Callable[[str], object], Callable[[], list[str]], list[str]]:
    """``(__getattr__, __dir__, __all__)`` for ``package`` re-exporting ``exports``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    exports : mapping of str to str
        Public name -> submodule path relative to ``package`` (``"ekf"``, ``"trials.plan"``).
    """
    table = dict(exports)

    def _module_name(module: str) -> str:
        return f"{package}.{module}"

    def __getattr__(name: str):
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(_module_name(module)), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *table})

    return __getattr__, __dir__, sorted(table)
