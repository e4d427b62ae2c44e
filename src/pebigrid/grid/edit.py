"""Editing grids: ``remove_short_edges``."""

from __future__ import annotations

import numpy as np

from .._deprecation import renamed
from ..errors import InvalidGeometryError, OptionError
from .core import Csr, Grid

__all__ = ["remove_short_edges"]


@renamed(G="grid")
def remove_short_edges(grid: Grid, min_length: float) -> Grid:
    """Collapse 2D faces shorter than ``min_length`` into a node.

    Only faces that are neither on a face constraint nor on the boundary are collapsed,
    and a collapsed node keeps the position of a node that lies on a constraint or the
    boundary (so every fault and boundary stays traced exactly); otherwise the two nodes
    meet at the midpoint.  Faces that would need two such pinned nodes to merge are kept.

    Parameters
    ----------
    grid : Grid
        A 2D grid.
    min_length : float [m]
        Faces shorter than this are collapsed; must be positive.

    Returns
    -------
    Grid
        ``grid.info["removed_faces"]`` counts the collapsed faces.  The result is generally
        no longer an exact PEBI grid: moved nodes take faces off the perpendicular
        bisectors, which :func:`pebigrid.quality` reports (``max_bisector_offset``,
        ``tpfa_site_error``).

    See Also
    --------
    MRST ``removeShortEdges``.
    """
    if grid.dim != 2:
        raise InvalidGeometryError("remove_short_edges works on 2D grids")
    L = float(min_length)
    if not (np.isfinite(L) and L > 0):
        raise OptionError(f"min_length must be positive, got {min_length!r}")
    fn = grid.face_nodes.indices.reshape(-1, 2)
    length = grid.geometry.face_areas
    pinned_face = (grid.face_constraint >= 0) | (grid.neighbors < 0).any(axis=1)
    pinned = np.zeros(grid.num_nodes, bool)
    pinned[fn[pinned_face].ravel()] = True
    cand = np.flatnonzero((length < L) & ~pinned_face)
    cand = cand[~(pinned[fn[cand, 0]] & pinned[fn[cand, 1]])]
    # union-find over nodes, refusing to join two pinned groups
    parent = np.arange(grid.num_nodes)
    has_pin = pinned.copy()

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    collapsed = []
    for f in cand[np.argsort(length[cand], kind="stable")]:
        a, b = find(fn[f, 0]), find(fn[f, 1])
        if a == b:
            collapsed.append(f)
            continue
        if has_pin[a] and has_pin[b]:
            continue
        if has_pin[b]:
            a, b = b, a
        parent[b] = a
        collapsed.append(f)
    root = np.array([find(i) for i in range(grid.num_nodes)])
    # positions: pinned node where there is one, else the mean of the group
    xy = grid.nodes.copy()
    groups = np.unique(root)
    sums = np.zeros((grid.num_nodes, 2))
    np.add.at(sums, root, grid.nodes)
    cnt = np.bincount(root, minlength=grid.num_nodes)
    pin_pos = np.full(grid.num_nodes, -1)
    pin_pos[root[pinned]] = np.flatnonzero(pinned)
    for r in groups:
        if cnt[r] > 1:
            xy[r] = grid.nodes[pin_pos[r]] if pin_pos[r] >= 0 else sums[r] / cnt[r]
    new_fn = root[fn]
    keep_face = new_fn[:, 0] != new_fn[:, 1]
    # compact nodes and faces
    used, inv = np.unique(new_fn[keep_face].ravel(), return_inverse=True)
    face_new = np.full(grid.num_faces, -1)
    face_new[keep_face] = np.arange(int(keep_face.sum()))
    cf = grid.cell_faces
    old = cf.indices
    keep_entry = keep_face[old]
    counts = np.bincount(cf.row_of_entry[keep_entry], minlength=grid.num_cells)
    if np.any(counts < 3):
        c = int(np.flatnonzero(counts < 3)[0])
        raise OptionError(
            f"min_length {L:.6g} would collapse cell {c} (fewer than 3 faces left)")
    out = Grid(nodes=xy[used], face_nodes=Csr(np.arange(int(keep_face.sum()) + 1) * 2,
                                               inv),
               cell_faces=Csr.from_counts(counts, face_new[old[keep_entry]]),
               neighbors=grid.neighbors[keep_face], sites=grid.sites,
               face_constraint=grid.face_constraint[keep_face],
               cell_constraint=grid.cell_constraint,
               boundary_segment=grid.boundary_segment[keep_face], site_index=grid.site_index,
               cell_layer=grid.cell_layer, kind=grid.kind, cell_data=grid.cell_data,
               face_data={k: v[keep_face] for k, v in grid.face_data.items()},
               _info=dict(grid._info, removed_faces=int((~keep_face).sum()), min_length=L))
    return out
