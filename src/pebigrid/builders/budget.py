"""How many cells a build will make, estimated before anything is allocated, and the limit
past which the builders refuse (issue 15: a ``cell_size`` of 1e-9 m used to take the
whole machine down).

The estimate counts the background cells (the domain's area or volume over the cell size
squared or cubed) and the constraint sites (two rows of sites along every fault at
``fc_factor * cell_size``, one along every well at ``cc_factor * cell_size``; a fault
surface in 3D: two layers at ``fc_factor * cell_size`` spacing).  It is an estimate, good
to a factor of about two; the limit is far above what the machine can build anyway.

:data:`MAX_CELLS` is the default limit (20 million cells, several GB of memory for the 2D
builders and the most a 24 GB machine builds in 3D); every builder takes ``max_cells=``
to raise or lower it (``max_cells=float("inf")`` switches the check off).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import OptionError

__all__ = ["MAX_CELLS", "check_cells", "polyline_length"]

#: Default limit on the estimated number of cells of one build.
MAX_CELLS = 20_000_000


def polyline_length(lines: Sequence) -> float:
    """Total length of the polylines (points count 0); 0 for input the builder will
    refuse later with its own message."""
    total = 0.0
    for line in lines if lines is not None else ():
        try:
            p = np.asarray(line, dtype=float)
        except (TypeError, ValueError):
            continue
        if p.ndim == 2 and len(p) > 1 and np.all(np.isfinite(p)):
            total += float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
    return total


def surface_area(surfaces: Sequence) -> float:
    """Total area of planar polygons in 3D (fan from the first vertex); 0 for others."""
    total = 0.0
    for s in surfaces if surfaces is not None else ():
        try:
            p = np.asarray(s, dtype=float)
        except (TypeError, ValueError):
            continue
        if p.ndim == 2 and p.shape[1] == 3 and len(p) >= 3 and np.all(np.isfinite(p)):
            v = p[1:] - p[0]
            total += 0.5 * float(np.linalg.norm(np.cross(v[:-1], v[1:]), axis=1).sum())
    return total


def check_cells(estimate: float, max_cells: float | None, what: str) -> None:
    """Refuse a build whose estimated cell count exceeds ``max_cells`` (default
    :data:`MAX_CELLS`), naming the estimate and how to go on.

    Examples
    --------
    >>> check_cells(1e6, None, "cell_size 1")
    >>> check_cells(4e18, None, "cell_size 1e-09 on a 1 x 1 domain")
    Traceback (most recent call last):
    ...
    pebigrid.errors.OptionError: cell_size 1e-09 on a 1 x 1 domain would make about 4e+18 cells, more than max_cells = 20000000: give a larger cell_size, or max_cells= to go on
    """
    limit = MAX_CELLS if max_cells is None else max_cells
    try:
        limit = float(limit)
    except (TypeError, ValueError):
        raise OptionError(f"max_cells must be a number, got {max_cells!r}") from None
    if not limit > 0:
        raise OptionError(f"max_cells must be positive, got {max_cells!r}")
    if estimate > limit:
        shown = int(limit) if np.isfinite(limit) else limit
        raise OptionError(
            f"{what} would make about {estimate:.2g} cells, more than max_cells = {shown}: "
            f"give a larger cell_size, or max_cells= to go on")
