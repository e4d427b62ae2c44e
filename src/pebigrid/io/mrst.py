"""MRST grid structure ``G`` in a MATLAB ``.mat`` file (v5 format, via scipy.io).

This module holds the whole mapping between a :class:`~pebigrid.grid.Grid` and MRST's grid
structure (MRST core ``grid_structure.m``); nothing else in pebigrid knows about it.

MRST fields
-----------
All indices are 1-based and stored as doubles, as MRST does; ``0`` means outside.

===========================  ===============  =================================================
field                        size             content
===========================  ===============  =================================================
``cells.num``                1                number of cells
``cells.facePos``            (num_cells+1)x1  CSR pointers into ``cells.faces``, from 1
``cells.faces``              nnz x 1          faces of each cell (one column, as upr grids)
``cells.indexMap``           num_cells x 1    ``(1:num_cells)'``
``faces.num``                1                number of faces
``faces.nodePos``            (num_faces+1)x1  CSR pointers into ``faces.nodes``, from 1
``faces.nodes``              nnz x 1          nodes of each face (cyclic in 3D)
``faces.neighbors``          num_faces x 2    the two cells, 0 outside; the normal points
                                              from column 1 to column 2 (pebigrid's convention)
``nodes.num``                1                number of nodes
``nodes.coords``             num_nodes x dim  coordinates; in 3D z is depth, MRST's convention (see write)
``griddim``                  1                2 or 3
``type``                     1x1 cell         MRST name of the constructor, e.g.
                                              ``{'clippedPebi2D'}`` (``Grid.kind`` otherwise)
``faces.tag``                num_faces x 1    ``face_constraint + 1``: 0 for none, k + 1 for
                                              the face constraint of index k
``cells.tag``                num_cells x 1    ``cell_constraint + 1``, likewise
===========================  ===============  =================================================

upr marks fault faces and well cells with logical tags; ``G.faces.tag > 0`` selects the same
faces here, and the value also says which constraint.

Geometry, the fields MRST's ``computeGeometry`` adds (so MATLAB users need not call it),
computed by :attr:`Grid.geometry` with the same triangle/tetrahedron decomposition:
``cells.volumes``, ``cells.centroids``, ``faces.areas``, ``faces.normals`` (area-weighted:
their norm is the face area, as MRST's), ``faces.centroids``.  They are not read back.

pebigrid fields (0-based labels, exactly as in the Grid)
--------------------------------------------------------
``faces.constraint`` and ``cells.constraint`` (-1 for none), ``faces.boundarySegment``
(-1 for interior faces), ``cells.siteIndex`` (0-based index into the sites passed to the
builder), ``cells.layer`` (-1 outside layered grids), ``cells.sites`` (num_cells x dim) and
``G.kind`` (the ``Grid.kind`` string).  These are **not** shifted to 1-based: they are labels
into the Python-side lists, and :func:`read` restores the Grid from them exactly.

Reading a ``.mat`` file that MRST itself saved (``save('g.mat', 'G')``, v7 or older, not
``-v7.3``) also works: fields pebigrid did not write take their defaults, ``kind`` comes
from ``G.type`` (its first entry, unchanged), and the faces of each 2D cell are put into
counter-clockwise order when they form one cycle.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import OptionError, PebigridError, ReadError
from ..grid.vertical import grid_vertical, in_vertical
from ..grid.core import Csr, Grid
from ._common import check_readable, grid_from_arrays

__all__ = ["MRST_TYPES", "read", "to_mrst", "write"]

#: ``Grid.kind`` in snake_case -> the MRST function that builds the same grid, for
#: ``G.type``.  Other kinds (including MRST names such as ``"clippedPebi2D"``, which the
#: builders use) are stored in ``G.type`` unchanged.
MRST_TYPES: dict[str, str] = {
    "clipped_pebi_2d": "clippedPebi2D",
    "pebi_grid_2d": "pebiGrid2D",
    "composite_pebi_grid_2d": "compositePebiGrid2D",
    "cpg_2d": "CPG2D",
    "mirrored_pebi_3d": "mirroredPebi3D",
    "composite_pebi_grid_3d": "compositePebiGrid3D",
    "make_layered_grid": "makeLayeredGrid",
    "remove_cells": "removeCells",
}


def _col(a: ArrayLike) -> NDArray[np.float64]:
    """As an (n, 1) column of doubles."""
    return np.asarray(a, dtype=np.float64).reshape(-1, 1)


def to_mrst(grid: Grid) -> dict[str, Any]:
    """The MRST grid structure of ``grid`` as nested dicts of numpy arrays.

    Parameters
    ----------
    grid : Grid

    Returns
    -------
    dict
        ``{"cells": {...}, "faces": {...}, "nodes": {...}, "griddim": ..., "type": ...,
        "kind": ...}`` with the fields listed in the module docstring; ``scipy.io.savemat``
        turns the dicts into MATLAB structs.

    Examples
    --------
    >>> from pebigrid.builders.cartesian import cartesian_grid_2d
    >>> G = to_mrst(cartesian_grid_2d((2, 1), (2.0, 1.0)))
    >>> G["cells"]["facePos"].ravel().tolist(), G["faces"]["neighbors"][:2].tolist()
    ([1.0, 5.0, 9.0], [[1.0, 0.0], [1.0, 2.0]])
    """
    geo = grid.geometry
    mrst_type = np.empty((1, 1), dtype=object)
    mrst_type[0, 0] = MRST_TYPES.get(grid.kind, grid.kind)
    cells = {
        "num": float(grid.num_cells),
        "facePos": _col(grid.cell_faces.indptr + 1),
        "faces": _col(grid.cell_faces.indices + 1),
        "indexMap": _col(np.arange(1, grid.num_cells + 1)),
        "tag": _col(grid.cell_constraint + 1),
        "volumes": _col(geo.cell_volumes),
        "centroids": np.asarray(geo.cell_centroids, dtype=np.float64),
        "constraint": _col(grid.cell_constraint),
        "sites": np.asarray(grid.sites, dtype=np.float64),
        "siteIndex": _col(grid.site_index),
        "layer": _col(grid.cell_layer),
    }
    faces = {
        "num": float(grid.num_faces),
        "nodePos": _col(grid.face_nodes.indptr + 1),
        "nodes": _col(grid.face_nodes.indices + 1),
        "neighbors": np.asarray(grid.neighbors + 1, dtype=np.float64),
        "tag": _col(grid.face_constraint + 1),
        "areas": _col(geo.face_areas),
        "normals": np.asarray(geo.face_normals * geo.face_areas[:, None], dtype=np.float64),
        "centroids": np.asarray(geo.face_centroids, dtype=np.float64),
        "constraint": _col(grid.face_constraint),
        "boundarySegment": _col(grid.boundary_segment),
    }
    nodes = {"num": float(grid.num_nodes), "coords": np.asarray(grid.nodes, dtype=np.float64)}
    return {"cells": cells, "faces": faces, "nodes": nodes, "griddim": float(grid.dim),
            "type": mrst_type, "kind": grid.kind}


def write(grid: Grid, path: str | os.PathLike, *, wells=None,
          permeability=None, bc=None, vertical: str = "depth") -> None:
    """Write ``grid`` as the variable ``G`` of a MATLAB v5 ``.mat`` file.

    ``load(path)`` in MATLAB or Octave then gives an MRST grid that ``computeGeometry(G)``
    accepts; the geometry fields are already there.

    Parameters
    ----------
    grid : Grid
    path : str or os.PathLike
    wells : list of WellCompletion or True, optional
        Also write ``W``, an MRST well structure array with the fields ``addWell`` makes
        (``cells`` 1-based, ``type = 'bhp'``, ``val = 0``, ``r``, ``dir``, ``WI``, ``dZ``,
        ``name``, ``compi = [1 0 0]``, ``refDepth``, ``sign``, ``status``, ``cstatus``,
        ...): set ``W(k).type`` and ``W(k).val`` and pass it to ``incompTPFA(...,
        'wells', W)``.  ``True`` computes the completions of the grid's own well paths
        (:func:`pebigrid.well_completions` with ``permeability``).
    permeability : optional
        Also write ``rock.perm`` (MRST's ``makeRock`` layout: one column, or ``dim``
        columns for a diagonal), as :func:`pebigrid.flow.permeability_tensors` reads it;
        used for ``wells=True``.
    bc : mapping of boundary selection to pressure, or list of (selection, pressure)
        Also write ``bc``, MRST's boundary-condition structure as ``addBC`` makes it
        (``face`` 1-based, ``type = 'pressure'``, ``value`` [Pa], ``sat = 1``): the faces
        a selection picks (:meth:`~pebigrid.flow.connections.BoundaryFaces.where`:
        ``True``, segment labels, ``"top"``, ...) at that pressure, a number or a function
        of the face centroids; pass it as ``incompTPFA(..., 'bc', bc)``.  A face picked
        twice keeps its first pressure.
    vertical : {"depth", "elevation", "as-is"}
        What the file's z means; default depth, MRST's convention (its gravity points to
        +z): a 3D grid whose z is elevation (every 3D grid but layered ones, which say
        ``G.info["vertical"] == "depth"``) is written mirrored, z = -elevation, with its
        faces re-oriented; ``"as-is"`` keeps the grid's z.  The variable
        ``pebigrid_vertical`` (``file``, ``grid``) records both, so that :func:`read` gives
        the grid back as it was.

    Examples
    --------
    >>> import os, tempfile
    >>> from scipy.io import loadmat
    >>> from pebigrid.builders.cartesian import cartesian_grid_2d
    >>> g = cartesian_grid_2d((3, 2), (3.0, 2.0))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write(g, os.path.join(d, "g.mat"), bc={3: 2e7, 1: 1e7})
    ...     m = loadmat(os.path.join(d, "g.mat"))
    >>> bc = m["bc"][0, 0]
    >>> bc["face"].ravel().astype(int).tolist(), bc["value"].ravel().tolist()
    ([1, 4, 5, 8], [20000000.0, 10000000.0, 20000000.0, 10000000.0])
    """
    from scipy.io import savemat

    own = grid_vertical(grid)
    shown = in_vertical(grid, vertical)
    content = {"G": to_mrst(shown)}
    if shown.dim == 3:
        content["pebigrid_vertical"] = {"file": grid_vertical(shown), "grid": own}
    if permeability is not None:
        content["rock"] = {"perm": _mrst_perm(grid, permeability)}
    if wells is not None and wells is not False:
        if wells is True:
            from ..flow.wells import well_completions

            wells = well_completions(grid, permeability=1.0 if permeability is None
                                     else permeability)
        content["W"] = _mrst_wells(shown, wells)
    if bc is not None and bc is not False:
        content["bc"] = _mrst_bc(grid, bc)
    with open(path, "wb") as f:
        savemat(f, content, format="5", oned_as="column", do_compression=False)


def _mrst_bc(grid: Grid, bc) -> dict:
    """MRST's ``addBC`` structure: pressure on the selected boundary faces."""
    from collections.abc import Mapping

    from ..flow.connections import connections

    b = connections(grid, centers="centroids").boundary   # faces only: any centres do
    pairs = list(bc.items()) if isinstance(bc, Mapping) else [tuple(p) for p in bc]
    value = np.full(b.faces.size, np.nan)
    for which, pressure in pairs:
        sel = b.where(which)
        sel = sel[np.isnan(value[sel])]
        if callable(pressure):
            v = np.asarray(pressure(b.face_centers[sel]), dtype=np.float64).reshape(-1)
            if v.shape != sel.shape:
                raise OptionError(f"the bc pressure function must return one value per "
                                  f"face ({sel.size}), got shape {v.shape}")
        else:
            v = np.full(sel.size, float(pressure))
        if not np.all(np.isfinite(v)):
            raise OptionError("bc pressures must be finite")
        value[sel] = v
    keep = np.flatnonzero(~np.isnan(value))
    if keep.size == 0:
        raise OptionError("bc selects no boundary face")
    order = keep[np.argsort(b.faces[keep], kind="stable")]
    types = np.empty((1, order.size), dtype=object)
    types[0, :] = "pressure"
    return {"face": (b.faces[order] + 1).astype(np.float64).reshape(-1, 1), "type": types,
            "value": value[order].reshape(-1, 1), "sat": np.ones((order.size, 1))}


def _mrst_perm(grid: Grid, permeability) -> NDArray[np.float64]:
    from ..flow.connections import permeability_tensors

    k = permeability_tensors(grid, permeability)
    diag = np.diagonal(k, axis1=1, axis2=2)
    off = k - diag[:, :, None] * np.eye(grid.dim)
    if np.any(off != 0):
        i, j = np.triu_indices(grid.dim)  # MRST's full-tensor layout: kxx kxy (kxz) kyy ...
        return np.ascontiguousarray(k[:, i, j])
    if np.all(diag == diag[:, :1]):
        return np.ascontiguousarray(diag[:, :1])
    return np.ascontiguousarray(diag)


def _mrst_wells(grid: Grid, wells) -> NDArray:
    """MRST's well structure array (``addWell``'s fields) of completion tables."""
    fields = ("cells", "type", "val", "r", "dir", "WI", "dZ", "heel", "name", "compi",
              "refDepth", "defaulted", "lims", "cp", "components", "sign", "status",
              "vfp_index", "cstatus")
    empty = np.zeros((0, 0))
    out = np.empty((len(wells), 1), dtype=[(f, object) for f in fields])
    for k, w in enumerate(wells):
        n = w.num_completions
        if grid.dim == 3:
            dz = grid.geometry.cell_centroids[w.cells, 2]  # refDepth 0, z down in MRST
            axis = np.argmax(np.abs(np.nan_to_num(w.segments)), axis=1) if n else []
            direction = "".join("xyz"[a] for a in axis) or "z"
        else:
            dz = np.zeros(n)
            direction = "z" * max(n, 1)
        out[k, 0] = (
            np.asarray(w.cells, dtype=np.float64).reshape(-1, 1) + 1, "bhp", 0.0,
            np.full((n, 1), w.radius), np.array(list(direction)).reshape(-1, 1)
            if n > 1 else direction, np.asarray(w.well_index).reshape(-1, 1),
            np.asarray(dz, dtype=np.float64).reshape(-1, 1), empty, w.name,
            np.array([[1.0, 0.0, 0.0]]), 0.0, empty, empty, empty, empty, 0.0, True,
            empty, np.ones((n, 1), dtype=bool))
    return out


# --------------------------------------------------------------------------- reading
class _Struct:
    """Field access on a MATLAB struct loaded by ``loadmat(struct_as_record=True)``."""

    def __init__(self, value: Any, name: str, prefix: str) -> None:
        arr = np.asarray(value)
        if arr.dtype.names is None or arr.size != 1:
            raise ReadError(f"{prefix}: {name} must be a 1x1 struct, got "
                            f"{arr.dtype if arr.dtype.names is None else arr.shape}")
        self.value = arr.reshape(-1)[0]
        self.name = name
        self.prefix = prefix

    def has(self, field: str) -> bool:
        return field in self.value.dtype.names

    def get(self, field: str) -> NDArray:
        if not self.has(field):
            raise ReadError(f"{self.prefix}: {self.name}.{field} is missing")
        return np.asarray(self.value[field])

    def struct(self, field: str) -> _Struct:
        return _Struct(self.get(field), f"{self.name}.{field}", self.prefix)

    def numeric(self, field: str, columns: int | None = None) -> NDArray[np.float64]:
        """A numeric field as float64: (n,) if ``columns`` is None, else (n, columns)."""
        a = self.get(field)
        if a.dtype.kind not in "fiub":
            raise ReadError(f"{self.prefix}: {self.name}.{field} must be numeric, got "
                            f"{a.dtype}")
        a = a.astype(np.float64)
        if columns is None:
            if a.ndim == 2 and 1 not in a.shape and a.size:
                raise ReadError(f"{self.prefix}: {self.name}.{field} must be a vector, got "
                                f"size {a.shape[0]}x{a.shape[1]}")
            return a.reshape(-1)
        if a.size == 0:
            return a.reshape(0, columns)
        if a.ndim != 2 or a.shape[1] != columns:
            raise ReadError(f"{self.prefix}: {self.name}.{field} must have {columns} columns, "
                            f"got size {'x'.join(map(str, a.shape))}")
        return a

    def scalar(self, field: str) -> int:
        a = self.numeric(field)
        if a.size != 1:
            raise ReadError(f"{self.prefix}: {self.name}.{field} must be a scalar, got "
                            f"{a.size} values")
        return int(a[0])

    def text(self, field: str) -> str | None:
        """A char array or the first entry of a cell array of strings; None if absent."""
        if not self.has(field):
            return None
        a = self.get(field)
        while a.dtype == object and a.size:
            a = np.asarray(a.reshape(-1)[0])
        if a.dtype.kind != "U":
            return None
        return "".join(a.reshape(-1).tolist())


def _from_mrst(G: _Struct, prefix: str) -> tuple[dict[str, NDArray], str, bool]:
    cells = G.struct("cells")
    faces = G.struct("faces")
    nodes = G.struct("nodes")
    dim = G.scalar("griddim") if G.has("griddim") else None
    coords = nodes.get("coords")
    if coords.ndim != 2:
        raise ReadError(f"{prefix}: G.nodes.coords must be a matrix, got {coords.ndim}-D")
    if dim is None:
        dim = coords.shape[1]
    if dim not in (2, 3):
        raise ReadError(f"{prefix}: G.griddim must be 2 or 3, got {dim}")
    coords = nodes.numeric("coords", coords.shape[1])
    if coords.shape[1] < dim:
        raise ReadError(f"{prefix}: G.nodes.coords has {coords.shape[1]} columns, "
                        f"G.griddim is {dim}")
    cell_faces = cells.get("faces")
    if cell_faces.ndim == 2 and cell_faces.shape[1] > 1:
        cell_faces = cell_faces[:, :1]  # Cartesian grids add a direction column
    face_pos = cells.numeric("facePos") - 1
    node_pos = faces.numeric("nodePos") - 1
    nc, nf = face_pos.size - 1, node_pos.size - 1
    for what, s, n in (("cells", cells, nc), ("faces", faces, nf),
                       ("nodes", nodes, coords.shape[0])):
        if s.has("num") and s.scalar("num") != n:
            raise ReadError(f"{prefix}: G.{what}.num is {s.scalar('num')} but its arrays "
                            f"give {n}")

    def optional(s: _Struct, field: str, default: NDArray, columns: int | None = None):
        return s.numeric(field, columns) if s.has(field) else default

    ours = faces.has("constraint") and G.has("kind")
    arrays = {
        "nodes": coords[:, :dim],
        "face_nodes_indptr": node_pos,
        "face_nodes_indices": faces.numeric("nodes") - 1,
        "cell_faces_indptr": face_pos,
        "cell_faces_indices": np.asarray(cell_faces, dtype=np.float64).reshape(-1) - 1,
        "neighbors": faces.numeric("neighbors", 2) - 1,
        "sites": optional(cells, "sites", np.full((nc, dim), np.nan), dim),
        "face_constraint": optional(faces, "constraint", np.full(nf, -1.0)),
        "cell_constraint": optional(cells, "constraint", np.full(nc, -1.0)),
        "boundary_segment": optional(faces, "boundarySegment", np.full(nf, -1.0)),
        "site_index": optional(cells, "siteIndex", np.arange(nc, dtype=np.float64)),
        "cell_layer": optional(cells, "layer", np.full(nc, -1.0)),
    }
    kind = G.text("kind")
    if kind is None:  # a grid MRST saved: its first constructor name, e.g. 'clippedPebi2D'
        kind = G.text("type") or "mrst"
    return arrays, kind, ours


def read(path: str | os.PathLike) -> Grid:
    """Read the MRST grid ``G`` of a ``.mat`` file.

    Parameters
    ----------
    path : str or os.PathLike
        A MATLAB v4/v5/v7 file (not v7.3/HDF5) holding a variable ``G``.

    Returns
    -------
    Grid
        For files :func:`write` produced, arrays equal bit for bit to those written.

    Raises
    ------
    ReadError
        If the file is missing, not a readable MAT-file (e.g. truncated), has no variable
        ``G``, or ``G`` lacks a topology field or is inconsistent.
    """
    from scipy.io import loadmat
    from scipy.io.matlab import MatReadError

    p = check_readable(path)
    prefix = f"cannot read {str(p)!r} as an MRST .mat file"
    try:
        data = loadmat(p, squeeze_me=False, struct_as_record=True, chars_as_strings=True)
    except NotImplementedError as err:  # v7.3 (HDF5) files
        raise ReadError(f"{prefix}: {err}; save with -v7 instead") from err
    except (MatReadError, OSError, ValueError, TypeError, EOFError, IndexError, KeyError,
            zlib.error) as err:
        raise ReadError(f"{prefix}: corrupt or truncated file ({type(err).__name__}: "
                        f"{err})") from err
    if "G" not in data:
        names = sorted(k for k in data if not k.startswith("__"))
        raise ReadError(f"{prefix}: expected a variable G, got "
                        f"{names if names else 'no variables (empty or truncated file?)'}")
    arrays, kind, ours = _from_mrst(_Struct(data["G"], "G", prefix), prefix)
    grid = grid_from_arrays(arrays, kind, p, " as an MRST .mat file")
    if not ours and grid.dim == 2:
        grid = _counter_clockwise(grid)
    if "pebigrid_vertical" in data and grid.dim == 3:
        try:
            v = _Struct(data["pebigrid_vertical"], "pebigrid_vertical", prefix)
            in_file, own = (str(np.asarray(v.get(k)).ravel()[0]) for k in ("file", "grid"))
        except (ReadError, IndexError) as err:
            raise ReadError(f"{prefix}: corrupt pebigrid_vertical ({err})") from err
        if in_file != own or in_file == "depth":
            grid = in_vertical(replace(grid, _info={**grid._info, "vertical": in_file}),
                               own)
    return grid


def _counter_clockwise(grid: Grid) -> Grid:
    """Return the 2D grid with the faces of each cell in traversal order.

    MRST does not order ``cells.faces``; pebigrid's 2D grids do.  Cells whose faces do not
    form one cycle leave the grid unchanged.
    """
    from .vtk import traversal_order_2d

    try:
        order, _ = traversal_order_2d(grid)
    except PebigridError:
        return grid
    return Grid(grid.nodes, grid.face_nodes,
                Csr(grid.cell_faces.indptr, grid.cell_faces.indices[order]),
                grid.neighbors, sites=grid.sites, face_constraint=grid.face_constraint,
                cell_constraint=grid.cell_constraint, boundary_segment=grid.boundary_segment,
                site_index=grid.site_index, cell_layer=grid.cell_layer, kind=grid.kind)
