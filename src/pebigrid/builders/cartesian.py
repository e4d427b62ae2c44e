"""Cartesian (structured) grids as :class:`~pebigrid.grid.Grid` objects.

These are the simplest grids that satisfy every convention of the package, which makes them
handy as reference grids in tests, as background grids and as examples.  The orientation
conventions are:

* a face's normal points from ``neighbors[:, 0]`` to ``neighbors[:, 1]``;
* interior faces point in the ``+x``, ``+y`` (and ``+z``) directions;
* boundary faces have their cell in column 0 and ``-1`` in column 1, so their normals point
  out of the domain (as MRST's ``upr`` grids, which put the 0 in the second column);
* in 2D the faces of each cell are listed counter-clockwise (bottom, right, top, left), so
  :attr:`Grid.cell_nodes` gives the cell's corners counter-clockwise;
* in 3D the nodes of each face are cyclic and the faces of each cell are listed
  ``x-, x+, y-, y+, z-, z+``.

``boundary_segment`` numbers the sides of the box: in 2D the edges of the counter-clockwise
rectangle ``origin, (x1, y0), (x1, y1), (x0, y1)`` (0 bottom, 1 right, 2 top, 3 left); in 3D
the six sides ``0 x-min, 1 x-max, 2 y-min, 3 y-max, 4 z-min, 5 z-max``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .._deprecation import renamed
from ..errors import InvalidGeometryError
from ..grid.core import Csr, Grid

__all__ = ["cartesian_grid_2d", "cartesian_grid_3d"]


def _check_box(shape: Sequence[int], size: Sequence[float], origin: Sequence[float],
               dim: int) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    shape_arr = np.asarray(shape)
    size_arr = np.asarray(size, dtype=np.float64)
    origin_arr = np.asarray(origin, dtype=np.float64)
    for name, arr in (("shape", shape_arr), ("size", size_arr), ("origin", origin_arr)):
        if arr.shape != (dim,):
            raise InvalidGeometryError(
                f"{name} must have {dim} entries for a {dim}D grid, got shape {arr.shape}")
    if not np.issubdtype(shape_arr.dtype, np.integer) or np.any(shape_arr < 1):
        raise InvalidGeometryError(
            f"shape must be {dim} positive integers (cells per axis), got {shape_arr.tolist()}")
    if not np.all(np.isfinite(size_arr)) or np.any(size_arr <= 0):
        raise InvalidGeometryError(
            f"size must be {dim} positive finite lengths, got {size_arr.tolist()}")
    if not np.all(np.isfinite(origin_arr)):
        raise InvalidGeometryError(f"origin must be finite, got {origin_arr.tolist()}")
    return shape_arr.astype(np.int64), size_arr, origin_arr


def _axis_coordinates(n: int, length: float, start: float) -> NDArray[np.float64]:
    """``n + 1`` node coordinates from ``start`` to exactly ``start + length``."""
    x = start + length * (np.arange(n + 1) / n)
    x[-1] = start + length
    return x


def _raveled_indices(mx: int, my: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Indices ``(i, j)`` of an ``mx`` by ``my`` array of entities, ``i`` fastest."""
    j, i = np.divmod(np.arange(mx * my, dtype=np.int64), mx)
    return i, j


def _outward_boundary(face_nodes: NDArray[np.int64], neighbors: NDArray[np.int64]) -> None:
    """In place: flip faces whose cell is in column 1 only, so that column 1 holds the -1."""
    flip = neighbors[:, 0] < 0
    neighbors[flip] = neighbors[flip, ::-1]
    face_nodes[flip] = face_nodes[flip, ::-1]


@renamed(size="domain_size")
def cartesian_grid_2d(shape: Sequence[int], domain_size: Sequence[float],
                      origin: Sequence[float] = (0.0, 0.0)) -> Grid:
    """Rectangular grid of ``nx`` by ``ny`` equal rectangles.

    Parameters
    ----------
    shape : (2,) sequence of int
        Number of cells ``(nx, ny)`` along x and y.
    domain_size : (2,) sequence of float [m]
        Physical size ``(lx, ly)`` of the whole domain (not of a cell), as MRST's
        ``cartGrid(celldim, physdim)``.
    origin : (2,) sequence of float [m], optional
        Lower-left corner of the domain.

    Returns
    -------
    Grid
        ``(nx + 1) * (ny + 1)`` nodes, numbered x fastest; ``nx * ny`` cells, numbered x
        fastest; first the ``(nx + 1) * ny`` faces normal to x, then the ``nx * (ny + 1)``
        faces normal to y.  Sites are the cell centres, ``kind`` is ``"cartesian_grid_2d"``.
        See the module docstring for the orientation conventions.

    Raises
    ------
    InvalidGeometryError
        If ``shape`` is not two positive integers or ``size`` not two positive lengths.

    See Also
    --------
    cartesian_grid_3d
    MRST's ``cartGrid``

    Examples
    --------
    >>> g = cartesian_grid_2d((3, 2), (3.0, 1.0))
    >>> g.num_cells, g.num_faces, g.num_nodes
    (6, 17, 12)
    >>> g.geometry.cell_volumes.tolist()
    [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
    >>> g.cell_nodes.row(0).tolist()  # counter-clockwise
    [0, 1, 5, 4]
    """
    (nx, ny), (lx, ly), (x0, y0) = _check_box(shape, domain_size, origin, 2)
    x = _axis_coordinates(nx, lx, x0)
    y = _axis_coordinates(ny, ly, y0)
    xx, yy = np.meshgrid(x, y, indexing="xy")  # (ny + 1, nx + 1): x fastest when raveled
    nodes = np.column_stack([xx.ravel(), yy.ravel()])

    def node(i: NDArray, j: NDArray) -> NDArray:
        return i + (nx + 1) * j

    def cell(i: NDArray, j: NDArray) -> NDArray:
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        return np.where(inside, i + nx * j, -1)

    # Faces normal to x: face (i, j) between cells (i-1, j) and (i, j); nodes from (i, j)
    # to (i, j+1) give the normal [dy, -dx] = +x.
    i, j = _raveled_indices(nx + 1, ny)
    fn_x = np.column_stack([node(i, j), node(i, j + 1)])
    nb_x = np.column_stack([cell(i - 1, j), cell(i, j)])
    bs_x = np.select([i == 0, i == nx], [3, 1], -1)
    # Faces normal to y: face (i, j) between cells (i, j-1) and (i, j); nodes from
    # (i+1, j) to (i, j) give the normal +y.
    i, j = _raveled_indices(nx, ny + 1)
    fn_y = np.column_stack([node(i + 1, j), node(i, j)])
    nb_y = np.column_stack([cell(i, j - 1), cell(i, j)])
    bs_y = np.select([j == 0, j == ny], [0, 2], -1)

    face_nodes = np.concatenate([fn_x, fn_y])
    neighbors = np.concatenate([nb_x, nb_y])
    _outward_boundary(face_nodes, neighbors)
    n_xfaces = (nx + 1) * ny

    # Faces of cell (i, j) counter-clockwise: bottom, right, top, left.
    i, j = _raveled_indices(nx, ny)
    xface = i + (nx + 1) * j
    yface = n_xfaces + i + nx * j
    cell_faces = np.column_stack([yface, xface + 1, yface + nx, xface])

    sites = np.column_stack([0.5 * (x[i] + x[i + 1]), 0.5 * (y[j] + y[j + 1])])
    return Grid(
        nodes=nodes,
        face_nodes=Csr(np.arange(0, 2 * face_nodes.shape[0] + 1, 2), face_nodes.ravel()),
        cell_faces=Csr(np.arange(0, cell_faces.size + 1, 4), cell_faces.ravel()),
        neighbors=neighbors,
        sites=sites,
        boundary_segment=np.concatenate([bs_x, bs_y]),
        kind="cartesian_grid_2d",
    )


@renamed(size="domain_size")
def cartesian_grid_3d(shape: Sequence[int], domain_size: Sequence[float],
                      origin: Sequence[float] = (0.0, 0.0, 0.0)) -> Grid:
    """Box grid of ``nx`` by ``ny`` by ``nz`` equal hexahedra.

    Parameters
    ----------
    shape : (3,) sequence of int
        Number of cells ``(nx, ny, nz)`` along x, y and z.
    domain_size : (3,) sequence of float [m]
        Physical size ``(lx, ly, lz)`` of the whole domain.
    origin : (3,) sequence of float [m], optional
        Corner of the domain with the smallest coordinates.

    Returns
    -------
    Grid
        Nodes and cells numbered x fastest, then y, then z; faces normal to x first, then
        those normal to y, then those normal to z, each group numbered x fastest.  Face
        nodes are cyclic with the right-hand normal from ``neighbors[:, 0]`` to
        ``neighbors[:, 1]``.  Sites are the cell centres, ``kind`` is
        ``"cartesian_grid_3d"``.  No axis is flipped: z is whatever the caller's z is
        (MRST's z points down).

    Raises
    ------
    InvalidGeometryError
        If ``shape`` is not three positive integers or ``size`` not three positive lengths.

    See Also
    --------
    cartesian_grid_2d
    MRST's ``cartGrid``

    Examples
    --------
    >>> g = cartesian_grid_3d((2, 2, 2), (1.0, 1.0, 1.0))
    >>> g.num_cells, g.num_faces, g.num_nodes
    (8, 36, 27)
    >>> round(float(g.geometry.cell_volumes.sum()), 12)
    1.0
    >>> g.face_nodes.row(1).tolist(), g.neighbors[1].tolist()  # cyclic, normal +x
    ([1, 4, 13, 10], [0, 1])
    >>> g.face_nodes.row(0).tolist(), g.neighbors[0].tolist()  # boundary: normal -x, out
    ([9, 12, 3, 0], [0, -1])
    """
    (nx, ny, nz), (lx, ly, lz), (x0, y0, z0) = _check_box(shape, domain_size, origin, 3)
    x = _axis_coordinates(nx, lx, x0)
    y = _axis_coordinates(ny, ly, y0)
    z = _axis_coordinates(nz, lz, z0)
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")  # raveled: x fastest, then y, then z
    nodes = np.column_stack([xx.ravel(), yy.ravel(), zz.ravel()])

    def node(i: NDArray, j: NDArray, k: NDArray) -> NDArray:
        return i + (nx + 1) * (j + (ny + 1) * k)

    def cell(i: NDArray, j: NDArray, k: NDArray) -> NDArray:
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny) & (k >= 0) & (k < nz)
        return np.where(inside, i + nx * (j + ny * k), -1)

    def index_grid(mx: int, my: int, mz: int) -> tuple[NDArray, NDArray, NDArray]:
        k, j, i = np.meshgrid(np.arange(mz), np.arange(my), np.arange(mx), indexing="ij")
        return i.ravel(), j.ravel(), k.ravel()

    # Normal +x: (j,k) -> (j+1,k) -> (j+1,k+1) -> (j,k+1), since e_y x e_z = e_x.
    i, j, k = index_grid(nx + 1, ny, nz)
    fn_x = np.column_stack([node(i, j, k), node(i, j + 1, k), node(i, j + 1, k + 1),
                            node(i, j, k + 1)])
    nb_x = np.column_stack([cell(i - 1, j, k), cell(i, j, k)])
    bs_x = np.select([i == 0, i == nx], [0, 1], -1)
    # Normal +y: (i,k) -> (i,k+1) -> (i+1,k+1) -> (i+1,k), since e_z x e_x = e_y.
    i, j, k = index_grid(nx, ny + 1, nz)
    fn_y = np.column_stack([node(i, j, k), node(i, j, k + 1), node(i + 1, j, k + 1),
                            node(i + 1, j, k)])
    nb_y = np.column_stack([cell(i, j - 1, k), cell(i, j, k)])
    bs_y = np.select([j == 0, j == ny], [2, 3], -1)
    # Normal +z: (i,j) -> (i+1,j) -> (i+1,j+1) -> (i,j+1), since e_x x e_y = e_z.
    i, j, k = index_grid(nx, ny, nz + 1)
    fn_z = np.column_stack([node(i, j, k), node(i + 1, j, k), node(i + 1, j + 1, k),
                            node(i, j + 1, k)])
    nb_z = np.column_stack([cell(i, j, k - 1), cell(i, j, k)])
    bs_z = np.select([k == 0, k == nz], [4, 5], -1)

    face_nodes = np.concatenate([fn_x, fn_y, fn_z])
    neighbors = np.concatenate([nb_x, nb_y, nb_z])
    _outward_boundary(face_nodes, neighbors)

    n_x = (nx + 1) * ny * nz
    n_y = nx * (ny + 1) * nz
    i, j, k = index_grid(nx, ny, nz)
    xface = i + (nx + 1) * (j + ny * k)
    yface = n_x + i + nx * (j + (ny + 1) * k)
    zface = n_x + n_y + i + nx * (j + ny * k)
    cell_faces = np.column_stack([xface, xface + 1, yface, yface + nx, zface,
                                  zface + nx * ny])

    sites = np.column_stack([0.5 * (x[i] + x[i + 1]), 0.5 * (y[j] + y[j + 1]),
                             0.5 * (z[k] + z[k + 1])])
    return Grid(
        nodes=nodes,
        face_nodes=Csr(np.arange(0, face_nodes.size + 1, 4), face_nodes.ravel()),
        cell_faces=Csr(np.arange(0, cell_faces.size + 1, 6), cell_faces.ravel()),
        neighbors=neighbors,
        sites=sites,
        boundary_segment=np.concatenate([bs_x, bs_y, bs_z]),
        kind="cartesian_grid_3d",
    )
