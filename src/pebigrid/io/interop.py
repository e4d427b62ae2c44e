"""Grids into the tools people already use: meshio meshes and pyvista grids, and back.

:func:`to_meshio` gives a ``meshio.Mesh`` (2D: polygon cell blocks, ``triangle`` and
``quad`` where every cell has 3 or 4 nodes; 3D: ``polyhedron<N>`` blocks of faces, as
meshio's VTU reader makes them), with the cell arrays ``pebigrid_cell`` (the Grid's cell
number: meshio groups cells by type), ``cell_volumes``, ``cell_constraint``, and every
``G.cell_data`` array.  :func:`from_meshio` builds a 2D Grid from a mesh of polygons
(triangles, quads, polygons of any size; faces are the shared edges).
:func:`to_pyvista` gives the ``pyvista.UnstructuredGrid`` that ParaView would read from
:func:`pebigrid.write`'s ``.vtu`` (the same cells, faces, cell and field arrays).

Examples
--------
>>> import pebigrid
>>> from pebigrid.io.interop import from_meshio, to_meshio
>>> G = pebigrid.cartesian_grid_2d((3, 2), (3.0, 2.0))
>>> mesh = to_meshio(G)
>>> [(b.type, len(b.data)) for b in mesh.cells]
[('quad', 6)]
>>> from_meshio(mesh).num_cells
6
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidGridError, ReadError
from ..grid.core import Grid
from ..grid.from_polygons import grid_from_polygons_2d

__all__ = ["from_meshio", "to_meshio", "to_pyvista"]


def _need(module: str, extra: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(f"this needs {module}: pip install \"pebigrid[{extra}]\" "
                          f"(or pip install {module})") from None


def _cell_arrays(grid: Grid) -> dict[str, np.ndarray]:
    arrays = {"pebigrid_cell": np.arange(grid.num_cells, dtype=np.int64),
              "cell_volumes": grid.geometry.cell_volumes,
              "cell_constraint": grid.cell_constraint}
    for name, value in grid.cell_data.items():
        arrays.setdefault(name, np.asarray(value))
    return arrays


def to_meshio(grid: Grid) -> Any:
    """The grid as a ``meshio.Mesh`` (see the module's notes for the cell blocks).

    Cells come in blocks by type (and, for polygons and polyhedra, by node count), so the
    cell arrays hold ``pebigrid_cell``, the Grid's number of each cell.
    """
    meshio = _need("meshio", "meshio")
    arrays = _cell_arrays(grid)
    if grid.dim == 2:
        cn = grid.cell_nodes  # counter-clockwise rings
        counts = np.diff(cn.indptr)
        points = np.column_stack([grid.nodes, np.zeros(grid.num_nodes)])
        blocks, data = [], {k: [] for k in arrays}
        for n in np.unique(counts):
            rows = np.flatnonzero(counts == n)
            ring = cn.indices[cn.indptr[rows][:, None] + np.arange(n)]
            blocks.append(({3: "triangle", 4: "quad"}.get(int(n), "polygon"), ring))
            for k, v in arrays.items():
                data[k].append(v[rows])
        return meshio.Mesh(points, blocks, cell_data=data)
    from .vtk import _face_stream, split_nonplanar

    points, fn, cf, nb = split_nonplanar(grid)  # planar faces, as the .vtu has them
    _, offsets, faces, faceoffsets = _face_stream(cf, fn, nb, points.shape[0],
                                                  grid.num_cells)
    cells: dict[str, list] = {}
    rows: dict[str, list[int]] = {}
    begin = np.r_[0, faceoffsets[:-1]]
    for c, s in enumerate(begin):
        nfaces = int(faces[s])
        t, polys = s + 1, []
        for _ in range(nfaces):
            k = int(faces[t])
            polys.append(np.asarray(faces[t + 1:t + 1 + k], np.int64))
            t += k + 1
        key = f"polyhedron{np.unique(np.concatenate(polys)).size}"
        cells.setdefault(key, []).append(polys)
        rows.setdefault(key, []).append(c)
    blocks = list(cells.items())
    data = {k: [v[np.asarray(rows[key])] for key, _ in blocks] for k, v in arrays.items()}
    return meshio.Mesh(points, blocks, cell_data=data)


def from_meshio(mesh: Any, *, kind: str = "meshio2D") -> Grid:
    """A 2D Grid from a meshio mesh of triangles, quads and polygons (z is dropped).

    Faces are the edges, shared by two cells or on the outline; cells are numbered block
    by block, in the mesh's order; sites are the cell centroids.  3D meshes are not read
    here (their faces are not stored by most formats; read a ``.vtu`` of pebigrid's with
    :func:`pebigrid.read`).

    Raises
    ------
    ReadError
        A block of another type (lines, vertices, 3D cells), or polygons that do not
        form a grid (an edge of three cells).
    """
    rings = []
    for block in mesh.cells:
        if block.type not in ("triangle", "quad") and not block.type.startswith("polygon"):
            raise ReadError(f"from_meshio reads 2D meshes of triangles, quads and polygons; "
                            f"got a {block.type!r} block")
        rings += list(np.asarray(block.data, np.int64))
    if not rings:
        raise ReadError("from_meshio: the mesh has no 2D cells")
    points = np.asarray(mesh.points, np.float64)[:, :2]
    try:
        return grid_from_polygons_2d(points, rings, kind=kind)
    except InvalidGridError as e:
        raise ReadError(f"from_meshio: {e}") from None


def to_pyvista(grid: Grid, **write_options: Any) -> Any:
    """The grid as a ``pyvista.UnstructuredGrid``: exactly what VTK reads from
    :func:`pebigrid.write`'s ``.vtu`` (polygons or polyhedra with planar faces, the cell
    arrays and FieldData), so that numbers agree with ParaView's.  ``write_options`` go
    to the writer (e.g. ``quality=True`` for the per-cell quality fields)."""
    pv = _need("pyvista", "plot3d")
    from .vtk import write

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "grid.vtu"
        write(grid, path, **write_options)
        out = pv.read(path)
    return out
