"""The containers a grid is made of: read-only arrays, CSR arrays (:class:`Csr`) and the
cached :class:`Geometry`.  (:class:`~pebigrid.grid.Grid` itself is in ``core``.)"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidGridError

__all__ = ["Csr", "Geometry", "read_only"]


def _frozen(a: ArrayLike, dtype: type) -> NDArray:
    """A read-only C-contiguous array of ``dtype``.

    Writeable input is copied, so the caller cannot change a grid afterwards; input that is
    already read-only with the right dtype and layout (how builders hand over the arrays
    they made) is taken as it is.
    """
    if isinstance(a, np.ndarray) and not a.flags.writeable and a.dtype == dtype \
            and a.flags.c_contiguous:
        return a
    arr = np.array(a, dtype=dtype, copy=True, order="C")
    arr.flags.writeable = False
    return arr


def read_only(*arrays: np.ndarray) -> None:
    """Mark arrays read-only in place, so :class:`Grid` and :class:`Csr` take them without
    copying (for builders that hand over arrays they no longer touch)."""
    for a in arrays:
        a.flags.writeable = False


@dataclass(frozen=True, eq=False)
class Csr:
    """Compressed sparse rows: row ``i`` is ``indices[indptr[i]:indptr[i + 1]]``.

    Parameters
    ----------
    indptr : (num_rows + 1,) array_like of int
        Row pointers, starting at 0, non-decreasing.
    indices : (nnz,) array_like of int
        Column indices of all rows, concatenated.

    Examples
    --------
    >>> c = Csr.from_lists([[0, 1], [2, 3, 4]])
    >>> c.num_rows, c.row(1).tolist(), c.counts.tolist()
    (2, [2, 3, 4], [2, 3])
    """

    indptr: NDArray[np.int64]
    indices: NDArray[np.int64]

    def __post_init__(self) -> None:
        indptr = _frozen(self.indptr, np.int64)
        indices = _frozen(self.indices, np.int64)
        if indptr.ndim != 1 or indptr.size < 1 or indptr[0] != 0:
            raise InvalidGridError("Csr.indptr must be 1-D and start at 0")
        if indptr[-1] != indices.size or np.any(np.diff(indptr) < 0):
            raise InvalidGridError(
                f"Csr.indptr must be non-decreasing and end at len(indices)={indices.size}, "
                f"got {indptr[-1]}"
            )
        object.__setattr__(self, "indptr", indptr)
        object.__setattr__(self, "indices", indices)

    @classmethod
    def from_lists(cls, rows) -> Csr:
        """Build from a sequence of integer sequences."""
        rows = [np.asarray(r, dtype=np.int64).ravel() for r in rows]
        counts = np.array([r.size for r in rows], dtype=np.int64)
        indptr = np.concatenate([[0], np.cumsum(counts)])
        indices = np.concatenate(rows) if rows else np.zeros(0, np.int64)
        return cls(indptr, indices)

    @classmethod
    def from_counts(cls, counts: ArrayLike, indices: ArrayLike) -> Csr:
        """Build from per-row counts and the concatenated indices."""
        counts = np.asarray(counts, dtype=np.int64)
        return cls(np.concatenate([[0], np.cumsum(counts)]), indices)

    @property
    def num_rows(self) -> int:
        return int(self.indptr.size - 1)

    @property
    def counts(self) -> NDArray[np.int64]:
        """Number of entries in each row."""
        return np.diff(self.indptr)

    @property
    def row_of_entry(self) -> NDArray[np.int64]:
        """For each entry of ``indices``, the row it belongs to."""
        return np.repeat(np.arange(self.num_rows, dtype=np.int64), self.counts)

    def row(self, i: int) -> NDArray[np.int64]:
        """Entries of row ``i``."""
        return self.indices[self.indptr[i] : self.indptr[i + 1]]

    def __len__(self) -> int:
        return self.num_rows

    def __repr__(self) -> str:
        return f"Csr(num_rows={self.num_rows}, nnz={self.indices.size})"


@dataclass(frozen=True, eq=False)
class Geometry:
    """Geometric quantities of a grid, in the grid's own coordinates and units.

    Attributes
    ----------
    face_areas : (num_faces,) ndarray of float
        Length in 2D [m], area in 3D [m^2].
    face_normals : (num_faces, dim) ndarray of float
        Unit normals pointing from ``neighbors[:, 0]`` to ``neighbors[:, 1]``.
    face_centroids : (num_faces, dim) ndarray of float
    cell_volumes : (num_cells,) ndarray of float
        Area in 2D [m^2], volume in 3D [m^3].
    cell_centroids : (num_cells, dim) ndarray of float
    """

    face_areas: NDArray[np.float64]
    face_normals: NDArray[np.float64]
    face_centroids: NDArray[np.float64]
    cell_volumes: NDArray[np.float64]
    cell_centroids: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in ("face_areas", "face_normals", "face_centroids", "cell_volumes",
                     "cell_centroids"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
