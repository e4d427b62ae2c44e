"""Voronoi diagrams: clipped 2D and 3D, mirrored 3D, and their compiled kernels."""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {})
