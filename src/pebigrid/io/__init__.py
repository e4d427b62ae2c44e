"""Reading and writing grids: one module per file format, chosen by the file name.

===========  ==========================================================  =================
suffix       format                                                      module
===========  ==========================================================  =================
``.vtu``     VTK XML unstructured grid (polygons in 2D, polyhedra in 3D)  :mod:`.vtk`
``.mat``     MATLAB v5 file with an MRST grid structure ``G``             :mod:`.mrst`
``.npz``     NumPy archive of every Grid array (exact, fast, no deps)     :mod:`.npz`
===========  ==========================================================  =================

Every format module defines ``write(grid, path)`` and ``read(path) -> Grid``; adding a
format means adding a module and one entry to ``_FORMATS`` (an entry may also match whole
file names, as TOUGH's ``MESH`` file will).  Format modules are imported on first use, so
optional dependencies are needed only by the formats that use them.

Examples
--------
>>> import os, tempfile
>>> import pebigrid
>>> from pebigrid.structured import cartesian_grid_2d
>>> g = cartesian_grid_2d((2, 2), (1.0, 1.0))
>>> with tempfile.TemporaryDirectory() as folder:
...     path = os.path.join(folder, "grid.vtu")
...     pebigrid.write(g, path)
...     pebigrid.read(path).num_cells
4
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from ..errors import ReadError
from ..grid import Grid

__all__ = ["read", "supported_formats", "write"]


@dataclass(frozen=True)
class _Format:
    name: str
    module: str
    suffixes: tuple[str, ...]
    filenames: tuple[str, ...] = ()
    description: str = ""


_FORMATS: tuple[_Format, ...] = (
    _Format("vtu", "pebigrid.io.vtk", (".vtu",), description="VTK XML unstructured grid"),
    _Format("mat", "pebigrid.io.mrst", (".mat",), description="MRST grid structure G (MATLAB v5)"),
    _Format("npz", "pebigrid.io.npz", (".npz",), description="NumPy archive of the Grid arrays"),
)


def supported_formats() -> dict[str, str]:
    """The formats :func:`write` and :func:`read` know, as ``{suffix or file name: description}``.

    Examples
    --------
    >>> sorted(supported_formats())
    ['.mat', '.npz', '.vtu']
    """
    out: dict[str, str] = {}
    for fmt in _FORMATS:
        for key in (*fmt.suffixes, *fmt.filenames):
            out[key] = fmt.description
    return out


def _describe_supported() -> str:
    return ", ".join(supported_formats())


def _lookup(path: str | os.PathLike, file_format: str | None) -> ModuleType:
    p = Path(path)
    if file_format is not None:
        key = file_format.lower().lstrip(".")
        for fmt in _FORMATS:
            if key == fmt.name or f".{key}" in fmt.suffixes:
                return importlib.import_module(fmt.module)
        raise ReadError(f"unknown file_format {file_format!r}; supported: "
                        f"{', '.join(f.name for f in _FORMATS)}")
    suffix = p.suffix.lower()
    for fmt in _FORMATS:
        if p.name in fmt.filenames or (suffix and suffix in fmt.suffixes):
            return importlib.import_module(fmt.module)
    what = f"extension {suffix!r}" if suffix else "no extension"
    raise ReadError(f"cannot choose a file format for {str(p)!r}: {what}; "
                    f"expected one of {_describe_supported()}")


def write(grid: Grid, path: str | os.PathLike, *, file_format: str | None = None) -> None:
    """Write ``grid`` to ``path`` in the format its extension names.

    Parameters
    ----------
    grid : Grid
    path : str or os.PathLike
        Destination; the extension (case-insensitive) chooses the format, see
        :func:`supported_formats`.  An existing file is overwritten.
    file_format : str, optional
        Format name (``"vtu"``, ``"mat"``, ``"npz"``) overriding the extension.

    Raises
    ------
    ReadError
        If the extension (or ``file_format``) names no supported format.
    PebigridError
        If the grid cannot be represented in the format (e.g. a 2D cell with a hole in
        ``.vtu``).
    """
    if not isinstance(grid, Grid):
        raise TypeError(f"write expects a pebigrid.Grid, got {type(grid).__name__}")
    _lookup(path, file_format).write(grid, path)


def read(path: str | os.PathLike, *, file_format: str | None = None) -> Grid:
    """Read a grid from ``path``, choosing the format by its extension.

    Parameters
    ----------
    path : str or os.PathLike
    file_format : str, optional
        Format name (``"vtu"``, ``"mat"``, ``"npz"``) overriding the extension.

    Returns
    -------
    Grid
        For files this package wrote, a Grid whose arrays equal those of the Grid written,
        bit for bit (``Grid.info`` is not stored).

    Raises
    ------
    ReadError
        If the extension names no supported format, the file does not exist, or its
        content is corrupt or incomplete; the message names the path.
    """
    return _lookup(path, file_format).read(path)
