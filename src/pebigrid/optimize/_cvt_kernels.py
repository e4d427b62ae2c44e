"""Numba kernel of the CVT energy: clip every Voronoi cell and integrate it, no topology.

Each cell starts as the convex hull of the domain, in coordinates relative to its own
site, and is clipped by the perpendicular bisectors of the sites found ring by ring in a
uniform bucket grid -- the same search as :func:`pebigrid.clipped_pebi_2d`'s
(:func:`pebigrid.voronoi._kernels.clip_in_rings`: a ring whose nearest point lies farther
than twice the cell's radius cannot cut it).  Instead of labels, flags and shared
vertices, the kernel returns the cell's exact integrals about its site ``s``

* ``area = ∫ dx``, ``m1 = ∫ (x - s) dx``, ``j = ∫ |x - s|^2 dx``

(sums over the triangles ``(s, v_k, v_{k+1})``), and, on request, the cell's vertices for
the quadrature of a density or the intersection with a non-convex domain.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .._threads import parallel_pays
from ..voronoi._kernels import STATUS_OK, STATUS_OVERFLOW, clip_in_rings, clip_listed

#: cells per task of the parallel kernel
_CHUNK = 256

__all__ = ["STATUS_OK", "STATUS_OVERFLOW", "cell_moments"]

_NEAREST = 24  # sites of the first two rings clipped nearest first


@njit(cache=True)
def cell_moments_rows(lo, hi, cells, sx, sy, buckets, hull, tol_d, segments, touch_tol, cap,
                      out, nbr):
    """Clip the cells of the sites ``cells`` and integrate them.

    ``buckets`` (the bucket grid of the sites ``sx, sy``) and ``hull`` (the domain's convex
    hull) are those of :func:`pebigrid.voronoi._kernels.clip_cells_grid`, ``tol_d`` its
    clip tolerance; ``segments = (seg_x0, seg_y0, seg_x1, seg_y1)``: the boundary
    segments that are not on the hull; ``cap`` a working size; ``out = (out_mom,
    out_touch, out_status, out_nv, out_vx, out_vy)``.  ``nbr``: empty ``(0, 0)`` to find
    the neighbours ring by ring in the buckets, or ``(len(cells), k)`` nearest sites of
    each cell's site (:func:`pebigrid.voronoi._kernels.clip_listed`; a cell whose list
    runs out before it is certified is not integrated).

    Writes, for row ``c`` (site ``cells[c]``): ``out_mom[c] = (area, m1x, m1y, j)``;
    ``out_touch[c]``: the disc about the site through the cell's farthest vertex comes
    within ``touch_tol`` of a segment (the cell may leave a non-convex domain);
    ``out_status[c]``: ``STATUS_OK``, or ``STATUS_OVERFLOW`` when ``cap`` (working
    vertices) or the vertex width of ``out_vx`` was too small (retry with more), or
    ``STATUS_UNCERTIFIED`` when ``nbr`` held too few sites (retry with the ring search);
    ``out_nv[c]`` and, if ``out_vx`` has columns, the vertices relative to the site,
    counter-clockwise.  Rows ``lo:hi`` of ``cells`` only (the serial kernel;
    :func:`cell_moments` picks it or the parallel one).
    """
    seg_x0, seg_y0, seg_x1, seg_y1 = segments
    out_mom, out_touch, out_status, out_nv, out_vx, out_vy = out
    width = out_vx.shape[1]
    X = np.empty((2, cap))
    Y = np.empty((2, cap))
    Lb = np.empty((2, cap), np.int64)
    near = np.empty(cap, np.int64)
    nd = np.empty(cap)
    for c in range(lo, hi):
        i = cells[c]
        if nbr.shape[0] == 0:
            nv, cur, status, _, _, _ = clip_in_rings(i, sx, sy, buckets, hull, tol_d,
                                                     0.0, np.int64(_NEAREST), (X, Y, Lb, near, nd))
        else:
            nv, cur, status = clip_listed(i, sx, sy, nbr[c], hull, tol_d, (X, Y, Lb))
        out_nv[c] = nv
        if status != STATUS_OK or (width > 0 and nv > width):
            out_status[c] = STATUS_OVERFLOW if status == STATUS_OK else status
            continue
        out_status[c] = STATUS_OK
        a2 = 0.0
        mx = 0.0
        my = 0.0
        jj = 0.0
        r2 = 0.0
        for k in range(nv):
            k1 = k + 1 if k + 1 < nv else 0
            px = X[cur, k]
            py = Y[cur, k]
            qx = X[cur, k1]
            qy = Y[cur, k1]
            cr = px * qy - qx * py
            a2 += cr
            mx += (px + qx) * cr
            my += (py + qy) * cr
            jj += (px * px + px * qx + qx * qx + py * py + py * qy + qy * qy) * cr
            r2 = max(r2, px * px + py * py)
        out_mom[c, 0] = 0.5 * a2
        out_mom[c, 1] = mx / 6.0
        out_mom[c, 2] = my / 6.0
        out_mom[c, 3] = jj / 12.0
        if width > 0:
            for k in range(nv):
                out_vx[c, k] = X[cur, k]
                out_vy[c, k] = Y[cur, k]
        out_touch[c] = _near_segments(sx[i], sy[i], np.sqrt(r2) + touch_tol,
                                      seg_x0, seg_y0, seg_x1, seg_y1)
    return 0


@njit(cache=True, parallel=True)
def _cell_moments_parallel(cells, sx, sy, buckets, hull, tol_d, segments, touch_tol, cap, out,
                           nbr):
    nchunk = (cells.size + _CHUNK - 1) // _CHUNK
    for ch in prange(nchunk):
        lo = ch * _CHUNK
        hi = min(lo + _CHUNK, cells.size)
        cell_moments_rows(lo, hi, cells, sx, sy, buckets, hull, tol_d, segments, touch_tol,
                          cap, out, nbr)
    return 0


def cell_moments(cells, *args):
    """:func:`cell_moments_rows` of every row, on all threads where the work pays for
    them (the parallel kernel is compiled only then)."""
    if parallel_pays(cells.size):
        return _cell_moments_parallel(cells, *args)
    return cell_moments_rows(0, cells.size, cells, *args)


@njit(cache=True)
def _near_segments(xi, yi, r, seg_x0, seg_y0, seg_x1, seg_y1):
    """True when a segment comes within ``r`` of ``(xi, yi)``."""
    for s in range(seg_x0.size):
        ax = seg_x0[s]
        ay = seg_y0[s]
        bx = seg_x1[s]
        by = seg_y1[s]
        if min(ax, bx) > xi + r or max(ax, bx) < xi - r or min(ay, by) > yi + r or \
                max(ay, by) < yi - r:
            continue
        ux = bx - ax
        uy = by - ay
        l2 = ux * ux + uy * uy
        t = 0.0
        if l2 > 0.0:
            t = min(1.0, max(0.0, ((xi - ax) * ux + (yi - ay) * uy) / l2))
        dx = xi - ax - t * ux
        dy = yi - ay - t * uy
        if dx * dx + dy * dy <= r * r:
            return True
    return False


@njit(cache=True)
def fan_points(row, ax, ay, bx, by, ox, oy, bary):
    """Quadrature points of the fan triangles ``(0, a, b)`` (relative to the fan apex, the
    site ``(ox[row], oy[row])``): returns ``(num_edges * k, 2)`` points in the apex's
    frame plus the apex, for the barycentric rule ``bary`` ``(k, 3)``."""
    ne = ax.size
    k = bary.shape[0]
    out = np.empty((ne * k, 2))
    for e in range(ne):
        r = row[e]
        for q in range(k):
            out[e * k + q, 0] = ox[r] + bary[q, 1] * ax[e] + bary[q, 2] * bx[e]
            out[e * k + q, 1] = oy[r] + bary[q, 1] * ay[e] + bary[q, 2] * by[e]
    return out


@njit(cache=True)
def fan_sums(row, ax, ay, bx, by, sign, rho, w, bary, m):
    """``(mass, m1x, m1y, j)`` per row of ``rho`` (values at the :func:`fan_points`)
    integrated over the signed fan triangles ``(0, a, b)`` with weights ``w`` (sum 1)."""
    out = np.zeros((m, 4))
    k = bary.shape[0]
    for e in range(ax.size):
        half = 0.5 * (ax[e] * by[e] - bx[e] * ay[e]) * sign[e]
        r = row[e]
        for q in range(k):
            x = bary[q, 1] * ax[e] + bary[q, 2] * bx[e]
            y = bary[q, 1] * ay[e] + bary[q, 2] * by[e]
            f = half * w[q] * rho[e * k + q]
            out[r, 0] += f
            out[r, 1] += f * x
            out[r, 2] += f * y
            out[r, 3] += f * (x * x + y * y)
    return out


@njit(cache=True)
def fan_sums_linear(row, ax, ay, bx, by, sign, rho, gx, gy, w, bary, m):
    """:func:`fan_sums` of a density that is linear in every cell: ``rho[r] + (gx[r],
    gy[r]) . (x - s_r)`` (no lower than 5% of ``rho[r]``), evaluated at the quadrature
    points inline."""
    out = np.zeros((m, 4))
    k = bary.shape[0]
    for e in range(ax.size):
        half = 0.5 * (ax[e] * by[e] - bx[e] * ay[e]) * sign[e]
        r = row[e]
        for q in range(k):
            x = bary[q, 1] * ax[e] + bary[q, 2] * bx[e]
            y = bary[q, 1] * ay[e] + bary[q, 2] * by[e]
            d = rho[r] + gx[r] * x + gy[r] * y
            if d < 0.05 * rho[r]:
                d = 0.05 * rho[r]
            f = half * w[q] * d
            out[r, 0] += f
            out[r, 1] += f * x
            out[r, 2] += f * y
            out[r, 3] += f * (x * x + y * y)
    return out
