"""The grid: the frozen :class:`Grid` data model (``core``), its geometry (``geometry``,
``geometry_3d``: areas, volumes, centroids, normals), and the operations on a grid --
``edit`` (short faces), ``cells`` (removing cells, compartments), ``layered`` (extruding a
2D grid in layers), ``paths`` (the cells a well perforates)."""

from __future__ import annotations

from .._lazy import lazy_exports
from .core import Csr, Geometry, Grid

_NAMES = {
    "compute_geometry": ".geometry",
    "remove_short_edges": ".edit",
    "IndexMaps": ".cells",
    "compartments": ".cells",
    "remove_cells": ".cells",
    "areal_grid": ".layered",
    "layer_surfaces": ".layered",
    "make_layered_grid": ".layered",
    "path_cells_2d": ".paths",
}

__all__ = ["Csr", "Geometry", "Grid", *_NAMES]
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
