"""pebigrid: unstructured PEBI (Voronoi) grids that conform to faults, fractures and wells.

The public API is listed in ``__all__``.  Heavy modules (the numba kernels, plotting, VTK)
are imported on first use, so ``import pebigrid`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

from .errors import (
    CaseFileError,
    ConstraintConflictError,
    ConvergenceWarning,
    InternalError,
    InvalidGeometryError,
    InvalidGridError,
    OptionError,
    PebigridError,
    ReadError,
    WriteError,
)
from .grid import Csr, Geometry, Grid
from .quality import quality  # eager: the function shadows its module's name

__version__ = "0.1.0"

# name -> module that defines it (imported lazily on first attribute access)
_LAZY = {
    "clipped_pebi_2d": "pebigrid.voronoi.clipped_2d",
    "triangle_grid": "pebigrid.voronoi.triangles",
    "pebi": "pebigrid.voronoi.triangles",
    "write": "pebigrid.io",
    "read": "pebigrid.io",
    "write_tough_mesh": "pebigrid.io.tough",
    "read_tough_mesh": "pebigrid.io.tough",
    "write_pflotran_uge": "pebigrid.io.pflotran",
    "read_pflotran_uge": "pebigrid.io.pflotran",
    "write_modflow_disv": "pebigrid.io.modflow",
    "plot_grid": "pebigrid.plot",
    "save_grid_png": "pebigrid.plot",
    "plot_grid_3d": "pebigrid.plot3d",
    "save_grid_3d_png": "pebigrid.plot3d",
    "cartesian_grid_2d": "pebigrid.structured",
    "cartesian_grid_3d": "pebigrid.structured",
    "load_example": "pebigrid.examples",
    "composite_pebi_grid_2d": "pebigrid.build",
    "pebi_grid_2d": "pebigrid.build",
    "surface_sites_2d": "pebigrid.sites.face_sites",
    "line_sites_2d": "pebigrid.sites.cell_sites",
    "line_sites_3d": "pebigrid.sites.cell_sites_3d",
    "surface_sites_3d": "pebigrid.sites.face_sites_3d",
    "surface_conflict_removal_3d": "pebigrid.sites.face_sites_3d",
    "composite_pebi_grid_3d": "pebigrid.build_3d",
    "elliptic_surface_3d": "pebigrid.hierarchy_3d",
    "fracture_grid_3d": "pebigrid.hierarchy_3d",
    "surface_intersections_3d": "pebigrid.hierarchy_3d",
    "line_grid_3d": "pebigrid.hierarchy_3d",
    "surface_grid_3d": "pebigrid.hierarchy_3d",
    "volume_grid_3d": "pebigrid.hierarchy_3d",
    "remove_conflict_points": "pebigrid.sites.conflicts",
    "split_at_intersections_2d": "pebigrid.geometry.polylines",
    "distmesh_2d": "pebigrid.optimize.distmesh",
    "cpg_2d": "pebigrid.optimize.cvt",
    "cvt_energy_2d": "pebigrid.optimize.cvt",
    "mirrored_pebi_3d": "pebigrid.voronoi.mirrored_3d",
    "voronoi_to_grid_3d": "pebigrid.voronoi.mirrored_3d",
    "clipped_pebi_3d": "pebigrid.voronoi.clipped_3d",
    "cpg_3d": "pebigrid.optimize.cvt_3d",
    "cvt_energy_3d": "pebigrid.optimize.cvt_3d",
    "remove_short_edges": "pebigrid.edit",
    "make_layered_grid": "pebigrid.layered",
    "areal_grid": "pebigrid.layered",
    "layer_surfaces": "pebigrid.layered",
    "remove_cells": "pebigrid.edit_cells",
    "IndexMaps": "pebigrid.edit_cells",
    "compartments": "pebigrid.edit_cells",
    "shift_depth": "pebigrid.geomodel",
    "peaks": "pebigrid.geomodel",
    "erode_layers": "pebigrid.geomodel",
    "lognormal_layers": "pebigrid.geomodel",
    "layered_lognormal_permeability": "pebigrid.geomodel",
    "sample_from_box": "pebigrid.geomodel",
    "raster_size_function": "pebigrid.raster",
    "raster_contours": "pebigrid.raster",
    "channelised_field": "pebigrid.raster",
    "list_examples": "pebigrid.examples",
    "load_case": "pebigrid.casefile",
    "build_case": "pebigrid.casefile",
}

__all__ = [
    "__version__",
    "Csr",
    "Geometry",
    "Grid",
    "PebigridError",
    "InvalidGeometryError",
    "InvalidGridError",
    "ConstraintConflictError",
    "OptionError",
    "CaseFileError",
    "ReadError",
    "WriteError",
    "InternalError",
    "ConvergenceWarning",
    "quality",
    *_LAZY,
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name == "testing":
        return importlib.import_module("pebigrid.testing")
    raise AttributeError(f"module 'pebigrid' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
