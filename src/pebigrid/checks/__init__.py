"""Measurements of a grid: ``metrics`` (cell shape, orthogonality, closure, a TPFA solve
of a linear pressure field), ``conformity`` (faces on faults, cell centres on wells).  The
assertions built on them are in :mod:`pebigrid.testing`."""

from __future__ import annotations

from .._lazy import lazy_exports

_NAMES = {
    "QualityReport": ".metrics",
    "quality": ".metrics",
    "tpfa_linear_pressure_error": ".metrics",
    "cell_closure_errors": ".metrics",
    "face_orthogonality_angles": ".metrics",
    "face_bisector_offsets": ".metrics",
    "duplicate_nodes": ".metrics",
    "sites_inside_cells": ".metrics",
    "cell_diameters": ".metrics",
    "cell_elongations": ".metrics",
    "neighbour_volume_ratios": ".metrics",
    "nonconvex_cells": ".metrics",
    "FaceConformity": ".conformity",
    "WellCellOffsets": ".conformity",
    "face_conformity_2d": ".conformity",
    "well_cell_offsets": ".conformity",
}

__all__ = list(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
