"""Well completion tables: the cells a well path perforates, in order, with the length
and direction of the path in each and Peaceman's well index.

A simulator models a well as a set of completions (perforated cells), each with a *well
index* ``WI`` relating the flow rate to the pressure difference between the well bore and
the cell, ``q = WI * lambda * (p_cell - p_well)``.  :func:`well_completions` computes
them as MRST's ``addWell`` does (``computeWellIndex``, two-point inner product):

* the cell's extents ``dx, dy`` are those of its bounding box, ``dz = volume / (dx dy)``
  in 3D (MRST's ``cellDims``); in 2D the slab ``thickness`` (default 1, as MRST);
* per axis ``a`` the equivalent radius ``r_e = 0.28 sqrt(d1^2 sqrt(k2/k1) + d2^2
  sqrt(k1/k2)) / ((k2/k1)^(1/4) + (k1/k2)^(1/4))`` over the two other axes, and
  ``WI_a = 2 pi sqrt(k1 k2) L_a / (ln(r_e / r_w) + skin)``;
* 3D: ``WI = sqrt(sum_a WI_a^2)`` with ``L_a`` the length of the path in the cell
  projected on axis ``a`` (``addWell``'s ``lineSegments``); a vertical path through the
  whole height of a box cell gives exactly ``addWell``'s default ``'Dir', 'z'`` index.
  2D: the vertical index ``WI_z`` with ``L_z`` the thickness, for every cell the path
  passes (a 2D well is a vertical well through the slab).

The permeability enters through its diagonal ``kx, ky, kz`` (as MRST's ``permDiag``).

The path is clipped against each cell's face planes, which is exact for convex cells
(PEBI and Cartesian cells; layered cells whose top and bottom are planar).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._options import numbers
from ..errors import InvalidGeometryError, InvalidGridError, OptionError
from ..grid.core import Grid
from ..grid.vertical import grid_vertical
from .connections import permeability_tensors, slab_thickness

__all__ = ["WellCompletion", "peaceman_well_index", "per_well", "vertical_well",
           "well_completions", "write_completions_csv"]

#: MRST's well constant for the two-point inner product: r_e = 2 * 0.14 * ...
_WELL_CONSTANT = 0.14


@dataclass(frozen=True)
class WellCompletion:
    """The completions of one well: one row per perforated cell, in order along the path.

    Attributes
    ----------
    name : str
    cells : (n,) ndarray of int64
        The cells the path passes through, ordered by where it first enters them (a cell
        the path enters twice is listed once, with both stretches' lengths summed).
    lengths : (n,) ndarray of float [m]
        Length of the path inside each cell (2D: of the path in the plane; 0 for a
        point well).
    segments : (n, dim) ndarray of float [m]
        The path inside each cell projected on the axes, ``|dx|, |dy|[, |dz|]`` summed
        over its pieces (MRST's ``lineSegments``).
    directions : (n, dim) ndarray of float
        Unit vector of the path through each cell (from where it enters to where it
        leaves; NaN for a point well).
    depth_from, depth_to : (n,) ndarray of float [m]
        Measured depth (length along the path from its first point) where the path
        enters and leaves each cell.
    well_index : (n,) ndarray of float [m^3 with K in m^2]
        Peaceman's well index of each completion (see the module notes).
    radius : float [m]
        Well-bore radius the index was computed for.
    cell_dims : (n, 3) ndarray of float [m]
        The ``dx, dy, dz`` of MRST's ``cellDims`` the index used.
    """

    name: str
    cells: NDArray[np.int64]
    lengths: NDArray[np.float64]
    segments: NDArray[np.float64]
    directions: NDArray[np.float64]
    depth_from: NDArray[np.float64]
    depth_to: NDArray[np.float64]
    well_index: NDArray[np.float64]
    radius: float
    cell_dims: NDArray[np.float64]

    @property
    def num_completions(self) -> int:
        return int(self.cells.size)


def vertical_well(grid: Grid, xy: ArrayLike, top: float | None = None,
                  bottom: float | None = None) -> NDArray[np.float64]:
    """A vertical path at ``xy`` through a 3D grid, from ``top`` to ``bottom``.

    Parameters
    ----------
    grid : Grid
        A 3D grid.
    xy : (2,) array_like of float [m]
    top, bottom : float, optional
        The ``z`` where the path starts and ends; default the top and the bottom of the
        grid: on grids whose z is depth (layered grids, ``G.info["vertical"] ==
        "depth"``) the smallest and the largest ``z`` of the nodes, otherwise (z is
        elevation) the largest and the smallest.  The path runs down either way.

    Returns
    -------
    (2, 3) ndarray of float

    Examples
    --------
    >>> from pebigrid.builders.cartesian import cartesian_grid_3d
    >>> vertical_well(cartesian_grid_3d((2, 2, 3), (2.0, 2.0, 3.0)), (0.5, 0.5)).tolist()
    [[0.5, 0.5, 3.0], [0.5, 0.5, 0.0]]
    """
    if grid.dim != 3:
        raise InvalidGridError(f"vertical_well needs a 3D grid, got dim={grid.dim}")
    p = np.asarray(xy, dtype=np.float64)
    if p.shape != (2,) or not np.isfinite(p).all():
        raise InvalidGeometryError(f"xy must be one finite point (x, y), got {xy!r}")
    z = grid.nodes[:, 2]
    high, low = (float(z.min()), float(z.max())) if grid_vertical(grid) == "depth" \
        else (float(z.max()), float(z.min()))
    z0 = high if top is None else float(top)
    z1 = low if bottom is None else float(bottom)
    return np.array([[p[0], p[1], z0], [p[0], p[1], z1]])


# --------------------------------------------------------------------------- paths
def _cell_boxes(grid: Grid) -> tuple[NDArray, NDArray]:
    cn = grid.cell_nodes
    pts = grid.nodes[cn.indices]
    start = cn.indptr[:-1]
    return np.minimum.reduceat(pts, start, axis=0), np.maximum.reduceat(pts, start, axis=0)


def _outward(grid: Grid) -> tuple[NDArray, NDArray, NDArray]:
    """Per (cell, face) entry of ``cell_faces``: the cell, the face's outward unit normal
    and its centroid."""
    cf = grid.cell_faces
    cell = cf.row_of_entry
    f = cf.indices
    sign = np.where(grid.neighbors[f, 0] == cell, 1.0, -1.0)
    geo = grid.geometry
    return cell, geo.face_normals[f] * sign[:, None], geo.face_centroids[f]


def _path_pieces(grid: Grid, path: NDArray, boxes, faces):
    """``(cell, md_from, md_to, vector)`` of every stretch of ``path`` inside a cell."""
    lo, hi = boxes
    cell_of, normal, centre = faces
    scale = float(np.max(hi - lo)) if lo.size else 1.0
    tol = 1e-9 * max(scale, 1e-300)
    out_cell, out_a, out_b, out_vec = [], [], [], []
    md = 0.0
    for a, b in zip(path[:-1], path[1:]):
        d = b - a
        length = float(np.linalg.norm(d))
        if length == 0.0:
            continue
        seg_lo, seg_hi = np.minimum(a, b) - tol, np.maximum(a, b) + tol
        cand = np.flatnonzero(np.all((lo <= seg_hi) & (hi >= seg_lo), axis=1))
        if cand.size:
            mask = np.zeros(grid.num_cells, bool)
            mask[cand] = True
            e = np.flatnonzero(mask[cell_of])
            num = np.einsum("ij,ij->i", normal[e], centre[e] - a)
            den = normal[e] @ d
            with np.errstate(divide="ignore", invalid="ignore"):
                t = num / den
            t_lo = np.zeros(grid.num_cells)
            t_hi = np.ones(grid.num_cells)
            np.maximum.at(t_lo, cell_of[e], np.where(den < 0, t, -np.inf))
            np.minimum.at(t_hi, cell_of[e], np.where(den > 0, t, np.inf))
            # a face parallel to the segment: outside if the segment lies beyond it
            away = (den == 0) & (num < -tol)
            t_hi[cell_of[e][away]] = -np.inf
            keep = cand[(t_hi[cand] - t_lo[cand]) * length > tol]
            order = np.argsort(t_lo[keep], kind="stable")
            keep = keep[order]
            out_cell.append(keep)
            out_a.append(md + t_lo[keep] * length)
            out_b.append(md + t_hi[keep] * length)
            out_vec.append((t_hi[keep] - t_lo[keep])[:, None] * d)
        md += length
    if not out_cell:
        e = np.empty(0)
        return e.astype(np.int64), e, e, np.empty((0, grid.dim))
    return (np.concatenate(out_cell).astype(np.int64), np.concatenate(out_a),
            np.concatenate(out_b), np.concatenate(out_vec))


def _point_cell(grid: Grid, point: NDArray, faces) -> int:
    cell_of, normal, centre = faces
    lo, hi = _cell_boxes(grid)
    scale = float(np.max(hi - lo)) if lo.size else 1.0
    dist = np.einsum("ij,ij->i", normal, point - centre)  # > 0: beyond the face
    worst = np.full(grid.num_cells, -np.inf)
    np.maximum.at(worst, cell_of, dist)
    inside = np.flatnonzero(worst <= 1e-9 * scale)
    return int(inside[0]) if inside.size else -1


# --------------------------------------------------------------------------- index
def peaceman_well_index(cell_dims: ArrayLike, permeability: ArrayLike, segments: ArrayLike,
                        radius: float | ArrayLike = 0.1, skin: float | ArrayLike = 0.0,
                        *, _where=None) -> NDArray[np.float64]:
    """Peaceman's well index of completions, as MRST's ``computeWellIndex`` (TPFA).

    Parameters
    ----------
    cell_dims : (n, 3) array_like of float [m]
        ``dx, dy, dz`` of each cell (MRST's ``cellDims``).
    permeability : (n, 3) array_like of float
        ``kx, ky, kz`` of each cell.
    segments : (n, 3) array_like of float [m]
        Length of the well in each cell projected on the axes; ``(0, 0, dz)`` is MRST's
        ``'Dir', 'z'`` through the whole cell.
    radius : float or (n,) array_like [m], default 0.1
    skin : float or (n,) array_like, default 0

    Returns
    -------
    (n,) ndarray of float
        ``sqrt(sum_a WI_a^2)``, ``WI_a = 2 pi sqrt(k1 k2) L_a / (ln(r_e,a / r) + skin)``.

    Raises
    ------
    OptionError
        If an index is not positive and finite: the equivalent radius is below the
        well radius (the cell is too small for the well) or the skin is too negative.

    Examples
    --------
    A 10 m cube cell of 100 mD, fully penetrated vertically, r = 0.1 m:

    >>> k = 100 * 9.869233e-16
    >>> wi = peaceman_well_index([[10, 10, 10]], [[k, k, k]], [[0, 0, 10]])
    >>> round(float(wi[0] / k), 4)      # 2 pi 10 / ln(0.198 * 10 / 0.1)
    21.0447
    """
    dims = np.atleast_2d(np.asarray(cell_dims, dtype=np.float64))
    k = np.atleast_2d(np.asarray(permeability, dtype=np.float64))
    seg = np.atleast_2d(np.asarray(segments, dtype=np.float64))
    n = dims.shape[0]
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    s = np.broadcast_to(np.asarray(skin, dtype=np.float64), (n,))
    if (r <= 0).any() or not np.isfinite(r).all():
        raise OptionError(f"the well radius must be positive and finite [m], got {radius!r}")
    total = np.zeros(n)
    for axis, (i, j) in enumerate(((1, 2), (0, 2), (0, 1))):
        d1, d2, k1, k2 = dims[:, i], dims[:, j], k[:, i], k[:, j]
        k21, k12 = k2 / k1, k1 / k2
        re = (2 * _WELL_CONSTANT * np.sqrt(d1 ** 2 * np.sqrt(k21) + d2 ** 2 * np.sqrt(k12))
              / (k21 ** 0.25 + k12 ** 0.25))
        with np.errstate(divide="ignore", invalid="ignore"):
            wi = 2 * np.pi * np.sqrt(k1 * k2) * seg[:, axis] / (np.log(re / r) + s)
        wi = np.where(seg[:, axis] == 0, 0.0, wi)
        if not (np.isfinite(wi).all() and (wi >= 0).all()):
            bad = int(np.flatnonzero(~(np.isfinite(wi) & (wi >= 0)))[0])
            where = f"completion {bad}" if _where is None else _where(bad)
            raise OptionError(
                f"{where}: the well index is not positive: its equivalent "
                f"radius r_e = {re[bad]:.4g} m (from the cell extents {dims[bad].tolist()})"
                f" against the well radius {r[bad]:.4g} m and skin {s[bad]:.4g} gives "
                f"ln(r_e / r) + skin = {np.log(re[bad] / r[bad]) + s[bad]:.4g}; use a "
                f"smaller radius or larger cells at the well")
        total += wi ** 2
    return np.sqrt(total)


def _mrst_cell_dims(grid: Grid, cells: NDArray, boxes, thickness: float) -> NDArray:
    lo, hi = boxes
    ext = hi[cells] - lo[cells]
    dims = np.empty((cells.size, 3))
    dims[:, :2] = ext[:, :2]
    if grid.dim == 3:
        dims[:, 2] = grid.geometry.cell_volumes[cells] / (dims[:, 0] * dims[:, 1])
    else:
        dims[:, 2] = thickness
    return dims


# --------------------------------------------------------------------------- table
def _well_list(grid: Grid, wells, names):
    if wells is None:
        wells = grid.info.get("well_paths")
        if wells is None:
            raise InvalidGridError(
                "the grid records no well paths (G.info['well_paths'], set by the builders "
                "that take cell_constraints); pass wells= (one polyline or point each)")
    if isinstance(wells, np.ndarray) and wells.ndim == 2 and wells.shape[1] == grid.dim:
        wells = [wells]
    wells = list(wells)
    if names is None:
        recorded = grid.info.get("well_names")
        names = (list(recorded) if recorded is not None and len(recorded) == len(wells)
                 else [f"W{i + 1}" for i in range(len(wells))])
    names = [str(n) for n in names]
    if len(names) != len(wells):
        raise OptionError(f"names has {len(names)} entries for {len(wells)} wells")
    paths = []
    for i, w in enumerate(wells):
        if w is None:
            raise InvalidGeometryError(
                f"well {i} ({names[i]!r}) has no path in this grid (a 2D well path of the "
                f"areal grid has no trajectory in the layered grid): pass wells=")
        p = np.asarray(w, dtype=np.float64)
        if grid.dim == 3 and p.shape in ((2,), (1, 2)):
            if not np.isfinite(p).all():
                raise InvalidGeometryError(f"well {i} ({names[i]!r}) has NaN or infinite "
                                           f"coordinates")
            p = vertical_well(grid, p.ravel())  # (x, y): vertical through the grid
        if p.ndim == 1:
            p = p[None, :]
        if p.ndim != 2 or p.shape[1] != grid.dim or p.shape[0] == 0:
            raise InvalidGeometryError(
                f"well {i} ({names[i]!r}) must be a point or a polyline of "
                f"{grid.dim}D points, got shape {np.shape(w)}")
        if not np.isfinite(p).all():
            raise InvalidGeometryError(f"well {i} ({names[i]!r}) has NaN or infinite points")
        paths.append(p)
    return paths, names


def well_completions(grid: Grid, wells=None, *, names=None,
                     permeability: ArrayLike = 1.0, radius: float = 0.1,
                     skin: float = 0.0,
                     thickness: float | None = None) -> list[WellCompletion]:
    """Completion tables of wells in ``grid``: per well its cells in order, the length
    and direction of the path in each, and Peaceman's well index (as MRST's ``addWell``).

    Parameters
    ----------
    grid : Grid
    wells : sequence of array_like, optional
        One path per well: a ``(k, dim)`` polyline; in 2D a single point (a vertical
        well through the slab); in 3D an ``(x, y)`` pair, a vertical well through the
        whole grid (:func:`vertical_well`).  Default: the paths the grid was built around
        (``G.info["well_paths"]``: the builders' ``cell_constraints``; in a layered grid
        the areal grid's point wells, as vertical wells).
    names : sequence of str, optional
        Default ``G.info["well_names"]`` (case files record them), else ``W1, W2, ...``.
    permeability : float or array_like, default 1
        As for :func:`pebigrid.connections`; its diagonal enters the index.
    radius : float [m], default 0.1
        Well-bore radius (MRST's default).
    skin : float, default 0
    thickness : float, optional
        2D grids only: the slab thickness [m] (default 1, as MRST's 2D index).

    Returns
    -------
    list of WellCompletion
        One per well, in the order given.  A well outside the grid has no completions.

    Raises
    ------
    InvalidGridError
        If ``wells`` is not given and the grid records none.
    InvalidGeometryError
        If a path is not a point or polyline of the grid's dimension (a point in 3D).
    OptionError
        If an index is not positive (see :func:`peaceman_well_index`) or an option is
        out of range.

    Examples
    --------
    >>> from pebigrid.builders.cartesian import cartesian_grid_3d
    >>> g = cartesian_grid_3d((3, 3, 2), (30.0, 30.0, 20.0))
    >>> w, = well_completions(g, [vertical_well(g, (15.0, 15.0))], permeability=1e-13)
    >>> w.cells.tolist(), w.lengths.tolist(), w.directions[0].tolist()  # z up: top first
    ([13, 4], [10.0, 10.0], [0.0, 0.0, -1.0])
    """
    if not isinstance(grid, Grid):
        raise TypeError(f"expected a pebigrid.Grid, got {type(grid).__name__}")
    h = slab_thickness(grid, thickness)
    kdiag = np.diagonal(permeability_tensors(grid, permeability), axis1=1, axis2=2)
    if grid.dim == 2:
        kdiag = np.column_stack([kdiag, np.sqrt(kdiag[:, 0] * kdiag[:, 1])])
    paths, names = _well_list(grid, wells, names)
    boxes = _cell_boxes(grid)
    faces = _outward(grid)
    out = []
    for path, name in zip(paths, names):
        if path.shape[0] == 1:
            if grid.dim == 3:
                raise InvalidGeometryError(
                    f"well {name!r} is a single point in a 3D grid: give its path "
                    f"(vertical_well(grid, (x, y)) makes a vertical one)")
            c = _point_cell(grid, path[0], faces)
            cells = np.array([c] if c >= 0 else [], dtype=np.int64)
            z = np.zeros(cells.size)
            vec = np.zeros((cells.size, 2))
            first, last = z, z
            lengths, direction = z, np.full((cells.size, 2), np.nan)
        else:
            pc, a, b, v = _path_pieces(grid, path, boxes, faces)
            cells, first_idx, inv = np.unique(pc, return_index=True, return_inverse=True)
            order = np.argsort(a[first_idx], kind="stable")
            rank = np.empty_like(order)
            rank[order] = np.arange(order.size)
            cells = cells[order]
            n = cells.size
            slot = rank[inv]
            vec = np.zeros((n, grid.dim))
            np.add.at(vec, slot, np.abs(v))
            first = np.full(n, np.inf)
            last = np.full(n, -np.inf)
            np.minimum.at(first, slot, a)
            np.maximum.at(last, slot, b)
            lengths = np.bincount(slot, np.linalg.norm(v, axis=1), n)
            net = np.zeros((n, grid.dim))
            np.add.at(net, slot, v)
            with np.errstate(invalid="ignore", divide="ignore"):
                direction = net / np.linalg.norm(net, axis=1)[:, None]
        dims = _mrst_cell_dims(grid, cells, boxes, h)
        seg3 = np.zeros((cells.size, 3))
        if grid.dim == 3:
            seg3[:] = vec
        else:
            seg3[:, 2] = h
        wi = peaceman_well_index(dims, kdiag[cells], seg3, radius, skin,
                                 _where=lambda k: f"well {name!r}, cell {int(cells[k])}")
        arrays = [cells, lengths, vec, direction, first, last, wi, dims]
        for arr in arrays:
            arr.flags.writeable = False
        out.append(WellCompletion(name=name, cells=cells, lengths=lengths, segments=vec,
                                  directions=direction, depth_from=first, depth_to=last,
                                  well_index=wi, radius=float(radius), cell_dims=dims))
    return out


def per_well(values: Any, wells: Sequence, what: str) -> list[float | None]:
    """One number (or None) per well: ``values`` is one number for all, a sequence with
    one per well (None or NaN where not set), or a mapping of well name to number.

    Used by the writers that take rates, pressures or heads per well (TOUGH's GENER,
    MODFLOW's WEL and MAW).

    Raises
    ------
    OptionError
        For a mapping naming an unknown well, a sequence of the wrong length, or a value
        that is not a finite number (a string is not).

    Examples
    --------
    >>> from types import SimpleNamespace as W
    >>> wells = [W(name="INJ"), W(name="PROD")]
    >>> per_well(2, wells, "rate"), per_well({"PROD": -1.5}, wells, "rate")
    ([2.0, 2.0], [None, -1.5])
    """
    names = [w.name for w in wells]
    if values is None:
        return [None] * len(wells)
    if isinstance(values, Mapping):
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise OptionError(f"{what} names unknown well(s) {unknown}; the wells are "
                              f"{names}")
        raw = [values.get(n) for n in names]
    elif np.ndim(values) == 0:
        raw = [values] * len(wells)
    else:
        raw = list(values)
        if len(raw) != len(wells):
            raise OptionError(f"{what} needs one value per well ({len(wells)}), got "
                              f"{len(raw)}")
    out: list[float | None] = []
    for name, v in zip(names, raw):
        if v is None or (isinstance(v, float) and np.isnan(v)):
            out.append(None)
            continue
        f = numbers(f"{what} of well {name!r}", v)
        if f.size != 1 or not np.isfinite(f[0]):
            raise OptionError(f"{what} of well {name!r} must be one finite number, got "
                              f"{v!r}")
        out.append(float(f[0]))
    return out


def write_completions_csv(completions: list[WellCompletion], path: str | os.PathLike,
                          grid: Grid | None = None) -> None:
    """Write completion tables as one CSV file, a row per (well, cell).

    Columns: ``well, cell`` (0-based), ``depth_from, depth_to, length`` [m], the
    direction ``dir_x, dir_y[, dir_z]``, ``well_index``, ``radius`` and, with ``grid``,
    the cell's centroid ``x, y[, z]``.

    Examples
    --------
    >>> import os, tempfile
    >>> from pebigrid.builders.cartesian import cartesian_grid_2d
    >>> g = cartesian_grid_2d((3, 1), (3.0, 1.0))
    >>> w = well_completions(g, [[[0.5, 0.5], [2.5, 0.5]]])
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_completions_csv(w, os.path.join(d, "wells.csv"), g)
    ...     print(open(os.path.join(d, "wells.csv")).read().splitlines()[:2])
    ['well,cell,depth_from,depth_to,length,dir_x,dir_y,well_index,radius,x,y', 'W1,0,0,0.5,0.5,1,0,9.198775631,0.1,0.5,0.5']
    """
    dim = completions[0].directions.shape[1] if completions else 2
    axes = "xyz"[:dim]
    header = ["well", "cell", "depth_from", "depth_to", "length",
              *[f"dir_{a}" for a in axes], "well_index", "radius"]
    if grid is not None:
        header += list(axes)
    with open(path, "w", newline="", encoding="utf-8") as f:
        out = csv.writer(f, lineterminator="\n")
        out.writerow(header)
        for w in completions:
            for i, c in enumerate(w.cells):
                row = [w.name, int(c), *(f"{v:.10g}" for v in (
                    w.depth_from[i], w.depth_to[i], w.lengths[i], *w.directions[i],
                    w.well_index[i], w.radius))]
                if grid is not None:
                    row += [f"{v:.10g}" for v in grid.geometry.cell_centroids[c]]
                out.writerow(row)
