"""Geomodelling on grids: ``layers`` (depth shifts, folds, erosion, lognormal layer
properties, sampling a box), ``raster`` (rasters from GeoTIFF, size functions and fault
lines from rasters, channelised fields)."""

from __future__ import annotations

from .._lazy import lazy_exports

_NAMES = {
    "erode_layers": ".layers",
    "layered_lognormal_permeability": ".layers",
    "lognormal_layers": ".layers",
    "peaks": ".layers",
    "sample_from_box": ".layers",
    "shift_depth": ".layers",
    "Raster": ".raster",
    "read_raster": ".raster",
    "RasterSizeFunction": ".raster",
    "channelised_field": ".raster",
    "raster_contours": ".raster",
    "raster_size_function": ".raster",
}

__all__ = list(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
