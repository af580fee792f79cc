"""Package-level names that load their module on first use (PEP 562), for the package
`__init__` files whose re-exports would otherwise import a heavy library.

`import dexemg_cli.model.config` must not pull in torch, nor `dexemg_cli.session.reader` the
MCAP writer, yet `from dexemg_cli.model import Checkpoint` should work. A package declares
`__all__`, names its heavy re-exports in one table (name → submodule), imports them under
`TYPE_CHECKING` for the type checker, and sets `__getattr__, __dir__ = lazy_exports(...)`.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module `__getattr__` and `__dir__` of `package`, where `exports` maps each lazily
    exported name to the submodule that defines it. A name resolves once, then is an ordinary
    attribute of the package."""
    table = dict(exports)

    def __getattr__(name: str) -> Any:
        if name not in table:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{table[name]}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *table})

    return __getattr__, __dir__
