"""Lazy re-exports for package ``__init__`` modules: a name is imported from its module on
first access, so importing a package stays light and its modules may import one another
without cycles through the package."""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
from typing import Any, Callable


def lazy_exports(package: str, names: dict[str, str]) -> tuple[Callable[[str], Any],
                                                               Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` whose public ``names`` map to the module
    (relative to the package, e.g. ``".layers"``) that defines each.  The package's own
    modules are attributes too (``pebigrid.geomodel.raster`` after ``import pebigrid``),
    imported on first access."""
    namespace = importlib.import_module(package).__dict__
    spec = importlib.util.find_spec(package)
    modules = {m.name for m in pkgutil.iter_modules(spec.submodule_search_locations or [])}

    def __getattr__(name: str) -> Any:
        if name in names:
            value = getattr(importlib.import_module(names[name], package), name)
            namespace[name] = value
            return value
        if name in modules:
            return importlib.import_module(f"{package}.{name}")
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(names) | modules)

    return __getattr__, __dir__
