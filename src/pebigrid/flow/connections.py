"""Two-point connections of a grid, as finite-volume simulators read them.

:func:`connections` is public (``pebigrid.connections``): any finite-volume code can take
the cell pairs, face areas, centre-to-face distances, transmissibilities and the labelled
boundary faces from it.  The writers use it too: TOUGH's ``MESH`` and PFLOTRAN's explicit unstructured grid (and, through the cell centres,
MODFLOW's DISV) describe a grid by its cells (a centre and a volume) and the connections
between them (the interface area and the distances of the two centres to the interface).
This module computes those numbers once, for every writer and for users.

On a PEBI grid the natural cell centre is the *site*: every interior face lies on the
bisector of the two sites it separates, so the segment between the sites is orthogonal to
the face and the distance of each site to the face plane (or line, in 2D) is exactly half
of it.  That is what makes the two-point flux exact on these grids; measured from the
centroids (as toughio's mesh writer does, from vertex means) the orthogonality is lost.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidGeometryError, InvalidGridError, OptionError
from ..grid.core import Grid

__all__ = ["BoundaryFaces", "Connections", "cell_centers", "connections",
           "permeability_tensors", "slab_thickness"]


@dataclass(frozen=True)
class BoundaryFaces:
    """The faces on the domain boundary, as a simulator sets boundary conditions on them.

    Attributes
    ----------
    faces : (b,) ndarray of int64
        The boundary faces (one neighbour is -1), in increasing order.
    cells : (b,) ndarray of int64
        The cell inside the domain of each face.
    segment : (b,) ndarray of int64
        ``G.boundary_segment`` of each face: the edge of the boundary polygon (2D) or the
        side (3D; for layered grids the outline's edges, then top and bottom) it lies on,
        the label boundary conditions are set by.
    areas : (b,) ndarray of float
        Face areas; 2D face lengths times the thickness.
    normals : (b, dim) ndarray of float
        Unit normals pointing out of the domain.
    face_centers : (b, dim) ndarray of float
        Face centroids.
    distances : (b,) ndarray of float
        Signed distance of the cell's centre to the face plane along the outward normal
        (positive when the centre is inside; a site may lie outside its cell at a reflex
        corner of a clipped grid, then it is <= 0).
    points : (b, dim) ndarray of float
        The foot of the perpendicular from the cell's centre to the face plane: a pressure
        (or temperature) given *there* makes the two-point boundary flux exact for a
        linear field.
    transmissibilities : (b,) ndarray of float
        ``areas * k / distances`` with ``k = n . K n`` of the cell (NaN where the
        distance is <= 0): the flux out of the domain is ``T (p_cell - p_boundary)``.
    vertical : {"elevation", "depth"}
        What the grid's z means (``G.info["vertical"]``, elevation unless the builder says
        depth, as layered grids do): it tells :meth:`where` which side is the top.
    """

    faces: NDArray[np.int64]
    cells: NDArray[np.int64]
    segment: NDArray[np.int64]
    areas: NDArray[np.float64]
    normals: NDArray[np.float64]
    face_centers: NDArray[np.float64]
    distances: NDArray[np.float64]
    points: NDArray[np.float64]
    transmissibilities: NDArray[np.float64]
    vertical: str = "elevation"

    def where(self, which: Any = True) -> NDArray[np.int64]:
        """Positions, into these arrays, of the boundary faces ``which`` selects.

        Every writer that sets boundary conditions (TOUGH boundary elements, PFLOTRAN
        boundary regions, MODFLOW CHD cells) selects its faces with this.

        Parameters
        ----------
        which : bool, int, str, (b,) array_like of bool, or sequence of int and str
            ``True`` or ``"all"``: every boundary face; ``False`` or ``None``: none; an
            int: the faces of that boundary segment (``segment``: the edge of the 2D
            outline, the side of a 3D box, for layered grids the outline's edges then
            top and bottom); ``"top"``, ``"bottom"``, ``"sides"`` (3D): the faces whose
            outward normal points up (within 60 degrees), down, or neither, "up" being
            +z or, on grids whose z is depth, -z; a boolean mask over the boundary
            faces; or a sequence of labels and names, whose faces are joined.  A label may
            be given as text (``"3"``), as the keys of a case file's tables are.

        Returns
        -------
        ndarray of int64
            Increasing positions ``k``: face ``faces[k]`` of cell ``cells[k]``.

        Raises
        ------
        OptionError
            For an unknown name, a label no boundary face carries, "top" in 2D, or a
            mask of the wrong length.

        Examples
        --------
        >>> from pebigrid.builders.cartesian import cartesian_grid_3d
        >>> b = connections(cartesian_grid_3d((2, 2, 2), (2.0, 2.0, 2.0))).boundary
        >>> b.where("top").size, b.where([0, 1]).size, b.where(True).size
        (4, 8, 24)
        """
        b = self.faces.size
        if which is None or which is False:
            return np.zeros(0, dtype=np.int64)
        if which is True or (isinstance(which, str) and which == "all"):
            return np.arange(b, dtype=np.int64)
        arr = np.asarray(which, dtype=object) if not isinstance(which, str) else None
        if arr is not None and arr.ndim == 1 and arr.size and all(
                isinstance(v, (bool, np.bool_)) for v in arr.tolist()):
            if arr.size != b:
                raise OptionError(
                    f"a boundary mask needs one value per boundary face ({b}), got "
                    f"{arr.size}")
            return np.flatnonzero(arr.astype(bool)).astype(np.int64)
        items = [which] if isinstance(which, (str, int, np.integer)) else list(which)
        keep = np.zeros(b, dtype=bool)
        for item in items:
            keep |= self._one(item)
        return np.flatnonzero(keep).astype(np.int64)

    def _one(self, item: Any) -> NDArray[np.bool_]:
        if isinstance(item, str) and item.strip().lstrip("-").isdigit():
            item = int(item)   # a label written as text (TOML keys are strings)
        if isinstance(item, str):
            names = ("top", "bottom", "sides", "all")
            if item not in names:
                raise OptionError(
                    f"a boundary is a segment label (int) or one of {', '.join(names)}, got "
                    f"{item!r}")
            if item == "all":
                return np.ones(self.faces.size, dtype=bool)
            if self.normals.shape[1] != 3:
                raise OptionError(
                    f"boundary {item!r} needs a 3D grid; select the edges of a 2D grid by "
                    f"their segment labels")
            up = self.normals[:, 2] * (-1.0 if self.vertical == "depth" else 1.0)
            return {"top": up > 0.5, "bottom": up < -0.5,
                    "sides": np.abs(up) <= 0.5}[item]
        if isinstance(item, (int, np.integer)) and not isinstance(item, bool):
            mask = self.segment == int(item)
            if not mask.any():
                labels = np.unique(self.segment).tolist()
                shown = labels if len(labels) <= 12 else labels[:12] + ["..."]
                raise OptionError(
                    f"no boundary face carries segment label {int(item)}; the labels are "
                    f"{shown}")
            return mask
        raise OptionError(
            f"a boundary is True, a segment label (int), 'top', 'bottom', 'sides', a "
            f"boolean mask or a sequence of labels, got {item!r}")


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
    fault : (m,) ndarray of int64
        ``G.face_constraint`` of each connection: the fault or fracture the face lies on
        (its index in the list given to the builder), -1 for none; multiply those
        transmissibilities to model a sealing fault.
    half_transmissibilities : (m, 2) ndarray of float
        ``areas * k_i / distances[:, i]``, ``k_i = n . K_i n`` the permeability of each
        cell across the face.
    transmissibilities : (m,) ndarray of float
        The two-point transmissibility ``1 / (1 / t_0 + 1 / t_1)`` [m^3 with K in m^2]:
        the flux from ``cells[:, 0]`` to ``cells[:, 1]`` is ``T (p_0 - p_1)`` (divide by
        the viscosity).
    boundary : BoundaryFaces
        The faces on the domain boundary.
    """

    centers: NDArray[np.float64]
    volumes: NDArray[np.float64]
    faces: NDArray[np.int64]
    cells: NDArray[np.int64]
    distances: NDArray[np.float64]
    areas: NDArray[np.float64]
    normals: NDArray[np.float64]
    face_centers: NDArray[np.float64]
    fault: NDArray[np.int64]
    half_transmissibilities: NDArray[np.float64]
    transmissibilities: NDArray[np.float64]
    boundary: BoundaryFaces

    @property
    def num_connections(self) -> int:
        """Number of connections (interior faces)."""
        return int(self.faces.size)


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


def permeability_tensors(grid: Grid, permeability: ArrayLike = 1.0) -> NDArray[np.float64]:
    """The permeability of every cell as a (num_cells, dim, dim) tensor.

    Parameters
    ----------
    grid : Grid
    permeability : float or array_like of float [m^2, or any unit]
        One of: a number (isotropic, every cell); ``(num_cells,)`` (isotropic per cell);
        ``(num_cells, dim)`` (the diagonal ``kx, ky[, kz]`` per cell, as MRST's
        ``rock.perm`` with ``dim`` columns); ``(num_cells, dim, dim)`` (full symmetric
        tensors); or ``(dim,)`` / ``(dim, dim)`` for one tensor in every cell (where the
        shapes coincide, the per-cell reading wins).

    Raises
    ------
    OptionError
        If the shape is none of these, a value is not finite, or a tensor is not
        symmetric positive definite (the message names the first bad cell).

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> permeability_tensors(example_grid_2d(2, 1), [[1.0, 2.0], [3.0, 4.0]])[1].tolist()
    [[3.0, 0.0], [0.0, 4.0]]
    """
    nc, dim = grid.num_cells, grid.dim
    try:
        k = np.asarray(permeability, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise OptionError(f"permeability must be numbers, got {permeability!r}") from err
    eye = np.eye(dim)
    if k.ndim == 0:
        out = np.broadcast_to(k * eye, (nc, dim, dim))
    elif k.ndim == 1 and k.shape[0] == nc:
        out = k[:, None, None] * eye
    elif k.shape == (dim,):
        out = np.broadcast_to(np.diag(k), (nc, dim, dim))
    elif k.shape == (nc, dim):
        out = k[:, :, None] * eye
    elif k.shape == (dim, dim):
        out = np.broadcast_to(k, (nc, dim, dim))
    elif k.shape == (nc, dim, dim):
        out = k
    else:
        raise OptionError(
            f"permeability must be a number, one per cell ({nc},), a diagonal per cell "
            f"({nc}, {dim}) or a tensor per cell ({nc}, {dim}, {dim}), got shape {k.shape}")
    out = np.ascontiguousarray(out, dtype=np.float64)
    if not np.isfinite(out).all():
        raise OptionError("permeability must be finite, got NaN or infinite values")
    if not np.allclose(out, out.transpose(0, 2, 1), rtol=1e-12, atol=0.0):
        bad = int(np.flatnonzero(~np.isclose(out, out.transpose(0, 2, 1), rtol=1e-12,
                                             atol=0.0).all(axis=(1, 2)))[0])
        raise OptionError(f"the permeability tensor of cell {bad} is not symmetric")
    if nc:
        low = np.linalg.eigvalsh(out).min(axis=1)
        if (low <= 0).any():
            bad = int(np.flatnonzero(low <= 0)[0])
            raise OptionError(
                f"permeability must be positive (definite), got {low[bad]:.3g} as the "
                f"smallest eigenvalue in cell {bad} ({int((low <= 0).sum())} cells like this)")
    return out


def _normal_permeability(k: NDArray, cells: NDArray, normals: NDArray) -> NDArray:
    """``n . K n`` of ``cells`` across faces with unit ``normals``."""
    return np.einsum("ij,ijk,ik->i", normals, k[cells], normals)


def connections(grid: Grid, *, permeability: ArrayLike = 1.0,
                centers: str | ArrayLike = "sites",
                thickness: float | None = None) -> Connections:
    """Cells and faces of ``grid`` with the numbers a two-point flux scheme needs.

    Every interior face (both neighbours inside the domain) is one connection; the faces
    on the domain boundary are in ``.boundary``.  The distance of a centre ``c`` to face
    ``f`` is ``|(x_f - c) . n_f|``, with ``x_f`` the face centroid and ``n_f`` the unit
    normal: exact for planar faces (all 2D faces, the faces of PEBI and Cartesian grids).

    Measured from the sites (the default) the transmissibilities are exact on a PEBI grid:
    every interior face lies on the perpendicular bisector of its two sites, so the flux
    ``T (p_0 - p_1)`` of a linear pressure field is its exact flux through the face, and a
    two-point solve reproduces linear fields to round-off (with boundary values given at
    ``boundary.points``).  From the centroids (MRST's ``computeTrans`` choice) this holds
    only where the grid happens to be orthogonal.

    Parameters
    ----------
    grid : Grid
    permeability : float or array_like of float, default 1
        See :func:`permeability_tensors`.  A tensor enters as ``n . K n`` across each face
        (the K-orthogonal two-point approximation; exact when ``K n`` is parallel to
        ``n``, as for isotropic cells).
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
        If the grid has no sites (``centers="sites"``), or a centre lies on an interior
        face or on the far side of it (signed distance <= 0): the centres are then not
        those of a PEBI grid of the cells (the message names the face and the cell).
    OptionError
        If ``permeability`` or ``thickness`` is wrong.

    Examples
    --------
    A two-point solve of a linear pressure field, exact to round-off on a PEBI grid:

    >>> import numpy as np, scipy.sparse as sp, scipy.sparse.linalg as spla
    >>> from pebigrid.testing import example_grid_2d
    >>> grid = example_grid_2d(6, 4)
    >>> c = connections(grid, permeability=1e-13)
    >>> b, n, (i, j), t = c.boundary, grid.num_cells, c.cells.T, c.transmissibilities
    >>> A = sp.csr_matrix((np.r_[t, t, -t, -t], (np.r_[i, j, i, j], np.r_[i, j, j, i])),
    ...                   shape=(n, n)) + sp.diags(np.bincount(b.cells,
    ...                   b.transmissibilities, n))
    >>> p_exact = lambda x: 2e5 + 1e3 * (x @ [1.0, 0.37])
    >>> q = np.bincount(b.cells, b.transmissibilities * p_exact(b.points), n)
    >>> p = spla.spsolve(A.tocsc(), q)
    >>> bool(np.abs(p - p_exact(grid.sites)).max() < 1e-8)
    True
    """
    if not isinstance(grid, Grid):
        raise TypeError(f"expected a pebigrid.Grid, got {type(grid).__name__}")
    h = slab_thickness(grid, thickness)
    pts = cell_centers(grid, centers)
    kt = permeability_tensors(grid, permeability)
    geo = grid.geometry
    nb = grid.neighbors
    faces = np.flatnonzero(np.all(nb >= 0, axis=1)).astype(np.int64)
    cells = np.asarray(nb[faces], dtype=np.int64)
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
    half = np.column_stack([
        areas * _normal_permeability(kt, cells[:, 0], normals) / d0,
        areas * _normal_permeability(kt, cells[:, 1], normals) / d1])
    trans = 1.0 / (1.0 / half[:, 0] + 1.0 / half[:, 1])
    return Connections(centers=pts, volumes=volumes, faces=faces, cells=cells,
                       distances=dist, areas=areas, normals=normals, face_centers=xf,
                       fault=np.asarray(grid.face_constraint[faces], dtype=np.int64),
                       half_transmissibilities=half, transmissibilities=trans,
                       boundary=_boundary_faces(grid, pts, kt, h))


def _boundary_faces(grid: Grid, pts: NDArray, kt: NDArray, h: float) -> BoundaryFaces:
    geo = grid.geometry
    nb = grid.neighbors
    faces = np.flatnonzero((nb < 0).any(axis=1) & (nb >= 0).any(axis=1)).astype(np.int64)
    inside_first = nb[faces, 0] >= 0
    cells = np.where(inside_first, nb[faces, 0], nb[faces, 1]).astype(np.int64)
    sign = np.where(inside_first, 1.0, -1.0)[:, None]
    normals = np.asarray(geo.face_normals[faces], dtype=np.float64) * sign
    xf = np.asarray(geo.face_centroids[faces], dtype=np.float64)
    dist = np.einsum("ij,ij->i", xf - pts[cells], normals)
    areas = np.asarray(geo.face_areas[faces], dtype=np.float64) * h
    with np.errstate(divide="ignore", invalid="ignore"):
        trans = np.where(dist > 0,
                         areas * _normal_permeability(kt, cells, normals) / dist, np.nan)
    return BoundaryFaces(faces=faces, cells=cells,
                         segment=np.asarray(grid.boundary_segment[faces], dtype=np.int64),
                         areas=areas, normals=normals, face_centers=xf, distances=dist,
                         points=pts[cells] + dist[:, None] * normals,
                         transmissibilities=trans,
                         vertical=str(grid.info.get("vertical", "elevation")))
