"""VTK XML unstructured grid (``.vtu``) writer and reader, without the vtk package.

What the file holds
-------------------
* ``Points``: the nodes as Float64 with three components (``z = 0`` in 2D).
* ``Cells``: one ``VTK_POLYGON`` (type 7) per 2D cell, its nodes counter-clockwise; one
  ``VTK_POLYHEDRON`` (type 42) per 3D cell, its distinct nodes in ``connectivity`` and its
  faces, oriented outward, in the ``faces``/``faceoffsets`` face stream (the layout of VTK
  XML file version 1.0, which VTK 8, VTK 9 and ParaView 5 all read).  A face that is not
  planar (folded layered grids) is written as the triangles pebigrid measures it by, a
  fan from a point at its centre (the mean of its nodes), appended after the grid's nodes
  (FieldData ``num_grid_nodes`` counts those): VTK, which takes faces as planar, then
  measures the volumes pebigrid does.
* z is elevation by default (``vertical=``): grids whose z is depth are mirrored, see
  :func:`write`.
* ``CellData``: ``cell_volumes`` (Float64), ``sites`` (Float64, three components),
  ``cell_constraint``, ``site_index``, ``cell_layer`` (Int64, -1 where the grid has no
  layers), ``adjacent_face_constraint`` (Int64: the smallest face-constraint index among
  the cell's faces, -1 for none, so fault-side cells can be coloured), and every array of
  ``G.cell_data`` under its own name (``cell_2d`` of layered grids, ``compartment`` of
  eroded ones, properties; ``cell_data.<name>`` where a name is one of the above);
  for viewing in ParaView.  With ``quality=True`` also the per-cell quality
  fields of :func:`cell_quality_fields`.  :func:`read` ignores every cell array but
  ``sites``, ``cell_constraint``, ``site_index`` and ``cell_layer``.
* ``FieldData``: everything else that determines the Grid exactly (``dim``,
  ``face_nodes_indptr``, ``face_nodes_indices``, ``cell_faces_indptr``,
  ``cell_faces_indices``, ``neighbors`` with two components, ``face_constraint``,
  ``boundary_segment``, the ``kind`` string and ``pebigrid_vtu_version``), the arrays of
  ``G.face_data`` as ``face_data.<name>``, and ``pebigrid_data``, a JSON string naming
  the kind, dtype and shape of every ``cell_data`` / ``face_data`` array, so that
  :func:`read` restores them exactly; ``crs``, a string, where ``G.info["crs"]`` names
  the coordinate reference system of the inputs (``EPSG:32632``, a WKT or PROJJSON text,
  as the GIS files gave it; :func:`read` puts it back in ``G.info["crs"]``).

Arrays are written as VTK's own XML writer does by default: raw binary appended after the
XML, zlib-compressed in 32 KiB blocks, little-endian, with UInt64 headers (``compress=
False``: inline uncompressed base64); floats survive bit for bit either way.

:func:`read` parses the XML with the standard library and numpy (no vtk package).  Besides
its own files it reads the layouts VTK's own XML writer produces (ASCII, inline binary and
appended raw or base64 data; uncompressed, zlib or LZMA, not LZ4), so a file re-saved by
ParaView or ``vtkXMLUnstructuredGridWriter`` still reads back, as long as the field data
survived.  It needs that field data: it restores grids this package wrote, not arbitrary
``.vtu`` files.
"""

from __future__ import annotations

import base64
import json
import lzma
import os
import re
import xml.etree.ElementTree as ET
import zlib
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import PebigridError, ReadError, WriteError
from ..grid.core import Csr, Grid
from ..grid.cells import gather_rows
from ..grid.vertical import grid_vertical, in_vertical
from ._common import check_readable, grid_from_arrays

__all__ = ["cell_quality_fields", "polygon_nodes_2d", "polyhedron_face_stream", "read",
           "traversal_order_2d", "write"]

FORMAT_VERSION = 1
VTK_POLYGON = 7
VTK_POLYHEDRON = 42

_VTK_TYPES: dict[str, str] = {
    "float64": "Float64", "float32": "Float32", "int64": "Int64", "int32": "Int32",
    "int16": "Int16", "int8": "Int8", "uint64": "UInt64", "uint32": "UInt32",
    "uint16": "UInt16", "uint8": "UInt8",
}
_NUMPY_TYPES: dict[str, str] = {v: k for k, v in _VTK_TYPES.items()}
# Compressors of VTK's XML writers that the standard library can undo (not LZ4).
_DECOMPRESSORS: dict[str, Callable[[bytes], bytes]] = {
    "vtkZLibDataCompressor": zlib.decompress,
    "vtkLZMADataCompressor": lzma.decompress}


# --------------------------------------------------------------------------- topology
def traversal_order_2d(grid: Grid) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Order the faces of every 2D cell into one closed counter-clockwise chain.

    The faces of each cell are chained end to start, whatever order ``cell_faces`` lists
    them in; a face is traversed from node 0 to node 1 when the cell is
    ``neighbors[f, 0]`` and backwards otherwise, which is counter-clockwise when the
    normals follow the package convention.

    Parameters
    ----------
    grid : Grid
        A 2D grid.

    Returns
    -------
    order : (nnz,) ndarray of int64
        Positions in ``grid.cell_faces.indices``: ``cell_faces.indices[order]`` lists the
        faces of each cell (rows unchanged) in traversal order, starting with the face
        listed first.
    start : (nnz,) ndarray of int64
        The node each face of ``order`` starts at, so that ``start`` read with
        ``cell_faces.indptr`` is the polygon of every cell.

    Raises
    ------
    PebigridError
        If the faces of a cell do not form one single simple cycle (a cell with a hole, a
        pinched cell, an open chain, or a face listed in a cell it does not border); the
        message names the first such cell.
    """
    if grid.dim != 2:
        raise PebigridError(f"expected a 2D grid, got dim={grid.dim}")
    cf = grid.cell_faces
    faces = cf.indices
    cell = cf.row_of_entry
    counts = cf.counts
    nb = grid.neighbors[faces]
    fn = grid.face_nodes
    if not np.all(fn.counts == 2):
        bad = int(np.flatnonzero(fn.counts != 2)[0])
        raise PebigridError(f"2D faces must have 2 nodes; face {bad} has {fn.counts[bad]}")
    fn2 = fn.indices.reshape(-1, 2)[faces]

    def fail(cells: NDArray, why: str) -> PebigridError:
        c = int(np.min(cells))
        return PebigridError(
            f"the faces of cell {c} do not form one polygon: {why} (expected one closed "
            f"chain through distinct nodes; a cell with a hole is not one polygon)")

    fwd = nb[:, 0] == cell
    foreign = ~fwd & (nb[:, 1] != cell)
    if foreign.any():
        raise fail(cell[foreign], "it lists a face whose neighbors do not include it")
    small = np.flatnonzero(counts < 3)
    if small.size:
        raise fail(small, f"it has {counts[small[0]]} faces, fewer than 3")
    start = np.where(fwd, fn2[:, 0], fn2[:, 1])
    end = np.where(fwd, fn2[:, 1], fn2[:, 0])

    # Successor of every (cell, face) entry: the entry of the same cell starting where it
    # ends.  Unique starts and a match for every end make ``succ`` a permutation of the
    # entries of each cell; it is one cycle iff walking from the first entry does not come
    # back to it before ``count`` steps.
    n = np.int64(max(grid.num_nodes, 1))
    key_start = cell * n + start
    key_end = cell * n + end
    by_start = np.argsort(key_start, kind="stable")
    sorted_start = key_start[by_start]
    dup = np.flatnonzero(sorted_start[1:] == sorted_start[:-1])
    if dup.size:
        raise fail(cell[by_start[dup]], "two of its faces start at the same node")
    pos = np.minimum(np.searchsorted(sorted_start, key_end), max(sorted_start.size - 1, 0))
    found = sorted_start[pos] == key_end
    if not found.all():
        raise fail(cell[~found], "its faces do not close up into a chain")
    succ = by_start[pos]

    first = cf.indptr[:-1].copy()
    cur = first.copy()
    order = np.empty(faces.size, dtype=np.int64)
    for step in range(int(counts.max()) if counts.size else 0):
        active = np.flatnonzero(step < counts)
        if step > 0:
            back = cur[active] == first[active]
            if back.any():
                raise fail(active[back], "its faces form more than one cycle")
        order[cf.indptr[active] + step] = cur[active]
        cur[active] = succ[cur[active]]
    return order, start[order]


def polygon_nodes_2d(grid: Grid) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Nodes of every 2D cell as one closed counter-clockwise polygon.

    Unlike :attr:`Grid.cell_nodes`, this does not rely on ``cell_faces`` being listed in
    traversal order, and it checks that every cell is one simple polygon (see
    :func:`traversal_order_2d`).

    Parameters
    ----------
    grid : Grid
        A 2D grid.

    Returns
    -------
    indptr : (num_cells + 1,) ndarray of int64
    nodes : (nnz,) ndarray of int64
        Node ``k`` of cell ``c`` is ``nodes[indptr[c] + k]``; each cell has as many nodes
        as faces.

    Raises
    ------
    PebigridError
        If the faces of a cell do not form one single simple cycle, e.g. a cell with a
        hole, which one ``VTK_POLYGON`` cannot represent.

    Examples
    --------
    >>> from pebigrid.builders.cartesian import cartesian_grid_2d
    >>> indptr, nodes = polygon_nodes_2d(cartesian_grid_2d((2, 1), (2.0, 1.0)))
    >>> indptr.tolist(), nodes.tolist()
    ([0, 4, 8], [0, 1, 4, 3, 1, 2, 5, 4])
    """
    _, start = traversal_order_2d(grid)
    return grid.cell_faces.indptr.copy(), start


def polyhedron_face_stream(grid: Grid) -> tuple[NDArray[np.int64], NDArray[np.int64],
                                                NDArray[np.int64], NDArray[np.int64]]:
    """VTK polyhedron arrays of a 3D grid, faces oriented outward of each cell.

    Parameters
    ----------
    grid : Grid
        A 3D grid.

    Returns
    -------
    connectivity : (nnz,) ndarray of int64
        The distinct nodes of each cell, ascending.
    offsets : (num_cells,) ndarray of int64
        End of each cell's nodes in ``connectivity``.
    faces : ndarray of int64
        The face stream: per cell ``num_faces``, then per face ``num_nodes`` followed by
        its node ids; a face's nodes are reversed where the cell is ``neighbors[f, 1]``.
    faceoffsets : (num_cells,) ndarray of int64
        End of each cell's stream in ``faces``.

    Examples
    --------
    >>> from pebigrid.builders.cartesian import cartesian_grid_3d
    >>> conn, off, faces, faceoff = polyhedron_face_stream(
    ...     cartesian_grid_3d((1, 1, 1), (1.0, 1.0, 1.0)))
    >>> conn.tolist(), off.tolist(), faceoff.tolist(), faces[:6].tolist()
    ([0, 1, 2, 3, 4, 5, 6, 7], [8], [31], [6, 4, 4, 6, 2, 0])
    """
    if grid.dim != 3:
        raise PebigridError(f"polyhedron_face_stream expects a 3D grid, got dim={grid.dim}")
    return _face_stream(grid.cell_faces, grid.face_nodes, grid.neighbors, grid.num_nodes,
                        grid.num_cells)


def nonplanar_faces(grid: Grid, rtol: float = 1e-10) -> NDArray[np.int64]:
    """The faces of a 3D grid whose nodes leave their plane by more than ``rtol`` times
    the face's size (the square root of its area): faces of folded layered grids.

    The plane is the one through the face centre (node mean) normal to its area vector.
    """
    return _nonplanar(grid, _node_means(grid), rtol)


def _nonplanar(grid: Grid, centre: NDArray, rtol: float) -> NDArray[np.int64]:
    fn = grid.face_nodes
    geo = grid.geometry
    row = fn.row_of_entry
    off = np.abs(np.einsum("ij,ij->i", grid.nodes[fn.indices] - centre[row],
                           geo.face_normals[row]))
    worst = np.maximum.reduceat(off, fn.indptr[:-1]) if off.size else np.zeros(0)
    size = np.sqrt(np.maximum(geo.face_areas, 0.0))
    return np.flatnonzero((fn.counts > 3) & (worst > rtol * size)).astype(np.int64)


def _node_means(grid: Grid) -> NDArray[np.float64]:
    """The mean of every face's nodes: the centre of the fan pebigrid measures it by."""
    fn = grid.face_nodes
    return np.add.reduceat(grid.nodes[fn.indices], fn.indptr[:-1], axis=0) / \
        np.maximum(fn.counts, 1)[:, None]


def split_nonplanar(grid: Grid, rtol: float = 1e-10
                    ) -> tuple[NDArray[np.float64], Csr, Csr, NDArray[np.int64]]:
    """Nodes, face nodes, cell faces and neighbours of ``grid`` with every non-planar
    face (:func:`nonplanar_faces`) replaced by the triangles pebigrid's geometry uses for
    it: a fan from a new node at the face centre (the mean of its nodes).  Written so, a
    reader that measures planar faces (VTK) measures the same areas and volumes."""
    means = _node_means(grid)
    bent = _nonplanar(grid, means, rtol)
    fn, cf = grid.face_nodes, grid.cell_faces
    nn, nf = grid.num_nodes, grid.num_faces
    if bent.size == 0:
        return grid.nodes, fn, cf, grid.neighbors
    counts = fn.counts[bent]
    centres = means[bent]
    # triangle t of bent face k: (centre, node t, node t+1), numbered after the faces
    k = np.repeat(np.arange(bent.size), counts)
    t = np.arange(k.size) - np.repeat(np.cumsum(counts) - counts, counts)
    a = fn.indices[fn.indptr[bent[k]] + t]
    b = fn.indices[fn.indptr[bent[k]] + (t + 1) % counts[k]]
    tri = np.column_stack([nn + k, a, b])
    keep = np.ones(nf, dtype=bool)
    keep[bent] = False
    kept = np.flatnonzero(keep)
    new_id = np.full(nf, -1, dtype=np.int64)
    new_id[kept] = np.arange(kept.size)
    first_tri = kept.size + np.cumsum(counts) - counts  # new id of each bent face's first
    lens = np.concatenate([fn.counts[kept], np.full(k.size, 3)])
    idx = np.concatenate([gather_rows(fn, kept)[1], tri.ravel()])
    face_nodes = Csr(np.concatenate([[0], np.cumsum(lens)]).astype(np.int64), idx)
    neighbors = np.concatenate([grid.neighbors[kept], grid.neighbors[bent[k]]])
    # cell faces: a bent face becomes its triangles
    f = cf.indices
    rep = np.where(keep[f], 1, 0)
    rep[~keep[f]] = counts[np.searchsorted(bent, f[~keep[f]])]
    pos = np.searchsorted(bent, f)
    base = np.where(keep[f], new_id[f], first_tri[np.minimum(pos, bent.size - 1)])
    e = np.repeat(np.arange(f.size), rep)
    within = np.arange(e.size) - np.repeat(np.cumsum(rep) - rep, rep)
    cell_faces = Csr(np.concatenate([[0], np.cumsum(np.add.reduceat(rep, cf.indptr[:-1])
                                                    if f.size else [])]).astype(np.int64)
                     if grid.num_cells else np.zeros(1, np.int64),
                     (base[e] + within).astype(np.int64))
    return np.vstack([grid.nodes, centres]), face_nodes, cell_faces, neighbors


def _face_stream(cf: Csr, fn: Csr, neighbors: NDArray, num_nodes: int, num_cells: int
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
                            NDArray[np.int64]]:
    faces = cf.indices
    cell = cf.row_of_entry
    nfn = fn.counts[faces]  # nodes of the face of each (cell, face) entry
    outward = neighbors[faces, 0] == cell

    # Token positions.  Before entry e sit the streams of all earlier entries (1 + nodes
    # each) and the headers of cells 0..cell[e].
    length = 1 + nfn
    excl = np.cumsum(length) - length
    head = excl + cell + 1  # position of the entry's "num_nodes" token
    cell_len = 1 + np.bincount(cell, weights=length, minlength=num_cells).astype(np.int64)
    faceoffsets = np.cumsum(cell_len)
    stream = np.empty(int(faceoffsets[-1]) if faceoffsets.size else 0, dtype=np.int64)
    stream[faceoffsets - cell_len] = cf.counts
    stream[head] = nfn

    # Node tokens: node j of entry e, reversed (j -> n-1-j) where the cell is column 1.
    entry = np.repeat(np.arange(faces.size), nfn)
    j = np.arange(entry.size) - np.repeat(np.cumsum(nfn) - nfn, nfn)
    jj = np.where(outward[entry], j, nfn[entry] - 1 - j)
    node = fn.indices[fn.indptr[faces[entry]] + jj]
    stream[head[entry] + 1 + j] = node

    key = np.unique(cell[entry] * np.int64(max(num_nodes, 1)) + node)
    conn_cell = key // max(num_nodes, 1)
    connectivity = key - conn_cell * max(num_nodes, 1)
    offsets = np.cumsum(np.bincount(conn_cell, minlength=num_cells))
    return connectivity, offsets.astype(np.int64), stream, faceoffsets.astype(np.int64)


# --------------------------------------------------------------------------- writing
def _raw_bytes(values: NDArray) -> bytes:
    data = np.ascontiguousarray(values)
    return data.astype(data.dtype.newbyteorder("<"), copy=False).tobytes()


def _encode(values: NDArray) -> str:
    """Encode an array as base64 of its UInt64 byte count and little-endian data.

    Header and data form one base64 stream, the way VTK writes uncompressed binary arrays.
    """
    raw = _raw_bytes(values)
    header = np.array([len(raw)], dtype="<u8").tobytes()
    return base64.b64encode(header + raw).decode("ascii")


#: block size of the compressed arrays (VTK's default)
_BLOCK = 1 << 15
#: zlib level (fixed: the same grid gives the same file, byte for byte)
_ZLIB_LEVEL = 5


def _compressed(values: NDArray) -> bytes:
    """VTK's zlib layout of one array: UInt64 header ``[num_blocks, block_size,
    last_block_size, compressed sizes...]`` followed by the compressed blocks."""
    raw = _raw_bytes(values)
    blocks = [zlib.compress(raw[i:i + _BLOCK], _ZLIB_LEVEL)
              for i in range(0, len(raw), _BLOCK)]
    last = len(raw) - _BLOCK * (len(blocks) - 1) if blocks else 0
    header = np.array([len(blocks), _BLOCK, last, *map(len, blocks)], dtype="<u8")
    return header.tobytes() + b"".join(blocks)


class _Arrays:
    """The DataArray elements of one file: inline base64 (uncompressed), or appended raw
    zlib blocks collected in :attr:`appended` (``compress=True``)."""

    def __init__(self, compress: bool) -> None:
        self.compress = compress
        self.blobs: list[bytes] = []
        self.offset = 0

    def __call__(self, name: str, values: NDArray, *, components: int = 1,
                 tuples: bool = False) -> str:
        values = np.asarray(values)
        vtk_type = _VTK_TYPES[values.dtype.name]
        ntup = f' NumberOfTuples="{values.size // max(components, 1)}"' if tuples else ""
        head = (f'<DataArray type="{vtk_type}" Name="{name}" '
                f'NumberOfComponents="{components}"{ntup}')
        if not self.compress:
            return f'{head} format="binary">{_encode(values)}</DataArray>'
        blob = _compressed(values)
        element = f'{head} format="appended" offset="{self.offset}"/>'
        self.blobs.append(blob)
        self.offset += len(blob)
        return element

    def appended(self) -> bytes:
        if not self.blobs:
            return b""
        return (b'  <AppendedData encoding="raw">\n   _' + b"".join(self.blobs)
                + b"\n  </AppendedData>\n")


def _string_array(name: str, value: str) -> str:
    codes = " ".join(str(b) for b in (*value.encode("utf-8"), 0))
    # VTK writes non-numeric arrays as <Array> elements; it reads them back as vtkStringArray.
    return (f'<Array type="String" Name="{name}" NumberOfTuples="1" format="ascii">'
            f"{codes}</Array>")


def _xyz(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, dim) -> (n, 3), padding 2D coordinates with z = 0."""
    out = np.zeros((a.shape[0], 3), dtype=np.float64)
    out[:, : a.shape[1]] = a
    return out


def _lines(parts: Iterable[str], indent: str) -> str:
    return "".join(f"{indent}{p}\n" for p in parts)


def cell_quality_fields(grid: Grid) -> dict[str, NDArray]:
    """Per-cell quality fields, as :func:`write` stores them with ``quality=True``.

    Parameters
    ----------
    grid : Grid

    Returns
    -------
    dict of str to (num_cells,) ndarray
        * ``num_faces`` (int64): faces of the cell;
        * ``centroid_offset`` (float64) [-]: distance from the cell's site to its centroid
          divided by the cell size ``volume ** (1 / dim)`` (0 for a centroidal cell; NaN
          without a finite site);
        * ``max_orthogonality_angle`` (float64) [deg]: the largest
          :func:`~pebigrid.checks.metrics.face_orthogonality_angles` over the cell's interior
          faces, in degrees (0 on a PEBI grid; NaN for a cell without interior faces or
          whose neighbours share its site);
        * ``max_bisector_offset`` (float64) [-]: the largest
          :func:`~pebigrid.checks.metrics.face_bisector_offsets` over the cell's interior faces.

    Examples
    --------
    >>> from pebigrid.testing import example_grid_2d
    >>> q = cell_quality_fields(example_grid_2d(3, 2))
    >>> sorted(q), float(q["max_orthogonality_angle"].max()), float(q["centroid_offset"].max())
    (['centroid_offset', 'max_bisector_offset', 'max_orthogonality_angle', 'num_faces'], 0.0, 0.0)
    """
    from ..checks.metrics import face_bisector_offsets, face_orthogonality_angles

    nc = grid.num_cells
    geo = grid.geometry
    cf = grid.cell_faces
    rows = cf.row_of_entry
    size = np.abs(geo.cell_volumes) ** (1.0 / grid.dim)
    with np.errstate(invalid="ignore", divide="ignore"):
        offset = np.linalg.norm(geo.cell_centroids - grid.sites, axis=1) / size

    def cell_max(per_face: NDArray) -> NDArray:
        vals = per_face[cf.indices]
        out = np.full(nc, -np.inf)
        np.maximum.at(out, rows, np.where(np.isnan(vals), -np.inf, vals))
        out[np.isneginf(out)] = np.nan
        return out

    with np.errstate(invalid="ignore"):
        angle = np.degrees(cell_max(face_orthogonality_angles(grid)))
        bisector = cell_max(face_bisector_offsets(grid))
    return {"num_faces": cf.counts.astype(np.int64), "centroid_offset": offset,
            "max_orthogonality_angle": angle, "max_bisector_offset": bisector}


#: CellData names the writer uses itself (a cell_data array of one of these names is
#: stored as ``cell_data.<name>``)
_OWN_CELL_ARRAYS = ("cell_volumes", "sites", "cell_constraint", "site_index", "cell_layer",
                    "adjacent_face_constraint")


def _label_fields(grid: Grid) -> dict[str, NDArray]:
    """Cell labels beyond the Grid's own: the cells beside a face constraint."""
    cf = grid.cell_faces
    fc = grid.face_constraint[cf.indices]
    big = np.iinfo(np.int64).max
    adj = np.full(grid.num_cells, big, dtype=np.int64)
    np.minimum.at(adj, cf.row_of_entry, np.where(fc >= 0, fc, big))
    adj[adj == big] = -1
    return {"adjacent_face_constraint": adj}


def _data_fields(grid: Grid, _data_array) -> tuple[list[str], list[str]]:
    """``grid.cell_data`` as CellData arrays (named as in the grid; booleans as UInt8)
    and ``grid.face_data`` as FieldData arrays ``face_data.<name>``, with a FieldData
    string ``pebigrid_data`` (JSON) naming each array's kind, dtype and shape."""
    cells, fields, catalogue = [], [], {}
    for kind, data in (("cell", grid.cell_data), ("face", grid.face_data)):
        for key, value in data.items():
            as_cell = kind == "cell" and key not in _OWN_CELL_ARRAYS
            name = key if as_cell else f"{kind}_data.{key}"
            stored = value.astype(np.uint8) if value.dtype == bool else value
            comps = int(np.prod(value.shape[1:], dtype=np.int64)) if value.ndim > 1 else 1
            arr = np.ascontiguousarray(stored).reshape(value.shape[0], comps)
            (cells if as_cell else fields).append(
                _data_array(name, arr, components=comps, tuples=not as_cell))
            catalogue[name] = dict(kind=kind, key=key, dtype=value.dtype.str,
                                   shape=list(value.shape[1:]))
    if catalogue:
        fields.append(_string_array("pebigrid_data", json.dumps(catalogue)))
    return cells, fields


def write(grid: Grid, path: str | os.PathLike, *, quality: bool = False,
          compress: bool = True, vertical: str = "elevation") -> None:
    """Write ``grid`` as a VTK XML unstructured grid (``.vtu``).

    Parameters
    ----------
    grid : Grid
    path : str or os.PathLike
    quality : bool, default False
        Also store the per-cell quality fields of :func:`cell_quality_fields` as cell
        data (``num_faces``, ``centroid_offset``, ``max_orthogonality_angle`` [deg],
        ``max_bisector_offset``).  ``pebigrid build`` writes them by default.
    compress : bool, default True
        Arrays as zlib-compressed raw binary appended after the XML (VTK's own default
        layout; 4-5 times smaller); False writes them inline as uncompressed base64.
    vertical : {"elevation", "depth", "as-is"}
        What the file's z means.  Default ``"elevation"``: ParaView draws +z up, so a grid
        whose z is depth (layered grids, ``G.info["vertical"] == "depth"``) is written
        mirrored, z = -depth (faces re-oriented, volumes unchanged) and shows the right
        way up; ``"as-is"`` writes the grid's own z.  FieldData ``vertical`` says what the
        file's z is and ``grid_vertical`` what the grid's was, so :func:`read` gives the
        grid back as it was.

    Raises
    ------
    PebigridError
        If a 2D cell's faces do not form one single cycle (e.g. a cell with a hole),
        which one ``VTK_POLYGON`` cannot represent.  Nothing is written then.

    Notes
    -----
    See the module docstring for the layout.  ParaView shows the cell data; the field
    data lets :func:`read` restore the Grid exactly (the extra cell data, labels from
    ``G.info`` and quality fields, is not read back).
    """
    _data_array = _Arrays(compress)
    own = grid_vertical(grid)
    grid = in_vertical(grid, vertical)
    points = grid.nodes
    if grid.dim == 2:
        try:
            indptr, connectivity = polygon_nodes_2d(grid)
        except PebigridError as err:
            raise WriteError(f"cannot write {os.fspath(path)!r} as VTK XML, whose 2D cells "
                                f"are single VTK_POLYGONs: {err}") from err
        offsets = indptr[1:]
        types = np.full(grid.num_cells, VTK_POLYGON, dtype=np.uint8)
        cell_arrays = [_data_array("connectivity", connectivity),
                       _data_array("offsets", offsets),
                       _data_array("types", types)]
    else:
        points, fn_out, cf_out, nb_out = split_nonplanar(grid)
        connectivity, offsets, faces, faceoffsets = _face_stream(
            cf_out, fn_out, nb_out, points.shape[0], grid.num_cells)
        types = np.full(grid.num_cells, VTK_POLYHEDRON, dtype=np.uint8)
        cell_arrays = [_data_array("connectivity", connectivity),
                       _data_array("offsets", offsets),
                       _data_array("types", types),
                       _data_array("faces", faces),
                       _data_array("faceoffsets", faceoffsets)]
    cell_data = [
        _data_array("cell_volumes", grid.geometry.cell_volumes.astype(np.float64)),
        _data_array("sites", _xyz(grid.sites), components=3),
        _data_array("cell_constraint", grid.cell_constraint),
        _data_array("site_index", grid.site_index),
        _data_array("cell_layer", grid.cell_layer),
    ]
    extra = _label_fields(grid)
    if quality:
        extra.update(cell_quality_fields(grid))
    cell_data += [_data_array(name, np.ascontiguousarray(v)) for name, v in extra.items()]
    data_cells, data_fields = _data_fields(grid, _data_array)
    cell_data += data_cells
    field_data = [
        _data_array("pebigrid_vtu_version", np.array([FORMAT_VERSION], np.int64), tuples=True),
        _data_array("dim", np.array([grid.dim], np.int64), tuples=True),
        _data_array("face_nodes_indptr", grid.face_nodes.indptr, tuples=True),
        _data_array("face_nodes_indices", grid.face_nodes.indices, tuples=True),
        _data_array("cell_faces_indptr", grid.cell_faces.indptr, tuples=True),
        _data_array("cell_faces_indices", grid.cell_faces.indices, tuples=True),
        _data_array("neighbors", grid.neighbors, components=2, tuples=True),
        _data_array("face_constraint", grid.face_constraint, tuples=True),
        _data_array("boundary_segment", grid.boundary_segment, tuples=True),
        _data_array("num_grid_nodes", np.array([grid.num_nodes], np.int64), tuples=True),
        _string_array("kind", grid.kind),
        _string_array("vertical", grid_vertical(grid)),
        _string_array("grid_vertical", own),
        *([_string_array("crs", str(grid.info["crs"]))] if grid.info.get("crs") else []),
        *data_fields,
    ]
    compressor = ' compressor="vtkZLibDataCompressor"' if compress else ""
    text = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        f'header_type="UInt64"{compressor}>\n'
        "  <UnstructuredGrid>\n"
        "    <FieldData>\n" + _lines(field_data, "      ") + "    </FieldData>\n"
        f'    <Piece NumberOfPoints="{points.shape[0]}" NumberOfCells="{grid.num_cells}">\n'
        "      <Points>\n"
        + _lines([_data_array("Points", _xyz(points), components=3)], "        ")
        + "      </Points>\n"
        "      <Cells>\n" + _lines(cell_arrays, "        ") + "      </Cells>\n"
        '      <CellData Scalars="cell_volumes" Vectors="sites">\n'
        + _lines(cell_data, "        ") + "      </CellData>\n"
        "    </Piece>\n"
        "  </UnstructuredGrid>\n"
    )
    with open(path, "wb") as f:
        f.write(text.encode("ascii"))
        f.write(_data_array.appended())
        f.write(b"</VTKFile>\n")


# --------------------------------------------------------------------------- reading
class _Decoder:
    """Decoder of the DataArray elements of one VTKFile.

    Handles inline ascii or base64 binary and appended raw or base64 data, each optionally
    zlib- or LZMA-compressed: the layouts VTK's XML writers produce.
    """

    def __init__(self, root: ET.Element, prefix: str, appended: bytes | None,
                 appended_encoding: str | None) -> None:
        self.prefix = prefix
        order = root.get("byte_order", "LittleEndian")
        if order not in ("LittleEndian", "BigEndian"):
            raise ReadError(f"{prefix}: unknown byte_order {order!r}")
        self.endian = "<" if order == "LittleEndian" else ">"
        header = root.get("header_type", "UInt32")
        if header not in ("UInt32", "UInt64"):
            raise ReadError(f"{prefix}: header_type must be UInt32 or UInt64, got {header!r}")
        self.header = np.dtype(self.endian + ("u4" if header == "UInt32" else "u8"))
        compressor = root.get("compressor") or None
        if compressor not in (None, *_DECOMPRESSORS):
            raise ReadError(f"{prefix}: unsupported compressor {compressor!r} (expected none "
                            f"or one of {', '.join(_DECOMPRESSORS)})")
        self.compressed = compressor is not None
        self.decompress: Callable[[bytes], bytes] = _DECOMPRESSORS.get(compressor or "",
                                                                       zlib.decompress)
        if appended_encoding not in (None, "raw", "base64"):
            raise ReadError(f"{prefix}: unknown AppendedData encoding {appended_encoding!r}")
        self.appended = appended
        self.appended_encoding = appended_encoding

    def _b64(self, text: bytes) -> bytes:
        try:
            return base64.b64decode(text, validate=True)
        except (ValueError, TypeError) as err:
            raise ReadError(f"{self.prefix}: invalid base64 data ({err})") from err

    def _ints(self, raw: bytes, count: int) -> NDArray[np.int64]:
        need = count * self.header.itemsize
        if len(raw) < need:
            raise ReadError(f"{self.prefix}: truncated binary array header")
        return np.frombuffer(raw[:need], self.header).astype(np.int64)

    def _inflate(self, body: bytes, sizes: NDArray[np.int64]) -> bytes:
        if len(body) < int(sizes.sum()):
            raise ReadError(f"{self.prefix}: truncated compressed array, expected "
                            f"{int(sizes.sum())} bytes, got {len(body)}")
        ends = np.cumsum(sizes)
        try:
            blocks = [body[e - n:e] for n, e in zip(sizes, ends, strict=True)]
            return b"".join(self.decompress(block) for block in blocks)
        except (zlib.error, lzma.LZMAError) as err:
            raise ReadError(f"{self.prefix}: corrupt compressed array ({err})") from err

    def _from_base64(self, text: bytes) -> bytes:
        """Decode one base64 array.

        VTK encodes an uncompressed header and its data as one stream, a compressed header
        and the compressed blocks as two; an uncompressed header encoded on its own
        (padded) is accepted too.
        """
        hlen = self.header.itemsize
        if not self.compressed:
            hchars = 4 * ((hlen + 2) // 3)
            head = text[:hchars]
            nbytes = int(self._ints(self._b64(head), 1)[0])
            if b"=" in head:  # header and data encoded separately
                raw = self._b64(text[hchars:hchars + 4 * ((nbytes + 2) // 3)])
            else:
                raw = self._b64(text[:4 * ((hlen + nbytes + 2) // 3)])[hlen:]
            if len(raw) < nbytes:
                raise ReadError(f"{self.prefix}: truncated binary array, expected {nbytes} "
                                f"bytes, got {len(raw)}")
            return raw[:nbytes]
        nblocks = int(self._ints(self._b64(text[:4 * ((hlen + 2) // 3)]), 1)[0])
        hchars = 4 * ((hlen * (3 + nblocks) + 2) // 3)
        sizes = self._ints(self._b64(text[:hchars]), 3 + nblocks)[3:]
        body_chars = 4 * ((int(sizes.sum()) + 2) // 3)
        return self._inflate(self._b64(text[hchars:hchars + body_chars]), sizes)

    def _from_raw(self, buf: bytes, offset: int) -> bytes:
        hlen = self.header.itemsize
        if not self.compressed:
            nbytes = int(self._ints(buf[offset:offset + hlen], 1)[0])
            raw = buf[offset + hlen:offset + hlen + nbytes]
            if len(raw) < nbytes:
                raise ReadError(f"{self.prefix}: truncated appended array, expected {nbytes} "
                                f"bytes, got {len(raw)}")
            return raw
        nblocks = int(self._ints(buf[offset:offset + hlen], 1)[0])
        hbytes = hlen * (3 + nblocks)
        sizes = self._ints(buf[offset:offset + hbytes], 3 + nblocks)[3:]
        return self._inflate(buf[offset + hbytes:offset + hbytes + int(sizes.sum())], sizes)

    def _bytes(self, elem: ET.Element, name: str, fmt: str) -> bytes:
        if fmt == "binary":
            return self._from_base64("".join((elem.text or "").split()).encode("ascii"))
        if self.appended is None:
            raise ReadError(f"{self.prefix}: array {name!r} is appended but the file has no "
                            f"<AppendedData>")
        try:
            offset = int(elem.get("offset", ""))
        except ValueError as err:
            raise ReadError(f"{self.prefix}: appended array {name!r} has no valid "
                            f"offset") from err
        if self.appended_encoding == "raw":
            return self._from_raw(self.appended, offset)
        return self._from_base64(self.appended[offset:])

    def _binary(self, elem: ET.Element, name: str, fmt: str, dtype: np.dtype) -> NDArray:
        raw = self._bytes(elem, name, fmt)
        if len(raw) % dtype.itemsize:
            raise ReadError(f"{self.prefix}: binary array {name!r} of {len(raw)} bytes is not "
                            f"a whole number of {dtype.name} values")
        return np.frombuffer(raw, dtype).astype(dtype.newbyteorder("="))

    def decode(self, elem: ET.Element) -> NDArray:
        name = elem.get("Name", "?")
        vtk_type = elem.get("type")
        fmt = elem.get("format", "ascii")
        text = elem.text or ""
        if vtk_type == "String":
            # Null-terminated UTF-8 strings: as character codes (ascii) or bytes (binary).
            if fmt in ("binary", "appended"):
                raw = self._bytes(elem, name, fmt)
            elif fmt == "ascii":
                try:
                    raw = bytes(np.array(text.split(), dtype=np.int64).astype(np.uint8))
                except ValueError as err:
                    raise ReadError(f"{self.prefix}: String array {name!r} is corrupt "
                                    f"({err})") from err
            else:
                raise ReadError(f"{self.prefix}: String array {name!r} has unknown format "
                                f"{fmt!r}")
            try:
                strings = [b.decode("utf-8") for b in raw.split(b"\0")[:-1]]
            except UnicodeDecodeError as err:
                raise ReadError(f"{self.prefix}: String array {name!r} is not UTF-8 "
                                f"({err})") from err
            return np.array(strings, dtype=object)
        if vtk_type not in _NUMPY_TYPES:
            raise ReadError(f"{self.prefix}: array {name!r} has unsupported type {vtk_type!r}")
        dtype = np.dtype(self.endian + np.dtype(_NUMPY_TYPES[vtk_type]).str[1:])
        if fmt == "ascii":
            try:
                values = np.array(text.split(), dtype=np.float64 if dtype.kind == "f"
                                  else np.int64).astype(dtype.newbyteorder("="))
            except ValueError as err:
                raise ReadError(f"{self.prefix}: array {name!r} is not numeric ({err})") from err
        elif fmt in ("binary", "appended"):
            values = self._binary(elem, name, fmt, dtype)
        else:
            raise ReadError(f"{self.prefix}: array {name!r} has unknown format {fmt!r} "
                            f"(expected ascii, binary or appended)")
        try:
            ncomp = int(elem.get("NumberOfComponents", "1"))
            ntup = elem.get("NumberOfTuples")
            ntup = None if ntup is None else int(ntup)
        except ValueError as err:
            raise ReadError(f"{self.prefix}: array {name!r} has a non-integer "
                            f"NumberOfComponents or NumberOfTuples ({err})") from None
        if ncomp < 1:
            raise ReadError(f"{self.prefix}: array {name!r} has NumberOfComponents={ncomp}")
        if values.size % ncomp:
            raise ReadError(f"{self.prefix}: array {name!r} has {values.size} values, "
                            f"not a multiple of its {ncomp} components")
        if ntup is not None and dtype.kind != "U" and ntup * ncomp != values.size:
            raise ReadError(f"{self.prefix}: array {name!r} declares {ntup} tuples of "
                            f"{ncomp} but holds {values.size} values")
        if ncomp > 1:
            values = values.reshape(-1, ncomp)
        return values


def _arrays(parent: ET.Element | None, decoder: _Decoder) -> dict[str, NDArray]:
    if parent is None:
        return {}
    return {e.get("Name", ""): decoder.decode(e) for e in parent
            if e.tag in ("DataArray", "Array")}


def read(path: str | os.PathLike) -> Grid:
    """Read a Grid from a ``.vtu`` file written by :func:`write`.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Grid
        Arrays equal, bit for bit, to those of the Grid written.

    Raises
    ------
    ReadError
        If the file is missing, is not valid VTK XML (e.g. truncated), is not an
        UnstructuredGrid with one piece, or lacks pebigrid's field data (a ``.vtu`` from
        another program).
    """
    p: Path = check_readable(path)
    prefix = f"cannot read {str(p)!r} as a pebigrid VTK XML file"
    try:
        return _read(p, prefix)
    except ReadError:
        raise
    except (ValueError, IndexError, KeyError, TypeError) as err:
        raise ReadError(f"{prefix}: corrupt content ({type(err).__name__}: {err})") from err


def _split_appended(data: bytes, prefix: str) -> tuple[bytes, bytes | None, str | None]:
    """Cut ``<AppendedData>`` (raw binary is not XML) out of the file.

    Returns the XML without it, the appended bytes after the leading ``_`` and the
    encoding, or ``(data, None, None)`` when there is no appended section.
    """
    start = data.find(b"<AppendedData")
    if start < 0:
        return data, None, None
    tag_end = data.find(b">", start)
    underscore = data.find(b"_", tag_end)
    stop = data.rfind(b"</AppendedData>")
    if tag_end < 0 or underscore < 0 or stop < underscore:
        raise ReadError(f"{prefix}: truncated <AppendedData> section")
    match = re.search(rb'encoding\s*=\s*"([^"]*)"', data[start:tag_end])
    encoding = match.group(1).decode("ascii", "replace") if match else "raw"
    xml = data[:start] + data[stop + len(b"</AppendedData>"):]
    return xml, data[underscore + 1:stop], encoding


def _read(p: Path, prefix: str) -> Grid:
    try:
        data = p.read_bytes()
    except OSError as err:
        raise ReadError(f"{prefix}: {err}") from err
    xml, appended, encoding = _split_appended(data, prefix)
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        raise ReadError(f"{prefix}: invalid or truncated XML ({err})") from err
    if root.tag != "VTKFile" or root.get("type") != "UnstructuredGrid":
        raise ReadError(f"{prefix}: expected <VTKFile type=\"UnstructuredGrid\">, got "
                        f"<{root.tag} type={root.get('type')!r}>")
    decoder = _Decoder(root, prefix, appended, encoding)
    ug = root.find("UnstructuredGrid")
    pieces = [] if ug is None else ug.findall("Piece")
    if ug is None or len(pieces) != 1:
        raise ReadError(f"{prefix}: expected one <Piece>, got {len(pieces)}")
    piece = pieces[0]
    field = _arrays(ug.find("FieldData"), decoder)
    needed = ("pebigrid_vtu_version", "dim", "face_nodes_indptr", "face_nodes_indices",
              "cell_faces_indptr", "cell_faces_indices", "neighbors", "face_constraint",
              "boundary_segment", "kind")
    missing = [n for n in needed if n not in field]
    if missing:
        raise ReadError(f"{prefix}: field data lacks {', '.join(missing)} (was the file "
                        f"written by pebigrid?)")
    version = int(field["pebigrid_vtu_version"].ravel()[0])
    if version > FORMAT_VERSION:
        raise ReadError(f"{prefix}: pebigrid_vtu_version {version} is newer than this "
                        f"reader ({FORMAT_VERSION}); upgrade pebigrid")
    dim = int(field["dim"].ravel()[0])
    if dim not in (2, 3):
        raise ReadError(f"{prefix}: dim must be 2 or 3, got {dim}")
    points = piece.find("Points")
    points_array = None if points is None else points.find("DataArray")
    if points_array is None:
        raise ReadError(f"{prefix}: the piece has no <Points> array")
    nodes = decoder.decode(points_array).reshape(-1, 3)
    if "num_grid_nodes" in field:  # face centres of split non-planar faces follow
        nodes = nodes[:int(field["num_grid_nodes"].ravel()[0])]
    cells = _arrays(piece.find("CellData"), decoder)
    for name in ("sites", "cell_constraint", "site_index", "cell_layer"):
        if name not in cells:
            raise ReadError(f"{prefix}: cell data lacks {name}")
    num_cells = int(piece.get("NumberOfCells", "-1"))
    if num_cells != field["cell_faces_indptr"].size - 1:
        raise ReadError(f"{prefix}: NumberOfCells={num_cells} disagrees with the "
                        f"{field['cell_faces_indptr'].size - 1} cells of cell_faces_indptr")
    kind = field["kind"]
    kind_text = str(kind[0]) if kind.size else ""
    arrays = {
        "nodes": nodes[:, :dim],
        "face_nodes_indptr": field["face_nodes_indptr"],
        "face_nodes_indices": field["face_nodes_indices"],
        "cell_faces_indptr": field["cell_faces_indptr"],
        "cell_faces_indices": field["cell_faces_indices"],
        "neighbors": field["neighbors"].reshape(-1, 2),
        "sites": cells["sites"].reshape(-1, 3)[:, :dim],
        "face_constraint": field["face_constraint"],
        "cell_constraint": cells["cell_constraint"],
        "boundary_segment": field["boundary_segment"],
        "site_index": cells["site_index"],
        "cell_layer": cells["cell_layer"],
    }
    extra = {"cell": {}, "face": {}}
    if "pebigrid_data" in field:
        try:
            catalogue = json.loads(str(field["pebigrid_data"][0]))
            for name, c in catalogue.items():
                source = cells if name in cells else field
                value = np.asarray(source[name]).astype(np.dtype(c["dtype"]), copy=False)
                extra[c["kind"]][c["key"]] = value.reshape(-1, *c["shape"])
        except (ValueError, KeyError, TypeError) as err:
            raise ReadError(f"{prefix}: corrupt pebigrid_data ({err})") from err
    grid = grid_from_arrays(arrays, kind_text, p, " as a pebigrid VTK XML file",
                            cell_data=extra["cell"], face_data=extra["face"])
    if "crs" in field:  # the coordinate reference system of the inputs (GIS files)
        from dataclasses import replace

        crs = str(np.asarray(field["crs"]).ravel()[0])
        grid = replace(grid, _info={**grid._info, "crs": crs})
    return _restore_vertical(grid, field)


def _restore_vertical(grid: Grid, field: dict[str, NDArray]) -> Grid:
    """The grid with the z it had before :func:`write` (FieldData ``vertical`` and
    ``grid_vertical``; files without them are taken as written)."""
    from dataclasses import replace

    def text(name: str) -> str | None:
        v = field.get(name)
        return str(v[0]) if v is not None and v.size else None

    in_file, own = text("vertical"), text("grid_vertical")
    if in_file is None or own is None or in_file == own == "elevation":
        return grid
    grid = replace(grid, _info={**grid._info, "vertical": in_file})
    return in_vertical(grid, own)
