"""Numba kernels for grid geometry (loaded on first use of :attr:`Grid.geometry`)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def cell_geometry_2d(cf_ptr, cf_idx, neighbors, fn, nodes):
    """Areas and centroids of 2D cells from their faces (shoelace formula).

    Each face contributes the triangle from the cell's reference point (its first node) to
    the face, oriented outward from the cell, so non-convex cells and cells with holes are
    exact too.
    """
    nc = cf_ptr.size - 1
    vol = np.zeros(nc)
    cent = np.zeros((nc, 2))
    for c in range(nc):
        s = cf_ptr[c]
        z = cf_ptr[c + 1]
        if z == s:
            continue
        f0 = cf_idx[s]
        rx = nodes[fn[f0, 0], 0]
        ry = nodes[fn[f0, 0], 1]
        a2 = 0.0
        cx = 0.0
        cy = 0.0
        for t in range(s, z):
            f = cf_idx[t]
            if neighbors[f, 0] == c:
                p = fn[f, 0]
                q = fn[f, 1]
            else:
                p = fn[f, 1]
                q = fn[f, 0]
            # The normal [dy, -dx] of p -> q points away from neighbors[f, 0], so that
            # cell lies to the left of p -> q (counter-clockwise traversal).
            x0 = nodes[p, 0] - rx
            y0 = nodes[p, 1] - ry
            x1 = nodes[q, 0] - rx
            y1 = nodes[q, 1] - ry
            cr = x0 * y1 - x1 * y0
            a2 += cr
            cx += (x0 + x1) * cr
            cy += (y0 + y1) * cr
        vol[c] = 0.5 * a2
        if a2 != 0.0:
            cent[c, 0] = rx + cx / (3.0 * a2)
            cent[c, 1] = ry + cy / (3.0 * a2)
        else:
            cent[c, 0] = np.nan
            cent[c, 1] = np.nan
    return vol, cent


@njit(cache=True)
def face_geometry_2d(fn, nodes):
    """Lengths, unit normals ``[dy, -dx] / length`` and midpoints of 2D faces."""
    nf = fn.shape[0]
    length = np.empty(nf)
    normal = np.empty((nf, 2))
    centre = np.empty((nf, 2))
    for f in range(nf):
        ax = nodes[fn[f, 0], 0]
        ay = nodes[fn[f, 0], 1]
        bx = nodes[fn[f, 1], 0]
        by = nodes[fn[f, 1], 1]
        dx = bx - ax
        dy = by - ay
        ln = np.hypot(dx, dy)
        length[f] = ln
        normal[f, 0] = dy / ln if ln > 0 else np.nan
        normal[f, 1] = -dx / ln if ln > 0 else np.nan
        centre[f, 0] = 0.5 * (ax + bx)
        centre[f, 1] = 0.5 * (ay + by)
    return length, normal, centre
