"""Vectorised face and cell geometry of a :class:`~pebigrid.grid.Grid` (2D and 3D).

Faces in 3D are planar (or nearly planar) polygons with cyclically ordered nodes.  Their
area vectors are sums of triangle area vectors fanned from the node mean; the same fan
triangles, coned to a reference point of each cell, give cell volumes and centroids (the
decomposition MRST's ``computeGeometry`` uses).  All loops are over whole CSR arrays.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .arrays import Geometry

if TYPE_CHECKING:
    from .core import Grid

__all__ = ["compute_geometry", "fan_geometry_3d"]


def _row_sum(values: np.ndarray, rows: np.ndarray, num_rows: int) -> np.ndarray:
    """Sum of ``values`` grouped by ``rows`` (bincount: no cancellation, empty rows give 0)."""
    if values.ndim == 1:
        return np.bincount(rows, weights=values, minlength=num_rows)
    return np.column_stack([np.bincount(rows, weights=values[:, k], minlength=num_rows)
                            for k in range(values.shape[1])])


def _face_geometry_3d(g: Grid):
    fn = g.face_nodes
    counts = fn.counts
    face_of = fn.row_of_entry
    x = g.nodes[fn.indices]
    centre = _row_sum(x, face_of, fn.num_rows) / np.maximum(counts, 1)[:, None]
    nxt = np.arange(fn.indices.size) + 1
    last = fn.indptr[1:] - 1
    nxt[last] = fn.indptr[:-1]
    x_next = x[nxt]
    c = centre[face_of]
    tri_vec = 0.5 * np.cross(x - c, x_next - c)
    tri_cent = (x + x_next + c) / 3.0
    area_vec = _row_sum(tri_vec, face_of, fn.num_rows)
    area = np.linalg.norm(area_vec, axis=1)
    # Triangle weights: projection of each triangle's area vector on the face normal, so
    # that slightly non-planar faces still get a consistent centroid.
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = area_vec / area[:, None]
        w = np.einsum("ij,ij->i", tri_vec, unit[face_of])
        centroid = _row_sum(tri_cent * w[:, None], face_of, fn.num_rows) / area[:, None]
    bad = ~np.isfinite(centroid).all(axis=1)
    centroid[bad] = centre[bad]
    return area, unit, centroid, (face_of, x, x_next, c, tri_vec, tri_cent)


def compute_geometry(g: Grid) -> Geometry:
    """Compute face areas, unit normals, face centroids, cell volumes and cell centroids.

    Parameters
    ----------
    g : Grid

    Returns
    -------
    Geometry
        Volumes are signed: a cell whose faces are oriented inconsistently gets a negative
        or wrong volume, which :func:`pebigrid.testing.assert_valid_grid` reports.

    Notes
    -----
    In 2D the shoelace formula over the faces, oriented outward from the cell and taken
    relative to the cell's first node (a compiled loop); in 3D
    (:func:`~pebigrid.grid.geometry_3d.geometry_3d`, compiled) cells are split into
    tetrahedra from the mean of their face centroids to each fan triangle of each face,
    the fans centred at the mean of the face's nodes.  Both are exact for any
    polygon/polyhedron that is star-shaped with respect to that point and remain correct
    (signed areas cancel) otherwise.
    """
    if g.dim == 3:
        from .geometry_3d import geometry_3d

        return geometry_3d(g)
    from ._kernels import cell_geometry_2d, face_geometry_2d

    cf = g.cell_faces
    nb = g.neighbors
    fn = g.face_nodes.indices.reshape(-1, 2)
    length, normals, fcent = face_geometry_2d(fn, g.nodes)
    vol, cent = cell_geometry_2d(cf.indptr, cf.indices, nb, fn, g.nodes)
    return Geometry(length, normals, fcent, vol, cent)


def fan_geometry_3d(g: Grid) -> Geometry:
    """The 3D geometry in numpy (the reference the compiled
    :func:`~pebigrid.grid.geometry_3d.geometry_3d` is checked against): every
    (cell, face) entry expanded into the fan triangles of the face, cones from the mean of
    the cell's face centroids; about 9 kB of temporaries per cell."""
    cf = g.cell_faces
    faces = cf.indices
    cell_of = cf.row_of_entry
    nb = g.neighbors
    sign = np.where(nb[faces, 0] == cell_of, 1.0, -1.0)
    counts = np.maximum(cf.counts, 1)[:, None]
    nc = g.num_cells
    area, normals, fcent, (face_of, x, x_next, c, tri_vec, tri_cent) = _face_geometry_3d(g)
    ref = _row_sum(fcent[faces], cell_of, nc) / counts
    # Expand every (cell, face) entry into the fan triangles of that face.
    fptr = g.face_nodes.indptr
    ntri = np.diff(fptr)[faces]
    entry = np.repeat(np.arange(faces.size), ntri)
    starts = np.repeat(fptr[faces], ntri)
    within = np.arange(entry.size) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    tri = starts + within
    r = ref[cell_of[entry]]
    s = sign[entry]
    # The signed volume of the cone from r over a triangle with area vector A and
    # centroid m is A . (m - r) / 3; its centroid is r/4 + 3m/4.
    tet_vol = s * np.einsum("ij,ij->i", tri_vec[tri], tri_cent[tri] - r) / 3.0
    tet_cent = 0.25 * r + 0.75 * tri_cent[tri]
    tcell = cell_of[entry]
    vol = _row_sum(tet_vol, tcell, nc)
    with np.errstate(invalid="ignore", divide="ignore"):
        cent = _row_sum(tet_cent * tet_vol[:, None], tcell, nc) / vol[:, None]
    return Geometry(area, normals, fcent, vol, cent)
