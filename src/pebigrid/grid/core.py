"""The central data structure: an immutable, struct-of-arrays polygonal/polyhedral grid.

Conventions (as MRST, but 0-based):

* ``face_nodes`` and ``cell_faces`` are CSR arrays (:class:`Csr`).
* ``neighbors[f] = (c0, c1)``; ``-1`` means outside the domain.  The unit normal of face
  ``f`` points from ``c0`` to ``c1``.  In 2D the normal of a face with nodes ``(a, b)`` is
  ``[dy, -dx]`` of ``b - a``; in 3D it follows the right-hand rule of the cyclic node order.
* Geometry (face areas, normals, centroids, cell volumes and centroids) is computed on
  first access, vectorised over the CSR arrays, and cached.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidGridError
from .arrays import Csr, Geometry, _frozen, read_only  # noqa: F401  (re-exported)

__all__ = ["Csr", "Geometry", "Grid"]


@dataclass(frozen=True, eq=False)
class Grid:
    """An unstructured grid of polygonal (2D) or polyhedral (3D) cells.

    All arrays are read-only; operations that change a grid return a new one.

    Parameters
    ----------
    nodes : (num_nodes, dim) array_like of float
        Node coordinates in the user's units and coordinates (never rescaled).
    face_nodes : Csr
        Nodes of each face: 2 per face in 2D, cyclically ordered in 3D.
    cell_faces : Csr
        Faces of each cell (in 2D, in counter-clockwise order around the cell).
    neighbors : (num_faces, 2) array_like of int
        The two cells of each face, ``-1`` outside the domain.
    sites : (num_cells, dim) array_like of float, optional
        The generating point of each cell (default: none, stored as NaN).
    face_constraint, cell_constraint : array_like of int, optional
        Index in the user's list of the face (fault/fracture) or cell (well) constraint;
        ``-1`` for none.
    boundary_segment : (num_faces,) array_like of int, optional
        For a boundary face, the index of the boundary-polygon edge it lies on; -1 otherwise.
    site_index : (num_cells,) array_like of int, optional
        Index, in the sites the user passed, of the site that generated each cell.  A site
        whose Voronoi cell a non-convex boundary cuts into pieces generates several cells.
    cell_layer : (num_cells,) array_like of int, optional
        Layer of each cell in layered (2.5D) grids, -1 otherwise.
    kind : str
        Name of the constructor that built the grid (stored as MRST's ``G.type``).
    cell_data, face_data : mapping of str to array_like, optional
        Further per-cell and per-face arrays (first axis ``num_cells`` / ``num_faces``):
        the 2D cell under a layered cell (``cell_2d``), a cell's compartment, the layer
        interface of a face (``face_interface``), a property.  Stored read-only; edits
        (:func:`~pebigrid.remove_cells`) re-index them and the writers that can hold them
        (``.npz``, ``.vtu``) write them.  Use :meth:`with_data` to add some.
    """

    nodes: NDArray[np.float64]
    face_nodes: Csr
    cell_faces: Csr
    neighbors: NDArray[np.int64]
    sites: NDArray[np.float64] | None = None
    face_constraint: NDArray[np.int64] | None = None
    cell_constraint: NDArray[np.int64] | None = None
    boundary_segment: NDArray[np.int64] | None = None
    site_index: NDArray[np.int64] | None = None
    cell_layer: NDArray[np.int64] | None = None
    kind: str = "grid"
    cell_data: Mapping[str, NDArray] = field(default_factory=dict, repr=False)
    face_data: Mapping[str, NDArray] = field(default_factory=dict, repr=False)
    _info: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        nodes = _frozen(self.nodes, np.float64)
        if nodes.ndim != 2 or nodes.shape[1] not in (2, 3):
            raise InvalidGridError(f"nodes must have shape (num_nodes, 2 or 3), got {nodes.shape}")
        object.__setattr__(self, "nodes", nodes)
        for name in ("face_nodes", "cell_faces"):
            if not isinstance(getattr(self, name), Csr):
                raise InvalidGridError(f"{name} must be a Csr, got {type(getattr(self, name))}")
        nf = self.face_nodes.num_rows
        nc = self.cell_faces.num_rows
        neighbors = _frozen(self.neighbors, np.int64).reshape(-1, 2)
        if neighbors.shape[0] != nf:
            raise InvalidGridError(f"neighbors has {neighbors.shape[0]} rows, expected {nf}")
        object.__setattr__(self, "neighbors", neighbors)
        dim = nodes.shape[1]
        if self.sites is None:
            sites = np.full((nc, dim), np.nan)
        else:
            sites = np.asarray(self.sites, dtype=np.float64).reshape(-1, dim)
        if sites.shape[0] != nc:
            raise InvalidGridError(f"sites has {sites.shape[0]} rows, expected {nc}")
        object.__setattr__(self, "sites", _frozen(sites, np.float64))
        for name, n in (("face_constraint", nf), ("cell_constraint", nc),
                        ("boundary_segment", nf), ("site_index", nc), ("cell_layer", nc)):
            value = getattr(self, name)
            if value is None:
                value = np.arange(nc) if name == "site_index" else np.full(n, -1)
            value = _frozen(value, np.int64).ravel()
            if value.size != n:
                raise InvalidGridError(f"{name} has {value.size} entries, expected {n}")
            object.__setattr__(self, name, value)
        for name, n in (("cell_data", nc), ("face_data", nf)):
            object.__setattr__(self, name, _checked_data(name, getattr(self, name), n))
        # builder facts copied from an older grid's ``info`` may hold its cell or face
        # arrays too: the checked ones win
        if any(k in self.cell_data or k in self.face_data for k in self._info):
            object.__setattr__(self, "_info", {k: v for k, v in self._info.items()
                                               if k not in self.cell_data
                                               and k not in self.face_data})

    def with_data(self, *, cell_data: Mapping[str, ArrayLike] | None = None,
                  face_data: Mapping[str, ArrayLike] | None = None) -> Grid:
        """A copy of the grid with these per-cell / per-face arrays added (or replaced).

        >>> from pebigrid.testing import example_grid_2d
        >>> G = example_grid_2d(2, 1).with_data(cell_data={"porosity": [0.2, 0.25]})
        >>> G.cell_data["porosity"].tolist()
        [0.2, 0.25]
        """
        return dataclasses.replace(self, cell_data={**self.cell_data, **(cell_data or {})},
                                   face_data={**self.face_data, **(face_data or {})})

    # ------------------------------------------------------------------ sizes
    @property
    def dim(self) -> int:
        """Spatial dimension, 2 or 3."""
        return int(self.nodes.shape[1])

    @property
    def num_nodes(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def num_faces(self) -> int:
        return self.face_nodes.num_rows

    @property
    def num_cells(self) -> int:
        return self.cell_faces.num_rows

    @property
    def boundary_faces(self) -> NDArray[np.int64]:
        """Indices of faces with a neighbour outside the domain."""
        return np.flatnonzero((self.neighbors < 0).any(axis=1))

    @property
    def info(self) -> dict:
        """Facts the builder recorded (tolerances used, sites dropped, timings), a copy.

        The per-cell and per-face arrays of :attr:`cell_data` and :attr:`face_data` are
        listed here too, as they were before 0.2 (``G.info["cell_2d"]``)."""
        return {**self._info, **self.cell_data, **self.face_data}

    # --------------------------------------------------------------- geometry
    @cached_property
    def geometry(self) -> Geometry:
        """Face and cell geometry, computed vectorised on first access."""
        from .geometry import compute_geometry

        return compute_geometry(self)

    # ------------------------------------------------------------- derived
    @cached_property
    def cell_nodes(self) -> Csr:
        """Nodes of each cell; in 2D in counter-clockwise order around the cell."""
        if self.dim == 2:
            return _cell_nodes_2d(self)
        # 3D: the distinct nodes of each cell's faces, in increasing order
        cf = self.cell_faces
        fn = self.face_nodes
        faces = cf.indices
        per = fn.counts[faces]
        cell = np.repeat(cf.row_of_entry, per)
        start = np.repeat(fn.indptr[faces], per)
        within = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)
        key = np.unique(cell * self.num_nodes + fn.indices[start + within])
        return Csr.from_counts(np.bincount(key // self.num_nodes, minlength=self.num_cells),
                               key % self.num_nodes)

    def __repr__(self) -> str:
        return (f"Grid(dim={self.dim}, num_cells={self.num_cells}, num_faces={self.num_faces}, "
                f"num_nodes={self.num_nodes}, kind={self.kind!r})")

    def plot(self, ax: Any = None, **kw: Any) -> Any:
        """Draw the grid on matplotlib axes (new ones by default) and return them:
        :func:`pebigrid.plot_grid` for a 2D grid, :func:`pebigrid.plot_grid_3d` for a 3D
        one, ``**kw`` passed on (needs matplotlib)."""
        plot = importlib.import_module("pebigrid.plot")  # (the facade: plot imports Grid)
        draw = plot.plot_grid if self.dim == 2 else plot.plot_grid_3d
        return draw(self, ax, **kw)

    #: above this many cells a notebook shows the table only (the picture would take long)
    HTML_PICTURE_MAX_CELLS = 50_000

    def _repr_html_(self) -> str:
        """A notebook's view: counts, extent, cell volumes and constraints as a small
        table, and a picture of the grid (2D, up to :attr:`HTML_PICTURE_MAX_CELLS` cells,
        when matplotlib is installed)."""
        import html

        vol = self.geometry.cell_volumes
        fc, cc = self.face_constraint, self.cell_constraint
        lo, hi = self.nodes.min(axis=0), self.nodes.max(axis=0)
        unit = "m^2" if self.dim == 2 else "m^3"
        rows = [("kind", self.kind), ("cells", f"{self.num_cells:,}"),
                ("faces", f"{self.num_faces:,}"), ("nodes", f"{self.num_nodes:,}"),
                ("extent [m]", " x ".join(f"{a:.6g} .. {b:.6g}" for a, b in zip(lo, hi))),
                (f"cell volumes [{unit}]",
                 f"{vol.min():.4g} .. {vol.max():.4g} (sum {vol.sum():.6g})"
                 if vol.size else "-"),
                ("fault faces", f"{int((fc >= 0).sum()):,} ({np.unique(fc[fc >= 0]).size}"
                                f" faults)"),
                ("well cells", f"{int((cc >= 0).sum()):,} ({np.unique(cc[cc >= 0]).size}"
                               f" wells)")]
        if self._info.get("crs"):
            rows.append(("CRS", str(self._info["crs"])))
        table = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th>"
                        f"<td style='text-align:left'>{html.escape(v)}</td></tr>"
                        for k, v in rows)
        return (f"<div><table>{table}</table>{self._html_picture()}</div>")

    def _html_picture(self) -> str:
        if self.dim != 2 or self.num_cells > self.HTML_PICTURE_MAX_CELLS or \
                importlib.util.find_spec("matplotlib") is None:
            return ""
        import base64
        import io

        buf = io.BytesIO()
        importlib.import_module("pebigrid.plot").save_grid_png(self, buf, dpi=80,
                                                               figsize=(6.0, 4.5))
        data = base64.b64encode(buf.getvalue()).decode("ascii")
        return f"<img src='data:image/png;base64,{data}' alt='the grid'/>"


class GridData(Mapping):
    """A read-only mapping of names to read-only arrays (:attr:`Grid.cell_data`,
    :attr:`Grid.face_data`); it pickles, unlike a mapping proxy."""

    def __init__(self, arrays: dict[str, NDArray]) -> None:
        self._arrays = dict(arrays)

    def __getitem__(self, key: str) -> NDArray:
        return self._arrays[key]

    def __iter__(self):
        return iter(self._arrays)

    def __len__(self) -> int:
        return len(self._arrays)

    def __repr__(self) -> str:
        return "GridData({" + ", ".join(f"{k!r}: {v.dtype}{list(v.shape)}"
                                        for k, v in self._arrays.items()) + "})"


def bbox_diameter(grid: Grid) -> float:
    """Diagonal of the grid's bounding box (0 without nodes): the length the tolerances
    of the checks and walkers scale with."""
    if grid.num_nodes == 0:
        return 0.0
    return float(np.linalg.norm(grid.nodes.max(axis=0) - grid.nodes.min(axis=0)))


def _checked_data(name: str, data, n: int) -> Mapping[str, NDArray]:
    """``data`` as a read-only mapping of read-only arrays whose first axis is ``n``."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise InvalidGridError(f"{name} must be a mapping of names to arrays, got "
                               f"{type(data).__name__}")
    out = {}
    for key, value in data.items():
        if not isinstance(key, str) or not key:
            raise InvalidGridError(f"{name} keys must be non-empty strings, got {key!r}")
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf":
            raise InvalidGridError(f"{name}[{key!r}] must hold numbers or booleans, got "
                                   f"dtype {arr.dtype}")
        if arr.ndim == 0 or arr.shape[0] != n:
            raise InvalidGridError(f"{name}[{key!r}] has {arr.shape[0] if arr.ndim else 0} "
                                   f"rows, expected {n}")
        out[key] = _frozen(arr, arr.dtype)
    return GridData(out)


def _cell_nodes_2d(g: Grid) -> Csr:
    """Nodes of each 2D cell, taking for every face the node it starts at in the cell's
    counter-clockwise traversal (face nodes reversed where the cell is ``neighbors[:, 1]``).

    Assumes ``cell_faces`` lists the faces of each cell in traversal order, as the builders
    of this package produce.
    """
    cf = g.cell_faces
    faces = cf.indices
    cell = cf.row_of_entry
    fn = g.face_nodes.indices.reshape(-1, 2)
    first = np.where(g.neighbors[faces, 0] == cell, fn[faces, 0], fn[faces, 1])
    return Csr(cf.indptr, first)
