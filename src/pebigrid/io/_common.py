"""Helpers shared by the readers and writers.

The Grid as a dict of arrays, validation of what a file delivers, and uniform
:class:`~pebigrid.errors.ReadError` messages.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import PebigridError, ReadError
from ..grid.core import Csr, Grid

__all__ = ["GRID_ARRAYS", "check_readable", "grid_arrays", "grid_from_arrays"]

#: Name, dtype and number of columns (0: one-dimensional) of every array that, with
#: ``kind``, determines a Grid exactly.  ``sites`` and ``nodes`` have ``dim`` columns.
GRID_ARRAYS: dict[str, tuple[type, int]] = {
    "nodes": (np.float64, -1),
    "face_nodes_indptr": (np.int64, 0),
    "face_nodes_indices": (np.int64, 0),
    "cell_faces_indptr": (np.int64, 0),
    "cell_faces_indices": (np.int64, 0),
    "neighbors": (np.int64, 2),
    "sites": (np.float64, -1),
    "face_constraint": (np.int64, 0),
    "cell_constraint": (np.int64, 0),
    "boundary_segment": (np.int64, 0),
    "site_index": (np.int64, 0),
    "cell_layer": (np.int64, 0),
}


def grid_arrays(grid: Grid) -> dict[str, NDArray]:
    """Every array of ``grid`` under the names of :data:`GRID_ARRAYS` (views, no copies)."""
    return {
        "nodes": grid.nodes,
        "face_nodes_indptr": grid.face_nodes.indptr,
        "face_nodes_indices": grid.face_nodes.indices,
        "cell_faces_indptr": grid.cell_faces.indptr,
        "cell_faces_indices": grid.cell_faces.indices,
        "neighbors": grid.neighbors,
        "sites": grid.sites,
        "face_constraint": grid.face_constraint,
        "cell_constraint": grid.cell_constraint,
        "boundary_segment": grid.boundary_segment,
        "site_index": grid.site_index,
        "cell_layer": grid.cell_layer,
    }


def check_readable(path: str | os.PathLike) -> Path:
    """Return ``path`` as a Path, or raise ReadError if it is not an existing file."""
    p = Path(path)
    if not p.exists():
        raise ReadError(f"cannot read {str(p)!r}: no such file")
    if not p.is_file():
        raise ReadError(f"cannot read {str(p)!r}: expected a file, got a directory or device")
    return p


def _as_int(name: str, value: NDArray, prefix: str) -> NDArray[np.int64]:
    arr = np.asarray(value)
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise ReadError(f"{prefix}: {name} must hold integers, got non-integral values")
    elif arr.dtype.kind not in "iub":
        raise ReadError(f"{prefix}: {name} must hold integers, got dtype {arr.dtype}")
    return arr.astype(np.int64)


def _check_range(name: str, values: NDArray, lo: int, hi: int, prefix: str) -> None:
    if values.size and (values.min() < lo or values.max() >= hi):
        raise ReadError(f"{prefix}: {name} indices must lie in [{lo}, {hi}), "
                        f"got values in [{values.min()}, {values.max()}]")


def grid_from_arrays(arrays: Mapping[str, NDArray], kind: str, path: str | os.PathLike,
                     info: str = "", *, cell_data: Mapping[str, NDArray] | None = None,
                     face_data: Mapping[str, NDArray] | None = None) -> Grid:
    """Build a Grid from the arrays of :data:`GRID_ARRAYS` read from ``path``.

    Checks shapes, dtypes and index ranges, and turns every inconsistency into a
    :class:`ReadError` naming the file (``info`` is appended to the message, e.g. the
    format).
    """
    prefix = f"cannot read {str(path)!r}{info}"
    missing = [name for name in GRID_ARRAYS if name not in arrays]
    if missing:
        raise ReadError(f"{prefix}: missing {', '.join(missing)}")
    nodes = np.asarray(arrays["nodes"])
    if nodes.ndim != 2 or nodes.shape[1] not in (2, 3) or nodes.dtype.kind not in "fiu":
        raise ReadError(f"{prefix}: nodes must be a (num_nodes, 2 or 3) "
                        f"array of float, got shape {nodes.shape} and dtype {nodes.dtype}")
    if not np.all(np.isfinite(nodes)):
        bad = int(np.flatnonzero(~np.isfinite(nodes).all(axis=1))[0])
        raise ReadError(f"{prefix}: node {bad} has a NaN or infinite coordinate "
                        f"{nodes[bad].tolist()}")
    ints = {name: _as_int(name, arrays[name], prefix)
            for name, (dtype, _) in GRID_ARRAYS.items() if dtype is np.int64}
    try:
        face_nodes = Csr(ints["face_nodes_indptr"].ravel(), ints["face_nodes_indices"].ravel())
        cell_faces = Csr(ints["cell_faces_indptr"].ravel(), ints["cell_faces_indices"].ravel())
    except PebigridError as err:
        raise ReadError(f"{prefix}: corrupt connectivity ({err})") from err
    _check_range("face node", face_nodes.indices, 0, nodes.shape[0], prefix)
    _check_range("cell face", cell_faces.indices, 0, face_nodes.num_rows, prefix)
    _check_range("neighbors", ints["neighbors"], -1, cell_faces.num_rows, prefix)
    try:
        return Grid(
            nodes=nodes.astype(np.float64, copy=False),
            face_nodes=face_nodes,
            cell_faces=cell_faces,
            neighbors=ints["neighbors"],
            sites=np.asarray(arrays["sites"], dtype=np.float64),
            face_constraint=ints["face_constraint"],
            cell_constraint=ints["cell_constraint"],
            boundary_segment=ints["boundary_segment"],
            site_index=ints["site_index"],
            cell_layer=ints["cell_layer"],
            kind=str(kind),
            cell_data=cell_data or {},
            face_data=face_data or {},
        )
    except (PebigridError, ValueError, TypeError) as err:
        raise ReadError(f"{prefix}: inconsistent grid arrays ({err})") from err
