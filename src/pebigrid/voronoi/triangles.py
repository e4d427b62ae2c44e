"""Triangle grids and their dual PEBI grids: :func:`triangle_grid` and :func:`pebi`.

The Delaunay triangulation of a set of points and the PEBI (Voronoi) grid of the same points
are dual (section 1.2 of the upr chapter): every triangle gives a PEBI vertex at its
circumcentre, every triangle edge a PEBI face on the edge's perpendicular bisector, every
point a PEBI cell.  :func:`pebi` builds that dual directly from the triangles, restricted to
the triangulated domain, which makes it fast; it is only valid where every circumcentre lies
inside the domain, which :func:`pebi` checks.  :func:`~pebigrid.clipped_pebi_2d` has no such
restriction.

Conventions
-----------
* Triangles are oriented counter-clockwise; half-edge ``3 t + j`` of triangle ``t`` runs from
  its ``j``-th to its ``(j + 1) % 3``-th vertex, and corner ``3 t + j`` (the triangle at
  vertex ``j``) is the corner that half-edge leaves from.
* Geometry is computed in a frame centred on the bounding box of the points, and every
  tolerance is relative to the bounding-box diagonal ``L``, so map coordinates (offsets of
  1e6 m) give the same topology as the unit square.  Coordinates stored in the grids are
  the user's.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, QhullError

from ..errors import InvalidGeometryError, OptionError
from ..geometry.polygons import as_points
from ..grid.core import Csr, Grid, read_only

__all__ = ["pebi", "triangle_grid"]

#: Triangles whose height is below this times ``L`` are degenerate (``triangle_grid``).
_DEGENERATE_RTOL = 1e-12


# --------------------------------------------------------------------------- helpers
def _frame(xy: NDArray[np.float64]) -> tuple[NDArray[np.float64], float, NDArray[np.float64]]:
    """Coordinates relative to the bounding-box centre, the bounding-box diagonal and the
    centre."""
    lo = xy.min(axis=0)
    hi = xy.max(axis=0)
    c0 = 0.5 * (lo + hi)
    return xy - c0, float(np.hypot(*(hi - lo))), c0


def _cross(u: NDArray, v: NDArray) -> NDArray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _fmt(p: NDArray) -> str:
    return f"({p[0]:.9g}, {p[1]:.9g})"


def _check_duplicates(xy: NDArray[np.float64], subset: NDArray[np.int64] | None = None) -> None:
    """Raise on two points (of ``subset``) with identical coordinates, naming the first pair."""
    idx = np.arange(xy.shape[0]) if subset is None else subset
    order = idx[np.lexsort((xy[idx, 1], xy[idx, 0]))]
    s = xy[order]
    same = np.flatnonzero((s[1:] == s[:-1]).all(axis=1))
    if same.size:
        pairs = np.sort(np.column_stack([order[same], order[same + 1]]), axis=1)
        i, j = pairs[np.lexsort((pairs[:, 0], pairs[:, 1]))[0]]
        raise InvalidGeometryError(
            f"points {i} and {j} are duplicates, both at {_fmt(xy[i])}: a triangulation "
            f"needs distinct points")


def _delaunay(xy: NDArray[np.float64], local: NDArray[np.float64]) -> NDArray[np.int64]:
    """Delaunay triangles of ``local`` (centred coordinates), with clear errors."""
    if xy.shape[0] < 3:
        raise InvalidGeometryError(
            f"a triangulation needs at least 3 points, got {xy.shape[0]}")
    _check_duplicates(xy)
    try:
        tri = Delaunay(local)
    except QhullError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise InvalidGeometryError(
            f"the {xy.shape[0]} points span no area (all collinear, or too few distinct "
            f"points) and have no Delaunay triangulation; Qhull said: {first}") from None
    if tri.coplanar.size:
        i, _, j = (int(v) for v in tri.coplanar[0])
        raise InvalidGeometryError(
            f"point {i} at {_fmt(xy[i])} nearly coincides with point {j} at {_fmt(xy[j])} "
            f"(distance {np.hypot(*(xy[i] - xy[j])):.3g}); Qhull left it out of the "
            f"Delaunay triangulation ({tri.coplanar.shape[0]} such point(s))")
    return np.ascontiguousarray(tri.simplices, dtype=np.int64)


def _as_triangles(triangles: ArrayLike, num_points: int) -> NDArray[np.int64]:
    """Validate an ``(m, 3)`` array of 0-based point indices."""
    arr = np.asarray(triangles)
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer)
                                 or np.issubdtype(arr.dtype, np.floating)):
        raise InvalidGeometryError(
            f"triangles must be integer point indices, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] == 0:
        raise InvalidGeometryError(
            f"triangles must have shape (m, 3) with m >= 1, got {arr.shape}")
    if np.issubdtype(arr.dtype, np.floating):
        whole = np.isfinite(arr).all(axis=1) & (arr == np.round(arr)).all(axis=1)
        if not whole.all():
            k = int(np.flatnonzero(~whole)[0])
            raise InvalidGeometryError(
                f"triangles must be integer point indices; triangle {k} is {arr[k].tolist()}")
    tris = arr.astype(np.int64)
    bad = ((tris < 0) | (tris >= num_points)).any(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InvalidGeometryError(
            f"triangle {k} has point indices {tris[k].tolist()}, outside [0, {num_points}) "
            f"(indices are 0-based); {int(bad.sum())} triangle(s) out of range")
    rep = ((tris[:, 0] == tris[:, 1]) | (tris[:, 1] == tris[:, 2])
           | (tris[:, 2] == tris[:, 0]))
    if rep.any():
        k = int(np.flatnonzero(rep)[0])
        raise InvalidGeometryError(
            f"triangle {k} repeats a point: {tris[k].tolist()}")
    return np.ascontiguousarray(tris)


def _orient(local: NDArray[np.float64], tris: NDArray[np.int64], L: float,
            what: str) -> NDArray[np.int64]:
    """Triangles turned counter-clockwise; raise on (nearly) zero-area ones."""
    p = local[tris]                                       # (m, 3, 2)
    e = np.roll(p, -1, axis=1) - p                        # edge vectors
    cr = _cross(e[:, 0], p[:, 2] - p[:, 0])               # twice the signed area
    lmax = np.sqrt((e * e).sum(axis=2).max(axis=1))
    flat = np.abs(cr) <= _DEGENERATE_RTOL * L * lmax
    if flat.any():
        k = int(np.flatnonzero(flat)[0])
        raise InvalidGeometryError(
            f"{what} {k} with points {tris[k].tolist()} is degenerate: its height "
            f"{abs(cr[k]) / lmax[k] if lmax[k] else 0.0:.3g} is below "
            f"{_DEGENERATE_RTOL:g} x the bounding-box diagonal ({int(flat.sum())} such "
            f"triangle(s)); the points are (nearly) collinear or coincide")
    out = tris.copy()
    cw = cr < 0
    out[cw, 1], out[cw, 2] = tris[cw, 2], tris[cw, 1]
    return out


def _edges(tris: NDArray[np.int64], num_points: int):
    """Edges of counter-clockwise triangles.

    Returns
    -------
    he_edge : (3 m,) int64
        Edge of each half-edge.
    first, second : (num_edges,) int64
        The half-edge of the edge with the smaller index, and its twin (``-1`` on the
        boundary).  The edges are numbered by their sorted node pair.
    """
    a = tris.ravel()
    b = tris[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * np.int64(num_points) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    new = np.empty(ks.size, dtype=bool)
    new[0] = True
    np.not_equal(ks[1:], ks[:-1], out=new[1:])
    start = np.flatnonzero(new)
    counts = np.diff(np.append(start, ks.size))
    he_edge = np.empty(key.size, dtype=np.int64)
    he_edge[order] = np.cumsum(new) - 1
    if (counts > 2).any():
        e = int(np.flatnonzero(counts > 2)[0])
        hs = order[start[e]:start[e] + counts[e]]
        raise InvalidGeometryError(
            f"edge ({a[hs[0]]}, {b[hs[0]]}) is shared by {counts[e]} triangles "
            f"{(hs // 3).tolist()}; a triangulation shares an edge between at most two")
    first = order[start]
    second = np.where(counts == 2, order[np.minimum(start + 1, ks.size - 1)], -1)
    inner = second >= 0
    same = inner & (a[first] == a[np.where(inner, second, 0)])
    if same.any():
        e = int(np.flatnonzero(same)[0])
        raise InvalidGeometryError(
            f"triangles {first[e] // 3} and {second[e] // 3} overlap: both lie on the same "
            f"side of their common edge ({a[first[e]]}, {b[first[e]]})")
    return he_edge, first, second


# --------------------------------------------------------------------------- triangle_grid
def triangle_grid(points: ArrayLike, triangles: ArrayLike | None = None) -> Grid:
    """Grid whose cells are the triangles of a triangulation.

    Parameters
    ----------
    points : (n, 2) array_like of float [m]
        The triangle vertices, in any coordinates (map coordinates need no rescaling).
    triangles : (m, 3) array_like of int, optional
        0-based indices into ``points``, either orientation.  Default: the Delaunay
        triangulation of ``points`` (``scipy.spatial.Delaunay``), whose union is their
        convex hull.

    Returns
    -------
    Grid
        ``kind="triangleGrid"``.

        * ``nodes`` are ``points`` (all of them, also points no triangle uses).
        * Cell ``t`` is ``triangles[t]``.  Delaunay triangles are numbered canonically
          (sorted by their vertex indices), so the grid does not depend on Qhull's order
          and a shifted or scaled copy of the points gives the same numbering.  The
          faces of each cell are listed counter-clockwise.
        * One face per triangle edge, numbered by the sorted pair of its node indices.
          An interior face has the triangle with the smaller index in column 0 and its
          normal points from ``neighbors[:, 0]`` to ``neighbors[:, 1]``; boundary faces
          have their triangle in column 0 and ``-1`` in column 1, normal outward.
        * ``sites`` are the triangle centroids (a triangle grid has no generating points;
          MRST's ``triangleGrid`` stores none).
        * The boundary of the domain is the polygon of the boundary faces, and each
          boundary face is its own boundary segment: ``boundary_segment[f] = f`` on the
          boundary, ``-1`` inside.  :func:`pebi` labels its boundary faces the same way.

    Raises
    ------
    InvalidGeometryError
        Malformed points (NaN, wrong shape), fewer than 3 points, duplicate points,
        collinear points (no Delaunay triangulation); triangle indices out of range or not
        integers; a degenerate triangle (repeated point, or height below 1e-12 of the
        bounding-box diagonal); an edge shared by more than two triangles, or two
        triangles on the same side of an edge.  Overlapping triangles that share no edge
        are not detected.

    See Also
    --------
    pebi : the dual PEBI grid of a triangle grid.
    MRST ``triangleGrid``; indices are 0-based here.  As there, ``triangles`` may be
    omitted (the chapter's ``triangleGrid(sites)``).

    Examples
    --------
    The five sites of the chapter's first example:

    >>> import numpy as np
    >>> g = triangle_grid([[0, 0], [1, 0], [1, 1], [0, 1], [1 / 3, 1 / 3]])
    >>> g.num_cells, g.num_faces, g.num_nodes
    (4, 8, 5)
    >>> float(g.geometry.cell_volumes.sum())
    1.0
    >>> int((g.neighbors[:, 1] < 0).sum())  # boundary faces
    4
    """
    xy = as_points(points, name="points")
    local, L, _ = _frame(xy)
    if triangles is None:
        tris = _delaunay(xy, local)
        what = "Delaunay triangle"
    else:
        tris = _as_triangles(triangles, xy.shape[0])
        _check_duplicates(xy, np.unique(tris))
        what = "triangle"
    tris = _orient(local, tris, L, what)
    if triangles is None:
        # Qhull's order depends on round-off; number the triangles canonically instead
        # (each starting at its smallest vertex, sorted), so that shifted or scaled copies
        # of the points give the same grid.
        r = np.argmin(tris, axis=1)
        tris = tris[np.arange(tris.shape[0])[:, None], (r[:, None] + np.arange(3)) % 3]
        tris = tris[np.lexsort((tris[:, 2], tris[:, 1], tris[:, 0]))]
    he_edge, first, second = _edges(tris, xy.shape[0])
    a = tris.ravel()
    b = tris[:, [1, 2, 0]].ravel()
    face_nodes = np.column_stack([a[first], b[first]])
    neighbors = np.column_stack([first // 3, np.where(second >= 0, second // 3, -1)])
    nf = first.size
    boundary_segment = np.where(second < 0, np.arange(nf), -1)
    m = tris.shape[0]
    sites = xy[tris].mean(axis=1)
    fn_ptr = np.arange(0, 2 * nf + 1, 2, dtype=np.int64)
    cf_ptr = np.arange(0, 3 * m + 1, 3, dtype=np.int64)
    fn_idx = face_nodes.ravel()
    read_only(fn_ptr, fn_idx, cf_ptr, he_edge, neighbors, sites, boundary_segment)
    return Grid(nodes=xy, face_nodes=Csr(fn_ptr, fn_idx), cell_faces=Csr(cf_ptr, he_edge),
                neighbors=neighbors, sites=sites, boundary_segment=boundary_segment,
                kind="triangleGrid")


# --------------------------------------------------------------------------- pebi
def _triangles_of(g: Grid) -> NDArray[np.int64]:
    """The three nodes of every cell of a 2D grid of triangles (either orientation)."""
    if not isinstance(g, Grid):
        raise InvalidGeometryError(
            f"pebi expects a Grid of triangles (see triangle_grid), got {type(g).__name__}")
    if g.dim != 2:
        raise InvalidGeometryError(f"pebi expects a 2D triangle grid, got a {g.dim}D grid")
    if g.num_cells == 0:
        raise InvalidGeometryError("pebi expects a triangle grid with at least one cell")
    counts = g.cell_faces.counts
    if (counts != 3).any():
        k = int(np.flatnonzero(counts != 3)[0])
        raise InvalidGeometryError(
            f"pebi expects a grid of triangles, but cell {k} has {counts[k]} faces")
    if (g.face_nodes.counts != 2).any():
        f = int(np.flatnonzero(g.face_nodes.counts != 2)[0])
        raise InvalidGeometryError(
            f"pebi expects a 2D grid with 2 nodes per face, face {f} has "
            f"{g.face_nodes.counts[f]}")
    fn = g.face_nodes.indices.reshape(-1, 2)
    faces = g.cell_faces.indices.reshape(-1, 3)
    f0, f1, f2 = fn[faces[:, 0]], fn[faces[:, 1]], fn[faces[:, 2]]
    a, b = f0[:, 0], f0[:, 1]
    c = np.where((f1[:, 0] != a) & (f1[:, 0] != b), f1[:, 0], f1[:, 1])
    tris = np.column_stack([a, b, c])
    nn = np.int64(g.num_nodes)

    def keys(p: NDArray, q: NDArray) -> NDArray:
        return np.where(p == q, -1, np.minimum(p, q) * nn + np.maximum(p, q))

    # A triangle: the three faces are the three distinct edges of (a, b, c).
    k_faces = np.sort(np.column_stack([keys(f[:, 0], f[:, 1]) for f in (f0, f1, f2)]), axis=1)
    k_tri = np.sort(np.column_stack([keys(a, b), keys(b, c), keys(c, a)]), axis=1)
    ok = (k_faces == k_tri).all(axis=1) & (k_tri[:, 0] >= 0)
    ok &= (k_tri[:, 0] != k_tri[:, 1]) & (k_tri[:, 1] != k_tri[:, 2])
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        raise InvalidGeometryError(
            f"cell {k} is not a triangle: its faces {faces[k].tolist()} have nodes "
            f"{[f0[k].tolist(), f1[k].tolist(), f2[k].tolist()]}")
    return tris


def _list_rank(nxt: NDArray[np.int64]) -> NDArray[np.int64] | None:
    """Number of links from every entry to the end of its linked list (``nxt = -1`` ends a
    list), by pointer jumping; ``None`` if some entries lie on a cycle."""
    dist = (nxt >= 0).astype(np.int64)
    ptr = nxt.copy()
    for _ in range(int(np.ceil(np.log2(max(nxt.size, 2)))) + 2):
        act = np.flatnonzero(ptr >= 0)
        if act.size == 0:
            return dist
        nxt_of = ptr[act]
        dist_new = dist.copy()
        dist_new[act] += dist[nxt_of]
        ptr[act] = ptr[nxt_of]
        dist = dist_new
    return None if (ptr >= 0).any() else dist


def _merge(num: int, pa: NDArray[np.int64], pb: NDArray[np.int64]) -> NDArray[np.int64]:
    """New id of each of ``num`` vertices after merging the pairs ``(pa, pb)``; the merged
    vertices are numbered in the order of their smallest member."""
    if pa.size == 0:
        return np.arange(num, dtype=np.int64)
    adj = coo_matrix((np.ones(pa.size, np.int8), (pa, pb)), shape=(num, num))
    ncomp, lab = connected_components(adj, directed=False)
    first = np.full(ncomp, num, dtype=np.int64)
    np.minimum.at(first, lab, np.arange(num, dtype=np.int64))
    rank = np.empty(ncomp, dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(ncomp)
    return rank[lab]


def pebi(tri_grid: Grid, *, merge_tol: float = 1e-12, delaunay_tol: float = 1e-9) -> Grid:
    """PEBI grid dual to a Delaunay triangle grid, restricted to the triangulated domain.

    Every node of ``tri_grid`` becomes a cell.  Its vertices are the circumcentres of the
    triangles around the node; at a node on the boundary also the midpoints of its two
    boundary edges and the node itself, so the PEBI grid covers exactly the same domain as
    the triangles.  Every triangle edge gives the face between the cells of its two nodes,
    on the edge's perpendicular bisector: between the circumcentres of its two triangles,
    or, on the boundary, from the circumcentre to the edge's midpoint.  Each half of a
    boundary edge is a boundary face.

    Parameters
    ----------
    tri_grid : Grid
        A 2D grid of triangles whose triangulation is Delaunay, e.g. from
        :func:`triangle_grid`.  Every node must be a vertex of some triangle.
    merge_tol : float, default 1e-12
        Circumcentres (and edge midpoints) closer than ``merge_tol · L`` (``L`` the
        diagonal of the nodes' bounding box) are merged into one vertex and the faces
        between them dropped.  This resolves cocircular points: a Cartesian lattice gives
        square cells with four faces.
    delaunay_tol : float, default 1e-9
        An interior edge is Delaunay if the two angles opposite it sum to at most
        ``pi · (1 + delaunay_tol)``.

    Returns
    -------
    Grid
        ``kind="pebi"``; cell ``i`` belongs to node ``i`` of ``tri_grid`` and
        ``sites[i] = tri_grid.nodes[i]``.

        * Nodes: the merged circumcentres (in triangle order), then the midpoints of the
          boundary edges, then the boundary nodes of ``tri_grid``.
        * Faces: first those between circumcentres (dual to interior edges), then those
          from boundary-edge midpoints to circumcentres, then, per boundary edge, its two
          halves.  Normals point from ``neighbors[:, 0]`` to ``neighbors[:, 1]``; boundary
          faces have their cell in column 0, normal outward.  Each cell lists its faces
          counter-clockwise.
        * ``boundary_segment`` of a boundary face is the index of the ``tri_grid`` face
          (boundary edge) it lies on; ``-1`` for interior faces.
        * ``Grid.info`` records the tolerances and how many vertices were merged.

    Raises
    ------
    InvalidGeometryError
        ``tri_grid`` is not a 2D grid of triangles, has degenerate or overlapping
        triangles, a node in no triangle or a node where two separate fans of triangles
        meet; an interior edge is not Delaunay; or the circumcentre of a boundary triangle
        lies beyond its boundary edge (the angle opposite that edge is obtuse), so that
        the dual is not contained in the domain.  Use :func:`~pebigrid.clipped_pebi_2d`
        for such point sets.

    Notes
    -----
    The validity check is local: every interior edge is Delaunay and no boundary triangle
    has its circumcentre beyond its boundary edge.  For a convex domain (the Delaunay
    triangulation of a point set covers its convex hull) that puts every circumcentre
    inside the domain and the cells are the Voronoi cells of the nodes clipped to the
    domain.  On a non-convex triangulated domain a circumcentre can still cross another
    boundary edge near a reflex corner; that is not detected.

    See Also
    --------
    triangle_grid : the triangle grid to pass in.
    pebigrid.clipped_pebi_2d : exact clipped Voronoi grid of any point set and polygon.
    MRST ``pebi``; unlike it, nearly coincident circumcentres are merged (no zero-length
    faces) and invalid input raises instead of producing a broken grid.

    Examples
    --------
    The chapter's example: a 5 x 5 lattice with the interior points perturbed.

    >>> import numpy as np
    >>> x, y = np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 5))
    >>> sites = np.column_stack([x.ravel(), y.ravel()])
    >>> inner = (sites > 0).all(axis=1) & (sites < 1).all(axis=1)
    >>> sites[inner] += 0.03 * np.random.default_rng(0).standard_normal((9, 2))
    >>> g = pebi(triangle_grid(sites))
    >>> g.num_cells, bool(np.isclose(g.geometry.cell_volumes.sum(), 1.0))
    (25, True)

    An unperturbed lattice gives squares (half and quarter squares on the boundary):

    >>> g = pebi(triangle_grid(np.column_stack([x.ravel(), y.ravel()])))
    >>> int(g.cell_faces.counts[12]), float(g.geometry.cell_volumes[12])
    (4, 0.0625)
    """
    for name, val in (("merge_tol", merge_tol), ("delaunay_tol", delaunay_tol)):
        if not (np.isfinite(val) and 0 <= val < 1e-3):
            raise OptionError(f"{name} must lie in [0, 1e-3), got {val!r}")
    T = _half_edges(tri_grid, merge_tol)
    angle, h = _check_delaunay(T, delaunay_tol)
    V = _dual_vertices(T, h)
    faces, neighbors, boundary_segment, face_of = _dual_faces(tri_grid, T, V)
    cf_ptr, cf_idx = _cell_faces(T, face_of)
    nf = faces.shape[0]
    fn_ptr = np.arange(0, 2 * nf + 1, 2, dtype=np.int64)
    fn_idx = faces.ravel()
    read_only(V.xy, fn_ptr, fn_idx, cf_ptr, cf_idx, neighbors, boundary_segment)
    info = {"merge_tol": float(merge_tol), "delaunay_tol": float(delaunay_tol),
            "merged_vertices": int(V.num - V.xy.shape[0]),
            "dropped_faces": int(T.ie.size + T.be.size - face_of.num_kept)}
    return Grid(nodes=V.xy, face_nodes=Csr(fn_ptr, fn_idx), cell_faces=Csr(cf_ptr, cf_idx),
                neighbors=neighbors, sites=T.xy, boundary_segment=boundary_segment,
                kind="pebi", _info=info)


class _HalfEdges(NamedTuple):
    """The triangulation as half-edges: half-edge ``3 t + j`` of triangle ``t`` runs from
    node ``a`` to node ``b``; ``twin`` is the opposite half-edge (-1 on the boundary);
    ``he_edge`` its edge, whose ``first``/``second`` half-edges these are; ``ie``/``be``
    the interior / boundary edges and ``hb`` the half-edge of each boundary edge."""

    xy: NDArray
    local: NDArray
    c0: NDArray
    tol: float
    tris: NDArray
    a: NDArray
    b: NDArray
    twin: NDArray
    he_edge: NDArray
    first: NDArray
    second: NDArray
    ie: NDArray
    be: NDArray
    hb: NDArray


def _half_edges(tri_grid: Grid, merge_tol: float) -> _HalfEdges:
    """The triangles of ``tri_grid``, oriented, in a local frame, as half-edges; every
    node must be a vertex of some triangle."""
    tris = _triangles_of(tri_grid)
    xy = tri_grid.nodes
    n = xy.shape[0]
    local, L, c0 = _frame(xy)
    tol = merge_tol * L
    tris = _orient(local, tris, L, "triangle")
    m = tris.shape[0]
    used = np.zeros(n, dtype=bool)
    used[tris.ravel()] = True
    if not used.all():
        i = int(np.flatnonzero(~used)[0])
        raise InvalidGeometryError(
            f"node {i} at {_fmt(xy[i])} is a vertex of no triangle, so it has no PEBI cell "
            f"({int((~used).sum())} such node(s))")
    he_edge, first, second = _edges(tris, n)
    twin = np.full(3 * m, -1, dtype=np.int64)
    inner = second >= 0
    twin[first[inner]] = second[inner]
    twin[second[inner]] = first[inner]
    be = np.flatnonzero(~inner)
    return _HalfEdges(xy, local, c0, tol, tris, tris.ravel(), tris[:, [1, 2, 0]].ravel(),
                      twin, he_edge, first, second, np.flatnonzero(inner), be, first[be])


def _check_delaunay(T: _HalfEdges, delaunay_tol: float):
    """The angle opposite each half-edge ``j`` (at vertex ``j + 2``) and the signed
    distance ``h`` of the circumcentre from the edge, positive towards the triangle's
    side; a non-Delaunay edge or a circumcentre outside the domain is an error."""
    p = T.local[T.tris]
    e = np.roll(p, -1, axis=1) - p                       # e[:, j]: half-edge j
    u = -np.roll(e, -2, axis=1)                          # vertex j     - vertex j + 2
    w = np.roll(e, -1, axis=1)                           # vertex j + 1 - vertex j + 2
    dot = (u * w).sum(axis=2)
    crs = _cross(u, w)
    angle = np.arctan2(crs, dot).ravel()
    h = (0.5 * np.sqrt((e * e).sum(axis=2)) * dot / crs).ravel()
    a, b = T.a, T.b
    h0, h1 = T.first[T.ie], T.second[T.ie]
    angle_sum = angle[h0] + angle[h1]
    bad = angle_sum > np.pi * (1.0 + delaunay_tol)
    if bad.any():
        k = int(np.argmax(np.where(bad, angle_sum, -np.inf)))
        raise InvalidGeometryError(
            f"the triangulation is not Delaunay: the angles opposite edge ({a[h0[k]]}, "
            f"{b[h0[k]]}) in triangles {h0[k] // 3} and {h1[k] // 3} sum to "
            f"{np.degrees(angle_sum[k]):.6g} degrees > 180 ({int(bad.sum())} such edge(s)); "
            f"pass the Delaunay triangulation (triangle_grid(points) without triangles)")
    hb = T.hb
    beyond = -h[hb] > T.tol
    if beyond.any():
        k = int(np.argmax(np.where(beyond, -h[hb], -np.inf)))
        t = int(hb[k] // 3)
        raise InvalidGeometryError(
            f"circumcentre of triangle {t} lies outside the triangulated domain: "
            f"{-h[hb[k]]:.3g} beyond its boundary edge ({a[hb[k]]}, {b[hb[k]]}), whose "
            f"opposite angle is {np.degrees(angle[hb[k]]):.6g} degrees > 90 "
            f"({int(beyond.sum())} such triangle(s)); pebi needs every circumcentre inside "
            f"the domain, use clipped_pebi_2d")
    return angle, h


class _DualVertices(NamedTuple):
    """Vertex ids ``vid`` of the dual's candidate vertices -- circumcentres ``[0, m)``,
    boundary-edge midpoints ``[m, m + nb)``, boundary nodes after (``bid`` of a node) --
    after merging, their coordinates ``xy``, their number before merging, and which
    interior / boundary edges have zero length."""

    vid: NDArray
    bid: NDArray
    xy: NDArray
    num: int
    zero_i: NDArray
    zero_b: NDArray


def _dual_vertices(T: _HalfEdges, h) -> _DualVertices:
    """Circumcentres (in the user's frame) and the other dual vertices; cocircular
    circumcentres (zero-length dual faces) and circumcentres on their boundary edge merge."""
    p = T.local[T.tris]
    bb = p[:, 1] - p[:, 0]
    cc = p[:, 2] - p[:, 0]
    b2 = (bb * bb).sum(axis=1)
    c2 = (cc * cc).sum(axis=1)
    den = 2.0 * _cross(bb, cc)
    centre = p[:, 0] + np.column_stack([(cc[:, 1] * b2 - bb[:, 1] * c2) / den,
                                        (bb[:, 0] * c2 - cc[:, 0] * b2) / den])
    centre += T.c0  # user frame
    m, n, nb = T.tris.shape[0], T.xy.shape[0], T.be.size
    h0, h1, hb = T.first[T.ie], T.second[T.ie], T.hb
    pb, qb = T.a[hb], T.b[hb]
    bnodes = np.unique(pb)
    bid = np.full(n, -1, dtype=np.int64)
    bid[bnodes] = m + nb + np.arange(bnodes.size)
    num = m + nb + bnodes.size
    mids = 0.5 * (T.xy[pb] + T.xy[qb])
    # Zero length by the angles, or by the coordinates as stored (they can differ by
    # round-off of the user's frame near the tolerance).
    tol = T.tol
    zero_i = (h[h0] + h[h1] <= tol) | (np.hypot(*(centre[h0 // 3] - centre[h1 // 3]).T) <= tol)
    zero_b = (h[hb] <= tol) | (np.hypot(*(centre[hb // 3] - mids).T) <= tol)
    pa = np.concatenate([h0[zero_i] // 3, hb[zero_b] // 3])
    pz = np.concatenate([h1[zero_i] // 3, m + np.flatnonzero(zero_b)])
    vid = _merge(num, pa, pz)
    nv = int(vid.max()) + 1
    vcnt = np.bincount(vid[:m], minlength=nv).astype(np.float64)
    vxy = np.empty((nv, 2), dtype=np.float64)
    for k in range(2):
        vxy[:, k] = np.bincount(vid[:m], weights=centre[:, k], minlength=nv)
    with np.errstate(invalid="ignore", divide="ignore"):
        vxy /= vcnt[:, None]
    vxy[vid[m:m + nb]] = mids
    vxy[vid[m + nb:]] = T.xy[bnodes]
    return _DualVertices(vid, bid, vxy, num, zero_i, zero_b)


class _FaceOf(NamedTuple):
    """Per edge, its dual face (``d``: interior edges), the face from its midpoint to the
    circumcentre (``b2``: boundary edges) and its two boundary halves (``bp``, ``bq``);
    -1 where there is none (a merged, zero-length face)."""

    d: NDArray
    b2: NDArray
    bp: NDArray
    bq: NDArray
    num_kept: int


def _dual_faces(tri_grid: Grid, T: _HalfEdges, V: _DualVertices):
    """The faces of the dual: across every interior edge, from every boundary-edge midpoint
    to its circumcentre, and the two halves of every boundary edge; their neighbours and
    boundary segments (the ``tri_grid`` face of each boundary edge, by node pair)."""
    a, b, vid = T.a, T.b, V.vid
    m, n, nb = T.tris.shape[0], T.xy.shape[0], T.be.size
    h0, h1, hb, ie, be = T.first[T.ie], T.second[T.ie], T.hb, T.ie, T.be
    pb, qb = a[hb], b[hb]
    tri_of = np.arange(3 * m, dtype=np.int64) // 3
    d_nodes = np.column_stack([vid[tri_of[h1]], vid[tri_of[h0]]])
    keep_d = d_nodes[:, 0] != d_nodes[:, 1]
    b2_nodes = np.column_stack([vid[m + np.arange(nb)], vid[tri_of[hb]]])
    keep_b = b2_nodes[:, 0] != b2_nodes[:, 1]
    nd, nb2 = int(keep_d.sum()), int(keep_b.sum())
    ne = T.first.size
    f_d = np.full(ne, -1, dtype=np.int64)
    f_d[ie[keep_d]] = np.arange(nd)
    f_b2 = np.full(ne, -1, dtype=np.int64)
    f_b2[be[keep_b]] = nd + np.arange(nb2)
    f_bp = np.full(ne, -1, dtype=np.int64)
    f_bp[be] = nd + nb2 + 2 * np.arange(nb)
    f_bq = np.where(f_bp >= 0, f_bp + 1, -1)
    mid_v = vid[m + np.arange(nb)]
    halves = np.empty((2 * nb, 2), dtype=np.int64)
    halves[0::2] = np.column_stack([vid[V.bid[pb]], mid_v])
    halves[1::2] = np.column_stack([mid_v, vid[V.bid[qb]]])
    half_nb = np.full((2 * nb, 2), -1, dtype=np.int64)
    half_nb[0::2, 0] = pb
    half_nb[1::2, 0] = qb
    faces = np.concatenate([d_nodes[keep_d], b2_nodes[keep_b], halves])
    neighbors = np.concatenate([np.column_stack([a[h0], b[h0]])[keep_d],
                                np.column_stack([pb, qb])[keep_b], half_nb])
    fn_in = tri_grid.face_nodes.indices.reshape(-1, 2)
    key_in = np.minimum(fn_in[:, 0], fn_in[:, 1]) * np.int64(n) + np.maximum(fn_in[:, 0],
                                                                             fn_in[:, 1])
    order_in = np.argsort(key_in, kind="stable")
    key_b = np.minimum(pb, qb) * np.int64(n) + np.maximum(pb, qb)
    pos = np.minimum(np.searchsorted(key_in[order_in], key_b), key_in.size - 1)
    seg = np.where(key_in[order_in[pos]] == key_b, order_in[pos], -1)
    boundary_segment = np.concatenate([np.full(nd + nb2, -1, dtype=np.int64),
                                       np.repeat(seg, 2)])
    return faces, neighbors, boundary_segment, _FaceOf(f_d, f_b2, f_bp, f_bq, nd + nb2)


def _cell_faces(T: _HalfEdges, F: _FaceOf):
    """Faces of each cell, counter-clockwise.  Corner ``c`` (triangle ``c // 3`` at node
    ``a[c]``) is followed, counter-clockwise around its node, by the corner across its
    incoming half-edge; a boundary node's fan starts at the corner whose outgoing
    half-edge is on the boundary.  Interior fans are cut open at their smallest corner.
    A node joining several fans (a pinch point) is an error."""
    a, twin, he_edge, xy = T.a, T.twin, T.he_edge, T.xy
    m, n = T.tris.shape[0], xy.shape[0]
    tri_of = np.arange(3 * m, dtype=np.int64) // 3
    corner = np.arange(3 * m, dtype=np.int64)
    hin = 3 * tri_of + (corner + 2) % 3
    nxt = twin[hin]
    bstart = twin < 0
    nstart = np.bincount(a[bstart], minlength=n)
    nend = np.bincount(a[nxt < 0], minlength=n)
    if (nstart > 1).any() or (nstart != nend).any():
        i = int(np.flatnonzero((nstart > 1) | (nstart != nend))[0])
        raise InvalidGeometryError(
            f"node {i} at {_fmt(xy[i])} joins {nstart[i]} separate fans of triangles; "
            f"each node needs a single fan around it (no pinch points)")
    ncorner = np.bincount(a, minlength=n)
    is_start = bstart.copy()
    min_corner = np.full(n, 3 * m, dtype=np.int64)
    np.minimum.at(min_corner, a, corner)
    is_start[min_corner[nstart == 0]] = True
    tail = (nxt < 0) | is_start[np.maximum(nxt, 0)]
    rank = _list_rank(np.where(tail, -1, nxt))
    start_c = np.flatnonzero(is_start)
    if rank is None or (rank[start_c] != ncorner[a[start_c]] - 1).any():
        if rank is None:
            i = int(a[np.flatnonzero(~tail)[0]])
        else:
            i = int(a[start_c[np.flatnonzero(rank[start_c] != ncorner[a[start_c]] - 1)[0]]])
        raise InvalidGeometryError(
            f"the triangles around node {i} at {_fmt(xy[i])} do not form a single fan; "
            f"each node needs a single fan around it (no pinch points)")
    # Position of every corner in the list of corners sorted by node, then by fan order.
    corner_ptr = np.concatenate([[0], np.cumsum(ncorner)])
    pos = corner_ptr[a] + (ncorner[a] - 1 - rank)
    ein = he_edge[hin]
    ein_b = twin[hin] < 0
    slots = np.empty((3 * m, 4), dtype=np.int64)
    slots[pos, 0] = np.where(bstart, F.bp[he_edge], -1)
    slots[pos, 1] = np.where(bstart, F.b2[he_edge], -1)
    slots[pos, 2] = np.where(ein_b, F.b2[ein], F.d[ein])
    slots[pos, 3] = np.where(ein_b, F.bq[ein], -1)
    valid = slots >= 0
    cf_idx = slots[valid]
    cf_cnt = np.bincount(a, weights=valid[pos].sum(axis=1), minlength=n).astype(np.int64)
    return np.concatenate([[0], np.cumsum(cf_cnt)]), cf_idx
