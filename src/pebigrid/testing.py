"""Invariant checks for grids: the assertions every test of the project stands on.

:func:`assert_valid_grid` raises :class:`~pebigrid.errors.InvalidGridError` naming the first
check that fails, a few offending indices and their values.  The metrics themselves live in
:mod:`pebigrid.quality`.
"""

from __future__ import annotations

from typing import NoReturn

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidGridError
from .grid import Csr, Grid
from .quality import (
    DUPLICATE_NODE_RTOL,
    _cell_face_entries,
    _index_range_problem,
    _next_in_row,
    _relative_max_error,
    _tpfa_pressure,
    cell_closure_errors,
    duplicate_nodes,
    face_bisector_offsets,
    face_orthogonality_angles,
)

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
    problem = _index_range_problem(g)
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
    cells, faces, _ = _cell_face_entries(g)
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
    cells, faces, sign = _cell_face_entries(g)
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
    nxt = _next_in_row(fnc.indptr)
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
    cells, faces, sign = _cell_face_entries(g)
    fn = g.face_nodes.indices.reshape(-1, 2)
    start = np.where(sign > 0, fn[faces, 0], fn[faces, 1])
    end = np.where(sign > 0, fn[faces, 1], fn[faces, 0])
    nxt = _next_in_row(g.cell_faces.indptr)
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
    cells, faces, _ = _cell_face_entries(g)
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
    p, exact = _tpfa_pressure(g, "sites", None)
    err = _relative_max_error(p, exact)
    if not err <= tol:
        span = float(exact.max() - exact.min()) or 1.0
        cell_err = np.abs(p - exact) / span
        bad = np.flatnonzero(~(cell_err <= tol))
        _fail("TPFA", f"a two-point-flux solve between the sites misses the linear field "
              f"p = g.x by {err:.3g} (relative, > {tol:.3g}) in {bad.size} cells: "
              f"{_listing('cell', bad, cell_err[bad])}")


# --------------------------------------------------------------------------- public
def assert_valid_grid(
    G: Grid,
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
       (:func:`pebigrid.quality.duplicate_nodes`).
    9. **closed cells** -- with every face oriented outward from the cell, in 2D each node of
       a cell ends exactly one of its faces and starts exactly one; in 3D each edge of a
       cell lies on exactly two of its faces, traversed in opposite directions.  Catches a
       face with reversed node order and cells with missing faces.
    10. **2D face order** (2D only) -- ``cell_faces`` lists each cell's faces
        counter-clockwise, each face starting where the previous one ends (what
        :attr:`Grid.cell_nodes` relies on).
    11. **closure** -- ``|sum_f s A_f n_f| / sum_f A_f <= 10 rtol`` for every cell
        (:func:`pebigrid.quality.cell_closure_errors`).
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
        (:func:`pebigrid.quality.tpfa_linear_pressure_error`, ``g = (1, 0.37[, 0.23])``).

    Parameters
    ----------
    G : Grid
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
    pebigrid.quality.quality : the same metrics as a report.

    Examples
    --------
    >>> G = example_grid_2d()
    >>> assert_valid_grid(G, domain_measure=12.0)
    >>> assert_valid_grid(G, domain_measure=13.0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    pebigrid.errors.InvalidGridError: domain measure: cell volumes sum to 12, the domain ...
    """
    _check_arrays(G)
    _check_index_ranges(G)
    _check_neighbors(G)
    _check_cell_face_consistency(G)
    _check_face_nodes(G)
    _check_cell_face_counts(G)
    diam = float(np.linalg.norm(G.nodes.max(axis=0) - G.nodes.min(axis=0))) if G.num_nodes else 0.0
    xmax = float(np.abs(G.nodes).max()) if G.num_nodes else 0.0
    _check_degenerate_faces(G, diam)
    _check_duplicate_nodes(G, diam)
    _check_closed_surfaces(G)
    if G.dim == 2:
        _check_face_order_2d(G)
    _check_closure(G, rtol, xmax)
    _check_volumes(G)
    if domain_measure is not None:
        if not float(domain_measure) > 0:
            raise ValueError(f"domain_measure must be positive, got {domain_measure!r}")
        _check_domain_measure(G, float(domain_measure), rtol, xmax)
    if not pebi:
        return
    _check_sites(G, diam)
    _check_orthogonality(G, rtol, xmax)
    _check_bisector(G, rtol, xmax)
    if check_tpfa:
        _check_tpfa(G, tpfa_tol)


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
# How closely a grid follows its constraints: faces along face constraints (faults,
# fractures), cell centroids along cell constraints (wells), and the cells a well path
# perforates.  Measurements return dataclasses; ``assert_face_conformity`` raises.
from dataclasses import dataclass

import shapely

from .geometry.polygons import as_points
from .geometry.polylines import _split, as_polylines

__all__ += ["FaceConformity", "WellCellOffsets", "assert_face_conformity",
            "face_conformity_2d", "path_cells_2d", "well_cell_offsets"]


@dataclass(frozen=True, eq=False)
class FaceConformity:
    """How well the faces of a 2D grid trace its face constraints.

    Every array has one entry per face constraint, in the user's numbering; lengths are in
    the grid's units.

    Attributes
    ----------
    length : (n,) ndarray of float [m]
        Length of each constraint inside the domain (all of it without a boundary).
    covered : (n,) ndarray of float [m]
        Length of the constraint (inside the domain) covered by the projections of the
        faces labelled with it that lie on it.
    fraction : (n,) ndarray of float
        ``covered / length``; 1 for a constraint with no length inside the domain.
    max_offset : (n,) ndarray of float
        Largest distance of a labelled face's node from the constraint, relative to the
        bounding-box diagonal of the grid (0 where no face is labelled).
    num_faces : (n,) ndarray of int
        Number of faces labelled with each constraint.
    num_off : (n,) ndarray of int
        Labelled faces that do not lie on their constraint (a node farther than ``tol``).
    off_faces : list of (k,) ndarray of int
        Those faces, farthest first.
    uncovered : list of (m, 2) ndarray of float [m]
        Stretches of each constraint inside the domain that no labelled face covers, as
        arc-length intervals from the constraint's first vertex.
    uncovered_points : list of (m, 2) ndarray of float [m]
        The midpoint of each uncovered stretch.
    bad_labels : (k,) ndarray of int
        Faces whose ``face_constraint`` is neither -1 nor the index of a given constraint.
    diameter : float [m]
        Bounding-box diagonal of the grid's nodes.
    tol : float [m]
        The absolute distance within which a node lies on a constraint.
    """

    length: NDArray[np.float64]
    covered: NDArray[np.float64]
    fraction: NDArray[np.float64]
    max_offset: NDArray[np.float64]
    num_faces: NDArray[np.int64]
    num_off: NDArray[np.int64]
    off_faces: list
    uncovered: list
    uncovered_points: list
    bad_labels: NDArray[np.int64]
    diameter: float
    tol: float


def _interval_union(lo: NDArray, hi: NDArray) -> NDArray[np.float64]:
    """Disjoint sorted intervals covering the union of ``[lo[k], hi[k]]``, ``(m, 2)``."""
    if lo.size == 0:
        return np.zeros((0, 2))
    o = np.argsort(lo, kind="stable")
    lo, hi = lo[o], hi[o]
    reach = np.maximum.accumulate(hi)
    head = np.r_[True, lo[1:] > reach[:-1]]
    starts = np.flatnonzero(head)
    return np.column_stack([lo[starts], np.maximum.reduceat(hi, starts)])


def _interval_overlap(a: NDArray, b: NDArray) -> NDArray[np.float64]:
    """Pairwise intersections of two sets of intervals (positive length only), ``(m, 2)``."""
    lo = np.maximum(a[:, None, 0], b[None, :, 0]).ravel()
    hi = np.minimum(a[:, None, 1], b[None, :, 1]).ravel()
    keep = hi > lo
    out = np.column_stack([lo[keep], hi[keep]])
    return out[np.argsort(out[:, 0], kind="stable")]


def _unwrap(iv: NDArray, total: float) -> NDArray[np.float64]:
    """Intervals of a closed line that run across its closing vertex (end < start), split
    in two."""
    wrap = iv[:, 1] < iv[:, 0]
    if not wrap.any():
        return iv
    return np.vstack([iv[~wrap], np.column_stack([iv[wrap, 0], np.full(wrap.sum(), total)]),
                      np.column_stack([np.zeros(wrap.sum()), iv[wrap, 1]])])


def _diameter(G: Grid) -> float:
    if G.num_nodes == 0:
        return 0.0
    return float(np.linalg.norm(G.nodes.max(axis=0) - G.nodes.min(axis=0)))


def _face_node_pairs(G: Grid) -> NDArray[np.int64]:
    counts = G.face_nodes.counts
    if np.any(counts != 2):
        f = int(np.flatnonzero(counts != 2)[0])
        _fail("face nodes", f"2D faces need exactly 2 nodes; face {f} has {counts[f]}")
    return G.face_nodes.indices.reshape(-1, 2)


def face_conformity_2d(G: Grid, face_constraints, *, boundary=None,
                       tol: float = 1e-9) -> FaceConformity:
    """Measure how completely and how closely the faces of a 2D grid trace its faults.

    A face *lies on* constraint ``c`` when both its nodes are within ``tol`` (relative to
    the bounding-box diagonal of the grid) of the polyline ``c``.  The faces labelled
    ``G.face_constraint == c`` that lie on it cover the arc-length interval between the
    projections of their two nodes onto ``c``; the covered length is the exact measure of
    the union of those intervals within the part of ``c`` inside the domain.

    Parameters
    ----------
    G : Grid
        A 2D grid with ``face_constraint`` labels (indices into ``face_constraints``).
    face_constraints : sequence of (k, 2) array_like of float [m]
        The face constraints as given to the builder.
    boundary : (k, 2) array_like of float [m] or shapely.Polygon, optional
        The domain: constraints are clipped to it first (with
        :func:`~pebigrid.geometry.polylines.split_at_intersections_2d`), so the parts
        outside, and parts running along the boundary, need no faces.  Without it the
        whole of every constraint must be covered.
    tol : float, default 1e-9
        Distance, relative to the grid's bounding-box diagonal, within which a node lies on
        a constraint.

    Returns
    -------
    FaceConformity

    Raises
    ------
    InvalidGridError
        If ``G`` is not 2D or a face does not have two nodes.
    InvalidGeometryError
        Malformed constraints or boundary.

    See Also
    --------
    assert_face_conformity : raise when a constraint is not traced.

    Examples
    --------
    >>> import dataclasses
    >>> G = example_grid_2d(4, 3)              # unit squares on [0, 4] x [0, 3]
    >>> on_y1 = np.flatnonzero(np.all(G.nodes[G.face_nodes.indices.reshape(-1, 2), 1] == 1,
    ...                               axis=1))
    >>> labels = np.full(G.num_faces, -1)
    >>> labels[on_y1[:3]] = 0                  # three of the four faces on y = 1
    >>> r = face_conformity_2d(dataclasses.replace(G, face_constraint=labels),
    ...                        [[[0, 1], [4, 1]]])
    >>> r.fraction.tolist(), r.uncovered[0].tolist(), r.uncovered_points[0].tolist()
    ([0.75], [[3.0, 4.0]], [[3.5, 1.0]])
    """
    if G.dim != 2:
        raise InvalidGridError(f"face_conformity_2d needs a 2D grid, got dim={G.dim}")
    lines = as_polylines(face_constraints, "face_constraints")
    n = len(lines)
    diam = _diameter(G)
    atol = float(tol) * diam
    labels = G.face_constraint
    bad_labels = np.flatnonzero((labels < -1) | (labels >= n))
    fn = _face_node_pairs(G)
    total = np.array([float(np.sum(np.hypot(*np.diff(a, axis=0).T))) for a in lines])
    if boundary is not None:
        split = _split(lines, (), boundary, None, require_inside=False)
        inside = [_interval_union(*_unwrap(split.spans_of("face", c), total[c]).T)
                  for c in range(n)]
    else:
        inside = [np.array([[0.0, t]]) for t in total]
    length = np.array([float(np.sum(iv[:, 1] - iv[:, 0])) for iv in inside])

    covered = np.zeros(n)
    max_offset = np.zeros(n)
    num_faces = np.zeros(n, dtype=np.int64)
    num_off = np.zeros(n, dtype=np.int64)
    off_faces, uncovered, uncovered_points = [], [], []
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(n + 1))
    for c in range(n):
        faces = order[bounds[c]:bounds[c + 1]]
        line = shapely.LineString(lines[c])
        a = shapely.points(G.nodes[fn[faces, 0]])
        b = shapely.points(G.nodes[fn[faces, 1]])
        dist = np.maximum(shapely.distance(line, a), shapely.distance(line, b))
        on = dist <= atol
        num_faces[c] = faces.size
        num_off[c] = int((~on).sum())
        worst = np.argsort(-dist[~on], kind="stable")
        off_faces.append(faces[~on][worst])
        max_offset[c] = float(dist.max()) / diam if faces.size and diam > 0 else 0.0
        sa = shapely.line_locate_point(line, a[on])
        sb = shapely.line_locate_point(line, b[on])
        iv = np.column_stack([np.minimum(sa, sb), np.maximum(sa, sb)])
        if np.array_equal(lines[c][0], lines[c][-1]):  # closed: the short way round
            wrap = iv[:, 1] - iv[:, 0] > 0.5 * total[c]
            iv[wrap] = iv[wrap][:, ::-1]
            iv = _unwrap(iv, total[c])
        union = _interval_union(iv[:, 0], iv[:, 1])
        got = _interval_overlap(union, inside[c])
        covered[c] = float(np.sum(got[:, 1] - got[:, 0]))
        gaps = np.column_stack([np.r_[-np.inf, union[:, 1]], np.r_[union[:, 0], np.inf]])
        miss = _interval_overlap(gaps, inside[c])
        uncovered.append(miss)
        mid = shapely.line_interpolate_point(line, miss.mean(axis=1)) if miss.size else []
        uncovered_points.append(shapely.get_coordinates(mid).reshape(-1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        fraction = np.where(length > 0, covered / length, 1.0)
    return FaceConformity(
        length=length, covered=covered, fraction=np.minimum(fraction, 1.0),
        max_offset=max_offset, num_faces=num_faces, num_off=num_off, off_faces=off_faces,
        uncovered=uncovered, uncovered_points=uncovered_points, bad_labels=bad_labels,
        diameter=diam, tol=atol)


def assert_face_conformity(G: Grid, face_constraints, *, boundary=None, tol: float = 1e-9,
                           min_fraction: float = 1 - 1e-9) -> None:
    """Check that every face constraint is traced by faces labelled with it.

    Three checks, in this order, each naming the constraint index:

    1. every ``G.face_constraint`` is -1 or the index of a given constraint;
    2. every face labelled ``c`` lies on constraint ``c`` (both nodes within ``tol``
       relative to the grid's bounding-box diagonal);
    3. those faces cover at least ``min_fraction`` of each constraint's length inside the
       domain (see :func:`face_conformity_2d`).

    Parameters
    ----------
    G : Grid
        A 2D grid with ``face_constraint`` labels.
    face_constraints : sequence of (k, 2) array_like of float [m]
        The face constraints as given to the builder.
    boundary : (k, 2) array_like of float [m] or shapely.Polygon, optional
        The domain; constraints are clipped to it first.
    tol : float, default 1e-9
        Relative distance within which a face node lies on its constraint.
    min_fraction : float, default 1 - 1e-9
        Smallest acceptable covered fraction.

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
    >>> G = example_grid_2d(4, 3)
    >>> f = np.flatnonzero(np.all(G.nodes[G.face_nodes.indices.reshape(-1, 2), 1] == 1,
    ...                           axis=1))
    >>> labels = np.full(G.num_faces, -1)
    >>> labels[f] = 0
    >>> fault = [[-1, 1], [5, 1]]             # reaches beyond the domain [0, 4] x [0, 3]
    >>> H = dataclasses.replace(G, face_constraint=labels)
    >>> assert_face_conformity(H, [fault], boundary=[[0, 0], [4, 0], [4, 3], [0, 3]])
    >>> assert_face_conformity(H, [fault])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    pebigrid.errors.InvalidGridError: face conformity: face constraint 0 is covered to a ...
    """
    r = face_conformity_2d(G, face_constraints, boundary=boundary, tol=tol)
    n = r.length.size
    if r.bad_labels.size:
        f = r.bad_labels[:_SHOW]
        shown = ", ".join(f"face {k} ({G.face_constraint[k]})" for k in f)
        _fail("face conformity", f"{r.bad_labels.size} faces are labelled with a face "
              f"constraint that does not exist (expected -1 or 0..{n - 1}, {n} constraints "
              f"given): {shown}")
    off = np.flatnonzero(r.num_off)
    if off.size:
        c = int(off[0])
        f = int(r.off_faces[c][0])
        xy = G.nodes[G.face_nodes.row(f)]
        line = shapely.LineString(as_polylines([face_constraints[c]])[0])
        d = float(shapely.distance(line, shapely.points(xy)).max())
        rel = d / r.diameter if r.diameter > 0 else np.inf
        _fail("face conformity", f"face {f} is labelled with face constraint {c} but does not "
              f"lie on it: a node is {d:.6g} from it ({rel:.3g} of the bounding-box "
              f"diagonal, expected <= {tol:.3g}); nodes {tuple(map(tuple, xy.tolist()))}; "
              f"{r.num_off[c]} of the {r.num_faces[c]} faces labelled {c} are off it")
    low = np.flatnonzero(~(r.fraction >= min_fraction))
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


@dataclass(frozen=True, eq=False)
class WellCellOffsets:
    """Distances of the centroids of well cells from their well paths.

    Attributes
    ----------
    cells : (m,) ndarray of int
        Every cell with ``G.cell_constraint >= 0``, sorted by well, then cell.
    well : (m,) ndarray of int
        Its cell constraint (well) index.
    offset : (m,) ndarray of float [m]
        Distance of its centroid from the well's polyline (or point).
    ratio : (m,) ndarray of float
        ``offset`` over the cell's size (square root of its area in 2D, cube root of its
        volume in 3D).
    num_cells : (n,) ndarray of int
        Cells of each well.
    median_offset, max_offset, median_ratio, max_ratio : (n,) ndarray of float
        Per well; NaN for a well without cells.
    """

    cells: NDArray[np.int64]
    well: NDArray[np.int64]
    offset: NDArray[np.float64]
    ratio: NDArray[np.float64]
    num_cells: NDArray[np.int64]
    median_offset: NDArray[np.float64]
    max_offset: NDArray[np.float64]
    median_ratio: NDArray[np.float64]
    max_ratio: NDArray[np.float64]


def _point_polyline_distance(p: NDArray, v: NDArray) -> NDArray[np.float64]:
    """Distance of each point ``p`` (m, d) to the polyline (or single point) ``v`` (k, d)."""
    if v.shape[0] == 1:
        return np.linalg.norm(p - v[0], axis=1)
    a, e = v[:-1], np.diff(v, axis=0)
    ee = np.einsum("ij,ij->i", e, e)
    out = np.empty(p.shape[0])
    step = max(1, 2_000_000 // a.shape[0])
    for k in range(0, p.shape[0], step):
        w = p[k:k + step, None, :] - a[None]
        t = np.clip(np.einsum("mij,ij->mi", w, e) / ee, 0.0, 1.0)
        out[k:k + step] = np.linalg.norm(w - t[..., None] * e, axis=2).min(axis=1)
    return out


def well_cell_offsets(G: Grid, cell_constraints) -> WellCellOffsets:
    """How far the centroids of the cells that trace each well lie from the well path.

    Parameters
    ----------
    G : Grid
        A 2D or 3D grid with ``cell_constraint`` labels (indices into ``cell_constraints``).
    cell_constraints : sequence of (k, dim) array_like of float [m]
        The well paths as given to the builder; a single point is a vertical well.

    Returns
    -------
    WellCellOffsets
        Per cell: centroid distance from its well (``G.geometry.cell_centroids``) and its
        ratio to the local cell size; per well: median and max of both.

    Raises
    ------
    InvalidGridError
        A cell labelled with a well index that was not given.

    Examples
    --------
    >>> import dataclasses
    >>> G = example_grid_2d(4, 3)
    >>> labels = np.full(G.num_cells, -1)
    >>> labels[4:8] = 0                        # the middle row, centroids at y = 1.5
    >>> H = dataclasses.replace(G, cell_constraint=labels)
    >>> r = well_cell_offsets(H, [[[0, 1.5], [4, 1.75]]])
    >>> r.num_cells.tolist(), r.cells.tolist(), round(float(r.max_offset[0]), 4)
    ([4], [4, 5, 6, 7], 0.2183)
    """
    wells = as_polylines(cell_constraints, "cell_constraints", allow_points=True, dim=G.dim)
    n = len(wells)
    labels = G.cell_constraint
    bad = np.flatnonzero((labels < -1) | (labels >= n))
    if bad.size:
        shown = ", ".join(f"cell {k} ({labels[k]})" for k in bad[:_SHOW])
        _fail("well cells", f"{bad.size} cells are labelled with a cell constraint that does "
              f"not exist (expected -1 or 0..{n - 1}, {n} given): {shown}")
    cells = np.flatnonzero(labels >= 0)
    cells = cells[np.lexsort((cells, labels[cells]))]
    well = labels[cells]
    offset = np.empty(cells.size)
    geo = G.geometry
    bounds = np.searchsorted(well, np.arange(n + 1))
    for k in range(n):
        sel = slice(bounds[k], bounds[k + 1])
        offset[sel] = _point_polyline_distance(geo.cell_centroids[cells[sel]], wells[k])
    size = np.abs(geo.cell_volumes[cells]) ** (1.0 / G.dim)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = offset / size
    stats = np.full((4, n), np.nan)
    for k in range(n):
        sel = slice(bounds[k], bounds[k + 1])
        if bounds[k + 1] > bounds[k]:
            stats[:, k] = (np.median(offset[sel]), offset[sel].max(),
                           np.median(ratio[sel]), ratio[sel].max())
    return WellCellOffsets(cells=cells, well=well, offset=offset, ratio=ratio,
                           num_cells=np.diff(bounds), median_offset=stats[0],
                           max_offset=stats[1], median_ratio=stats[2], max_ratio=stats[3])


def _cell_polygons(G: Grid) -> NDArray:
    cn = G.cell_nodes
    rings = shapely.linearrings(G.nodes[cn.indices], indices=cn.row_of_entry)
    return shapely.polygons(rings)


def path_cells_2d(G: Grid, path) -> NDArray[np.int64]:
    """The cells a polyline passes through, in order along it (the cells a well perforates).

    A cell is listed when the path crosses its interior, once per entry: a path that
    leaves a cell and comes back lists it again.  Stretches of the path running exactly
    along a face (or outside the grid) belong to no cell.

    Parameters
    ----------
    G : Grid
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
    >>> G = example_grid_2d(4, 3)              # cells numbered row by row
    >>> path_cells_2d(G, [[0.5, 0.5], [3.5, 0.5], [3.5, 2.5]]).tolist()
    [0, 1, 2, 3, 7, 11]
    >>> path_cells_2d(G, [[2.5, 1.5], [0.5, 1.5], [2.5, 1.6]]).tolist()   # turns back
    [6, 5, 4, 5, 6]
    >>> path_cells_2d(G, [1.5, 2.5]).tolist()
    [9]
    """
    if G.dim != 2:
        raise InvalidGridError(f"path_cells_2d needs a 2D grid, got dim={G.dim}")
    xy = as_points(path, name="path")
    xy = xy[np.r_[True, np.any(xy[1:] != xy[:-1], axis=1)]]
    polys = _cell_polygons(G)
    tree = shapely.STRtree(polys)
    if xy.shape[0] == 1:
        cand = np.sort(tree.query(shapely.Point(xy[0]), predicate="intersects"))
        strict = cand[shapely.contains_xy(polys[cand], xy[0, 0], xy[0, 1])]
        return (strict[:1] if strict.size else cand[:1]).astype(np.int64)
    eps = 1e-12 * _diameter(G) + 16.0 * _EPS * float(np.abs(G.nodes).max())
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
