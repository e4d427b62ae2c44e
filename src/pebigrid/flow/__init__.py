"""What a finite-volume simulator needs from a grid, as arrays: ``connections`` (cell
pairs, face areas, centre-to-face distances, two-point transmissibilities, boundary faces
with their labels) and ``wells`` (completion tables: per well its cells in order, the
length and direction of the path in each, and Peaceman's well index as MRST's
``addWell`` computes it)."""

from __future__ import annotations

from .._lazy import lazy_exports

_NAMES = {
    "BoundaryFaces": ".connections",
    "Connections": ".connections",
    "connections": ".connections",
    "cell_centers": ".connections",
    "slab_thickness": ".connections",
    "permeability_tensors": ".connections",
    "WellCompletion": ".wells",
    "well_completions": ".wells",
    "peaceman_well_index": ".wells",
    "per_well": ".wells",
    "vertical_well": ".wells",
    "write_completions_csv": ".wells",
}

__all__ = list(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
