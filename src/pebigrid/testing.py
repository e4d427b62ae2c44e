"""Invariant checks for grids: the assertions every test of the project stands on.

:func:`assert_valid_grid` raises :class:`~pebigrid.errors.InvalidGridError` naming the first
check that fails, a few offending indices and their values.  The metrics themselves live in
:mod:`pebigrid.quality`.
"""

from __future__ import annotations

from typing import NamedTuple, NoReturn

import numpy as np
from numpy.typing import NDArray

from ._deprecation import renamed
from .checks.metrics import (
    DUPLICATE_NODE_RTOL,
    cell_closure_errors,
    cell_face_entries,
    duplicate_nodes,
    face_bisector_offsets,
    face_orthogonality_angles,
    index_range_problem,
    next_in_row,
    relative_max_error,
    tpfa_pressure,
)
from .errors import InvalidGridError
from .grid.core import Csr, Grid, bbox_diameter

__all__ = ["assert_valid_grid", "example_grid_2d"]

_EPS = float(np.finfo(np.float64).eps)
#: Round-off allowance: multiples of eps * (largest coordinate magnitude) / (local length).
_ROUNDOFF = 100.0 * _EPS
_SHOW = 5


def _fail(check: str, detail: str) -> NoReturn:
    raise InvalidGridError(f"{check}: {detail}")


def _listing(kind: str, idx: NDArray, values: NDArray | None = None, *,
             lowest_first: bool = False) -> str:
    """``"cell 3 (0.0012), cell 7 (0.0004) and 5 more"``, worst (largest) first."""
    idx = np.asarray(idx)
    if values is not None:
        values = np.asarray(values, dtype=float)
        key = np.nan_to_num(values, nan=-np.inf if lowest_first else np.inf)
        order = np.argsort(key if lowest_first else -key, kind="stable")
        idx, values = idx[order], values[order]
        items = [f"{kind} {i} ({v:.3g})" for i, v in zip(idx[:_SHOW], values[:_SHOW])]
    else:
        items = [f"{kind} {i}" for i in idx[:_SHOW]]
    more = f" and {idx.size - _SHOW} more" if idx.size > _SHOW else ""
    return ", ".join(items) + more


# --------------------------------------------------------------------------- topology
def _check_arrays(g: Grid) -> None:
    bad = np.flatnonzero(~np.isfinite(g.nodes).all(axis=1))
    if bad.size:
        _fail("arrays", f"{bad.size} nodes have non-finite coordinates: {_listing('node', bad)}")


def _check_index_ranges(g: Grid) -> None:
    problem = index_range_problem(g)
    if problem is not None:
        _fail(*problem)


def _check_neighbors(g: Grid) -> None:
    nb = g.neighbors
    both = np.flatnonzero((nb < 0).all(axis=1))
    if both.size:
        _fail("neighbors", f"{both.size} faces have -1 on both sides: {_listing('face', both)}")
    same = np.flatnonzero(nb[:, 0] == nb[:, 1])
    if same.size:
        shown = ", ".join(f"face {f} (cell {nb[f, 0]})" for f in same[:_SHOW])
        _fail("neighbors", f"{same.size} faces have the same cell on both sides: {shown}")


def _check_cell_face_consistency(g: Grid) -> None:
    nf = max(g.num_faces, 1)
    cells, faces, _ = cell_face_entries(g)
    listed, counts = np.unique(cells * nf + faces, return_counts=True)
    twice = listed[counts > 1]
    if twice.size:
        shown = ", ".join(f"cell {k // nf} lists face {k % nf}" for k in twice[:_SHOW])
        _fail("cell-face consistency", f"{twice.size} faces are listed twice by a cell: {shown}")
    side_face, side = np.nonzero(g.neighbors >= 0)
    declared = np.unique(g.neighbors[side_face, side] * nf + side_face)
    missing = np.setdiff1d(declared, listed, assume_unique=True)
    if missing.size:
        shown = ", ".join(f"face {k % nf} names cell {k // nf}, which does not list it"
                          for k in missing[:_SHOW])
        _fail("cell-face consistency",
              f"{missing.size} (cell, face) pairs of `neighbors` are missing from cell_faces: "
              f"{shown}")
    extra = np.setdiff1d(listed, declared, assume_unique=True)
    if extra.size:
        nb = g.neighbors
        shown = ", ".join(f"cell {k // nf} lists face {k % nf} with neighbors "
                          f"{tuple(int(c) for c in nb[k % nf])}" for k in extra[:_SHOW])
        _fail("cell-face consistency",
              f"{extra.size} cell_faces entries name a face whose neighbors do not include the "
              f"cell: {shown}")


def _check_face_nodes(g: Grid) -> None:
    fn = g.face_nodes
    counts = fn.counts
    if g.dim == 2:
        bad = np.flatnonzero(counts != 2)
        if bad.size:
            _fail("face nodes", f"2D faces need exactly 2 nodes; {bad.size} faces do not: "
                  f"{_listing('face', bad, counts[bad])}")
    else:
        bad = np.flatnonzero(counts < 3)
        if bad.size:
            _fail("face nodes", f"3D faces need at least 3 nodes; {bad.size} faces have fewer: "
                  f"{_listing('face', bad, counts[bad])}")
    face_of = fn.row_of_entry
    order = np.lexsort((fn.indices, face_of))
    sf, sn = face_of[order], fn.indices[order]
    rep = np.flatnonzero((sf[1:] == sf[:-1]) & (sn[1:] == sn[:-1]))
    if rep.size:
        faces = np.unique(sf[rep])
        shown = ", ".join(f"face {sf[i]} (node {sn[i]})" for i in rep[:_SHOW])
        _fail("face nodes", f"{faces.size} faces repeat a node: {shown}")


def _check_cell_face_counts(g: Grid) -> None:
    counts = g.cell_faces.counts
    bad = np.flatnonzero(counts < g.dim + 1)
    if bad.size:
        _fail("cell faces", f"a {g.dim}D cell needs at least {g.dim + 1} faces; {bad.size} cells "
              f"have fewer: {_listing('cell', bad, counts[bad])}")


def _check_degenerate_faces(g: Grid, diam: float) -> None:
    size = g.geometry.face_areas ** (1.0 / (g.dim - 1))
    bad = np.flatnonzero(~(size > DUPLICATE_NODE_RTOL * diam))
    if bad.size:
        word = "length" if g.dim == 2 else "area"
        _fail("degenerate faces", f"{bad.size} faces have zero {word} (below 1e-12 of the "
              f"bounding-box diameter {diam:.6g}): "
              f"{_listing('face', bad, g.geometry.face_areas[bad])}")


def _check_duplicate_nodes(g: Grid, diam: float) -> None:
    pairs = duplicate_nodes(g)
    if pairs.size:
        shown = ", ".join(f"nodes {i} and {j} at {tuple(float(x) for x in g.nodes[i])}"
                          for i, j in pairs[:_SHOW])
        _fail("duplicate nodes", f"{pairs.shape[0]} node pairs are closer than 1e-12 of the "
              f"bounding-box diameter {diam:.6g}: {shown}")


def _paired_groups(cell, key1, key2, flag, face):
    """Group entries by (cell, key1, key2); each group must have 2 entries, 1 flagged."""
    order = np.lexsort((key2, key1, cell))
    cell, key1, key2, flag, face = (a[order] for a in (cell, key1, key2, flag, face))
    n = cell.size
    new = np.ones(n, dtype=bool)
    new[1:] = (cell[1:] != cell[:-1]) | (key1[1:] != key1[:-1]) | (key2[1:] != key2[:-1])
    start = np.flatnonzero(new)
    count = np.diff(np.append(start, n))
    flagged = np.add.reduceat(flag.astype(np.int64), start) if n else start
    bad = np.flatnonzero((count != 2) | (flagged != 1))
    in_bad = np.repeat((count != 2) | (flagged != 1), count)
    involved = np.bincount(face[in_bad]) if in_bad.any() else np.zeros(1, np.int64)
    culprit = (int(involved.argmax()), int(involved.max()))
    details = []
    for b in bad[:_SHOW]:  # only to write the message
        s = start[b]
        members = ", ".join(str(f) for f in face[s:s + count[b]])
        details.append((int(cell[s]), int(key1[s]), int(key2[s]), int(count[b]),
                        int(flagged[b]), members))
    return bad.size, details, culprit


def _check_closed_surfaces(g: Grid) -> None:
    """Every cell's outward-oriented faces form closed loops (2D) or a closed surface (3D)."""
    cells, faces, sign = cell_face_entries(g)
    if g.dim == 2:
        fn = g.face_nodes.indices.reshape(-1, 2)
        start = np.where(sign > 0, fn[faces, 0], fn[faces, 1])
        end = np.where(sign > 0, fn[faces, 1], fn[faces, 0])
        nbad, details, (worst, times) = _paired_groups(
            np.concatenate([cells, cells]), np.concatenate([start, end]),
            np.zeros(2 * cells.size, dtype=np.int64),
            np.concatenate([np.ones(cells.size, bool), np.zeros(cells.size, bool)]),
            np.concatenate([faces, faces]))
        if nbad:
            shown = "; ".join(
                f"cell {c}: node {k} lies on {cnt} of its faces (faces {m})" if cnt != 2 else
                f"cell {c}: node {k} starts {fl} of its 2 outward-oriented faces (faces {m})"
                for c, k, _, cnt, fl, m in details)
            _fail("closed cells", f"{nbad} (cell, node) pairs break the rule that each node of a "
                  f"cell ends one outward-oriented face and starts another: {shown}"
                  f"{' ...' if nbad > _SHOW else ''}; face {worst} is involved {times} times "
                  f"(reversed node order, swapped neighbors or a missing face?)")
        return
    fnc = g.face_nodes
    nxt = next_in_row(fnc.indptr)
    nedge = fnc.counts[faces]
    entry = np.repeat(np.arange(faces.size), nedge)
    within = np.arange(entry.size) - np.repeat(np.cumsum(nedge) - nedge, nedge)
    k = np.repeat(fnc.indptr[faces], nedge) + within
    a, b = fnc.indices[k], fnc.indices[nxt[k]]
    inward = sign[entry] < 0
    a, b = np.where(inward, b, a), np.where(inward, a, b)
    nbad, details, (worst, times) = _paired_groups(
        cells[entry], np.minimum(a, b), np.maximum(a, b), a < b, faces[entry])
    if nbad:
        shown = "; ".join(
            f"cell {c}: edge ({lo}, {hi}) lies on {cnt} of its faces (faces {m})" if cnt != 2 else
            f"cell {c}: edge ({lo}, {hi}) is traversed in the same direction by faces {m}"
            for c, lo, hi, cnt, _, m in details)
        _fail("closed cells", f"{nbad} (cell, edge) pairs break the rule that each edge of a "
              f"cell joins two of its faces, traversed in opposite directions: {shown}"
              f"{' ...' if nbad > _SHOW else ''}; face {worst} is involved {times} times "
              f"(reversed node order, swapped neighbors or a missing face?)")


def _check_face_order_2d(g: Grid) -> None:
    """In 2D, consecutive faces of a cell's row in cell_faces must chain counter-clockwise."""
    cells, faces, sign = cell_face_entries(g)
    fn = g.face_nodes.indices.reshape(-1, 2)
    start = np.where(sign > 0, fn[faces, 0], fn[faces, 1])
    end = np.where(sign > 0, fn[faces, 1], fn[faces, 0])
    nxt = next_in_row(g.cell_faces.indptr)
    bad = np.flatnonzero(end != start[nxt])
    if bad.size:
        shown = ", ".join(f"cell {cells[e]}: face {faces[e]} ends at node {end[e]} but the next "
                          f"face {faces[nxt[e]]} starts at node {start[nxt[e]]}"
                          for e in bad[:_SHOW])
        _fail("2D face order", f"cell_faces must list the faces of a 2D cell in "
              f"counter-clockwise order; {np.unique(cells[bad]).size} cells do not: {shown}")


# --------------------------------------------------------------------------- geometry
def _check_closure(g: Grid, rtol: float, xmax: float) -> None:
    err = cell_closure_errors(g)
    cells, faces, _ = cell_face_entries(g)
    total = np.bincount(cells, weights=g.geometry.face_areas[faces], minlength=g.num_cells)
    length = (total / np.maximum(g.cell_faces.counts, 1)) ** (1.0 / (g.dim - 1))
    with np.errstate(divide="ignore"):
        tol = 10.0 * rtol + _ROUNDOFF * xmax / length
    bad = np.flatnonzero(~(err <= tol))
    if bad.size:
        _fail("closure", f"{bad.size} cells are not closed (|sum of outward area vectors| / "
              f"sum of face areas > {10 * rtol:.3g}): {_listing('cell', bad, err[bad])}")


def _check_volumes(g: Grid) -> None:
    vol = g.geometry.cell_volumes
    bad = np.flatnonzero(~(vol > 0))
    if bad.size:
        _fail("positive volumes", f"{bad.size} cells have nonpositive volume: "
              f"{_listing('cell', bad, vol[bad], lowest_first=True)}")


def _check_domain_measure(g: Grid, domain_measure: float, rtol: float, xmax: float) -> None:
    total = float(g.geometry.cell_volumes.sum())
    rel = abs(total - domain_measure) / abs(domain_measure)
    h = (abs(domain_measure) / max(g.num_cells, 1)) ** (1.0 / g.dim)
    if not rel <= rtol + _ROUNDOFF * xmax / h:
        _fail("domain measure", f"cell volumes sum to {total:.12g}, the domain measures "
              f"{domain_measure:.12g} (relative error {rel:.3g} > {rtol:.3g})")


# --------------------------------------------------------------------------- PEBI
def _check_sites(g: Grid, diam: float) -> None:
    bad = np.flatnonzero(~np.isfinite(g.sites).all(axis=1))
    if bad.size:
        _fail("sites", f"{bad.size} cells have no finite site (pebi=True needs sites): "
              f"{_listing('cell', bad)}")
    nb = g.neighbors
    f = np.flatnonzero((nb >= 0).all(axis=1))
    dist = np.linalg.norm(g.sites[nb[f, 1]] - g.sites[nb[f, 0]], axis=1)
    bad = f[~(dist > DUPLICATE_NODE_RTOL * diam)]
    if bad.size:
        shown = ", ".join(f"face {i} (cells {nb[i, 0]}, {nb[i, 1]})" for i in bad[:_SHOW])
        _fail("sites", f"{bad.size} interior faces join two cells with coincident sites: {shown}")


def _check_orthogonality(g: Grid, rtol: float, xmax: float) -> None:
    angle = face_orthogonality_angles(g)
    f = np.flatnonzero((g.neighbors >= 0).all(axis=1))
    dev = 2.0 * np.sin(0.5 * angle[f]) ** 2  # 1 - cos(angle), without cancellation
    # Round-off: node and site coordinates are known to ~eps*|x|, which turns a face of
    # length l by ~eps*|x|/l and the site vector by ~eps*|x|/d.
    length = g.geometry.face_areas[f] ** (1.0 / (g.dim - 1))
    dist = np.linalg.norm(g.sites[g.neighbors[f, 1]] - g.sites[g.neighbors[f, 0]], axis=1)
    slack = _ROUNDOFF * xmax * (1.0 / length + 1.0 / dist)
    bad = np.flatnonzero(~(dev <= rtol + 0.5 * slack * slack + slack * np.sqrt(2 * rtol)))
    if bad.size:
        _fail("orthogonality", f"{bad.size} interior faces are not orthogonal to their "
              f"site-to-site vector (1 - cos(angle) > {rtol:.3g}; angle in rad shown): "
              f"{_listing('face', f[bad], angle[f[bad]])}")


def _check_bisector(g: Grid, rtol: float, xmax: float) -> None:
    offset = face_bisector_offsets(g)
    nb = g.neighbors
    f = np.flatnonzero((nb >= 0).all(axis=1))
    dist = np.linalg.norm(g.sites[nb[f, 1]] - g.sites[nb[f, 0]], axis=1)
    # Round-off: the bisector's direction is known to ~eps*|x|/dist, which moves a point
    # of the face half a face length away by that angle times the distance.
    length = g.geometry.face_areas[f] ** (1.0 / (g.dim - 1))
    tol = rtol + _ROUNDOFF * xmax * (1.0 + length / dist) / dist
    bad = np.flatnonzero(~(offset[f] <= tol))
    if bad.size:
        _fail("bisector", f"{bad.size} interior faces are off the perpendicular bisector of their "
              f"sites (offset / site distance > {rtol:.3g}): "
              f"{_listing('face', f[bad], offset[f[bad]])}")


def _check_tpfa(g: Grid, tol: float) -> None:
    p, exact = tpfa_pressure(g, "sites", None)
    err = relative_max_error(p, exact)
    if not err <= tol:
        span = float(exact.max() - exact.min()) or 1.0
        cell_err = np.abs(p - exact) / span
        bad = np.flatnonzero(~(cell_err <= tol))
        _fail("TPFA", f"a two-point-flux solve between the sites misses the linear field "
              f"p = g.x by {err:.3g} (relative, > {tol:.3g}) in {bad.size} cells: "
              f"{_listing('cell', bad, cell_err[bad])}")


# --------------------------------------------------------------------------- public
@renamed(G="grid")
def assert_valid_grid(
    grid: Grid,
    *,
    domain_measure: float | None = None,
    pebi: bool = True,
    rtol: float = 1e-9,
    tpfa_tol: float = 1e-8,
    check_tpfa: bool = True,
) -> None:
    """Check the invariants of a grid; raise on the first one that fails.

    The checks run in the order below; the error names the check, a few offending
    nodes/faces/cells (worst first where a value is shown) and their values.  Every
    tolerance is relative (to a cell's face-area sum, a site distance, the bounding-box
    diameter or the domain measure), so a grid shifted by 1e6 and scaled by 1e4 passes
    exactly as the unit-box grid does.  Where floating-point cancellation grows with the
    distance from the origin, an allowance of ``100 eps |x|_max / h`` (``h`` the local length
    scale) is added; it is far below ``rtol`` for any sensible grid.

    1. **arrays** -- node coordinates are finite.
    2. **index ranges** -- face nodes in ``[0, num_nodes)``, cell faces in
       ``[0, num_faces)``, neighbors in ``[-1, num_cells)``.
    3. **neighbors** -- no face has ``-1`` on both sides or the same cell on both sides.
    4. **cell-face consistency** -- ``cell_faces`` and ``neighbors`` describe the same
       incidences: each interior face is listed by exactly its two cells, each boundary face
       by its one cell, no cell lists a face twice.
    5. **face nodes** -- exactly 2 nodes per face in 2D, at least 3 in 3D; no node repeated
       within a face.
    6. **cell faces** -- at least ``dim + 1`` faces per cell.
    7. **degenerate faces** -- face length (2D) or square root of the area (3D) above
       1e-12 bounding-box diameters.
    8. **duplicate nodes** -- no two nodes closer than 1e-12 bounding-box diameters
       (:func:`pebigrid.checks.metrics.duplicate_nodes`).
    9. **closed cells** -- with every face oriented outward from the cell, in 2D each node of
       a cell ends exactly one of its faces and starts exactly one; in 3D each edge of a
       cell lies on exactly two of its faces, traversed in opposite directions.  Catches a
       face with reversed node order and cells with missing faces.
    10. **2D face order** (2D only) -- ``cell_faces`` lists each cell's faces
        counter-clockwise, each face starting where the previous one ends (what
        :attr:`Grid.cell_nodes` relies on).
    11. **closure** -- ``|sum_f s A_f n_f| / sum_f A_f <= 10 rtol`` for every cell
        (:func:`pebigrid.checks.metrics.cell_closure_errors`).
    12. **positive volumes** -- every cell volume ``> 0``.
    13. **domain measure** (if ``domain_measure`` is given) -- the cell volumes sum to it
        within ``rtol`` relative.

    With ``pebi=True`` (grids whose faces are Voronoi faces of their sites):

    14. **sites** -- every cell has a finite site; no interior face joins two cells with
        coincident sites (e.g. two pieces of one split cell).
    15. **orthogonality** -- for every interior face, ``1 - cos(angle) <= rtol`` between the
        site-to-site vector ``sites[c1] - sites[c0]`` and the unit normal (signed: sites on
        the wrong sides give ``1 - cos ~ 2``).  ``1 - cos`` rather than the angle keeps
        faces much shorter than their site distance, whose normals carry larger round-off,
        from failing; an angle above about ``sqrt(2 rtol)`` fails, and the TPFA check below
        is the sharp test of consistency.
    16. **bisector** -- the face centroid's distance from the perpendicular bisector of the
        two sites, over the site distance, ``<= rtol``.
    17. **TPFA** (if ``check_tpfa``) -- a two-point-flux solve of ``-div(grad p) = 0``
        between the sites, with ``p = g . x`` fixed in the cells that touch the boundary,
        reproduces ``p`` to ``tpfa_tol`` relative to the range of ``g . x``
        (:func:`pebigrid.checks.metrics.tpfa_linear_pressure_error`, ``g = (1, 0.37[, 0.23])``).

    Parameters
    ----------
    grid : Grid
    domain_measure : float, optional
        Area (2D) or volume (3D) of the domain [m^2 or m^3].
    pebi : bool, default True
        Also check sites, orthogonality, bisector and (if ``check_tpfa``) the TPFA solve.
    rtol : float, default 1e-9
        Relative tolerance of the geometric checks (closure uses ``10 rtol``).
    tpfa_tol : float, default 1e-8
        Tolerance of the relative max error of the site TPFA solve.
    check_tpfa : bool, default True
        Run the TPFA check (only with ``pebi=True``).

    Raises
    ------
    InvalidGridError
        ``"<check>: <what failed, offending indices and values>"``.

    See Also
    --------
    pebigrid.checks.metrics.quality : the same metrics as a report.

    Examples
    --------
    >>> grid = example_grid_2d()
    >>> assert_valid_grid(grid, domain_measure=12.0)
    >>> assert_valid_grid(grid, domain_measure=13.0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    pebigrid.errors.InvalidGridError: domain measure: cell volumes sum to 12, the domain ...
    """
    _check_arrays(grid)
    _check_index_ranges(grid)
    _check_neighbors(grid)
    _check_cell_face_consistency(grid)
    _check_face_nodes(grid)
    _check_cell_face_counts(grid)
    diam = bbox_diameter(grid)
    xmax = float(np.abs(grid.nodes).max()) if grid.num_nodes else 0.0
    _check_degenerate_faces(grid, diam)
    _check_duplicate_nodes(grid, diam)
    _check_closed_surfaces(grid)
    if grid.dim == 2:
        _check_face_order_2d(grid)
    _check_closure(grid, rtol, xmax)
    _check_volumes(grid)
    if domain_measure is not None:
        if not float(domain_measure) > 0:
            raise ValueError(f"domain_measure must be positive, got {domain_measure!r}")
        _check_domain_measure(grid, float(domain_measure), rtol, xmax)
    if not pebi:
        return
    _check_sites(grid, diam)
    _check_orthogonality(grid, rtol, xmax)
    _check_bisector(grid, rtol, xmax)
    if check_tpfa:
        _check_tpfa(grid, tpfa_tol)


def example_grid_2d(nx: int = 4, ny: int = 3) -> Grid:
    """A small Cartesian PEBI grid of unit squares, for examples and doctests.

    Parameters
    ----------
    nx, ny : int
        Number of cells along x and y; the domain is ``[0, nx] x [0, ny]``.

    Returns
    -------
    Grid
        Sites at the cell centres; cells numbered row by row from the lower left; faces
        listed counter-clockwise (bottom, right, top, left).  For real grids use the
        builders in :mod:`pebigrid`.

    Examples
    --------
    >>> G = example_grid_2d()
    >>> G.num_cells, G.num_faces, G.num_nodes
    (12, 31, 20)
    """
    i, j = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), indexing="xy")
    nodes = np.column_stack([i.ravel(), j.ravel()]).astype(float)

    def node(a, b):
        return b * (nx + 1) + a

    def cell(a, b):
        inside = (a >= 0) & (a < nx) & (b >= 0) & (b < ny)
        return np.where(inside, b * nx + a, -1)

    # Horizontal faces y = b, x in [a, a+1]: normal (0, -1), from the cell above to below.
    ha, hb = (m.ravel() for m in np.meshgrid(np.arange(nx), np.arange(ny + 1), indexing="xy"))
    h_nodes = np.column_stack([node(ha, hb), node(ha + 1, hb)])
    h_nb = np.column_stack([cell(ha, hb), cell(ha, hb - 1)])
    # Vertical faces x = a, y in [b, b+1]: normal (1, 0), from the left cell to the right.
    va, vb = (m.ravel() for m in np.meshgrid(np.arange(nx + 1), np.arange(ny), indexing="xy"))
    v_nodes = np.column_stack([node(va, vb), node(va, vb + 1)])
    v_nb = np.column_stack([cell(va - 1, vb), cell(va, vb)])
    nh = ha.size
    ca, cb = (m.ravel() for m in np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy"))
    faces = np.column_stack([cb * nx + ca, nh + cb * (nx + 1) + ca + 1,
                             (cb + 1) * nx + ca, nh + cb * (nx + 1) + ca])
    return Grid(
        nodes=nodes,
        face_nodes=Csr.from_counts(np.full(nh + va.size, 2),
                                   np.vstack([h_nodes, v_nodes]).ravel()),
        cell_faces=Csr.from_counts(np.full(ca.size, 4), faces.ravel()),
        neighbors=np.vstack([h_nb, v_nb]),
        sites=np.column_stack([ca + 0.5, cb + 0.5]),
        kind="example_grid_2d",
    )


# =========================================================================== conformity
# The measurements live in pebigrid.checks.conformity (and the path walker in
# pebigrid.grid.paths); they are re-exported here, where the tests have always found them.
import shapely  # noqa: E402

from .checks.conformity import (  # noqa: E402
    FaceConformity,
    WellCellOffsets,
    face_conformity_2d,
    well_cell_offsets,
)
from .geometry.polylines import as_polylines  # noqa: E402
from .grid.paths import path_cells_2d  # noqa: E402

__all__ += ["FaceConformity", "WellCellOffsets", "assert_face_conformity",
            "face_conformity_2d", "path_cells_2d", "well_cell_offsets"]


@renamed(G="grid")
def assert_face_conformity(grid: Grid, face_constraints, *, boundary=None, tol: float = 1e-9,
                           min_fraction: float = 1 - 1e-9) -> None:
    """Check that every face constraint is traced by faces labelled with it.

    Three checks, in this order, each naming the constraint index:

    1. every ``grid.face_constraint`` is -1 or the index of a given constraint;
    2. every face labelled ``c`` lies on constraint ``c`` (both nodes within ``tol``
       relative to the grid's bounding-box diagonal);
    3. those faces cover at least ``min_fraction`` of each constraint's length inside the
       domain (see :func:`face_conformity_2d`).

    Parameters
    ----------
    grid : Grid
        A 2D grid with ``face_constraint`` labels.
    face_constraints : sequence of (k, 2) array_like of float [m]
        The face constraints as given to the builder.
    boundary : (k, 2) array_like of float [m] or shapely.Polygon, optional
        The domain; constraints are clipped to it first.
    tol : float, default 1e-9
        Relative distance within which a face node lies on its constraint.
    min_fraction : float, default 1 - 1e-9
        Smallest acceptable covered fraction; an uncovered length of at most ``tol``
        times the bounding-box diagonal passes too (round-off where a short piece of a
        constraint is cut at the boundary).

    Raises
    ------
    InvalidGridError
        ``"face conformity: ..."`` naming the constraint, and the mislabelled face and its
        distance, or the covered fraction and a point of the longest uncovered stretch.

    See Also
    --------
    face_conformity_2d : the measurements themselves.

    Examples
    --------
    >>> import dataclasses
    >>> grid = example_grid_2d(4, 3)
    >>> f = np.flatnonzero(np.all(grid.nodes[grid.face_nodes.indices.reshape(-1, 2), 1] == 1,
    ...                           axis=1))
    >>> labels = np.full(grid.num_faces, -1)
    >>> labels[f] = 0
    >>> fault = [[-1, 1], [5, 1]]             # reaches beyond the domain [0, 4] x [0, 3]
    >>> H = dataclasses.replace(grid, face_constraint=labels)
    >>> assert_face_conformity(H, [fault], boundary=[[0, 0], [4, 0], [4, 3], [0, 3]])
    >>> assert_face_conformity(H, [fault])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    pebigrid.errors.InvalidGridError: face conformity: face constraint 0 is covered to a ...
    """
    r = face_conformity_2d(grid, face_constraints, boundary=boundary, tol=tol)
    n = r.length.size
    if r.bad_labels.size:
        f = r.bad_labels[:_SHOW]
        shown = ", ".join(f"face {k} ({grid.face_constraint[k]})" for k in f)
        _fail("face conformity", f"{r.bad_labels.size} faces are labelled with a face "
              f"constraint that does not exist (expected -1 or 0..{n - 1}, {n} constraints "
              f"given): {shown}")
    off = np.flatnonzero(r.num_off)
    if off.size:
        c = int(off[0])
        f = int(r.off_faces[c][0])
        xy = grid.nodes[grid.face_nodes.row(f)]
        line = shapely.LineString(as_polylines([face_constraints[c]])[0])
        d = float(shapely.distance(line, shapely.points(xy)).max())
        rel = d / r.diameter if r.diameter > 0 else np.inf
        _fail("face conformity", f"face {f} is labelled with face constraint {c} but does not "
              f"lie on it: a node is {d:.6g} from it ({rel:.3g} of the bounding-box "
              f"diagonal, expected <= {tol:.3g}); nodes {tuple(map(tuple, xy.tolist()))}; "
              f"{r.num_off[c]} of the {r.num_faces[c]} faces labelled {c} are off it")
    # a constraint's uncovered length within tol of the diagonal is round-off (a piece of
    # a fault 1e-5 long inside the domain, cut at the boundary, is "covered to 0.999997")
    low = np.flatnonzero(~((r.fraction >= min_fraction) |
                           (r.length - r.covered <= tol * r.diameter)))
    if low.size:
        c = int(low[0])
        miss = r.uncovered[c]
        where = ""
        if miss.size:
            k = int(np.argmax(miss[:, 1] - miss[:, 0]))
            x, y = r.uncovered_points[c][k]
            where = (f"; {miss.shape[0]} uncovered stretch(es), the longest "
                     f"({miss[k, 1] - miss[k, 0]:.6g} long, at arc length "
                     f"{miss[k, 0]:.6g}..{miss[k, 1]:.6g}) around ({x:.6g}, {y:.6g})")
        _fail("face conformity", f"face constraint {c} is covered to a fraction "
              f"{r.fraction[c]:.12g} (expected >= {min_fraction:.12g}) by the "
              f"{r.num_faces[c]} faces labelled with it: {r.covered[c]:.6g} of its "
              f"{r.length[c]:.6g} inside the domain{where}")


from .checks.conformity import FaceConformity3D, face_conformity_3d  # noqa: E402

__all__ += ["FaceConformity3D", "assert_face_conformity_3d", "face_conformity_3d"]


def assert_face_conformity_3d(grid: Grid, face_constraints, *, box=None, tol: float = 1e-9,
                              min_fraction: float = 1 - 1e-9) -> None:
    """Check that every planar face constraint of a 3D grid is traced by faces labelled
    with it: labels name given constraints, labelled faces lie on their polygon (every
    node within ``tol`` of the bounding-box diagonal), and cover at least
    ``min_fraction`` of its area inside ``box`` (see :func:`face_conformity_3d`).

    Raises
    ------
    InvalidGridError
        ``"face conformity: ..."`` naming the constraint and the face or the fraction.

    Examples
    --------
    >>> import pebigrid
    >>> fault = [[0.5, -1, -1], [0.5, 2, -1], [0.5, 2, 2], [0.5, -1, 2]]
    >>> G = pebigrid.composite_pebi_grid_3d(0.25, (1, 1, 1), face_constraints=[fault])
    >>> assert_face_conformity_3d(G, [fault], box=((0, 0, 0), (1, 1, 1)))
    """
    r = face_conformity_3d(grid, face_constraints, box=box, tol=tol)
    n = r.area.size
    if r.bad_labels.size:
        shown = ", ".join(f"face {k} ({grid.face_constraint[k]})" for k in r.bad_labels[:5])
        _fail("face conformity", f"{r.bad_labels.size} faces are labelled with a face "
              f"constraint that does not exist (expected -1 or 0..{n - 1}): {shown}")
    off = np.flatnonzero(r.num_off)
    if off.size:
        c = int(off[0])
        f = int(r.off_faces[c][0])
        _fail("face conformity", f"face {f} is labelled with face constraint {c} but does "
              f"not lie on it: a node is {r.max_offset[c]:.3g} of the bounding-box diagonal "
              f"from the polygon (expected <= {tol:.3g}); {r.num_off[c]} of the "
              f"{r.num_faces[c]} faces labelled {c} are off it")
    low = np.flatnonzero(r.fraction < min_fraction)
    if low.size:
        c = int(low[0])
        _fail("face conformity", f"face constraint {c} is covered to a fraction "
              f"{r.fraction[c]:.12g} (expected >= {min_fraction:.12g}) by the "
              f"{r.num_faces[c]} faces labelled with it: {r.covered[c]:.6g} of its "
              f"{r.area[c]:.6g} inside the domain")


__all__ += ["RandomNetwork2D", "random_fault_network_2d"]


class RandomNetwork2D(NamedTuple):
    """A random 2D fault and well network in the unit square (see
    :func:`random_fault_network_2d`)."""

    lines: list
    wells: list
    cell_size: float
    frame: str

    def scaled(self, frame: str | None = None):
        """``(cell_size, boundary, face_constraints, cell_constraints)`` in ``frame``
        (default the network's own): ``"unit"`` as drawn, ``"map"`` scaled by 1e3 and
        shifted by 5e5 (a map in metres far from its origin)."""
        scale, shift = (1e3, 5e5) if (frame or self.frame) == "map" else (1.0, 0.0)
        box = np.array([[0, 0], [1, 0], [1, 1], [0, 1]]) * scale + shift
        return (self.cell_size * scale, box, [p * scale + shift for p in self.lines],
                [w * scale + shift for w in self.wells])


def random_fault_network_2d(seed: int, *, dense: bool = False,
                            max_lines: int = 12) -> RandomNetwork2D:
    """The random networks of the project's sweep (``benchmarks/bench_random_networks.py``
    and the regression tests): polylines of 1-3 segments turning by ~35 degrees, with
    near-parallel copies 1e-4-1e-2 off an earlier line, ends 1e-9-1e-2 from the left
    edge, and 0-3 point wells, in the unit square (lines may leave it).

    Parameters
    ----------
    seed : int
        Seed of :func:`numpy.random.default_rng`; the same seed gives the same network.
    dense : bool, default False
        20-60 lines instead of 1 to ``max_lines``.
    max_lines : int, default 12

    Returns
    -------
    RandomNetwork2D
        ``lines``, ``wells``, ``cell_size`` (0.03-0.12) and ``frame`` (``"unit"`` or
        ``"map"``, drawn at random).

    Examples
    --------
    >>> net = random_fault_network_2d(13)
    >>> len(net.lines), net.cell_size, net.frame
    (11, 0.03, 'unit')
    """
    rng = np.random.default_rng(seed)
    n = int(rng.integers(20, 61)) if dense else int(rng.integers(1, max_lines + 1))
    lines: list = []
    for _ in range(n):
        kind = rng.random()
        p0 = rng.random(2) * 0.9 + 0.05
        if kind < 0.1 and lines:       # a near-parallel copy of an earlier line
            q = lines[int(rng.integers(len(lines)))]
            off = 10 ** rng.uniform(-4, -2) * np.array([-1.0, 1.0])[::-1]
            lines.append(q + off)
            continue
        if kind < 0.2:                 # ending near the boundary
            p0 = np.array([10 ** rng.uniform(-9, -2), rng.random()])
        pts = [p0]
        ang = rng.random() * 2 * np.pi
        for _ in range(int(rng.integers(1, 4))):
            ang += rng.normal() * 0.6
            pts.append(pts[-1] + rng.choice([0.1, 0.2, 0.4]) * np.array([np.cos(ang),
                                                                         np.sin(ang)]))
        lines.append(np.array(pts))
    wells = [rng.random((1, 2)) * 0.8 + 0.1 for _ in range(int(rng.integers(0, 4)))]
    h = float(rng.choice([0.03, 0.05, 0.08, 0.12]))
    frame = "map" if rng.random() < 0.5 else "unit"
    return RandomNetwork2D(lines, wells, h, frame)


__all__ += ["random_fault_network_3d"]


def random_fault_network_3d(seed: int):
    """The random 3D networks of the project's sweep (``benchmarks/
    bench_random_networks.py``) and regression tests: 1-3 planar hexagonal faults of
    radius 0.15-0.35 at random orientations in the unit cube (they may cross its faces
    and each other) and 0-2 straight wells.

    Returns
    -------
    faults : list of (6, 3) ndarray of float
    wells : list of (2, 3) ndarray of float
    cell_size : float
        0.1, 0.125 or 0.2.

    Examples
    --------
    >>> faults, wells, h = random_fault_network_3d(27)
    >>> len(faults), len(wells), h
    (1, 2, 0.2)
    """
    rng = np.random.default_rng(seed)
    faults = []
    for _ in range(int(rng.integers(1, 4))):
        c = rng.random(3) * 0.6 + 0.2
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        r = rng.uniform(0.15, 0.35)
        faults.append(np.array([c + r * (np.cos(t) * u + np.sin(t) * v)
                                for t in np.linspace(0, 2 * np.pi, 6, endpoint=False)]))
    wells = [np.array([rng.random(3) * 0.6 + 0.2, rng.random(3) * 0.6 + 0.2])
             for _ in range(int(rng.integers(0, 3)))]
    return faults, wells, float(rng.choice([0.1, 0.125, 0.2]))
