"""Numba kernels of the clipped 2D Voronoi pipeline (one loop per cell, compiled once).

Each cell starts as the convex hull of the domain, in coordinates relative to its own site,
and is clipped by the perpendicular bisectors of its neighbours in order of distance.  A
polygon is stored as vertices ``(x[k], y[k])`` and edge labels ``lab[k]`` for the edge
from vertex ``k`` to ``k + 1``: a label ``j < n`` is the neighbouring site, ``n + h`` the
hull edge ``h``.  Vertex ``k`` therefore lies where edges ``lab[k - 1]`` and ``lab[k]``
meet, which names it globally by the sorted triple ``(i, lab[k - 1], lab[k])``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .._threads import parallel_pays

STATUS_OK = 0
STATUS_UNCERTIFIED = 1
STATUS_OVERFLOW = 2

#: rows per task of the parallel kernels
_CHUNK = 256


@njit(cache=True)
def _clip_one(i, sx, sy, nbr, hull_x, hull_y, n_sites, tol_d, tol_flag, certify, X, Y, Lb):
    """Clip the cell of site ``i`` by the sites ``nbr`` (sorted by distance).

    Returns ``(nv, status, r2, cur)``: the polygon is row ``cur`` of the double buffer.
    """
    nh = hull_x.size
    xi = sx[i]
    yi = sy[i]
    nv = nh
    for k in range(nh):
        X[0, k] = hull_x[k] - xi
        Y[0, k] = hull_y[k] - yi
        Lb[0, k] = n_sites + k
    cur = np.int64(0)  # not a literal: one compiled signature for every caller
    r2 = 0.0
    for k in range(nv):
        r2 = max(r2, X[0, k] * X[0, k] + Y[0, k] * Y[0, k])
    status = STATUS_UNCERTIFIED
    if certify and nbr.size >= n_sites - 1:
        status = STATUS_OK  # every other site is in the list: exact by construction
    for jj in range(nbr.size):
        j = nbr[jj]
        if j == i:
            continue
        dx = sx[j] - xi
        dy = sy[j] - yi
        d2 = dx * dx + dy * dy
        # Security radius: no site farther than 2R can cut the cell.
        if certify and d2 > 4.0 * r2 + 4.0 * tol_flag * (np.sqrt(r2) + tol_flag):
            status = STATUS_OK
            break
        m = clip_cell_2d(X, Y, Lb, cur, nv, dx, dy, j, tol_d)
        if m > 0:
            nv = m
            cur = 1 - cur
            r2 = 0.0
            for k in range(nv):
                r2 = max(r2, X[cur, k] * X[cur, k] + Y[cur, k] * Y[cur, k])
    return nv, status, r2, cur


@njit(cache=True)
def clip_cells_rows(lo, hi, cells, sx, sy, nbr_ptr, nbr_idx, hull_x, hull_y, n_sites, tol_d, tol_flag,
               certify, maxout, out_nv, out_lab, out_flag, out_status, out_r2):
    """Clip the cells ``cells``; neighbours of ``cells[c]`` are
    ``nbr_idx[nbr_ptr[c]:nbr_ptr[c+1]]`` sorted by distance.

    Writes, per entry ``c`` of ``cells``: the vertex count, up to ``maxout`` edge labels and
    degeneracy flags (a vertex is flagged when a site other than its three defining ones is
    equidistant to within ``tol_flag`` over the sine of the smallest angle between the
    vertex's lines, ``_triple_sine``, or when it lies within ``tol_flag`` of a hull
    corner), the status (``STATUS_*``) and the squared radius of the cell about its site.
    Rows ``lo:hi`` of ``cells`` only (the serial kernel; :func:`clip_cells` picks it or
    the parallel one).
    """
    nh = hull_x.size
    cap = nh + nbr_idx.size // max(cells.size, 1) + 64
    for c in range(lo, hi):
        i = cells[c]
        nbr = nbr_idx[nbr_ptr[c]:nbr_ptr[c + 1]]
        size = max(cap, nh + nbr.size + 4)
        X = np.empty((2, size))
        Y = np.empty((2, size))
        Lb = np.empty((2, size), np.int64)
        nv, status, r2, cur = _clip_one(i, sx, sy, nbr, hull_x, hull_y, n_sites, tol_d,
                                        tol_flag, certify, X, Y, Lb)
        px = X[cur]
        py = Y[cur]
        lab = Lb[cur]
        out_nv[c] = nv
        out_r2[c] = r2
        if nv > maxout:
            out_status[c] = STATUS_OVERFLOW
            continue
        out_status[c] = status
        xi = sx[i]
        yi = sy[i]
        for k in range(nv):
            a = lab[k - 1] if k > 0 else lab[nv - 1]
            b = lab[k]
            out_lab[c, k] = b
            vx = px[k]
            vy = py[k]
            rv = np.sqrt(vx * vx + vy * vy)
            flag = False
            # widened where the vertex is ill-conditioned (as in ``_grid_cell``)
            tol_v = tol_flag / max(_triple_sine(a, b, n_sites, sx, sy, xi, yi, hull_x,
                                                hull_y), 1e-4)
            for jj in range(nbr.size):
                j = nbr[jj]
                if j == i or j == a or j == b:
                    continue
                ex = vx - (sx[j] - xi)
                ey = vy - (sy[j] - yi)
                if abs(np.sqrt(ex * ex + ey * ey) - rv) <= tol_v:
                    flag = True
                    break
            if not flag and (a >= n_sites) != (b >= n_sites):
                h = (a if a >= n_sites else b) - n_sites
                for hv in (h, h + 1 if h + 1 < nh else 0):
                    ex = vx - (hull_x[hv] - xi)
                    ey = vy - (hull_y[hv] - yi)
                    if ex * ex + ey * ey <= tol_flag * tol_flag:
                        flag = True
            out_flag[c, k] = flag
    return 0


@njit(cache=True, parallel=True)
def _clip_cells_parallel(cells, sx, sy, nbr_ptr, nbr_idx, hull_x, hull_y, n_sites, tol_d,
                         tol_flag, certify, maxout, out_nv, out_lab, out_flag, out_status,
                         out_r2):
    nchunk = (cells.size + _CHUNK - 1) // _CHUNK
    for ch in prange(nchunk):
        clip_cells_rows(ch * _CHUNK, min((ch + 1) * _CHUNK, cells.size), cells, sx, sy,
                        nbr_ptr, nbr_idx, hull_x, hull_y, n_sites, tol_d, tol_flag, certify,
                        maxout, out_nv, out_lab, out_flag, out_status, out_r2)
    return 0


def clip_cells(cells, *args):
    """:func:`clip_cells_rows` of every row, on all threads where the work pays for
    them (the parallel kernel is compiled only then)."""
    if parallel_pays(cells.size):
        return _clip_cells_parallel(cells, *args)
    return clip_cells_rows(0, cells.size, cells, *args)


@njit(cache=True)
def cells_touching_segments(vptr, vid, px, py, seg_x0, seg_y0, seg_x1, seg_y1, tol):
    """For convex cells (vertices ``p*[vid[vptr[c]:vptr[c+1]]]``, counter-clockwise),
    whether each comes within ``tol`` of any of the segments ``(x0, y0)-(x1, y1)``.

    Conservative: a cell separated from a segment by less than ``tol`` counts as touching.
    """
    ncell = vptr.size - 1
    nseg = seg_x0.size
    out = np.zeros(ncell, np.bool_)
    sxmin = np.minimum(seg_x0, seg_x1) - tol
    sxmax = np.maximum(seg_x0, seg_x1) + tol
    symin = np.minimum(seg_y0, seg_y1) - tol
    symax = np.maximum(seg_y0, seg_y1) + tol
    for c in range(ncell):
        a = vptr[c]
        b = vptr[c + 1]
        m = b - a
        vx = np.empty(m)
        vy = np.empty(m)
        for k in range(m):
            vx[k] = px[vid[a + k]]
            vy[k] = py[vid[a + k]]
        a = 0
        b = m
        if m == 0:
            continue
        xmin = vx.min()
        xmax = vx.max()
        ymin = vy.min()
        ymax = vy.max()
        for s in range(nseg):
            if sxmin[s] > xmax or sxmax[s] < xmin or symin[s] > ymax or symax[s] < ymin:
                continue
            separated = False
            # Separating axis: each cell edge normal, then the segment normal.
            for k in range(a, b):
                k1 = k + 1 if k + 1 < b else a
                ex = vx[k1] - vx[k]
                ey = vy[k1] - vy[k]
                el = np.sqrt(ex * ex + ey * ey)
                if el == 0.0:
                    continue
                # outward normal of a counter-clockwise polygon: (ey, -ex)
                d0 = ((seg_x0[s] - vx[k]) * ey - (seg_y0[s] - vy[k]) * ex) / el
                d1 = ((seg_x1[s] - vx[k]) * ey - (seg_y1[s] - vy[k]) * ex) / el
                if d0 > tol and d1 > tol:
                    separated = True
                    break
            if not separated:
                ux = seg_x1[s] - seg_x0[s]
                uy = seg_y1[s] - seg_y0[s]
                ul = np.sqrt(ux * ux + uy * uy)
                if ul > 0.0:
                    lo = np.inf
                    hi = -np.inf
                    for k in range(a, b):
                        d = ((vx[k] - seg_x0[s]) * uy - (vy[k] - seg_y0[s]) * ux) / ul
                        lo = min(lo, d)
                        hi = max(hi, d)
                    if lo > tol or hi < -tol:
                        separated = True
            if not separated:
                out[c] = True
                break
    return out


@njit(cache=True)
def label_piece_edges(ex0, ey0, ex1, ey1, edge_cell_ptr, cvx, cvy, clab,
                      bx0, by0, bx1, by1, tol):
    """Label the edges of the pieces that clipping by a non-convex domain leaves.

    Edge ``e`` runs from ``(ex0, ey0)`` to ``(ex1, ey1)`` and belongs to the cell whose
    convex polygon is ``cv*[edge_cell_ptr[e]:edge_cell_ptr[e + 1]]`` with edge labels
    ``clab``.  An edge lying on a boundary segment ``(bx0, by0)-(bx1, by1)`` (both ends within
    ``tol``) gets ``-(b + 1)``; otherwise the label of the cell edge it lies on; ``-0``
    never occurs, and ``INT64_MIN`` marks an edge that lies on neither (a bug).
    """
    ne = ex0.size
    out = np.empty(ne, np.int64)
    nb = bx0.size
    for e in range(ne):
        best = -1
        for b in range(nb):
            if _dist_seg(ex0[e], ey0[e], bx0[b], by0[b], bx1[b], by1[b]) <= tol and \
                    _dist_seg(ex1[e], ey1[e], bx0[b], by0[b], bx1[b], by1[b]) <= tol:
                best = b
                break
        if best >= 0:
            out[e] = -(best + 1)
            continue
        a = edge_cell_ptr[e]
        z = edge_cell_ptr[e + 1]
        lbl = np.iinfo(np.int64).min
        bestd = np.inf
        for k in range(a, z):
            k1 = k + 1 if k + 1 < z else a
            d = max(_dist_seg(ex0[e], ey0[e], cvx[k], cvy[k], cvx[k1], cvy[k1]),
                    _dist_seg(ex1[e], ey1[e], cvx[k], cvy[k], cvx[k1], cvy[k1]))
            if d < bestd:
                bestd = d
                lbl = clab[k]
        if bestd > 10.0 * tol:
            lbl = np.iinfo(np.int64).min
        out[e] = lbl
    return out


@njit(cache=True)
def _dist_seg(px, py, ax, ay, bx, by):
    ux = bx - ax
    uy = by - ay
    l2 = ux * ux + uy * uy
    t = 0.0
    if l2 > 0.0:
        t = ((px - ax) * ux + (py - ay) * uy) / l2
        t = min(1.0, max(0.0, t))
    dx = px - ax - t * ux
    dy = py - ay - t * uy
    return np.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def bucket_sites(sx, sy, x0, y0, inv_bs, nbx, nby):
    """Counting sort of the sites into a uniform ``nbx`` x ``nby`` grid of buckets.

    Returns ``(ptr, order)``: the sites of bucket ``b = by * nbx + bx`` are
    ``order[ptr[b]:ptr[b + 1]]``, in increasing site index.
    """
    n = sx.size
    nb = nbx * nby
    key = np.empty(n, np.int64)
    cnt = np.zeros(nb + 1, np.int64)
    for i in range(n):
        bx = min(max(int((sx[i] - x0) * inv_bs), 0), nbx - 1)
        by = min(max(int((sy[i] - y0) * inv_bs), 0), nby - 1)
        key[i] = by * nbx + bx
        cnt[key[i] + 1] += 1
    for b in range(nb):
        cnt[b + 1] += cnt[b]
    fill = cnt[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[key[i]]] = i
        fill[key[i]] += 1
    return cnt, order


@njit(cache=True)
def clip_cell_2d(X, Y, Lb, src, nv, dx, dy, j, tol_d):
    """Clip polygon ``X[src], Y[src], Lb[src]`` (first ``nv`` vertices) by the
    half-plane ``x.d <= |d|^2 / 2`` of neighbour ``j``; the result goes to row ``1 - src``.

    Vertices within ``tol_d`` of the line count as on it.  Returns the new vertex count,
    or ``-nv`` when nothing is cut away (the polygon stays in row ``src``).
    """
    dst = 1 - src
    c = 0.5 * (dx * dx + dy * dy)
    dn = np.sqrt(dx * dx + dy * dy)
    eps = tol_d * dn
    any_out = False
    for k in range(nv):
        if X[src, k] * dx + Y[src, k] * dy - c > eps:
            any_out = True
            break
    if not any_out:
        return -nv
    m = 0
    for k in range(nv):
        k1 = k + 1 if k + 1 < nv else 0
        x0 = X[src, k]
        y0 = Y[src, k]
        x1 = X[src, k1]
        y1 = Y[src, k1]
        f0 = x0 * dx + y0 * dy - c
        f1 = x1 * dx + y1 * dy - c
        s0 = 1 if f0 > eps else (-1 if f0 < -eps else 0)
        s1 = 1 if f1 > eps else (-1 if f1 < -eps else 0)
        if s0 <= 0:
            X[dst, m] = x0
            Y[dst, m] = y0
            if s1 > 0:
                if s0 == 0:
                    Lb[dst, m] = j
                    m += 1
                else:
                    Lb[dst, m] = Lb[src, k]
                    m += 1
                    t = f0 / (f0 - f1)
                    X[dst, m] = x0 + t * (x1 - x0)
                    Y[dst, m] = y0 + t * (y1 - y0)
                    Lb[dst, m] = j
                    m += 1
            else:
                Lb[dst, m] = Lb[src, k]
                m += 1
        elif s1 < 0:
            t = f0 / (f0 - f1)
            X[dst, m] = x0 + t * (x1 - x0)
            Y[dst, m] = y0 + t * (y1 - y0)
            Lb[dst, m] = Lb[src, k]
            m += 1
    return m


@njit(cache=True)
def clip_cells_grid_rows(lo, hi, cells, sx, sy, buckets, hull, tol_d, tol_flag, maxout, cap,
                         out):
    """Clip every cell, finding neighbours ring by ring in a uniform bucket grid.

    ``buckets = (ptr, order, x0, y0, size, nbx, nby)``: the sites of bucket ``b`` are
    ``order[ptr[b]:ptr[b + 1]]`` (:func:`bucket_sites`), the grid's lower corner, bucket
    size and shape; ``hull = (hull_x, hull_y)``: the domain's convex hull,
    counter-clockwise; ``out = (out_nv, out_lab, out_flag, out_status)``.

    Buckets are visited in Chebyshev rings around the site's bucket; before ring ``r`` the
    cell is certified (``STATUS_OK``) if the nearest point of that ring lies farther than
    twice the cell's radius.  Sites of rings 0 and 1 are clipped nearest first.  Outputs as
    :func:`clip_cells` (row ``c`` for site ``cells[c]``); a cell with more than ``maxout``
    vertices, or whose clipping needs more than ``cap`` working vertices or more than
    ``cap`` sites in rings 0-1, gets ``STATUS_OVERFLOW`` (retry with a larger ``cap``).
    Rows ``lo:hi`` of ``cells`` only (the serial kernel; :func:`clip_cells_grid` picks it
    or the parallel one).
    """
    X = np.empty((2, cap))
    Y = np.empty((2, cap))
    Lb = np.empty((2, cap), np.int64)
    near = np.empty(cap, np.int64)
    nd = np.empty(cap)
    work = (X, Y, Lb, near, nd)
    for c in range(lo, hi):
        _grid_cell(c, cells[c], sx, sy, buckets, hull, tol_d, tol_flag, maxout, out, work)
    return 0


@njit(cache=True, parallel=True)
def _clip_cells_grid_parallel(cells, sx, sy, buckets, hull, tol_d, tol_flag, maxout, cap,
                              out):
    nchunk = (cells.size + _CHUNK - 1) // _CHUNK
    for ch in prange(nchunk):
        clip_cells_grid_rows(ch * _CHUNK, min((ch + 1) * _CHUNK, cells.size), cells, sx, sy,
                             buckets, hull, tol_d, tol_flag, maxout, cap, out)
    return 0


def clip_cells_grid(cells, *args):
    """:func:`clip_cells_grid_rows` of every row, on all threads where the work pays for
    them (the parallel kernel is compiled only then)."""
    if parallel_pays(cells.size):
        return _clip_cells_grid_parallel(cells, *args)
    return clip_cells_grid_rows(0, cells.size, cells, *args)


@njit(cache=True)
def _slack(r2, tol_flag):
    """How much farther than twice the cell's radius a site may lie and still be seen."""
    return 4.0 * tol_flag * (np.sqrt(r2) + tol_flag) if tol_flag > 0.0 else 0.0


@njit(cache=True)
def _clip_by(X, Y, Lb, cur, nv, dx, dy, j, tol_d, r2, tol_flag):
    """Clip the polygon in row ``cur`` by the bisector of the site at ``(dx, dy)``:
    ``(nv, cur, R^2, slack)`` afterwards (unchanged when nothing is cut away)."""
    m = clip_cell_2d(X, Y, Lb, cur, nv, dx, dy, j, tol_d)
    if m <= 0:
        return nv, cur, r2, _slack(r2, tol_flag)
    cur = 1 - cur
    r2 = 0.0
    for k in range(m):
        r2 = max(r2, X[cur, k] * X[cur, k] + Y[cur, k] * Y[cur, k])
    return m, cur, r2, _slack(r2, tol_flag)


@njit(cache=True)
def clip_in_rings(i, sx, sy, buckets, hull, tol_d, tol_flag, nearest, work):
    """The Voronoi cell of site ``i``: the domain's convex hull clipped by the bisectors
    of the sites found ring by ring in the uniform bucket grid -- the one neighbour search
    of :func:`clip_cells_grid` (the grid's cells) and of
    :func:`pebigrid.optimize._cvt_kernels.cell_moments` (the CVT's integrals).

    Rings 0 and 1 first, the ``nearest`` nearest of their sites in order of distance (ties
    by index), then the rest of them that can still cut the cell; then rings 2, 3, ...
    until the certificate holds: the ring's nearest point lies farther than twice the
    cell's radius ``R`` (plus ``slack = 4 tol_flag (R + tol_flag)``, so that sites within
    the flagging tolerance of the cell are seen).  Sites farther than that cannot cut the
    cell and are skipped.  ``buckets`` and ``hull`` as in :func:`clip_cells_grid`;
    ``work = (X, Y, Lb, near, nd)``: the polygon is row ``cur`` of ``X, Y, Lb``
    (coordinates relative to the site; labels ``j < n`` sites, ``n + h`` hull edges);
    ``near``/``nd`` are scratch space of at least ``nearest`` entries.

    Returns ``(nv, cur, status, r, R^2, slack)``, ``r`` the first ring not visited;
    ``status`` is ``STATUS_OK``, ``STATUS_UNCERTIFIED`` or ``STATUS_OVERFLOW`` (more
    than ``X.shape[1] - 2`` vertices: retry with more room)."""
    bptr, border, x0, y0, bs, nbx, nby = buckets
    hull_x, hull_y = hull
    X, Y, Lb, near, nd = work
    n = sx.size
    nh = hull_x.size
    cap = X.shape[1]
    xi = sx[i]
    yi = sy[i]
    bx = min(max(int((xi - x0) / bs), 0), nbx - 1)
    by = min(max(int((yi - y0) / bs), 0), nby - 1)
    if nh + 2 > cap:
        return 0, 0, STATUS_OVERFLOW, 0, 0.0, 0.0
    for k in range(nh):
        X[0, k] = hull_x[k] - xi
        Y[0, k] = hull_y[k] - yi
        Lb[0, k] = n + k
    nv = nh
    cur = np.int64(0)  # not a literal: one compiled signature for every caller
    # rings 0 and 1: the kmax nearest, sorted by insertion (a few dozen sites)
    kmax = min(nearest, cap)
    cnt = 0
    for yy in range(max(by - 1, 0), min(by + 2, nby)):
        for xx in range(max(bx - 1, 0), min(bx + 2, nbx)):
            b = yy * nbx + xx
            for t in range(bptr[b], bptr[b + 1]):
                j = border[t]
                if j == i:
                    continue
                ddx = sx[j] - xi
                ddy = sy[j] - yi
                d2 = ddx * ddx + ddy * ddy
                if cnt == kmax and (nd[cnt - 1] < d2 or (nd[cnt - 1] == d2 and
                                                         near[cnt - 1] < j)):
                    continue
                p = cnt if cnt < kmax else kmax - 1
                while p > 0 and (nd[p - 1] > d2 or (nd[p - 1] == d2 and near[p - 1] > j)):
                    nd[p] = nd[p - 1]
                    near[p] = near[p - 1]
                    p -= 1
                nd[p] = d2
                near[p] = j
                if cnt < kmax:
                    cnt += 1
    r2 = 0.0
    for k in range(nv):
        r2 = max(r2, X[0, k] * X[0, k] + Y[0, k] * Y[0, k])
    slack = _slack(r2, tol_flag)
    for t in range(cnt):
        if nd[t] > 4.0 * r2 + slack:
            break
        if nv + 2 > cap:
            return nv, cur, STATUS_OVERFLOW, 0, r2, slack
        j = near[t]
        nv, cur, r2, slack = _clip_by(X, Y, Lb, cur, nv, sx[j] - xi, sy[j] - yi, j, tol_d, r2,
                                         tol_flag)
    if cnt == kmax:  # some sites of rings 0-1 were left out of the list
        dk = nd[kmax - 1]
        jk = near[kmax - 1]
        for yy in range(max(by - 1, 0), min(by + 2, nby)):
            for xx in range(max(bx - 1, 0), min(bx + 2, nbx)):
                b = yy * nbx + xx
                for t in range(bptr[b], bptr[b + 1]):
                    j = border[t]
                    if j == i:
                        continue
                    ddx = sx[j] - xi
                    ddy = sy[j] - yi
                    d2 = ddx * ddx + ddy * ddy
                    # in the list: (d2, j) at most the last entry's, lexicographically
                    if d2 < dk or (d2 == dk and j <= jk) or d2 > 4.0 * r2 + slack:
                        continue
                    if nv + 2 > cap:
                        return nv, cur, STATUS_OVERFLOW, 0, r2, slack
                    nv, cur, r2, slack = _clip_by(X, Y, Lb, cur, nv, ddx, ddy, j, tol_d, r2,
                                                     tol_flag)
    # rings 2, 3, ... until the certificate holds
    status = STATUS_UNCERTIFIED
    r = 2
    maxr = max(nbx, nby)
    while True:
        # distance from the site to the inner edge of ring r (sides beyond the grid hold
        # no sites)
        dl = xi - (x0 + (bx - r + 1) * bs) if bx - r >= 0 else np.inf
        dr = (x0 + (bx + r) * bs) - xi if bx + r < nbx else np.inf
        dd = yi - (y0 + (by - r + 1) * bs) if by - r >= 0 else np.inf
        du = (y0 + (by + r) * bs) - yi if by + r < nby else np.inf
        mind = min(min(dl, dr), min(dd, du))
        if mind * mind > 4.0 * r2 + slack or r > maxr:
            status = STATUS_OK  # certified, or every bucket visited
            break
        for yy in range(max(by - r, 0), min(by + r + 1, nby)):
            step = 1 if (yy == by - r or yy == by + r) else 2 * r
            for xx in range(bx - r, bx + r + 1, step):
                if xx < 0 or xx >= nbx:
                    continue
                b = yy * nbx + xx
                for t in range(bptr[b], bptr[b + 1]):
                    j = border[t]
                    ddx = sx[j] - xi
                    ddy = sy[j] - yi
                    if ddx * ddx + ddy * ddy > 4.0 * r2 + slack:
                        continue
                    if nv + 2 > cap:
                        return nv, cur, STATUS_OVERFLOW, r, r2, slack
                    nv, cur, r2, slack = _clip_by(X, Y, Lb, cur, nv, ddx, ddy, j, tol_d, r2,
                                                     tol_flag)
        r += 1
    return nv, cur, status, r, r2, slack


@njit(cache=True)
def clip_listed(i, sx, sy, nbr, hull, tol_d, work):
    """The Voronoi cell of site ``i``: the domain's convex hull clipped by the bisectors
    of the sites ``nbr``, nearest first (a k-nearest query; entries ``< 0`` or ``>= n``
    end the list, which then holds every other site) -- the neighbour search for
    strongly graded sites, where a uniform bucket grid puts thousands of sites in the
    buckets around a refined junction.  Certified as :func:`clip_in_rings`: once a
    listed site lies farther than twice the cell's radius, no site farther away can cut
    the cell.  ``work = (X, Y, Lb)`` as there.

    Returns ``(nv, cur, status)``: ``STATUS_UNCERTIFIED`` when the list ran out first
    (query more), ``STATUS_OVERFLOW`` when ``X`` has too few columns."""
    hull_x, hull_y = hull
    X, Y, Lb = work
    n = sx.size
    nh = hull_x.size
    if nh + 2 > X.shape[1]:
        return 0, 0, STATUS_OVERFLOW
    xi = sx[i]
    yi = sy[i]
    r2 = 0.0
    for k in range(nh):
        X[0, k] = hull_x[k] - xi
        Y[0, k] = hull_y[k] - yi
        Lb[0, k] = n + k
        r2 = max(r2, X[0, k] * X[0, k] + Y[0, k] * Y[0, k])
    nv = nh
    cur = np.int64(0)  # not a literal: one compiled signature for every caller
    for t in range(nbr.size):
        j = nbr[t]
        if j < 0 or j >= n:
            return nv, cur, STATUS_OK
        if j == i:
            continue
        ddx = sx[j] - xi
        ddy = sy[j] - yi
        if ddx * ddx + ddy * ddy > 4.0 * r2:
            return nv, cur, STATUS_OK
        if nv + 2 > X.shape[1]:
            return nv, cur, STATUS_OVERFLOW
        nv, cur, r2, _ = _clip_by(X, Y, Lb, cur, nv, ddx, ddy, j, tol_d, r2, 0.0)
    return nv, cur, STATUS_UNCERTIFIED


@njit(cache=True)
def _grid_cell(c, i, sx, sy, buckets, hull, tol_d, tol_flag, maxout, out, work):
    bptr, border, x0, y0, bs, nbx, nby = buckets
    hull_x, hull_y = hull
    out_nv, out_lab, out_flag, out_status = out
    X, Y, Lb, near, nd = work
    n = sx.size
    nh = hull_x.size
    cap = X.shape[1]
    xi = sx[i]
    yi = sy[i]
    bx = min(max(int((xi - x0) / bs), 0), nbx - 1)
    by = min(max(int((yi - y0) / bs), 0), nby - 1)
    out_nv[c] = 0
    nv, cur, status, r, r2, slack = clip_in_rings(i, sx, sy, buckets, hull, tol_d, tol_flag,
                                                  cap, work)
    if status == STATUS_OVERFLOW:
        out_status[c] = STATUS_OVERFLOW
        return
    out_nv[c] = nv
    if nv > maxout:
        out_status[c] = STATUS_OVERFLOW
        return
    out_status[c] = status
    # Degeneracy flags: a vertex within tol_flag of the bisector of a fourth site (only
    # sites within 2R can be), or of a hull corner on its hull edge.
    rlast = r
    lim = 4.0 * r2 + slack
    for k in range(nv):
        out_lab[c, k] = Lb[cur, k]
        out_flag[c, k] = False
        # Conditioning: where two lines through the vertex meet at a small angle phi,
        # a round-off-sized change of a distance test moves the vertex by ~1/sin(phi);
        # widen the tolerance accordingly (nd is free scratch space here).  All three
        # lines of the vertex count, not only this cell's two: where two sites of the
        # triple nearly coincide (a fault pair), their cells' lines meet well, but in the
        # third cell the two bisectors are nearly parallel and its clipping tolerance,
        # magnified by 1/sin, decides whether a tiny edge survives; every cell must flag
        # the vertex alike for the merge to resolve it.
        a = Lb[cur, k - 1] if k > 0 else Lb[cur, nv - 1]
        nd[k] = tol_flag / max(_triple_sine(a, Lb[cur, k], n, sx, sy, xi, yi, hull_x,
                                            hull_y), 1e-4)
    for yy in range(max(by - rlast + 1, 0), min(by + rlast, nby)):
        for xx in range(max(bx - rlast + 1, 0), min(bx + rlast, nbx)):
            b = yy * nbx + xx
            for t in range(bptr[b], bptr[b + 1]):
                j = border[t]
                if j == i:
                    continue
                dx = sx[j] - xi
                dy = sy[j] - yi
                d2 = dx * dx + dy * dy
                if d2 > lim:
                    continue
                dn = np.sqrt(d2)
                half = 0.5 * d2
                for k in range(nv):
                    if out_flag[c, k]:
                        continue
                    a = Lb[cur, k - 1] if k > 0 else Lb[cur, nv - 1]
                    if j == a or j == Lb[cur, k]:
                        continue
                    if abs(X[cur, k] * dx + Y[cur, k] * dy - half) <= nd[k] * dn:
                        out_flag[c, k] = True
    for k in range(nv):
        a = Lb[cur, k - 1] if k > 0 else Lb[cur, nv - 1]
        b2 = Lb[cur, k]
        if not out_flag[c, k] and (a >= n) != (b2 >= n):
            h = (a if a >= n else b2) - n
            for hv in (h, h + 1 if h + 1 < nh else 0):
                ex = X[cur, k] - (hull_x[hv] - xi)
                ey = Y[cur, k] - (hull_y[hv] - yi)
                if ex * ex + ey * ey <= tol_flag * tol_flag:
                    out_flag[c, k] = True
    # A vertex (nearly) on a hull edge that is not one of its own lines: the neighbour
    # across names it by that hull edge instead.  Checked only for cells that reach
    # the hull.
    reach = np.sqrt(r2) + tol_flag
    for hh in range(nh):
        h1 = hh + 1 if hh + 1 < nh else 0
        ux = hull_x[h1] - hull_x[hh]
        uy = hull_y[h1] - hull_y[hh]
        ul = np.sqrt(ux * ux + uy * uy)
        if ul == 0.0:
            continue
        # signed distance of the site from the hull edge line (inside is positive)
        ds = ((xi - hull_x[hh]) * uy - (yi - hull_y[hh]) * ux) / ul
        if abs(ds) > reach:
            continue
        for k in range(nv):
            if out_flag[c, k]:
                continue
            a = Lb[cur, k - 1] if k > 0 else Lb[cur, nv - 1]
            if a == n + hh or Lb[cur, k] == n + hh:
                continue
            dv = ((X[cur, k] + xi - hull_x[hh]) * uy - (Y[cur, k] + yi - hull_y[hh]) * ux) / ul
            if abs(dv) <= nd[k]:
                out_flag[c, k] = True


@njit(cache=True)
def _sine(ux, uy, vx, vy):
    """Sine of the angle between two vectors (1 for a zero vector)."""
    nn = np.sqrt((ux * ux + uy * uy) * (vx * vx + vy * vy))
    if nn == 0.0:
        return 1.0
    return abs(ux * vy - uy * vx) / nn


@njit(cache=True)
def _triple_sine(a, b, n, sx, sy, xi, yi, hull_x, hull_y):
    """Conditioning of the vertex of the cell of the site at ``(xi, yi)`` where edges
    ``a`` and ``b`` meet: the sine of the smallest angle between the lines that pass
    through it.  When ``a`` and ``b`` are both sites, the bisector of ``a`` and ``b`` passes
    through it too; it is one of the vertex's two lines in the cells of ``a`` and ``b``, so
    every cell sharing the vertex sees the same conditioning (as ``_vertex_sine``)."""
    ax_, ay_ = _line_normal(a, n, sx, sy, xi, yi, hull_x, hull_y)
    bx_, by_ = _line_normal(b, n, sx, sy, xi, yi, hull_x, hull_y)
    s = _sine(ax_, ay_, bx_, by_)
    if a < n and b < n:
        cx_ = sx[b] - sx[a]
        cy_ = sy[b] - sy[a]
        s = min(s, min(_sine(ax_, ay_, cx_, cy_), _sine(bx_, by_, cx_, cy_)))
    return s


@njit(cache=True)
def _line_normal(label, n, sx, sy, xi, yi, hull_x, hull_y):
    """Normal of the line an edge label stands for: the site vector for a neighbouring
    site, the hull edge's normal for a hull edge."""
    if label < n:
        return sx[label] - xi, sy[label] - yi
    h = label - n
    h1 = h + 1 if h + 1 < hull_x.size else 0
    return hull_y[h1] - hull_y[h], -(hull_x[h1] - hull_x[h])


@njit(cache=True)
def vertex_owner(ptr, labels, owner_site, n):
    """Find, for every cell vertex, the occurrence that names it globally.

    Vertex ``e`` of cell ``i`` joins the edges labelled ``labels[prev(e)]`` and
    ``labels[e]``; with ``m`` the lowest site of that triple, the vertex belongs to cell
    ``m``, where the same triple appears.  Returns ``ref`` with ``ref[e] = e`` for owned
    occurrences (and for any whose owner lacks the triple, a degeneracy the tolerance
    merge resolves) and the owner's occurrence otherwise.
    """
    ne = labels.size
    ref = np.empty(ne, np.int64)
    for e in range(ne):
        i = owner_site[e]
        s = ptr[i]
        z = ptr[i + 1]
        a = labels[e - 1] if e > s else labels[z - 1]
        b = labels[e]
        m = min(i, min(a, b))
        ref[e] = e
        if m == i:
            continue
        o1 = i
        o2 = b if m == a else a
        s2 = ptr[m]
        z2 = ptr[m + 1]
        for e2 in range(s2, z2):
            a2 = labels[e2 - 1] if e2 > s2 else labels[z2 - 1]
            b2 = labels[e2]
            if (a2 == o1 and b2 == o2) or (a2 == o2 and b2 == o1):
                ref[e] = e2
                break
    return ref


@njit(cache=True)
def match_twins(cell_ptr, he_site, he_lab, he_a, he_b, site_ptr, site_cells):
    """Twin of every half-edge: the half-edge of the neighbouring cell with the same nodes
    in the opposite direction.  ``-1`` for boundary half-edges (``he_lab < 0``), ``-2``
    where no twin exists (inconsistent topology)."""
    nh = he_lab.size
    twin = np.empty(nh, np.int64)
    for h in range(nh):
        j = he_lab[h]
        twin[h] = -1
        if j < 0:
            continue
        twin[h] = -2
        i = he_site[h]
        for t in range(site_ptr[j], site_ptr[j + 1]):
            c2 = site_cells[t]
            for h2 in range(cell_ptr[c2], cell_ptr[c2 + 1]):
                if he_lab[h2] == i and he_a[h2] == he_b[h] and he_b[h2] == he_a[h]:
                    twin[h] = h2
                    break
            if twin[h] >= 0:
                break
    return twin


@njit(cache=True)
def close_pairs(sx, sy, bptr, border, x0, y0, bs, nbx, nby, r):
    """Pairs ``(i, j)``, ``i < j``, of sites at most ``r`` apart (``r`` below the bucket
    size, so the 3 x 3 buckets around a site hold every candidate)."""
    n = sx.size
    r2 = r * r
    cnt = 0
    for pas in range(2):
        if pas == 1:
            out = np.empty((cnt, 2), np.int64)
            cnt = 0
        for i in range(n):
            bx = min(max(int((sx[i] - x0) / bs), 0), nbx - 1)
            by = min(max(int((sy[i] - y0) / bs), 0), nby - 1)
            for yy in range(max(by - 1, 0), min(by + 2, nby)):
                for xx in range(max(bx - 1, 0), min(bx + 2, nbx)):
                    b = yy * nbx + xx
                    for t in range(bptr[b], bptr[b + 1]):
                        j = border[t]
                        if j <= i:
                            continue
                        dx = sx[j] - sx[i]
                        dy = sy[j] - sy[i]
                        if dx * dx + dy * dy <= r2:
                            if pas == 1:
                                out[cnt, 0] = i
                                out[cnt, 1] = j
                            cnt += 1
    return out


@njit(cache=True)
def permute_rows(ptr, idx, order, new_ptr):
    """Entries of CSR rows ``order[0], order[1], ...`` concatenated (``new_ptr`` their
    pointers)."""
    out = np.empty(idx.size, idx.dtype)
    for r in range(order.size):
        s = ptr[order[r]]
        for t in range(new_ptr[r + 1] - new_ptr[r]):
            out[new_ptr[r] + t] = idx[s + t]
    return out


@njit(cache=True)
def renumber(a, new_of_old):
    """In place: every non-negative entry ``v`` of the 2-D array ``a`` becomes
    ``new_of_old[v]``."""
    for r in range(a.shape[0]):
        for c in range(a.shape[1]):
            if a[r, c] >= 0:
                a[r, c] = new_of_old[a[r, c]]


@njit(cache=True)
def splice_pieces(ptr, he_a, he_b, he_lab, touch, piece_site, piece_ptr, pa, pb, plab, rep):
    """Half-edges of all grid cells in order of site, then piece.

    Sites with ``touch`` False keep their kernel cell (half-edges ``ptr[s]:ptr[s+1]``);
    the others are replaced by their pieces (``piece_site`` ascending, half-edges
    ``piece_ptr[k]:piece_ptr[k+1]`` of ``pa, pb, plab``).  Point ids go through ``rep``.
    Returns ``(cell_ptr, cell_site, ga, gb, glab, gsite)``.
    """
    n = ptr.size - 1
    npc = piece_site.size
    ncell = 0
    nhe = 0
    k = 0
    for s in range(n):
        if not touch[s]:
            ncell += 1
            nhe += ptr[s + 1] - ptr[s]
        else:
            while k < npc and piece_site[k] == s:
                ncell += 1
                nhe += piece_ptr[k + 1] - piece_ptr[k]
                k += 1
    cell_ptr = np.empty(ncell + 1, np.int64)
    cell_site = np.empty(ncell, np.int64)
    ga = np.empty(nhe, np.int64)
    gb = np.empty(nhe, np.int64)
    glab = np.empty(nhe, np.int64)
    gsite = np.empty(nhe, np.int64)
    c = 0
    h = np.int64(0)  # not a literal: one compiled signature of _copy_half_edges
    k = 0
    cell_ptr[0] = 0
    for s in range(n):
        if not touch[s]:
            h = _copy_half_edges(ptr[s], ptr[s + 1], he_a, he_b, he_lab, rep, s, h,
                                 ga, gb, glab, gsite)
            cell_site[c] = s
            c += 1
            cell_ptr[c] = h
        else:
            while k < npc and piece_site[k] == s:
                h = _copy_half_edges(piece_ptr[k], piece_ptr[k + 1], pa, pb, plab, rep, s,
                                     h, ga, gb, glab, gsite)
                cell_site[c] = s
                c += 1
                cell_ptr[c] = h
                k += 1
    return cell_ptr, cell_site, ga, gb, glab, gsite


@njit(cache=True)
def _copy_half_edges(lo, hi, a, b, lab, rep, s, h, ga, gb, glab, gsite):
    """Append half-edges ``lo:hi`` (point ids through ``rep``) of site ``s`` at ``h``."""
    for e in range(lo, hi):
        ga[h] = rep[a[e]]
        gb[h] = rep[b[e]]
        glab[h] = lab[e]
        gsite[h] = s
        h += 1
    return h
