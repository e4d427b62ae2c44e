"""Optimisation of site positions before the Voronoi step.

* :func:`distmesh_2d`: force-based smoothing of a Delaunay triangulation (Persson and
  Strang's DistMesh, as used by MRST ``upr``'s ``pebiGrid2D``), with the signed-distance
  and size-function helpers :func:`polygon_signed_distance`,
  :func:`rectangle_signed_distance` and :func:`distance_to_points_size`.
* :func:`cpg_2d`: centroidal PEBI grids, minimising the CVT energy :func:`cvt_energy_2d`
  (exact on the clipped cells, numba kernel) by projected L-BFGS or Lloyd iteration.
"""

from __future__ import annotations

from ..errors import ConvergenceWarning
from .cvt import CIRCLE_MARGIN, cpg_2d, cvt_energy_2d
from .distmesh import (
    DistMeshResult,
    distance_to_points_size,
    distmesh_2d,
    polygon_signed_distance,
    rectangle_signed_distance,
)

__all__ = [
    "CIRCLE_MARGIN",
    "ConvergenceWarning",
    "DistMeshResult",
    "cpg_2d",
    "cvt_energy_2d",
    "distance_to_points_size",
    "distmesh_2d",
    "polygon_signed_distance",
    "rectangle_signed_distance",
]

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {})
