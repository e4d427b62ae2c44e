"""The grid builders: ``pebi_2d`` (the conforming 2D builders, MRST ``pebiGrid2D`` and
``compositePebiGrid2D``), ``pebi_3d`` (``compositePebiGrid3D``), ``cartesian`` (``cartGrid``).
The 3D fracture hierarchy is :mod:`pebigrid.hierarchy`; the bare Voronoi builders are in
:mod:`pebigrid.voronoi`."""

from __future__ import annotations

from .._lazy import lazy_exports

_NAMES = {
    "composite_pebi_grid_2d": ".pebi_2d",
    "pebi_grid_2d": ".pebi_2d",
    "composite_pebi_grid_3d": ".pebi_3d",
    "cartesian_grid_2d": ".cartesian",
    "cartesian_grid_3d": ".cartesian",
}

__all__ = list(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
