"""Two-point connections of a grid, as finite-volume simulators read them.

TOUGH's ``MESH`` and PFLOTRAN's explicit unstructured grid (and, through the cell centres,
MODFLOW's DISV) describe a grid by its cells (a centre and a volume) and the connections
between them (the interface area and the distances of the two centres to the interface).
This module computes those numbers once, for every writer.

On a PEBI grid the natural cell centre is the *site*: every interior face lies on the
bisector of the two sites it separates, so the segment between the sites is orthogonal to
the face and the distance of each site to the face plane (or line, in 2D) is exactly half
of it.  That is what makes the two-point flux exact on these grids; measured from the
centroids (as toughio's mesh writer does, from vertex means) the orthogonality is lost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidGeometryError, InvalidGridError, OptionError
from ..grid.core import Grid

__all__ = ["Connections", "cell_centers", "connections", "slab_thickness"]


@dataclass(frozen=True)
class Connections:
    """Cells and interior faces of a grid as a simulator sees them (see :func:`connections`).

    Attributes
    ----------
    centers : (num_cells, dim) ndarray of float
        The cell centres the distances are measured from (sites or centroids).
    volumes : (num_cells,) ndarray of float
        Cell volumes; 2D areas times the thickness.
    faces : (m,) ndarray of int64
        The interior faces, in increasing order; connection ``k`` is face ``faces[k]``.
    cells : (m, 2) ndarray of int64
        ``neighbors[faces]``: the normal points from ``cells[:, 0]`` to ``cells[:, 1]``.
    distances : (m, 2) ndarray of float
        Distance of the centre of ``cells[:, 0]`` and of ``cells[:, 1]`` to the face plane
        (the face line in 2D), measured along the unit normal; both positive.
    areas : (m,) ndarray of float
        Face areas; 2D face lengths times the thickness.
    normals : (m, dim) ndarray of float
        Unit normals of the faces, from ``cells[:, 0]`` to ``cells[:, 1]``.
    face_centers : (m, dim) ndarray of float
        Face centroids.
    """

    centers: NDArray[np.float64]
    volumes: NDArray[np.float64]
    faces: NDArray[np.int64]
    cells: NDArray[np.int64]
    distances: NDArray[np.float64]
    areas: NDArray[np.float64]
    normals: NDArray[np.float64]
    face_centers: NDArray[np.float64]


def slab_thickness(grid: Grid, thickness: float | None) -> float:
    """The thickness [m] that turns a 2D grid into a slab (1.0 by default); 1.0 in 3D.

    Raises
    ------
    InvalidGeometryError
        If ``thickness`` is not a positive finite number, or is given for a 3D grid.
    """
    if grid.dim == 3:
        if thickness is not None:
            raise OptionError(
                f"thickness applies to 2D grids only (their cells become a slab of that "
                f"thickness); a 3D grid has its own volumes, got thickness={thickness!r}")
        return 1.0
    if thickness is None:
        return 1.0
    arr = np.asarray(thickness)
    if arr.ndim != 0 or arr.dtype.kind not in "iuf":
        raise OptionError(
            f"thickness must be one positive number [m], got {thickness!r}")
    value = float(arr)
    if not np.isfinite(value) or value <= 0:
        raise OptionError(f"thickness must be positive and finite [m], got {value}")
    return value


def cell_centers(grid: Grid, centers: str | ArrayLike = "sites") -> NDArray[np.float64]:
    """The cell centres a simulator export measures from.

    Parameters
    ----------
    grid : Grid
    centers : {"sites", "centroids"} or (num_cells, dim) array_like of float
        ``"sites"`` (default): ``grid.sites``, the generating points of a PEBI grid;
        ``"centroids"``: the cell centroids; or one point per cell.

    Raises
    ------
    InvalidGridError
        If ``centers="sites"`` and the grid has no sites (NaN, as for grids read from a
        file that does not store them), or the points are not finite.
    InvalidGeometryError
        If an array of the wrong shape is given.
    """
    if isinstance(centers, str):
        if centers == "sites":
            pts = np.asarray(grid.sites, dtype=np.float64)
            bad = ~np.all(np.isfinite(pts), axis=1)
            if bad.any():
                raise InvalidGridError(
                    f"the grid has no site for {int(bad.sum())} of its {grid.num_cells} "
                    f"cells (first: cell {int(np.flatnonzero(bad)[0])}, sites are NaN): the "
                    f"distances are measured from the sites of a PEBI grid; pass "
                    f"centers='centroids' to measure from the cell centroids instead")
            return pts
        if centers == "centroids":
            return np.asarray(grid.geometry.cell_centroids, dtype=np.float64)
        raise InvalidGeometryError(
            f"centers must be 'sites', 'centroids' or one point per cell, got {centers!r}")
    pts = np.asarray(centers, dtype=np.float64)
    if pts.shape != (grid.num_cells, grid.dim):
        raise InvalidGeometryError(
            f"centers must have shape (num_cells, dim) = ({grid.num_cells}, {grid.dim}), "
            f"got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InvalidGridError("centers must be finite, got NaN or infinite coordinates")
    return pts


def connections(grid: Grid, *, centers: str | ArrayLike = "sites",
                thickness: float | None = None) -> Connections:
    """Cells and interior faces of ``grid`` with the numbers a two-point scheme needs.

    Every interior face (both neighbours inside the domain) is one connection; boundary
    faces are none.  The distance of a centre ``c`` to face ``f`` is
    ``|(x_f - c) . n_f|``, with ``x_f`` the face centroid and ``n_f`` the unit normal:
    exact for planar faces (all 2D faces, the faces of PEBI and Cartesian grids).

    Parameters
    ----------
    grid : Grid
    centers : {"sites", "centroids"} or (num_cells, dim) array_like of float
        See :func:`cell_centers`.
    thickness : float, optional
        2D grids only: the slab thickness [m] (default 1).

    Returns
    -------
    Connections

    Raises
    ------
    InvalidGridError
        If the grid has no sites (``centers="sites"``), or a centre lies on a face or on
        the far side of it (signed distance <= 0): the centres are then not those of a
        PEBI grid of the cells (the message names the face and the cell).
    InvalidGeometryError
        If ``thickness`` is wrong (see :func:`slab_thickness`).

    Examples
    --------
    >>> from pebigrid.builders.cartesian import cartesian_grid_2d
    >>> c = connections(cartesian_grid_2d((2, 1), (2.0, 1.0)), thickness=3.0)
    >>> c.cells.tolist(), c.distances.tolist(), c.areas.tolist(), c.volumes.tolist()
    ([[0, 1]], [[0.5, 0.5]], [3.0], [3.0, 3.0])
    """
    if not isinstance(grid, Grid):
        raise TypeError(f"expected a pebigrid.Grid, got {type(grid).__name__}")
    h = slab_thickness(grid, thickness)
    pts = cell_centers(grid, centers)
    geo = grid.geometry
    faces = np.flatnonzero(np.all(grid.neighbors >= 0, axis=1)).astype(np.int64)
    cells = np.asarray(grid.neighbors[faces], dtype=np.int64)
    normals = np.asarray(geo.face_normals[faces], dtype=np.float64)
    xf = np.asarray(geo.face_centroids[faces], dtype=np.float64)
    d0 = np.einsum("ij,ij->i", xf - pts[cells[:, 0]], normals)
    d1 = np.einsum("ij,ij->i", pts[cells[:, 1]] - xf, normals)
    dist = np.column_stack([d0, d1])
    bad = ~(dist > 0)
    if bad.any():
        k, side = (int(v) for v in np.argwhere(bad)[0])
        f, c = int(faces[k]), int(cells[k, side])
        what = "site" if isinstance(centers, str) and centers == "sites" else "centre"
        raise InvalidGridError(
            f"the {what} of cell {c} lies on or beyond its face {f} (signed distance "
            f"{dist[k, side]:.3g} along the normal, expected > 0; {int(bad.any(axis=1).sum())}"
            f" faces like this): the {what}s are not those of a PEBI grid of these cells")
    areas = np.asarray(geo.face_areas[faces], dtype=np.float64) * h
    volumes = np.asarray(geo.cell_volumes, dtype=np.float64) * h
    return Connections(centers=pts, volumes=volumes, faces=faces, cells=cells,
                       distances=dist, areas=areas, normals=normals, face_centers=xf)
