"""Geometry of 3D grids in two compiled passes: face areas, normals and centroids, then
cell volumes and centroids.

The decomposition is the one the numpy reference
(:func:`pebigrid.grid.geometry.fan_geometry_3d`) uses: every face is a fan of
triangles around the mean of its nodes (so non-planar faces, e.g. of folded layered
grids, are treated alike), every cell a union of cones from the mean of its face
centroids over those triangles.  Both agree to round-off (about 1e-15 relative); this one
holds no per-triangle arrays -- its memory is the output (56 bytes per face, 32 per
cell) -- and is about ten times faster: millions of cells (a 1e5-cell areal grid in 50
layers) fit where the numpy path's ~9 kB per cell do not.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["geometry_3d"]



@njit(cache=True, inline="always")
def _node_mean(nodes, fidx, s, e):
    """Mean of the nodes ``fidx[s:e]`` of a face: the apex of its fan triangles."""
    m = e - s
    cx = 0.0
    cy = 0.0
    cz = 0.0
    for t in range(s, e):
        cx += nodes[fidx[t], 0]
        cy += nodes[fidx[t], 1]
        cz += nodes[fidx[t], 2]
    return cx / m, cy / m, cz / m


@njit(cache=True, inline="always")
def _fan_triangle(nodes, fidx, s, e, t, cx, cy, cz):
    """Area vector and centroid of the fan triangle (centre, node ``t``, next node) of
    the face ``fidx[s:e]`` around ``(cx, cy, cz)``."""
    u = fidx[t]
    v = fidx[t + 1] if t + 1 < e else fidx[s]
    px = nodes[u, 0] - cx
    py = nodes[u, 1] - cy
    pz = nodes[u, 2] - cz
    qx = nodes[v, 0] - cx
    qy = nodes[v, 1] - cy
    qz = nodes[v, 2] - cz
    return (0.5 * (py * qz - pz * qy), 0.5 * (pz * qx - px * qz), 0.5 * (px * qy - py * qx),
            (nodes[u, 0] + nodes[v, 0] + cx) / 3.0, (nodes[u, 1] + nodes[v, 1] + cy) / 3.0,
            (nodes[u, 2] + nodes[v, 2] + cz) / 3.0)


@njit(cache=True)
def _faces(fptr, fidx, nodes, area, normal, centroid):
    nf = fptr.size - 1
    for f in range(nf):
        s = fptr[f]
        e = fptr[f + 1]
        m = e - s
        if m == 0:
            area[f] = 0.0
            for d in range(3):
                normal[f, d] = np.nan
                centroid[f, d] = np.nan
            continue
        cx, cy, cz = _node_mean(nodes, fidx, s, e)
        ax = 0.0
        ay = 0.0
        az = 0.0
        for t in range(s, e):
            tx, ty, tz, _, _, _ = _fan_triangle(nodes, fidx, s, e, t, cx, cy, cz)
            ax += tx
            ay += ty
            az += tz
        a = np.sqrt(ax * ax + ay * ay + az * az)
        area[f] = a
        nx = ax / a if a > 0 else np.nan
        ny = ay / a if a > 0 else np.nan
        nz = az / a if a > 0 else np.nan
        normal[f, 0] = nx
        normal[f, 1] = ny
        normal[f, 2] = nz
        # triangle weights: projections of the triangle area vectors on the face normal
        gx = 0.0
        gy = 0.0
        gz = 0.0
        for t in range(s, e):
            tx, ty, tz, mx, my, mz = _fan_triangle(nodes, fidx, s, e, t, cx, cy, cz)
            w = tx * nx + ty * ny + tz * nz
            gx += mx * w
            gy += my * w
            gz += mz * w
        gx /= a
        gy /= a
        gz /= a
        if np.isfinite(gx) and np.isfinite(gy) and np.isfinite(gz):
            centroid[f, 0] = gx
            centroid[f, 1] = gy
            centroid[f, 2] = gz
        else:
            centroid[f, 0] = cx
            centroid[f, 1] = cy
            centroid[f, 2] = cz


@njit(cache=True)
def _cells(cptr, cidx, neighbors, fptr, fidx, nodes, fcent, vol, cent):
    nc = cptr.size - 1
    for c in range(nc):
        s = cptr[c]
        e = cptr[c + 1]
        rx = 0.0
        ry = 0.0
        rz = 0.0
        for t in range(s, e):
            f = cidx[t]
            rx += fcent[f, 0]
            ry += fcent[f, 1]
            rz += fcent[f, 2]
        n = max(e - s, 1)
        rx /= n
        ry /= n
        rz /= n
        v = 0.0
        mx = 0.0
        my = 0.0
        mz = 0.0
        for t in range(s, e):
            f = cidx[t]
            sg = 1.0 if neighbors[f, 0] == c else -1.0
            fs = fptr[f]
            fe = fptr[f + 1]
            if fe == fs:
                continue
            cx, cy, cz = _node_mean(nodes, fidx, fs, fe)
            for k in range(fs, fe):
                tx, ty, tz, gx, gy, gz = _fan_triangle(nodes, fidx, fs, fe, k, cx, cy, cz)
                tv = sg * (tx * (gx - rx) + ty * (gy - ry) + tz * (gz - rz)) / 3.0
                v += tv
                mx += (0.25 * rx + 0.75 * gx) * tv
                my += (0.25 * ry + 0.75 * gy) * tv
                mz += (0.25 * rz + 0.75 * gz) * tv
        vol[c] = v
        if v != 0.0:
            cent[c, 0] = mx / v
            cent[c, 1] = my / v
            cent[c, 2] = mz / v
        else:
            cent[c, 0] = np.nan
            cent[c, 1] = np.nan
            cent[c, 2] = np.nan


def geometry_3d(g):
    """Face and cell geometry of a 3D grid in two compiled passes, without temporaries.

    Parameters
    ----------
    g : Grid
        A 3D grid (:func:`~pebigrid.grid.geometry.compute_geometry`, hence
        ``G.geometry``, uses this for every 3D grid).

    Returns
    -------
    Geometry

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> from pebigrid.grid.layered import make_layered_grid
    >>> from pebigrid.grid.geometry import fan_geometry_3d
    >>> G = make_layered_grid(example_grid_2d(3, 2), [1.0, 2.0])
    >>> geo = geometry_3d(G)
    >>> ref = fan_geometry_3d(G)                            # the numpy reference
    >>> bool(np.allclose(geo.cell_centroids, ref.cell_centroids, rtol=0, atol=1e-14))
    True
    """
    from .arrays import Geometry

    if g.dim != 3:
        raise ValueError("geometry_3d needs a 3D grid")
    fn, cf = g.face_nodes, g.cell_faces
    nf, nc = g.num_faces, g.num_cells
    area = np.empty(nf)
    normal = np.empty((nf, 3))
    fcent = np.empty((nf, 3))
    vol = np.empty(nc)
    cent = np.empty((nc, 3))
    _faces(fn.indptr, fn.indices, g.nodes, area, normal, fcent)
    _cells(cf.indptr, cf.indices, g.neighbors, fn.indptr, fn.indices, g.nodes, fcent, vol,
           cent)
    return Geometry(area, normal, fcent, vol, cent)
