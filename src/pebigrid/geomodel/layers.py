"""2.5D geomodels: folding (depth shifts), erosion per compartment and property sampling.

The tools of worked example 1.6.6 of the upr chapter: :func:`shift_depth` (with
:func:`peaks`, MATLAB's test surface the chapter folds with), :func:`erode_layers`
(removing top and bottom layers per compartment, with :func:`pebigrid.remove_cells`),
:func:`lognormal_layers` (MRST ``logNormLayers``), :func:`layered_lognormal_permeability`
and :func:`sample_from_box` (MRST ``sampleFromBox``).  Depth is the third coordinate and
grows downward, as in MRST and :func:`pebigrid.make_layered_grid`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._options import random_generator
from .._deprecation import renamed
from ..errors import InvalidGeometryError, InvalidGridError, OptionError
from ..grid.cells import IndexMaps, remove_cells
from ..grid.core import Grid

__all__ = ["erode_layers", "layered_lognormal_permeability", "lognormal_layers", "peaks",
           "sample_from_box", "shift_depth"]


def peaks(x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
    """MATLAB's ``peaks`` surface: three peaks and three dips on about [-3, 3]^2.

    ``3 (1-x)^2 exp(-x^2-(y+1)^2) - 10 (x/5 - x^3 - y^5) exp(-x^2-y^2)
    - exp(-(x+1)^2-y^2) / 3``; values lie in about [-6.55, 8.11].

    Examples
    --------
    >>> round(float(peaks(0.0, 0.0)), 6)
    0.981012
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    return (3 * (1 - x) ** 2 * np.exp(-x ** 2 - (y + 1) ** 2)
            - 10 * (x / 5 - x ** 3 - y ** 5) * np.exp(-x ** 2 - y ** 2)
            - np.exp(-(x + 1) ** 2 - y ** 2) / 3)


def _face_edges(G: Grid) -> tuple[NDArray, NDArray, NDArray]:
    """Every edge of every face: (node a, node b, face)."""
    fn = G.face_nodes
    a = fn.indices
    nxt = np.arange(a.size) + 1
    ends = fn.indptr[1:]
    nonempty = fn.counts > 0
    nxt[ends[nonempty] - 1] = fn.indptr[:-1][nonempty]
    return a, a[nxt], fn.row_of_entry


@renamed(G="grid")
def shift_depth(grid: Grid, shift: Callable[[NDArray, NDArray], ArrayLike] | ArrayLike, *,
                min_volume_fraction: float = 1e-9) -> Grid:
    """Move the nodes of a 3D grid in depth: ``z += f(x, y)`` (folding, 1.6.6).

    Parameters
    ----------
    grid : Grid
        A 3D grid, e.g. from :func:`pebigrid.make_layered_grid`.
    shift : callable ``f(x, y) -> dz`` or (num_nodes,) array_like of float [m]
        The depth shift of every node: a function of the map coordinates (vectorised
        over arrays of node coordinates), or one value per node (which may vary along a
        column of nodes, e.g. to thin layers).
    min_volume_fraction : float, default 1e-9
        A cell whose volume falls to this fraction of its old volume or below counts as
        collapsed.

    Returns
    -------
    Grid
        The same topology, labels and ``info``; node depths shifted.  Sites move by
        ``f`` at the site (callable) or by the mean shift of the cell's nodes (array).
        A shift that depends on ``(x, y)`` only moves every column of nodes rigidly, so
        prism volumes do not change; faces stay planar only where the shift is linear,
        so the grid is no longer exactly orthogonal (:func:`pebigrid.quality` reports
        ``tpfa_site_error`` and ``max_orthogonality_angle``).

    Raises
    ------
    InvalidGeometryError
        If a shift is not finite (naming the node), two nodes on one vertical edge swap
        order or meet (the surfaces cross; naming the cell), or a cell's volume becomes
        non-positive or collapses (naming the cell).

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> from pebigrid.grid.layered import make_layered_grid
    >>> grid = make_layered_grid(example_grid_2d(3, 2), 1.0, num_layers=2)
    >>> H = shift_depth(grid, lambda x, y: 0.1 * x + 0.2 * y)
    >>> bool(np.allclose(H.geometry.cell_volumes, grid.geometry.cell_volumes))
    True
    """
    if not isinstance(grid, Grid) or grid.dim != 3:
        raise InvalidGridError("shift_depth needs a 3D Grid")
    x, y, z = grid.nodes.T
    if callable(shift):
        dz = np.asarray(shift(x.copy(), y.copy()), dtype=float)
        dz = np.broadcast_to(dz, x.shape) if dz.size in (1, x.size) else dz
    else:
        dz = np.asarray(shift, dtype=float)
    if dz.shape != x.shape:
        raise InvalidGeometryError(
            f"the depth shift must give one value per node ({x.size}), got shape {dz.shape}")
    bad = np.flatnonzero(~np.isfinite(dz))
    if bad.size:
        n = int(bad[0])
        raise InvalidGeometryError(
            f"the depth shift is not finite at {bad.size} nodes, first node {n} at "
            f"({x[n]:.6g}, {y[n]:.6g}): {dz[n]!r}")
    nodes = grid.nodes.copy()
    nodes[:, 2] += dz
    # crossing surfaces: a vertical edge (same x, y) whose two nodes swap depth or meet
    a, b, f = _face_edges(grid)
    scale = float(np.abs(grid.nodes[:, :2]).max()) if grid.num_nodes else 0.0
    ext = float(np.ptp(grid.nodes, axis=0).max()) if grid.num_nodes else 0.0
    tiny = 1e-12 * ext + 100 * np.finfo(float).eps * scale
    vert = np.flatnonzero(np.abs(grid.nodes[a, :2] - grid.nodes[b, :2]).max(axis=1) <= tiny)
    if vert.size:
        old = z[b[vert]] - z[a[vert]]
        new = nodes[b[vert], 2] - nodes[a[vert], 2]
        crossed = np.flatnonzero((np.sign(old) != np.sign(new))
                                 | (np.abs(new) <= 1e-9 * np.abs(old)))
        if crossed.size:
            e = vert[crossed[0]]
            face = int(f[e])
            cell = int(grid.neighbors[face][grid.neighbors[face] >= 0][0])
            na, nb_ = int(a[e]), int(b[e])
            raise InvalidGeometryError(
                f"the depth shift makes surfaces cross in cell {cell}"
                f"{_layer_text(grid, cell)}: nodes {na} and {nb_} at "
                f"({x[na]:.6g}, {y[na]:.6g}) move from depths {z[na]:.6g}, {z[nb_]:.6g} "
                f"to {nodes[na, 2]:.6g}, {nodes[nb_, 2]:.6g} ({crossed.size} edges cross)")
    if callable(shift):
        sdz = np.asarray(shift(grid.sites[:, 0].copy(), grid.sites[:, 1].copy()), dtype=float)
        sdz = np.broadcast_to(sdz, (grid.num_cells,))
        if not np.all(np.isfinite(sdz)):
            c = int(np.flatnonzero(~np.isfinite(sdz))[0])
            raise InvalidGeometryError(
                f"the depth shift is not finite at the site of cell {c}: {sdz[c]!r}")
    else:
        cn = grid.cell_nodes
        sdz = np.bincount(cn.row_of_entry, dz[cn.indices], minlength=grid.num_cells) / \
            np.maximum(cn.counts, 1)
    sites = grid.sites.copy()
    sites[:, 2] += sdz
    H = replace(grid, nodes=nodes, sites=sites, _info=dict(grid.info))
    v0 = grid.geometry.cell_volumes
    v1 = H.geometry.cell_volumes
    bad = np.flatnonzero(~(v1 > float(min_volume_fraction) * np.abs(v0)))
    if bad.size:
        c = int(bad[np.argmin(v1[bad] / np.abs(v0[bad]))])
        raise InvalidGeometryError(
            f"the depth shift gives cell {c}{_layer_text(grid, c)} the volume {v1[c]:.6g} "
            f"(was {v0[c]:.6g}); {bad.size} cells collapse or invert")
    return H


def _layer_text(G: Grid, cell: int) -> str:
    layer = int(G.cell_layer[cell])
    return f" (layer {layer})" if layer >= 0 else ""


def _per_compartment(value: ArrayLike, ncomp: int, what: str) -> NDArray[np.int64]:
    v = np.asarray(value)
    if v.ndim == 0:
        v = np.full(ncomp, v)
    v = v.ravel()
    if v.size != ncomp:
        raise InvalidGeometryError(
            f"{what} needs one value per compartment ({ncomp}), got {v.size}")
    if not np.issubdtype(v.dtype, np.integer):
        if not np.all(np.isfinite(v.astype(float))) or np.any(v != np.round(v)):
            raise InvalidGeometryError(f"{what} must be whole numbers of layers, got {value!r}")
    v = v.astype(np.int64)
    if np.any(v < 0):
        raise InvalidGeometryError(f"{what} must be >= 0, got {value!r}")
    return v


@renamed(G="grid")
def erode_layers(grid: Grid, compartment: ArrayLike, remove_top: ArrayLike,
                 remove_bottom: ArrayLike = 0) -> tuple[Grid, IndexMaps]:
    """Remove layers from the top and bottom of a layered grid, per compartment (1.6.6).

    Parameters
    ----------
    grid : Grid
        A layered grid from :func:`pebigrid.make_layered_grid` (``grid.cell_layer``,
        ``grid.cell_data["cell_2d"]``), possibly already folded by :func:`shift_depth`.
    compartment : (num_cells_2d,) array_like of int
        Compartment of every cell of the areal grid, e.g. :func:`pebigrid.compartments`.
    remove_top, remove_bottom : int or (num_compartments,) array_like of int
        Number of layers removed at the top / bottom of each compartment
        (``num_compartments = max(compartment) + 1``).

    Returns
    -------
    G_new : Grid
        :func:`pebigrid.remove_cells` of the eroded cells.  Horizontal faces that become
        boundary faces get the top (``num_side_segments``) or bottom
        (``num_side_segments + 1``) boundary segment of :func:`~pebigrid.make_layered_grid`,
        so the new top surface is labelled as top; vertical faces exposed between
        compartments of different heights (steps across faults) get
        ``info["cut_segment"]``.  ``cell_data["compartment"]`` holds each cell's compartment.
    maps : IndexMaps

    Raises
    ------
    InvalidGeometryError
        If the grid is not layered, ``compartment`` has the wrong length, counts are
        negative or not whole, or a compartment would lose every layer (naming it).

    Notes
    -----
    The chapter's MATLAB removes ``layerID <= bnds(i,1) | layerID >= nLayers - bnds(i,2)``
    with 1-based layers, i.e. ``bnds(i,1)`` layers at the top and ``bnds(i,2) + 1`` at the
    bottom; pass ``remove_bottom = bnds[:, 1] + 1`` to reproduce it.  Every kept cell keeps
    its shape, so no cell can collapse.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> from pebigrid.grid.layered import make_layered_grid
    >>> grid = make_layered_grid(example_grid_2d(2, 1), 1.0, num_layers=4)
    >>> H, maps = erode_layers(grid, [0, 1], remove_top=[1, 0], remove_bottom=[0, 2])
    >>> H.cell_layer.tolist(), H.cell_data["compartment"].tolist()
    ([0, 1, 1, 2, 3], [1, 0, 1, 0, 0])
    """
    if not isinstance(grid, Grid) or grid.dim != 3 or "cell_2d" not in grid.cell_data \
            or np.any(grid.cell_layer < 0):
        raise InvalidGeometryError(
            "erode_layers needs a layered 3D grid (from make_layered_grid: cell_layer and "
            "cell_data['cell_2d'])")
    info = grid.info
    cell_2d = np.asarray(grid.cell_data["cell_2d"], np.int64)
    nl = int(info.get("num_layers", int(grid.cell_layer.max()) + 1))
    comp = np.asarray(compartment)
    if comp.ndim != 1 or not np.issubdtype(comp.dtype, np.integer) \
            or comp.size <= int(cell_2d.max()) or (comp.size and comp.min() < 0):
        raise InvalidGeometryError(
            "compartment must give a non-negative integer per areal cell "
            f"(at least {int(cell_2d.max()) + 1}), got {comp.dtype} array of shape {comp.shape}")
    ncomp = int(comp.max()) + 1
    top = _per_compartment(remove_top, ncomp, "remove_top")
    bottom = _per_compartment(remove_bottom, ncomp, "remove_bottom")
    present = np.unique(comp[cell_2d])
    gone = present[top[present] + bottom[present] >= nl]
    if gone.size:
        k = int(gone[0])
        raise InvalidGeometryError(
            f"compartment {k} would lose all its {nl} layers (remove_top={top[k]}, "
            f"remove_bottom={bottom[k]})")
    c3 = comp[cell_2d]
    layer = grid.cell_layer
    flag = (layer < top[c3]) | (layer >= nl - bottom[c3])
    H, maps = remove_cells(grid, flag)
    bseg = H.boundary_segment.copy()
    nsides = int(info.get("num_side_segments", 0))
    iface = H.face_data.get("face_interface")
    if iface is not None:
        cut = maps.cut_faces
        horiz = cut[iface[cut] >= 0]
        kept = H.neighbors[horiz, 0]
        bseg[horiz] = np.where(iface[horiz] == H.cell_layer[kept], nsides, nsides + 1)
    new_info = dict(H._info, eroded_top=top, eroded_bottom=bottom)
    return replace(H, boundary_segment=bseg,
                   cell_data=dict(H.cell_data, compartment=c3[maps.cell]),
                   _info=new_info), maps


def _rng(seed):
    return random_generator(seed)


def _standard_fields(rng, shape: tuple[int, ...], sigma: tuple[float, ...]) -> NDArray:
    """Gaussian random fields with unit variance per 2D slice (axis 0 = slice), smoothed
    with a Gaussian kernel of ``sigma`` cells along the other axes (periodic)."""
    from scipy.ndimage import gaussian_filter

    w = rng.standard_normal(shape)
    w = gaussian_filter(w, sigma=(0.0, *sigma), mode="wrap")
    axes = tuple(range(1, w.ndim))
    w -= w.mean(axis=axes, keepdims=True)
    sd = w.std(axis=axes, keepdims=True)
    return w / np.where(sd > 0, sd, 1.0)


def lognormal_layers(shape: tuple[int, int, int], layer_means: ArrayLike, *,
                     layer_indices: ArrayLike | None = None, std_log: float = 1.0,
                     correlation: float = 4.0, seed: int | None = 0) -> NDArray[np.float64]:
    """A layered lognormal property cube (MRST ``logNormLayers``).

    Parameters
    ----------
    shape : (nx, ny, nz) tuple of int
        Cube size; axis 2 is depth (index 0 on top).
    layer_means : (m,) array_like of float
        Mean value (arithmetic, e.g. permeability in mD) of every group of layers.
    layer_indices : (m + 1,) array_like of int, optional
        0-based first layer of every group, and ``nz`` at the end (the chapter's 1-based
        ``[1, 5, 13, 15, 20, nLayers + 1]`` is ``[0, 4, 12, 14, 19, nz]``); default ``m``
        groups of (nearly) equal size.
    std_log : float, default 1
        Standard deviation of the natural logarithm inside a layer.
    correlation : float, default 4
        Lateral correlation length in cells (the width of the Gaussian smoothing);
        layers are independent of each other.
    seed : int or None, default 0
        Seed of :func:`numpy.random.default_rng`; same arguments, same cube.

    Returns
    -------
    (nx, ny, nz) ndarray of float
        ``mean_g exp(std_log w - std_log^2 / 2)`` with ``w`` a unit Gaussian field per
        layer, so every layer of group ``g`` has the expected mean ``mean_g``.

    Examples
    --------
    >>> K = lognormal_layers((20, 10, 6), [10.0, 500.0], layer_indices=[0, 2, 6], seed=1)
    >>> K.shape, bool(K[:, :, :2].mean() < K[:, :, 2:].mean())
    ((20, 10, 6), True)
    """
    shape = tuple(int(s) for s in shape)
    if len(shape) != 3 or min(shape) < 1:
        raise InvalidGeometryError(f"shape must be three positive integers, got {shape!r}")
    means = np.asarray(layer_means, dtype=float).ravel()
    if means.size == 0 or not np.all(np.isfinite(means) & (means > 0)):
        raise OptionError(f"layer_means must be positive numbers, got {layer_means!r}")
    nz = shape[2]
    if layer_indices is None:
        idx = np.round(np.linspace(0, nz, means.size + 1)).astype(np.int64)
    else:
        idx = np.asarray(layer_indices, dtype=np.int64).ravel()
    if idx.size != means.size + 1 or idx[0] != 0 or idx[-1] != nz or np.any(np.diff(idx) <= 0):
        raise InvalidGeometryError(
            f"layer_indices must rise from 0 to nz={nz} with one more entry than "
            f"layer_means ({means.size}), got {idx.tolist()}")
    if not (np.isfinite(std_log) and std_log >= 0):
        raise OptionError(f"std_log must be >= 0, got {std_log!r}")
    if not (np.isfinite(correlation) and correlation >= 0):
        raise OptionError(f"correlation must be >= 0, got {correlation!r}")
    w = _standard_fields(_rng(seed), (nz, shape[0], shape[1]),
                         (float(correlation), float(correlation)))
    mean_of_layer = np.repeat(means, np.diff(idx))
    K = mean_of_layer[:, None, None] * np.exp(std_log * w - 0.5 * std_log ** 2)
    return np.ascontiguousarray(np.moveaxis(K, 0, 2))


@renamed(G="grid")
def layered_lognormal_permeability(grid: Grid, mean_log: ArrayLike, std_log: float = 1.0, *,
                                   seed: int | None = 0,
                                   correlation_length: float | None = None,
                                   resolution: int = 128) -> NDArray[np.float64]:
    """A lognormal value per cell of a layered grid, correlated laterally within each layer.

    Parameters
    ----------
    grid : Grid
        A grid with ``grid.cell_layer`` (a layered grid, also after :func:`erode_layers` or
        :func:`shift_depth`); layers are taken from the labels, not from depths.
    mean_log : float or (num_layers,) array_like of float
        Mean of the natural logarithm of the value, per layer (``num_layers =
        max(cell_layer) + 1``).
    std_log : float, default 1
        Standard deviation of the natural logarithm.
    seed : int or None, default 0
        Seed of :func:`numpy.random.default_rng`; the same grid and arguments give the same
        values, bit for bit.
    correlation_length : float [m], optional
        Lateral correlation length (width of the Gaussian smoothing); default a tenth of
        the larger lateral extent of the grid.
    resolution : int, default 128
        The fields are generated on a raster of about ``resolution`` cells along the
        larger lateral extent (at least 4 raster cells per correlation length) and
        sampled bilinearly at the cell centroids.

    Returns
    -------
    (num_cells,) ndarray of float
        ``exp(mean_log[layer] + std_log * w(x, y, layer))``, ``w`` a unit Gaussian field
        per layer, independent between layers.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> from pebigrid.grid.layered import make_layered_grid
    >>> grid = make_layered_grid(example_grid_2d(4, 3), 1.0, num_layers=2)
    >>> k = layered_lognormal_permeability(grid, [0.0, 5.0], 0.5, seed=3)
    >>> k.shape, bool(np.all(k[12:] > k[:12].max()))
    ((24,), True)
    """
    from scipy.ndimage import map_coordinates

    if not isinstance(grid, Grid):
        raise InvalidGridError(f"needs a Grid, got {type(grid).__name__}")
    layer = grid.cell_layer
    if np.any(layer < 0):
        raise InvalidGeometryError(
            "layered_lognormal_permeability needs grid.cell_layer (a layered grid); "
            f"{int((layer < 0).sum())} cells have no layer")
    nl = int(layer.max()) + 1 if layer.size else 0
    mu = np.asarray(mean_log, dtype=float).ravel()
    if mu.size == 1:
        mu = np.full(nl, mu[0])
    if mu.size != nl or not np.all(np.isfinite(mu)):
        raise OptionError(
            f"mean_log needs one finite value per layer ({nl}), got {mean_log!r}")
    if not (np.isfinite(std_log) and std_log >= 0):
        raise OptionError(f"std_log must be >= 0, got {std_log!r}")
    lo = grid.nodes[:, :2].min(axis=0)
    ext = np.maximum(np.ptp(grid.nodes[:, :2], axis=0), 1e-300)
    L = float(ext.max()) / 10 if correlation_length is None else float(correlation_length)
    if not (np.isfinite(L) and L > 0):
        raise OptionError(f"correlation_length must be positive, got "
                                   f"{correlation_length!r}")
    dx = min(float(ext.max()) / max(int(resolution), 2), L / 4)
    n = np.maximum(np.ceil(ext / dx).astype(int) + 1, 2)
    w = _standard_fields(_rng(seed), (nl, int(n[0]), int(n[1])), (L / dx, L / dx))
    c = grid.geometry.cell_centroids
    u = (c[:, :2] - lo) / dx
    vals = map_coordinates(w, [layer.astype(float), u[:, 0], u[:, 1]], order=1,
                           mode="nearest")
    return np.exp(mu[layer] + std_log * vals)


@renamed(G="grid")
def sample_from_box(grid: Grid, values: ArrayLike, extent: ArrayLike | None = None, *,
                    cells: ArrayLike | None = None,
                    method: str = "nearest") -> NDArray[np.float64]:
    """Sample a Cartesian property array into the cells of a grid (MRST ``sampleFromBox``).

    Parameters
    ----------
    grid : Grid
    values : (nx, ny) or (nx, ny, nz) array_like of float
        The property on a Cartesian box of ``grid.dim`` axes (axis 2 = depth, index 0 on
        top, as :func:`lognormal_layers`).
    extent : (dim, 2) array_like of float [m], optional
        ``[[x0, x1], [y0, y1][, [z0, z1]]]``, the box the array covers (a flat
        ``(x0, x1, y0, y1, ...)`` works too); default the bounding box of the nodes of
        ``cells``, so that the whole array is stretched over the selected cells (how the
        chapter samples one cube into every compartment).
    cells : array_like of int or bool, optional
        The cells to sample; default all.
    method : {"nearest", "linear"}, default "nearest"
        ``"nearest"``: the value of the box cell holding the cell centroid (MRST);
        ``"linear"``: multilinear interpolation between box-cell centres (extrapolated
        linearly outside them, so a linear field is reproduced exactly).

    Returns
    -------
    (num_selected,) ndarray of float
        The sampled value of every selected cell, in the order of ``cells``.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> grid = example_grid_2d(4, 3)               # unit squares on [0, 4] x [0, 3]
    >>> v = np.arange(8.0).reshape(2, 4)        # 2 x 4 box cells
    >>> sample_from_box(grid, v, [[0, 4], [0, 3]])[:4].tolist()
    [0.0, 0.0, 4.0, 4.0]
    """
    from scipy.interpolate import RegularGridInterpolator

    if not isinstance(grid, Grid):
        raise InvalidGridError(f"needs a Grid, got {type(grid).__name__}")
    v = np.asarray(values, dtype=float)
    d = grid.dim
    if v.ndim != d or min(v.shape) < 1:
        raise InvalidGeometryError(
            f"values must be a {d}D array for a {d}D grid, got shape {v.shape}")
    if cells is None:
        sel = np.arange(grid.num_cells)
    else:
        sel = np.asarray(cells)
        sel = np.flatnonzero(sel) if sel.dtype == bool else sel.astype(np.int64).ravel()
        if sel.size and (sel.min() < 0 or sel.max() >= grid.num_cells):
            raise InvalidGeometryError(f"cells must lie in [0, {grid.num_cells})")
    if extent is None:
        cn = grid.cell_nodes
        rows = np.isin(cn.row_of_entry, sel)
        pts = grid.nodes[cn.indices[rows]] if sel.size else grid.nodes
        box = np.column_stack([pts.min(axis=0), pts.max(axis=0)])
    else:
        box = np.asarray(extent, dtype=float).reshape(d, 2)
    if not np.all(np.isfinite(box)) or np.any(box[:, 1] <= box[:, 0]):
        raise InvalidGeometryError(f"extent must be (lo, hi) with lo < hi per axis, got "
                                   f"{box.tolist()}")
    c = grid.geometry.cell_centroids[sel]
    n = np.array(v.shape)
    u = (c - box[:, 0]) / (box[:, 1] - box[:, 0]) * n
    if method == "nearest":
        idx = np.clip(np.floor(u).astype(np.int64), 0, n - 1)
        return v[tuple(idx.T)]
    if method == "linear":
        axes = [(np.arange(k) + 0.5) for k in v.shape]
        pad = [(0, 1) if k == 1 else (0, 0) for k in v.shape]  # one-cell axes: constant
        if any(k == 1 for k in v.shape):
            v = np.pad(v, pad, mode="edge")
            axes = [a if k > 1 else np.array([0.5, 1.5]) for a, k in zip(axes, n)]
        f = RegularGridInterpolator(axes, v, method="linear", bounds_error=False,
                                    fill_value=None)
        return f(u)
    raise OptionError(f"method must be 'nearest' or 'linear', got {method!r}")
