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

STATUS_OK = 0
STATUS_UNCERTIFIED = 1
STATUS_OVERFLOW = 2


@njit(cache=True, inline="always")
def _clip(px, py, lab, nv, qx, qy, ql, dx, dy, j, tol_d):
    """Clip polygon (px, py, lab)[:nv] by the half-plane x.d <= |d|^2/2; result into q*.

    Returns the new vertex count (the input is returned unchanged, count negated, when
    nothing is cut away).  Vertices within ``tol_d`` of the line count as on it.
    """
    c = 0.5 * (dx * dx + dy * dy)
    dn = np.sqrt(dx * dx + dy * dy)
    eps = tol_d * dn
    any_out = False
    for k in range(nv):
        if px[k] * dx + py[k] * dy - c > eps:
            any_out = True
            break
    if not any_out:
        return -nv
    m = 0
    for k in range(nv):
        k1 = k + 1 if k + 1 < nv else 0
        f0 = px[k] * dx + py[k] * dy - c
        f1 = px[k1] * dx + py[k1] * dy - c
        s0 = 1 if f0 > eps else (-1 if f0 < -eps else 0)
        s1 = 1 if f1 > eps else (-1 if f1 < -eps else 0)
        if s0 <= 0:
            qx[m] = px[k]
            qy[m] = py[k]
            if s1 > 0:
                if s0 == 0:
                    ql[m] = j
                    m += 1
                else:
                    ql[m] = lab[k]
                    m += 1
                    t = f0 / (f0 - f1)
                    qx[m] = px[k] + t * (px[k1] - px[k])
                    qy[m] = py[k] + t * (py[k1] - py[k])
                    ql[m] = j
                    m += 1
            else:
                ql[m] = lab[k]
                m += 1
        elif s1 < 0:
            t = f0 / (f0 - f1)
            qx[m] = px[k] + t * (px[k1] - px[k])
            qy[m] = py[k] + t * (py[k1] - py[k])
            ql[m] = lab[k]
            m += 1
    return m


@njit(cache=True)
def _clip_one(i, sx, sy, nbr, hull_x, hull_y, n_sites, tol_d, tol_flag, certify,
              px, py, lab, qx, qy, ql):
    """Clip the cell of site ``i`` by the sites ``nbr`` (sorted by distance).

    Returns ``(nv, status, r2, buffer)`` where ``buffer`` is 0 when the polygon is in
    ``p*`` and 1 when it is in ``q*``.
    """
    nh = hull_x.size
    xi = sx[i]
    yi = sy[i]
    nv = nh
    for k in range(nh):
        px[k] = hull_x[k] - xi
        py[k] = hull_y[k] - yi
        lab[k] = n_sites + k
    cur = 0
    r2 = 0.0
    for k in range(nv):
        r2 = max(r2, px[k] * px[k] + py[k] * py[k])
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
        if cur == 0:
            m = _clip(px, py, lab, nv, qx, qy, ql, dx, dy, j, tol_d)
        else:
            m = _clip(qx, qy, ql, nv, px, py, lab, dx, dy, j, tol_d)
        if m > 0:
            nv = m
            cur = 1 - cur
            r2 = 0.0
            if cur == 0:
                for k in range(nv):
                    r2 = max(r2, px[k] * px[k] + py[k] * py[k])
            else:
                for k in range(nv):
                    r2 = max(r2, qx[k] * qx[k] + qy[k] * qy[k])
    return nv, status, r2, cur


@njit(cache=True, parallel=True)
def clip_cells(cells, sx, sy, nbr_ptr, nbr_idx, hull_x, hull_y, n_sites, tol_d, tol_flag,
               certify, maxout, out_nv, out_lab, out_flag, out_status, out_r2):
    """Clip the cells ``cells``; neighbours of ``cells[c]`` are
    ``nbr_idx[nbr_ptr[c]:nbr_ptr[c+1]]`` sorted by distance.

    Writes, per entry ``c`` of ``cells``: the vertex count, up to ``maxout`` edge labels and
    degeneracy flags (a vertex is flagged when a site other than its three defining ones is
    equidistant to within ``tol_flag``, or when it lies within ``tol_flag`` of a hull
    corner), the status (``STATUS_*``) and the squared radius of the cell about its site.
    """
    nh = hull_x.size
    cap = nh + nbr_idx.size // max(cells.size, 1) + 64
    for c in prange(cells.size):
        i = cells[c]
        nbr = nbr_idx[nbr_ptr[c]:nbr_ptr[c + 1]]
        size = max(cap, nh + nbr.size + 4)
        px = np.empty(size)
        py = np.empty(size)
        lab = np.empty(size, np.int64)
        qx = np.empty(size)
        qy = np.empty(size)
        ql = np.empty(size, np.int64)
        nv, status, r2, cur = _clip_one(i, sx, sy, nbr, hull_x, hull_y, n_sites, tol_d,
                                        tol_flag, certify, px, py, lab, qx, qy, ql)
        if cur == 1:
            px, qx = qx, px
            py, qy = qy, py
            lab, ql = ql, lab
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
            for jj in range(nbr.size):
                j = nbr[jj]
                if j == i or j == a or j == b:
                    continue
                ex = vx - (sx[j] - xi)
                ey = vy - (sy[j] - yi)
                if abs(np.sqrt(ex * ex + ey * ey) - rv) <= tol_flag:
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


@njit(cache=True)
def cells_touching_segments(vptr, vx, vy, seg_x0, seg_y0, seg_x1, seg_y1, tol):
    """For convex cells (vertices ``v*[vptr[c]:vptr[c+1]]``, counter-clockwise), whether
    each comes within ``tol`` of any of the segments ``(x0, y0)-(x1, y1)``.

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
        xmin = vx[a:b].min()
        xmax = vx[a:b].max()
        ymin = vy[a:b].min()
        ymax = vy[a:b].max()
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


@njit(cache=True, inline="always")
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
