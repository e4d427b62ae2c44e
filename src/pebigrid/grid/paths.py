"""The cells a path passes through (the cells a well perforates)."""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray

from .._deprecation import renamed
from ..errors import InvalidGridError
from ..geometry.polygons import as_points
from .core import Grid, bbox_diameter

__all__ = ["path_cells_2d"]

_EPS = float(np.finfo(np.float64).eps)


def _cell_polygons(G: Grid) -> NDArray:
    cn = G.cell_nodes
    rings = shapely.linearrings(G.nodes[cn.indices], indices=cn.row_of_entry)
    return shapely.polygons(rings)


@renamed(G="grid")
def path_cells_2d(grid: Grid, path) -> NDArray[np.int64]:
    """The cells a polyline passes through, in order along it (the cells a well perforates).

    A cell is listed when the path crosses its interior, once per entry: a path that
    leaves a cell and comes back lists it again.  Stretches of the path running exactly
    along a face (or outside the grid) belong to no cell.

    Parameters
    ----------
    grid : Grid
        A 2D grid.
    path : (k, 2) array_like of float [m]
        The polyline, or a single point ``(2,)`` / ``(1, 2)``.

    Returns
    -------
    (num,) ndarray of int64
        Cell indices in order along the path.  For a point, the one cell containing it
        (the lowest-numbered cell touching it if it lies on a face or node; empty outside
        the grid).

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> grid = example_grid_2d(4, 3)              # cells numbered row by row
    >>> path_cells_2d(grid, [[0.5, 0.5], [3.5, 0.5], [3.5, 2.5]]).tolist()
    [0, 1, 2, 3, 7, 11]
    >>> path_cells_2d(grid, [[2.5, 1.5], [0.5, 1.5], [2.5, 1.6]]).tolist()   # turns back
    [6, 5, 4, 5, 6]
    >>> path_cells_2d(grid, [1.5, 2.5]).tolist()
    [9]
    """
    if grid.dim != 2:
        raise InvalidGridError(f"path_cells_2d needs a 2D grid, got dim={grid.dim}")
    xy = as_points(path, name="path")
    xy = xy[np.r_[True, np.any(xy[1:] != xy[:-1], axis=1)]]
    polys = _cell_polygons(grid)
    tree = shapely.STRtree(polys)
    if xy.shape[0] == 1:
        cand = np.sort(tree.query(shapely.Point(xy[0]), predicate="intersects"))
        strict = cand[shapely.contains_xy(polys[cand], xy[0, 0], xy[0, 1])]
        return (strict[:1] if strict.size else cand[:1]).astype(np.int64)
    eps = 1e-12 * bbox_diameter(grid) + 16.0 * _EPS * float(np.abs(grid.nodes).max())
    a, d = xy[:-1], np.diff(xy, axis=0)
    segs = shapely.linestrings(np.stack([xy[:-1], xy[1:]], axis=1))
    si, ci = tree.query(segs, predicate="intersects")
    parts, k = shapely.get_parts(shapely.intersection(segs[si], polys[ci]), return_index=True)
    line = (shapely.get_type_id(parts) == 1) & (shapely.length(parts) > 0)
    parts, si, ci = parts[line], si[k[line]], ci[k[line]]
    ends = np.stack([shapely.get_coordinates(shapely.get_point(parts, 0)),
                     shapely.get_coordinates(shapely.get_point(parts, -1))], axis=1)
    dd = np.einsum("ij,ij->i", d[si], d[si])
    t = np.einsum("ikj,ij->ik", ends - a[si][:, None], d[si]) / dd[:, None]
    t0, t1 = t.min(axis=1), t.max(axis=1)
    mid = a[si] + (0.5 * (t0 + t1))[:, None] * d[si]
    interior = shapely.contains_xy(polys[ci], mid[:, 0], mid[:, 1]) & \
        (shapely.distance(shapely.boundary(polys[ci]), shapely.points(mid)) > eps)
    si, ci, t0 = si[interior], ci[interior], t0[interior]
    o = np.lexsort((ci, t0, si))
    cells = ci[o].astype(np.int64)
    return cells[np.r_[True, cells[1:] != cells[:-1]]] if cells.size else cells
