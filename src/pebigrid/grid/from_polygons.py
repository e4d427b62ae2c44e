"""A 2D Grid from cell polygons given as node rings (what MODFLOW's DISV and meshio's
polygon meshes hold): faces are the edges, shared by two cells or on the outline."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InvalidGridError
from .arrays import Csr
from .core import Grid

__all__ = ["grid_from_polygons_2d"]


def grid_from_polygons_2d(nodes: ArrayLike, rings: Sequence[ArrayLike], *,
                          sites: ArrayLike | None = None, kind: str = "polygons2D",
                          info: dict | None = None) -> Grid:
    """The 2D grid whose cells are the polygons ``nodes[rings[c]]``.

    Parameters
    ----------
    nodes : (n, 2) array_like [m]
    rings : sequence of (k,) int array_like
        Node indices of each cell's polygon, in order, either orientation (clockwise
        rings are reversed: a Grid's cells run counter-clockwise).
    sites : (num_cells, 2) array_like, optional
        Cell sites; default the cells' centroids.
    kind, info
        The Grid's ``kind`` and ``info``.

    Returns
    -------
    Grid

    Raises
    ------
    InvalidGridError
        A ring of fewer than 3 nodes or an index out of range, or an edge shared by more
        than two cells.

    Examples
    --------
    >>> G = grid_from_polygons_2d([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]],
    ...                           [[0, 1, 4, 3], [1, 2, 5, 4]])
    >>> G.num_cells, G.num_faces, G.geometry.cell_volumes.tolist()
    (2, 7, [1.0, 1.0])
    """
    xy = np.asarray(nodes, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise InvalidGridError(f"nodes must be (n, 2), got shape {xy.shape}")
    rings = [np.asarray(r, dtype=np.int64).ravel() for r in rings]
    if any(r.size < 3 for r in rings):
        raise InvalidGridError("every cell polygon needs at least 3 nodes")
    counts = np.array([r.size for r in rings], np.int64)
    ring = np.concatenate(rings) if rings else np.zeros(0, np.int64)
    if ring.size and (ring.min() < 0 or ring.max() >= len(xy)):
        raise InvalidGridError(f"a cell polygon names a node outside 0 .. {len(xy) - 1}")
    owner = np.repeat(np.arange(len(rings)), counts)
    start = np.repeat(np.cumsum(counts) - counts, counts)
    local = np.arange(ring.size) - start
    nxt = ring[start + (local + 1) % np.repeat(counts, counts)]
    # orientation: reverse the clockwise rings (shoelace sign per cell)
    cross = xy[ring, 0] * xy[nxt, 1] - xy[nxt, 0] * xy[ring, 1]
    area2 = np.bincount(owner, cross, minlength=len(rings))
    flip = np.repeat(area2 < 0, counts)
    if flip.any():
        # within a flipped ring, node k becomes node (size - 1 - k)
        size = np.repeat(counts, counts)
        ring = np.where(flip, ring[start + size - 1 - local], ring)
        nxt = ring[start + (local + 1) % size]
    key = np.minimum(ring, nxt) * len(xy) + np.maximum(ring, nxt)
    uniq, face_of, mult = np.unique(key, return_inverse=True, return_counts=True)
    if np.any(mult > 2):
        raise InvalidGridError("an edge is shared by more than two cells")
    nf = uniq.size
    # the first cell of a face is the one whose ring runs a -> b with a its first node
    order = np.argsort(face_of, kind="stable")
    fo = face_of[order]
    lead = np.r_[True, fo[1:] != fo[:-1]] if fo.size else np.zeros(0, bool)
    first = np.full(nf, -1, np.int64)
    first[fo[lead]] = order[lead]
    fnodes = np.column_stack([ring[first], nxt[first]])
    nb = np.full((nf, 2), -1, np.int64)
    nb[:, 0] = owner[first]
    second = order[~lead]
    nb[face_of[second], 1] = owner[second]
    cell_faces = Csr(np.concatenate([[0], np.cumsum(counts)]), face_of.astype(np.int64))
    if sites is None:
        # polygon centroids (shoelace), counter-clockwise now
        c = xy[ring, 0] * xy[nxt, 1] - xy[nxt, 0] * xy[ring, 1]
        a = np.bincount(owner, c, minlength=len(rings))
        cx = np.bincount(owner, (xy[ring, 0] + xy[nxt, 0]) * c, minlength=len(rings))
        cy = np.bincount(owner, (xy[ring, 1] + xy[nxt, 1]) * c, minlength=len(rings))
        with np.errstate(invalid="ignore", divide="ignore"):
            sites = np.column_stack([cx, cy]) / (3.0 * a[:, None])
    return Grid(nodes=xy, face_nodes=Csr(np.arange(nf + 1) * 2, fnodes.ravel()),
                cell_faces=cell_faces, neighbors=nb, sites=np.asarray(sites, np.float64),
                kind=kind, _info=dict(info or {}))
