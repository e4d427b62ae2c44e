"""Editing the cells of a grid: ``remove_cells`` (MRST ``removeCells``) and ``compartments``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._deprecation import renamed
from ..errors import InvalidGeometryError, InvalidGridError, OptionError
from .core import Csr, Grid

__all__ = ["IndexMaps", "compartments", "gather_rows", "remove_cells"]

#: ``G.info`` arrays known to hold one value per cell / per face (re-indexed by
#: :func:`remove_cells` even where the counts of cells, faces and nodes coincide).


@dataclass(frozen=True, eq=False)
class IndexMaps:
    """Index maps between a grid and the grid :func:`remove_cells` made from it.

    Attributes
    ----------
    cell, face, node : ndarray of int
        For every cell / face / node of the new grid, its index in the old grid
        (new -> old).
    new_cell, new_face, new_node : ndarray of int
        For every cell / face / node of the old grid, its index in the new grid, ``-1``
        where it was removed (old -> new).
    face_flipped : ndarray of bool
        For every face of the new grid: its orientation was reversed (node order and
        ``neighbors`` columns swapped), so that the kept cell is ``neighbors[:, 0]`` of a
        face whose old ``neighbors[:, 0]`` was removed.
    cut_faces : ndarray of int
        New indices of the faces that were interior and are now on the boundary.
    """

    cell: NDArray[np.int64]
    face: NDArray[np.int64]
    node: NDArray[np.int64]
    new_cell: NDArray[np.int64]
    new_face: NDArray[np.int64]
    new_node: NDArray[np.int64]
    face_flipped: NDArray[np.bool_]
    cut_faces: NDArray[np.int64]

    def __post_init__(self) -> None:
        for name in ("cell", "face", "node", "new_cell", "new_face", "new_node",
                     "face_flipped", "cut_faces"):
            a = np.asarray(getattr(self, name))
            a.flags.writeable = False
            object.__setattr__(self, name, a)


def _removal_mask(mask: ArrayLike, n: int) -> NDArray[np.bool_]:
    m = np.asarray(mask)
    if m.dtype == bool:
        if m.shape != (n,):
            raise InvalidGeometryError(
                f"a boolean mask must have one entry per cell ({n}), got shape {m.shape}")
        return m.copy()
    if m.size == 0:
        return np.zeros(n, bool)
    if not np.issubdtype(m.dtype, np.integer):
        raise OptionError(
            f"mask must be booleans (one per cell) or cell indices, got dtype {m.dtype}")
    m = m.ravel()
    bad = (m < 0) | (m >= n)
    if bad.any():
        raise InvalidGeometryError(
            f"cell index {int(m[bad][0])} is out of range [0, {n}) in the removal mask")
    out = np.zeros(n, bool)
    out[m] = True
    return out


def gather_rows(csr: Csr, rows: NDArray, reverse: NDArray | None = None):
    """Counts and concatenated entries of ``rows`` of ``csr`` (rows where ``reverse`` is
    true reversed, e.g. the node cycles of flipped faces).

    Examples
    --------
    >>> c = Csr(np.array([0, 2, 5]), np.array([7, 8, 1, 2, 3]))
    >>> cnt, entries = gather_rows(c, np.array([1, 0]), np.array([True, False]))
    >>> cnt.tolist(), entries.tolist()
    ([3, 2], [3, 2, 1, 7, 8])
    """
    cnt = csr.counts[rows]
    ptr = np.concatenate([[0], np.cumsum(cnt)])
    pos = np.arange(ptr[-1]) - np.repeat(ptr[:-1], cnt)
    if reverse is not None:
        pos = np.where(np.repeat(reverse, cnt), np.repeat(cnt, cnt) - 1 - pos, pos)
    return cnt, csr.indices[np.repeat(csr.indptr[rows], cnt) + pos]


@renamed(G="grid")
def remove_cells(grid: Grid, mask: ArrayLike, *,
                 cut_segment: int | None = None) -> tuple[Grid, IndexMaps]:
    """Remove cells from a grid (MRST ``removeCells``), in 2D or 3D.

    Parameters
    ----------
    grid : Grid
    mask : (num_cells,) array_like of bool, or array_like of int
        The cells to remove: a boolean mask (True = remove) or their indices.
    cut_segment : int, optional
        ``boundary_segment`` of the faces that were between a removed and a kept cell
        and are now on the boundary; default one more than the largest
        ``grid.boundary_segment`` (0 if the grid has none), recorded as
        ``G_new.info["cut_segment"]``.

    Returns
    -------
    G_new : Grid
        The kept cells in their old order.  Faces with no kept cell and nodes on no kept
        face are dropped (both keep their order too).  Where a face's old
        ``neighbors[:, 0]`` is removed, the face is flipped (node order reversed,
        ``neighbors`` columns swapped) so that ``-1`` is always in column 1, as the
        builders produce it; its normal still points out of the kept cell.  Labels
        follow their cells and faces: ``sites``, ``cell_constraint``, ``site_index``,
        ``cell_layer``, ``face_constraint`` (a fault face that becomes a boundary face keeps
        its label), ``boundary_segment`` (``cut_segment`` for the new boundary faces).
        ``cell_data`` and ``face_data`` are re-indexed (``cell_2d``, ``face_interface``
        of layered grids, properties; face data is not re-signed where a face is
        flipped), ``info["well_cells"]``
        lists only the kept cells (new indices); ``info["num_removed_cells"]`` counts
        the removed cells.  ``kind`` is kept.
    maps : IndexMaps
        New -> old (``maps.cell``, ``maps.face``, ``maps.node``) and old -> new
        (``maps.new_cell``, ..., ``-1`` where removed) index maps.

    Raises
    ------
    InvalidGeometryError
        If the mask has the wrong length, an index is out of range, or every cell would
        be removed.

    Notes
    -----
    Removing cells keeps every remaining cell exactly as it was (same faces, nodes and
    volume), so a PEBI grid stays a PEBI grid; the two pieces the removal may leave are
    not connected to each other.

    See Also
    --------
    MRST ``removeCells``.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> grid = example_grid_2d(4, 3)
    >>> H, maps = remove_cells(grid, [0, 5])
    >>> H.num_cells, maps.cell[:3].tolist(), int(maps.new_cell[5])
    (10, [1, 2, 3], -1)
    >>> int(H.info["cut_segment"]), int((H.boundary_segment == H.info["cut_segment"]).sum())
    (0, 6)
    """
    if not isinstance(grid, Grid):
        raise InvalidGridError(f"remove_cells needs a Grid, got {type(grid).__name__}")
    nc, nf, nn = grid.num_cells, grid.num_faces, grid.num_nodes
    remove = _removal_mask(mask, nc)
    keep = ~remove
    if not keep.any():
        raise InvalidGeometryError(f"the mask removes every cell ({nc}) of the grid")
    cell = np.flatnonzero(keep)
    new_cell = np.full(nc, -1, np.int64)
    new_cell[cell] = np.arange(cell.size)

    nb = grid.neighbors
    nbn = np.where(nb >= 0, new_cell[np.maximum(nb, 0)], -1)
    keep_face = (nbn >= 0).any(axis=1)
    face = np.flatnonzero(keep_face)
    new_face = np.full(nf, -1, np.int64)
    new_face[face] = np.arange(face.size)
    nbk = nbn[face]
    flip = nbk[:, 0] < 0
    nbk[flip] = nbk[flip, ::-1]
    was_interior = (nb[face] >= 0).all(axis=1)
    cut = np.flatnonzero(was_interior & (nbk[:, 1] < 0))

    fcnt, old_fn = gather_rows(grid.face_nodes, face, flip)
    node = np.unique(old_fn)
    new_node = np.full(nn, -1, np.int64)
    new_node[node] = np.arange(node.size)
    ccnt, old_cf = gather_rows(grid.cell_faces, cell)

    bseg = grid.boundary_segment[face].copy()
    if cut_segment is None:
        top = int(grid.boundary_segment.max()) if nf else -1
        cut_segment = top + 1 if top >= 0 else 0
    bseg[cut] = int(cut_segment)

    maps = IndexMaps(cell=cell, face=face, node=node, new_cell=new_cell, new_face=new_face,
                     new_node=new_node, face_flipped=flip, cut_faces=cut)
    info = _reindex_info(grid, maps)
    info.update(num_removed_cells=int(nc - cell.size), cut_segment=int(cut_segment))
    G_new = Grid(nodes=grid.nodes[node], face_nodes=Csr.from_counts(fcnt, new_node[old_fn]),
                 cell_faces=Csr.from_counts(ccnt, new_face[old_cf]), neighbors=nbk,
                 sites=grid.sites[cell], face_constraint=grid.face_constraint[face],
                 cell_constraint=grid.cell_constraint[cell], boundary_segment=bseg,
                 site_index=grid.site_index[cell], cell_layer=grid.cell_layer[cell],
                 kind=grid.kind,
                 cell_data={k: v[cell] for k, v in grid.cell_data.items()},
                 face_data={k: v[face] for k, v in grid.face_data.items()}, _info=info)
    return G_new, maps


def _reindex_info(G: Grid, maps: IndexMaps) -> dict:
    """``G``'s builder facts for the grid with cells removed: the cells along each well
    (``well_cells``) renumbered; per-cell and per-face arrays are in ``cell_data`` /
    ``face_data``, re-indexed by the caller."""
    out = dict(G._info)
    if isinstance(out.get("well_cells"), (list, tuple)):
        mapped = []
        for cells in out["well_cells"]:
            c = maps.new_cell[np.asarray(cells, np.int64)]
            mapped.append(c[c >= 0])
        out["well_cells"] = mapped
    return out


@renamed(G="grid")
def compartments(grid: Grid, *, constraints: ArrayLike | None = None) -> NDArray[np.int64]:
    """The compartments (regions) that the fault faces of a grid cut it into.

    Two cells are in the same compartment if a path of interior faces that lie on no face
    constraint joins them: the connected components of the cell graph without the fault
    faces (what MRST's ``processPartition`` gives in worked example 1.6.6).

    Parameters
    ----------
    grid : Grid
        Usually an areal (2D) grid; works in 3D too.
    constraints : array_like of int, optional
        Only the faces of these face constraints (indices in ``grid.face_constraint``) cut;
        default every face with ``grid.face_constraint >= 0``.

    Returns
    -------
    (num_cells,) ndarray of int
        Compartment of each cell, numbered ``0, 1, ...`` in the order of each
        compartment's smallest cell index.

    Notes
    -----
    A fault cuts the grid only where it closes a region: it must run from the boundary
    (or another fault) to the boundary (or another fault).  The cells on the two sides of
    a fault that ends inside the domain stay connected around the fault tip, so such a
    fault does not add a compartment (cells of a split cell, ``grid.site_index``, that the
    boundary itself separates are separate compartments, as they share no face).

    See Also
    --------
    MRST ``processPartition`` (coarsegrid module).

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> grid = example_grid_2d(4, 3)
    >>> fc = np.full(grid.num_faces, -1)
    >>> x = grid.geometry.face_centroids[:, 0]
    >>> fc[np.isclose(x, 2.0)] = 0          # a vertical fault at x = 2 through the box
    >>> from dataclasses import replace
    >>> compartments(replace(grid, face_constraint=fc)).tolist()
    [0, 0, 1, 1, 0, 0, 1, 1, 0, 0, 1, 1]
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if not isinstance(grid, Grid):
        raise InvalidGridError(f"compartments needs a Grid, got {type(grid).__name__}")
    fc = grid.face_constraint
    cutting = fc >= 0 if constraints is None else np.isin(
        fc, np.asarray(constraints, np.int64).ravel())
    nb = grid.neighbors
    inner = (nb >= 0).all(axis=1) & ~cutting
    a, b = nb[inner].T
    nc = grid.num_cells
    A = coo_matrix((np.ones(a.size, np.int8), (a, b)), shape=(nc, nc)).tocsr()
    _, labels = connected_components(A, directed=False)
    # renumber by each compartment's smallest cell
    first = np.full(labels.max() + 1 if nc else 0, nc, np.int64)
    np.minimum.at(first, labels, np.arange(nc))
    rank = np.empty_like(first)
    rank[np.argsort(first, kind="stable")] = np.arange(first.size)
    return rank[labels].astype(np.int64)
