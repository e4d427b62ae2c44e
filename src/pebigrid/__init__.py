"""pebigrid: unstructured PEBI (Voronoi) grids that conform to faults, fractures and wells.

The public API is listed in ``__all__``.  Heavy modules (the numba kernels, plotting, VTK)
are imported on first use, so ``import pebigrid`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

from . import _moved
from .checks.metrics import quality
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
from .grid.core import Csr, Geometry, Grid

__version__ = "0.1.0"

_moved.install()  # old module paths (pebigrid.build, ...) keep working, with a warning

# name -> module that defines it (imported lazily on first attribute access)
_LAZY = {
    "clipped_pebi_2d": "pebigrid.voronoi.clipped_2d",
    "warm_up": "pebigrid.warmup",
    "to_meshio": "pebigrid.io.interop",
    "from_meshio": "pebigrid.io.interop",
    "to_pyvista": "pebigrid.io.interop",
    "FractureSet": "pebigrid.geometry.fracture_sets",
    "fracture_network_2d": "pebigrid.geometry.fracture_sets",
    "fracture_network_3d": "pebigrid.geometry.fracture_sets",
    "ensemble": "pebigrid.cases.ensemble",
    "kernels_cached": "pebigrid.warmup",
    "triangle_grid": "pebigrid.voronoi.triangles",
    "pebi": "pebigrid.voronoi.triangles",
    "write": "pebigrid.io",
    "read": "pebigrid.io",
    "write_tough_mesh": "pebigrid.io.tough",
    "read_tough_mesh": "pebigrid.io.tough",
    "write_tough_gener": "pebigrid.io.tough",
    "write_pflotran_uge": "pebigrid.io.pflotran",
    "read_pflotran_uge": "pebigrid.io.pflotran",
    "write_pflotran_boundary": "pebigrid.io.pflotran",
    "write_pflotran_cells": "pebigrid.io.pflotran",
    "read_pflotran_region": "pebigrid.io.pflotran",
    "write_modflow_disv": "pebigrid.io.modflow",
    "write_modflow_disu": "pebigrid.io.modflow",
    "connections": "pebigrid.flow.connections",
    "Connections": "pebigrid.flow.connections",
    "BoundaryFaces": "pebigrid.flow.connections",
    "well_completions": "pebigrid.flow.wells",
    "WellCompletion": "pebigrid.flow.wells",
    "vertical_well": "pebigrid.flow.wells",
    "plot_grid": "pebigrid.plot.plot_2d",
    "save_grid_png": "pebigrid.plot.plot_2d",
    "plot_grid_3d": "pebigrid.plot.plot_3d",
    "save_grid_3d_png": "pebigrid.plot.plot_3d",
    "cartesian_grid_2d": "pebigrid.builders.cartesian",
    "cartesian_grid_3d": "pebigrid.builders.cartesian",
    "load_example": "pebigrid.cases.examples",
    "composite_pebi_grid_2d": "pebigrid.builders.pebi_2d",
    "pebi_grid_2d": "pebigrid.builders.pebi_2d",
    "surface_sites_2d": "pebigrid.sites.face_sites",
    "SurfaceSites2D": "pebigrid.sites.face_sites",
    "SurfaceSites3D": "pebigrid.sites.face_sites_3d",
    "LineSites2D": "pebigrid.sites.cell_sites",
    "LineSites3D": "pebigrid.sites.cell_sites_3d",
    "QualityReport": "pebigrid.checks.metrics",
    "DistMeshResult": "pebigrid.optimize.distmesh",
    "line_sites_2d": "pebigrid.sites.cell_sites",
    "line_sites_3d": "pebigrid.sites.cell_sites_3d",
    "surface_sites_3d": "pebigrid.sites.face_sites_3d",
    "surface_conflict_removal_3d": "pebigrid.sites.face_sites_3d",
    "composite_pebi_grid_3d": "pebigrid.builders.pebi_3d",
    "elliptic_surface_3d": "pebigrid.hierarchy",
    "fracture_grid_3d": "pebigrid.hierarchy",
    "surface_intersections_3d": "pebigrid.hierarchy",
    "line_grid_3d": "pebigrid.hierarchy",
    "surface_grid_3d": "pebigrid.hierarchy",
    "volume_grid_3d": "pebigrid.hierarchy",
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
    "remove_short_edges": "pebigrid.grid.edit",
    "make_layered_grid": "pebigrid.grid.layered",
    "areal_grid": "pebigrid.grid.layered",
    "layer_surfaces": "pebigrid.grid.layered",
    "remove_cells": "pebigrid.grid.cells",
    "IndexMaps": "pebigrid.grid.cells",
    "compartments": "pebigrid.grid.cells",
    "shift_depth": "pebigrid.geomodel.layers",
    "peaks": "pebigrid.geomodel.layers",
    "erode_layers": "pebigrid.geomodel.layers",
    "lognormal_layers": "pebigrid.geomodel.layers",
    "layered_lognormal_permeability": "pebigrid.geomodel.layers",
    "sample_from_box": "pebigrid.geomodel.layers",
    "raster_size_function": "pebigrid.geomodel.raster",
    "raster_contours": "pebigrid.geomodel.raster",
    "channelised_field": "pebigrid.geomodel.raster",
    "list_examples": "pebigrid.cases.examples",
    "load_case": "pebigrid.cases.casefile",
    "build_case": "pebigrid.cases.casefile",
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


# subpackages and modules reachable as attributes, imported on first access
_SUBMODULES = frozenset({
    "builders", "cases", "checks", "cli", "errors", "flow", "geometry", "geomodel", "grid",
    "hierarchy", "io", "optimize", "plot", "sites", "testing", "voronoi", "warmup",
})


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:  # pebigrid.io.supported_formats() after ``import pebigrid``
        return importlib.import_module(f"pebigrid.{name}")
    raise AttributeError(f"module 'pebigrid' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
