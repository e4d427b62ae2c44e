"""Boundary conditions, wells and fault barriers of a MODFLOW 6 model (GHB, CHD, WEL, HFB),
from a pebigrid grid whose cells are the model's cells.

The writers (:func:`~pebigrid.io.modflow.write_modflow_disv`,
:func:`~pebigrid.io.modflow.write_modflow_disu`) pass the 3D grid of the model (a layered
grid, or any 3D grid for DISU) and the MODFLOW cell id of each of its cells; this module
turns the user's selections into flopy package data:

* ``ghb``: general-head boundaries *on faces*.  One entry per selected boundary face, with
  the conductance ``K A / d`` of the two-point flux from the cell's site to the foot of the
  perpendicular on the face, where the head is given: the boundary flux is then exact for
  a linear head field (MODFLOW's CHD holds a cell's own head instead, half a cell inside).
* ``chd``: constant heads *in cells*: the cells that own a selected boundary face.
* ``wells`` (``True``: the grid's own, completions, or paths as
  :func:`pebigrid.well_completions` takes them) with ``well_rates``: WEL entries, each well's rate shared among its completed
  cells in proportion to their Peaceman well index (:func:`pebigrid.well_completions`).
* ``well_package="maw"``: MAW multi-aquifer wells instead, one per completion table,
  every completed cell a connection with the conductance K x Peaceman index (CONDEQN
  SPECIFIED), the well controlled by a rate or a head (``well_heads``).
* ``hfb``: horizontal-flow barriers on the fault faces (``G.face_constraint >= 0``)
  between horizontally connected cells, with a hydraulic characteristic (K / thickness of
  the barrier [1/T]) per fault or for all.

Heads are numbers, or callables of the points (the foot points for GHB, the cell sites for
CHD, in the grid's coordinates, shape (n, 3)) returning one head per point.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import OptionError
from ..flow.wells import per_well
from ..grid.core import Grid


def _pairs(spec: Any, what: str) -> list[tuple[Any, Any]]:
    """``{selection: value}`` or ``[(selection, value), ...]`` as a list of pairs."""
    if spec is None:
        return []
    if isinstance(spec, Mapping):
        return list(spec.items())
    try:
        pairs = [tuple(p) for p in spec]
    except TypeError:
        raise OptionError(f"{what} must be a mapping of boundary selection to head, or a "
                          f"list of (selection, head) pairs, got {spec!r}") from None
    if any(len(p) != 2 for p in pairs):
        raise OptionError(f"{what} pairs must be (selection, head), got {spec!r}")
    return pairs


def _heads(value: Any, points: NDArray, what: str) -> NDArray[np.float64]:
    if callable(value):
        h = np.asarray(value(points), dtype=np.float64).reshape(-1)
        if h.shape != (points.shape[0],):
            raise OptionError(f"the {what} head function must return one head per point "
                              f"({points.shape[0]}), got shape {h.shape}")
    else:
        try:
            h = np.full(points.shape[0], float(value))
        except (TypeError, ValueError):
            raise OptionError(f"a {what} head is a number or a function of the points, got "
                              f"{value!r}") from None
    if not np.all(np.isfinite(h)):
        raise OptionError(f"the {what} heads must be finite")
    return h


def _xyz(points: NDArray) -> NDArray[np.float64]:
    out = np.zeros((points.shape[0], 3))
    out[:, :points.shape[1]] = points
    return out


def stress_data(grid: Grid, cellid: list[tuple[int, ...]], *, k: Any = 1.0,
                ghb: Any = None, chd: Any = None, wells: Any = None,
                well_rates: Any = None, hfb: Any = None, centers: Any = "sites",
                well_package: str = "wel", well_heads: Any = None, maw_radius: Any = None,
                elevations: tuple[NDArray, NDArray] | None = None,
                vertical_faces: Callable[[NDArray], NDArray] | None = None
                ) -> dict[str, Any]:
    """flopy ``stress_period_data`` (GHB, CHD, WEL) and HFB data of the model's cells.

    Parameters
    ----------
    grid : Grid
        The model's cells (3D): cell ``c`` is MODFLOW cell ``cellid[c]``.
    cellid : list of tuple of int
        The 0-based MODFLOW cell id of every cell.
    k : float or (num_cells,) array_like
        Hydraulic conductivity of every cell (the conductances of GHB, the well indices).
    centers : {"sites", "centroids"} or array_like
        The cell centres the GHB distances are measured from.
    well_package : {"wel", "maw"}
        WEL (rates shared by well index) or MAW (multi-aquifer wells: each completed cell
        a connection with the conductance K x Peaceman index, CONDEQN SPECIFIED; a well
        takes a rate or, with ``well_heads``, a head).
    well_heads, maw_radius : optional
        MAW: heads of head-controlled wells (per well, by name or for all); the well
        radius (default the completions').
    elevations : (top, bottom) of (num_cells,) ndarray, optional
        The MODFLOW elevations of every cell (MAW screens and well bottoms).
    vertical_faces : callable, optional
        ``mask = vertical_faces(normals)`` of the faces that are vertical connections (no
        HFB across them); default ``|n_z| > 0.5``.

    Returns
    -------
    dict
        ``"ghb"``, ``"chd"``, ``"wel"``, ``"hfb"``: lists of flopy rows (empty if unset).
    """
    from ..flow.connections import connections

    conn = connections(grid, permeability=k, centers=centers)
    bnd = conn.boundary
    out: dict[str, Any] = {"ghb": [], "chd": [], "wel": [], "hfb": [], "maw": None}
    for which, head in _pairs(ghb, "ghb"):
        sel = bnd.where(which)
        if np.any(bnd.distances[sel] <= 0):
            raise OptionError("a GHB face has its cell's centre on or outside it (a site "
                              "outside its cell at a reflex corner): use chd there")
        h = _heads(head, _xyz(bnd.points[sel]), "ghb")
        for c, hv, cond in zip(bnd.cells[sel].tolist(), h.tolist(),
                               bnd.transmissibilities[sel].tolist()):
            out["ghb"].append([cellid[c], hv, cond])
    seen: set[int] = set()
    for which, head in _pairs(chd, "chd"):
        cells = np.unique(bnd.cells[bnd.where(which)])
        cells = np.array([c for c in cells.tolist() if c not in seen], dtype=np.int64)
        h = _heads(head, _xyz(conn.centers[cells]), "chd")
        for c, hv in zip(cells.tolist(), h.tolist()):
            seen.add(c)
            out["chd"].append([cellid[c], hv])
    if wells is not None and wells is not False:
        ws = _completions(grid, k, wells)
        if well_package == "wel":
            if well_heads is not None:
                raise OptionError("well_heads needs well_package='maw' (WEL takes rates)")
            out["wel"] = _wel(ws, cellid, well_rates)
        elif well_package == "maw":
            if elevations is None:  # pragma: no cover - the writers pass them
                raise OptionError("MAW needs the cells' top and bottom elevations")
            out["maw"] = _maw(ws, cellid, well_rates, well_heads, maw_radius, elevations)
        else:
            raise OptionError(f"well_package must be 'wel' or 'maw', got {well_package!r}")
    elif well_rates is not None or well_heads is not None:
        raise OptionError("well_rates / well_heads need wells (True, or the completions)")
    if hfb is not None and hfb is not False:
        out["hfb"] = _hfb(conn, cellid, hfb, vertical_faces)
    return out


def _completions(grid: Grid, k: Any, wells: Any) -> list:
    from ..flow.wells import well_completions

    if wells is True:
        return well_completions(grid, permeability=k)
    ws = list(wells)
    if not all(hasattr(w, "well_index") for w in ws):  # paths: complete them here
        ws = well_completions(grid, ws, permeability=k)
    return ws


def _well_index(w) -> NDArray[np.float64]:
    wi = np.asarray(w.well_index, dtype=np.float64)
    if w.cells.size == 0 or not wi.sum() > 0:
        raise OptionError(f"well {w.name!r} has no completed cell with a well index")
    return wi


def _wel(ws: list, cellid: list, rates: Any) -> list:
    if rates is None:
        raise OptionError("wells need well_rates: a rate per well [L^3/T, negative "
                          "extracts], by name or one for all")
    rows = []
    for w, q in zip(ws, per_well(rates, ws, "well_rates")):
        if q is None:
            continue
        wi = _well_index(w)
        share = float(q) * wi / wi.sum()
        rows.extend([cellid[c], s] for c, s in zip(w.cells.tolist(), share.tolist()))
    return rows


def _maw(ws: list, cellid: list, rates: Any, heads: Any, radius: Any,
         elevations: tuple[NDArray, NDArray]) -> dict[str, list]:
    """MAW package data: one multi-aquifer well per completion table, its connections the
    completed cells with the Peaceman conductance (CONDEQN SPECIFIED: K x well index),
    controlled by a rate (RATE) or a head (WELL_HEAD)."""
    top, bot = elevations
    q = per_well(rates, ws, "well_rates")
    h = per_well(heads, ws, "well_heads")
    packagedata, connectiondata, perioddata = [], [], []
    for n, (w, qn, hn) in enumerate(zip(ws, q, h)):
        if (qn is None) == (hn is None):
            raise OptionError(f"MAW well {w.name!r} needs exactly one of a rate "
                              f"(well_rates) and a head (well_heads)")
        wi = _well_index(w)
        cells = w.cells.tolist()
        r = float(w.radius if radius is None else radius)
        bottom = float(bot[w.cells].min())
        start = float(top[w.cells].max()) if hn is None else max(float(hn), bottom)
        packagedata.append([n, r, bottom, start, "SPECIFIED", len(cells)])
        connectiondata.extend([n, j, cellid[c], float(top[c]), float(bot[c]), float(g), r]
                              for j, (c, g) in enumerate(zip(cells, wi.tolist())))
        perioddata.append([n, "RATE", float(qn)] if hn is None
                          else [n, "WELL_HEAD", float(hn)])
    return {"packagedata": packagedata, "connectiondata": connectiondata,
            "perioddata": perioddata}


def _hfb(conn, cellid: list, hfb: Any, vertical_faces) -> list:
    fault = conn.fault
    if vertical_faces is None:
        vertical = np.abs(conn.normals[:, -1]) > 0.5 if conn.normals.shape[1] == 3 \
            else np.zeros(fault.size, dtype=bool)
    else:
        vertical = vertical_faces(conn.normals)
    across = (fault >= 0) & ~vertical
    if isinstance(hfb, Mapping):
        known = set(np.unique(fault[across]).tolist())
        unknown = sorted(set(hfb) - known)
        if unknown:
            raise OptionError(f"hfb names fault(s) {unknown} with no horizontal face; the "
                              f"faults are {sorted(known)}")
        value = np.array([hfb.get(int(f), np.nan) for f in fault.tolist()], dtype=float)
    else:
        try:
            value = np.full(fault.size, float(hfb))
        except (TypeError, ValueError):
            raise OptionError(f"hfb is a hydraulic characteristic (a number) or a mapping "
                              f"of fault index to one, got {hfb!r}") from None
    take = np.flatnonzero(across & np.isfinite(value))
    if np.any(value[take] < 0):
        raise OptionError("a barrier's hydraulic characteristic must be >= 0")
    a, b = conn.cells[take].T
    return [[cellid[i], cellid[j], v] for i, j, v in
            zip(a.tolist(), b.tolist(), value[take].tolist())]


def add_packages(gwf: Any, data: dict[str, list]) -> None:
    """Add the GHB, CHD, WEL, HFB and MAW packages that have data to the flopy model."""
    import flopy

    if data["ghb"]:
        flopy.mf6.ModflowGwfghb(gwf, stress_period_data={0: data["ghb"]},
                                maxbound=len(data["ghb"]))
    if data["chd"]:
        flopy.mf6.ModflowGwfchd(gwf, stress_period_data={0: data["chd"]},
                                maxbound=len(data["chd"]))
    if data["wel"]:
        flopy.mf6.ModflowGwfwel(gwf, stress_period_data={0: data["wel"]},
                                maxbound=len(data["wel"]))
    if data["hfb"]:
        flopy.mf6.ModflowGwfhfb(gwf, stress_period_data={0: data["hfb"]},
                                maxhfb=len(data["hfb"]))
    if data.get("maw"):
        maw = data["maw"]
        flopy.mf6.ModflowGwfmaw(gwf, nmawwells=len(maw["packagedata"]),
                                packagedata=maw["packagedata"],
                                connectiondata=maw["connectiondata"],
                                perioddata={0: maw["perioddata"]})
