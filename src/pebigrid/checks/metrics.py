"""Grid quality metrics and the two-point-flux (TPFA) linear-pressure test.

Every function here is vectorised over the CSR arrays of a :class:`~pebigrid.grid.Grid`
and works in 2D and 3D.  :func:`quality` gathers the metrics in a :class:`QualityReport`;
:func:`pebigrid.testing.assert_valid_grid` turns them into pass/fail checks.

Sign conventions: the unit normal of face ``f`` points from ``neighbors[f, 0]`` to
``neighbors[f, 1]``; for a cell ``c`` that is ``neighbors[f, 1]`` the outward normal is
``-normal``.  All distances between sites and faces are *signed* projections on that normal:
on a non-convex boundary a site can lie behind its own boundary face, or outside its cell.

The linear-pressure test solves ``-div(grad p) = 0`` (unit permeability) on the cells that
touch no boundary face, with ``p = g . x`` fixed in the cells that do.  Between the sites of
an exact PEBI grid the site-to-site vector is parallel to the face normal, so the two-point
flux ``A_f (p_0 - p_1) / (n_f . (x_1 - x_0))`` is exact for linear fields and the solve
reproduces ``g . x`` to round-off.  With cell centroids as the points (what MRST's
``computeTrans``/``incompTPFA`` use) the error is what an MRST-like simulator sees.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._deprecation import renamed
from ..errors import InvalidGridError
from ..grid.core import Grid, bbox_diameter

__all__ = [
    "QualityReport",
    "quality",
    "tpfa_linear_pressure_error",
    "cell_closure_errors",
    "face_orthogonality_angles",
    "face_bisector_offsets",
    "duplicate_nodes",
    "sites_inside_cells",
    "cell_diameters",
    "cell_elongations",
    "neighbour_volume_ratios",
    "nonconvex_cells",
]

#: Gradient of the linear test field ``p = g . x`` (the one the NOTES quote for MRST).
DEFAULT_GRADIENT_2D = (1.0, 0.37)
DEFAULT_GRADIENT_3D = (1.0, 0.37, 0.23)

#: Nodes closer than this times the bounding-box diameter count as duplicates.
DUPLICATE_NODE_RTOL = 1e-12


# --------------------------------------------------------------------------- helpers
def _row_sum(values: NDArray, rows: NDArray, num_rows: int) -> NDArray:
    """Sum ``values`` (1-D or 2-D) grouped by ``rows``."""
    if values.ndim == 1:
        return np.bincount(rows, weights=values, minlength=num_rows)
    out = np.zeros((num_rows, values.shape[1]))
    for k in range(values.shape[1]):  # loop over the 2 or 3 coordinates only
        out[:, k] = np.bincount(rows, weights=values[:, k], minlength=num_rows)
    return out


def cell_face_entries(g: Grid) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray]:
    """Cell, face and orientation sign of every ``cell_faces`` entry.

    ``sign`` is +1 where the face normal points out of the cell, -1 where it points in.
    """
    cf = g.cell_faces
    faces = cf.indices
    cells = cf.row_of_entry
    sign = np.where(g.neighbors[faces, 0] == cells, 1.0, -1.0)
    return cells, faces, sign


def next_in_row(indptr: NDArray[np.int64]) -> NDArray[np.int64]:
    """For every CSR entry, the index of the next entry of its row (cyclically)."""
    nnz = int(indptr[-1])
    nxt = np.arange(1, nnz + 1, dtype=np.int64)
    counts = np.diff(indptr)
    nonempty = counts > 0
    nxt[indptr[1:][nonempty] - 1] = indptr[:-1][nonempty]
    return nxt


def _interior_faces(g: Grid) -> NDArray[np.int64]:
    return np.flatnonzero((g.neighbors >= 0).all(axis=1))


def _has_sites(g: Grid) -> bool:
    return bool(g.num_cells > 0 and np.isfinite(g.sites).all())



def index_range_problem(g: Grid) -> tuple[str, str] | None:
    """Name and describe the first out-of-range index (or 2D face without 2 nodes).

    Returns ``(check, message)``, or None if there is none.  Geometry cannot be computed
    before these hold, so :func:`quality` checks them too.
    """
    nn, nf, nc = g.num_nodes, g.num_faces, g.num_cells
    checks = (
        ("face_nodes", g.face_nodes.indices, 0, nn, "node"),
        ("cell_faces", g.cell_faces.indices, 0, nf, "face"),
        ("neighbors", g.neighbors.ravel(), -1, nc, "cell"),
    )
    for name, idx, low, high, what in checks:
        bad = np.flatnonzero((idx < low) | (idx >= high))
        if bad.size:
            shown = ", ".join(f"entry {i} = {idx[i]}" for i in bad[:5])
            return ("index ranges", f"{name} holds {bad.size} {what} indices outside "
                    f"[{low}, {high}): {shown}" + (" ..." if bad.size > 5 else ""))
    if g.dim == 2 and (g.face_nodes.counts != 2).any():
        bad = np.flatnonzero(g.face_nodes.counts != 2)
        return ("face nodes", f"2D faces need exactly 2 nodes; {bad.size} faces do not: "
                + ", ".join(f"face {f}" for f in bad[:5]) + (" ..." if bad.size > 5 else ""))
    return None


def _gradient(g: Grid, gradient: ArrayLike | None) -> NDArray[np.float64]:
    if gradient is None:
        gradient = DEFAULT_GRADIENT_2D if g.dim == 2 else DEFAULT_GRADIENT_3D
    grad = np.asarray(gradient, dtype=np.float64).ravel()
    if grad.size != g.dim or not np.isfinite(grad).all():
        raise ValueError(f"gradient must have {g.dim} finite components for a {g.dim}D grid, "
                         f"got {gradient!r}")
    return grad


# --------------------------------------------------------------------------- metrics
@renamed(g="grid")
def cell_closure_errors(grid: Grid) -> NDArray[np.float64]:
    """Relative closure error of every cell.

    Parameters
    ----------
    grid : Grid

    Returns
    -------
    (num_cells,) ndarray of float [-]
        ``|sum_f s_cf A_f n_f| / sum_f A_f`` over the faces ``f`` of each cell, with
        ``s_cf = +1`` where the face normal points out of the cell and -1 where it points in.
        Zero (to round-off) for every closed, consistently oriented cell; ``inf`` for a cell
        with no face area.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> float(cell_closure_errors(example_grid_2d()).max()) < 1e-14
    True
    """
    geo = grid.geometry
    cells, faces, sign = cell_face_entries(grid)
    area = geo.face_areas[faces]
    vec = np.nan_to_num(geo.face_normals[faces]) * (sign * area)[:, None]
    total = np.bincount(cells, weights=area, minlength=grid.num_cells)
    residual = np.linalg.norm(_row_sum(vec, cells, grid.num_cells), axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        err = residual / total
    err[~(total > 0)] = np.inf
    return err


@renamed(g="grid")
def face_orthogonality_angles(grid: Grid) -> NDArray[np.float64]:
    """Angle between the site-to-site vector and the normal of every face [rad].

    Parameters
    ----------
    grid : Grid
        With finite ``sites``.

    Returns
    -------
    (num_faces,) ndarray of float [rad]
        For an interior face, the angle in ``[0, pi]`` between ``sites[c1] - sites[c0]``
        (``(c0, c1) = neighbors[f]``) and the unit normal: 0 on a PEBI grid, near ``pi``
        where the sites lie on the wrong sides of the face.  NaN for boundary faces and for
        interior faces whose two cells share the same site.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> float(np.nanmax(face_orthogonality_angles(example_grid_2d())))
    0.0
    """
    out = np.full(grid.num_faces, np.nan)
    f = _interior_faces(grid)
    v = grid.sites[grid.neighbors[f, 1]] - grid.sites[grid.neighbors[f, 0]]
    n = grid.geometry.face_normals[f]
    along = np.einsum("ij,ij->i", v, n)
    across = np.linalg.norm(v - along[:, None] * n, axis=1)
    angle = np.arctan2(across, along)
    angle[~(np.linalg.norm(v, axis=1) > 0)] = np.nan
    out[f] = angle
    return out


@renamed(g="grid")
def face_bisector_offsets(grid: Grid) -> NDArray[np.float64]:
    """Distance of every face centroid from the bisector of its two sites, relative.

    Parameters
    ----------
    grid : Grid
        With finite ``sites``.

    Returns
    -------
    (num_faces,) ndarray of float [-]
        For an interior face with sites ``s0, s1`` and centroid ``c``:
        ``|(c - (s0 + s1) / 2) . (s1 - s0)| / |s1 - s0|^2``, the distance of the centroid
        from the perpendicular bisector plane divided by the site distance; 0 on a PEBI grid.
        NaN for boundary faces and for faces between cells that share a site.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> float(np.nanmax(face_bisector_offsets(example_grid_2d())))
    0.0
    """
    out = np.full(grid.num_faces, np.nan)
    f = _interior_faces(grid)
    s0 = grid.sites[grid.neighbors[f, 0]]
    s1 = grid.sites[grid.neighbors[f, 1]]
    v = s1 - s0
    d2 = np.einsum("ij,ij->i", v, v)
    off = np.einsum("ij,ij->i", grid.geometry.face_centroids[f] - 0.5 * (s0 + s1), v)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(off) / d2
    rel[~(d2 > 0)] = np.nan
    out[f] = rel
    return out


@renamed(g="grid")
def duplicate_nodes(grid: Grid, *, rtol: float = DUPLICATE_NODE_RTOL) -> NDArray[np.int64]:
    """Pairs of nodes closer than ``rtol`` times the bounding-box diameter.

    Parameters
    ----------
    grid : Grid
    rtol : float, default 1e-12
        Distance tolerance relative to the diameter of the nodes' bounding box.

    Returns
    -------
    (k, 2) ndarray of int64
        Node pairs ``(i, j)`` with ``i < j``, sorted.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> duplicate_nodes(example_grid_2d()).shape
    (0, 2)
    """
    from scipy.spatial import cKDTree

    if grid.num_nodes < 2:
        return np.zeros((0, 2), dtype=np.int64)
    r = rtol * bbox_diameter(grid)
    pairs = cKDTree(grid.nodes).query_pairs(r=r, output_type="ndarray").astype(np.int64)
    pairs = np.sort(pairs.reshape(-1, 2), axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def _winding_numbers(g: Grid, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Winding number (2D) or solid angle / 4 pi (3D) of each cell's boundary about a point.

    About 1 for a point inside its cell, 0 outside, 1/2 on the boundary (cells oriented
    outward; an inside-out cell gives -1).
    """
    cells, faces, sign = cell_face_entries(g)
    nodes = g.nodes
    if g.dim == 2:
        fn = g.face_nodes.indices.reshape(-1, 2)
        a = np.where(sign > 0, fn[faces, 0], fn[faces, 1])
        b = np.where(sign > 0, fn[faces, 1], fn[faces, 0])
        pa = nodes[a] - points[cells]
        pb = nodes[b] - points[cells]
        cross = pa[:, 0] * pb[:, 1] - pa[:, 1] * pb[:, 0]
        angle = np.arctan2(cross, np.einsum("ij,ij->i", pa, pb))
        return np.bincount(cells, weights=angle, minlength=g.num_cells) / (2.0 * np.pi)
    fn = g.face_nodes
    counts = fn.counts
    centre = _row_sum(nodes[fn.indices], fn.row_of_entry, fn.num_rows)
    centre /= np.maximum(counts, 1)[:, None]
    nxt = next_in_row(fn.indptr)
    # Fan triangles (x_i, x_{i+1}, face centre) of every (cell, face) entry.
    ntri = counts[faces]
    entry = np.repeat(np.arange(faces.size), ntri)
    within = np.arange(entry.size) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    tri = np.repeat(fn.indptr[faces], ntri) + within
    p = points[cells[entry]]
    a = nodes[fn.indices[tri]] - p
    b = nodes[fn.indices[nxt[tri]]] - p
    c = centre[faces[entry]] - p
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc
           + np.einsum("ij,ij->i", a, c) * lb + np.einsum("ij,ij->i", b, c) * la)
    omega = 2.0 * np.arctan2(num, den) * sign[entry]
    return np.bincount(cells[entry], weights=omega, minlength=g.num_cells) / (4.0 * np.pi)


# --------------------------------------------------------------------------- cell shape
#: Elongation of the reference cells: diameter^2 / area of a regular hexagon (2D),
#: diameter^3 / volume of a cube (3D), so that those cells have elongation 1.
_REFERENCE_ELONGATION = {2: 8.0 / (3.0 * np.sqrt(3.0)), 3: 3.0 * np.sqrt(3.0)}
_CHUNK_CELLS = 1 << 15


def _cell_node_table(g: Grid):
    """Nodes of every cell (each once), padded: ``(num_cells, k)`` indices, -1 pads."""
    cf, fnodes = g.cell_faces, g.face_nodes
    cells = cf.row_of_entry
    per = fnodes.counts[cf.indices]
    cell = np.repeat(cells, per)
    starts = fnodes.indptr[cf.indices]
    node = fnodes.indices[np.repeat(starts, per) + np.arange(per.sum()) -
                          np.repeat(np.cumsum(per) - per, per)]
    key = np.unique(cell * max(g.num_nodes, 1) + node)
    cell, node = key // max(g.num_nodes, 1), key % max(g.num_nodes, 1)
    count = np.bincount(cell, minlength=g.num_cells)
    k = int(count.max()) if count.size else 0
    table = np.full((g.num_cells, max(k, 1)), -1, np.int64)
    pos = np.arange(cell.size) - np.repeat(np.cumsum(count) - count, count)
    table[cell, pos] = node
    return table


@renamed(g="grid")
def cell_diameters(grid: Grid) -> NDArray[np.float64]:
    """Largest distance between two nodes of each cell [m]."""
    table = _cell_node_table(grid)
    out = np.zeros(grid.num_cells)
    for lo in range(0, grid.num_cells, _CHUNK_CELLS):
        t = table[lo:lo + _CHUNK_CELLS]
        x = np.where((t >= 0)[..., None], grid.nodes[np.maximum(t, 0)], np.nan)
        d = np.sqrt(np.nansum((x[:, :, None, :] - x[:, None, :, :]) ** 2, axis=-1))
        out[lo:lo + _CHUNK_CELLS] = np.nanmax(d, axis=(1, 2))
    return out


@renamed(g="grid")
def cell_elongations(grid: Grid) -> NDArray[np.float64]:
    """Elongation of every cell: ``diameter^dim / volume``, normalised so that a regular
    hexagon (2D) or a cube (3D) has 1.  Needles and slivers have large values; the
    smallest possible value is about 0.9 (a disc-like cell).

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> cell_elongations(example_grid_2d(2, 1)).round(3).tolist()   # unit squares
    [1.299, 1.299]
    """
    vol = grid.geometry.cell_volumes
    with np.errstate(divide="ignore", invalid="ignore"):
        e = cell_diameters(grid) ** grid.dim / vol / _REFERENCE_ELONGATION[grid.dim]
    return np.where(vol > 0, e, np.inf)


@renamed(g="grid")
def neighbour_volume_ratios(grid: Grid) -> NDArray[np.float64]:
    """For every face, the larger over the smaller volume of its two cells (1 on the
    boundary): a simulator's conditioning suffers where this jumps."""
    vol = grid.geometry.cell_volumes
    nb = grid.neighbors
    inner = (nb >= 0).all(axis=1)
    a = vol[np.maximum(nb[:, 0], 0)]
    b = vol[np.maximum(nb[:, 1], 0)]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.maximum(a, b) / np.minimum(a, b)
    return np.where(inner, r, 1.0)


@renamed(g="grid")
def nonconvex_cells(grid: Grid, *, rtol: float = 1e-9) -> NDArray[np.bool_]:
    """Cells that are not convex: some node of the cell lies outside the half-space of
    one of its faces (by more than ``rtol`` of the cell's diameter).  MRST's 2D
    ``computeGeometry`` and VTK's polyhedron volume are wrong on such cells."""
    table = _cell_node_table(grid)
    cf = grid.cell_faces
    cells, faces, sign = cell_face_entries(grid)
    geo = grid.geometry
    n_out = geo.face_normals[faces] * sign[:, None]       # outward unit normals
    c = geo.face_centroids[faces]
    diam = cell_diameters(grid)
    bad = np.zeros(grid.num_cells, bool)
    for lo in range(0, cells.size, 4 * _CHUNK_CELLS):
        sl = slice(lo, lo + 4 * _CHUNK_CELLS)
        t = table[cells[sl]]
        x = grid.nodes[np.maximum(t, 0)]
        d = np.einsum("ekd,ed->ek", x - c[sl][:, None, :], n_out[sl])
        d = np.where(t >= 0, d, -np.inf)
        out = d.max(axis=1) > rtol * diam[cells[sl]]
        np.logical_or.at(bad, cells[sl][out], True)
    del cf
    return bad


@renamed(g="grid")
def sites_inside_cells(grid: Grid) -> NDArray[np.bool_]:
    """Whether each cell's site lies inside (or on the boundary of) the cell.

    On a clipped grid with a non-convex boundary a site can lie outside its own cell; this
    is allowed (TPFA between sites stays exact) and reported by :func:`quality`.

    Parameters
    ----------
    grid : Grid
        With finite ``sites``.

    Returns
    -------
    (num_cells,) ndarray of bool
        From the winding number (2D) or solid angle (3D) of the cell boundary about the site.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> bool(sites_inside_cells(example_grid_2d()).all())
    True
    """
    return np.abs(_winding_numbers(grid, grid.sites)) > 0.25


# --------------------------------------------------------------------------- TPFA
def tpfa_pressure(
    g: Grid, points: str, gradient: ArrayLike | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """TPFA pressure and the exact linear field at the points, both shifted by a constant.

    Returns ``(p, exact)``, each (num_cells,); ``p`` is NaN where the solve failed.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import MatrixRankWarning, spsolve

    grad = _gradient(g, gradient)
    geo = g.geometry
    if points == "sites":
        if not _has_sites(g):
            raise InvalidGridError("the grid has no finite sites; use points='centroids'")
        x = g.sites
    elif points == "centroids":
        x = geo.cell_centroids
    else:
        raise ValueError(f"points must be 'sites' or 'centroids', got {points!r}")
    nc = g.num_cells
    # Shift the origin into the grid: a constant in p changes nothing but round-off.
    origin = g.nodes.min(axis=0) if g.num_nodes else np.zeros(g.dim)
    exact = (x - origin) @ grad
    if nc == 0:
        return exact.copy(), exact
    nb = g.neighbors
    fixed = np.zeros(nc, dtype=bool)
    on_boundary = nb[(nb < 0).any(axis=1)].ravel()
    fixed[on_boundary[on_boundary >= 0]] = True
    free = ~fixed
    p = exact.copy()
    if not free.any():
        return p, exact
    f = _interior_faces(g)
    c0, c1 = nb[f, 0], nb[f, 1]
    area = geo.face_areas[f]
    n = geo.face_normals[f]
    with np.errstate(invalid="ignore", divide="ignore"):
        if points == "sites":
            # Signed projection of the site-to-site vector on the normal: exact on PEBI.
            trans = area / np.einsum("ij,ij->i", x[c1] - x[c0], n)
        else:
            # MRST computeTrans: half transmissibilities from centroid to face centroid,
            # signed (a centroid can lie behind the face), combined harmonically.
            fc = geo.face_centroids[f]
            d0 = fc - x[c0]
            d1 = fc - x[c1]
            t0 = area * np.einsum("ij,ij->i", d0, n) / np.einsum("ij,ij->i", d0, d0)
            t1 = -area * np.einsum("ij,ij->i", d1, n) / np.einsum("ij,ij->i", d1, d1)
            trans = 1.0 / (1.0 / t0 + 1.0 / t1)
    touches_free = free[c0] | free[c1]
    if not np.isfinite(trans[touches_free]).all():
        p[free] = np.nan
        return p, exact
    rows = np.concatenate([c0, c1, c0, c1])
    cols = np.concatenate([c0, c1, c1, c0])
    vals = np.concatenate([trans, trans, -trans, -trans])
    vals[~np.isfinite(vals)] = 0.0  # faces between two fixed cells play no part
    lap = coo_matrix((vals, (rows, cols)), shape=(nc, nc)).tocsr()
    free_idx = np.flatnonzero(free)
    fixed_idx = np.flatnonzero(fixed)
    a_ff = lap[free_idx][:, free_idx].tocsc()
    rhs = -(lap[free_idx][:, fixed_idx] @ exact[fixed_idx])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MatrixRankWarning)
        with np.errstate(all="ignore"):
            sol = np.atleast_1d(spsolve(a_ff, rhs))
    p[free_idx] = sol
    return p, exact


def relative_max_error(p: NDArray[np.float64], exact: NDArray[np.float64]) -> float:
    if p.size == 0:
        return 0.0
    err = np.abs(p - exact)
    if not np.isfinite(err).all():
        return math.inf
    span = float(exact.max() - exact.min())
    top = float(err.max())
    if top == 0.0:
        return 0.0
    return top / span if span > 0 else math.inf


@renamed(g="grid")
def tpfa_linear_pressure_error(
    grid: Grid,
    *,
    points: Literal["sites", "centroids"] = "sites",
    gradient: ArrayLike | None = None,
) -> float:
    """Relative max error of a TPFA solve of a linear pressure field.

    Solves ``-div(grad p) = 0`` with unit permeability by two-point flux between the cells'
    points, with ``p = a . x`` fixed in every cell that has a boundary face.

    Parameters
    ----------
    grid : Grid
    points : {"sites", "centroids"}, default "sites"
        ``"sites"``: transmissibility ``T_f = A_f / (n_f . (x_1 - x_0))`` between the sites,
        the signed projection of the site-to-site vector on the unit normal (exact on a PEBI
        grid, no half transmissibilities needed).  ``"centroids"``: as MRST's
        ``computeTrans``, half transmissibilities ``t_i = A_f (c_f - x_i) . n_i /
        |c_f - x_i|^2`` (``n_i`` the normal out of cell ``i``, ``c_f`` the face centroid,
        ``x_i`` the cell centroid), signed and combined harmonically.
    gradient : (dim,) array_like of float, optional
        ``a``; default ``(1, 0.37)`` in 2D and ``(1, 0.37, 0.23)`` in 3D.

    Returns
    -------
    float [-]
        ``max |p - a . x| / (max a . x - min a . x)`` over all cells; 0 if no cell is free
        (every cell touches the boundary); ``inf`` if the system is singular or a
        transmissibility is infinite (two cells whose points coincide share a face).

    Raises
    ------
    InvalidGridError
        If ``points="sites"`` and the grid has no (finite) sites.

    See Also
    --------
    quality : reports both variants.

    Notes
    -----
    MRST's ``incompTPFA`` on upr's grids gives centroid errors of a few 1e-3 (see
    ``shared/NOTES.md``); an exact PEBI grid gives a site error near 1e-12.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> tpfa_linear_pressure_error(example_grid_2d()) < 1e-12
    True
    """
    p, exact = tpfa_pressure(grid, points, gradient)
    return relative_max_error(p, exact)


# --------------------------------------------------------------------------- report
#: what each field of :class:`QualityReport` means, with its unit (the reports print it)
METRIC_MEANINGS: dict[str, str] = {
    "dim": "spatial dimension",
    "num_cells": "cells", "num_faces": "faces", "num_nodes": "nodes",
    "num_boundary_faces": "faces on the domain boundary (one cell)",
    "num_interior_cells": "cells with no boundary face",
    "max_faces_per_cell": "most faces of one cell",
    "min_cell_volume": "smallest cell [m^2 in 2D, m^3 in 3D]",
    "max_cell_volume": "largest cell [m^2 in 2D, m^3 in 3D]",
    "total_volume": "sum of the cells [m^2 in 2D, m^3 in 3D]",
    "num_nonpositive_volume_cells": "cells of zero or negative volume (must be 0)",
    "domain_measure": "the domain's area or volume, when given",
    "relative_volume_error": "|cells' sum - domain| / domain",
    "max_closure_error": "largest |sum of outward face area vectors| per cell, relative "
                         "(0 for closed cells)",
    "min_face_area": "shortest face [m in 2D, m^2 in 3D]",
    "max_face_area": "longest face [m in 2D, m^2 in 3D]",
    "face_area_ratio": "longest face / shortest face (mixes cell sizes on graded grids)",
    "min_relative_face_area": "shortest face / size of its smaller cell (sqrt(area) in 2D, "
                              "volume^(2/3) in 3D)",
    "num_duplicate_nodes": "nodes within 1e-12 diameters of another (must be 0)",
    "max_orthogonality_angle": "largest angle between a face normal and the line of its "
                               "two sites [rad] (0 on a PEBI grid)",
    "max_bisector_offset": "largest distance of a face from the perpendicular bisector of "
                           "its sites, relative to the sites' distance (0 on a PEBI grid)",
    "num_split_cells": "cells sharing a site with another (a Voronoi cell cut apart by a "
                       "non-convex boundary)",
    "num_sites_outside_cell": "cells whose site lies outside the cell (allowed near a "
                              "clipped boundary; TPFA then uses the site as the cell centre)",
    "tpfa_site_error": "max relative error of a two-point-flux solve of a linear pressure, "
                       "cell centres at the sites",
    "tpfa_centroid_error": "the same, cell centres at the centroids (MRST's default)",
    "max_elongation": "largest cell diameter^d / volume (1 for a regular hexagon or cube)",
    "worst_elongation_at": "centroid of that cell [m]",
    "num_elongated_cells": "cells of elongation above 5",
    "max_neighbour_volume_ratio": "largest volume ratio of two cells sharing a face",
    "worst_neighbour_ratio_at": "centroid of that face [m]",
    "num_nonconvex_cells": "non-convex cells",
    "cell_size": "the grid's cell size h [m]",
    "min_cell_volume_relative": "smallest cell / h^d",
    "pressure_gradient": "gradient of the linear pressure of the TPFA test",
}

#: where a value asks a look: ``field -> (bound, "above" or "below", why)``; past them
#: a simulator's time step or conditioning suffers (the reports flag them)
ATTENTION: dict[str, tuple[float, str, str]] = {
    "face_area_ratio": (1e4, "above", "faces of very different sizes"),
    "min_relative_face_area": (1e-3, "below", "tiny faces: ill-conditioned fluxes"),
    "max_elongation": (10.0, "above", "needle or sliver cells"),
    "max_neighbour_volume_ratio": (10.0, "above", "volume jumps between neighbours"),
    "min_cell_volume_relative": (0.01, "below", "a cell far below h^d sets the time step"),
    "max_orthogonality_angle": (0.1, "above", "non-orthogonal faces: TPFA inconsistent"),
    "tpfa_site_error": (1e-6, "above", "TPFA does not reproduce a linear field"),
    "num_nonpositive_volume_cells": (0, "above", "broken cells"),
    "num_duplicate_nodes": (0, "above", "coincident nodes"),
}


def attention(report: QualityReport) -> dict[str, str]:
    """The fields of ``report`` past the :data:`ATTENTION` bounds, each with why.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> attention(quality(example_grid_2d()))
    {}
    """
    out = {}
    for name, (bound, side, why) in ATTENTION.items():
        value = getattr(report, name, None)
        if value is None or not np.isfinite(value):
            continue
        if (value > bound) if side == "above" else (value < bound):
            out[name] = f"{side} {bound:g}: {why}"
    return out


@dataclass(frozen=True)
class QualityReport:
    """Quality metrics of a grid; see :func:`quality` for how each is computed.

    Fields that cannot be computed (no sites, no interior faces, no domain measure given)
    are ``None``.  Areas are lengths in 2D and volumes are areas in 2D.
    """

    dim: int
    num_cells: int
    num_faces: int
    num_nodes: int
    num_boundary_faces: int
    num_interior_cells: int
    max_faces_per_cell: int
    min_cell_volume: float
    max_cell_volume: float
    total_volume: float
    num_nonpositive_volume_cells: int
    domain_measure: float | None
    relative_volume_error: float | None
    max_closure_error: float
    min_face_area: float
    max_face_area: float
    face_area_ratio: float
    min_relative_face_area: float
    num_duplicate_nodes: int
    max_orthogonality_angle: float | None
    max_bisector_offset: float | None
    num_split_cells: int
    num_sites_outside_cell: int | None
    tpfa_site_error: float | None
    tpfa_centroid_error: float
    max_elongation: float
    worst_elongation_at: tuple[float, ...]
    num_elongated_cells: int
    max_neighbour_volume_ratio: float
    worst_neighbour_ratio_at: tuple[float, ...]
    num_nonconvex_cells: int
    cell_size: float | None
    min_cell_volume_relative: float | None
    pressure_gradient: tuple[float, ...]

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain ``dict`` (field order kept)."""
        return asdict(self)

    def _rows(self) -> list[tuple[str, str]]:
        rows = []
        for fld in fields(self):
            value = getattr(self, fld.name)
            if value is None:
                text = "n/a"
            elif isinstance(value, bool):
                text = str(value)
            elif isinstance(value, (int, np.integer)):
                text = str(int(value))
            elif isinstance(value, float):
                text = f"{value:.4g}"
            elif isinstance(value, tuple):
                text = "(" + ", ".join(f"{v:g}" for v in value) + ")"
            else:
                text = str(value)
            rows.append((fld.name, text))
        return rows

    def to_markdown(self) -> str:
        """A two-column Markdown table ``| metric | value |``."""
        rows = self._rows()
        w0 = max(len("metric"), *(len(r[0]) for r in rows))
        w1 = max(len("value"), *(len(r[1]) for r in rows))
        lines = [f"| {'metric':<{w0}} | {'value':>{w1}} |",
                 f"|{'-' * (w0 + 2)}|{'-' * (w1 + 1)}:|"]
        lines += [f"| {k:<{w0}} | {v:>{w1}} |" for k, v in rows]
        return "\n".join(lines)

    def __str__(self) -> str:
        rows = self._rows()
        w0 = max(len(r[0]) for r in rows)
        return "\n".join(f"{k:<{w0}}  {v}" for k, v in rows)


@renamed(g="grid")
def quality(
    grid: Grid,
    *,
    domain_measure: float | None = None,
    pressure_gradient: ArrayLike | None = None,
    cell_size: float | None = None,
) -> QualityReport:
    """Quality report of a grid: sizes, volumes, closure, orthogonality, TPFA errors.

    Parameters
    ----------
    grid : Grid
    domain_measure : float, optional
        Area (2D) or volume (3D) of the domain the grid should fill [m^2 or m^3]; gives
        ``relative_volume_error``.
    pressure_gradient : (dim,) array_like of float, optional
        Gradient of the linear field of the TPFA test; default ``(1, 0.37[, 0.23])``.
    cell_size : float [m], optional
        The nominal cell size ``h`` for ``min_cell_volume_relative``; default the one the
        builder recorded (``G.info["cell_size"]``), if any.

    Returns
    -------
    QualityReport
        With fields

        * ``num_cells``, ``num_faces``, ``num_nodes``, ``num_boundary_faces`` (faces with
          ``-1`` on one side), ``num_interior_cells`` (cells with no boundary face: the
          unknowns of the TPFA test), ``max_faces_per_cell``;
        * ``min_cell_volume``, ``max_cell_volume``, ``total_volume``,
          ``num_nonpositive_volume_cells``; ``domain_measure`` and
          ``relative_volume_error = |total - domain| / domain`` when given;
        * ``max_closure_error``: max over cells of :func:`cell_closure_errors`;
        * ``min_face_area``, ``max_face_area``, ``face_area_ratio`` (longest over shortest);
        * ``min_relative_face_area``: the shortest face relative to the size of its
          smaller cell (length over sqrt(area) in 2D, area over volume^(2/3) in 3D) --
          the measure that matters on graded grids, where ``face_area_ratio`` mixes
          sizes;
        * ``num_duplicate_nodes``: nodes within 1e-12 bounding-box diameters of a node with a
          smaller index (see :func:`duplicate_nodes`);
        * ``max_orthogonality_angle`` [rad]: max over interior faces of
          :func:`face_orthogonality_angles` (NaN if two cells sharing a face share a site);
        * ``max_bisector_offset``: max over interior faces of :func:`face_bisector_offsets`;
        * ``num_split_cells``: cells whose ``site_index`` is shared with another cell (pieces
          of one Voronoi cell cut apart by a non-convex boundary);
        * ``num_sites_outside_cell``: cells whose site lies outside the cell (informative;
          allowed on clipped grids, see :func:`sites_inside_cells`);
        * ``tpfa_site_error``, ``tpfa_centroid_error``: :func:`tpfa_linear_pressure_error`
          with ``points="sites"`` and ``"centroids"``;
        * cell shape, as a simulator feels it: ``max_elongation`` (:func:`cell_elongations`:
          diameter^dim / volume, 1 for a regular hexagon or a cube) with the centroid of
          the worst cell, ``num_elongated_cells`` (elongation > 5),
          ``max_neighbour_volume_ratio`` (:func:`neighbour_volume_ratios`) with the
          centroid of the worst face, ``num_nonconvex_cells`` (:func:`nonconvex_cells`),
          and ``min_cell_volume_relative``: the smallest cell over ``cell_size^dim``;
        * ``pressure_gradient``: the ``a`` used.

        Site-based fields are ``None`` when the grid has no finite sites; orthogonality and
        bisector fields are ``None`` when there is no interior face.

    Raises
    ------
    InvalidGridError
        If a node, face or cell index is out of range (geometry cannot be computed).

    See Also
    --------
    pebigrid.testing.assert_valid_grid : the same metrics as pass/fail checks.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> q = quality(example_grid_2d(), domain_measure=12.0)
    >>> q.num_cells, q.num_interior_cells, q.num_boundary_faces
    (12, 2, 14)
    >>> q.relative_volume_error, q.max_orthogonality_angle, q.tpfa_site_error < 1e-12
    (0.0, 0.0, True)
    >>> q.as_dict()["face_area_ratio"], "| num_cells " in q.to_markdown()
    (1.0, True)
    """
    problem = index_range_problem(grid)
    if problem is not None:
        raise InvalidGridError(": ".join(problem))
    grad = _gradient(grid, pressure_gradient)
    geo = grid.geometry
    nb = grid.neighbors
    nc, nf = grid.num_cells, grid.num_faces
    vol = geo.cell_volumes
    area = geo.face_areas
    boundary = (nb < 0).any(axis=1)
    touches = np.zeros(nc, dtype=bool)
    touches[nb[boundary][nb[boundary] >= 0]] = True

    def _min(a: NDArray) -> float:
        return float(a.min()) if a.size else math.nan

    def _max(a: NDArray) -> float:
        return float(a.max()) if a.size else math.nan

    total = float(vol.sum())
    rel_vol = None
    if domain_measure is not None:
        if not float(domain_measure) > 0:
            raise ValueError(f"domain_measure must be positive, got {domain_measure!r}")
        rel_vol = abs(total - float(domain_measure)) / abs(float(domain_measure))
    min_area, max_area = _min(area), _max(area)
    if not area.size:
        ratio = math.nan
    elif min_area > 0:
        ratio = max_area / min_area
    else:
        ratio = math.inf
    if area.size and nc:
        cv = np.where(nb >= 0, vol[np.maximum(nb, 0)], np.inf).min(axis=1)
        rel_face = float(np.min(area / np.maximum(cv, 1e-300) ** ((grid.dim - 1) / grid.dim)))
    else:
        rel_face = math.nan
    dup = duplicate_nodes(grid)
    site_counts = np.bincount(grid.site_index - grid.site_index.min()) if nc else np.zeros(0, int)
    split = int((site_counts[grid.site_index - grid.site_index.min()] > 1).sum()) if nc else 0

    has_sites = _has_sites(grid)
    interior = _interior_faces(grid)
    ortho = bisector = outside = site_err = None
    if has_sites:
        outside = int((~sites_inside_cells(grid)).sum())
        site_err = tpfa_linear_pressure_error(grid, points="sites", gradient=grad)
        if interior.size:
            ortho = float(np.max(face_orthogonality_angles(grid)[interior]))
            bisector = float(np.max(face_bisector_offsets(grid)[interior]))

    elong = cell_elongations(grid) if nc else np.zeros(0)
    nb_ratio = neighbour_volume_ratios(grid) if nf else np.zeros(0)
    if cell_size is None:
        cell_size = grid.info.get("cell_size") if isinstance(grid.info, dict) else None
    h = float(cell_size) if cell_size is not None else None
    worst_c = int(np.argmax(elong)) if elong.size else None
    worst_f = int(np.argmax(nb_ratio)) if nb_ratio.size else None

    def _at(xy):
        return tuple(float(v) for v in xy)

    return QualityReport(
        dim=grid.dim,
        num_cells=nc,
        num_faces=nf,
        num_nodes=grid.num_nodes,
        num_boundary_faces=int(boundary.sum()),
        num_interior_cells=int((~touches).sum()),
        max_faces_per_cell=int(grid.cell_faces.counts.max()) if nc else 0,
        min_cell_volume=_min(vol),
        max_cell_volume=_max(vol),
        total_volume=total,
        num_nonpositive_volume_cells=int((~(vol > 0)).sum()),
        domain_measure=None if domain_measure is None else float(domain_measure),
        relative_volume_error=rel_vol,
        max_closure_error=_max(cell_closure_errors(grid)),
        min_face_area=min_area,
        max_face_area=max_area,
        face_area_ratio=ratio,
        min_relative_face_area=rel_face,
        num_duplicate_nodes=int(np.unique(dup[:, 1]).size),
        max_orthogonality_angle=ortho,
        max_bisector_offset=bisector,
        num_split_cells=split,
        num_sites_outside_cell=outside,
        tpfa_site_error=site_err,
        tpfa_centroid_error=tpfa_linear_pressure_error(grid, points="centroids", gradient=grad),
        max_elongation=_max(elong),
        worst_elongation_at=() if worst_c is None else _at(geo.cell_centroids[worst_c]),
        num_elongated_cells=int((elong > 5.0).sum()),
        max_neighbour_volume_ratio=_max(nb_ratio),
        worst_neighbour_ratio_at=() if worst_f is None else _at(geo.face_centroids[worst_f]),
        num_nonconvex_cells=int(nonconvex_cells(grid).sum()) if nc else 0,
        cell_size=h,
        min_cell_volume_relative=None if h is None or not nc else float(vol.min()) / h ** grid.dim,
        pressure_gradient=tuple(float(v) for v in grad),
    )
