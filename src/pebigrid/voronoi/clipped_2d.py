"""Exact clipped 2D Voronoi (PEBI) grids: :func:`clipped_pebi_2d`.

Data flow
---------
1. Validate the boundary (:func:`~pebigrid.geometry.polygons.as_boundary`) and the sites;
   drop sites outside the domain and merge near-duplicates (``duplicate_tol``).
2. Work in a local frame centred on the domain's bounding box, so map coordinates lose
   nothing; every tolerance is relative to the bounding-box diagonal ``L``.
3. Each cell starts as the convex hull of the domain and is clipped by the bisectors of its
   k nearest sites (numba kernel).  A cell is *certified* when no unused site lies within
   twice its radius; uncertified cells are completed by the vertex certificate (every
   vertex must have the cell's site among its nearest sites), adding sites until it holds.
4. Every vertex is named by the sorted triple of what meets there (sites or hull edges) and
   computed once from that name, so neighbouring cells share nodes bit for bit.  Vertices
   where a fourth site is equidistant to within ``snap_tol·L`` (cocircular sites, e.g. a
   Cartesian lattice) are merged with their neighbours within that distance; the faces
   they shorten to nothing are removed.
5. Where the domain is not convex (or has holes), cells that come near a boundary edge off
   the convex hull are intersected with the domain by GEOS (shapely); the pieces' vertices
   are unified with the rest by the same tolerance merge, and every piece of a Voronoi cell
   that the boundary cuts apart becomes a cell of its own, keeping the generating site (so
   its faces stay on the perpendicular bisectors).
6. Half-edges are matched into faces; a face's normal points from ``neighbors[:, 0]`` to
   ``neighbors[:, 1]``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import shapely
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from .._threads import query_workers
from ..errors import InternalError, InvalidGeometryError, OptionError
from ..geometry.graph import lowest_in_component
from ..geometry.polygons import as_boundary, as_points
from ..grid.core import Csr, Grid, read_only

__all__ = ["clipped_pebi_2d"]

_MAXOUT = 16  # vertices stored per cell in the main pass (more: recomputed)


class Hull:
    """The convex hull of the domain in the local frame, and its edges' boundary segments."""

    def __init__(self, boundary, c0):
        hull = shapely.convex_hull(boundary.polygon)
        xy = np.asarray(hull.exterior.coords)[:-1]
        rel = xy - c0  # orientation in the local frame: no cancellation at map offsets
        area2 = np.sum(rel[:, 0] * np.roll(rel[:, 1], -1) - np.roll(rel[:, 0], -1) * rel[:, 1])
        if area2 < 0:
            xy = xy[::-1]
        self.xy_global = np.ascontiguousarray(xy)
        self.xy = np.ascontiguousarray(xy - c0)
        m = len(xy)
        # Boundary segment lying exactly on each hull edge, or -1 (a lid over a pocket).
        seg = {}
        for b, (p, q) in enumerate(zip(boundary.seg_start, boundary.seg_end)):
            seg[(tuple(p), tuple(q))] = b
            seg[(tuple(q), tuple(p))] = b
        self.segment = np.array(
            [seg.get((tuple(xy[k]), tuple(xy[(k + 1) % m])), -1) for k in range(m)],
            dtype=np.int64)
        self.num = m


def _vertex_coords(keys: np.ndarray, pts: np.ndarray, hull: Hull, n: int) -> np.ndarray:
    """Coordinates (local frame) of vertices named by sorted triples of labels.

    A label below ``n`` is a site, ``n + h`` the hull edge ``h``.  Three sites give their
    circumcentre (computed relative to the lowest-numbered site), two sites and a hull edge
    the crossing of their bisector with that edge, one site and two hull edges the hull
    corner itself (exact input coordinates).
    """
    a, b, c = keys[:, 0], keys[:, 1], keys[:, 2]
    out = np.empty((keys.shape[0], 2))
    t3 = c < n
    t2 = (b < n) & (c >= n)
    t1 = b >= n
    if t3.any():
        pa = pts[a[t3]]
        u = pts[b[t3]] - pa
        v = pts[c[t3]] - pa
        den = 2.0 * (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
        uu = np.einsum("ij,ij->i", u, u)
        vv = np.einsum("ij,ij->i", v, v)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[t3, 0] = pa[:, 0] + (v[:, 1] * uu - u[:, 1] * vv) / den
            out[t3, 1] = pa[:, 1] + (u[:, 0] * vv - v[:, 0] * uu) / den
    H = hull.xy
    m = hull.num
    if t2.any():
        pa = pts[a[t2]]
        pb = pts[b[t2]]
        h = c[t2] - n
        e = H[(h + 1) % m] - H[h]
        d = pb - pa
        mid = 0.5 * (pa + pb)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.einsum("ij,ij->i", mid - H[h], d) / np.einsum("ij,ij->i", e, d)
        out[t2] = H[h] + t[:, None] * e
    if t1.any():
        h1 = b[t1] - n
        h2 = c[t1] - n
        corner = np.where(h2 == h1 + 1, h2, np.where((h1 == 0) & (h2 == m - 1), 0, -1))
        if np.any(corner < 0):
            raise InternalError("a cell vertex joins two non-adjacent hull edges")
        out[t1] = H[corner]
    return out


def _vertex_sine(keys: np.ndarray, pts: np.ndarray, hull: Hull, n: int) -> np.ndarray:
    """Sine of the smallest angle between the lines that meet at each vertex (named by
    its sorted triple): the conditioning of its position."""
    def normal(i, lab):
        out = np.empty((len(lab), 2))
        site = lab < n
        out[site] = pts[lab[site]] - pts[i[site]]
        h = lab[~site] - n
        e = hull.xy[(h + 1) % hull.num] - hull.xy[h]
        out[~site] = np.column_stack([e[:, 1], -e[:, 0]])
        return out

    a, b, c = keys[:, 0], keys[:, 1], keys[:, 2]
    lines = [normal(a, b), normal(a, c)]
    both = c < n  # three sites: the third line is the bisector of b and c
    lines.append(np.where(both[:, None], pts[np.minimum(c, n - 1)] - pts[np.minimum(b, n - 1)],
                          lines[1]))
    s = np.ones(len(keys))
    for p, q in ((0, 1), (0, 2), (1, 2)):
        u, v = lines[p], lines[q]
        cr = np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
        nn_ = np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            sp = np.where(nn_ > 0, cr / nn_, 1.0)
        if q == 2:  # without three sites there is no third line (lines[2] is lines[1])
            sp = np.where(both, sp, 1.0)
        s = np.minimum(s, sp)
    return s


def _unify_orphans(vid, keys, cell):
    """Vertex ids with the occurrences of one name (triple) made one vertex.

    A vertex belongs to the cell of the lowest site of its triple; where that cell does
    not have the triple (a degenerate vertex its kernel named otherwise), each of the
    other cells' occurrences became a vertex of its own.  They are one point (computed
    from the name), and must be one vertex: the tolerance merge only joins flagged
    vertices, and an occurrence that its own cell did not flag stayed apart, leaving a
    face without its twin (dense random network, seed 66)."""
    orphan = np.flatnonzero(keys[:, 0] != cell)
    if orphan.size < 2:
        return vid, keys
    _, first, inv = np.unique(keys[orphan], axis=0, return_index=True, return_inverse=True)
    if first.size == orphan.size:
        return vid, keys
    inv = inv.ravel()
    new = np.arange(len(keys))
    new[orphan] = orphan[first[inv]]         # every orphan to the first of its name
    keep = new == np.arange(len(keys))
    rank = np.cumsum(keep) - 1
    return rank[new][vid], keys[keep]


def _hull_distance(xy: np.ndarray, hull: Hull) -> np.ndarray:
    """Distance (local frame) from points inside the convex hull to its boundary."""
    if hull.num > 64:
        ring = shapely.LinearRing(hull.xy)
        return shapely.distance(ring, shapely.points(xy))
    p = hull.xy
    e = np.roll(p, -1, axis=0) - p
    inward = np.column_stack([-e[:, 1], e[:, 0]]) / np.linalg.norm(e, axis=1)[:, None]
    out = np.full(len(xy), np.inf)
    for k in range(hull.num):  # (counter-clockwise: the inward normal is to the left)
        out = np.minimum(out, (xy - p[k]) @ inward[k])
    return np.abs(out)


def _site_vertices_on_hull(keys, vxy, pts, hull, n, tol_flag):
    """Vertices named by three sites that lie on the hull's boundary (within
    ``tol_flag`` over their sine, as the kernels' flags)."""
    cand = np.flatnonzero(keys[:, 2] < n)
    if cand.size == 0:
        return cand
    d = _hull_distance(vxy[cand], hull)
    near = d <= 1e4 * tol_flag
    cand, d = cand[near], d[near]
    if cand.size:
        tol_v = tol_flag / np.maximum(_vertex_sine(keys[cand], pts, hull, n), 1e-4)
        cand = cand[d <= tol_v]
    return cand


def _neighbour_csr(idx: np.ndarray):
    n, k = idx.shape
    return np.arange(n + 1, dtype=np.int64) * k, np.ascontiguousarray(idx, dtype=np.int64).ravel()


def _run_kernel(cells, pts, nbr_ptr, nbr_idx, hull, n, tol_d, tol_flag, certify, maxout):
    from . import _kernels as K

    m = cells.size
    out_nv = np.zeros(m, np.int64)
    out_lab = np.zeros((m, maxout), np.int64)
    out_flag = np.zeros((m, maxout), np.bool_)
    out_status = np.zeros(m, np.int64)
    out_r2 = np.zeros(m)
    K.clip_cells(cells, np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]),
                 nbr_ptr, nbr_idx, np.ascontiguousarray(hull.xy[:, 0]),
                 np.ascontiguousarray(hull.xy[:, 1]), n, tol_d, tol_flag, certify, maxout,
                 out_nv, out_lab, out_flag, out_status, out_r2)
    return out_nv, out_lab, out_flag, out_status, out_r2


class Buckets:
    """A uniform grid of buckets over the hull's bounding box, about two sites a bucket."""

    def __init__(self, pts, hull):
        from . import _kernels as K

        n = len(pts)
        lo = hull.xy.min(axis=0)
        span = np.maximum(hull.xy.max(axis=0) - lo, 1e-300)
        bs = float(np.sqrt(2.0 * span[0] * span[1] / n)) if n > 1 else float(span.max())
        bs = max(bs, float(span.max()) / 4096.0)
        self.nbx = int(min(np.ceil(span[0] / bs), 4096)) or 1
        self.nby = int(min(np.ceil(span[1] / bs), 4096)) or 1
        self.bs = float(max(span[0] / self.nbx, span[1] / self.nby)) * (1.0 + 1e-12)
        self.x0, self.y0 = float(lo[0]), float(lo[1])
        self.sx = np.ascontiguousarray(pts[:, 0])
        self.sy = np.ascontiguousarray(pts[:, 1])
        self.ptr, self.order = K.bucket_sites(self.sx, self.sy, self.x0, self.y0,
                                              1.0 / self.bs, self.nbx, self.nby)

    @property
    def clustered(self) -> bool:
        """True when some bucket holds so many sites that k-nearest search pays."""
        return bool(np.diff(self.ptr).max() > 1024)

    def args(self):
        return (self.ptr, self.order, self.x0, self.y0, self.bs, self.nbx, self.nby)


def _clip_all(pts, buckets, hull, n, tol_d, tol_flag, k0):
    """Clip every cell exactly.  Returns CSR ``(ptr, labels, flags)`` of cell vertices.

    Uniformly spread sites go through the bucket-grid kernel; strongly clustered ones
    (a bucket holding more than 1024 sites) through k-nearest neighbours and certificates.
    """
    from . import _kernels as K

    sx, sy = buckets.sx, buckets.sy
    border = buckets.order
    if not buckets.clustered:
        hx = np.ascontiguousarray(hull.xy[:, 0])
        hy = np.ascontiguousarray(hull.xy[:, 1])
        cap = hull.num + 128
        nv = np.zeros(n, np.int64)
        lab = np.zeros((n, _MAXOUT), np.int32 if n + hull.num < 2**31 else np.int64)
        flag = np.zeros((n, _MAXOUT), np.bool_)
        status = np.zeros(n, np.int64)
        grid = buckets.args()
        K.clip_cells_grid(border, sx, sy, grid, (hx, hy), tol_d, tol_flag, _MAXOUT, cap,
                          (nv, lab, flag, status))
        if not np.array_equal(border, np.arange(n)):  # rows back to site order
            inv = np.empty(n, np.int64)
            inv[border] = np.arange(n)
            nv, lab, flag, status = nv[inv], lab[inv], flag[inv], status[inv]
        extra = {}
        over = np.flatnonzero(status == K.STATUS_OVERFLOW)
        while over.size:
            cap = min(4 * cap, n + hull.num + 8)  # the last size always suffices
            m = cap
            nv1 = np.zeros(over.size, np.int64)
            lab1 = np.zeros((over.size, m), lab.dtype)  # as the first pass: one signature
            flag1 = np.zeros((over.size, m), np.bool_)
            st1 = np.zeros(over.size, np.int64)
            K.clip_cells_grid(over, sx, sy, grid, (hx, hy), tol_d, tol_flag, m, cap,
                              (nv1, lab1, flag1, st1))
            done = st1 == K.STATUS_OK
            for r in np.flatnonzero(done):
                extra[int(over[r])] = (lab1[r, :nv1[r]].copy(), flag1[r, :nv1[r]].copy())
            over = over[~done]
        return _to_csr(n, nv, lab, flag, status, extra)

    tree = cKDTree(pts)
    kk = min(k0, n - 1)
    if kk > 0:
        _, idx = tree.query(pts, k=kk + 1, workers=query_workers(n))
        idx = idx[:, 1:]
    else:
        idx = np.zeros((n, 0), np.int64)
    cells = np.arange(n, dtype=np.int64)
    nbr_ptr, nbr_idx = _neighbour_csr(idx)
    nv, lab, flag, status, _ = _run_kernel(cells, pts, nbr_ptr, nbr_idx, hull, n, tol_d,
                                           tol_flag, True, _MAXOUT)
    # Second pass, more neighbours, for cells the security radius did not certify.
    redo = np.flatnonzero(status != K.STATUS_OK)
    extra = {}
    if redo.size:
        k1 = min(max(4 * k0, 64), n - 1)
        _, idx1 = tree.query(pts[redo], k=k1 + 1, workers=query_workers(redo.size))
        idx1 = np.ascontiguousarray(idx1[:, 1:])
        p1, i1 = _neighbour_csr(idx1)
        nv1, lab1, flag1, st1, _ = _run_kernel(redo, pts, p1, i1, hull, n, tol_d, tol_flag,
                                               True, _MAXOUT)
        ok = st1 == K.STATUS_OK
        nv[redo[ok]] = nv1[ok]
        lab[redo[ok]] = lab1[ok]
        flag[redo[ok]] = flag1[ok]
        status[redo[ok]] = K.STATUS_OK
        left = ~ok
        if left.any():
            extra = _vertex_certify(redo[left], idx1[left], pts, tree, hull, n, tol_d,
                                    tol_flag)
    return _to_csr(n, nv, lab, flag, status, extra)


def _to_csr(n, nv, lab, flag, status, extra):
    """Per-cell fixed-width kernel output (plus ragged replacements) to CSR."""
    from . import _kernels as K

    okc = status == K.STATUS_OK
    counts = np.where(okc, nv, 0)
    for c, (lc, _) in extra.items():
        counts[c] = lc.size
    ptr = np.concatenate([[0], np.cumsum(counts)])
    mask = np.arange(lab.shape[1])[None, :] < np.where(okc, nv, 0)[:, None]
    labels = np.empty(ptr[-1], np.int64)
    flags = np.empty(ptr[-1], np.bool_)
    sel = okc[np.repeat(np.arange(n), counts)]
    labels[sel] = lab[mask]
    flags[sel] = flag[mask]
    for c, (lc, fc) in extra.items():
        labels[ptr[c]:ptr[c + 1]] = lc
        flags[ptr[c]:ptr[c + 1]] = fc
    return ptr, labels, flags


def _cell_keys(cells_of_vertex, labels, ptr, rows=None):
    """Sorted (site, incoming edge label, outgoing edge label) triple of vertices ``rows``
    (default: all)."""
    prev = np.arange(labels.size) - 1
    starts = ptr[:-1][np.diff(ptr) > 0]
    ends = ptr[1:][np.diff(ptr) > 0] - 1
    prev[starts] = ends
    if rows is None:
        rows = np.arange(labels.size)
    keys = np.column_stack([cells_of_vertex[rows], labels[prev[rows]], labels[rows]])
    keys.sort(axis=1)
    return keys


def _by_distance(pts, c, candidates):
    """The distinct ``candidates`` in order of distance from site ``c``, ties by index."""
    js = np.unique(np.asarray(candidates, dtype=np.int64))
    d2 = np.sum((pts[js] - pts[c]) ** 2, axis=1)
    return js[np.lexsort((js, d2))]


def _vertex_certify(cells, idx, pts, tree, hull, n, tol_d, tol_flag):
    """Finish cells by the vertex certificate; returns {cell: (labels, flags)}."""
    lists = {int(c): list(idx[r]) for r, c in enumerate(cells)}
    done = {}
    todo = np.asarray(cells, dtype=np.int64)
    kq = min(4, n)
    for _ in range(n + 1):
        if todo.size == 0:
            break
        nbr = [_by_distance(pts, int(c), lists[int(c)]) for c in todo]
        ptr = np.concatenate([[0], np.cumsum([a.size for a in nbr])]).astype(np.int64)
        flat = np.concatenate(nbr) if nbr else np.zeros(0, np.int64)
        maxout = hull.num + int(max(a.size for a in nbr)) + 4
        nv, lab, flag, _, _ = _run_kernel(todo, pts, ptr, flat, hull, n, tol_d, tol_flag,
                                          False, maxout)
        vptr = np.concatenate([[0], np.cumsum(nv)])
        mask = np.arange(maxout)[None, :] < nv[:, None]
        labels = lab[mask]
        flags = flag[mask]
        owner = np.repeat(todo, nv)
        keys = _cell_keys(owner, labels, vptr)
        xy = _vertex_coords(keys, pts, hull, n)
        rv = np.hypot(*(xy - pts[owner]).T)
        dist, near = tree.query(xy, k=kq, workers=query_workers(len(xy)))
        dist = dist.reshape(len(xy), kq)
        near = near.reshape(len(xy), kq)
        other = (near != owner[:, None])
        viol = other & (dist < rv[:, None] - tol_flag)
        # ties widened where the vertex is ill-conditioned, as in the kernels
        tol_v = tol_flag / np.maximum(_vertex_sine(keys, pts, hull, n), 1e-4)
        tie = other & (np.abs(dist - rv[:, None]) <= tol_v[:, None]) & \
            (near != keys[:, [0]]) & (near != keys[:, [1]]) & (near != keys[:, [2]])
        flags = flags | tie.any(axis=1) | (dist[:, -1] <= rv + tol_flag)
        nxt = []
        for r, c in enumerate(todo):
            a, b = vptr[r], vptr[r + 1]
            v = viol[a:b]
            if v.any():
                lists[int(c)].extend(int(j) for j in np.unique(near[a:b][v]))
                nxt.append(c)
            else:
                done[int(c)] = (labels[a:b].copy(), flags[a:b].copy())
        todo = np.asarray(nxt, dtype=np.int64)
    if todo.size:
        raise InternalError("vertex certification did not converge")
    return done


def clipped_pebi_2d(sites: ArrayLike, boundary, *, duplicate_tol: float = 1e-9,
                    snap_tol: float = 1e-12, neighbors: int = 16,
                    convex_corners: bool = False) -> Grid:
    """Voronoi (PEBI) grid of ``sites`` clipped to a polygonal ``boundary``.

    Parameters
    ----------
    sites : (n, 2) array_like of float [m]
        Generating points, in any coordinates (map coordinates need no rescaling).
    boundary : (k, 2) array_like of float [m], or shapely.Polygon
        Simple polygon, convex or not, either orientation, closed or open ring; a shapely
        Polygon may have holes.
    duplicate_tol : float, default 1e-9
        Sites closer than ``duplicate_tol · L`` (``L`` the diagonal of the boundary's
        bounding box) are duplicates: the one listed first is kept, the others generate no
        cell (:attr:`Grid.site_index` tells which site made each cell).
    snap_tol : float, default 1e-12
        Vertices within ``snap_tol · L`` of each other where sites are (nearly) cocircular,
        or where the boundary passes (nearly) through a Voronoi vertex, are merged into one
        node; faces shorter than that vanish.  The distance never goes below 16 units in
        the last place of the largest boundary coordinate, since shorter faces cannot be
        represented in map coordinates.  A Cartesian lattice therefore gives square
        cells with four faces.
    neighbors : int, default 16
        Nearest sites tried first for each cell (a tuning knob: results do not depend on it).
    convex_corners : bool, default False
        Add sites around every reflex corner of the boundary so that the cells there are
        convex (:func:`pebigrid.sites.corner_sites.reflex_corner_sites`; on a circle of
        0.45 times the distance from the corner to the nearest site, so no site is
        displaced).  They follow the given sites in ``site_index``;
        ``G.info["num_corner_sites"]`` counts them.

    Returns
    -------
    Grid
        One cell per kept site, in the order of the input; ``kind="clippedPebi2D"``.

        * Sites outside the boundary (farther than ``snap_tol · L``) are dropped.
        * Where a non-convex boundary cuts a Voronoi cell into several pieces, each piece
          becomes a cell of its own with the same generating site, so every face stays on
          the perpendicular bisector of the two sites it separates (``Grid.site_index``
          repeats; :func:`pebigrid.quality` counts them as split cells).
        * ``boundary_segment`` labels each boundary face with the boundary edge it lies
          on (see :mod:`pebigrid.geometry.polygons` for the numbering).
        * ``Grid.info`` records the tolerances, dropped and merged sites.

    Raises
    ------
    InvalidGeometryError
        Malformed boundary (fewer than 3 vertices, self-intersecting, NaN/inf), malformed
        sites, or no site inside the boundary.

    See Also
    --------
    MRST ``clippedPebi2D``; unlike it, no rounding to an absolute 1e-6, and exact shared
    topology at any scale and offset.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> g = clipped_pebi_2d(rng.random((50, 2)), [[0, 0], [1, 0], [1, 1], [0, 1]])
    >>> g.num_cells, bool(np.isclose(g.geometry.cell_volumes.sum(), 1.0))
    (50, True)
    """
    from .._threads import serial_below

    extra = 0
    if convex_corners:
        sites, extra = _with_corner_sites(sites, boundary)
    with serial_below(len(sites) if hasattr(sites, "__len__") else 0):
        g = _clipped_pebi_2d(sites, boundary, duplicate_tol=duplicate_tol,
                             snap_tol=snap_tol, neighbors=neighbors)
    if convex_corners:
        g = dataclasses.replace(g, _info=dict(g.info, num_corner_sites=extra))
    return g


def _with_corner_sites(sites, boundary):
    """The sites and, after them, sites around the reflex corners of the boundary at
    0.45 of each corner's distance to its nearest site; ``(sites, number added)``."""
    from scipy.spatial import cKDTree

    from ..sites.corner_sites import reflex_corner_sites

    bnd = as_boundary(boundary)
    xy = as_points(sites)
    inside = xy[shapely.intersects_xy(bnd.polygon, xy[:, 0], xy[:, 1])]
    if len(inside) == 0:
        return xy, 0
    tree = cKDTree(inside)
    corners = reflex_corner_sites(bnd, lambda p: tree.query(p)[0], avoid=inside,
                                  radius_factor=0.45)
    return np.vstack([xy, corners.sites]), len(corners.sites)


def _inside(bnd, xy, tol_flag):
    """1. Which sites lie inside the domain (on the boundary, within ``tol_flag``,
    counts as inside); none is an error."""
    inside = shapely.intersects_xy(bnd.polygon, xy[:, 0], xy[:, 1])
    if not inside.all():
        out = np.flatnonzero(~inside)
        dist = shapely.distance(bnd.polygon, shapely.points(xy[out]))
        inside[out[dist <= tol_flag]] = True
    if not inside.any():
        raise InvalidGeometryError(
            f"none of the {len(xy)} sites lies inside the boundary polygon "
            f"(bounding box {bnd.bounds})")
    return inside


def _first_of_duplicates(pts, kept, buckets, r):
    """2. Near-duplicates (closer than ``r``): the rows to keep, the first (lowest input
    index ``kept``) of every cluster; None when no two sites are that close."""
    if r < buckets.bs and not buckets.clustered:
        from . import _kernels as K

        pairs = K.close_pairs(buckets.sx, buckets.sy, *buckets.args(), r)
    else:
        pairs = cKDTree(pts).query_pairs(r, output_type="ndarray")
    if not pairs.size:
        return None
    # name clusters by their lowest input index
    comp = lowest_in_component(len(pts), pairs[:, 0], pairs[:, 1])
    low = np.full(len(pts), np.iinfo(np.int64).max)
    np.minimum.at(low, comp, kept)
    return np.flatnonzero(kept == low[comp])


def _representatives(num_points, pa, pb, point_prio):
    """6. Merged vertices (union-find over the pairs ``pa``-``pb``): the point standing for
    each, chosen by priority (exact boundary vertex > Voronoi vertex > computed
    crossing), then lowest id."""
    rep = np.arange(num_points)
    if pa.size:
        prio = np.concatenate(point_prio)
        comp = lowest_in_component(num_points, pa, pb)
        members = np.flatnonzero(comp != np.arange(num_points))
        grouped = np.unique(np.concatenate([members, comp[members]]))
        order = grouped[np.lexsort((grouped, -prio[grouped], comp[grouped]))]
        cs = comp[order]
        cstart = np.flatnonzero(np.r_[True, cs[1:] != cs[:-1]])
        best = order[cstart]
        rep[order] = np.repeat(best, np.diff(np.r_[cstart, order.size]))
    return rep


def _clipped_pebi_2d(sites, boundary, *, duplicate_tol, snap_tol, neighbors):
    bnd = as_boundary(boundary)
    xy = as_points(sites)
    for name, val in (("duplicate_tol", duplicate_tol), ("snap_tol", snap_tol)):
        if not (np.isfinite(val) and 0 <= val < 1e-3):
            raise OptionError(f"{name} must lie in [0, 1e-3), got {val!r}")
    if int(neighbors) < 1:
        raise OptionError(f"neighbors must be >= 1, got {neighbors!r}")
    L = bnd.diameter
    x0, y0, x1, y1 = bnd.bounds
    c0 = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
    # Faces shorter than a few units in the last place of the coordinates cannot be
    # represented in the output (map coordinates): the snap distance never goes below that.
    ulp_floor = 16.0 * np.finfo(float).eps * float(np.abs(bnd.seg_start).max())
    tol = max(snap_tol * L, ulp_floor) if snap_tol > 0 else 0.0
    # Clipping tolerance: far below the snap tolerance, far above round-off.
    tol_d = min(1e-13 * L, 0.01 * tol) if tol > 0 else 1e-14 * L
    tol_flag = max(tol, 1e-13 * L)

    inside = _inside(bnd, xy, tol_flag)
    kept = np.flatnonzero(inside)
    pts = xy[kept] - c0
    hull = Hull(bnd, c0)
    # Work in bucket order (spatially coherent memory access); cells are put back in the
    # order of the input at the end.
    buckets = Buckets(pts, hull)
    kept, pts = kept[buckets.order], pts[buckets.order]
    buckets = Buckets(pts, hull)
    num_duplicates = 0
    if duplicate_tol > 0 and pts.shape[0] > 1:
        first = _first_of_duplicates(pts, kept, buckets, duplicate_tol * L)
        if first is not None:
            num_duplicates = len(pts) - first.size
            kept, pts = kept[first], pts[first]
            buckets = Buckets(pts, hull)
    n = len(pts)

    # 3. Clip every cell exactly (certified).
    ptr, labels, flags = _clip_all(pts, buckets, hull, n, tol_d, tol_flag, int(neighbors))
    owner = np.repeat(np.arange(n), np.diff(ptr))

    # 4. Name every vertex by its triple and compute it once.
    from . import _kernels as K

    ref = K.vertex_owner(ptr, labels, owner, n)
    owned = ref == np.arange(ref.size)
    vid = np.cumsum(owned) - 1
    vid = vid[ref]
    del ref
    own_rows = np.flatnonzero(owned)
    del owned
    own_keys = _cell_keys(owner, labels, ptr, own_rows)
    vid, own_keys = _unify_orphans(vid, own_keys, owner[own_rows])
    vxy = _vertex_coords(own_keys, pts, hull, n)
    num_v = len(own_keys)
    del own_rows, owner

    def keys_of(v):
        return own_keys[v]
    vflag = np.zeros(num_v, bool)
    vflag[vid[flags]] = True
    # a vertex of three sites on the hull (a cell touching the boundary at one point) is
    # the same point as the neighbouring cells' vertex named by two of them and the hull
    # edge: flagged, so that the two are merged
    vflag[_site_vertices_on_hull(own_keys, vxy, pts, hull, n, tol_flag)] = True

    pair_a = [np.zeros(0, np.int64)]
    pair_b = [np.zeros(0, np.int64)]
    fl = np.flatnonzero(vflag)
    if fl.size > 1 and tol > 0:
        # merge radius of each flagged vertex: tol over the sine of the smallest angle
        # at which its lines meet (ill-conditioned vertices move far for tiny changes)
        rad = tol / np.maximum(_vertex_sine(keys_of(fl), pts, hull, n), 1e-4)
        pr = cKDTree(vxy[fl]).query_pairs(float(rad.max()), output_type="ndarray")
        if pr.size:
            d = np.linalg.norm(vxy[fl[pr[:, 0]]] - vxy[fl[pr[:, 1]]], axis=1)
            pr = pr[d <= np.maximum(rad[pr[:, 0]], rad[pr[:, 1]])]
        pair_a.append(fl[pr[:, 0]])
        pair_b.append(fl[pr[:, 1]])

    # Half-edges of every cell: vertex k -> k+1 with label labels[k].
    nxt = _next_in_rows(ptr)
    he_a = vid
    he_b = vid[nxt]
    del nxt
    he_lab = labels.copy()
    is_hull = he_lab >= n
    lid_label = np.iinfo(np.int64).min
    seg_of_hull = hull.segment[he_lab[is_hull] - n]
    he_lab[is_hull] = np.where(seg_of_hull >= 0, -(seg_of_hull + 1), lid_label)

    # 5. Non-convex domains: intersect the cells near off-hull boundary edges with it.
    on_hull = np.zeros(bnd.num_segments, bool)
    on_hull[hull.segment[hull.segment >= 0]] = True
    off = np.flatnonzero(~on_hull)
    point_xy = [vxy]
    point_prio = [np.ones(num_v, np.int8)]
    pieces = None
    touch = np.zeros(n, bool)
    if off.size:
        from . import _kernels as K

        seg0 = bnd.seg_start - c0
        seg1 = bnd.seg_end - c0
        touch = K.cells_touching_segments(ptr, vid, np.ascontiguousarray(vxy[:, 0]),
                                          np.ascontiguousarray(vxy[:, 1]),
                                          seg0[off, 0].copy(), seg0[off, 1].copy(),
                                          seg1[off, 0].copy(), seg1[off, 1].copy(),
                                          10.0 * tol_flag)
        cand = np.flatnonzero(touch)
        pieces = _clip_to_domain(cand, ptr, labels, vid, vxy, seg0, seg1, bnd, c0, n,
                                 tol_flag)
        point_xy += pieces["points"]
        point_prio += pieces["priority"]
        pair_a.append(pieces["pairs"][:, 0])
        pair_b.append(pieces["pairs"][:, 1])
    if np.any(he_lab[np.repeat(~touch, np.diff(ptr))] == lid_label):
        raise InternalError("a cell reaches a hull lid but was not clipped")

    del labels, flags, vid
    all_xy = np.vstack(point_xy) if len(point_xy) > 1 else vxy
    rep = _representatives(len(all_xy), np.concatenate(pair_a), np.concatenate(pair_b),
                           point_prio)

    # 7. Every piece is a grid cell; order cells by site, then piece.
    if pieces is None:
        piece_site = np.zeros(0, np.int64)
        piece_ptr = np.zeros(1, np.int64)
        p_a = p_b = p_lab = np.zeros(0, np.int64)
    else:
        piece_site = pieces["piece_site"]
        piece_ptr = np.concatenate([[0], np.cumsum(np.bincount(pieces["he_piece"],
                                                               minlength=piece_site.size))])
        p_a, p_b, p_lab = pieces["he_a"], pieces["he_b"], pieces["he_label"]
    cell_ptr, g_site, ga, gb, glab, gsite = K.splice_pieces(
        ptr, he_a, he_b, he_lab, touch, piece_site, piece_ptr, p_a, p_b, p_lab, rep)
    del he_a, he_b, he_lab, pieces, rep
    g_cell = np.repeat(np.arange(g_site.size), np.diff(cell_ptr))
    info = dict(snap_tol=snap_tol, duplicate_tol=duplicate_tol, length_scale=L,
                num_sites_input=len(xy), num_sites_outside=int(len(xy) - inside.sum()),
                num_duplicate_sites=int(num_duplicates),
                num_split_cells=_num_shared(g_site))
    return _assemble(g_cell, ga, gb, glab, gsite, g_site, all_xy, c0, xy, kept, info)


def _num_shared(g_site: np.ndarray) -> int:
    """Number of cells whose site generates other cells too (pieces of a cut cell)."""
    cnt = np.bincount(g_site)
    return int(cnt[cnt > 1].sum())


def _assemble(g_cell, ga, gb, glab, gsite, g_site, node_xy_by_id, c0, xy_user, kept, info):
    """Match half-edges (grouped by grid cell, in traversal order) into faces; build Grid.

    ``glab`` is the neighbouring site of an interior half-edge or ``-(b + 1)`` for
    boundary segment ``b``; ``gsite`` the site of the half-edge's cell, ``g_site`` the site
    of every grid cell.
    """
    from . import _kernels as K

    keep = ga != gb
    if not keep.all():
        g_cell, ga, gb, glab, gsite = g_cell[keep], ga[keep], gb[keep], glab[keep], gsite[keep]
    if np.any(glab == np.iinfo(np.int64).min):
        raise InternalError("a piece edge lies neither on a cell edge nor the boundary")
    num_cells = g_site.size
    counts = np.bincount(g_cell, minlength=num_cells)
    cell_ptr = np.concatenate([[0], np.cumsum(counts)])
    site_order = np.argsort(g_site, kind="stable")
    site_ptr = np.concatenate([[0], np.cumsum(np.bincount(g_site, minlength=len(kept)))])
    twin = K.match_twins(cell_ptr, gsite, glab, ga, gb, site_ptr, site_order)
    if np.any(twin == -2):
        h = int(np.flatnonzero(twin == -2)[0])
        raise InternalError(
            f"unmatched interior face between sites {kept[gsite[h]]} and {kept[glab[h]]}; "
            "please report this input")
    he = np.arange(twin.size)
    rep_mask = (twin < 0) | (twin > he)
    face_of_he = np.empty(twin.size, np.int64)
    face_of_he[rep_mask] = np.arange(int(rep_mask.sum()))
    inner = twin >= 0
    face_of_he[inner & ~rep_mask] = face_of_he[twin[inner & ~rep_mask]]
    reps = he[rep_mask]
    nf = reps.size
    neighbors = np.empty((nf, 2), np.int64)
    neighbors[:, 0] = g_cell[reps]
    t = twin[reps]
    neighbors[:, 1] = np.where(t >= 0, g_cell[np.maximum(t, 0)], -1)
    bseg = np.where(t >= 0, -1, -glab[reps] - 1)
    used = np.zeros(len(node_xy_by_id), bool)
    used[ga[reps]] = True
    used[gb[reps]] = True
    new_node = np.cumsum(used) - 1
    nodes = node_xy_by_id[used] + c0
    fnodes = np.empty((nf, 2), np.int64)
    fnodes[:, 0] = new_node[ga[reps]]
    fnodes[:, 1] = new_node[gb[reps]]
    # Cells in the order of the input sites (pieces of one site stay in piece order).
    site_index = kept[g_site]
    cell_order = np.argsort(site_index, kind="stable")
    new_cell = np.empty(num_cells, np.int64)
    new_cell[cell_order] = np.arange(num_cells)
    cf_ptr = np.concatenate([[0], np.cumsum(counts[cell_order])])
    cf_idx = K.permute_rows(cell_ptr, face_of_he, cell_order, cf_ptr)
    K.renumber(neighbors, new_cell)
    site_index = site_index[cell_order]
    sites = xy_user[site_index]
    fn_ptr = np.arange(nf + 1, dtype=np.int64) * 2
    fn_idx = fnodes.ravel()
    read_only(nodes, neighbors, cf_idx, cf_ptr, site_index, sites, fn_ptr, fn_idx, bseg)
    return Grid(nodes=nodes, face_nodes=Csr(fn_ptr, fn_idx), cell_faces=Csr(cf_ptr, cf_idx),
                neighbors=neighbors, sites=sites, boundary_segment=bseg,
                site_index=site_index, kind="clippedPebi2D", _info=info)


def _clip_to_domain(cand, ptr, labels, vid, vxy, seg0, seg1, bnd, c0, n, tol):
    """Intersect the candidate cells with the domain (GEOS) and label the pieces' edges.

    Point ids continue after the ``len(vxy)`` Voronoi vertices: first the boundary
    vertices, then every coordinate of every piece ring.  Returns a dict with the new
    ``points`` and their merge ``priority``, merge ``pairs`` (ids within ``tol``), the site
    of every piece (``piece_site``) and the half-edges of the pieces in traversal order
    (``he_piece``, ``he_a``, ``he_b``, ``he_label``: a neighbouring site, or ``-(b + 1)``
    for boundary segment ``b``).
    """
    from . import _kernels as K

    num_v = len(vxy)
    dom = shapely.transform(bnd.polygon, lambda p: p - c0)
    shapely.prepare(dom)
    counts = np.diff(ptr)[cand]
    rows = _rows_of(ptr, cand)
    polys = shapely.polygons(shapely.linearrings(vxy[vid[rows]], indices=np.repeat(
        np.arange(cand.size), counts)))
    inter = shapely.intersection(polys, dom)
    parts, part_src = shapely.get_parts(inter, return_index=True)
    keep = (shapely.get_type_id(parts) == 3) & (shapely.area(parts) > tol * tol)
    parts, part_src = parts[keep], part_src[keep]
    # Canonical order, independent of how GEOS happens to start rings and list parts (so
    # the same grid in map coordinates is numbered the same): pieces of a cell by their
    # lowest-leftmost vertex, each ring starting there.
    if parts.size:
        ext = shapely.get_coordinates(shapely.get_exterior_ring(parts), return_index=True)
        first = _lexmin_per_row(ext[0], ext[1], parts.size)
        order = np.lexsort((first[:, 1], first[:, 0], part_src))
        parts, part_src = parts[order], part_src[order]
    rings, ring_part = shapely.get_rings(parts, return_index=True)
    coords, ring_of = shapely.get_coordinates(rings, return_index=True)
    last = np.r_[ring_of[1:] != ring_of[:-1], True]  # each ring's closing vertex
    coords, ring_of = coords[~last], ring_of[~last]
    rptr = np.concatenate([[0], np.cumsum(np.bincount(ring_of, minlength=len(rings)))])
    # Orientation: exterior rings counter-clockwise, holes clockwise.
    nxt = _next_in_rows(rptr)
    x, y = coords[:, 0], coords[:, 1]
    a2 = np.bincount(ring_of, weights=x * y[nxt] - x[nxt] * y, minlength=len(rings))
    is_ext = np.r_[True, ring_part[1:] != ring_part[:-1]]
    idx = np.arange(len(coords))
    for r in np.flatnonzero(np.where(is_ext, a2 < 0, a2 > 0)):
        idx[rptr[r]:rptr[r + 1]] = idx[rptr[r]:rptr[r + 1]][::-1]
    coords = coords[idx]
    lo = _lexmin_index(coords, ring_of, len(rings))
    length = np.diff(rptr)[ring_of]
    start = rptr[:-1][ring_of]
    coords = coords[start + (np.arange(len(coords)) - start + lo[ring_of] - start) % length]
    piece_of_pt = ring_part[ring_of]
    cell_of_pt = cand[part_src[piece_of_pt]]
    erow = _rows_of(ptr, cell_of_pt)
    eptr = np.concatenate([[0], np.cumsum(np.diff(ptr)[cell_of_pt])])
    exy = vxy[vid[erow]]
    lab = K.label_piece_edges(coords[:, 0].copy(), coords[:, 1].copy(),
                              coords[nxt, 0].copy(), coords[nxt, 1].copy(), eptr,
                              exy[:, 0].copy(), exy[:, 1].copy(), labels[erow].copy(),
                              seg0[:, 0].copy(), seg0[:, 1].copy(), seg1[:, 0].copy(),
                              seg1[:, 1].copy(), 2.0 * tol)
    if np.any(lab >= n):
        raise InternalError("a piece of a cell has an edge on a hull lid")
    bid = num_v + np.arange(len(seg0))
    pid = num_v + len(seg0) + np.arange(len(coords))
    cv = np.unique(vid[rows])
    allp = np.vstack([vxy[cv], seg0, coords])
    ids = np.concatenate([cv, bid, pid])
    pr = cKDTree(allp).query_pairs(tol, output_type="ndarray")
    return dict(points=[seg0, coords],
                priority=[np.full(len(seg0), 2, np.int8), np.zeros(len(coords), np.int8)],
                pairs=ids[pr].reshape(-1, 2),
                piece_site=cand[part_src],
                he_piece=piece_of_pt, he_a=pid, he_b=pid[nxt], he_label=lab)


def _lexmin_index(xy: np.ndarray, row: np.ndarray, num_rows: int) -> np.ndarray:
    """Index of the lowest-leftmost (smallest x, then y) point of every row."""
    order = np.lexsort((xy[:, 1], xy[:, 0], row))
    first = np.r_[True, row[order][1:] != row[order][:-1]]
    out = np.full(num_rows, -1, np.int64)
    out[row[order][first]] = order[first]
    return out


def _lexmin_per_row(xy: np.ndarray, row: np.ndarray, num_rows: int) -> np.ndarray:
    """The lowest-leftmost point of every row."""
    return xy[_lexmin_index(xy, row, num_rows)]


def _rows_of(ptr: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Entry indices of the CSR rows ``rows``, concatenated (vectorised)."""
    counts = np.diff(ptr)[rows]
    starts = np.repeat(ptr[rows], counts)
    within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return starts + within


def _next_in_rows(ptr: np.ndarray) -> np.ndarray:
    """Index of the next entry in the same row, cyclically."""
    nxt = np.arange(ptr[-1]) + 1
    nonempty = np.diff(ptr) > 0
    nxt[ptr[1:][nonempty] - 1] = ptr[:-1][nonempty]
    return nxt
