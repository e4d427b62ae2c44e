"""NumPy ``.npz`` archive: a plain dump of every Grid array (exact, fast, numpy only).

The archive holds the arrays named in :data:`pebigrid.io._common.GRID_ARRAYS`
(``nodes``, ``face_nodes_indptr``, ``face_nodes_indices``, ``cell_faces_indptr``,
``cell_faces_indices``, ``neighbors``, ``sites``, ``face_constraint``, ``cell_constraint``,
``boundary_segment``, ``site_index``, ``cell_layer``) with their Grid dtypes, plus ``kind``
(a 0-d unicode array), ``pebigrid_npz_version`` (a 0-d int64, currently 1), and every
array of ``cell_data`` / ``face_data`` as ``cell_data.<name>`` / ``face_data.<name>``
with its own dtype.  It is written uncompressed and read without pickle.
"""

from __future__ import annotations

import os
import zipfile

import numpy as np

from ..errors import ReadError
from ..grid.core import Grid
from ._common import GRID_ARRAYS, check_readable, grid_arrays, grid_from_arrays

__all__ = ["read", "write"]

FORMAT_VERSION = 1


def write(grid: Grid, path: str | os.PathLike) -> None:
    """Write every array of ``grid`` to the ``.npz`` archive ``path``.

    Parameters
    ----------
    grid : Grid
    path : str or os.PathLike
        Written as given (no ``.npz`` is appended).
    """
    arrays = grid_arrays(grid)
    arrays["kind"] = np.array(grid.kind)
    arrays["pebigrid_npz_version"] = np.array(FORMAT_VERSION, dtype=np.int64)
    for prefix, data in (("cell_data.", grid.cell_data), ("face_data.", grid.face_data)):
        arrays.update({prefix + k: v for k, v in data.items()})
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def read(path: str | os.PathLike) -> Grid:
    """Read a Grid from a ``.npz`` archive written by :func:`write`.

    Raises
    ------
    ReadError
        If the file is missing, not a NumPy archive, or lacks one of the Grid arrays.
    """
    p = check_readable(path)
    prefix = f"cannot read {str(p)!r} as a pebigrid .npz archive"
    try:
        data = np.load(p, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ReadError(f"{prefix}: expected a zip archive of arrays, got a single array")
        with data:
            names = set(data.files)
            missing = sorted((set(GRID_ARRAYS) | {"kind"}) - names)
            if missing:
                raise ReadError(f"{prefix}: missing arrays {', '.join(missing)}")
            _check_members(p, prefix)
            if "pebigrid_npz_version" in names:
                version = np.asarray(data["pebigrid_npz_version"])
                if version.size != 1 or version.dtype.kind not in "iu" or \
                        int(version.ravel()[0]) > FORMAT_VERSION:
                    raise ReadError(f"{prefix}: pebigrid_npz_version {version.tolist()} is "
                                    f"not one this reader knows (<= {FORMAT_VERSION}); "
                                    f"upgrade pebigrid")
            arrays = {name: data[name] for name in GRID_ARRAYS}
            kind = str(data["kind"])
            extra = {p: {n[len(p):]: data[n] for n in data.files if n.startswith(p)}
                     for p in ("cell_data.", "face_data.")}
    except ReadError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as err:
        raise ReadError(f"{prefix}: corrupt or truncated file ({err})") from err
    return grid_from_arrays(arrays, kind, p, " as a pebigrid .npz archive",
                            cell_data=extra["cell_data."], face_data=extra["face_data."])


def _check_members(path, prefix: str) -> None:
    """Refuse an archive whose array headers claim more data than their members hold (a
    corrupt or hostile header would otherwise make numpy allocate it first)."""
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            if not info.filename.endswith(".npy"):
                continue
            with z.open(info) as f:
                try:
                    version = np.lib.format.read_magic(f)
                    if version not in ((1, 0), (2, 0)):
                        continue   # numpy reads and checks other versions itself
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = read_header(f)
                except (ValueError, OSError, EOFError) as err:
                    raise ReadError(f"{prefix}: corrupt header of "
                                    f"{info.filename[:-4]!r} ({err})") from None
                header = f.tell()
            claimed = int(np.prod(shape, dtype=object)) * dtype.itemsize
            if claimed > info.file_size - header:
                raise ReadError(
                    f"{prefix}: array {info.filename[:-4]!r} claims shape {shape} "
                    f"({claimed} bytes) but its member holds {info.file_size - header}")
