"""Geometric helpers: grid geometry, polygons and polylines."""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {})
