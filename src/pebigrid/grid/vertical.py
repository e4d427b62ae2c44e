"""Depth or elevation: what a grid's third coordinate means, and the mirror between them.

MRST, and so layered grids (:func:`pebigrid.make_layered_grid`), take z as *depth*
(growing downward); VTK/ParaView, PFLOTRAN, TOUGH's coordinates and MODFLOW take it as
*elevation*.  A grid says which in ``G.info["vertical"]`` (``"depth"``; no entry means
elevation), and the writers take ``vertical=`` to write the convention of their format:
:func:`in_vertical` mirrors the grid in z when it means the other one.

Examples
--------
>>> import pebigrid
>>> g = pebigrid.make_layered_grid(pebigrid.cartesian_grid_2d((2, 1), (2.0, 1.0)), [1.0])
>>> grid_vertical(g), float(g.nodes[:, 2].max())
('depth', 1.0)
>>> up = in_vertical(g, "elevation")
>>> grid_vertical(up), float(up.nodes[:, 2].min()), bool((up.geometry.cell_volumes > 0).all())
('elevation', -1.0, True)
"""

from __future__ import annotations

import numpy as np

from ..errors import OptionError
from .cells import gather_rows
from .core import Csr, Grid

__all__ = ["VERTICAL", "grid_vertical", "in_vertical", "mirrored_z"]

#: What a file's (or a grid's) third coordinate means: elevation (up) or depth (down).
VERTICAL = ("elevation", "depth")

def grid_vertical(grid: Grid) -> str:
    """What ``grid``'s z means: ``G.info["vertical"]`` (layered grids say ``"depth"``),
    else ``"elevation"``."""
    v = str(grid.info.get("vertical", "elevation"))
    return v if v in VERTICAL else "elevation"


def mirrored_z(grid: Grid) -> Grid:
    """``grid`` mirrored in z (z -> -z), every face's node cycle reversed so that its
    normal still points from ``neighbors[:, 0]`` to ``neighbors[:, 1]`` (a mirror flips
    orientation); ``info["vertical"]`` is swapped.  Exact: mirroring twice gives the
    grid back bit for bit."""
    from dataclasses import replace

    if grid.dim != 3:
        return grid
    flip = np.array([1.0, 1.0, -1.0])
    fn = grid.face_nodes
    every = np.arange(fn.num_rows)
    _, reversed_nodes = gather_rows(fn, every, np.ones(fn.num_rows, dtype=bool))
    info = dict(grid._info)
    info["vertical"] = "elevation" if grid_vertical(grid) == "depth" else "depth"
    return replace(grid, nodes=grid.nodes * flip,
                   sites=None if grid.sites is None else grid.sites * flip,
                   face_nodes=Csr(fn.indptr, reversed_nodes), _info=info)


def in_vertical(grid: Grid, vertical: str | None) -> Grid:
    """``grid`` with its z meaning ``vertical`` (``"elevation"`` or ``"depth"``; ``None``
    or ``"as-is"`` keeps it): mirrored when it means the other."""
    if vertical is None or vertical == "as-is" or grid.dim != 3:
        return grid
    if vertical not in VERTICAL:
        raise OptionError(f"vertical must be 'elevation', 'depth' or 'as-is', got "
                          f"{vertical!r}")
    return grid if grid_vertical(grid) == vertical else mirrored_z(grid)
