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
from ..grid.core import Grid
from ..grid.from_polygons import grid_from_polygons_2d
from ._common import check_readable
from ..flow.connections import cell_centers

__all__ = ["disu_arrays", "read", "write", "write_modflow_disu", "write_modflow_disv"]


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
                       areal: Grid | None = None, ghb: Any = None, chd: Any = None,
                       wells: Any = None, well_rates: Any = None, hfb: Any = None,
                       well_package: str = "wel", well_heads: Any = None,
                       maw_radius: float | None = None) -> Any:
    """Write a MODFLOW 6 simulation on the 2D grid ``grid`` (DISV) with flopy, with its
    boundary conditions, wells and fault barriers where asked.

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
        Hydraulic conductivity for NPF [m/d in the model's units], default 1: one value,
        one per cell of every layer, or (layered grids) one per cell of ``grid``.
    strt : float or array_like, optional
        Starting heads for IC; default ``top``.
    length_units : str
        DISV ``LENGTH_UNITS``, default ``"meters"``.
    exe_name : str
        The MODFLOW 6 executable flopy would run (not run here).
    ghb, chd, wells, well_rates, hfb, well_package, well_heads, maw_radius : optional
        Boundary conditions, wells and barriers (see :func:`write_modflow_disu`, which
        takes the same); they need the 3D cells: a layered grid, or a 2D grid with one
        ``top`` and one bottom per layer (uniform layers).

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
    grid_3d = grid if grid.dim == 3 else None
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

    sim, gwf = _simulation(workspace, name, exe_name)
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
    stress = any(v is not None and v is not False for v in (ghb, chd, wells, hfb))
    if stress and grid_3d is None:
        grid_3d = _uniform_layers(grid, t, b)
    k3 = np.asarray(k, dtype=np.float64)
    if grid_3d is not None:
        c2 = np.asarray(grid_3d.cell_data.get("cell_2d", np.arange(grid_3d.num_cells)
                                              % ncpl), dtype=np.int64)
        lay = np.asarray(grid_3d.cell_layer, dtype=np.int64)
        if k3.ndim and k3.size == grid_3d.num_cells != nlay * ncpl:
            k_full = np.ones((nlay, ncpl))   # one value per (active) cell of the grid
            k_full[lay, c2] = k3
            k = k_full
        elif k3.ndim:
            if k3.size != nlay * ncpl:
                raise OptionError(f"k must be one value, one per cell of the grid "
                                  f"({grid_3d.num_cells}) or one per cell of every layer "
                                  f"({nlay} x {ncpl}), got {k3.size} values")
            k3 = k3.reshape(-1)[lay * ncpl + c2]
    flopy.mf6.ModflowGwfnpf(gwf, k=k)
    if stress:
        from ._modflow_bc import add_packages, stress_data

        cellid = list(zip(lay.tolist(), c2.tolist()))
        above = np.vstack([t, b[:-1]])
        add_packages(gwf, stress_data(grid_3d, cellid, k=k3, ghb=ghb, chd=chd, wells=wells,
                                      well_rates=well_rates, hfb=hfb,
                                      centers=centers if isinstance(centers, str)
                                      else "sites", well_package=well_package,
                                      well_heads=well_heads, maw_radius=maw_radius,
                                      elevations=(above[lay, c2], b[lay, c2])))
    sim.write_simulation(silent=True)
    return sim


def _uniform_layers(grid: Grid, t: NDArray, b: NDArray) -> Grid:
    """The layered grid of a 2D grid under uniform layers (z = depth = -elevation)."""
    from ..grid.layered import make_layered_grid

    surfaces = np.vstack([t, b])
    if not np.all(surfaces == surfaces[:, :1]):
        raise OptionError(
            "boundary conditions, wells and barriers on a 2D grid need uniform layers (one "
            "top and one bottom elevation per layer); for other layers give a layered grid "
            "(pebigrid.make_layered_grid, pebigrid.geomodel)")
    z = -surfaces[:, 0]
    return make_layered_grid(grid, np.diff(z), z_top=float(z[0]))


def _simulation(workspace: str | os.PathLike, name: str, exe_name: str) -> tuple[Any, Any]:
    """A MODFLOW 6 simulation (TDIS one steady day, IMS) and its empty GWF model."""
    import flopy  # heavy: only here

    if not isinstance(name, str) or not name or any(ch in name for ch in " /\\"):
        raise OptionError(f"name must be a non-empty word (a file name), got {name!r}")
    ws = Path(workspace)
    ws.mkdir(parents=True, exist_ok=True)
    sim = flopy.mf6.MFSimulation(sim_name=name, sim_ws=str(ws), exe_name=exe_name,
                                 verbosity_level=0)
    sim.simulation_data.float_precision = 16
    sim.simulation_data.float_characters = 26
    flopy.mf6.ModflowTdis(sim, time_units="days", nper=1, perioddata=[(1.0, 1, 1.0)])
    flopy.mf6.ModflowIms(sim)
    return sim, flopy.mf6.ModflowGwf(sim, modelname=name)


def disu_arrays(grid: Grid, centers: str | ArrayLike = "sites") -> dict[str, Any]:
    """The DISU package data of a 3D grid (see :func:`write_modflow_disu`).

    Returns
    -------
    dict
        flopy ``ModflowGwfdisu`` keywords: ``nodes``, ``nja``, ``top``, ``bot``, ``area``,
        ``iac``, ``ja``, ``ihc``, ``cl12``, ``hwva``, ``angldegx`` (0-based cell numbers).

    Examples
    --------
    >>> from pebigrid.builders.cartesian import cartesian_grid_3d
    >>> d = disu_arrays(cartesian_grid_3d((2, 1, 2), (2.0, 1.0, 2.0)))
    >>> d["nja"], d["ja"][:3].tolist(), d["ihc"][1:3].tolist(), d["hwva"][1:3].tolist()
    (12, [0, 1, 2], [1, 0], [1.0, 1.0])
    """
    from ..flow.connections import connections

    if grid.dim != 3:
        raise InvalidGridError(f"DISU takes a 3D grid here (2D grids: DISV), got a "
                               f"{grid.dim}D grid")
    conn = connections(grid, centers=centers)
    n = grid.num_cells
    sign = -1.0 if grid.info.get("vertical") == "depth" else 1.0
    cn = grid.cell_nodes
    zn = sign * grid.nodes[cn.indices, 2]
    row = cn.row_of_entry
    top = np.full(n, -np.inf)
    bot = np.full(n, np.inf)
    np.maximum.at(top, row, zn)
    np.minimum.at(bot, row, zn)
    thick = top - bot
    if np.any(thick <= 0):
        raise InvalidGridError("a cell has no vertical extent: DISU needs top > bot")
    area = conn.volumes / thick
    i, j = conn.cells.T
    nrm = conn.normals * np.array([1.0, 1.0, sign])
    vertical = np.abs(nrm[:, 2]) > 0.5
    cl1, cl2 = conn.distances.T
    a = conn.areas
    # one connection per pair of cells: faces between the same two cells add up, as
    # conductances per unit K: A / (cl1 + cl2)
    key = np.minimum(i, j) * n + np.maximum(i, j)
    uniq, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    g = np.bincount(inverse, a / (cl1 + cl2))
    i, j, vertical, nrm = i[first], j[first], vertical[first], nrm[first]
    cl1, cl2 = cl1[first], cl2[first]
    t1, t2 = thick[i], thick[j]
    # MODFLOW: vertical C = hwva k / (cl1 + cl2); horizontal C = hwva k t1 t2 /
    # (t1 cl2 + t2 cl1) (confined, each cell's own thickness): both equal g k
    hw = np.where(vertical, g * (cl1 + cl2), g * (t1 * cl2 + t2 * cl1) / (t1 * t2))
    ang = np.degrees(np.arctan2(nrm[:, 1], nrm[:, 0])) % 360.0
    ang = np.where(vertical, 0.0, ang)
    m = uniq.size
    src = np.concatenate([i, j, np.arange(n)])
    dst = np.concatenate([j, i, np.arange(n)])
    diag = np.concatenate([np.zeros(2 * m, bool), np.ones(n, bool)])
    layer = np.asarray(grid.cell_layer, dtype=np.int64) + 1 \
        if grid.cell_layer is not None and np.all(grid.cell_layer >= 0) else np.ones(n, int)
    ihc = np.concatenate([np.where(vertical, 0, 1), np.where(vertical, 0, 1), layer])
    cl12 = np.concatenate([cl1, cl2, np.arange(1, n + 1)])
    hwva = np.concatenate([hw, hw, np.arange(1, n + 1)])
    angle = np.concatenate([ang, np.where(vertical, 0.0, (ang + 180.0) % 360.0),
                            np.arange(1, n + 1)])
    order = np.lexsort((np.where(diag, -1, dst), src))  # per cell: itself, then increasing
    iac = np.bincount(src, minlength=n)
    return {"nodes": n, "nja": int(src.size), "top": top, "bot": bot, "area": area,
            "iac": iac, "ja": dst[order], "ihc": ihc[order], "cl12": cl12[order],
            "hwva": hwva[order], "angldegx": angle[order].astype(np.float64)}


def write_modflow_disu(grid: Grid, workspace: str | os.PathLike, *, name: str = "model",
                       k: ArrayLike = 1.0, k33: ArrayLike | None = None,
                       strt: ArrayLike | None = None, centers: str | ArrayLike = "sites",
                       length_units: str = "meters", exe_name: str = "mf6",
                       ghb: Any = None, chd: Any = None, wells: Any = None,
                       well_rates: Any = None, hfb: Any = None, well_package: str = "wel",
                       well_heads: Any = None, maw_radius: float | None = None) -> Any:
    """Write a MODFLOW 6 simulation on any 3D grid (DISU, unstructured) with flopy.

    For 3D PEBI grids (``clipped_pebi_3d``, ``composite_pebi_grid_3d``, the hierarchy)
    and for layered grids with removed or pinched-out cells, which DISV cannot hold.
    What is written:

    * every cell a node, ``top`` / ``bot`` its highest and lowest elevation (minus the
      depth on grids whose z is depth), ``area = volume / (top - bot)`` (so MODFLOW's cell
      volume is the cell's volume);
    * one connection per pair of cells sharing faces: vertical (``ihc = 0``) where the
      face normal is within 60 degrees of vertical, else horizontal (``ihc = 1``);
      ``cl12`` the distance from the cell's site to the face plane; ``hwva`` chosen so
      that MODFLOW's conductance equals the two-point transmissibility ``K A / (d1 + d2)``
      for a uniform K: the face area for vertical connections, and ``A (t1 d2 + t2 d1) /
      (t1 t2 (d1 + d2))`` for horizontal ones (MODFLOW multiplies the width by each cell's
      thickness ``t`` for a confined cell), ``A / t`` where both cells are ``t`` thick;
      ``angldegx`` the direction of the face normal in the x-y plane.
    * IC (``strt``, default the cell tops), NPF (``k``, ``k33``, confined cells), and the
      stress packages asked for.

    Parameters
    ----------
    grid : Grid
        A 3D grid.
    workspace : str or os.PathLike
        Folder of the simulation (created if missing).
    name : str
        Simulation and model name.
    k, k33 : float or (num_cells,) array_like
        Horizontal and vertical hydraulic conductivity [L/T]; ``k33`` defaults to ``k``.
    strt : float or array_like, optional
        Starting heads, default the cell tops.
    centers : {"sites", "centroids"} or array_like
        The cell centres ``cl12`` is measured from; default the sites.
    length_units, exe_name : str
        DISU ``LENGTH_UNITS``; the MODFLOW 6 program flopy would run (not run here).
    ghb : mapping of boundary selection to head, or list of (selection, head), optional
        General-head boundaries on faces (selections as
        :meth:`~pebigrid.flow.connections.BoundaryFaces.where`; a head is a number or a
        function of the face points): one GHB per face, conductance ``K A / d`` from the
        site to the foot of the perpendicular on the face, where the head is given, so
        that the flux of a linear head field is exact.
    chd : same as ``ghb``, optional
        Constant heads in the cells that own the selected faces (a function gets the
        sites).
    wells : True, sequence of WellCompletion, or sequence of paths, optional
        WEL wells: the grid's own well paths (``True``), the completions given, or paths
        (polylines, or ``(x, y)`` for a vertical well) completed here.
    well_rates : float, sequence or mapping of well name to float
        Pumping rate of every well [L^3/T; negative extracts], shared among its cells by
        Peaceman well index; a well without a rate (``None``) is left out.
    hfb : float or mapping of fault index to float, optional
        HFB barriers on the fault faces between horizontally connected cells, with that
        hydraulic characteristic [1/T] (barrier K / barrier thickness).
    well_package : {"wel", "maw"}
        ``"maw"`` writes the wells as MAW multi-aquifer wells instead of WEL: one per
        well, a connection per completed cell with the conductance K x Peaceman index
        (CONDEQN SPECIFIED), so MODFLOW shares the rate among the cells by their heads;
        a well takes a rate (``well_rates``) or a head (``well_heads``).
    well_heads : float, sequence or mapping of well name to float, optional
        MAW: the head of head-controlled wells [L] (``None`` where the well takes a rate).
    maw_radius : float, optional
        MAW well radius [L]; default the completions' radius.

    Returns
    -------
    flopy.mf6.MFSimulation
        The simulation, already written.

    Raises
    ------
    InvalidGridError
        If the grid is not 3D or a cell has no vertical extent.
    OptionError
        For bad package options.
    """
    from ._modflow_bc import add_packages, stress_data

    if not isinstance(grid, Grid):
        raise TypeError(f"expected a pebigrid.Grid, got {type(grid).__name__}")
    d = disu_arrays(grid, centers)
    import flopy

    sim, gwf = _simulation(workspace, name, exe_name)
    flopy.mf6.ModflowGwfdisu(gwf, length_units=length_units, **{
        key: (v.tolist() if isinstance(v, np.ndarray) and key in ("iac", "ja", "ihc")
              else v) for key, v in d.items()})
    flopy.mf6.ModflowGwfic(gwf, strt=d["top"] if strt is None else strt)
    flopy.mf6.ModflowGwfnpf(gwf, k=k, k33=k if k33 is None else k33)
    cellid = [(c,) for c in range(grid.num_cells)]
    add_packages(gwf, stress_data(grid, cellid, k=k, ghb=ghb, chd=chd, wells=wells,
                                  well_rates=well_rates, hfb=hfb, centers=centers,
                                  well_package=well_package, well_heads=well_heads,
                                  maw_radius=maw_radius, elevations=(d["top"], d["bot"])))
    sim.write_simulation(silent=True)
    return sim


def write(grid: Grid, path: str | os.PathLike, **options: Any) -> None:
    """Write a MODFLOW 6 simulation whose DISV file is ``path`` (``folder/name.disv``), or
    whose DISU file is (``folder/name.disu``: :func:`write_modflow_disu`, 3D grids).

    The workspace is the folder of ``path`` and the model name its stem; other options go
    to :func:`write_modflow_disv`, with ``top=0.0`` and ``botm=-1.0`` unless given (2D
    grids; a layered grid brings its own layer surfaces).
    """
    p = Path(path)
    if "name" in options or "workspace" in options:
        raise TypeError(f"the path names the workspace and the model (folder/name"
                        f"{p.suffix}); do not pass name or workspace")
    if p.suffix.lower() == ".disu":
        write_modflow_disu(grid, p.parent, name=p.stem, **options)
        return
    if grid.dim == 2:
        options.setdefault("top", 0.0)
        options.setdefault("botm", -1.0)
    write_modflow_disv(grid, p.parent, name=p.stem, **options)


def writer_for(path: str | os.PathLike):
    """The function whose options :func:`write` takes (for the up-front option check;
    ``name`` and ``workspace`` come from the path)."""
    return write_modflow_disu if Path(path).suffix.lower() == ".disu" else write_modflow_disv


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
    if p.suffix.lower() == ".disu":
        raise ReadError(
            f"cannot read {str(p)!r} as a grid: a DISU model holds cells and connections, "
            f"not the faces of a grid; load it with flopy.mf6.MFSimulation.load("
            f"sim_ws={str(p.parent)!r})")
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
        rings.append(np.asarray(r[4:4 + n], np.int64)[::-1])  # MODFLOW is clockwise
        centres.append((float(r[1]), float(r[2])))
    info = {"top": np.asarray(dis.top.array, float), "botm": np.asarray(dis.botm.array, float)}
    if dis.idomain.array is not None:
        info["idomain"] = np.asarray(dis.idomain.array, np.int64)
    try:
        return grid_from_polygons_2d(xy, rings, sites=np.array(centres), kind="modflowDisv",
                                     info=info)
    except InvalidGridError as e:
        raise ReadError(f"{str(p)!r}: {e}") from None
