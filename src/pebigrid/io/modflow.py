"""MODFLOW 6 models on a 2D grid (DISV: vertices and cells), written through flopy.

:func:`write_modflow_disv` writes a minimal MODFLOW 6 simulation that flopy loads and
MODFLOW 6 can run once boundary conditions are added: the simulation name file, TDIS (one
steady period), IMS, and one groundwater-flow model with DISV, IC (starting heads) and NPF
(hydraulic conductivity).  It returns the flopy simulation, so packages can be added
(``flopy.mf6.ModflowGwfchd(sim.get_model(), ...)``) before writing it again; no MODFLOW
binary is needed to write.

DISV mapping
------------
* ``vertices``: every node of the grid, vertex ``i`` (0-based in flopy, ``i + 1`` in the
  file) is ``G.nodes[i]``.
* ``cell2d``: cell ``c`` is ``icell2d = c`` (``c + 1`` in the file); its centre
  ``(xc, yc)`` is the site ``G.sites[c]`` (``centers="sites"``, default), the point the
  two-point flux of a PEBI grid is exact for, or the centroid (``centers="centroids"``,
  for grids without sites); its vertices are the cell's polygon in **clockwise** order, as
  MODFLOW 6 requires (pebigrid's cells are counter-clockwise, so the order is reversed;
  the polygon is not closed by repeating the first vertex).
* Layers: ``top`` (one value or one per cell) and ``botm`` (one entry per layer, each one
  value or one per cell): ``nlay = len(botm)``; the same 2D cells in every layer.
* Coordinates are written with 16 decimals (flopy's default is 8), so that vertices and
  centres read back to the float written, up to the last bit or so.

``pebigrid.write(G, "folder/name.disv", top=..., botm=...)`` calls
:func:`write_modflow_disv` with the workspace ``folder`` and model name ``name`` (flopy
names the DISV file ``name.disv``); without ``top`` and ``botm`` it writes one layer from
0 to -1 m.  ``pebigrid.read`` of a ``.disv`` file raises
:class:`~pebigrid.errors.ReadError`: load the simulation with
``flopy.mf6.MFSimulation.load(sim_ws=folder)``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidGeometryError, InvalidGridError, OptionError, ReadError, WriteError
from ..grid.core import Csr, Grid
from ._common import check_readable
from ..flow.connections import cell_centers

__all__ = ["read", "write", "write_modflow_disv"]


#: thickness [m] given to removed (inactive) cells above or below a column's active ones
ERODED_THICKNESS = 1e-3


def _eroded_surfaces(G: Grid, areal: Grid):
    """Interface depths ``(nl + 1, nc)`` and ``idomain`` ``(nl, nc)`` of a layered grid with
    removed cells: interfaces from the kept cells' top and bottom faces, removed cells
    inactive; above and below a column's kept cells they get :data:`ERODED_THICKNESS`."""
    nl = int(G.info.get("num_layers", int(G.cell_layer.max()) + 1))
    nc = areal.num_cells
    c2 = np.asarray(G.cell_data["cell_2d"], np.int64)
    lay = G.cell_layer
    if c2.shape != (G.num_cells,) or np.any(lay < 0) or c2.max() >= nc:
        raise InvalidGridError("the layered grid's cell_2d / cell_layer do not match areal")
    geo = G.geometry
    cf = G.cell_faces
    owner = cf.row_of_entry
    f = cf.indices
    horizontal = np.abs(geo.face_normals[f, 2]) > 0.5
    z = geo.face_centroids[f, 2]
    top = np.full(G.num_cells, np.inf)
    bot = np.full(G.num_cells, -np.inf)
    np.minimum.at(top, owner[horizontal], z[horizontal])
    np.maximum.at(bot, owner[horizontal], z[horizontal])
    depth = np.full((nl + 1, nc), np.nan)
    depth[lay, c2] = top
    depth[lay + 1, c2] = bot
    idomain = np.zeros((nl, nc), np.int64)
    idomain[lay, c2] = 1
    if not idomain.any(axis=0).all():
        c = int(np.flatnonzero(~idomain.any(axis=0))[0])
        raise InvalidGridError(f"column {c} of the areal grid has no cell left")
    first = idomain.argmax(axis=0)
    last = nl - 1 - idomain[::-1].argmax(axis=0)
    cols = np.arange(nc)
    for j in range(nl + 1):  # interfaces above the first / below the last kept cell
        above = j < first
        depth[j, above] = depth[first[above], cols[above]] - \
            ERODED_THICKNESS * (first[above] - j)
        below = j > last + 1
        depth[j, below] = depth[last[below] + 1, cols[below]] + \
            ERODED_THICKNESS * (j - last[below] - 1)
    if np.isnan(depth).any():  # a removed cell between kept ones: its kept neighbours
        raise InvalidGridError("a column has a removed cell between kept cells whose "
                               "interfaces are undefined")
    return depth, idomain


def _layers(top: ArrayLike, botm: ArrayLike, ncpl: int) -> tuple[NDArray, NDArray]:
    """``top`` as (ncpl,) and ``botm`` as (nlay, ncpl), checked to be decreasing."""
    t = np.asarray(top, dtype=np.float64)
    if t.ndim == 0:
        t = np.full(ncpl, float(t))
    if t.shape != (ncpl,):
        raise OptionError(
            f"top must be one elevation or one per cell ({ncpl}), got shape {t.shape}")
    if isinstance(botm, (int, float, np.number)) or (isinstance(botm, np.ndarray)
                                                      and botm.ndim == 0):
        b = np.full((1, ncpl), float(botm))
    else:
        rows = []
        for k, layer in enumerate(botm):  # type: ignore[union-attr]
            arr = np.asarray(layer, dtype=np.float64)
            if arr.ndim == 0:
                arr = np.full(ncpl, float(arr))
            if arr.shape != (ncpl,):
                raise InvalidGeometryError(
                    f"botm[{k}] must be one elevation or one per cell ({ncpl}), got shape "
                    f"{arr.shape}")
            rows.append(arr)
        if not rows:
            raise OptionError("botm must give at least one layer bottom")
        b = np.vstack(rows)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(b))):
        raise OptionError("top and botm must be finite")
    above = np.vstack([t, b[:-1]])
    thin = above <= b
    if thin.any():
        k, c = (int(v) for v in np.argwhere(thin)[0])
        raise InvalidGeometryError(
            f"layer {k} of cell {c} has its bottom {b[k, c]} at or above its top "
            f"{above[k, c]}: top and botm must decrease downwards (elevations)")
    return t, b


def _constant_or_array(values: NDArray[np.float64]) -> float | NDArray[np.float64]:
    """One float where all values are equal (flopy writes ``CONSTANT``), else the array."""
    return float(values[0]) if values.size and np.all(values == values[0]) else values


def write_modflow_disv(grid: Grid, workspace: str | os.PathLike, *,
                       top: ArrayLike | None = None, botm: ArrayLike | None = None,
                       name: str = "model", centers: str | ArrayLike = "sites",
                       k: ArrayLike = 1.0, strt: ArrayLike | None = None,
                       length_units: str = "meters", exe_name: str = "mf6",
                       areal: Grid | None = None) -> Any:
    """Write a minimal MODFLOW 6 simulation on the 2D grid ``grid`` (DISV) with flopy.

    Parameters
    ----------
    grid : Grid
        A 2D grid whose cells are simple polygons, or a layered grid from
        :func:`pebigrid.make_layered_grid` (folded or not, all cells present): its areal
        grid and layer surfaces are used (elevation = minus depth, per column).
    workspace : str or os.PathLike
        Folder of the simulation (created if missing); files there are overwritten.
    top : float or (num_cells,) array_like of float
        Elevation of the top of the first layer [m]; required for 2D grids, default the
        layered grid's own top surface.
    botm : float or sequence of (float or (num_cells,) array_like of float)
        Bottom elevation of every layer, top to bottom [m]; a single value gives one layer
        (required for 2D grids, default the layered grid's own surfaces).
    areal : Grid, optional
        For a layered grid with removed cells (e.g. :func:`pebigrid.erode_layers`): the
        2D grid it was extruded from.  Removed cells become inactive (``idomain = 0``),
        given :data:`ERODED_THICKNESS` above or below a column's kept cells.
    name : str
        Name of the simulation and the model (``name.disv``, ``name.nam``, ...).
    centers : {"sites", "centroids"} or (num_cells, 2) array_like of float
        The cell centres ``(xc, yc)`` of ``cell2d``; default the sites.
    k : float or array_like
        Hydraulic conductivity for NPF [m/d in the model's units], default 1.
    strt : float or array_like, optional
        Starting heads for IC; default ``top``.
    length_units : str
        DISV ``LENGTH_UNITS``, default ``"meters"``.
    exe_name : str
        The MODFLOW 6 executable flopy would run (not run here).

    Returns
    -------
    flopy.mf6.MFSimulation
        The simulation, already written.

    Raises
    ------
    InvalidGridError
        If the grid is not 2D, has no sites (use ``centers="centroids"``), or a cell is
        not one simple polygon (e.g. a cell with a hole).
    InvalidGeometryError
        If ``top``/``botm`` have the wrong shape or do not decrease downwards.
    ImportError
        If flopy is not installed (``pip install 'pebigrid[modflow]'``).

    Examples
    --------
    >>> import tempfile
    >>> from pebigrid.builders.cartesian import cartesian_grid_2d
    >>> g = cartesian_grid_2d((3, 2), (3.0, 2.0))
    >>> with tempfile.TemporaryDirectory() as folder:  # doctest: +SKIP
    ...     sim = write_modflow_disv(g, folder, top=10.0, botm=[5.0, 0.0])
    ...     sim.get_model().modelgrid.nnodes
    12
    """
    from ..errors import PebigridError
    from .vtk import polygon_nodes_2d

    if not isinstance(grid, Grid):
        raise TypeError(f"expected a pebigrid.Grid, got {type(grid).__name__}")
    if grid.dim == 3:
        # a layered grid (make_layered_grid, folded or not): its areal grid and, unless
        # given, its layer surfaces (MODFLOW elevations are minus our depths)
        from ..grid.layered import areal_grid, layer_surfaces

        idomain = None
        try:
            areal_2d = areal_grid(grid)
            depth = layer_surfaces(grid)
        except InvalidGridError as exc:
            if areal is None or "cell_2d" not in grid.cell_data:
                raise InvalidGridError(
                    f"MODFLOW 6 DISV takes a 2D grid with top and botm, or a layered grid "
                    f"from make_layered_grid (pass areal= the 2D grid for one with removed "
                    f"cells): {exc}") from None
            areal_2d = areal
            depth, idomain = _eroded_surfaces(grid, areal)
        if top is None:
            top = -depth[0]
        if botm is None:
            botm = [-d for d in depth[1:]]
        grid = areal_2d
    elif grid.dim != 2:  # pragma: no cover - Grid has dim 2 or 3
        raise WriteError(f"MODFLOW 6 DISV takes a 2D grid, got a {grid.dim}D grid")
    else:
        idomain = None
    if top is None or botm is None:
        raise InvalidGeometryError("a 2D grid needs top and botm (the layer elevations)")
    if not isinstance(name, str) or not name or any(ch in name for ch in " /\\"):
        raise OptionError(f"name must be a non-empty word (a file name), got "
                                   f"{name!r}")
    ncpl = grid.num_cells
    t, b = _layers(top, botm, ncpl)
    xy = cell_centers(grid, centers)
    try:
        indptr, ring = polygon_nodes_2d(grid)
    except PebigridError as err:
        raise WriteError(f"cannot write the grid as DISV: {err}") from err
    import flopy  # heavy: only here

    # clockwise: reverse every counter-clockwise ring (keeping its first vertex first)
    counts = np.diff(indptr)
    cell = np.repeat(np.arange(ncpl), counts)
    within = np.arange(ring.size) - indptr[cell]
    cw = ring[indptr[cell] + (counts[cell] - within) % counts[cell]]
    vertices = [[i, x, y] for i, (x, y) in enumerate(grid.nodes.tolist())]
    cw_rows = np.split(cw, indptr[1:-1])
    cell2d = [[c, float(xy[c, 0]), float(xy[c, 1]), int(counts[c]), *row.tolist()]
              for c, row in enumerate(cw_rows)]

    ws = Path(workspace)
    ws.mkdir(parents=True, exist_ok=True)
    sim = flopy.mf6.MFSimulation(sim_name=name, sim_ws=str(ws), exe_name=exe_name,
                                 verbosity_level=0)
    sim.simulation_data.float_precision = 16
    sim.simulation_data.float_characters = 26
    flopy.mf6.ModflowTdis(sim, time_units="days", nper=1, perioddata=[(1.0, 1, 1.0)])
    flopy.mf6.ModflowIms(sim)
    gwf = flopy.mf6.ModflowGwf(sim, modelname=name)
    nlay = b.shape[0]
    top_data = _constant_or_array(t)
    flopy.mf6.ModflowGwfdisv(gwf, length_units=length_units, nlay=nlay, ncpl=ncpl,
                             nvert=grid.num_nodes, top=top_data,
                             botm=[_constant_or_array(row) for row in b],
                             vertices=vertices, cell2d=cell2d,
                             **({} if idomain is None else {"idomain": idomain}))
    if strt is None:
        strt = top_data if np.ndim(top_data) == 0 else np.broadcast_to(t, (nlay, ncpl)).copy()
    flopy.mf6.ModflowGwfic(gwf, strt=strt)
    flopy.mf6.ModflowGwfnpf(gwf, k=k)
    sim.write_simulation(silent=True)
    return sim


def write(grid: Grid, path: str | os.PathLike, **options: Any) -> None:
    """Write a MODFLOW 6 simulation whose DISV file is ``path`` (``folder/name.disv``).

    The workspace is the folder of ``path`` and the model name its stem; other options go
    to :func:`write_modflow_disv`, with ``top=0.0`` and ``botm=-1.0`` unless given (2D
    grids; a layered grid brings its own layer surfaces).
    """
    p = Path(path)
    if grid.dim == 2:
        options.setdefault("top", 0.0)
        options.setdefault("botm", -1.0)
    if "name" in options or "workspace" in options:
        raise TypeError("the path names the workspace and the model (folder/name.disv); "
                        "do not pass name or workspace")
    write_modflow_disv(grid, p.parent, name=p.stem, **options)


def read(path: str | os.PathLike) -> Grid:
    """The 2D grid of a MODFLOW 6 DISV model (the ``.disv`` file of a simulation folder).

    The cells are the ``cell2d`` polygons (their centres become the sites), faces the
    polygon edges shared by two cells or on the outline; ``G.info`` holds ``top``,
    ``botm`` and ``idomain`` (per layer and cell).  Labels are not stored by MODFLOW (all
    -1).  Reads with flopy (``pip install ".[modflow]"``).

    Raises
    ------
    ReadError
        The folder holds no loadable simulation or no DISV model.
    """
    p = check_readable(path)
    import flopy

    try:
        sim = flopy.mf6.MFSimulation.load(sim_ws=str(p.parent), verbosity_level=0)
        model = sim.get_model(p.stem)
        dis = model.dis
        verts = dis.vertices.array
        cell2d = dis.cell2d.array
    except Exception as exc:  # flopy raises many kinds
        raise ReadError(f"cannot read {str(p)!r} as a MODFLOW 6 DISV model: {exc}") from None
    if verts is None or cell2d is None:
        raise ReadError(f"{str(p)!r}: the DISV package has no vertices or cells")
    xy = np.column_stack([verts["xv"], verts["yv"]]).astype(float)
    rings, centres = [], []
    for row in cell2d:
        r = list(row)
        n = int(r[3])
        ring = np.asarray(r[4:4 + n], np.int64)[::-1]  # MODFLOW is clockwise: ours ccw
        rings.append(ring)
        centres.append((float(r[1]), float(r[2])))
    counts = np.array([len(r) for r in rings])
    ring = np.concatenate(rings)
    owner = np.repeat(np.arange(len(rings)), counts)
    start = np.repeat(np.cumsum(counts) - counts, counts)
    nxt = ring[start + (np.arange(ring.size) - start + 1) % np.repeat(counts, counts)]
    key = np.minimum(ring, nxt) * len(xy) + np.maximum(ring, nxt)
    uniq, face_of, mult = np.unique(key, return_inverse=True, return_counts=True)
    if np.any(mult > 2):
        raise ReadError(f"{str(p)!r}: an edge is shared by more than two cells")
    nf = uniq.size
    # the first cell of a face is the one whose ring runs a -> b with a = its first node
    nodes = np.zeros((nf, 2), np.int64)
    nb = np.full((nf, 2), -1, np.int64)
    first = np.full(nf, -1, np.int64)
    order = np.argsort(face_of, kind="stable")
    fo = face_of[order]
    lead = np.r_[True, fo[1:] != fo[:-1]]
    first[fo[lead]] = order[lead]
    nodes[:, 0], nodes[:, 1] = ring[first], nxt[first]
    nb[:, 0] = owner[first]
    second = order[~lead]
    nb[face_of[second], 1] = owner[second]
    cell_faces = face_of  # ring order: counter-clockwise around every cell
    info = {"top": np.asarray(dis.top.array, float), "botm": np.asarray(dis.botm.array, float)}
    if dis.idomain.array is not None:
        info["idomain"] = np.asarray(dis.idomain.array, np.int64)
    return Grid(nodes=xy, face_nodes=Csr(np.arange(nf + 1) * 2, nodes.ravel()),
                cell_faces=Csr(np.concatenate([[0], np.cumsum(counts)]), cell_faces),
                neighbors=nb, sites=np.array(centres), kind="modflowDisv", _info=info)
